"""Emulated hosts (crowdtrack.bench.hosts) for real: network namespaces on a bridge, their
isolation, a cut and a heal, CPU quotas read back, clean-up on exit, on SIGTERM and after
SIGKILL; and ``crowdtrack bench scale`` end to end on two worker hosts (issue 14 item 1).
Needs root, ip/tc/bridge and a CPU cgroup; skipped elsewhere."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from crowdtrack.bench.hosts import EmulatedHosts, Link, remove_stale, unavailable
from crowdtrack.bench.procs import wait_for_line
from crowdtrack.io.tables import read_tracks
from crowdtrack.net.session import poll_until

pytestmark = pytest.mark.skipif(unavailable() is not None, reason=str(unavailable()))

SERVER = """
import socket
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("0.0.0.0", 9000))
s.listen()
print("listening", flush=True)
while True:
    c, _ = s.accept()
    c.sendall(b"hi")
    c.close()
"""
CLIENT = """
import socket, sys
try:
    s = socket.create_connection((sys.argv[1], 9000), timeout=float(sys.argv[2]))
    print(s.recv(2).decode())
except OSError as e:
    print(type(e).__name__)
"""


def _namespaces(tag: str) -> list[str]:
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.startswith(tag)]


def _ask(hosts: EmulatedHosts, on: str, address: str, timeout: float = 2.0) -> str:
    p = hosts.popen(on, [sys.executable, "-c", CLIENT, address, str(timeout)],
                    stdout=subprocess.PIPE, text=True)
    return p.communicate(timeout=60)[0].strip()


def _serve(hosts: EmulatedHosts, on: str) -> subprocess.Popen:
    p = hosts.popen(on, [sys.executable, "-u", "-c", SERVER], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "listening"
    return p


def test_hosts_reach_each_other_only_by_address_and_a_cut_heals():
    with EmulatedHosts(["a", "b"], link=Link(delay_ms=0.5, rate_mbit=100)) as h:
        tag = h.tag
        assert sorted(_namespaces(tag)) == sorted([h.netns("a"), h.netns("b"),
                                                   f"{tag}-switch"])
        _serve(h, "b")
        assert _ask(h, "a", h.address("b")) == "hi"
        # b's server is not on a's loopback: each host has its own
        assert _ask(h, "a", "127.0.0.1") == "ConnectionRefusedError"
        received, sent = h.traffic("a")
        assert received > 0 and sent > 0
        h.cut("b")
        assert _ask(h, "a", h.address("b"), 1.0) in ("TimeoutError", "timeout")
        h.heal("b")
        assert _ask(h, "a", h.address("b")) == "hi"
        assert h.shaping in ("netem", "tbf")
    assert _namespaces(tag) == []


def test_cpu_quota_is_set_and_use_is_read_back():
    with EmulatedHosts(["slow", "free"], cpu={"slow": 0.25, "free": None}) as h:
        busy = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.3: pass"
        assert h.popen("slow", [sys.executable, "-c", busy]).wait(120) == 0
        assert h.cpu_seconds("slow") >= 0.3
        assert h.cpu_seconds("free") == 0.0
        cg = Path("/sys/fs/cgroup")
        if (cg / "cgroup.controllers").is_file():
            assert (cg / h.netns("slow") / "cpu.max").read_text().split() == ["25000", "100000"]
            assert (cg / h.netns("free") / "cpu.max").read_text().split()[0] == "max"
        else:
            assert (cg / "cpu" / h.netns("slow") / "cpu.cfs_quota_us").read_text().strip() == \
                "25000"
            assert (cg / "cpu" / h.netns("free") / "cpu.cfs_quota_us").read_text().strip() == "-1"


def test_a_weighted_host_runs_first_when_hosts_compete_for_a_core():
    # both busy over the same 1.5 s of wall time on the same one core: the host of weight
    # 10 gets about 10/11 of it, the other about 1/11 (bench scale's services against
    # workers). The window is one for both (CLOCK_MONOTONIC is the machine's, in every
    # namespace), so a process that starts late gets no time of its own at the end
    with EmulatedHosts(["heavy", "light"], weight={"heavy": 10.0}) as h:
        start = time.monotonic() + 1.0  # after both interpreters are up, on a busy machine
        busy = ("import os, time\nos.sched_setaffinity(0, {0})\n"
                f"t = {start!r}\ntime.sleep(max(t - time.monotonic(), 0))\n"
                "while time.monotonic() - t < 1.5: pass")
        procs = [h.popen(n, [sys.executable, "-c", busy]) for n in ("heavy", "light")]
        assert [p.wait(120) for p in procs] == [0, 0]
        heavy, light = h.cpu_seconds("heavy"), h.cpu_seconds("light")
        assert heavy > 3.0 * light, (heavy, light)
        cg = Path("/sys/fs/cgroup")
        if (cg / "cgroup.controllers").is_file():
            assert (cg / h.netns("heavy") / "cpu.weight").read_text().strip() == "1000"
            assert (cg / h.netns("light") / "cpu.weight").read_text().strip() == "100"
        else:
            assert (cg / "cpu" / h.netns("heavy") / "cpu.shares").read_text().strip() == "10240"
            assert (cg / "cpu" / h.netns("light") / "cpu.shares").read_text().strip() == "1024"


SCHED = """
import os, re, threading
def report():
    m = re.search(r"^se\\.slice\\s*:\\s*(\\d+)", open("/proc/thread-self/sched").read(), re.M)
    print(os.sched_getscheduler(0), m.group(1) if m else 0, flush=True)  # real time: none
report()
t = threading.Thread(target=report)  # a thread started later runs as its process does
t.start()
t.join()
"""


def test_a_host_s_slice_and_real_time_priority_reach_its_threads():
    # the worker hosts of bench scale --worker-slice-ms run in slices this long; the
    # services with --services-realtime at SCHED_FIFO, every host with --batch at
    # SCHED_BATCH (with a slice too: both); all inherited by every thread
    with EmulatedHosts(["sliced", "fast", "plain", "batch", "both"],
                       slice_ms={"sliced": 20.0, "both": 20.0}, realtime=["fast"],
                       batch=["batch", "both"]) as h:
        got = {}
        for n in ("sliced", "fast", "plain", "batch", "both"):
            p = h.popen(n, [sys.executable, "-c", SCHED], stdout=subprocess.PIPE, text=True)
            out, _ = p.communicate(timeout=120)
            assert p.returncode == 0, out
            got[n] = [tuple(int(v) for v in line.split()) for line in out.splitlines()]
        if h.scheduling["sliced"].endswith("ms") and "refused" not in h.scheduling["sliced"]:
            assert got["sliced"] == [(os.SCHED_OTHER, 20_000_000)] * 2
            assert h.scheduling["sliced"] == "slice 20 ms"
        else:  # a kernel before 6.12 keeps its own slice, and the bench says so
            assert "refused" in h.scheduling["sliced"] or "unknown" in h.scheduling["sliced"]
        if h.scheduling["fast"] == "realtime":
            assert [policy for policy, _ in got["fast"]] == [os.SCHED_FIFO] * 2
        assert h.scheduling["batch"] == "batch"
        assert got["batch"] == [(os.SCHED_BATCH, got["plain"][0][1])] * 2
        if h.scheduling["sliced"] == "slice 20 ms":
            assert h.scheduling["both"] == "batch, slice 20 ms"
            assert got["both"] == [(os.SCHED_BATCH, 20_000_000)] * 2
        assert [policy for policy, _ in got["plain"]] == [os.SCHED_OTHER] * 2
        assert got["plain"][0][1] != 20_000_000
        assert "plain" not in h.scheduling


def test_kept_awake_cores_yield_to_a_host_at_once():
    """bench scale --keep-awake: an idle-class busy loop on each core, in a cgroup of its
    own, that a host's process takes the core from: pinned to core 0 beside the loop, a
    host busy for a second of wall time gets (nearly) all of it."""
    with EmulatedHosts(["busy"], awake=True) as h:
        spinners = list(h._spinners)
        assert len(spinners) == len(os.sched_getaffinity(0))
        assert poll_until(lambda: all(os.sched_getscheduler(p.pid) == os.SCHED_IDLE
                                      for p in spinners), 10)
        assert sorted(next(iter(os.sched_getaffinity(p.pid))) for p in spinners) == sorted(
            os.sched_getaffinity(0))
        busy = ("import os, time\nos.sched_setaffinity(0, {0})\nt = time.monotonic()\n"
                "while time.monotonic() - t < 1.0: pass")
        assert h.popen("busy", [sys.executable, "-c", busy]).wait(120) == 0
        assert h.cpu_seconds("busy") > 0.8  # the loop on core 0 did not take its share
        assert all(p.poll() is None for p in spinners)
    assert all(p.poll() is not None for p in spinners)
    roots = [Path("/sys/fs/cgroup"), Path("/sys/fs/cgroup/cpu"), Path("/sys/fs/cgroup/cpuacct")]
    assert not [d for r in roots if r.is_dir() for d in r.glob(f"{h.tag}-*")]


MAKER = """
import sys, time
from crowdtrack.bench.hosts import EmulatedHosts
with EmulatedHosts(["x", "y"], awake=True) as h:
    h.popen("x", [sys.executable, "-c", "import time; time.sleep(600)"])
    print(h.tag, flush=True)
    time.sleep(600)
"""


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL])
def test_a_stopped_maker_leaves_nothing_behind(how):
    p = subprocess.Popen([sys.executable, "-c", MAKER], stdout=subprocess.PIPE, text=True)
    tag = p.stdout.readline().strip()
    assert tag and len(_namespaces(tag)) == 3
    p.send_signal(how)
    p.wait(60)
    if how == signal.SIGKILL:  # nothing could clean up: the next maker does
        assert len(_namespaces(tag)) == 3
        assert sorted(remove_stale()) == sorted(f"{tag}-{n}" for n in ("x", "y", "switch"))
    assert _namespaces(tag) == []
    roots = [Path("/sys/fs/cgroup"), Path("/sys/fs/cgroup/cpu"), Path("/sys/fs/cgroup/cpuacct")]
    assert not [d for r in roots if r.is_dir() for d in r.glob(f"{tag}-*")]


def test_bad_arguments_name_the_problem():
    from crowdtrack.errors import CrowdtrackError

    with pytest.raises(CrowdtrackError, match="host name"):
        EmulatedHosts(["bad name"])
    with pytest.raises(CrowdtrackError, match="cores"):
        EmulatedHosts(["a"], cpu=0.0)
    with pytest.raises(CrowdtrackError, match="weight of a"):
        EmulatedHosts(["a"], weight={"a": 0.0})
    with pytest.raises(CrowdtrackError, match="slice_ms of a"):
        EmulatedHosts(["a"], slice_ms=500.0)
    with pytest.raises(CrowdtrackError, match="unknown hosts"):
        EmulatedHosts(["a"], realtime=["b"])
    with pytest.raises(CrowdtrackError, match="batch names unknown hosts"):
        EmulatedHosts(["a"], batch=["b"])
    with pytest.raises(CrowdtrackError, match="both realtime and batch"):
        EmulatedHosts(["a"], realtime=["a"], batch=["a"])
    with pytest.raises(CrowdtrackError, match="delay"):
        Link(delay_ms=-1)


@pytest.mark.slow
def test_bench_scale_on_two_worker_hosts_equals_one_process(tmp_path):
    out = tmp_path / "scale.json"
    p = subprocess.run(
        [sys.executable, "-m", "crowdtrack", "bench", "scale", "--people", "120", "--hosts",
         "1,2", "--frames", "6", "--size", "768x480", "--cpu", "0.5", "--json", str(out),
         "--plot", str(tmp_path / "scale.png"), "--repeat", "2"],
        capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "efficiency" in p.stdout and "worker hosts" in p.stdout
    runs = json.loads(out.read_text())["runs"]
    assert [r["workers"] for r in runs] == [1, 2]
    for r in runs:
        assert r["frames"] == 6 and r["fps"] > 0
        # two rounds each; the row is one of them (the lower median of two)
        assert len(r["rounds_fps"]) == 2 and r["fps"] == min(r["rounds_fps"])
        # tiles cut where each holds about as many people: 1x2 with its cut
        assert r["tiles"] == "1x1" if r["workers"] == 1 else r["tiles"].startswith("1x2@x=")
        # the same tracks as crowdtrack track
        assert r["equivalence"]["within_half_px"] == 1.0
        assert r["equivalence"]["only_reference"] == r["equivalence"]["only_pipeline"] == 0
        # the frames crossed the emulated links (a 768x480 crop is over 100 kB in any
        # encoding ingest has), not shared memory
        assert min(r["bytes_per_frame"][f"worker{w}"] for w in range(r["workers"])) > 1e5
        assert set(r["cpu_cores"]) == {"router", "ingest", "merger",
                                       *[f"worker{w}" for w in range(r["workers"])]}
    assert runs[0]["efficiency"] == 1.0
    for r in runs:  # then paced at 0.9 of the rate reached, again while not sustained
        tries = r["paced_tries"]
        assert 1 <= len(tries) <= 3 and r["paced"] == tries[-1]
        assert tries[0]["rate"] == pytest.approx(0.9 * r["fps"])
        for before, after in zip(tries[:-1], tries[1:], strict=True):
            assert not before["sustained"]
            assert after["rate"] == pytest.approx(0.9 * before["fps"])
        for t in tries:  # kept up: its latency did not grow by half a frame interval
            assert t["sustained"] == (t["latency_last_ms"]
                                      <= t["latency_first_ms"] + 500.0 / t["rate"])
            assert t["equivalence"]["within_half_px"] == 1.0
            assert t["latency_p50_frames"] > 0
    assert (tmp_path / "scale.png").stat().st_size > 0
    # bench scale removed its hosts before exiting
    assert not [n for n in _namespaces("ctb") if n.split("-")[0] == f"ctb{p.pid}"]


READER = """
import sys, zenoh
from crowdtrack.wire.messages import parse
def on(sample):
    m = parse(bytes(sample.payload))
    live = sorted(int(i) for i, s in zip(m.ids, m.state) if s != 3)
    print(m.frame, ",".join(map(str, live)), flush=True)
with zenoh.open(zenoh.Config.from_file(sys.argv[1])) as s:
    sub = s.declare_subscriber(sys.argv[2], on)
    print("ready", flush=True)
    sys.stdin.read()  # until the test closes our stdin
"""


def _reader(hosts: EmulatedHosts, on: str, config: Path, key: str
            ) -> tuple[subprocess.Popen, list[tuple[int, set[int]]]]:
    """A subscriber to ``key`` on host ``on``: the process (close its stdin to stop it)
    and the list it fills, in arrival order, with each Tracks message's frame and live
    ids."""
    reader = hosts.popen(on, [sys.executable, "-u", "-c", READER, str(config), key],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert reader.stdout.readline().strip() == "ready"
    got: list[tuple[int, set[int]]] = []

    def read() -> None:
        for line in reader.stdout:
            f, _, ids = line.strip().partition(" ")
            got.append((int(f), {int(i) for i in ids.split(",") if i}))

    threading.Thread(target=read, daemon=True).start()
    return reader, got


INTRUDER = """
import sys, zenoh
for path in sys.argv[1:]:
    try:
        zenoh.open(zenoh.Config.from_file(path)).close()
        print("opened", flush=True)
    except zenoh.ZError:
        print("refused", flush=True)
"""
FORGER = """
import sys, time, numpy as np, zenoh
from crowdtrack.wire.messages import Frame, Seeds, Tracks
frame = int(sys.argv[2])
with zenoh.open(zenoh.Config.from_file(sys.argv[1])) as s:
    tracks = Tracks(stream="acl", frame=frame, ts=0.0, ids=[999_999], x=[5.0], y=[5.0],
                    w=[12.0], h=[12.0], score=[1.0], state=[1]).encode()
    for _ in range(5):
        s.put("crowdtrack/acl/tracks", tracks)
        s.put("crowdtrack/acl/seeds", Seeds("acl", frame + 1, [999_998], [50.0], [50.0],
                                            [12.0], [12.0]).encode())
        s.put("crowdtrack/acl/frames/0", Frame.from_image(
            "acl", frame, 0.0, np.zeros((400, 640, 3), np.uint8), width=640, height=400,
            tile=0, grid=(1, 1), margin=200).encode())
        time.sleep(0.05)
print("forged", flush=True)
"""


@pytest.mark.slow
def test_tls_and_access_control_hold_across_hosts(tmp_path):
    """deploy/'s router configuration on its own host; each service on its own with its
    credentials (issue 14 item 6). From a further host, clients without credentials,
    with a wrong password or without TLS cannot open a session, so they can neither read
    tracks nor publish frames or seeds; an authenticated reader gets every frame, and
    what it forges reaches nobody."""
    from acl import USERS, client_config, make_certs, router_config

    names = ["router", "ingest", "merger", "worker", "viewer", "intruder"]
    with EmulatedHosts(names) as h:
        ip, port = h.address("router"), 7447
        make_certs(tmp_path, (ip,))
        conf = {u: client_config(tmp_path, ip, port, u, shared_memory=False) for u in USERS}
        bad = [client_config(tmp_path, ip, port, None), client_config(tmp_path, ip, port,
               "viewer", "nope"), client_config(tmp_path, ip, port, "viewer", tls=False)]
        scene = tmp_path / "scene"
        r = subprocess.run([sys.executable, "-m", "crowdtrack", "synth", "concourse", "--out",
                            str(scene), "--frames", "20", "--size", "640x400", "--target-size",
                            "12", "--people", "40"], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        py = [sys.executable, "-P", "-m", "crowdtrack"]
        logs = {n: (tmp_path / f"{n}.log").open("w") for n in ("router", "ingest", "merger",
                                                                "tracker")}
        router = h.popen("router", [*py, "router", "--zenoh-config", str(router_config(
            tmp_path, f"tls/{ip}:{port}"))], stdout=logs["router"], stderr=subprocess.STDOUT)
        wait_for_line(tmp_path / "router.log", "listening on", router, 120.0)
        tried = h.popen("intruder", [sys.executable, "-c", INTRUDER, *map(str, bad)],
                        stdout=subprocess.PIPE, text=True).communicate(timeout=120)[0]
        assert tried.split() == ["refused"] * 3, tried
        reader, got = _reader(h, "viewer", conf["viewer"], "crowdtrack/acl/tracks")

        def seen() -> set[int]:
            return {f for f, _ in got}

        tiles = ["--stream", "acl", "--tiles", "1x1"]
        h.popen("merger", [*py, "merger", *tiles, "--out", str(tmp_path / "out.csv"),
                           "--zenoh-config", str(conf["merger"])], stdout=logs["merger"],
                stderr=subprocess.STDOUT)
        tracker = h.popen("worker", [*py, "tracker", *tiles, "--tile", "0", "--zenoh-config",
                                     str(conf["tracker"])], stdout=logs["tracker"],
                          stderr=subprocess.STDOUT)
        ingest = h.popen("ingest", [*py, "ingest", str(scene / "video.mp4"), *tiles,
                                    "--seeds", str(scene / "seeds.csv"), "--margin", "200",
                                    "--rate", "10", "--zenoh-config", str(conf["ingest"])],
                         stdout=logs["ingest"], stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 180
        while len(seen()) < 3:
            assert ingest.poll() is None and time.monotonic() < deadline, \
                (tmp_path / "ingest.log").read_text()
            time.sleep(0.05)
        forged = h.popen("viewer", [sys.executable, "-c", FORGER, str(conf["viewer"]),
                                    str(max(seen()) + 1)], stdout=subprocess.PIPE, text=True)
        assert forged.communicate(timeout=120)[0].strip() == "forged"
        assert ingest.wait(180) == 0, (tmp_path / "ingest.log").read_text()
        deadline = time.monotonic() + 60
        while 19 not in seen() and time.monotonic() < deadline:
            time.sleep(0.05)
        reader.stdin.close()
        h.terminate()  # the merger writes out.csv on its way out
        assert tracker.returncode == 0 and router.returncode == 0
        for f in logs.values():
            f.close()
    assert sorted(seen()) == list(range(20)), sorted(seen())  # the reader got every frame
    assert not any(999_999 in ids for _, ids in got)  # no forged tracks reached it
    out = read_tracks(tmp_path / "out.csv")
    assert 999_998 not in out.ids.tolist() and 999_999 not in out.ids.tolist()
    assert "dropped: none" in (tmp_path / "tracker.log").read_text()


@pytest.mark.slow
def test_the_stream_survives_a_dead_worker_host_and_a_cut_one(tmp_path):
    """Across emulated hosts (issue 14 item 5): worker1's host dies (every process killed)
    mid-stream, and later worker0's host is cut off for 2 s and healed. A spare on a third
    host takes worker1's tile. The stream goes on to the last frame; every frame arrives
    once and in order; the people of the first frame are all there at the last; no tile
    goes unanswered for more than 5 frames."""
    names = ["router", "ingest", "merger", "worker0", "worker1", "spare", "viewer"]
    frames = 60
    with EmulatedHosts(names) as h:
        endpoint = f"tcp/{h.address('router')}:7447"
        zconf = tmp_path / "host.json5"
        zconf.write_text('{ mode: "client", connect: { endpoints: ["' + endpoint + '"] }, '
                         'scouting: { multicast: { enabled: false } }, '
                         'transport: { shared_memory: { enabled: false } } }\n')
        rconf = tmp_path / "router.json5"
        rconf.write_text('{ scouting: { multicast: { enabled: false } }, '
                         'transport: { shared_memory: { enabled: false } } }\n')
        scene = tmp_path / "scene"
        r = subprocess.run([sys.executable, "-m", "crowdtrack", "synth", "concourse", "--out",
                            str(scene), "--frames", str(frames), "--size", "640x400",
                            "--target-size", "12", "--people", "40"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        py = [sys.executable, "-P", "-m", "crowdtrack"]
        z = ["--zenoh-config", str(zconf)]
        logs = {n: (tmp_path / f"{n}.log").open("w") for n in names}

        def start(host: str, args: list[str]) -> subprocess.Popen:
            return h.popen(host, [*py, *args], stdout=logs[host], stderr=subprocess.STDOUT)

        router = start("router", ["router", "--listen", endpoint, "--zenoh-config", str(rconf)])
        wait_for_line(tmp_path / "router.log", "listening on", router, 120.0)
        reader, order = _reader(h, "viewer", zconf, "crowdtrack/hosts/tracks")
        tiles = ["--stream", "hosts", "--tiles", "1x2"]
        stats = tmp_path / "merger.json"
        start("merger", ["merger", *tiles, "--stats", str(stats), "--tile-timeout", "30", *z])
        start("worker0", ["tracker", *tiles, "--tile", "0", *z])
        start("worker1", ["tracker", *tiles, "--tile", "1", *z])
        start("spare", ["tracker", *tiles, *z])
        ingest = start("ingest", ["ingest", str(scene / "video.mp4"), *tiles, "--seeds",
                                  str(scene / "seeds.csv"), "--margin", "200", "--rate", "6",
                                  *z])

        def wait_frame(f: int, timeout: float = 180.0) -> None:
            deadline = time.monotonic() + timeout
            while not order or order[-1][0] < f:
                assert ingest.poll() is None and time.monotonic() < deadline, \
                    (tmp_path / "ingest.log").read_text()[-2000:]
                time.sleep(0.02)

        wait_frame(12)
        killed_at = order[-1][0]
        assert h.kill("worker1"), "worker1's host had no process to kill"
        wait_frame(35)
        h.cut("worker0")
        time.sleep(2.0)  # the fault itself: two seconds off the network
        h.heal("worker0")
        assert ingest.wait(300) == 0, (tmp_path / "ingest.log").read_text()[-2000:]
        deadline = time.monotonic() + 60
        while order[-1][0] < frames - 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        reader.stdin.close()
        h.terminate()
        for f in logs.values():
            f.close()
    got = [f for f, _ in order]
    assert got == list(range(frames)), got  # each frame once, in order
    # the people of an undisturbed crowdtrack track at the last frame are all there
    ref = tmp_path / "track.csv"
    r = subprocess.run([sys.executable, "-m", "crowdtrack", "track", str(scene / "video.mp4"),
                        "--seeds", str(scene / "seeds.csv"), "--out", str(ref), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    t = read_tracks(ref)
    theirs = set(t.ids[(t.frame == frames - 1) & (t.state != "ended")].tolist())
    users = {i for i in theirs if i < 1_000_000}
    assert users and users <= order[-1][1], sorted(users - order[-1][1])
    # the spare answers for the dead worker's tile within 5 frames; while the cut host is
    # away the merger waits for it (its tile-timeout is 30 s), so nothing else is missed
    spare = (tmp_path / "spare.log").read_text()
    took = re.search(r"frame (\d+): took over tile 1 \((\d+) targets", spare)
    assert took, spare[-2000:]
    assert int(took.group(1)) - killed_at <= 5, (killed_at, took.group(0))
    s = json.loads(stats.read_text())
    assert s["missing_answers"] <= 5 * int(took.group(2)), s
