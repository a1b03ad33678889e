"""``crowdtrack draw``: a video annotated with the tracks — each person's point, id and
trail, tentative and lost people marked, optionally the ground truth beside it and a
density heatmap over it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from crowdtrack.errors import InputError

__all__ = ["add_parser", "draw_video"]

_DESCRIPTION = """\
Draw TRACKS over VIDEO into a new video: every live person's point in a colour of their
id, a trail of their last --trail frames and their id (shown when a frame has at most
--ids-up-to people); tentative people (not confirmed yet) as open yellow rings, lost ones
grey with a cross; a legend and the frame number in the corner. --gt puts the ground
truth in a panel beside it; --heatmap lays the density of people over the image.
TRACKS and GT may be crowdtrack CSV, MOTChallenge .txt or JSON lines.
"""

_EPILOG = """\
example:
  crowdtrack draw scene/video.mp4 out/tracks.csv --out out/annotated.mp4 --gt scene/gt.csv
"""

def draw_video(video: str, tracks_path: str, out: str, *, gt_path: str | None = None,
               trail: int = 12, ids_up_to: int = 400, heatmap: bool = False,
               frames: int | None = None, progress=None) -> int:
    """Write ``out`` (an ``.mp4`` or ``.avi``): ``video`` annotated with ``tracks_path``;
    returns the frames written."""
    import cv2
    import numpy as np

    from crowdtrack.io.formats import read_ground_truth_file, read_tracks_file
    from crowdtrack.io.video import open_video
    from crowdtrack.overlay import Annotator

    tracks = read_tracks_file(tracks_path)
    if not len(tracks):
        raise InputError(f"{tracks_path}: no track rows to draw")
    gt = read_ground_truth_file(gt_path) if gt_path else None
    info, images = open_video(video)
    wh = tracks.wh[np.isfinite(tracks.wh).all(axis=1)]
    size = float(np.median(wh.mean(axis=1))) if len(wh) else 12.0
    ann = Annotator(tracks, gt, trail=trail, ids_up_to=ids_up_to, heatmap=heatmap, size=size)
    x, y = tracks.xy[:, 0], tracks.xy[:, 1]
    far = (x < -0.1 * info.width) | (x > 1.1 * info.width) | (y < -0.1 * info.height) \
        | (y > 1.1 * info.height)
    if far.sum() > len(tracks) // 2:
        raise InputError(f"{tracks_path}: most points lie outside the {info.width}x"
                         f"{info.height} video: is it the tracks of {video}?")
    total = ann.frames if info.frames is None else min(ann.frames, info.frames)
    if frames is not None:
        if frames < 1:
            raise InputError(f"--frames {frames}: need at least one frame")
        total = min(total, frames)
    path = Path(out)
    fourcc = {".mp4": "mp4v", ".avi": "MJPG"}.get(path.suffix.lower())
    if fourcc is None:
        raise InputError(f"--out {out}: name it .mp4 or .avi")
    path.parent.mkdir(parents=True, exist_ok=True)
    width = info.width * (2 if gt is not None else 1)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), info.fps,
                             (width, info.height))
    if not writer.isOpened():
        raise InputError(f"--out {out}: OpenCV cannot write this video here (codec {fourcc}); "
                         "try .avi")
    done = 0
    try:
        for f, img in enumerate(images):
            if f >= total:
                break
            writer.write(ann.frame(img, f))
            done += 1
            if progress is not None:
                progress(done, total)
    finally:
        writer.release()
    if progress is not None:
        progress.close(done, total)
    return done


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``draw``."""
    p = subparsers.add_parser(
        "draw", help="an annotated video: ids, trails, states; ground truth beside; heatmap",
        description=_DESCRIPTION, epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("video", help="the video the tracks are of")
    p.add_argument("tracks", help="the tracks (crowdtrack CSV, MOTChallenge .txt, .jsonl)")
    p.add_argument("--out", required=True, help="the annotated video to write (.mp4 or .avi)")
    p.add_argument("--gt", help="ground truth to show in a panel beside the tracks")
    p.add_argument("--heatmap", action="store_true", help="lay the density of people over "
                   "the image")
    p.add_argument("--trail", type=int, default=12, metavar="N",
                   help="frames of trail behind each person (default 12; 0: none)")
    p.add_argument("--ids-up-to", type=int, default=400, metavar="N",
                   help="write ids when a frame has at most N people (default 400)")
    p.add_argument("--frames", type=int, help="draw at most this many frames")
    p.set_defaults(run=_run)
    return p


def _run(args: argparse.Namespace) -> int:
    from crowdtrack.progress import Progress

    if args.trail < 0:
        raise InputError(f"--trail {args.trail}: give 0 or more frames")
    n = draw_video(args.video, args.tracks, args.out, gt_path=args.gt, trail=args.trail,
                   ids_up_to=args.ids_up_to, heatmap=args.heatmap, frames=args.frames,
                   progress=Progress("draw", lines=True))
    print(f"{args.out}: {n} frames", file=sys.stdout)
    return 0
