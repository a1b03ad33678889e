"""The real PETS 2009 S2.L1 scene: a real video with per-person head-point ground truth.

Source (``../shared/data/pets2009``, found with :func:`crowdtrack.datapaths.data_path`):
``vtest.avi``, View_001 of PETS 2009 S2.L1 (768x576, 795 frames, 10 fps;
University of Reading), and ``PETS2009-S2L1.xml``, CVML whole-body boxes
``<frame number>`` -> ``<object id>`` -> ``<box h w xc yc>`` (annotations of
milanton.de). The camera looks obliquely at the ground, so a box is a standing
body; the tracker follows heads, so each box becomes a head point and a head box:

- head point ``x = xc``, ``y = yc - 0.4 * h`` (the box centre is at the hips, the
  head centre about 0.4 of the body height above; checked by eye on frames 0,
  150, 400 and 700, see ``docs/DATA.md``);
- head box ``w = h = 0.15 * box height`` (a head is about 1/7.5 of a standing
  body, plus hair). The box height is used rather than its width because the
  width swings with arms, legs and bags (16 to 73 px in this file, a factor 4.6,
  against 53 to 153 px of height, a factor 2.9, which follows the distance).

People are annotated even when occluded, so the ground truth has them behind
the lamp post and the sign; only head points inside the image are kept.

A person walking in is annotated from the first frame part of them shows, with a box
cut by the image border: its centre lies beside the body, and its head point beside
the head (by 8-12 px, most of a head, for ids 13, 16 and 17), so a tracker started
there learns the background. ``births.csv`` therefore starts each person at the first
frame whose box lies :data:`PETS2009_BIRTH_MARGIN` px clear of the border (1-5 frames
after the first annotation for 7 of the 16 people born; ``gt.csv`` keeps the earlier
frames, which count as misses).
"""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np

from crowdtrack.datapaths import data_path
from crowdtrack.errors import InputError
from crowdtrack.io.tables import GroundTruth, Seeds, write_ground_truth, write_seeds

__all__ = [
    "PETS2009_BIRTH_MARGIN",
    "PETS2009_FPS",
    "PETS2009_HEAD_BOX",
    "PETS2009_HEAD_OFFSET",
    "PETS2009_SHAPE",
    "TARGETS",
    "pets2009_ground_truth",
    "pets2009_scene",
]

PETS2009_SHAPE = (576, 768)
"""``(height, width)`` of the PETS 2009 View_001 video, pixels."""
PETS2009_FPS = 10.0
PETS2009_HEAD_OFFSET = 0.4
"""Head point ``y = yc - PETS2009_HEAD_OFFSET * h`` of a whole-body box."""
PETS2009_HEAD_BOX = 0.15
"""Head box side ``= PETS2009_HEAD_BOX * h`` of a whole-body box."""
PETS2009_BIRTH_MARGIN = 8.0
"""px: a person is born (or seeded) at the first frame whose body box keeps this far
from every image border. The annotators' boxes of people still walking in stop about
2 px short of the right border (id 13: 27 px wide at frame 40, 35 px four frames
later), so a box within 8 px of a border is taken as cut by it."""

_SOURCE = (
    "PETS 2009 S2.L1 View_001 (vtest.avi, University of Reading) with the CVML ground "
    "truth PETS2009-S2L1.xml (milanton.de); head point x=xc, y=yc-0.4*h, head box "
    "0.15*h square; free for research with acknowledgement"
)


def _boxes(path: Path) -> np.ndarray:
    """``(M, 6)`` float64 rows ``frame, id, xc, yc, w, h`` of the CVML file."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, col = exc.position
        raise InputError(f"{path}: line {line}, column {col}: malformed XML ({exc.msg})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read the ground truth: {exc}") from None
    rows: list[tuple[float, ...]] = []
    for frame in root.iter("frame"):
        number = frame.get("number")
        for obj in frame.iter("object"):
            box = obj.find("box")
            try:
                if box is None:
                    raise ValueError("no <box>")
                values = (float(number), float(obj.get("id")),
                          *(float(box.get(k)) for k in ("xc", "yc", "w", "h")))
            except (TypeError, ValueError):
                raise InputError(
                    f"{path}: frame {number!r}: object {obj.get('id')!r} lacks a numeric frame "
                    f"number, id or <box h w xc yc>"
                ) from None
            rows.append(values)
    if not rows:
        raise InputError(f"{path}: no <frame><objectlist><object><box> entries")
    table = np.asarray(rows, dtype=np.float64)
    if not np.all(np.isfinite(table)) or np.any(table[:, 5] <= 0) or np.any(table[:, 0] < 0):
        raise InputError(f"{path}: a box has a negative frame, a non-finite value or h <= 0")
    return table


def _video_info(path: Path) -> tuple[int, int, int, float]:
    """``(frames, width, height, fps)`` of the video; frames counted by decoding if unknown."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError(f"{path}: OpenCV cannot open the video")
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = float(cap.get(cv2.CAP_PROP_FPS)) or PETS2009_FPS
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if frames <= 0:
            frames = 0
            while cap.grab():
                frames += 1
    finally:
        cap.release()
    if frames <= 0:
        raise InputError(f"{path}: the video has no frames OpenCV can decode")
    return frames, width, height, fps


TARGETS = ("head", "body")
"""What a PETS 2009 person is tracked by: the head point and box, or the XML's body box."""


def pets2009_ground_truth(*, frames: int | None = None, target: str = "head") -> GroundTruth:
    """Ground truth of PETS 2009 S2.L1, every frame a person is annotated.

    Args:
        frames: keep frames ``< frames`` (the video length); None keeps all.
        target: ``"head"``: the head point ``(xc, yc - 0.4 h)`` and head box ``(0.15 h,
            0.15 h)``; ``"body"``: the XML's whole-body box, centre ``(xc, yc)`` and
            ``(w, h)``.

    Returns:
        :class:`GroundTruth` sorted by frame then id, pixels; only points inside the
        768x576 image.
    """
    return _ground_truth(frames, target)[0]


def _ground_truth(frames: int | None, target: str) -> tuple[GroundTruth, np.ndarray]:
    """:func:`pets2009_ground_truth` and ``(M,)`` bool per row: the body box keeps
    :data:`PETS2009_BIRTH_MARGIN` px clear of every image border."""
    if target not in TARGETS:
        raise InputError(f"target {target!r}: choose one of {', '.join(TARGETS)}")
    path = data_path("pets2009", "PETS2009-S2L1.xml", what="the PETS 2009 S2.L1 ground truth")
    t = _boxes(path)
    x = t[:, 2]
    if target == "head":
        y = t[:, 3] - PETS2009_HEAD_OFFSET * t[:, 5]
        bw = bh = PETS2009_HEAD_BOX * t[:, 5]
    else:
        y, bw, bh = t[:, 3], t[:, 4], t[:, 5]
    height, width = PETS2009_SHAPE
    keep = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    if frames is not None:
        keep &= t[:, 0] < frames
    m = PETS2009_BIRTH_MARGIN
    half_w, half_h = t[:, 4] / 2, t[:, 5] / 2
    clear = ((t[:, 2] - half_w >= m) & (t[:, 2] + half_w <= width - m)
             & (t[:, 3] - half_h >= m) & (t[:, 3] + half_h <= height - m))
    frame = t[keep, 0].astype(np.int64)
    ids = t[keep, 1].astype(np.int64)
    order = np.lexsort((ids, frame))
    dup = np.flatnonzero((np.diff(frame[order]) == 0) & (np.diff(ids[order]) == 0))
    if dup.size:
        i = order[dup[0]]
        raise InputError(f"{path}: frame {frame[i]}: object id {ids[i]} appears twice")
    xy = np.column_stack([x[keep], y[keep]])[order]
    wh = np.column_stack([bw[keep], bh[keep]])[order]
    gt = GroundTruth(frame=frame[order], ids=ids[order], xy=xy, wh=wh)
    return gt, clear[keep][order]


def _starts(gt: GroundTruth, clear: np.ndarray) -> np.ndarray:
    """Row of each person's start in ``gt``: the first frame whose box is ``clear`` of the
    border, else (never clear) the first frame annotated. Sorted by frame, then id."""
    order = np.lexsort((gt.frame, ~clear, gt.ids))  # by id; clear rows first, by frame
    start = order[np.r_[True, np.diff(gt.ids[order]) != 0]]
    return start[np.lexsort((gt.ids[start], gt.frame[start]))]


def pets2009_scene(out_dir: Path, target: str = "head") -> dict:
    """Write the PETS 2009 S2.L1 scene directory and return its ``scene.json`` contents.

    Writes ``out_dir/video.avi`` (a copy of ``vtest.avi``), ``gt.csv``
    (:func:`pets2009_ground_truth` of ``target``), ``seeds.csv`` (the people of frame
    0 whose box is clear of the border), ``births.csv`` (everyone else, once, at the
    first frame whose box is clear of the border, :data:`PETS2009_BIRTH_MARGIN`:
    ``crowdtrack track --births``) and ``scene.json``.

    Returns:
        dict with keys ``scene`` ("pets2009"), ``source``, ``width``, ``height``,
        ``fps``, ``frames`` (decoded video frames), ``people`` (ids in ``gt.csv``),
        ``seeded`` (rows of ``seeds.csv``) and ``video`` ("video.avi").

    Raises:
        InputError: the data is missing or unreadable, or the video and ground truth
            disagree (size, or no one at frame 0).
    """
    out_dir = Path(out_dir)
    video = data_path("pets2009", "vtest.avi", what="the PETS 2009 S2.L1 video")
    frames, width, height, fps = _video_info(video)
    if (height, width) != PETS2009_SHAPE:
        raise InputError(
            f"{video}: video is {width}x{height}, the ground truth is for "
            f"{PETS2009_SHAPE[1]}x{PETS2009_SHAPE[0]}"
        )
    gt, clear = _ground_truth(frames, target)
    start = _starts(gt, clear)
    first = start[gt.frame[start] == 0]
    if not first.size:
        raise InputError("PETS 2009 ground truth: no one clear of the border at frame 0, "
                         "nothing to seed")
    seeds = Seeds(ids=gt.ids[first], xy=gt.xy[first], wh=gt.wh[first])
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot create the scene directory: {exc}") from None
    shutil.copyfile(video, out_dir / "video.avi")
    write_ground_truth(out_dir / "gt.csv", gt)
    write_seeds(out_dir / "seeds.csv", seeds)
    later = start[gt.frame[start] > 0]
    (out_dir / "births.csv").write_text("frame,id,x,y,w,h\n" + "".join(
        f"{f},{i},{x:.3f},{y:.3f},{w:.3f},{h:.3f}\n" for f, i, (x, y), (w, h)
        in zip(gt.frame[later], gt.ids[later], gt.xy[later], gt.wh[later], strict=True)))
    info = {
        "scene": "pets2009",
        "target": target,
        "source": _SOURCE,
        "width": width,
        "height": height,
        "fps": fps,
        "frames": frames,
        "people": int(np.unique(gt.ids).size),
        "seeded": len(seeds),
        "video": "video.avi",
    }
    (out_dir / "scene.json").write_text(json.dumps(info, indent=2, sort_keys=True) + "\n",
                                        encoding="utf-8")
    return info
