"""Each target's move from the last frame, by optical flow, for all targets at once.

The constant-velocity prediction knows nothing of a target's first move (a seed or a
birth has no velocity yet), and it keeps a wrong velocity while the appearance response
is too low to correct it. Pyramidal Lucas-Kanade flow (Bouguet's, OpenCV's
``calcOpticalFlowPyrLK``: one compiled call for every target) measures the move from
the pixels alone: the last frame's grey image at each target's position against this
frame's. A move counts only where tracking it back lands within ``check`` px of where
it started (the forward-backward check of Kalal et al., "Forward-Backward Error:
Automatic Detection of Tracking Failures", ICPR 2010), which rejects points in
texture-less or occluded spots.

The tracker centres each target's search window and motion term on the measured move
where it passes the check (``[motion] flow``); docs/TRACKER.md has what it changes.
"""

from __future__ import annotations

import cv2
import numpy as np

from crowdtrack.tracking.patches import as_uint8

__all__ = ["FlowMoves", "grey"]


def grey(frame_bgr: np.ndarray) -> np.ndarray:
    """``(H, W)`` uint8 grey image of an ``(H, W, 3)`` BGR frame (uint8, or float in
    [0, 1])."""
    return cv2.cvtColor(as_uint8(np.asarray(frame_bgr)), cv2.COLOR_BGR2GRAY)


class FlowMoves:
    """Measures targets' moves between consecutive frames (or crops of them).

    Args:
        size: target size, px: the Lucas-Kanade window is about one size wide (odd,
            7..31 px) so it sees the target rather than its neighbours.
        check: forward-backward check, px: a move whose backward flow lands farther
            than this from the start is not trusted.
        levels: pyramid levels above the full image (each doubles the reach: moves of
            up to about ``window x 2**levels / 2`` px are found).
    """

    def __init__(self, size: float, check: float = 1.0, levels: int = 2) -> None:
        w = int(np.clip(round(size), 7, 31)) | 1
        self.window = (w, w)
        self.check = float(check)
        self.levels = int(levels)
        self._criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)
        self._last: tuple[np.ndarray, tuple[int, int]] | None = None

    @staticmethod
    def reach(size: float, levels: int = 2) -> int:
        """Pixels around a target's position that its move's measurement reads (the
        window at the coarsest level, with the pyramid's filter, forward and back): a
        crop holding this much around every target measures what the full frame
        would."""
        w = int(np.clip(round(size), 7, 31)) | 1
        return (w // 2 + 2) * 2 ** int(levels) * 2

    def keep(self, image: np.ndarray, origin: tuple[int, int] = (0, 0)) -> None:
        """Remember ``image`` ``(H, W)`` uint8 grey (a crop whose top-left pixel is at
        ``origin`` px) as the last frame."""
        self._last = (image, (int(origin[0]), int(origin[1])))

    def moves(self, image: np.ndarray, pos: np.ndarray, origin: tuple[int, int] = (0, 0),
              which: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The moves of targets at ``pos`` ``(N, 2)`` px (image coordinates, in the last
        frame) into ``image`` ``(H, W)`` uint8 grey at ``origin``, then keep ``image``
        as the last frame; ``which`` ``(N,)`` bool: only these targets (default all).
        Returns ``(move (N, 2) px, ok (N,) bool)``; ``ok`` is false where the check
        failed, the point lies outside the crop, the target was not asked for, or there
        is no last frame of the same crop (first frame, or the crop moved): ``move`` is 0
        there."""
        n = len(pos)
        move, ok = np.zeros((n, 2)), np.zeros(n, bool)
        last, self._last = self._last, (image, (int(origin[0]), int(origin[1])))
        rows = np.arange(n) if which is None else which.nonzero()[0]
        if (not rows.size or last is None or last[1] != self._last[1]
                or last[0].shape != image.shape):
            return move, ok
        off = np.asarray(origin, np.float64)
        p0 = (np.asarray(pos, np.float64)[rows] - off).astype(np.float32).reshape(-1, 1, 2)
        h, w = image.shape[:2]
        inside = ((p0[:, 0, 0] >= 0) & (p0[:, 0, 1] >= 0)
                  & (p0[:, 0, 0] <= w - 1) & (p0[:, 0, 1] <= h - 1))
        args = dict(winSize=self.window, maxLevel=self.levels, criteria=self._criteria)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(last[0], image, p0, None, **args)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(image, last[0], p1, None, **args)
        fb = np.hypot(*(back - p0).reshape(-1, 2).T)
        good = inside & (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb <= self.check)
        good &= np.isfinite(p1.reshape(-1, 2)).all(axis=1)
        ok[rows[good]] = True
        move[rows[good]] = (p1 - p0).reshape(-1, 2)[good]
        return move, ok
