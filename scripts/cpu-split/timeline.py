"""When each step of a frame happens in each service, on one clock, inside the real run.

Usage (any command that starts the services: crowdtrack run, crowdtrack bench scale):

    TIMELINE_DIR=/tmp/tl PYTHONPATH=scripts/cpu-split crowdtrack bench scale ...
    python scripts/cpu-split/timeline.py /tmp/tl [--skip 5]

Every tracker worker and the merger write ``tl-<role>-<pid>.txt`` at exit: one line per
event, ``monotonic_s process_cpu_s event frame tile thread_cpu_s`` (the thread's own CPU:
the serving thread's, but for the merger's answers filed). CLOCK_MONOTONIC is the machine's,
the same in every network namespace, so the services' events line up. The report gives,
frame by frame and then as medians, the critical path of a frame: the merger's state
out, each worker's state in and its steps, its ghosts out and in, its answers out, the
merger's last answer in and its merge — and each worker's CPU in each stretch.
"""
from __future__ import annotations

import atexit
import os
import sys
import time
from collections import defaultdict

_EVENTS: list[tuple] = []


def _ev(name: str, frame: int = -1, tile: int = -1) -> None:
    _EVENTS.append((time.monotonic(), time.process_time(), name, frame, tile,
                    time.thread_time()))


def _int(x) -> int:
    return -1 if x is None else int(x)


def _around(owner, name: str, label: str, frame_of=lambda a, k: -1,
            tile_of=lambda a, k: -1) -> None:
    f = getattr(owner, name)

    def timed(*a, **k):
        fr, ti = frame_of(a, k), tile_of(a, k)
        _ev(label + "<", fr, ti)
        try:
            return f(*a, **k)
        finally:
            _ev(label + ">", fr, ti)

    setattr(owner, name, timed)


def install_worker() -> None:
    import crowdtrack.tracker.service as svc
    from crowdtrack.tracking import tiled
    from crowdtrack.wire import pipeline

    _around(svc, "_frame", "frame", lambda a, k: a[1])
    _around(svc, "_neighbours_ghosts", "ghostwait", lambda a, k: a[1])
    _around(svc, "_wait", "wait", lambda a, k: 0 if "state" in str(a[2]) else 1)
    _around(tiled.TileTracker, "prepare", "prepare", lambda a, k: a[3])
    _around(tiled.TileTracker, "finish", "finish")
    _around(tiled.TileTracker, "apply", "apply")
    _around(tiled.TileTracker, "admit", "admit")
    _around(tiled.TileTracker, "learn_ahead", "learnahead")
    _around(tiled.TileTracker, "look", "look")
    if hasattr(svc, "_send_checkpoint"):
        _around(svc, "_send_checkpoint", "checkpoint", lambda a, k: a[2], lambda a, k: a[1])
    else:  # an older build: the checkpoint is made by _checkpoint_msg
        _around(svc, "_checkpoint_msg", "checkpoint", lambda a, k: a[2], lambda a, k: a[1])
    of = pipeline.Ghosts.of

    def ghosts_of(stream, g):
        _ev("ghosts_out", int(getattr(g, "frame", -1)), int(getattr(g, "tile", -1)))
        return of(stream, g)

    pipeline.Ghosts.of = staticmethod(ghosts_of)
    sent = svc._Resender.sent

    def answered(self, tile, payload):
        _ev("answer_out", -1, tile)
        return sent(self, tile, payload)

    svc._Resender.sent = answered
    filed = svc._Inbox._file

    def file(self, msg, pixels, key):
        _ev("in_" + type(msg).__name__, _int(getattr(msg, "frame", None)),
            _int(getattr(msg, "tile", None)))
        return filed(self, msg, pixels, key)

    svc._Inbox._file = file
    atexit.register(_write, "worker")


def install_merger() -> None:
    import crowdtrack.merger.service as svc
    from crowdtrack.tracking import tiled

    filed = svc._Inbox._file

    def file(self, key, item, nbytes):
        msg = item[0]
        _ev("in_" + type(msg).__name__, _int(getattr(msg, "frame", None)),
            _int(getattr(msg, "tile", None)))
        return filed(self, key, item, nbytes)

    svc._Inbox._file = file
    _around(tiled.TileMerger, "merge", "merge", lambda a, k: k.get("frame", -1))
    _around(svc._StatePublisher, "put", "stateout", lambda a, k: a[1].frame)
    atexit.register(_write, "merger")


def install() -> None:
    """Hook the service this process runs (sitecustomize.py, when TIMELINE_DIR is set)."""
    with open("/proc/self/cmdline", "rb") as f:  # sys.argv is not set up yet here
        argv = f.read().split(b"\0")
    if b"tracker" in argv:
        install_worker()
    elif b"merger" in argv:
        install_merger()


def _write(role: str) -> None:
    folder = os.environ["TIMELINE_DIR"]
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, f"tl-{role}-{os.getpid()}.txt"), "w") as out:
        for t, cpu, name, frame, tile, mine in _EVENTS:
            out.write(f"{t:.6f} {cpu:.6f} {name} {frame} {tile} {mine:.6f}\n")


def _load(folder: str) -> dict[str, list[tuple]]:
    roles = {}
    for name in sorted(os.listdir(folder)):
        if name.startswith("tl-"):
            with open(os.path.join(folder, name)) as fh:
                rows = [(float(t), float(c), ev, int(fr), int(ti), float((th or [c])[0]))
                        for t, c, ev, fr, ti, *th in (line.split() for line in fh)]
            roles[name[3:-4]] = rows
    return roles


def _median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2] if xs else float("nan")


#: the wrapped steps whose thread CPU a frame is reported (when they ran in it)
_TIMED = ("apply", "admit", "prepare", "look", "learnahead", "finish", "checkpoint")
_STEPS = ("wait>", "admit>", "prepare<", "ghosts_out", "prepare>", "ghostwait>", "answer_out")


def _frame_of(evs: list[tuple], f: int) -> tuple[list[tuple], tuple, tuple] | None:
    """A worker's events within its ``_frame(f)`` call, with its first and last."""
    start = next((e for e in evs if e[2] == "frame<" and e[3] == f), None)
    end = next((e for e in evs if e[2] == "frame>" and e[3] == f), None)
    if start is None or end is None:
        return None
    return [e for e in evs if start[0] <= e[0] <= end[0]], start, end


def main(argv: list[str]) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folder")
    p.add_argument("--skip", type=int, default=5, help="frames left out at the start")
    p.add_argument("--show", type=int, nargs="*", default=[],
                   help="frames shown worker by worker (ms from the state before, and "
                   "ms of the worker's CPU in its frame)")
    a = p.parse_args(argv)
    roles = _load(a.folder)
    merger = next(v for k, v in roles.items() if k.startswith("merger"))
    workers = {k: v for k, v in roles.items() if k.startswith("worker")}
    out_t = {fr: t for t, _, ev, fr, *_ in merger if ev == "stateout<"}
    merge_t = {fr: (t, c) for t, c, ev, fr, *_ in merger if ev == "merge<"}
    merge_end = {fr: (t, c) for t, c, ev, fr, *_ in merger if ev == "merge>"}
    last_in: dict[int, float] = defaultdict(float)
    for t, _, ev, fr, *_ in merger:
        if ev == "in_Proposals":
            last_in[fr] = max(last_in[fr], t)
    frames = [f for f in sorted(out_t) if f > a.skip and f - 1 in out_t]
    wall: dict[str, list] = defaultdict(list)  # stretch -> ms, every worker and frame
    cpu: dict[str, list] = defaultdict(list)
    for f in frames:
        base = out_t[f - 1]  # the state of f - 1 leaves the merger: frame f may start
        for evs in workers.values():
            got = _frame_of(evs, f)
            if got is None:
                continue
            inside, start, end = got

            def first(name, frame=None, inside=inside):
                return next((e for e in inside if e[2] == name
                             and (frame is None or e[3] == frame)), None)

            st_in = next((e for e in evs if e[2] == "in_State" and e[3] == f - 1), None)
            waited = first("wait>", 0)
            prep0, prep1 = first("prepare<"), first("prepare>")
            gw0, gw1 = first("ghostwait<"), first("ghostwait>")
            ans, gout = first("answer_out"), first("ghosts_out")
            for k, e in (("state filed", st_in), ("state wait over", waited),
                         ("search starts", prep0), ("ghosts out", gout),
                         ("search ends", prep1), ("ghost wait over", gw1),
                         ("answer out", ans)):
                if e is not None:
                    wall[k].append(1e3 * (e[0] - base))
            for k, e0, e1 in (("apply..search", waited, prep0), ("search", prep0, prep1),
                              ("ghost wait", gw0, gw1), ("solve", gw1, ans)):
                if e0 is not None and e1 is not None:
                    wall[k + " (wall)"].append(1e3 * (e1[0] - e0[0]))
                    cpu[k + " (cpu)"].append(1e3 * (e1[1] - e0[1]))
            cpu["the worker's frame (cpu)"].append(1e3 * (end[1] - start[1]))
            cpu["  of it its serving thread's"].append(1e3 * (end[5] - start[5]))
            opened: dict[str, float] = {}
            spent: dict[str, float] = defaultdict(float)
            for e in inside:  # the wrapped steps' own thread CPU in this frame
                name = e[2][:-1]
                if name in _TIMED and e[2][-1] == "<":
                    opened[name] = e[5]
                elif name in _TIMED and name in opened:
                    spent[name] += e[5] - opened.pop(name)
            for name, dt in spent.items():
                cpu[f"  {name} (cpu, where it ran)"].append(1e3 * dt)
        if f in merge_t and f in last_in:
            wall["merger: last answer in"].append(1e3 * (last_in[f] - base))
            wall["merger: state out"].append(1e3 * (out_t[f] - base))
            wall["merger: last answer -> state out"].append(1e3 * (out_t[f] - last_in[f]))
            cpu["merger: merge (cpu)"].append(1e3 * (merge_end[f][1] - merge_t[f][1]))
    periods = [1e3 * (out_t[f] - out_t[f - 1]) for f in frames]
    print(f"{len(frames)} frames ({frames[0]}..{frames[-1]}), {len(workers)} workers; ms from "
          "the merger's state of the frame before leaving it")
    print(f"{'stretch':<40} {'median':>8} {'mean':>8} {'min':>8} {'max':>8}")
    for k, v in [*wall.items(), *cpu.items(), ("frame period", periods)]:
        print(f"{k:<40} {_median(v):8.1f} {sum(v) / len(v):8.1f} {min(v):8.1f} {max(v):8.1f}")
    print("frame periods (ms): " + " ".join(
        f"{f}:{p:.0f}" for f, p in zip(frames, periods, strict=True)))
    for f in a.show:
        if f not in out_t or f - 1 not in out_t:
            continue
        base = out_t[f - 1]
        print(f"frame {f}: merger answers in by tile " + ", ".join(
            f"{ti}:{1e3 * (t - base):.0f}" for t, _, ev, fr, ti, _ in merger
            if ev == "in_Proposals" and fr == f) + f"; state out {1e3 * (out_t[f] - base):.0f}")
        for w, evs in workers.items():
            got = _frame_of(evs, f)
            if got is not None:
                inside, start, _ = got
                print(f"  {w}: " + " ".join(
                    f"{ev}{1e3 * (t - base):.0f}/{1e3 * (c - start[1]):.0f}"
                    for t, c, ev, *_ in inside if ev in _STEPS))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
