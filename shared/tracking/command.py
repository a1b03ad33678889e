"""``crowdtrack track VIDEO --seeds SEEDS.csv --out TRACKS.csv``: offline, one process."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from crowdtrack.errors import InputError
from crowdtrack.io.video import open_video
from crowdtrack.progress import Progress
from crowdtrack.tracking.names import NO_DETECT_HELP, TERMS

if TYPE_CHECKING:
    from crowdtrack.io.tables import Births, Seeds, Tracks
    from crowdtrack.tracking.config import TrackerConfig

__all__ = ["add_parser", "check_seeds", "run_tracker", "tracks_table"]


def tracks_table(rows) -> Tracks:
    """One :class:`Tracks` table from per-frame ``FrameTracks`` rows, in order."""
    import numpy as np

    from crowdtrack.io.tables import Tracks

    return Tracks(
        frame=np.concatenate([np.full(r.ids.size, r.frame, np.int64) for r in rows]),
        ids=np.concatenate([r.ids for r in rows]),
        xy=np.concatenate([r.xy for r in rows]).reshape(-1, 2),
        wh=np.concatenate([r.wh for r in rows]).reshape(-1, 2),
        score=np.concatenate([r.score for r in rows]),
        state=np.concatenate([r.state for r in rows]),
    )


def check_seeds(seeds: Seeds, width: int, height: int, path: Path, *,
                max_targets: int | None = None) -> None:
    """Every seed's centre must lie inside the ``width x height`` image, and there may be
    at most ``max_targets`` of them (``[pipeline] max_targets``)."""
    import numpy as np

    if max_targets is not None and len(seeds.ids) > max_targets:
        raise InputError(
            f"{len(seeds.ids)} seeds for {path}, more than the {max_targets} people a stream may "
            "track ([pipeline] max_targets in the configuration; each costs ~50 kB); is this "
            "the right file? Raise the limit if the machine has the memory")

    x, y = seeds.xy[:, 0], seeds.xy[:, 1]
    out = np.flatnonzero((x < 0) | (y < 0) | (x >= width) | (y >= height))
    if out.size:
        i = int(out[0])
        raise InputError(
            f"{path}: id {seeds.ids[i]} at ({x[i]:g}, {y[i]:g}) is outside the {width}x{height} "
            f"video ({out.size} seed{'s' if out.size > 1 else ''} outside); is this the seeds "
            "file of this video?"
        )


def run_tracker(
    video: str, seeds: Seeds, config: TrackerConfig, *, frames: int | None = None,
    progress: Progress | None = None, on_problem=None, births: Births | None = None,
) -> tuple[Tracks, dict]:
    """Track ``seeds`` through ``video``; returns all rows and a summary.

    ``births``: targets appearing later (each seen in its ``frame``, tracked from the
    next). ``on_problem`` is passed to :class:`~crowdtrack.tracking.tracker.Tracker`."""
    import numpy as np

    from crowdtrack.io.ahead import read_ahead
    from crowdtrack.tracking.entries import user_id_problem
    from crowdtrack.tracking.patches import features
    from crowdtrack.tracking.tracker import Tracker

    info, stream = open_video(video)
    check_seeds(seeds, info.width, info.height, Path(str(video)),
                max_targets=config.pipeline.max_targets)
    total = frames or info.frames
    t0 = time.perf_counter()
    first = next(stream)
    for what, ids in (("--seeds", seeds.ids), ("--births", births.ids if births else [])):
        problem = user_id_problem(config.detector, ids)
        if problem:
            raise InputError(f"{what}: {problem}")
    tracker = Tracker(seeds, first, config, on_problem=on_problem)
    rows = [tracker.current()]
    ended = 0
    iterations = 0
    # the next frames are decoded and their features computed on a thread meanwhile
    # (compute.threads = 1: everything on this thread, one stage after the other)
    ahead = (read_ahead(stream, features) if config.compute.thread_count() != 1
             else ((img, None) for img in stream))
    try:
        for f, (img, feats) in enumerate(ahead, start=1):
            if frames is not None and f >= frames:
                break
            if img.shape[:2] != (info.height, info.width):
                raise InputError(f"{video}: frame {f} is {img.shape[1]}x{img.shape[0]}, the video "
                                 f"started at {info.width}x{info.height}")
            now = births.at(f) if births is not None and (births.frame == f).any() else None
            try:
                out = tracker.step(img, now, feats=feats)
            except ValueError as exc:
                if now is None:
                    raise
                raise InputError(f"births at frame {f}: {exc}") from None
            rows.append(out)
            ended += out.ended.size
            iterations += out.iterations
            if progress is not None and total:
                progress(f + 1, total)
    finally:
        ahead.close()
    seconds = time.perf_counter() - t0
    tracks = tracks_table(rows)
    last = rows[-1]
    summary = {
        "frames": len(rows),
        "targets": len(seeds),
        "seconds": seconds,
        "fps": len(rows) / max(seconds, 1e-9),
        "ended": ended,
        "lost": int(np.sum(last.state == "lost")),
        "born": len(set(tracks.ids.tolist()) - set(seeds.ids.tolist())),
        "live": int(last.ids.size),
        "iterations_per_frame": iterations / max(len(rows) - 1, 1),
    }
    return tracks, summary


def _run(args: argparse.Namespace) -> int:
    from crowdtrack.io.tables import read_births, read_seeds, write_tracks
    from crowdtrack.tracking.config import load_config

    config = load_config(args.config, no_detect=args.no_detect)
    if args.print_config:
        print(config.to_toml())
        return 0
    if args.video is None or args.seeds is None or args.out is None:
        raise InputError("VIDEO, --seeds and --out are required (or --print-config)")
    if args.appearance:
        config = config.model_copy(update={
            "appearance": config.appearance.model_copy(update={"model": args.appearance})})
    if args.terms:
        config = config.with_terms({t.strip() for t in args.terms.split(",") if t.strip()})
    if args.no_speedup:
        config = config.model_copy(update={
            "candidates": config.candidates.model_copy(update={"speedup": False})})
    if args.frames is not None and args.frames < 1:
        raise InputError(f"--frames: {args.frames} must be >= 1")
    if args.counts and not config.counting.enabled:
        raise InputError(f"--counts {args.counts}: the configuration has no [counting] zones "
                         "or lines to count (docs/COUNTING.md)")
    seeds = read_seeds(args.seeds)
    births = read_births(args.births) if args.births else None
    tracks, s = run_tracker(args.video, seeds, config, frames=args.frames, births=births,
                            progress=Progress("track", enabled=None if not args.quiet else False))
    write_tracks(args.out, tracks)
    if args.counts:
        _write_counts(args.counts, tracks, config, args.video)
    print(
        f"{args.out}: {s['frames']} frames, {s['targets']} targets, {s['fps']:.1f} frames/s "
        f"({1e3 * s['seconds'] / max(s['frames'] * s['targets'], 1):.3f} ms per target-frame), "
        f"{s['live']} live at the end ({s['lost']} lost), {s['born']} born, {s['ended']} ended",
        file=sys.stdout,
    )
    return 0


def _write_counts(path: str, tracks, config: TrackerConfig, video: str) -> None:
    """``--counts``: the [counting] zones' and lines' counts of every frame."""
    from crowdtrack.analytics.counting import count_tracks, write_counts

    info, _ = open_video(video)
    write_counts(path, count_tracks(tracks, config.counting, info.fps))


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``track``."""
    p = sub.add_parser(
        "track",
        help="track seeded targets through a video (offline, one process)",
        description=(
            "Track every seeded target through VIDEO with the BQP tracker (appearance, motion, "
            "neighbourhood motion, spatial proximity and group terms solved jointly by "
            "Frank-Wolfe with SWAP steps) and write one row per live target per frame."
        ),
    )
    p.add_argument("video", nargs="?", metavar="VIDEO", help="video file, image folder or URL")
    p.add_argument("--seeds", type=Path, help="seeds CSV (id,x,y,w,h at frame 0)")
    p.add_argument("--out", type=Path, help="tracks CSV to write (frame,id,x,y,w,h,score,state)")
    p.add_argument("--births", type=Path, help="targets appearing later: CSV frame,id,x,y,w,h "
                   "(each seen in its frame, tracked from the next; ids never reused)")
    p.add_argument("--config", type=Path, help="tracker configuration (TOML); see --print-config")
    p.add_argument("--counts", type=Path, metavar="CSV", help="also write the counts of the "
                   "configuration's [counting] zones and lines, every frame, to this CSV "
                   "(docs/COUNTING.md)")
    p.add_argument("--no-detect", action="store_true", help=NO_DETECT_HELP)
    p.add_argument("--appearance", choices=["kcf", "ncc"], help="appearance model (default kcf)")
    p.add_argument("--terms", help=f"comma-separated terms to use, from {','.join(TERMS)} "
                   "(appearance is always on; default: all)")
    p.add_argument("--no-speedup", action="store_true",
                   help="dense candidate grid instead of the paper's speed-up")
    p.add_argument("--frames", type=int, help="stop after this many frames")
    p.add_argument("--print-config", action="store_true",
                   help="print the configuration (defaults or --config) as TOML and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_run)
