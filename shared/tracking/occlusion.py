"""Static pixels: what has not changed for a while is not a walking person.

A fixed camera sees pillars, signs, the street and the figures of a still photograph
unchanged frame after frame, while a walking person changes the pixels they cover. An
appearance model learnt on a person next to such a thing also holds it, and once the
person has walked on (or behind it) the thing still matches: the track stays on a
pillar's edge or on a street sign while the person walks away (docs/TRACKER.md,
"Session 9").

:class:`StaticAge` counts, per pixel, the frames its grey value has stayed within
``change`` grey levels of the value it had when it last changed. The tracker asks
:meth:`StaticAge.share` how much of a candidate spot's box has been unchanged for more
than ``appearance.static_after`` frames: for a target that moves, such a spot is no
evidence of it (crowdtrack.tracking.tracker). A person who stands still makes their own
pixels static too, so the test only applies to targets that moved over their recent
history.

Pixels only, per pixel: a tile worker counts on its crop what the single process counts
on the whole frame (the crop of a tile never moves), so both find the same spots static.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["StaticAge"]

_CAP = np.iinfo(np.uint16).max


class StaticAge:
    """Frames each pixel has stayed unchanged, over consecutive grey frames (or crops).

    Args:
        change: grey levels; a pixel whose value stays within this of the value it had
            when it last changed is unchanged (codec noise is less than this; a person
            passing is more).

    Attributes:
        age: ``(H, W)`` uint16 frames unchanged (saturating), None before the first frame.
    """

    def __init__(self, change: float) -> None:
        if not change > 0:
            raise ValueError(f"StaticAge: change must be > 0 grey levels, got {change}")
        self.change = float(change)
        self.age: np.ndarray | None = None
        self._ref: np.ndarray | None = None
        self._origin: tuple[int, int] | None = None
        # (after, integral image of age > after) for this frame: share() is asked
        # twice a frame when a tile searches in two parts
        self._total: tuple[int, np.ndarray] | None = None

    def update(self, grey: np.ndarray, origin: tuple[int, int] = (0, 0)) -> np.ndarray:
        """Count one more frame: ``grey`` ``(H, W)`` uint8, its top-left pixel at
        ``origin`` of the full image. A frame of another shape or origin (a crop that
        moved) starts the count again. Returns :attr:`age`."""
        g = np.ascontiguousarray(grey, np.uint8)
        origin = (int(origin[0]), int(origin[1]))
        self._total = None
        if self.age is None or self.age.shape != g.shape or self._origin != origin:
            self.age = np.zeros(g.shape, np.uint16)
            self._ref, self._origin = g.copy(), origin
            return self.age
        moved = cv2.absdiff(g, self._ref) >= self.change
        np.add(self.age, 1, out=self.age, where=self.age < _CAP)
        self.age[moved] = 0
        np.copyto(self._ref, g, where=moved)
        return self.age

    def share(self, centres: np.ndarray, half: np.ndarray, after: int) -> np.ndarray:
        """``(N,)`` share of the pixels of each box (centre ``centres`` ``(N, 2)`` px in the
        frame's own coordinates, half-side ``half`` ``(N,)`` px) unchanged for more than
        ``after`` frames; pixels outside the frame count as changing (0 when there is no
        frame yet)."""
        c = np.asarray(centres, np.float64).reshape(-1, 2)
        if self.age is None or not len(c):
            return np.zeros(len(c))
        if self._total is None or self._total[0] != after:
            static = (self.age > after).astype(np.uint8)
            self._total = (after, cv2.integral(static))  # (H + 1, W + 1) int32
        total = self._total[1]
        h, w = self.age.shape
        r = np.maximum(np.rint(np.asarray(half, np.float64).reshape(-1)), 1).astype(np.int64)
        cx, cy = np.rint(c[:, 0]).astype(np.int64), np.rint(c[:, 1]).astype(np.int64)
        x0, x1 = np.clip(cx - r, 0, w), np.clip(cx + r + 1, 0, w)
        y0, y1 = np.clip(cy - r, 0, h), np.clip(cy + r + 1, 0, h)
        inside = total[y1, x1] - total[y0, x1] - total[y1, x0] + total[y0, x0]
        return inside / (2 * r + 1) ** 2
