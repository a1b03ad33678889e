"""Hosts emulated on this machine: network namespaces on one bridge, shaped links, CPU quotas.

Each host is its own network namespace with one interface, ``eth0``, joined by a veth
pair to a bridge that lives in a namespace of its own (the "switch"), so nothing is
added to the machine's own namespace. Each host's address is ``10.<net>.0.<k>`` (its own
address only: no route leaves the bridge). Every link is shaped on both ends with ``tc
netem`` (``delay`` each way and ``rate``) where the kernel has it; a kernel without
``sch_netem`` (this project's CI machines: no modules, not built in) gets the rate alone,
from ``tbf``, and :attr:`EmulatedHosts.shaping` says so. :meth:`EmulatedHosts.cut` takes
a host off the bridge (its port disabled: every packet dropped, the link still up, as a
cut cable behind a switch) and :meth:`EmulatedHosts.heal` puts it back. Each host's
processes run in a CPU cgroup capped at its quota (cgroup v2 ``cpu.max``, or v1
``cpu.cfs_quota_us`` with ``cpuacct`` beside it), so N slow hosts fit in the machine's
real cores, and each host's CPU time is read back from the same cgroup. A host can be
given a larger CPU weight than the others (cgroup v2 ``cpu.weight``, v1 ``cpu.shares``):
when it wants a core it gets one before the hosts of default weight, as a host of its
own would (the benchmark's router, ingest and merger, whose work must not queue behind
the workers' for the machine's real cores).

Root is needed (``ip netns``, ``tc``, cgroups). Everything is named after the pid of the
process that made it, ``ctb<pid>-...``: on exit, and on SIGTERM, SIGINT or SIGHUP
(turned into :class:`KeyboardInterrupt` while the hosts exist, when made on the main
thread), the processes are killed and the namespaces and cgroups removed; a run killed
with SIGKILL leaves them behind, and the next :class:`EmulatedHosts` removes every set
whose maker is gone (:func:`remove_stale`).
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import platform
import re
import shutil
import signal
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from crowdtrack.cores import CORES_ENV, whole_cores
from crowdtrack.errors import CrowdtrackError

__all__ = ["EmulatedHosts", "Link", "remove_stale", "unavailable"]

_PREFIX = "ctb"
_CGROUP = Path("/sys/fs/cgroup")
#: the CPU quotas' period by default, ms (the kernel's own default)
PERIOD_MS = 100.0


@dataclass(frozen=True)
class Link:
    """One host's link to the bridge.

    Attributes:
        delay_ms: one-way delay added on each end, ms (the round trip between two hosts
            is 4x this: out of one host, into the bridge, out of it, into the other).
        rate_mbit: bandwidth of each end, Mbit/s.
    """

    delay_ms: float = 0.5
    rate_mbit: float = 1000.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.delay_ms <= 10_000.0:
            raise CrowdtrackError(f"link delay {self.delay_ms} ms: give 0-10000")
        if not 0.1 <= self.rate_mbit <= 100_000.0:
            raise CrowdtrackError(f"link rate {self.rate_mbit} Mbit/s: give 0.1-100000")

    def netem(self) -> list[str]:
        """The ``tc qdisc ... netem`` arguments of this link."""
        return ["netem", "delay", f"{self.delay_ms:g}ms", "rate", f"{self.rate_mbit:g}mbit"]

    def tbf(self) -> list[str]:
        """The ``tc qdisc ... tbf`` arguments of this link's rate (no delay): a bucket of
        4 ms at the rate (at least 64 KiB), packets queued up to 50 ms."""
        burst = max(65_536, int(self.rate_mbit * 1e6 / 8 * 0.004))
        return ["tbf", "rate", f"{self.rate_mbit:g}mbit", "burst", str(burst),
                "latency", "50ms"]


def unavailable() -> str | None:
    """Why hosts cannot be emulated here (not root, no ``ip``/``tc``, no CPU cgroup), or
    None when they can."""
    if os.geteuid() != 0:
        return "emulated hosts need root (ip netns, tc, cgroups): run as root"
    for tool in ("ip", "tc", "bridge"):
        if shutil.which(tool) is None:
            return f"emulated hosts need {tool} (Debian: apt-get install iproute2)"
    if _cgroup_kind() is None:
        return f"emulated hosts need a CPU cgroup under {_CGROUP} (v2 with cpu, or v1 cpu)"
    return _probe()


@functools.cache
def _probe() -> str | None:
    """Whether a network namespace can be made here (a container may forbid it)."""
    ns = f"{_PREFIX}{os.getpid()}-probe"
    p = _run("ip", "netns", "add", ns, check=False)
    if p.returncode != 0:
        return f"cannot make a network namespace here ({p.stderr.strip()})"
    _run("ip", "netns", "del", ns, check=False)
    return None


def _cgroup_kind() -> str | None:
    if (_CGROUP / "cgroup.controllers").is_file():
        return "v2" if "cpu" in (_CGROUP / "cgroup.controllers").read_text().split() else None
    if (_CGROUP / "cpu" / "cpu.cfs_quota_us").is_file():
        return "v1"
    return None


def _run(*argv: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run(argv, capture_output=True, text=True)
    if check and p.returncode != 0:
        raise CrowdtrackError(f"{' '.join(argv)}: {p.stderr.strip() or p.stdout.strip()}")
    return p


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _cgroup_dirs(kind: str, name: str) -> list[Path]:
    if kind == "v2":
        return [_CGROUP / name]
    return [_CGROUP / ctl / name for ctl in ("cpu", "cpuacct") if (_CGROUP / ctl).is_dir()]


#: a real-time host's most of each core (its cgroup's ``cpu.rt_runtime_us`` over the
#: period, where the kernel groups real-time tasks): a runaway cannot take the machine
RT_SHARE = 0.25


def _slice_setter(ns: int, policy: int = os.SCHED_OTHER) -> Callable[[], int]:
    """A call that sets the calling thread's time slice to ``ns`` (``sched_setattr``
    with ``policy``, ``SCHED_OTHER`` or ``SCHED_BATCH``, and ``sched_runtime``: Linux
    6.12 or later) and returns the syscall's result, 0 when taken. Made before a fork,
    called after it (the child imports and allocates nothing)."""
    import ctypes

    # struct sched_attr: size, policy, flags, nice, priority, runtime, deadline, period,
    # util_min, util_max
    attr = ctypes.create_string_buffer(struct.pack("IIQiIQQQII", 56, policy, 0, 0, 0, ns, 0, 0,
                                                   0, 0), 56)
    number = _SYS_SCHED_SETATTR.get(platform.machine())
    if number is None:
        raise CrowdtrackError(f"a worker slice needs sched_setattr, whose number on "
                              f"{platform.machine()} is not known here (x86_64, aarch64): "
                              "leave the slice at the kernel's")
    syscall = ctypes.CDLL(None, use_errno=True).syscall
    return functools.partial(syscall, number, 0, attr, 0)


_SYS_SCHED_SETATTR = {"x86_64": 314, "aarch64": 274}  # the syscall's number, by machine


def _scheduling(pid: int, realtime: bool, slice_ns: int | None, batch: bool = False) -> str:
    """What process ``pid`` runs with: ``"realtime"``, ``"batch"``, ``"slice N ms"``
    (``"batch, slice N ms"``), or what the kernel kept instead."""
    try:
        if realtime:
            fifo = os.sched_getscheduler(pid) == os.SCHED_FIFO
            return "realtime" if fifo else "realtime refused: the kernel's default"
        if batch:
            took = os.sched_getscheduler(pid) == os.SCHED_BATCH
            policy = "batch" if took else "batch refused: the kernel's default"
            if slice_ns is None:
                return policy
            return f"{policy}, {_scheduling(pid, False, slice_ns)}"
        text = Path(f"/proc/{pid}/sched").read_text()
    except OSError as exc:
        return f"unknown ({exc.strerror})"
    m = re.search(r"^se\.slice\s*:\s*(\d+)", text, re.M)
    if m is None:
        return "slice unknown: this kernel reports none"
    got = int(m.group(1))
    if got != slice_ns:
        return f"slice {slice_ns / 1e6:g} ms refused: the kernel's {got / 1e6:g} ms"
    return f"slice {got / 1e6:g} ms"


def _cgroup_pids(dirs: Sequence[Path]) -> list[int]:
    """The processes in the cgroups ``dirs`` (those that exist)."""
    return sorted({int(p) for d in dirs if d.is_dir()
                   for p in (d / "cgroup.procs").read_text().split()})


def _sigkill(pids) -> None:
    """SIGKILL each of ``pids``; one already gone is no error."""
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(int(pid), signal.SIGKILL)


def _kill_and_remove(dirs: Sequence[Path]) -> None:
    """SIGKILL every process of the cgroups ``dirs`` and remove them (waits up to 5 s)."""
    for d in dirs:
        if not d.is_dir():
            continue
        deadline = time.monotonic() + 5.0
        while True:
            pids = _cgroup_pids([d])
            _sigkill(pids)
            try:
                d.rmdir()
                break
            except OSError:
                if time.monotonic() >= deadline:
                    raise CrowdtrackError(
                        f"{d}: cannot remove (processes {pids} remain)") from None
                time.sleep(0.02)


def remove_stale() -> list[str]:
    """Remove the namespaces and cgroups of emulated hosts whose maker has exited (a run
    killed with SIGKILL); returns the namespaces removed."""
    kind = _cgroup_kind()
    gone = []
    listed = _run("ip", "netns", "list", check=False).stdout
    for line in listed.splitlines():
        ns = line.split()[0] if line.split() else ""
        m = re.fullmatch(rf"{_PREFIX}(\d+)-.+", ns)
        if m and not _alive(int(m.group(1))):
            _sigkill(_run("ip", "netns", "pids", ns, check=False).stdout.split())
            _run("ip", "netns", "del", ns, check=False)
            gone.append(ns)
    if kind is not None:
        roots = [_CGROUP] if kind == "v2" else [_CGROUP / "cpu", _CGROUP / "cpuacct"]
        for root in roots:
            for d in root.glob(f"{_PREFIX}*-*") if root.is_dir() else []:
                m = re.fullmatch(rf"{_PREFIX}(\d+)-.+", d.name)
                if m and not _alive(int(m.group(1))):
                    _kill_and_remove([d])
    return gone


class EmulatedHosts:
    """Named hosts on one emulated network (module docstring).

    Args:
        names: the hosts, e.g. ``["router", "merger", "ingest", "worker0", ...]`` (at
            most 200; letters, digits, ``_`` and ``-``).
        cpu: each host's CPU quota in cores (a number for all, or a mapping by name;
            None or a missing name: no cap).
        link: every host's link (:class:`Link`).
        net: the second byte of the addresses, ``10.<net>.0.<k>``.
        period_ms: the quotas' period, ms (1-1000): a host capped at q cores runs q x
            this in each period, then waits for the next one.
        weight: each host's CPU weight against the others' when they compete for the
            machine's cores, 1 the kernel's default (a number for all, or a mapping by
            name; a missing name: 1), 0.01-100. It orders who runs first; a quota still
            caps what a host uses.
        slice_ms: each host's scheduler time slice, ms (a number for all, or a mapping
            by name; None or a missing name: the kernel's, about 1.4 ms on 2 cores),
            0.1-100: how long its processes run before the scheduler may give their core
            to another host's of the same class (``sched_setattr``, Linux 6.12 or later).
            A real host's core runs nobody else's work; hosts sharing a core in slices
            this long fill each other's caches less often.
        realtime: hosts whose processes run at real-time priority (``SCHED_FIFO`` 1,
            each host at most :data:`RT_SHARE` of each core): they take a core the
            moment they want one, as on a host of their own, whatever the others'
            slices.
        batch: hosts whose processes run as ``SCHED_BATCH``: one that wakes (a message
            came) does not preempt the process running on its core; it runs when that
            one sleeps or its slice ends. Hosts sharing cores then switch far less
            often, at the cost of up to a tick's wait per message.

        awake: keep every core of this machine busy when no host wants it, with one
            ``SCHED_IDLE`` busy loop pinned to each (in a cgroup of the least weight):
            a real host that is slow runs all the time, while an emulated one capped
            at 0.2 cores on an idle virtual machine leaves its core idle 80 % of the
            time, and such a machine's idle cores cost the next run on them dearly
            (docs/PIPELINE.md "Session 25": one host ran 30-50 % faster with the
            cores kept awake, and less noisily; 8 hosts, which keep the cores busy by
            themselves, alike with and without). A host's process that wants its core
            takes it from the loop at once.

    :attr:`scheduling` says what the kernel took of ``slice_ms``, ``realtime`` and
    ``batch``.

    Use as a context manager; :meth:`popen` starts a process on a host.
    """

    def __init__(self, names: Sequence[str], *, cpu: float | Mapping[str, float | None] | None
                 = None, link: Link | None = None, net: int = 213,
                 period_ms: float = PERIOD_MS,
                 weight: float | Mapping[str, float] = 1.0,
                 slice_ms: float | Mapping[str, float | None] | None = None,
                 realtime: Sequence[str] = (), batch: Sequence[str] = (),
                 awake: bool = False) -> None:
        if not names or len(names) > 200 or len(set(names)) != len(names):
            raise CrowdtrackError("EmulatedHosts: names must be 1-200 distinct host names")
        for n in names:
            if not re.fullmatch(r"[A-Za-z0-9_-]{1,32}", n):
                raise CrowdtrackError(f"EmulatedHosts: host name {n!r}: use letters, digits, "
                                      "_ and -, at most 32")
        self.names = list(names)
        quota = cpu if isinstance(cpu, Mapping) else {n: cpu for n in names}
        self.cpu = {n: quota.get(n) for n in names}
        for n, q in self.cpu.items():
            if q is not None and not 0.01 <= q <= 1024:
                raise CrowdtrackError(f"EmulatedHosts: cpu of {n} is {q}: give 0.01-1024 cores")
        weights = weight if isinstance(weight, Mapping) else {n: weight for n in names}
        self.weight = {n: float(weights.get(n, 1.0)) for n in names}
        for n, w in self.weight.items():
            if not 0.01 <= w <= 100.0:
                raise CrowdtrackError(f"EmulatedHosts: weight of {n} is {w}: give 0.01-100")
        slices = slice_ms if isinstance(slice_ms, Mapping) else {n: slice_ms for n in names}
        self.slice_ms = {n: slices.get(n) for n in names}
        for n, v in self.slice_ms.items():
            if v is not None and not 0.1 <= v <= 100.0:
                raise CrowdtrackError(f"EmulatedHosts: slice_ms of {n} is {v}: give 0.1-100 ms")
        self.realtime = [n for n in names if n in set(realtime)]
        unknown = sorted(set(realtime) - set(names))
        if unknown:
            raise CrowdtrackError(f"EmulatedHosts: realtime names unknown hosts {unknown}")
        self.batch = [n for n in names if n in set(batch)]
        unknown = sorted(set(batch) - set(names))
        if unknown:
            raise CrowdtrackError(f"EmulatedHosts: batch names unknown hosts {unknown}")
        both = sorted(set(self.batch) & set(self.realtime))
        if both:
            raise CrowdtrackError(f"EmulatedHosts: hosts {both} are both realtime and batch: "
                                  "give each at most one")
        #: what the kernel took of slice_ms, realtime and batch, by host: "slice 20 ms",
        #: "realtime", "batch", or why not (filled as processes start)
        self.scheduling: dict[str, str] = {}
        if not 1.0 <= period_ms <= 1000.0:
            raise CrowdtrackError(f"EmulatedHosts: period_ms {period_ms}: give 1-1000 ms")
        self.period_us = round(period_ms * 1000)
        self.link = link or Link()
        self.net = int(net)
        self.tag = f"{_PREFIX}{os.getpid()}"
        self._kind: str | None = None
        #: how the links are shaped: "netem" (delay and rate) or "tbf" (rate only)
        self.shaping = "netem"
        self._procs: list[subprocess.Popen] = []
        self.awake = bool(awake)
        self._spinners: list[subprocess.Popen] = []  # awake's busy loops, one a core
        self._old_handlers: dict[int, object] = {}

    # ------------------------------------------------------------------ names

    def netns(self, name: str) -> str:
        """The network namespace of host ``name``."""
        return f"{self.tag}-{name}"

    def address(self, name: str) -> str:
        """Host ``name``'s IPv4 address."""
        return f"10.{self.net}.0.{self.names.index(name) + 1}"

    @property
    def _switch(self) -> str:
        return f"{self.tag}-switch"

    # ------------------------------------------------------------------ set up

    def __enter__(self) -> EmulatedHosts:
        why = unavailable()
        if why:
            raise CrowdtrackError(why)
        remove_stale()
        self._kind = _cgroup_kind()
        if threading.current_thread() is threading.main_thread():  # only it may set them
            for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
                self._old_handlers[sig] = signal.signal(sig, _interrupt)
        try:
            self._build()
        except BaseException:
            self.close()
            raise
        return self

    def _build(self) -> None:
        if self._kind == "v2":  # children of the root get cpu.max only once it is delegated
            control = _CGROUP / "cgroup.subtree_control"
            if "cpu" not in control.read_text().split():
                control.write_text("+cpu")
        sw = self._switch
        _run("ip", "netns", "add", sw)
        _run("ip", "-n", sw, "link", "add", "br0", "type", "bridge")
        _run("ip", "-n", sw, "link", "set", "br0", "up")
        _run("ip", "-n", sw, "link", "set", "lo", "up")
        for k, name in enumerate(self.names):
            ns = self.netns(name)
            _run("ip", "netns", "add", ns)
            # both ends are made in the switch namespace, then one is moved to the host
            host_end, sw_end = f"h{k}", f"s{k}"
            _run("ip", "-n", sw, "link", "add", host_end, "type", "veth", "peer", "name", sw_end)
            _run("ip", "-n", sw, "link", "set", host_end, "netns", ns)
            _run("ip", "-n", sw, "link", "set", sw_end, "master", "br0")
            _run("ip", "-n", sw, "link", "set", sw_end, "up")
            _run("ip", "-n", ns, "link", "set", host_end, "name", "eth0")
            _run("ip", "-n", ns, "addr", "add", f"{self.address(name)}/24", "dev", "eth0")
            _run("ip", "-n", ns, "link", "set", "eth0", "up")
            _run("ip", "-n", ns, "link", "set", "lo", "up")
            self._shape(ns, "eth0")
            self._shape(sw, sw_end)
            for d in _cgroup_dirs(self._kind, self.netns(name)):
                d.mkdir()
            self._set_quota(name)
        if self.awake:
            self._keep_awake()

    def _keep_awake(self) -> None:
        """One ``SCHED_IDLE`` busy loop pinned to each core, in the cgroup ``<tag>-awake``
        (the least CPU weight; ``cpu.idle`` where the kernel has it): it runs only when
        nothing else wants the core, so the core never sleeps (the class docstring)."""
        dirs = _cgroup_dirs(self._kind, f"{self.tag}-awake")
        for d in dirs:
            d.mkdir()
        if self._kind == "v2":
            (dirs[0] / "cpu.weight").write_text("1")
            idle = dirs[0] / "cpu.idle"
            if idle.exists():
                idle.write_text("1")
        elif dirs and (dirs[0] / "cpu.shares").exists():
            (dirs[0] / "cpu.shares").write_text("2")
        procs = [d / "cgroup.procs" for d in dirs]
        for core in sorted(os.sched_getaffinity(0)):
            def join(core=core) -> None:  # in the child, before exec
                for f in procs:
                    f.write_text(str(os.getpid()))
                os.sched_setaffinity(0, {core})
                os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))

            self._spinners.append(subprocess.Popen(
                ["sh", "-c", "while :; do :; done"], preexec_fn=join,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))

    def _shape(self, ns: str, dev: str) -> None:
        """Shape ``dev`` of namespace ``ns``: netem, else (no netem here) tbf."""
        if self.shaping == "netem":
            p = _run("ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root",
                     *self.link.netem(), check=False)
            if p.returncode == 0:
                return
            if "unknown" not in p.stderr.lower():
                raise CrowdtrackError(f"tc netem on {dev}: {p.stderr.strip()}")
            self.shaping = "tbf"  # this kernel has no sch_netem: the rate alone
        _run("ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root",
             *self.link.tbf())

    def _set_quota(self, name: str) -> None:
        q, period = self.cpu[name], self.period_us
        quota = None if q is None else max(1000, round(q * period))  # the kernel's least: 1 ms
        dirs = _cgroup_dirs(self._kind, self.netns(name))
        w = self.weight[name]
        if self._kind == "v2":
            (dirs[0] / "cpu.max").write_text("max" if quota is None else f"{quota} {period}")
            if w != 1.0:  # the kernel's default is 100 (1-10000)
                (dirs[0] / "cpu.weight").write_text(str(min(10_000, max(1, round(100 * w)))))
        else:
            cpu = dirs[0]
            (cpu / "cpu.cfs_period_us").write_text(str(period))
            (cpu / "cpu.cfs_quota_us").write_text("-1" if quota is None else str(quota))
            if w != 1.0:  # the kernel's default is 1024 (2-262144)
                (cpu / "cpu.shares").write_text(str(max(2, round(1024 * w))))

    # ------------------------------------------------------------------ use

    def popen(self, name: str, argv: Sequence[str], **kwargs) -> subprocess.Popen:
        """Start ``argv`` on host ``name``: in its network namespace and CPU cgroup (the
        process and its children); ``kwargs`` go to :class:`subprocess.Popen`. A capped
        host's processes are told its cores, its quota rounded up (:data:`CORES_ENV`):
        they size their thread pools as on a real host of that many cores."""
        procs = [d / "cgroup.procs" for d in _cgroup_dirs(self._kind, self.netns(name))]

        realtime, batch = name in self.realtime, name in self.batch
        slice_ns = (None if self.slice_ms[name] is None
                    else round(self.slice_ms[name] * 1e6))
        if realtime:
            self._allow_realtime(name)
        set_slice = (None if slice_ns is None or realtime else
                     _slice_setter(slice_ns, os.SCHED_BATCH if batch else os.SCHED_OTHER))

        def join() -> None:  # in the child, before exec: its cgroup is inherited from here
            for f in procs:
                f.write_text(str(os.getpid()))
            # scheduling, inherited by the threads and children; refused: the kernel's
            # (the parent reads back what was taken)
            if realtime:
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            elif batch and set_slice is None:
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
            if set_slice is not None:
                set_slice()

        q = self.cpu.get(name)
        if q is not None:  # its cgroup is out of sight under ip netns exec's own /sys
            env = dict(kwargs.pop("env", None) or os.environ)
            env[CORES_ENV] = str(whole_cores(q))
            kwargs["env"] = env
        p = subprocess.Popen(["ip", "netns", "exec", self.netns(name), *argv],
                             preexec_fn=join, **kwargs)
        self._procs.append(p)
        if realtime or batch or slice_ns is not None:
            self.scheduling[name] = _scheduling(p.pid, realtime, slice_ns, batch)
        return p

    def _allow_realtime(self, name: str) -> None:
        """Let host ``name``'s cgroup run real-time tasks, :data:`RT_SHARE` of each core
        at most (cgroup v1 with real-time group scheduling: its default is none)."""
        for d in _cgroup_dirs(self._kind, self.netns(name)):
            rt = d / "cpu.rt_runtime_us"
            if rt.exists():
                period = int((d / "cpu.rt_period_us").read_text())
                with contextlib.suppress(OSError):  # refused: the process says so
                    rt.write_text(str(round(RT_SHARE * period)))

    def kill(self, name: str) -> list[int]:
        """SIGKILL every process on host ``name`` (a host that dies); returns their pids."""
        pids = _cgroup_pids(_cgroup_dirs(self._kind, self.netns(name)))
        _sigkill(pids)
        for p in self._procs:
            if p.pid in pids:
                p.wait(10.0)
        return pids

    def cut(self, name: str) -> None:
        """Cut host ``name`` off: its bridge port disabled, every packet to and from it
        dropped (its own link stays up, so its sockets see silence, not errors)."""
        self._port(name, 0)

    def heal(self, name: str) -> None:
        """Undo :meth:`cut`: the port forwards again."""
        self._port(name, 3)

    def _port(self, name: str, state: int) -> None:
        k = self.names.index(name)
        _run("bridge", "-n", self._switch, "link", "set", "dev", f"s{k}", "state", str(state))

    def traffic(self, name: str) -> tuple[int, int]:
        """Bytes host ``name`` has received and sent on its link so far."""
        out = _run("ip", "-n", self.netns(name), "-s", "-j", "link", "show", "eth0").stdout
        stats = json.loads(out)[0]["stats64"]
        return int(stats["rx"]["bytes"]), int(stats["tx"]["bytes"])

    def cpu_seconds(self, name: str) -> float:
        """CPU time used by host ``name``'s processes so far, s."""
        dirs = _cgroup_dirs(self._kind, self.netns(name))
        if self._kind == "v2":
            for line in (dirs[0] / "cpu.stat").read_text().splitlines():
                if line.startswith("usage_usec"):
                    return int(line.split()[1]) / 1e6
            return 0.0
        acct = next((d for d in dirs if d.parent.name == "cpuacct"), None)
        return int((acct / "cpuacct.usage").read_text()) / 1e9 if acct else 0.0

    # ------------------------------------------------------------------ tear down

    def terminate(self, timeout: float = 60.0) -> None:
        """SIGTERM every process started on the hosts that still runs and wait for each
        (SIGKILL after ``timeout`` s): a clean stop, before :meth:`close` removes all."""
        for p in self._procs:
            if p.poll() is None:
                p.terminate()
        for p in self._procs:
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10.0)

    def close(self) -> None:
        """Kill every process on the hosts, remove the namespaces and cgroups."""
        for p in self._procs + self._spinners:
            if p.poll() is None:
                p.kill()
        for p in self._procs + self._spinners:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(10.0)  # killed above; a process in D state is left to the cgroup
        if self._kind is not None:
            for name in self.names:
                _kill_and_remove(_cgroup_dirs(self._kind, self.netns(name)))
            _kill_and_remove(_cgroup_dirs(self._kind, f"{self.tag}-awake"))
        for ns in [self.netns(n) for n in self.names] + [self._switch]:
            _run("ip", "netns", "del", ns, check=False)
        for sig, old in self._old_handlers.items():
            signal.signal(sig, old)
        self._old_handlers.clear()

    def __exit__(self, *exc) -> None:
        self.close()


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")
