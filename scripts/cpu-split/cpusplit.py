"""A tracker worker's CPU split by function, measured inside the real services.

Usage (any command that starts the services: crowdtrack run, crowdtrack bench scale):

    CPUSPLIT_DIR=/tmp/split PYTHONPATH=scripts/cpu-split crowdtrack run ...
    python scripts/cpu-split/cpusplit.py /tmp/split/A [/tmp/split/B]

Each tracker process writes ``cpu-tracker-<pid>.txt`` at exit: its process CPU from its
first frame on (start-up left out), and the exclusive thread CPU of the functions
wrapped below (a function's time less that of the wrapped functions it calls; work
on thread pools that is not wrapped is in the total only), plus the wall time spent
waiting for the merger's state, the neighbours' ghosts and hand-offs; the garbage
collector's time; and, for the whole process, each thread's CPU (by name, start-up in),
its system CPU, page faults and context switches (waits, preemptions) from the first
frame on; with CPUSPLIT_CALLS=1 also the serving thread's function calls a frame by
step (exact, whatever the machine's speed; the clocks then measure the counting too),
with CPUSPLIT_CALLS=functions also by step and function (the 80 most called).
The report sums
the workers of one folder, or compares two (e.g. 1 worker on 1x1 and 1 worker on 2x4:
one process, so no contention between emulated hosts). docs/PIPELINE.md uses it.
"""
from __future__ import annotations

import atexit
import os
import resource
import sys
import threading
import time
from collections import Counter

CPU: Counter = Counter()
CALLS: Counter = Counter()
_WALL: Counter = Counter()
_DECODED: Counter = Counter()  # messages decoded from frame 0 on, by kind
_START: dict[str, float] = {}
_LOCAL = threading.local()
#: CPUSPLIT_CALLS=1: the serving thread's Python and C function calls from frame 0 on,
#: by the step (the wrapped function under ``service._frame``) they are made in
_COUNT_CALLS = os.environ.get("CPUSPLIT_CALLS", "")
_BY_FUNCTION = _COUNT_CALLS == "functions"  # also by step and function
_STEP_CALLS: Counter = Counter()
_FUNC_CALLS: Counter = Counter()


def _count_calls(frame, event, arg) -> None:
    if frame.f_code.co_filename == __file__:
        return  # this module's wrappers and what they call: the counting's own
    if event == "call" or event == "c_call":
        labels = getattr(_LOCAL, "labels", None) or ["service"]
        step = labels[1] if len(labels) > 1 else labels[0]
        _STEP_CALLS[step] += 1
        if _BY_FUNCTION:
            name = (frame.f_code.co_qualname if event == "call"
                    else getattr(arg, "__qualname__", str(arg)))
            _FUNC_CALLS[f"{step}: {name}"] += 1


def wrap(owner, name: str, label: str | None = None, always: bool = False) -> None:
    """Clock ``owner.name``'s exclusive thread CPU into :data:`CPU` (its time less that of
    the wrapped functions it calls) and its calls into :data:`CALLS`: from the worker's
    first frame on, or from now on (``always``; tilesplit.py, in one process)."""
    f = getattr(owner, name)
    label = label or f"{getattr(owner, '__name__', owner)}.{name}"

    def clocked(*a, **k):
        if not (_START or always):
            return f(*a, **k)
        CALLS[label] += 1
        stack = getattr(_LOCAL, "stack", None)
        if stack is None:
            stack = _LOCAL.stack = []
            _LOCAL.labels = []
        t0 = time.thread_time()
        stack.append(0.0)
        _LOCAL.labels.append(label)
        try:
            return f(*a, **k)
        finally:
            _LOCAL.labels.pop()
            dt = time.thread_time() - t0
            CPU[label] += dt - stack.pop()
            if stack:
                stack[-1] += dt

    setattr(owner, name, clocked)


def _wall(owner, name: str, label) -> None:
    f = getattr(owner, name)

    def timed(*a, **k):
        t0 = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            if _START:
                _WALL[label(a)] += time.perf_counter() - t0

    setattr(owner, name, timed)


def install() -> None:
    """Clock the worker's functions (sitecustomize.py calls this when CPUSPLIT_DIR is set)."""
    import crowdtrack.tracker.service as svc
    from crowdtrack.tracking import appearance, dynamics, entries, tiled, tracker
    from crowdtrack.wire import messages, pipeline

    frame = svc._frame

    def first_frame(*a, **k):
        if not _START:
            ru = resource.getrusage(resource.RUSAGE_SELF)
            _START["cpu"] = ru.ru_utime + ru.ru_stime
            _START["sys"] = ru.ru_stime
            _START["faults"] = ru.ru_minflt + ru.ru_majflt
            _START["switches"] = ru.ru_nvcsw
            _START["preempted"] = ru.ru_nivcsw
            _START["wall"] = time.monotonic()
            _START["queued"] = _queued()
            if _COUNT_CALLS:
                sys.setprofile(_count_calls)  # this thread's calls from here on
        return frame(*a, **k)

    svc._frame = first_frame
    wrap(svc, "_frame", "service._frame")
    for n in ("prepare", "finish", "apply", "admit", "learn_ahead", "handoff", "needs_models",
              "sources"):
        wrap(tiled.TileTracker, n)
    for n in ("search", "solve", "learn", "pair_matrix", "add_unmodelled", "birth",
              "learn_afresh", "select", "learn_ahead"):
        wrap(tracker.Tracker, n)
    wrap(entries.MotionPeaks, "__call__")
    wrap(dynamics.Dynamics, "neighbour_prediction")
    for n in ("respond", "prepare_update", "update_prepared"):
        wrap(appearance.KCF, n)
    wrap(tracker.Tracker, "look")
    for n in ("pack_model", "unpack_model", "_wait_until"):
        wrap(svc, n, f"service.{n}")
    wrap(pipeline.State, "dynamics")
    wrap(pipeline.Ghosts, "of")
    wrap(messages.Message, "encode")
    receive = svc._Inbox._receive

    def received(self, sample, want):  # decoding, by the kind of message
        t0 = time.thread_time()
        out = receive(self, sample, want)
        if _START:
            dt = time.thread_time() - t0
            kind = type(out[0]).__name__ if out else "(dropped)"
            CPU["decode " + kind] += dt
            _DECODED[kind] += 1
            stack = getattr(_LOCAL, "stack", None)
            if stack:
                stack[-1] += dt
        return out

    svc._Inbox._receive = received
    import gc

    def collecting(phase, info):  # the garbage collector's own time
        if phase == "start":
            _LOCAL.gc = time.thread_time()
        elif _START and getattr(_LOCAL, "gc", None) is not None:
            dt = time.thread_time() - _LOCAL.gc
            CPU[f"gc generation {info['generation']}"] += dt
            stack = getattr(_LOCAL, "stack", None)
            if stack:
                stack[-1] += dt

    gc.callbacks.append(collecting)
    _wall(svc, "_wait", lambda a: "waiting for the " + " ".join(str(a[2]).split()[:2]))
    _wall(svc, "_neighbours_ghosts", lambda a: "waiting for the ghosts")
    atexit.register(_report)


def _report() -> None:
    sys.setprofile(None)  # the calls are counted on this thread: not the report's own
    if not _START:
        return
    ru = resource.getrusage(resource.RUSAGE_SELF)
    total = ru.ru_utime + ru.ru_stime - _START["cpu"]
    path = os.path.join(os.environ["CPUSPLIT_DIR"], f"cpu-tracker-{os.getpid()}.txt")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as fh:
        fh.write(f"total\t{total:.4f}\n")
        fh.write(f"extra\tsystem CPU s\t{ru.ru_stime - _START['sys']:.4f}\n")
        fh.write(f"extra\tpage faults\t{ru.ru_minflt + ru.ru_majflt - _START['faults']}\n")
        fh.write(f"extra\tcontext switches, waits\t{ru.ru_nvcsw - _START['switches']}\n")
        fh.write(f"extra\tcontext switches, preempted\t"
                 f"{ru.ru_nivcsw - _START['preempted']}\n")
        fh.write(f"extra\twall s from frame 0\t{time.monotonic() - _START['wall']:.4f}\n")
        fh.write(f"extra\trunnable, not running s\t{_queued() - _START['queued']:.4f}\n")
        for k, v in _DECODED.most_common():
            fh.write(f"extra\tmessages decoded, {k}\t{v}\n")
        for k, v in CPU.most_common():
            fh.write(f"cpu\t{k}\t{v:.4f}\n")
        for k, v in _WALL.most_common():
            fh.write(f"wall\t{k}\t{v:.4f}\n")
        frames = max(1, CALLS["service._frame"])
        for k, v in [*_STEP_CALLS.most_common(), *_FUNC_CALLS.most_common(80)]:
            fh.write(f"extra\tcalls a frame, {k}\t{v / frames:.1f}\n")
        for k, v in _threads().most_common():
            fh.write(f"thread\t{k}\t{v:.4f}\n")


def _queued() -> float:
    """Seconds this process's threads have waited on a run queue, runnable but not
    running (``/proc/<pid>/task/*/schedstat``, its second field), over their lives."""
    total = 0
    base = f"/proc/{os.getpid()}/task"
    for tid in os.listdir(base):
        try:
            with open(f"{base}/{tid}/schedstat") as fh:
                total += int(fh.read().split()[1])
        except (OSError, IndexError, ValueError):
            continue  # a thread that ended meanwhile
    return total / 1e9


def _threads() -> Counter:
    """CPU s of this process's threads by name, from /proc (whole life, start-up in)."""
    from threads import thread_stat  # beside this file

    out: Counter = Counter()
    tick = os.sysconf("SC_CLK_TCK")
    base = f"/proc/{os.getpid()}/task"
    for tid in os.listdir(base):
        got = thread_stat(f"{base}/{tid}")
        if got is not None:  # else a thread that ended meanwhile
            out[got[0].rstrip("0123456789-")] += got[1] / tick
    return out


def _load(folder: str) -> tuple[int, float, Counter, Counter]:
    cpu, wall, total, n = Counter(), Counter(), 0.0, 0
    for name in sorted(os.listdir(folder)):
        if not name.startswith("cpu-tracker-"):
            continue
        n += 1
        with open(os.path.join(folder, name)) as fh:
            lines = fh.read().splitlines()
        for line in lines:
            part = line.split("\t")
            if part[0] == "total":
                total += float(part[1])
            elif part[0] in ("thread", "extra"):  # each thread's CPU; system CPU, faults
                wall[f"{part[0]}: {part[1]}"] += float(part[2])
            else:
                (cpu if part[0] == "cpu" else wall)[part[1]] += float(part[2])
    return n, total, cpu, wall


def main(argv: list[str]) -> int:
    if not 1 <= len(argv) <= 2:
        print(__doc__, file=sys.stderr)
        return 2
    runs = [_load(d) for d in argv]
    heads = [f"{d} ({n} workers)" for d, (n, *_) in zip(argv, runs, strict=True)]
    print("CPU s (wall s for waits)\t" + "\t".join(heads) + ("\tdifference" if len(runs) == 2
                                                           else ""))
    rows = [("process CPU from frame 0 on", [r[1] for r in runs])]
    wrapped = [sum(r[2].values()) for r in runs]
    rows.append(("  of it in the functions below", wrapped))
    rows.append(("  elsewhere (pools, zenoh, the interpreter)",
                 [r[1] - w for r, w in zip(runs, wrapped, strict=True)]))
    keys = sorted(set().union(*(r[2] for r in runs)), key=lambda k: -runs[-1][2][k])
    rows += [(f"  {k}", [r[2][k] for r in runs]) for k in keys]
    waits = sorted(set().union(*(r[3] for r in runs)))
    rows += [(k, [r[3][k] for r in runs]) for k in waits]
    for label, vals in rows:
        if max(vals) < 0.01:
            continue
        diff = f"\t{vals[1] - vals[0]:+.2f}" if len(vals) == 2 else ""
        print(label + "\t" + "\t".join(f"{v:.2f}" for v in vals) + diff)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
