"""``crowdtrack bench tracker``: accuracy and speed of the tracker, and the ablation.

The ablation is the paper's Table 3 on our scenes: B (appearance only), +Mo
(motion), +SP (spatial proximity), +Gr (group), all terms, with the NCC
baseline and with KCF, and all terms without the candidate speed-up.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from crowdtrack.bench.table import format_table, write_json
from crowdtrack.errors import InputError

__all__ = ["ABLATION", "run_tracker_bench"]

#: name -> (appearance, terms, speed-up)
ABLATION = {
    "B (NCC)": ("ncc", (), True),
    "B+Mo (NCC)": ("ncc", ("motion",), True),
    "B+Mo+SP (NCC)": ("ncc", ("motion", "proximity"), True),
    "B+Mo+Gr (NCC)": ("ncc", ("motion", "group"), True),
    "all (NCC)": ("ncc", ("motion", "neighbourhood", "proximity", "group"), True),
    "all (KCF)": ("kcf", ("motion", "neighbourhood", "proximity", "group"), True),
    "all (KCF), no speed-up": ("kcf", ("motion", "neighbourhood", "proximity", "group"), False),
}


def _config(appearance: str, terms: tuple[str, ...], speedup: bool):
    from crowdtrack.tracking.config import TrackerConfig

    c = TrackerConfig().with_terms(set(terms))
    return c.model_copy(update={
        "appearance": c.appearance.model_copy(update={"model": appearance}),
        "candidates": c.candidates.model_copy(update={"speedup": speedup}),
    })


def _made(d: Path, frames: int | None, seed: int) -> bool:
    """Whether ``d`` holds a scene generated with ``frames`` frames (or more) and ``seed``
    asked for (``--keep``: scenes are generated once)."""
    import json

    try:
        meta = json.loads((d / "scene.json").read_text())
    except (OSError, ValueError):
        return False
    asked = meta.get("requested", {})
    return (asked.get("seed", seed) == seed and meta.get("seed") is not None
            and (frames is None or meta.get("frames", 0) >= frames))


def run_tracker_bench(args: argparse.Namespace) -> int:
    """Generate (or reuse) each scene, run the configurations, evaluate, tabulate."""
    from crowdtrack.eval import evaluate, save_accuracy_plot
    from crowdtrack.io.tables import GroundTruth, read_ground_truth, read_seeds
    from crowdtrack.scenes.command import synthesize
    from crowdtrack.scenes.scene import find_scene
    from crowdtrack.tracking.command import run_tracker

    names = list(ABLATION) if args.ablation else ["all (KCF)"]
    rows, results, curves = [], [], {}
    scenes = list(args.scenes)
    if getattr(args, "split", None):
        from crowdtrack.scenes.names import FAMILY_NAMES

        scenes += [n for n, s in FAMILY_NAMES.items() if s == args.split]
    if not scenes:
        raise InputError("give scene names or directories, or --split tune|report")
    with tempfile.TemporaryDirectory(prefix="crowdtrack-bench-") as tmp:
        keep = Path(args.keep) if getattr(args, "keep", None) else Path(tmp)
        for scene in scenes:
            if Path(scene).is_dir():
                files = find_scene(scene)
                label = Path(scene).name
            else:
                d = keep / f"{scene}-seed{args.seed}"
                if not _made(d, args.frames, args.seed):
                    synthesize(argparse.Namespace(scene=scene, out=d, people=None,
                                                  frames=args.frames, size=None,
                                                  target_size=None, fps=None, seed=args.seed))
                files, label = find_scene(d), scene
            gt, seeds = read_ground_truth(files.gt), read_seeds(files.seeds)
            for name in names:
                appearance, terms, speedup = ABLATION[name]
                frames = args.frames if speedup else args.dense_frames
                tracks, s = run_tracker(str(files.video), seeds,
                                        _config(appearance, terms, speedup), frames=frames)
                upto = gt.frame < s["frames"]  # score the frames tracked
                r = evaluate(GroundTruth(frame=gt.frame[upto], ids=gt.ids[upto],
                                         xy=gt.xy[upto], wh=gt.wh[upto]), tracks)
                a = r.accuracy
                ms = 1e3 * s["seconds"] / max(s["frames"] * s["targets"], 1)
                rows.append([label, name, s["targets"], s["frames"], a[5], a[10], a[15], a[20],
                             r.clear.mota, r.identity.idf1, r.clear.idsw, s["fps"], ms])
                results.append({"scene": label, "config": name, "summary": s,
                                "eval": r.to_dict()})
                if name == "all (KCF)":
                    curves[label] = (list(r.curve_thresholds), list(r.curve))
    headers = ["scene", "config", "targets", "frames", "acc@5", "acc@10", "acc@15", "acc@20",
               "MOTA", "IDF1", "IDSW", "frames/s", "ms/target-frame"]
    print(format_table(headers, rows))
    if args.json:
        write_json(Path(args.json), {"benchmark": "tracker", "runs": results})
    if args.plot and curves:
        save_accuracy_plot(args.plot, curves, threshold=15)
    return 0
