"""``crowdtrack draw``: a video annotated with the tracks — each person's point, id and
trail, tentative and lost people marked, optionally the ground truth beside it and a
density heatmap over it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from crowdtrack.errors import InputError

__all__ = ["Annotator", "add_parser", "draw_video"]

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

# BGR
_TENTATIVE = (0, 215, 255)
_LOST = (150, 150, 150)
_GT = (60, 200, 60)
_PALETTE = ((230, 159, 0), (86, 180, 233), (0, 158, 115), (240, 228, 66), (0, 114, 178),
            (213, 94, 0), (204, 121, 167), (255, 255, 255))


class Annotator:
    """Draws one frame at a time (:meth:`frame`) from a tracks table.

    Args:
        tracks: :class:`~crowdtrack.io.tables.Tracks`.
        gt: :class:`~crowdtrack.io.tables.GroundTruth` for the panel beside, or None.
        trail: frames of trail behind each person.
        ids_up_to: ids are written when a frame has at most this many people.
        heatmap: lay the density of people over the image.
        size: a typical person's size, px (the dots' and the heatmap's scale).
    """

    def __init__(self, tracks, gt=None, *, trail: int = 12, ids_up_to: int = 400,
                 heatmap: bool = False, size: float = 12.0) -> None:
        import numpy as np

        self.np = np
        self.trail, self.ids_up_to, self.heatmap = int(trail), int(ids_up_to), heatmap
        self.size = float(size)
        self.t = self._index(tracks.frame, tracks.ids, tracks.xy,
                             tracks.state if tracks.state is not None
                             else np.full(len(tracks.frame), "active"))
        self.g = (self._index(gt.frame, gt.ids, gt.xy, np.full(len(gt.frame), "active"))
                  if gt is not None else None)

    def _index(self, frame, ids, xy, state) -> dict:
        np = self.np
        order = np.lexsort((ids, frame))
        f = frame[order]
        last = int(f.max()) if len(f) else -1
        return {"frame": f, "ids": ids[order], "xy": xy[order], "state": state[order],
                "bounds": np.searchsorted(f, np.arange(last + 2)), "last": last}

    @property
    def frames(self) -> int:
        """Frames the tracks cover (0 to their last)."""
        return self.t["last"] + 1

    def frame(self, img, f: int):
        """Frame ``f`` (``img``, ``(H, W, 3)`` uint8 BGR) annotated; ``(H, 2W, 3)`` with
        the ground-truth panel."""
        import cv2

        out = img.copy()
        if self.heatmap:
            self._heat(out, self._rows(self.t, f, 0))
        self._people(out, self.t, f, tracks=True)
        self._corner(out, f, "tracks", int(self._live(self.t, f).sum()))
        if self.g is None:
            return out
        right = img.copy()
        self._people(right, self.g, f, tracks=False)
        self._corner(right, f, "ground truth", len(self._rows(self.g, f, 0)))
        cv2.line(right, (0, 0), (0, right.shape[0] - 1), (255, 255, 255), 2)
        return self.np.concatenate([out, right], axis=1)

    # ---------------------------------------------------------------- pieces

    def _rows(self, ix, f: int, back: int):
        """Row indices of frames ``f - back`` .. ``f``."""
        np = self.np
        b = ix["bounds"]
        if f > ix["last"] or f < 0:
            return np.zeros(0, np.int64)
        lo = max(f - back, 0)
        return np.arange(b[lo], b[f + 1])

    def _live(self, ix, f):
        rows = self._rows(ix, f, 0)
        return ix["state"][rows] != "ended"

    def _people(self, img, ix, f: int, tracks: bool) -> None:
        import cv2

        np = self.np
        now = self._rows(ix, f, 0)
        now = now[ix["state"][now] != "ended"]
        ids, xy, state = ix["ids"][now], ix["xy"][now], ix["state"][now]
        colour = np.asarray(_PALETTE)[ids % len(_PALETTE)] if tracks else np.tile(_GT,
                                                                                   (len(ids), 1))
        # trails: the last frames of the people live now, one polyline each, by colour
        back = self._rows(ix, f, self.trail)
        back = back[np.isin(ix["ids"][back], ids)]
        if len(back):
            order = np.lexsort((ix["frame"][back], ix["ids"][back]))
            back = back[order]
            bid = ix["ids"][back]
            cut = np.flatnonzero(np.diff(bid)) + 1
            pts = np.split(np.rint(ix["xy"][back]).astype(np.int32), cut)
            heads = np.concatenate([[0], cut])
            col = (np.asarray(_PALETTE)[bid[heads] % len(_PALETTE)] if tracks
                   else np.tile(_GT, (len(heads), 1)))
            for c in np.unique(col, axis=0):  # one call per colour, every person at once
                same = np.flatnonzero((col == c).all(axis=1))
                cv2.polylines(img, [pts[k] for k in same], False, tuple(int(v) for v in c), 1,
                              cv2.LINE_AA)
        r = max(2, int(round(self.size / 4)))
        ten, lost = state == "tentative", state == "lost"
        sure = ~ten & ~lost
        self._dots(img, xy[sure], colour[sure], r, "disk")
        self._dots(img, xy[ten], np.tile(_TENTATIVE, (int(ten.sum()), 1)), r + 1, "ring")
        self._dots(img, xy[lost], np.tile(_LOST, (int(lost.sum()), 1)), r + 1, "cross")
        if 0 < len(ids) <= self.ids_up_to:
            scale = max(0.3, self.size / 40)
            for i, (x, y) in zip(ids.tolist(), np.rint(xy).astype(int).tolist(), strict=True):
                cv2.putText(img, str(i), (x + r + 1, y - r - 1), cv2.FONT_HERSHEY_SIMPLEX,
                            scale, (255, 255, 255), 1, cv2.LINE_AA)

    def _dots(self, img, xy, colour, r: int, kind: str) -> None:
        """Disks, rings or crosses (``kind``) of radius ``r`` at ``xy`` ``(N, 2)`` in
        ``colour`` ``(N, 3)``, every one at once by index arithmetic."""
        np = self.np
        if not len(xy):
            return
        h, w = img.shape[:2]
        dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
        d2 = dx * dx + dy * dy
        m = {"disk": d2 <= r * r, "ring": (d2 <= r * r) & (d2 >= (r - 1.5) ** 2),
             "cross": (np.abs(dx) == np.abs(dy)) & (d2 <= r * r)}[kind]
        c = np.rint(xy).astype(np.int64)
        oy, ox = dy[m], dx[m]
        ys = (c[:, 1, None] + oy[None]).ravel()
        xs = (c[:, 0, None] + ox[None]).ravel()
        col = np.repeat(np.asarray(colour, np.uint8), len(oy), axis=0)
        ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
        img[ys[ok], xs[ok]] = col[ok]

    def _heat(self, img, rows) -> None:
        """The density of the people of ``rows`` over ``img``: a histogram on a grid of
        a quarter size, blurred over two sizes, coloured and blended where it is
        non-zero."""
        import cv2

        np = self.np
        if not len(rows):
            return
        h, w = img.shape[:2]
        cell = max(1.0, self.size / 4)
        gh, gw = int(np.ceil(h / cell)), int(np.ceil(w / cell))
        xy = self.t["xy"][rows]
        gx = np.clip((xy[:, 0] / cell).astype(int), 0, gw - 1)
        gy = np.clip((xy[:, 1] / cell).astype(int), 0, gh - 1)
        grid = np.zeros((gh, gw), np.float32)
        np.add.at(grid, (gy, gx), 1.0)
        sigma = 2 * self.size / cell
        grid = cv2.GaussianBlur(grid, (0, 0), sigma)
        peak = float(grid.max())
        if peak <= 0:
            return
        level = cv2.resize(grid / peak, (w, h), interpolation=cv2.INTER_LINEAR)
        colour = cv2.applyColorMap((level * 255).astype(np.uint8), cv2.COLORMAP_JET)
        a = (np.clip(level * 1.5, 0, 1) * 0.55 * (level > 0.05))[..., None]  # none where empty
        img[:] = (img * (1 - a) + colour * a).astype(np.uint8)

    def _corner(self, img, f: int, title: str, n: int) -> None:
        import cv2

        scale = max(0.45, img.shape[0] / 1400)
        lines = [f"{title}  frame {f}  {n} people"]
        if title == "tracks":
            lines.append("tentative: yellow ring   lost: grey cross")
        if title == "tracks" and self.heatmap:
            lines.append("heatmap: density of people, blue low, red high")
        y = int(24 * scale / 0.6)
        for text in lines:
            cv2.putText(img, text, (10, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3,
                        cv2.LINE_AA)
            cv2.putText(img, text, (10, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255),
                        1, cv2.LINE_AA)
            y += int(22 * scale / 0.6)


def draw_video(video: str, tracks_path: str, out: str, *, gt_path: str | None = None,
               trail: int = 12, ids_up_to: int = 400, heatmap: bool = False,
               frames: int | None = None, progress=None) -> int:
    """Write ``out`` (an ``.mp4`` or ``.avi``): ``video`` annotated with ``tracks_path``;
    returns the frames written."""
    import cv2
    import numpy as np

    from crowdtrack.io.formats import read_ground_truth_file, read_tracks_file
    from crowdtrack.io.video import open_video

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
