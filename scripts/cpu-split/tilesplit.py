"""The tiles' CPU in one process, without the services: the tracking library alone.

Runs :class:`~crowdtrack.tracking.tiled.TileTracker` for every tile of a grid and the
:class:`~crowdtrack.tracking.tiled.TileMerger` on a scene's frames, as the workers and
the merger do (ghosts sent early, learning ahead, each tile on its part of the state),
all on one thread (``compute.threads = 1``, OpenCV on one thread), and prints the thread
CPU of each step of a frame, optionally split by function. Two grids on the same scene
give the tiles' own cost (e.g. 1x1 against 2x4: docs/PIPELINE.md, "Session 14"); two
builds on the same grid, interleaved, what a change bought. Set
``OPENBLAS_NUM_THREADS=1``.

Usage:

    crowdtrack synth stadium --people 2700 --frames 40 --seed 0 --out st40
    OPENBLAS_NUM_THREADS=1 python scripts/cpu-split/tilesplit.py st40 2x4 [--split]
        [--frames 40] [--even] [--look [--guess]] [--dump states.npz] [--profile out.prof]
    OPENBLAS_NUM_THREADS=1 python scripts/cpu-split/tilesplit.py st40 "1x1 2x4" --look
    python scripts/cpu-split/tilesplit.py --compare a.npz b.npz

Several grids (separated by spaces; a grid may give its cuts, ``2x4@x=534,1021,1364@y=648``)
run in one process, frame by frame in turn, so that the machine's drift (a fifth between
two runs a minute apart) hits them alike: each prints its CPU against the first's, and
its tiles' CPU with their owned and replica targets.

``--cold MB``: every step of every tile starts with the caches wiped (MB written first, not
clocked), as a worker's step in the bench starts after other hosts ran (docs/PIPELINE.md,
"Session 28"). ``--look``: each tile looks at its next crop (its pixel work) before the state is
applied, as a worker with one thread does while the state comes in; ``--guess``: it
also responds on it ahead of the state (:meth:`TileTracker.respond_ahead`). ``--split``: the
exclusive thread CPU of the library's functions (a function's time less that of the
wrapped functions it calls), ms a frame summed over the tiles. ``--dump``: the merged
positions of every frame, for ``--compare`` (two builds must agree bit for bit).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from collections import Counter, defaultdict

import cpusplit  # beside this file: the same exclusive clock as in the services
import numpy as np

import crowdtrack

_PROJECT = crowdtrack.__file__.rsplit("/", 1)[0] + "/"  # the library's own files (--calls-by)


def _install() -> None:
    from crowdtrack.tracking import appearance, dynamics, entries, occlusion, tiled, tracker

    wrapped = {
        tiled.TileTracker: ("prepare", "finish", "apply", "admit", "learn_ahead", "handoff",
                            "_ghosts", "needs_models", "needs", "_offered", "_take_models", "look",
                            "owns", "region", "_in_other_region"),
        tracker.Tracker: ("search", "_search", "_search_rows", "solve", "pair_matrix", "learn",
                          "learn_ahead", "learn_afresh", "_static", "_cut", "select", "birth",
                          "add_unmodelled", "add", "relearn", "respond_ahead", "_respond"),
        dynamics.Dynamics: ("neighbour_prediction", "load", "keep", "extend", "footprints",
                            "update_mask"),
        appearance.KCF: ("respond", "prepare_update", "update_prepared", "init", "select",
                         "extend", "assign", "take", "update", "keep", "kept"),
        entries.MotionPeaks: ("__call__",),
        occlusion.StaticAge: ("update", "share"),
    }
    for owner, names in wrapped.items():
        for n in names:
            cpusplit.wrap(owner, n, f"{owner.__name__}.{n}", always=True)
    for module, names in ((tracker, ("features", "candidates", "solve_bqp", "grey", "_joined",
                                     "_assemble", "subpixel_shift", "candidate_pairs")),
                          (tiled, ("_replica_candidates", "index_of", "_subset", "_block_rows",
                                   "_in_region", "subpixel_shift", "tile_parts")),
                          (dynamics, ("coherence", "neighbour_motion"))):
        for n in names:
            cpusplit.wrap(module, n, f"{module.__name__.rsplit('.', 1)[-1]}.{n}", always=True)


def _run(args: argparse.Namespace) -> int:
    import cv2

    from crowdtrack.io.tables import read_seeds
    from crowdtrack.io.video import open_video
    from crowdtrack.scenes.scene import find_scene
    from crowdtrack.tracking.config import TrackerConfig
    from crowdtrack.tracking.tiled import crop_margin, halo_width, stream_size

    if args.split:
        _install()
    cv2.setNumThreads(1)
    files = find_scene(args.scene)
    seeds = read_seeds(files.seeds)
    info, frames_in = open_video(str(files.video))
    frames = list(itertools.islice(frames_in, args.frames))
    cfg = TrackerConfig.model_validate({"compute": {"threads": 1}})
    size = stream_size(seeds)
    halo, margin = halo_width(cfg, size), crop_margin(cfg, size)
    specs = [t.strip() for t in args.tiles.split(" ") if t.strip()]
    if args.dump and len(specs) > 1:
        print("--dump takes one grid", file=sys.stderr)
        return 2
    runs = [_GridRun(spec, args, cfg, seeds, info, frames, size, halo, margin) for spec in specs]
    prof = None
    for f in range(1, len(frames)):
        if args.profile and f == 3:  # the steady state: after the first frames' set-up
            import cProfile
            prof = cProfile.Profile()
            prof.enable()
        for r in runs:  # frame by frame, so that the machine's drift hits every grid alike
            r.step(f)
    if prof is not None:
        prof.disable()
        prof.dump_stats(args.profile)
    n = len(frames) - 1
    for r in runs:
        r.report(n, len(seeds.ids), base=runs[0] if len(runs) > 1 else None)
    if args.dump:
        np.savez(args.dump, *runs[0].merged)
    return 0


class _GridRun:
    """One grid's tiles and merger, stepped a frame at a time, with its own clocks."""

    def __init__(self, spec, args, cfg, seeds, info, frames, size, halo, margin):
        from crowdtrack.tiling import Grid, balanced_tiling, parse_tiles, parse_tiling
        from crowdtrack.tracking.tiled import TileMerger, TileTracker

        self.spec, self.args, self.frames, self.halo, self.margin = spec, args, frames, halo, margin
        rows, cols = parse_tiles(spec)
        self.grid = grid = (
            parse_tiling(spec).grid(info.width, info.height) if "@" in spec else
            Grid(info.width, info.height, rows, cols) if args.even or rows * cols == 1 else
            balanced_tiling(seeds.xy, rows, cols, info.width, info.height, halo=halo)
            .grid(info.width, info.height))
        self.cut = {}
        self.tiles = [TileTracker(t, grid, cfg, seeds, *self.crop(frames[0], t), size, halo)
                      for t in range(grid.tiles)]
        self.merger = TileMerger(seeds, cfg, grid, size)
        self.steps: Counter = Counter()
        self.per_tile: Counter = Counter()
        self.split: Counter = Counter()
        self.calls: Counter = Counter()
        self.step_calls: Counter = Counter()  # --calls: function calls made by each step
        self.calls_by: dict[str, Counter] = defaultdict(Counter)  # --calls-by: step -> maker
        self.total = 0.0
        self.merged = []
        # --cold: a buffer written before each step (larger than the caches), and the
        # CPU that took, left out of the totals
        self.wipe = np.zeros(int(args.cold * (1 << 20)) // 8) if args.cold else None
        self.wiped = 0.0

    def crop(self, img, t):  # one array for each crop, contiguous, as a worker's inbox holds it
        cut = self.cut
        if (id(img), t) not in cut:
            recent = list(dict.fromkeys(k[0] for k in cut))[-1:] + [id(img)]
            for k in [k for k in cut if k[0] not in recent]:  # this frame's and the next's
                del cut[k]
            x0, y0, x1, y1 = self.grid.crop(t, self.margin)
            cut[id(img), t] = np.ascontiguousarray(img[y0:y1, x0:x1]), (x0, y0)
        return cut[id(img), t]

    def clock(self, name, fn, *a, **k):
        if self.args.cold:  # every step starts with the caches wiped (not clocked)
            t = time.thread_time()
            np.add(self.wipe, 1.0, out=self.wipe)
            self.wiped += time.thread_time() - t
        if self.args.calls:  # every Python and C function the step calls, counted
            n = [0]
            by = self.calls_by[name] if self.args.calls_by else None

            def count(frame, event, arg):
                if event == "call" or event == "c_call":
                    n[0] += 1
                    if by is not None:  # the nearest of the project's functions makes it
                        f = frame.f_back if event == "call" else frame
                        while f is not None and not f.f_code.co_filename.startswith(_PROJECT):
                            f = f.f_back
                        if f is not None:
                            c = f.f_code
                            by[f"{c.co_filename.rsplit('/', 1)[-1]}:{c.co_firstlineno} "
                               f"{c.co_name}"] += 1

            sys.setprofile(count)
        t0 = time.thread_time()
        try:
            out = fn(*a, **k)
        finally:
            if self.args.calls:
                sys.setprofile(None)
                self.step_calls[name] += n[0]
        dt = time.thread_time() - t0
        self.steps[name] += dt
        owner = getattr(fn, "__self__", None)
        if isinstance(getattr(owner, "tile", None), int):  # a TileTracker's step
            self.per_tile[owner.tile] += dt
        return out

    def step(self, f: int) -> None:
        from crowdtrack.tracking.tiled import tile_parts

        args, frames, tiles, clock, crop = self.args, self.frames, self.tiles, self.clock, self.crop
        cpu0, calls0 = Counter(cpusplit.CPU), Counter(cpusplit.CALLS)
        start, wiped = time.thread_time(), self.wiped
        sent = []  # the ghosts every tile sent, as the neighbours receive them
        for tt in tiles:
            clock("prepare", tt.prepare, *crop(frames[f], tt.tile), f, on_ghosts=sent.append)
        answers = {tt.tile: clock("finish", tt.finish, sent) for tt in tiles}
        for tt in tiles:
            clock("learn_ahead", tt.learn_ahead)
        if args.look and f + 1 < len(frames):  # as a worker does while the state comes
            for tt in tiles:
                clock("look", tt.look, *crop(frames[f + 1], tt.tile))
                if args.guess:  # and responds ahead, as a worker with one thread
                    clock("respond_ahead", tt.respond_ahead, *crop(frames[f + 1], tt.tile))
        m = clock("merge", self.merger.merge, answers)
        self.merged.append(np.column_stack([m.state["ids"].astype(np.float64),
                                            m.state["pos"].reshape(-1, 2)]))
        parts = (clock("tile_parts", tile_parts, m.state, self.grid, self.halo)
                 if self.grid.tiles > 1 else {0: m.state})
        offers = [clock("handoff", tt.handoff, clock("apply", tt.apply, parts[tt.tile]))
                  for tt in tiles]
        for tt in tiles:
            clock("admit", tt.admit, parts[tt.tile], offers)
        self.total += time.thread_time() - start - (self.wiped - wiped)
        self.split.update(Counter(cpusplit.CPU) - cpu0)
        self.calls.update(Counter(cpusplit.CALLS) - calls0)

    def report(self, n: int, people: int, base: _GridRun | None) -> None:
        total, args = self.total, self.args
        ratio = (f", {total / base.total:.3f}x {base.spec}"
                 if base is not None and base is not self else "")
        print(f"{self.spec}: {self.grid.tiles} tiles ({self.grid}), {people} people, {n} frames: "
              f"{total:.2f} s CPU, {1000 * total / n:.1f} ms a frame{ratio}")
        if args.guess:
            guessed = sum(tt.tracker.guessed for tt in self.tiles)
            reused = sum(tt.tracker.reused for tt in self.tiles)
            print(f"  responded ahead {guessed} targets, {reused} taken "
                  f"({100 * reused / max(guessed, 1):.1f} %)")
        for k, v in self.steps.most_common():
            calls = (f" {self.step_calls[k] / n:9.0f} calls a frame"
                     f" ({self.step_calls[k] / n / self.grid.tiles:7.0f} a tile)"
                     if args.calls else "")
            print(f"  {k:12s} {1000 * v / n:8.1f} ms a frame{calls}")
        if args.calls:
            print(f"  {'all steps':12s} {sum(self.step_calls.values()) / n:20.0f} calls a frame")
        for k, by in sorted(self.calls_by.items(), key=lambda kv: -self.step_calls[kv[0]]):
            print(f"  {k}: calls a tile and frame by the project's function that makes them")
            for fn, c in by.most_common(args.calls_by):
                print(f"    {c / n / self.grid.tiles:8.1f}  {fn}")
        if self.grid.tiles > 1:
            own = [int(tt.modelled().sum()) for tt in self.tiles]
            rep = [len(tt.ids) - o for tt, o in zip(self.tiles, own, strict=True)]
            print("  tile  ms a frame  owned  replicas (at the end)")
            for t in range(self.grid.tiles):
                print(f"  {t:4d}  {1000 * self.per_tile[t] / n:10.1f}  {own[t]:5d}  {rep[t]:8d}")
        if args.split:
            print(f"{'function (exclusive CPU)':40s} {'ms a frame':>10s} {'calls a frame':>13s}")
            for k, v in self.split.most_common():
                print(f"{k:40s} {1000 * v / n:10.2f} {self.calls[k] / n:13.1f}")


def _compare(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    if a.files != b.files:
        print(f"{len(a.files)} frames against {len(b.files)}")
        return 1
    differ = 0
    for k in a.files:
        if a[k].shape != b[k].shape or not np.array_equal(a[k], b[k]):
            differ += 1
    print(f"{len(a.files)} frames, {differ} differ")
    return 1 if differ else 0


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scene", nargs="?", help="scene directory (crowdtrack synth)")
    p.add_argument("tiles", nargs="?",
                   help="RxC (or RxC@x=..@y=..), cut as run --balance unless --even; several "
                   "('1x1 2x4') run interleaved frame by frame, each against the first")
    p.add_argument("--frames", type=int, default=40, help="frames to track (default 40)")
    p.add_argument("--even", action="store_true", help="even cuts")
    p.add_argument("--split", action="store_true", help="CPU by function")
    p.add_argument("--look", action="store_true",
                   help="look at the next crops before the state is applied")
    p.add_argument("--guess", action="store_true", help="with --look: respond ahead too "
                   "(TileTracker.respond_ahead)")
    p.add_argument("--calls", action="store_true", help="count the Python and C function "
                   "calls of each step (exact; the clocks then measure the counting too)")
    p.add_argument("--calls-by", type=int, default=0, metavar="N",
                   help="with --calls: each step's N project functions that make the most "
                   "calls (the nearest of crowdtrack's frames on the stack)")
    p.add_argument("--profile", metavar="OUT", help="cProfile the frames from the third on "
                   "into OUT (pstats; the clocks then measure the profiler too)")
    p.add_argument("--cold", type=float, default=0.0, metavar="MB",
                   help="write MB of memory before every step of every tile (not clocked): "
                   "each step starts with the caches wiped, as a worker's does in the bench "
                   "when other hosts ran in between (64 is twice this machine's L3)")
    p.add_argument("--dump", help="write the merged positions of every frame here (.npz)")
    p.add_argument("--compare", nargs=2, metavar="NPZ", help="compare two --dump files")
    args = p.parse_args(argv)
    if args.cold < 0:
        p.error(f"--cold {args.cold:g}: give the MB to write before each step (0: none)")
    if args.compare:
        return _compare(*args.compare)
    if not args.scene or not args.tiles:
        p.error("give SCENE and TILES (or --compare A B)")
    return _run(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
