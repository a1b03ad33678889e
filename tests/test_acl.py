"""deploy/'s router configuration for real: TLS, user/password authentication and access
control, on loopback (issue 12 item 10). A pipeline runs through the router with each
service's own credentials; a reader receives the tracks; a reader's forged tracks,
frames and seeds reach nobody, nor ingest's forged tracks; clients without
credentials, with a wrong password or without TLS cannot connect."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from acl import USERS, client_config, make_certs, router_config

from crowdtrack.net.session import free_port
from crowdtrack.wire.messages import Frame, Seeds, Tracks


def _spawn(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-P", "-m", "crowdtrack", *args],
                            stdout=log.open("w"), stderr=subprocess.STDOUT)


@pytest.mark.slow
def test_only_each_service_may_publish_its_keys_through_the_tls_router(tmp_path):
    import zenoh

    from crowdtrack.io.tables import read_tracks
    from crowdtrack.net.session import poll_until
    from crowdtrack.wire.messages import parse

    make_certs(tmp_path)
    port = free_port()
    router = _spawn(["router", "--zenoh-config",
                     str(router_config(tmp_path, f"tls/127.0.0.1:{port}"))],
                    tmp_path / "router.log")
    scene = tmp_path / "scene"
    r = subprocess.run([sys.executable, "-m", "crowdtrack", "synth", "concourse", "--out",
                        str(scene), "--frames", "20", "--size", "640x400", "--target-size",
                        "12", "--people", "40"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    procs: dict[str, subprocess.Popen] = {}
    tiles = ["--stream", "acl", "--tiles", "1x1"]
    try:
        conf = {u: client_config(tmp_path, "localhost", port, u) for u in USERS}
        # clients that must not get in (the router is up: the services below do)
        for who, path in (
                ("no credentials", client_config(tmp_path, "localhost", port, None)),
                ("a wrong password", client_config(tmp_path, "localhost", port, "viewer",
                                                   "nope")),
                ("no TLS", client_config(tmp_path, "127.0.0.1", port, "viewer", tls=False))):
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh.Config.from_file(str(path))).close()
                pytest.fail(f"a client with {who} opened a session")
        seen: dict[int, object] = {}
        with zenoh.open(zenoh.Config.from_file(str(conf["viewer"]))) as reader, \
                zenoh.open(zenoh.Config.from_file(str(conf["viewer"]))) as forger, \
                zenoh.open(zenoh.Config.from_file(str(conf["ingest"]))) as rogue_ingest:
            reader.declare_subscriber("crowdtrack/acl/tracks", lambda s: seen.__setitem__(
                (m := parse(bytes(s.payload))).frame, m))
            procs["merger"] = _spawn(["merger", *tiles, "--out", str(tmp_path / "out.csv"),
                                      "--zenoh-config", str(conf["merger"])],
                                     tmp_path / "merger.log")
            procs["tracker"] = _spawn(["tracker", *tiles, "--tile", "0", "--zenoh-config",
                                       str(conf["tracker"])], tmp_path / "tracker.log")
            procs["ingest"] = _spawn(["ingest", str(scene / "video.mp4"), *tiles, "--seeds",
                                      str(scene / "seeds.csv"), "--margin", "200", "--rate",
                                      "10", "--zenoh-config", str(conf["ingest"])],
                                     tmp_path / "ingest.log")
            assert poll_until(lambda: len(seen) >= 3, 120.0), (tmp_path / "ingest.log").read_text()
            forged_tracks = Tracks(stream="acl", frame=max(seen) + 1, ts=0.0, ids=[999_999],
                                   x=[5.0], y=[5.0], w=[12.0], h=[12.0], score=[1.0],
                                   state=[1]).encode()
            for _ in range(5):
                forger.put("crowdtrack/acl/tracks", forged_tracks)
                rogue_ingest.put("crowdtrack/acl/tracks", forged_tracks)
                forger.put("crowdtrack/acl/seeds", Seeds("acl", max(seen) + 2, [999_998],
                                                         [50.0], [50.0], [12.0], [12.0]).encode())
                forger.put("crowdtrack/acl/frames/0", Frame.from_image(
                    "acl", max(seen) + 1, 0.0, np.zeros((400, 640, 3), np.uint8), width=640,
                    height=400, tile=0, grid=(1, 1), margin=200).encode())
                time.sleep(0.05)
            assert procs["ingest"].wait(180) == 0, (tmp_path / "ingest.log").read_text()
            assert poll_until(lambda: 19 in seen, 30.0)
    finally:
        for p in [*procs.values(), router]:
            if p.poll() is None:
                p.terminate()
        for p in [*procs.values(), router]:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:  # a loaded machine: do not leave it running
                p.kill()
                p.wait(30)
    assert sorted(seen) == list(range(20)), sorted(seen)  # the reader got every frame
    assert all(999_999 not in m.ids.tolist() for m in seen.values())  # no forged tracks
    out = read_tracks(tmp_path / "out.csv")
    assert 999_998 not in out.ids.tolist() and 999_999 not in out.ids.tolist()
    logs = {n: (tmp_path / f"{n}.log").read_text() for n in procs}
    assert "dropped: none" in logs["tracker"], logs["tracker"]  # the forged crops never came
