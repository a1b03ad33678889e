"""Ingest, subscribe, router and the PROTOCOL.md client over real zenoh sessions on loopback.

Every test opens explicit ``tcp/127.0.0.1:<free port>`` endpoints with multicast
scouting off: the test's session listens, the processes under test connect.
Nothing sleeps to wait for discovery: waits are on conditions with deadlines
(matching subscribers, liveliness tokens, query replies, received samples).
"""

from __future__ import annotations

import json
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from crowdtrack.cli import main
from crowdtrack.errors import InputError
from crowdtrack.io.tables import read_seeds, read_tracks
from crowdtrack.io.video import open_video
from crowdtrack.net import (
    TRACKS_OFFLINE,
    ZenohOptions,
    declare_publisher,
    declare_subscriber,
    declare_token,
    free_port,
    free_ports,
    open_session,
    poll_until,
    session_mode,
    zenoh_config,
)
from crowdtrack.tiling import Grid
from crowdtrack.wire import Frame, Seeds, Tracks, keys, parse

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("scene")
    assert main(["synth", "crossing", "--out", str(d), "--frames", "10", "--size", "320x240",
                 "--target-size", "8", "--people", "30", "--seed", "3"]) == 0
    return d


@pytest.fixture(scope="module")
def video_frames(scene):
    return list(open_video(scene / "video.mp4")[1])


@pytest.fixture
def listener():
    """The test's zenoh session, listening on a free loopback port: (session, endpoint)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(ZenohOptions(listen=(endpoint,))) as session:
        yield session, endpoint


def _crowdtrack(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "crowdtrack.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _recv(sub, timeout: float):
    """The next sample of ``sub`` within ``timeout`` s, else None."""
    deadline = time.monotonic() + timeout
    while True:
        sample = sub.try_recv()
        if sample is not None or time.monotonic() > deadline:
            return sample
        time.sleep(0.001)


def _drain(sub, count: int | None = None, *, quiet: float = 0.5, timeout: float = 20.0,
           keep=lambda s: True) -> list:
    """The samples of ``sub`` (those ``keep`` accepts) once the sender is done: until
    ``count`` of them have come, or (no count) none came for ``quiet`` s; at most
    ``timeout`` s. A process that has exited may still have samples on the way."""
    out = []
    deadline = time.monotonic() + timeout
    last = time.monotonic()
    while time.monotonic() < deadline:
        sample = sub.try_recv()
        if sample is None:
            if count is None and time.monotonic() - last > quiet:
                break
            time.sleep(0.001)
            continue
        last = time.monotonic()
        if keep(sample):
            out.append(sample)
            if count is not None and len(out) >= count:
                break
    return out


def _query(session, key: str, timeout: float) -> list:
    """The samples replied to a get on ``key``, retried until one comes or ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        replies = [r.ok for r in session.get(key, timeout=1.0) if r.ok is not None]
        if replies or time.monotonic() > deadline:
            return replies
        time.sleep(0.005)


def _tracks(stream: str, frame: int, n: int = 2) -> Tracks:
    return Tracks(stream, frame, frame / 25.0, ids=np.arange(n) + 1, x=np.full(n, 10.0 + frame),
                  y=np.full(n, 20.0), w=np.full(n, 8.0), h=np.full(n, 8.0),
                  score=np.full(n, 0.5), state=np.ones(n, np.uint8))


# --------------------------------------------------------------------------- ingest


@pytest.mark.parametrize(("encoding", "tiles"), [("raw", "2x2"), ("png", "1x3"),
                                                 ("zlib", None)])
def test_ingest_publishes_exact_tile_crops(scene, video_frames, listener, encoding, tiles):
    session, endpoint = listener
    stream = f"exact-{encoding}"
    args = ["ingest", str(scene / "video.mp4"), "--stream", stream, "--no-wait",
            "--seeds", str(scene / "seeds.csv"), "--margin", "16", "--encoding", encoding,
            "--connect", endpoint]
    if tiles:
        args += ["--tiles", tiles]
    with declare_subscriber(session, f"crowdtrack/{stream}/**", capacity=256) as sub:
        proc = _crowdtrack(*args)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        samples = [(str(s.key_expr), parse(s.payload.to_bytes())) for s in _drain(
            sub, keep=lambda s: "/status/" not in str(s.key_expr))]  # not health reports
    # seeds first (same priority as the frames: one queue), then every frame in order
    key, seeds = samples[0]
    assert key == keys.seeds(stream) and isinstance(seeds, Seeds)
    want = read_seeds(scene / "seeds.csv")
    np.testing.assert_array_equal(seeds.ids, want.ids)
    np.testing.assert_array_equal(np.column_stack([seeds.x, seeds.y]), want.xy)
    frames = samples[1:]
    h, w = video_frames[0].shape[:2]
    grid = Grid(w, h, *(map(int, tiles.split("x")) if tiles else (1, 1)))
    assert len(frames) == len(video_frames) * grid.tiles
    assert [m.frame for _, m in frames] == sorted(m.frame for _, m in frames)
    for key, m in frames:
        assert isinstance(m, Frame) and m.encoding == encoding and (m.width, m.height) == (w, h)
        if tiles:
            assert key == keys.frames(stream, m.tile) and m.grid == (grid.rows, grid.cols)
            assert m.rect == grid.crop(m.tile, 16) and m.margin == 16
        else:
            assert key == keys.frames(stream) and m.tile == -1 and m.rect == (0, 0, w, h)
        x0, y0, x1, y1 = m.rect
        np.testing.assert_array_equal(m.pixels(), video_frames[m.frame][y0:y1, x0:x1])
        assert m.ts == pytest.approx(m.frame / 25.0)
    n = len(video_frames)
    assert f"{n} frames published ({n * grid.tiles} messages" in err
    assert "dropped 0" in err and "0 tracks messages dropped" in err
    assert "Traceback" not in err


def test_credit_window_readiness_and_seeds_query(scene, listener):
    session, endpoint = listener
    stream = "credit"
    window = 2
    with declare_subscriber(session, keys.frames(stream), capacity=64) as frames, \
            declare_publisher(session, keys.tracks(stream), TRACKS_OFFLINE) as tracks:
        proc = _crowdtrack("ingest", str(scene / "video.mp4"), "--stream", stream,
                           "--window", str(window), "--frames", "8", "--wait-timeout", "30",
                           "--seeds", str(scene / "seeds.csv"), "--connect", endpoint)
        try:
            # ingest is up (its seeds queryable answers a late joiner) but waits for a merger
            replies = _query(session, keys.seeds(stream), 20)
            assert replies, "no reply from ingest's seeds queryable"
            seeds = parse(replies[0].payload.to_bytes(), expect=Seeds)
            assert len(seeds) == len(read_seeds(scene / "seeds.csv"))
            assert _recv(frames, 0.5) is None
            with declare_token(session, keys.alive(stream, "merger", "test")):
                got = [_recv(frames, 20) for _ in range(window)]
                assert [parse(s.payload.to_bytes()).frame for s in got] == [0, 1]
                assert _recv(frames, 0.5) is None  # frame 2 waits for the tracks of frame 0
                assert poll_until(lambda: tracks.matching_status.matching, 20)
                tracks.put(b"\x92not tracks")  # counted and dropped by ingest
                for f in range(8):
                    tracks.put(_tracks(stream, f).encode())
                    if f + window < 8:
                        s = _recv(frames, 20)
                        assert s is not None and parse(s.payload.to_bytes()).frame == f + window
                _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 0, err
    assert "8 frames published" in err and "1 tracks messages dropped" in err
    assert "waiting up to 30 s for a merger" in err


def test_ingest_gives_up_without_a_merger(scene, listener):
    _, endpoint = listener
    proc = _crowdtrack("ingest", str(scene / "video.mp4"), "--stream", "lonely",
                       "--wait-timeout", "0.3", "--connect", endpoint)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1
    last = err.strip().splitlines()[-1]
    assert "gave up after 0.3 s (--wait-timeout) waiting for a merger" in last
    assert "crowdtrack/lonely/alive/merger/*" in last and "Traceback" not in err


def test_realtime_is_paced_and_drops_when_the_pipeline_is_behind(scene, listener, tmp_path):
    session, endpoint = listener
    stream = "live"
    births = tmp_path / "births.csv"  # one birth a frame from frame 3 (frames that drop)
    births.write_text("frame,id,x,y,w,h\n" + "".join(f"{f},{100 + f},50,50,8,8\n"
                                                    for f in range(3, 10)))
    with declare_subscriber(session, keys.frames(stream), capacity=64) as frames, \
            declare_subscriber(session, keys.seeds(stream), capacity=64) as seeds, \
            declare_token(session, keys.alive(stream, "merger", "test")):
        proc = _crowdtrack("ingest", str(scene / "video.mp4"), "--stream", stream,
                           "--realtime", "--window", "2", "--connect", endpoint,
                           "--births", str(births))
        _, err = proc.communicate(timeout=60)
        got = [parse(s.payload.to_bytes()) for s in _drain(frames)]
        born = [parse(s.payload.to_bytes()) for s in _drain(seeds, 7)]
    assert proc.returncode == 0, err
    # a dropped frame's births are still published (the merger applies them late)
    assert sorted(m.frame for m in born) == list(range(3, 10))
    # no tracks came: frames 0 and 1 go out (window 2), the rest is dropped and counted
    # ("late" too, when a loaded machine decodes a frame more than a period late)
    frames_got = [m.frame for m in got]
    assert frames_got[0] == 0 and set(frames_got) <= {0, 1}
    m = re.search(r"(\d+) frames published .* in ([\d.]+) s .*dropped (\d+) \((\d+) late, "
                  r"(\d+) pipeline behind\)", err)
    published, seconds, dropped, late, behind = (float(g) for g in m.groups())
    assert published == len(got) and published + dropped == 10 and late + behind == dropped
    assert behind >= 7
    assert seconds >= 0.3  # 10 frames at 25 fps are paced over 0.36 s


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["missing.mp4"], "missing.mp4: no such video file"),
        (["VIDEO", "--stream", "a/b"], "stream name 'a/b' contains '/'"),
        (["VIDEO", "--tiles", "2by2"], "--tiles '2by2': expected ROWSxCOLS"),
        (["VIDEO", "--encoding", "raw", "--level", "3"], "error: level 3: the raw encoding has no"),
        (["VIDEO", "--window", "-1"], "error: --window: Input should be greater than or equal"),
        (["VIDEO", "--seeds", "BADSEEDS"], "is outside the 320x240 video"),
        (["VIDEO", "--connect", "nowhere"], "--connect: 'nowhere' is not a zenoh endpoint"),
        (["VIDEO", "--config", "CONFIG"], "CONFIG: frame_rate: Extra inputs are not permitted"),
        (["VIDEO", "--zenoh-config", "ZCONFIG"], "not a valid zenoh JSON5 configuration"),
    ],
)
def test_bad_ingest_input_is_one_line(scene, tmp_path, capsys, extra, needle):
    bad_seeds = tmp_path / "seeds.csv"
    bad_seeds.write_text("id,x,y,w,h\n1,10,10,8,8\n2,900,10,8,8\n")
    config = tmp_path / "ingest.toml"
    config.write_text("frame_rate = 3\n")
    zconfig = tmp_path / "zenoh.json5"
    zconfig.write_text("{ mode: ")
    subst = {"VIDEO": str(scene / "video.mp4"), "BADSEEDS": str(bad_seeds),
             "CONFIG": str(config), "ZCONFIG": str(zconfig)}
    args = [subst.get(a, a) for a in extra]
    if "--stream" not in args:
        args += ["--stream", "s"]
    code = main(["ingest", *args])
    err = capsys.readouterr().err.strip()
    last = err.splitlines()[-1]
    assert code == 2 and last.startswith("crowdtrack ingest: error: "), err
    assert needle.replace("CONFIG", str(config)) in last, err
    assert "Traceback" not in err


def test_ingest_config_file_is_used(scene, tmp_path, listener):
    session, endpoint = listener
    config = tmp_path / "ingest.toml"
    config.write_text(f'tiles = "1x2"\nmargin = 4\nwindow = 0\nwait = false\nframes = 3\n'
                      f'[zenoh]\nconnect = ["{endpoint}"]\n')
    with declare_subscriber(session, keys.frames_any("cfg"), capacity=64) as sub:
        proc = _crowdtrack("ingest", str(scene / "video.mp4"), "--stream", "cfg",
                           "--config", str(config))
        _, err = proc.communicate(timeout=60)
        msgs = [parse(s.payload.to_bytes()) for s in _drain(sub, 6)]
    assert proc.returncode == 0, err
    assert len(msgs) == 6 and {m.tile for m in msgs} == {0, 1} and msgs[0].margin == 4


def test_ingest_from_an_image_folder_in_process(video_frames, listener, tmp_path):
    import cv2

    from crowdtrack.io.video import open_timed_video

    session, endpoint = listener
    for i, img in enumerate(video_frames[:4]):
        cv2.imwrite(str(tmp_path / f"{i:04d}.png"), img)
    info, frames = open_timed_video(tmp_path)
    assert info.frames == 4 and [t for t, _ in frames] == [0.0, 0.04, 0.08, 0.12]
    with declare_subscriber(session, keys.frames("folder"), capacity=16) as sub:
        assert main(["ingest", str(tmp_path), "--stream", "folder", "--no-wait",
                     "--connect", endpoint]) == 0
        got = [parse(s.payload.to_bytes()) for s in _drain(sub, 4)]
    assert [m.frame for m in got] == [0, 1, 2, 3]
    for m in got:
        np.testing.assert_array_equal(m.pixels(), video_frames[m.frame])


def test_bench_wire_measures_every_encoding(scene, tmp_path, capsys):
    out = tmp_path / "wire.json"
    assert main(["bench", "wire", str(scene / "video.mp4"), "--frames", "2", "--margin", "8",
                 "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert [c["encoding"] for c in r["codec"]] == ["raw", "zlib-1", "zlib-6", "png-1", "png-3",
                                                   "jpeg-90", "jpeg-95"]
    assert all(c["max_abs_error"] == 0 for c in r["codec"] if c["lossless"])
    assert [t["encoding"] for t in r["transport"]] == ["raw", "zlib-1", "zlib-6", "png-1",
                                                       "png-3"]
    assert "put->receive ms" in capsys.readouterr().out


# --------------------------------------------------------------------------- subscribe


def test_subscribe_drops_bad_messages_and_keeps_going(listener, tmp_path):
    session, endpoint = listener
    stream = "sub"
    csv, jsonl = tmp_path / "tracks.csv", tmp_path / "tracks.jsonl"
    with declare_publisher(session, keys.tracks(stream), TRACKS_OFFLINE) as pub:
        proc = _crowdtrack("subscribe", stream, "--connect", endpoint, "--frames", "3",
                           "--csv", str(csv), "--jsonl", str(jsonl), "--timeout", "30")
        try:
            assert poll_until(lambda: pub.matching_status.matching, 20)
            wrong = msgpack.unpackb(_tracks(stream, 0).encode())
            wrong["v"] = 7
            pub.put(b"\xc1 not msgpack")
            pub.put(msgpack.packb(wrong, use_bin_type=True))
            pub.put(_tracks(stream, 0).encode())
            pub.put(b"\x92\x01")  # truncated
            pub.put(Seeds(stream, 0, [1], [1], [1], [1], [1]).encode())  # another kind
            wrong["v"] = 8
            pub.put(msgpack.packb(wrong, use_bin_type=True))
            pub.put(_tracks(stream, 1, n=0).encode())
            pub.put(_tracks(stream, 2).encode())
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 0, err
    lines = out.strip().splitlines()
    assert [ln.split()[1] for ln in lines] == ["0", "1", "2"]
    assert "2 targets (2 active)" in lines[0] and "latency" in lines[0]
    assert err.count("unknown schema version 7 (this build speaks 1)") == 1
    assert "unknown schema version 8" not in err  # logged once per category, then counted
    assert "3 frames received; 5 dropped (1 kind, 2 undecodable, 2 version)" in err
    t = read_tracks(csv)
    assert t.frame.tolist() == [0, 0, 2, 2] and t.state.tolist() == ["active"] * 4
    rows = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert [r["frame"] for r in rows] == [0, 1, 2] and rows[0]["state"] == ["active", "active"]


def test_subscribe_stops_on_sigterm_with_exit_0(listener):
    _, endpoint = listener
    proc = _crowdtrack("subscribe", "quiet", "--connect", endpoint)
    try:
        assert "listening on crowdtrack/quiet/tracks" in proc.stderr.readline()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


# --------------------------------------------------------------------------- PROTOCOL.md client


def _lines(stream) -> queue.Queue:
    q: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [q.put(line) for line in stream], daemon=True).start()
    return q


def test_protocol_client_prints_the_tracks(listener, tmp_path):
    session, endpoint = listener
    text = (ROOT / "docs" / "PROTOCOL.md").read_text(encoding="utf-8")
    code = re.search(r"<!-- client -->\s*```python\n(.*?)```", text, re.S).group(1)
    assert len(code.strip().splitlines()) <= 25
    assert not re.search(r"^\s*(import|from)\s+(numpy|crowdtrack)", code, re.M)
    client = tmp_path / "client.py"
    client.write_text(code)
    stream = "doc"
    proc = subprocess.Popen([sys.executable, "-u", str(client), stream, endpoint],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out = _lines(proc.stdout)
        with declare_publisher(session, keys.tracks(stream), TRACKS_OFFLINE) as pub:
            assert poll_until(lambda: pub.matching_status.matching, 20)
            msg = Tracks(stream, 5, 0.2, ids=[7, 9], x=[10.25, 30.5], y=[11, 12], w=[8, 9],
                         h=[8, 9], score=[0.75, 0.5], state=[1, 2])
            pub.put(msg.encode())
            lines = [out.get(timeout=20) for _ in range(3)]
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert lines[0].startswith("frame 5 t=0.200s 2 targets")
    assert lines[1].split() == ["7", "10.2", "11.0", "8.0x8.0", "0.75", "active"]
    assert lines[2].split() == ["9", "30.5", "12.0", "9.0x9.0", "0.50", "lost"]


# --------------------------------------------------------------------------- router, config


def test_router_joins_clients_and_stops_on_sigterm():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = _crowdtrack("router", "--listen", endpoint)
    try:
        line = proc.stdout.readline()
        assert "crowdtrack router: zid" in line and endpoint in line
        opts = ZenohOptions(mode="client", connect=(endpoint,))
        with open_session(opts) as a, open_session(opts) as b, \
                declare_subscriber(a, "crowdtrack/r/tracks") as sub, \
                declare_publisher(b, "crowdtrack/r/tracks", TRACKS_OFFLINE) as pub:
            assert poll_until(lambda: pub.matching_status.matching, 20)
            pub.put(b"via the router")
            s = _recv(sub, 20)
            assert s is not None and s.payload.to_bytes() == b"via the router"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_zenoh_config_scouting_endpoints_and_files(tmp_path):
    def get(conf, key):
        return json.loads(conf.get_json(key))

    c = zenoh_config(ZenohOptions())
    assert get(c, "scouting/multicast/enabled") is False and get(c, "mode") == "peer"
    assert get(c, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    c = zenoh_config(ZenohOptions(listen=("tcp/127.0.0.1:7000",)))
    assert get(c, "connect/endpoints") == [] and get(c, "listen/endpoints") == [
        "tcp/127.0.0.1:7000"]
    f = tmp_path / "z.json5"
    f.write_text('{ // JSON5\n  mode: "client", scouting: { multicast: { enabled: true } } }')
    c = zenoh_config(ZenohOptions(config_file=f))
    assert get(c, "scouting/multicast/enabled") is True and get(c, "mode") == "client"
    c = zenoh_config(ZenohOptions(config_file=f, mode="peer", connect=("tcp/10.0.0.1:7447",)))
    assert get(c, "mode") == "peer" and get(c, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    assert session_mode(ZenohOptions(config_file=f)) == "client"  # the file's mode
    assert session_mode(ZenohOptions(config_file=f, mode="peer")) == "peer"  # the option's
    f.write_text('{ mode: "peer" }')
    assert get(zenoh_config(ZenohOptions(config_file=f)), "scouting/multicast/enabled") is False
    assert session_mode(ZenohOptions()) == "peer"
    with pytest.raises(InputError, match="no such file"):
        zenoh_config(ZenohOptions(config_file=tmp_path / "missing.json5"))


def test_a_taken_listen_port_is_one_line(listener, capsys):
    _, endpoint = listener
    code = main(["subscribe", "s", "--listen", endpoint, "--timeout", "1"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "cannot open the zenoh session" in err and "Address already in use" \
        in err and "\n" not in err


def test_live_credit_counts_frames_sent_not_source_indices():
    """Live mode drops frames before they go out; the window counts frames in flight, so a
    pipeline that fell behind gets the newest frame as soon as it catches up."""
    from crowdtrack.ingest.readiness import CreditWindow

    credit = CreditWindow("s", 2)
    for f in (0, 1):
        assert credit.allows_live()
        credit.sent(f)
    assert not credit.allows_live()  # two in flight
    credit.saw(0)
    assert credit.allows_live()  # frame 57, say: many source frames were dropped meanwhile
    credit.sent(57)
    assert not credit.allows_live()
    credit.saw(57)
    assert credit.allows_live()


def test_credit_ignores_tracks_of_frames_not_published_yet():
    """A forged Tracks message for frame 10^9 must not open the window: tracks of frames
    ingest has not sent cannot be the merger's (counted, ignored)."""
    from crowdtrack.ingest.readiness import CreditWindow

    credit = CreditWindow("s", 4)
    credit.publishing(0)
    credit.saw(10**9)
    assert credit.seen == -1 and not credit.allows(5)
    assert credit.errors["ahead of ingest"] == 1
    for f in range(5):
        credit.publishing(f)
    credit.saw(1)
    assert credit.seen == 1 and credit.allows(5) and not credit.allows(6)


def test_ports_asked_for_together_are_distinct():
    """``crowdtrack run`` gave two workers one port (55415 twice: the first probe socket
    was closed before the second was asked for) and one worker could never listen."""
    ports = free_ports(64)
    assert len(set(ports)) == 64 and all(p > 0 for p in ports)


def test_ports_are_picked_where_no_outgoing_connection_can_take_them():
    """``crowdtrack run`` gave a worker a port the system had picked from its ephemeral
    range; another peer's outgoing connection then held it, and the worker and each of
    its replacements on that port failed to listen (tests/test_pipeline.py in CI)."""
    import socket

    from crowdtrack.net.session import _ephemeral_start

    start = _ephemeral_start()
    ports = free_ports(16)
    assert len(set(ports)) == 16
    if start > 20016:  # room below it (Linux's default range starts at 32768)
        assert all(p < start for p in ports)
    for p in ports:  # and each can be listened on
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", p))
            s.listen()
