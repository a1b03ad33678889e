"""``crowdtrack bench pipeline``: the distributed pipeline against the single process.

For each target count, a generated 1080p stadium scene is tracked by
``crowdtrack track`` (in process, the reference) and by ``crowdtrack run`` with
the given tiles on each worker count (real processes over zenoh on loopback).
Reported per run: equivalence with the reference (share of points within 0.5 px,
ids that differ), frames per second, latency from ingest publishing a frame to
the merger publishing its tracks (p50, p99), and bytes per frame on the wire
into each worker (its tiles' crops, the merger's state) and out of it (its
proposals).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

from crowdtrack.bench.table import format_table, write_json

__all__ = ["compare_tracks", "run_pipeline_bench", "stadium_reference"]

#: stadium people per requested seeded target (about 92% of the people are seeded)
_PEOPLE_PER_TARGET = 1.09


def compare_tracks(ref, other) -> dict:
    """Equivalence of two Tracks tables: rows matched by (frame, id)."""
    a = {(int(f), int(i)): xy for f, i, xy in zip(ref.frame, ref.ids, ref.xy, strict=True)}
    b = {(int(f), int(i)): xy for f, i, xy in zip(other.frame, other.ids, other.xy,
                                                   strict=True)}
    common = sorted(set(a) & set(b))
    d = np.array([np.linalg.norm(a[k] - b[k]) for k in common]) if common else np.zeros(0)
    return {
        "points": len(a), "matched": len(common),
        "only_reference": len(set(a) - set(b)), "only_pipeline": len(set(b) - set(a)),
        "within_half_px": float(np.mean(d <= 0.5)) if d.size else None,
        "max_px": float(d.max()) if d.size else None,
    }


def stadium_reference(out: Path, targets: int, frames: int, seed: int,
                      size: tuple[int, int] | None = None):
    """A stadium scene of about ``targets`` seeded people generated into ``out`` and
    tracked by ``crowdtrack track`` in this process (the reference of the pipeline
    benches). Returns ``(info, files, seeds, ref, summary, gt, acc15)``: the scene's
    summary, its files, its seeds, the reference Tracks and run summary, the ground
    truth of the frames tracked and the reference's acc@15 on them."""
    from crowdtrack.eval import evaluate
    from crowdtrack.io.tables import GroundTruth, read_ground_truth, read_seeds
    from crowdtrack.scenes.command import synthesize
    from crowdtrack.scenes.scene import find_scene
    from crowdtrack.tracking.command import run_tracker
    from crowdtrack.tracking.config import TrackerConfig

    info = synthesize(argparse.Namespace(
        scene="stadium", out=out, people=int(round(targets * _PEOPLE_PER_TARGET)),
        frames=frames, size=size, target_size=None, fps=None, seed=seed))
    files = find_scene(out)
    seeds, gt = read_seeds(files.seeds), read_ground_truth(files.gt)
    ref, summary = run_tracker(str(files.video), seeds, TrackerConfig(), frames=frames)
    upto = gt.frame < summary["frames"]
    gt = GroundTruth(frame=gt.frame[upto], ids=gt.ids[upto], xy=gt.xy[upto], wh=gt.wh[upto])
    return info, files, seeds, ref, summary, gt, evaluate(gt, ref).accuracy[15]


def _crop_bytes(width: int, height: int, tiles: str, margin: int) -> list[int]:
    from crowdtrack.tiling import Grid, parse_tiles

    grid = Grid(width, height, *parse_tiles(tiles))
    out = []
    for t in range(grid.tiles):
        x0, y0, x1, y1 = grid.crop(t, margin)
        out.append((x1 - x0) * (y1 - y0) * 3)
    return out


def run_pipeline_bench(args: argparse.Namespace) -> int:
    from crowdtrack.eval import evaluate
    from crowdtrack.io.tables import read_tracks
    from crowdtrack.run import default_tiles, run_pipeline
    from crowdtrack.tiling import round_robin
    from crowdtrack.tracking.config import TrackerConfig
    from crowdtrack.tracking.tiled import crop_margin, stream_size

    targets = [int(t) for t in args.targets.split(",")]
    workers = [int(w) for w in args.workers.split(",")]
    rows, runs = [], []
    cfg = TrackerConfig()
    with tempfile.TemporaryDirectory(prefix="crowdtrack-bench-pipeline-") as tmp:
        for n in targets:
            info, files, seeds, ref, s, gt_cut, acc = stadium_reference(
                Path(tmp) / f"stadium-{n}", n, args.frames, args.seed)
            size = stream_size(seeds)
            margin = crop_margin(cfg, size)
            ref_path = Path(tmp) / f"track-{n}.csv"
            rows.append([len(seeds.ids), "track", "-", s["frames"], s["fps"], "-", "-", "-",
                         "-", "-", acc])
            runs.append({"targets": len(seeds.ids), "mode": "track", "summary": s,
                         "acc15": acc})
            for w in workers:
                tiles = args.tiles or default_tiles(w)
                crops = _crop_bytes(info["width"], info["height"], tiles, margin)
                out = Path(tmp) / f"run-{n}-{w}.csv"
                stats = run_pipeline(str(files.video), str(files.seeds), str(out), workers=w,
                                     tiles=tiles, frames=args.frames, log=lambda _: None)
                tracks = read_tracks(out)
                eq = compare_tracks(ref, tracks)
                acc_run = evaluate(gt_cut, tracks).accuracy[15]
                served = round_robin(min(w, len(crops)), len(crops))
                prop = stats.get("proposal_bytes_per_frame", {})
                into = [sum(crops[t] for t in ts) + stats.get("state_bytes_per_frame", 0)
                        for ts in served]
                out_of = [sum(prop.get(str(t), 0) for t in ts) for ts in served]
                rows.append([len(seeds.ids), f"run {tiles}", w, stats["frames"] + 1,
                             stats["fps"], stats["latency_p50_ms"], stats["latency_p99_ms"],
                             round(float(np.mean(into)) / 1e6, 2),
                             round(float(np.mean(out_of)) / 1e3, 1),
                             100 * eq["within_half_px"] if eq["within_half_px"] is not None
                             else "-", acc_run])
                runs.append({"targets": len(seeds.ids), "mode": "run", "workers": w,
                             "tiles": tiles, "stats": stats, "equivalence": eq,
                             "acc15": acc_run, "bytes_in_per_worker": into,
                             "bytes_out_per_worker": out_of, "margin": margin})
                ref_path.write_text("")  # keep the folder small
    headers = ["targets", "mode", "workers", "frames", "frames/s", "p50 ms", "p99 ms",
               "MB in/worker/frame", "kB out/worker/frame", "% within 0.5 px", "acc@15"]
    print(format_table(headers, rows))
    print("latency: ingest publishes a frame -> the merger publishes its tracks (credit "
          "window 4 frames); bytes in: the worker's raw tile crops + the merger's state; out: "
          "its proposals")
    if args.json:
        write_json(Path(args.json), {"benchmark": "pipeline", "tiles": args.tiles or "default",
                                     "frames": args.frames, "cores": os.cpu_count(),
                                     "runs": runs})
    return 0
