"""``crowdtrack demo``: the quick-start job — generate a dense scene, track it, score it.

The tracks come from the distributed pipeline (``crowdtrack run``: ingest, tile
workers and the merger as local processes over zenoh on loopback, default
configuration); ``--single`` uses the one-process tracker (``crowdtrack track``)
instead, ``--baseline`` scores the *static baseline* (every seeded target held
at its seed position: what a tracker that does nothing scores).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from crowdtrack.progress import Progress

if TYPE_CHECKING:
    from crowdtrack.io.tables import Seeds, Tracks

__all__ = ["add_parser", "static_baseline"]


def static_baseline(seeds: Seeds, frames: int) -> Tracks:
    """Tracks that hold every seed at its frame-0 position for ``frames`` frames."""
    import numpy as np

    from crowdtrack.io.tables import Tracks

    n = len(seeds)
    f = np.repeat(np.arange(frames, dtype=np.int64), n)
    return Tracks(
        frame=f,
        ids=np.tile(seeds.ids, frames),
        xy=np.tile(seeds.xy, (frames, 1)),
        wh=np.tile(seeds.wh, (frames, 1)),
        score=np.zeros(f.size),
    )


def _run(args: argparse.Namespace) -> int:
    from crowdtrack.eval import evaluate, format_summary
    from crowdtrack.io.tables import read_ground_truth, read_seeds, write_tracks
    from crowdtrack.scenes.command import synthesize

    out: Path = args.out
    scene_dir = out / args.scene
    synth_args = argparse.Namespace(
        scene=args.scene, out=scene_dir, people=None, frames=args.frames, size=None,
        target_size=None, fps=None, seed=args.seed,
    )
    s = synthesize(synth_args)
    print(
        f"scene: {args.scene}, {s['width']}x{s['height']}, {s['frames']} frames, "
        f"{s['people']} people ({s['seeded']} seeded), {s['present_mean']:g} per frame; "
        f"generated in {s['seconds']:.1f} s -> {scene_dir}"
    )
    seeds = read_seeds(scene_dir / "seeds.csv")
    tracks_path = out / "tracks.csv"
    if args.baseline:
        t0 = time.perf_counter()
        tracks = static_baseline(seeds, s["frames"])
        fps = s["frames"] / max(time.perf_counter() - t0, 1e-9)
        name = "static baseline"
    elif args.single:
        from crowdtrack.tracking.command import run_tracker
        from crowdtrack.tracking.config import TrackerConfig

        tracks, summary = run_tracker(str(scene_dir / s["video"]), seeds, TrackerConfig(),
                                      progress=Progress("track", lines=True))
        fps = summary["fps"]
        name = "BQP tracker (KCF, all terms, FW-SWAP), one process"
    else:
        from crowdtrack.io.tables import read_tracks
        from crowdtrack.run import run_pipeline

        summary = run_pipeline(str(scene_dir / s["video"]), str(scene_dir / "seeds.csv"),
                               str(tracks_path), workers=args.workers, tiles=args.tiles,
                               log=lambda text: print(text),
                               progress=Progress("run", lines=True))
        tracks = read_tracks(tracks_path)
        fps = summary.get("fps", 0.0)
        n = summary["workers"]
        name = (f"BQP tracker over zenoh: ingest -> {n} worker{'s' if n > 1 else ''} on "
                f"{summary['tiles']} tiles -> merger; latency p50 "
                f"{summary.get('latency_p50_ms') or 0:.0f} ms")
    write_tracks(tracks_path, tracks)
    print(f"tracker: {name}, {fps:.1f} frames/s for {len(seeds)} targets -> {tracks_path}")
    result = evaluate(read_ground_truth(scene_dir / "gt.csv"), tracks)
    print(format_summary(result, gt_name=str(scene_dir / "gt.csv"), tracks_name=str(tracks_path)))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``demo``."""
    p = sub.add_parser(
        "demo",
        help="the quick start: generate a dense crowd scene, track it, print accuracy",
        description=(
            "Generate a dense crowd scene, track it with the BQP tracker through the "
            "distributed pipeline (crowdtrack run: ingest, a tile worker, the merger over zenoh "
            "on loopback), and print frames/s and acc@T, MOTA, IDF1 and HOTA against its "
            "ground truth."
        ),
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"),
                   help="where the scene and tracks go (default out/demo)")
    p.add_argument("--scene", default="concourse", help="scene to generate (default concourse)")
    p.add_argument("--frames", type=int, default=100, help="frames to generate (default 100)")
    p.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    p.add_argument("--workers", type=int, default=1, help="tracker workers (default 1)")
    p.add_argument("--tiles", metavar="RxC", help="tiling (default as for crowdtrack run: "
                   "1x1 for one worker, 2x2 for two)")
    p.add_argument("--single", action="store_true",
                   help="track in one process (crowdtrack track) instead of the pipeline")
    p.add_argument("--baseline", action="store_true",
                   help="score the static baseline (seeds held still) instead of the tracker")
    p.set_defaults(run=_run)
