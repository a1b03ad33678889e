"""Emulated hosts (crowdtrack.bench.hosts) for real: network namespaces on a bridge, their
isolation, a cut and a heal, CPU quotas read back, clean-up on exit, on SIGTERM and after
SIGKILL; and ``crowdtrack bench scale`` end to end on two worker hosts (issue 14 item 1).
Needs root, ip/tc/bridge and a CPU cgroup; skipped elsewhere."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from crowdtrack.bench.hosts import EmulatedHosts, Link, remove_stale, unavailable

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


MAKER = """
import sys, time
from crowdtrack.bench.hosts import EmulatedHosts
with EmulatedHosts(["x", "y"]) as h:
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
    with pytest.raises(CrowdtrackError, match="delay"):
        Link(delay_ms=-1)


@pytest.mark.slow
def test_bench_scale_on_two_worker_hosts_equals_one_process(tmp_path):
    out = tmp_path / "scale.json"
    p = subprocess.run(
        [sys.executable, "-m", "crowdtrack", "bench", "scale", "--people", "120", "--hosts",
         "1,2", "--frames", "6", "--size", "768x480", "--cpu", "0.5", "--json", str(out),
         "--plot", str(tmp_path / "scale.png")],
        capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "efficiency" in p.stdout and "worker hosts" in p.stdout
    runs = json.loads(out.read_text())["runs"]
    assert [r["workers"] for r in runs] == [1, 2]
    for r in runs:
        assert r["frames"] == 6 and r["fps"] > 0
        # the same tracks as crowdtrack track
        assert r["equivalence"]["within_half_px"] == 1.0
        assert r["equivalence"]["only_reference"] == r["equivalence"]["only_pipeline"] == 0
        # the frames crossed the emulated links (a 768x480 crop is over 100 kB in any
        # encoding ingest has), not shared memory
        assert min(r["bytes_per_frame"][f"worker{w}"] for w in range(r["workers"])) > 1e5
        assert set(r["cpu_cores"]) == {"router", "ingest", "merger",
                                       *[f"worker{w}" for w in range(r["workers"])]}
    assert runs[0]["efficiency"] == 1.0
    assert (tmp_path / "scale.png").stat().st_size > 0
    # bench scale removed its hosts before exiting
    assert not [n for n in _namespaces("ctb") if n.split("-")[0] == f"ctb{p.pid}"]
