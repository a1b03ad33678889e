"""``crowdtrack eval``: accuracy and MOT metrics of a tracks file against ground truth."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["add_parser", "run"]

_DESCRIPTION = """\
Score a tracks file against ground truth.

Accuracy (SPEC section 4): acc@T is the share of the ground-truth points of the
seeded targets, over every frame a target is in the image, whose track point
with the same id lies within T px; a missing track point is a miss. Seeded
targets are the ids of --seeds, else the ids at frame 0 of the ground truth.
Reported at T = 5, 10, 15, 20 px, with the curve over 1..30 px (--plot) and the
share of seeded targets lost for good (their final run of misses is at least
max(10 frames, 10% of their presence), or is all of it).

MOT metrics over all ids: MOTA/MOTP/IDSW/Frag/MT/PT/ML (CLEAR), IDF1/IDP/IDR
and HOTA/DetA/AssA/LocA, matching points by distance with the similarity
s = max(0, 1 - d/2T): a CLEAR/Identity match is d <= T, HOTA averages over
alpha = 0.05..0.95 (d <= 2T(1 - alpha)). Same definitions as TrackEval.
See docs/EVAL.md.
"""

_EPILOG = """\
exit status: 0 on success, 2 on bad input (unreadable or malformed CSV, or files
that do not belong together, e.g. a tracks file of another video).
example:
  crowdtrack eval --gt scene/gt.csv --tracks out/tracks.csv --plot out/acc.png
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``eval`` subcommand on ``subparsers``."""
    p = subparsers.add_parser(
        "eval",
        help="accuracy (acc@T) and MOT metrics (MOTA, IDF1, HOTA) of tracks against ground truth",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--gt", required=True, metavar="GT.csv",
                   help="ground truth: frame,id,x,y (more columns allowed); or MOTChallenge "
                        "gt.txt, or JSON lines (.jsonl)")
    p.add_argument("--tracks", required=True, metavar="TRACKS.csv",
                   help="tracker output: frame,id,x,y,w,h[,score] (no score: all 1); or a "
                        "MOTChallenge results .txt, or JSON lines (.jsonl)")
    p.add_argument("--gt-format", choices=("csv", "mot", "jsonl"),
                   help="the ground truth's format (default: told by its extension: .csv, "
                        ".txt MOTChallenge, .jsonl; else by its first line)")
    p.add_argument("--tracks-format", choices=("csv", "mot", "jsonl"),
                   help="the tracks' format (default: as for --gt-format)")
    p.add_argument("--seeds", metavar="SEEDS.csv",
                   help="seeds id,x,y,w,h: their ids are the seeded targets "
                        "(default: the ids at frame 0 of the ground truth)")
    p.add_argument("--threshold", type=float, default=15.0, metavar="PX",
                   help="distance T in px of the MOT matching and of 'lost for good' "
                        "(default 15)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the table (keys in docs/EVAL.md)")
    p.add_argument("--plot", metavar="PNG",
                   help="also draw the accuracy-vs-threshold curve (1..30 px) into this PNG")
    p.add_argument("--per-target", action="store_true",
                   help="add one line (JSON: an object) per seeded target: frames present, "
                        "acc@T, first missed frame, lost-for-good")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``crowdtrack eval``; returns the exit code (0)."""
    from crowdtrack.eval.checks import check_inputs, check_threshold
    from crowdtrack.eval.metrics import evaluate
    from crowdtrack.eval.plot import save_accuracy_plot
    from crowdtrack.eval.report import format_per_target, format_summary
    from crowdtrack.io.formats import read_ground_truth_file, read_tracks_file
    from crowdtrack.io.tables import read_seeds

    check_threshold(args.threshold)
    gt = read_ground_truth_file(args.gt, args.gt_format)
    tracks = read_tracks_file(args.tracks, args.tracks_format)
    seeds = read_seeds(args.seeds) if args.seeds else None
    check_inputs(
        gt, tracks, gt_path=args.gt, tracks_path=args.tracks, threshold=args.threshold,
        seeds=seeds, seeds_path=args.seeds,
    )
    result = evaluate(
        gt, tracks, seeds_ids=None if seeds is None else seeds.ids, threshold=args.threshold
    )
    if args.plot:
        save_accuracy_plot(
            args.plot,
            {Path(args.tracks).name: (result.curve_thresholds, result.curve)},
            threshold=args.threshold,
        )
    if args.json:
        out = {"gt_file": args.gt, "tracks_file": args.tracks, "seeds_file": args.seeds}
        out.update(result.to_dict(per_target=args.per_target))
        out["plot_file"] = args.plot
        json.dump(out, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(format_summary(result, gt_name=args.gt, tracks_name=args.tracks))
        if args.per_target:
            print()
            print(format_per_target(result))
        if args.plot:
            print(f"\nplot: {args.plot}")
    return 0
