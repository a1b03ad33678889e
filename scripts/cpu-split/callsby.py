"""Which of crowdtrack's functions make a tile's calls, per tile and frame, in one process.

Profile ``tilesplit.py`` twice with cProfile, for a few frames and for more (start-up
then cancels out), and give both here: the calls each function of the project makes
(to anything: numpy, builtins, its own helpers) in the frames between, per tile and frame.
docs/PIPELINE.md ("What it would take, in calls") uses it.

    crowdtrack synth stadium --people 2700 --frames 20 --seed 0 --out st20
    python -m cProfile -o /tmp/a.prof scripts/cpu-split/tilesplit.py st20 2x4 --look --frames 4
    python -m cProfile -o /tmp/b.prof scripts/cpu-split/tilesplit.py st20 2x4 --look --frames 12
    python scripts/cpu-split/callsby.py /tmp/a.prof /tmp/b.prof --frames 8 --tiles 8
"""
from __future__ import annotations

import argparse
import collections
import pstats
import sys


def _made(path: str) -> collections.Counter:
    """Calls made by each caller ``(file, line, name)`` over the profiled run."""
    made: collections.Counter = collections.Counter()
    for _callee, (_cc, _nc, _tt, _ct, callers) in pstats.Stats(path).stats.items():
        for caller, (_c, n, _t, _cum) in callers.items():
            made[caller] += n
    return made


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("fewer", help="cProfile output of the shorter run")
    p.add_argument("more", help="cProfile output of the longer run")
    p.add_argument("--frames", type=int, required=True, help="frames the longer run adds")
    p.add_argument("--tiles", type=int, default=1, help="tiles of the runs (default 1)")
    p.add_argument("--top", type=int, default=40)
    args = p.parse_args(argv)
    a, b = _made(args.fewer), _made(args.more)
    per = args.frames * args.tiles
    rows = sorted(((b[k] - a.get(k, 0)) / per, k) for k in b
                  if "/shared/" in k[0] or "/services/" in k[0] or "crowdtrack" in k[0])
    total = sum(n for n, _ in rows)
    print(f"calls a tile and frame made by the project's functions: {total:.0f}")
    for n, (path, line, name) in reversed(rows[-args.top:]):
        print(f"{n:8.1f}  {path.split('/')[-1]}:{line} {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
