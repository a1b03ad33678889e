"""``crowdtrack convert``: tracks or ground truth between crowdtrack CSV, MOTChallenge
text and JSON lines (:mod:`crowdtrack.io.formats`)."""

from __future__ import annotations

import argparse
import sys

from crowdtrack.errors import InputError

__all__ = ["add_parser", "run"]

_FORMATS = ("csv", "mot", "jsonl")

_DESCRIPTION = """\
Convert a tracks file (default) or a ground-truth file (--gt) between formats:
  csv    crowdtrack's own (SPEC section 4): a header, frames from 0, x,y the box centre
  mot    MOTChallenge text: no header, frames from 1, the box by its top-left corner;
         tracks as frame,id,bb_left,bb_top,bb_width,bb_height,conf,-1,-1,-1 (what
         TrackEval reads), ground truth as gt.txt (..., consider 1, class 1,
         visibility 1; read, only rows to consider of class 1 are kept)
  jsonl  JSON lines: one object a row, crowdtrack's columns as keys
Formats are told by the extensions (.csv, .txt, .jsonl) unless --from/--to say.
"""

_EPILOG = """\
examples:
  crowdtrack convert out/tracks.csv out/tracks.txt              # for TrackEval
  crowdtrack convert MOT17-04/gt/gt.txt gt.csv --gt             # and back: eval reads both
  crowdtrack convert scene/gt.csv gt.txt --gt --box 12x12       # points only: give a box
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``convert`` subcommand on ``subparsers``."""
    p = subparsers.add_parser(
        "convert", help="tracks or ground truth to and from MOTChallenge text and JSON lines",
        description=_DESCRIPTION, epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", metavar="IN", help="the file to read")
    p.add_argument("output", metavar="OUT", help="the file to write")
    p.add_argument("--gt", action="store_true",
                   help="the files are ground truth (default: tracks)")
    p.add_argument("--from", dest="from_format", choices=_FORMATS,
                   help="IN's format (default: told by its extension, else its first line)")
    p.add_argument("--to", dest="to_format", choices=_FORMATS,
                   help="OUT's format (default: told by its extension)")
    p.add_argument("--box", metavar="WxH",
                   help="with --gt to mot: the box of rows that have none (points only), px")
    p.set_defaults(run=run)
    return p


def _box(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        w, h = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--box {text!r}: expected WxH in px, e.g. 12x12") from None
    if not (w > 0 and h > 0) or w == float("inf") or h == float("inf"):
        raise InputError(f"--box {text!r}: both sizes must be finite and > 0")
    return w, h


def run(args: argparse.Namespace) -> int:
    """Run ``crowdtrack convert``; returns the exit code."""
    from crowdtrack.io.formats import (
        file_format,
        read_ground_truth_file,
        read_tracks_file,
        write_ground_truth_file,
        write_tracks_file,
    )

    box = _box(args.box)
    if box is not None and not args.gt:
        raise InputError("--box is for ground truth without boxes (--gt)")
    out_fmt = file_format(args.output, args.to_format)
    if args.gt:
        gt = read_ground_truth_file(args.input, args.from_format)
        write_ground_truth_file(args.output, gt, out_fmt, box=box)
        rows, ids = len(gt), len(set(gt.ids.tolist()))
    else:
        tracks = read_tracks_file(args.input, args.from_format)
        write_tracks_file(args.output, tracks, out_fmt)
        rows, ids = len(tracks), len(set(tracks.ids.tolist()))
    print(f"{args.output}: {rows} rows of {ids} ids ({out_fmt})", file=sys.stderr)
    return 0
