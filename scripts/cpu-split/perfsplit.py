"""Where the tracker workers' CPU goes inside a real ``crowdtrack bench scale`` run, by
sampling: compiled code from ``perf`` (per shared object or symbol) and Python code from
``py-spy`` (per step of a frame or per function), as CPU per frame, so that one host and
eight hosts can be compared line by line (docs/PIPELINE.md, "Session 22").

Usage (root, as the bench; ``perf`` from Debian's linux-perf, ``py-spy`` from PyPI, both
optional: what is missing is skipped and said so):

    sudo python scripts/cpu-split/perfsplit.py record 1 /tmp/p1 [--people 2500] [--frames 60]
    sudo python scripts/cpu-split/perfsplit.py record 8 /tmp/p8
    python scripts/cpu-split/perfsplit.py compare /tmp/p1 /tmp/p8 [--by dso|sym|step|func]

``record HOSTS OUT`` runs the bench with HOSTS worker hosts, waits for the merger's first
tracks (start-up left out), then samples the whole machine with ``perf record -e
cpu-clock`` (a software clock: this virtual machine has no PMU) and two workers with
``py-spy`` for ``--seconds``; it keeps the frames/s and each host's CPU from the bench's
JSON. ``compare A B``:

- ``dso`` / ``sym``: perf samples of the tracker processes, in ms of CPU a frame (all
  workers together: a frame's whole cost on this many hosts);
- ``step`` / ``func``: py-spy's samples of the workers' serving thread, by the step of
  ``_frame`` they fall in or by the innermost function, scaled so that they add up to the
  workers' CPU a frame (py-spy samples a running thread on wall time, so a host stopped by
  its quota is counted where it was stopped: in proportion to its CPU).
"""
from __future__ import annotations

import argparse
import collections
import glob
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

_HZ = 1999  # perf's sampling rate, samples a second per core
#: innermost Python frames of a thread asleep in a lock (not CPU, whatever py-spy says)
_BLOCKED = frozenset({"Condition.wait", "Event.wait", "Thread.join", "Future.result"})


def _newest_log(started: float) -> Path | None:
    logs = [Path(p) for p in glob.glob("/tmp/crowdtrack-bench-scale-*/merger-*.log")]
    logs = [p for p in logs if p.stat().st_mtime >= started]
    return max(logs, key=lambda p: p.stat().st_mtime) if logs else None


def _worker_pids() -> list[int]:
    out = subprocess.run(["ps", "-eo", "pid,args"], capture_output=True, text=True).stdout
    return [int(line.split()[0]) for line in out.splitlines()
            if "-m crowdtrack tracker " in line]


def record(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bench = [sys.executable, "-m", "crowdtrack", "bench", "scale", "--people", str(args.people),
             "--hosts", str(args.hosts), "--frames", str(args.frames), "--paced", "0",
             "--json", str(out / "bench.json")]
    started = time.time()
    with (out / "bench.log").open("w") as log:
        proc = subprocess.Popen(bench, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 1200
        while True:
            merger = _newest_log(started)
            if merger is not None and "tracks of frame 0 published" in merger.read_text():
                break
            if proc.poll() is not None or time.monotonic() > deadline:
                print(f"perfsplit: the bench ended or stalled before its first tracks; see "
                      f"{out / 'bench.log'}", file=sys.stderr)
                return 1
            time.sleep(0.2)
        time.sleep(2.0)  # the first frames' start-up
        pids = _worker_pids()
        (out / "pids.json").write_text(json.dumps(pids))
        samplers = []
        if shutil.which("perf"):
            samplers.append(subprocess.Popen(
                ["perf", "record", "-a", "-e", "cpu-clock", "-F", str(_HZ), "-o",
                 str(out / "perf.data"), "--", "sleep", str(args.seconds)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        else:
            print("perfsplit: no perf (Debian: linux-perf); compiled code not sampled")
        spy = shutil.which("py-spy")
        for i, pid in enumerate(pids[:2] if spy else []):
            samplers.append(subprocess.Popen(
                [spy, "record", "--nonblocking", "-r", "250", "-d", str(int(args.seconds)),
                 "-f", "raw", "-o", str(out / f"spy{i}.txt"), "--pid", str(pid)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        if not spy:
            print("perfsplit: no py-spy (pip install py-spy); Python code not sampled")
        for s in samplers:
            s.wait()
        proc.wait()
    run = json.loads((out / "bench.json").read_text())["runs"][-1]
    meta = {"hosts": args.hosts, "seconds": args.seconds, "fps": run["fps"],
            "worker_cores": {k: v for k, v in run["cpu_cores"].items()
                             if k.startswith("worker")}}
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    print(f"perfsplit: {args.hosts} hosts, {run['fps']:.3g} frames/s; {out}")
    return 0


def _perf_counts(folder: Path, by: str) -> collections.Counter:
    pids = {str(p) for p in json.loads((folder / "pids.json").read_text())}
    text = subprocess.run(["perf", "script", "-i", str(folder / "perf.data"), "-F",
                           "comm,pid,ip,sym,dso"], capture_output=True, text=True).stdout
    counts: collections.Counter = collections.Counter()
    for line in text.splitlines():
        parts = line.split(None, 3)
        if len(parts) < 3 or parts[1] not in pids:
            continue
        tail = parts[3] if len(parts) > 3 else ""
        cut = tail.rfind("(")
        dso = tail[cut + 1:-1].rsplit("/", 1)[-1] if cut >= 0 else "?"
        sym = (tail[:cut] if cut >= 0 else tail).strip().split("+0x")[0]
        counts[dso if by == "dso" else f"{sym[:60]}  [{dso[:28]}]"] += 1
    return counts


def _spy_counts(folder: Path, by: str) -> collections.Counter:
    counts: collections.Counter = collections.Counter()
    for path in sorted(folder.glob("spy*.txt")):
        for line in path.read_text().splitlines():
            stack, _, n = line.rpartition(" ")
            frames = [f.split(" (")[0] for f in stack.split(";")]
            if not frames or frames[0] != "_run_module_as_main":
                continue  # zenoh's and the pools' threads: idle or in native code
            if frames[-1] in _BLOCKED:
                continue  # asleep: py-spy's --nonblocking takes some waits for running
            if by == "func":
                key = frames[-1]
            elif "_frame" in frames:
                i = frames.index("_frame")
                key = ";".join(frames[i + 1:i + 3]) or "_frame"
            else:
                key = "outside _frame"
            counts[key] += int(n)
    return counts


def _ms_per_frame(folder: Path, by: str) -> tuple[dict[str, float], float]:
    meta = json.loads((folder / "meta.json").read_text())
    frames = meta["fps"] * meta["seconds"]
    if by in ("dso", "sym"):
        counts = _perf_counts(folder, by)
        scale = 1000.0 / _HZ / frames
    else:
        counts = _spy_counts(folder, by)
        cpu_ms = sum(meta["worker_cores"].values()) / meta["fps"] * 1000.0
        scale = cpu_ms / max(1, sum(counts.values()))
    rows = {k: v * scale for k, v in counts.items()}
    return rows, sum(rows.values())


def compare(args: argparse.Namespace) -> int:
    a, ta = _ms_per_frame(Path(args.a), args.by)
    b, tb = _ms_per_frame(Path(args.b), args.by)
    ha = json.loads((Path(args.a) / "meta.json").read_text())["hosts"]
    hb = json.loads((Path(args.b) / "meta.json").read_text())["hosts"]
    print(f"ms of the workers' CPU a frame, by {args.by}: {ha} hosts {ta:.0f}, "
          f"{hb} hosts {tb:.0f} ({tb / max(ta, 1e-9):.2f}x)")
    print(f"{ha:>8} {hb:>8} {'ratio':>7}  what")
    for k in sorted(set(a) | set(b), key=lambda k: -abs(b.get(k, 0) - a.get(k, 0)))[:args.top]:
        x, y = a.get(k, 0.0), b.get(k, 0.0)
        ratio = f"{y / x:6.2f}x" if x > 0.05 else "      -"
        print(f"{x:8.2f} {y:8.2f} {ratio}  {k[-110:]}")
    return 0


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="run the bench with HOSTS worker hosts and sample it")
    r.add_argument("hosts", type=int)
    r.add_argument("out")
    r.add_argument("--people", type=int, default=2500)
    r.add_argument("--frames", type=int, default=60)
    r.add_argument("--seconds", type=float, default=8.0)
    c = sub.add_parser("compare", help="two recordings, line by line")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--by", choices=("dso", "sym", "step", "func"), default="dso")
    c.add_argument("--top", type=int, default=30)
    args = p.parse_args(argv)
    if args.cmd == "record" and os.geteuid() != 0:
        print("perfsplit: record needs root (the bench's namespaces and cgroups)",
              file=sys.stderr)
        return 2
    return record(args) if args.cmd == "record" else compare(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
