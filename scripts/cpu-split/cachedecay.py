"""How long this machine keeps a process's data in its caches while the process does not
touch it: the cost of touching a working set again after a gap, against touching it at
once (docs/PIPELINE.md, "Session 28").

Two probes, each pinned to one core, for gaps from 0.1 ms to 50 ms:

- ``chase``: a pointer chase through ``--kb`` KB (one random cycle through its 64-byte
  lines, so prefetchers cannot hide a miss), after spinning ``gap`` seconds in a loop
  that touches no memory, against the same chase at once: cycles a line (TSC), median
  of ``--reps``. Compiled from the C below with ``cc -O2``.
- ``python``: one short Python job (parsing a 120-target ``Ghosts`` message, the kind a
  worker parses a few times a frame) after ``gap`` seconds of the same spinning, in
  thread CPU microseconds, against the job run back to back.

On a machine whose cores keep their caches (a host of its own), the "after" columns
stay near the "at once" ones until the gap is long enough for other work on the same
core to evict the data; a process that sleeps then finds its data warm. ``--load``
streams through 32 MB on the other core meanwhile (what another emulated host does).

Usage:

    python scripts/cpu-split/cachedecay.py [--kb 512] [--reps 60] [--load] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

_C = r"""
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <x86intrin.h>
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
                          return t.tv_sec + t.tv_nsec * 1e-9; }
static int cmp(const void *a, const void *b) { double x = *(const double *)a,
                                               y = *(const double *)b;
                                               return x < y ? -1 : x > y; }
int main(int argc, char **argv) {
    size_t kb = (size_t)atol(argv[1]); double gap = atof(argv[2]); int reps = atoi(argv[3]);
    size_t n = kb * 1024 / 64;
    char *buf = aligned_alloc(4096, kb * 1024);
    size_t *perm = malloc(n * sizeof *perm);
    double *after = malloc(reps * sizeof *after), *warm = malloc(reps * sizeof *warm);
    for (size_t i = 0; i < n; i++) perm[i] = i;
    srand(1);
    for (size_t i = n - 1; i > 0; i--) { size_t j = (size_t)rand() % (i + 1), t = perm[i];
                                         perm[i] = perm[j]; perm[j] = t; }
    for (size_t i = 0; i < n; i++) *(size_t *)(buf + perm[i] * 64) = perm[(i + 1) % n] * 64;
    volatile size_t sink = 0;
    for (int r = 0; r < reps; r++) {
        double end = now() + gap;
        while (now() < end) {}
        uint64_t t0 = __rdtsc(); size_t p = 0;
        for (size_t i = 0; i < n; i++) p = *(size_t *)(buf + p);
        uint64_t t1 = __rdtsc(); sink += p; p = 0;
        for (size_t i = 0; i < n; i++) p = *(size_t *)(buf + p);
        uint64_t t2 = __rdtsc(); sink += p;
        after[r] = (double)(t1 - t0) / n; warm[r] = (double)(t2 - t1) / n;
    }
    qsort(after, reps, sizeof *after, cmp); qsort(warm, reps, sizeof *warm, cmp);
    printf("%.2f %.2f\n", after[reps / 2], warm[reps / 2]);
    return 0;
}
"""

_GAPS = (0.0001, 0.001, 0.005, 0.02, 0.05)


def _chase(binary: Path, kb: int, gap: float, reps: int) -> tuple[float, float]:
    out = subprocess.run(["taskset", "-c", "0", str(binary), str(kb), str(gap), str(reps)],
                         check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def _python_job(gap: float, reps: int) -> float:
    """Median thread-CPU us of one Ghosts parse after ``gap`` s of spinning (0: at once)."""
    from crowdtrack.wire.messages import parse
    from crowdtrack.wire.pipeline import Ghosts

    rng = np.random.default_rng(0)
    b = 120
    payload = Ghosts(stream="s", frame=5, tile=1, ids=np.arange(b, dtype=np.int64),
                     origin=rng.integers(0, 1000, (b, 2)), sizes=np.ones(b, np.int64),
                     pos=rng.random((b, 2)) * 1000, cost=rng.random(b)).encode()
    for _ in range(50):
        parse(payload)
    took = []
    for _ in range(reps):
        end = time.perf_counter() + gap
        while time.perf_counter() < end:
            pass
        t0 = time.thread_time_ns()
        parse(payload)
        took.append((time.thread_time_ns() - t0) / 1e3)
    return float(np.median(took))


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--kb", type=int, default=512, help="working set of the chase, KB "
                   "(default 512: fits a core's L2 here)")
    p.add_argument("--reps", type=int, default=60, help="repeats a gap (default 60)")
    p.add_argument("--load", action="store_true", help="stream through 32 MB on core 1 "
                   "meanwhile")
    p.add_argument("--json", help="also write the table here")
    args = p.parse_args(argv)
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or shutil.which("taskset") is None:
        print("cachedecay: needs a C compiler (cc) and taskset", file=sys.stderr)
        return 2
    if args.kb < 4 or args.reps < 1:
        print(f"cachedecay: --kb {args.kb} --reps {args.reps}: give at least 4 KB and 1 "
              "repeat", file=sys.stderr)
        return 2
    if args.load and len(os.sched_getaffinity(0)) < 2:
        print("cachedecay: --load needs cores 0 and 1", file=sys.stderr)
        return 2
    load = None
    with tempfile.TemporaryDirectory() as tmp:
        src, binary = Path(tmp) / "chase.c", Path(tmp) / "chase"
        src.write_text(_C)
        built = subprocess.run([cc, "-O2", "-o", str(binary), str(src)],
                               capture_output=True, text=True)
        if built.returncode != 0:  # the probe reads the TSC: x86-64 only
            print(f"cachedecay: the chase did not compile (x86-64 and a C compiler "
                  f"needed):\n{built.stderr.strip()}", file=sys.stderr)
            return 2
        if args.load:
            load = subprocess.Popen(["taskset", "-c", "1", sys.executable, "-c",
                                     "import numpy as np\na = np.ones(1 << 22)\n"
                                     "while True: a.sum()"])
        try:
            os.sched_setaffinity(0, {0})
            rows = []
            job_now = _python_job(0.0, args.reps * 10)
            for gap in _GAPS:
                after, warm = _chase(binary, args.kb, gap, args.reps)
                rows.append({"gap_ms": gap * 1e3, "chase_after_cycles": after,
                             "chase_at_once_cycles": warm,
                             "python_after_us": _python_job(gap, args.reps),
                             "python_at_once_us": job_now})
        finally:
            if load is not None:
                load.kill()
                load.wait()
    print(f"{args.kb} KB chase and a Ghosts parse after a gap, core 0"
          f"{' (32 MB streamed on core 1 meanwhile)' if args.load else ''}")
    print(f"{'gap ms':>7s}  {'chase after':>11s}  {'at once':>7s}  {'parse after':>11s}  "
          f"{'at once':>7s}")
    print(f"{'':>7s}  {'cycles/line':>11s}  {'':>7s}  {'us':>11s}  {'':>7s}")
    for r in rows:
        print(f"{r['gap_ms']:7.1f}  {r['chase_after_cycles']:11.1f}  "
              f"{r['chase_at_once_cycles']:7.1f}  {r['python_after_us']:11.1f}  "
              f"{r['python_at_once_us']:7.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"kb": args.kb, "load": args.load,
                                               "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
