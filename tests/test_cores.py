"""The cores a process may use: its cgroup's CPU quota (v1 and v2), read from files laid
out as the kernel lays them out, and the threads ``compute.threads = 0`` resolves to."""

import math
import os
import subprocess
import sys
import textwrap

import pytest

from crowdtrack.cores import CORES_ENV, available_cores, cgroup_cpu_limit
from crowdtrack.tracking.config import TrackerConfig


def _write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_a_v1_quota_caps_the_group_and_the_smallest_over_its_ancestors_wins(tmp_path):
    _write(tmp_path / "cpu" / "hosts" / "cpu.cfs_quota_us", "150000\n")
    _write(tmp_path / "cpu" / "hosts" / "cpu.cfs_period_us", "100000\n")
    _write(tmp_path / "cpu" / "hosts" / "w1" / "cpu.cfs_quota_us", "20000\n")
    _write(tmp_path / "cpu" / "hosts" / "w1" / "cpu.cfs_period_us", "100000\n")
    _write(tmp_path / "cpu" / "cpu.cfs_quota_us", "-1\n")  # the root: no cap
    _write(tmp_path / "cpu" / "cpu.cfs_period_us", "100000\n")
    lines = "12:cpuacct:/hosts/w1\n11:cpu:/hosts/w1\n1:name=systemd:/\n"
    assert cgroup_cpu_limit(lines, tmp_path) == pytest.approx(0.2)
    assert cgroup_cpu_limit("11:cpu:/hosts\n", tmp_path) == pytest.approx(1.5)
    assert cgroup_cpu_limit("11:cpu:/\n", tmp_path) is None


def test_a_v2_cpu_max_caps_the_group_and_max_means_none(tmp_path):
    _write(tmp_path / "pod" / "cpu.max", "max 100000\n")
    _write(tmp_path / "pod" / "c1" / "cpu.max", "250000 100000\n")
    assert cgroup_cpu_limit("0::/pod/c1\n", tmp_path) == pytest.approx(2.5)
    assert cgroup_cpu_limit("0::/pod\n", tmp_path) is None
    # a hybrid machine mounts the v2 hierarchy at unified/
    _write(tmp_path / "unified" / "x" / "cpu.max", "50000 100000\n")
    assert cgroup_cpu_limit("0::/x\n", tmp_path) == pytest.approx(0.5)


def test_no_cgroup_files_mean_no_cap(tmp_path):
    assert cgroup_cpu_limit("", tmp_path) is None
    assert cgroup_cpu_limit("garbage\n3:cpu:/nowhere\n", tmp_path) is None


def _cores_in_child(env_value):
    env = {k: v for k, v in os.environ.items() if k != CORES_ENV}
    if env_value is not None:
        env[CORES_ENV] = env_value
    return subprocess.run([sys.executable, "-c", "from crowdtrack.cores import available_cores;"
                           " print(available_cores())"], env=env, capture_output=True,
                          text=True, timeout=60)


def test_the_cores_variable_caps_the_count_and_a_bad_one_is_refused():
    assert _cores_in_child("1").stdout.strip() == "1"
    assert int(_cores_in_child("4096").stdout) == int(_cores_in_child(None).stdout)
    bad = _cores_in_child("half")
    assert bad.returncode != 0 and "CROWDTRACK_CORES='half'" in bad.stderr


def test_threads_zero_resolves_to_the_cores_the_process_may_use():
    cores = available_cores()
    assert 1 <= cores <= (os.cpu_count() or 1)
    limit = cgroup_cpu_limit()
    if limit is not None:
        assert cores <= math.ceil(limit)
    assert TrackerConfig().compute.thread_count() == cores
    assert TrackerConfig.model_validate({"compute": {"threads": 3}}).compute.thread_count() == 3


@pytest.mark.skipif(os.geteuid() != 0 or not os.path.isdir("/sys/fs/cgroup/cpu")
                    and not os.path.isfile("/sys/fs/cgroup/cgroup.controllers"),
                    reason="needs root and a cgroup cpu controller")
def test_a_process_in_a_capped_cgroup_gets_one_thread(tmp_path):
    """An emulated host capped at 0.2 cores (as in bench scale): a process started on it
    resolves ``threads = 0`` to 1, as on a real host of one core."""
    from crowdtrack.bench.hosts import EmulatedHosts, unavailable

    if unavailable():
        pytest.skip(unavailable())
    code = textwrap.dedent("""
        from crowdtrack.tracking.config import TrackerConfig
        print(TrackerConfig().compute.thread_count())
    """)
    with EmulatedHosts(["h"], cpu=0.2) as hosts:
        out = hosts.popen("h", [sys.executable, "-c", code], stdout=subprocess.PIPE,
                          text=True)
        text, _ = out.communicate(timeout=120)
    assert out.returncode == 0
    assert text.strip() == "1"


def test_a_tracker_sizes_opencv_s_pool_to_its_threads():
    """OpenCV counts the machine's cores; a tracker gives its pool the process's own
    (``compute.threads``, 0: the cores it may use). On a host of one core that is no pool
    at all: no second thread spinning on sched_yield between OpenCV's calls."""
    code = textwrap.dedent("""
        import sys
        import cv2
        import numpy as np
        from crowdtrack.io.tables import Seeds
        from crowdtrack.tracking.config import TrackerConfig
        from crowdtrack.tracking.tracker import Tracker

        seeds = Seeds(ids=np.array([0]), xy=np.array([[40.0, 40.0]]),
                      wh=np.full((1, 2), 12.0))
        frame = np.zeros((80, 80, 3), np.uint8)
        for threads in map(int, sys.argv[1:]):
            config = TrackerConfig.model_validate({"compute": {"threads": threads}})
            Tracker(seeds, frame, config)
            print(cv2.getNumThreads())
    """)
    env = {k: v for k, v in os.environ.items() if k != CORES_ENV}
    env[CORES_ENV] = "1"
    out = subprocess.run([sys.executable, "-c", code, "3", "0", "2"], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["3", "1", "2"]  # 0: the one core CROWDTRACK_CORES gives
