"""``crowdtrack bench births``: how many people entering get a track, how many births are
false (issue 6). Generated scenes where people walk in over time are tracked from the
people of frame 0 with the default configuration (the detector on) and scored by
:func:`crowdtrack.eval.births.birth_metrics` (share tracked within 10 frames of
entering, false births per 1,000 frames); the same scenes with ``--no-detect`` give the
cost of the detector. See docs/TRACKER.md, "Births"."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from crowdtrack.bench.table import format_table, write_json

__all__ = ["run_births_bench"]

#: scene, options: people walk in at the image border (crossing, marathon), at doors in
#: the walls (concourse), or as real people do (grand-central's recorded trajectories)
SCENES = {
    "crossing": {"size": (640, 360)},
    "concourse": {"size": None},
    "marathon": {"size": None},
    "grand-central": {"size": None},
}


def _one(name: str, opts: dict, frames: int, seed: int, work: Path, detect: bool) -> dict:
    from crowdtrack.eval.births import birth_metrics
    from crowdtrack.io.tables import read_ground_truth, read_seeds
    from crowdtrack.scenes.command import synthesize
    from crowdtrack.tracking.command import run_tracker
    from crowdtrack.tracking.config import load_config

    d = work / f"{name}-{seed}-{frames}"
    if not (d / "gt.csv").exists():
        synthesize(argparse.Namespace(scene=name, out=d, people=None, frames=frames,
                                      size=opts["size"], target_size=None, fps=None,
                                      seed=seed))  # a family takes frames and seed only
    seeds = read_seeds(d / "seeds.csv")
    gt = read_ground_truth(d / "gt.csv")
    video = next(p for p in d.iterdir() if p.stem == "video")
    config = load_config(None, no_detect=not detect)
    t0 = time.perf_counter()
    tracks, summary = run_tracker(str(video), seeds, config, frames=frames)
    seconds = time.perf_counter() - t0
    r = birth_metrics(gt, tracks, seeds.ids)
    return {"scene": name, "seed": seed, "detect": detect, "seconds": seconds,
            "fps": summary["fps"], **r.as_dict()}


def run_births_bench(args: argparse.Namespace) -> int:
    """Run, print the table, write JSON if asked."""
    from crowdtrack.scenes.names import FAMILY_NAMES

    split = getattr(args, "split", None)
    names = list(args.scenes) + [n for n, s in FAMILY_NAMES.items() if s == split]
    names = names or list(SCENES)
    unknown = [n for n in names if n not in SCENES and n not in FAMILY_NAMES]
    if unknown:
        from crowdtrack.errors import InputError

        raise InputError(f"bench births: unknown scene {unknown[0]!r}; choose from "
                         f"{', '.join(SCENES)} or a scene family")
    rows = []
    with tempfile.TemporaryDirectory(prefix="crowdtrack-births-") as tmp:
        work = Path(args.out) if args.out else Path(tmp)
        for name in names:
            for detect in (True, False):
                r = _one(name, SCENES.get(name, {"size": None}), args.frames, args.seed, work,
                         detect)
                rows.append(r)
                print(f"  {name}: detect={detect} share {r['share']} false {r['false']} "
                      f"({r['seconds']:.0f} s)", flush=True)
    table = format_table(
        ["scene", "detector", "entering", "tracked <=10 fr", "share", "delay p50 (fr)",
         "births", "false", "false /1000 fr", "dropped tentative", "frames/s"],
        [[r["scene"], "on" if r["detect"] else "off", r["entering"], r["tracked"],
          float(np.nan if r["share"] is None else r["share"]),
          float(np.nan if r["delay_median"] is None else r["delay_median"]), r["born"],
          r["false"], r["false_per_1000"], r["dropped"], r["fps"]] for r in rows])
    print(table)
    if args.json:
        write_json(Path(args.json), {"frames": args.frames, "seed": args.seed, "rows": rows})
    return 0
