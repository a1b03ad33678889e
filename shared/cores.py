"""How many cores this process may use: its CPU affinity and its cgroup's CPU quota.

``os.cpu_count()`` counts the machine's cores. A process in a container (a Kubernetes
pod with a CPU limit) or on an emulated host of ``crowdtrack bench scale`` may run on
fewer: its cgroup caps it at ``quota / period`` cores. Thread pools sized by the
machine's count then only add hand-overs between threads that share the same slice.
OpenCV's own pool is one of them (:func:`size_opencv`): it counts the machine's cores,
and its threads spin on ``sched_yield`` after each parallel call before they sleep.
"""

from __future__ import annotations

import functools
import math
import os
from pathlib import Path

from crowdtrack.errors import CrowdtrackError

__all__ = ["CORES_ENV", "available_cores", "cgroup_cpu_limit", "size_opencv", "whole_cores"]

_ROOT = Path("/sys/fs/cgroup")


def _v2_limit(directory: Path) -> float | None:
    """cgroup v2 ``cpu.max`` (``"max 100000"`` or ``"20000 100000"``) of one group."""
    try:
        quota, period = (directory / "cpu.max").read_text().split()[:2]
        if quota == "max":
            return None
        q, p = int(quota), int(period)
    except (OSError, ValueError):
        return None
    return None if q <= 0 or p <= 0 else q / p


def _v1_limit(directory: Path) -> float | None:
    """cgroup v1 ``cpu.cfs_quota_us`` over ``cpu.cfs_period_us`` of one group."""
    try:
        quota = int((directory / "cpu.cfs_quota_us").read_text())
        period = int((directory / "cpu.cfs_period_us").read_text())
    except (OSError, ValueError):
        return None
    return None if quota <= 0 or period <= 0 else quota / period


def _ancestors(root: Path, path: str) -> list[Path]:
    """The group at ``path`` under ``root`` and every group above it (each may cap it)."""
    parts = [p for p in path.split("/") if p]
    return [root.joinpath(*parts[:k]) for k in range(len(parts), -1, -1)]


def cgroup_cpu_limit(proc_cgroup: str | None = None, root: Path = _ROOT) -> float | None:
    """Cores this process's cgroups allow (the smallest quota over its groups and their
    ancestors, v1 ``cpu`` controller or v2), None when none caps it. ``proc_cgroup``:
    the text of ``/proc/self/cgroup`` (read when not given)."""
    if proc_cgroup is None:
        try:
            proc_cgroup = Path("/proc/self/cgroup").read_text()
        except OSError:
            return None
    limits = []
    for line in proc_cgroup.splitlines():
        fields = line.split(":", 2)
        if len(fields) != 3:
            continue
        _, controllers, path = fields
        if controllers == "":  # v2: one hierarchy, mounted at the root or at unified/
            for base in (root, root / "unified"):
                limits += [v for d in _ancestors(base, path) if (v := _v2_limit(d))]
        elif "cpu" in controllers.split(","):
            for name in dict.fromkeys((controllers, "cpu", "cpu,cpuacct")):  # each once
                limits += [v for d in _ancestors(root / name, path) if (v := _v1_limit(d))]
    return min(limits) if limits else None


def whole_cores(limit: float) -> int:
    """A CPU quota of ``limit`` cores as whole cores: rounded up, at least 1."""
    return max(1, math.ceil(limit - 1e-9))


#: environment variable: the cores of this host, where its cgroup cannot be read (an
#: emulated host of ``bench scale``: ``ip netns exec`` mounts a fresh /sys, without the
#: cgroup files); a whole number >= 1
CORES_ENV = "CROWDTRACK_CORES"


@functools.cache
def available_cores() -> int:
    """Cores this process may use: those its affinity allows, capped by its cgroup's CPU
    quota rounded up and by :data:`CORES_ENV` if set (at least 1). Read once per
    process."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    given = os.environ.get(CORES_ENV, "").strip()
    if given:
        if not given.isdigit() or int(given) < 1:
            raise CrowdtrackError(f"{CORES_ENV}={given!r}: give a whole number of cores >= 1, "
                                  "or unset it")
        cores = min(cores, int(given))
    limit = cgroup_cpu_limit()
    if limit is not None:
        cores = min(cores, whole_cores(limit))
    return max(1, cores)


def size_opencv(threads: int) -> None:
    """Size OpenCV's thread pool to ``threads`` (1: OpenCV runs on the calling thread).

    OpenCV sizes its pool by the machine's cores, not the process's quota. On a host of
    0.2 cores (``bench scale``) its second thread bought no speed: it shared the one
    quota, and after each parallel call it spun on ``sched_yield`` before it slept, which
    on a busy machine hands the core to another process on every call. At 8 emulated
    hosts that was about a fifth of the workers' CPU (docs/PIPELINE.md, "Session 17").
    The pixels OpenCV computes are the same with any count."""
    import cv2

    if threads < 1:
        raise CrowdtrackError(f"size_opencv: threads {threads}: give 1 or more")
    if cv2.getNumThreads() != threads:
        cv2.setNumThreads(threads)
