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

import math

import cv2
import numpy as np

from crowdtrack.numeric import clamp

__all__ = ["StaticAge"]

_CAP = np.iinfo(np.uint16).max
_SMALL = 64  # pixels: smaller frames are counted in numpy (OpenCV takes a 1x1 array for a scalar)


class StaticAge:
    """Frames each pixel has stayed unchanged, over consecutive grey frames (or crops).

    Args:
        change: grey levels; a pixel whose value stays within this of the value it had
            when it last changed is unchanged (codec noise is less than this; a person
            passing is more).

    Attributes:
        age: ``(H, W)`` uint16 frames unchanged (saturating), None before the first frame
            (its array is counted into again two frames later).
    """

    def __init__(self, change: float) -> None:
        if not change > 0:
            raise ValueError(f"StaticAge: change must be > 0 grey levels, got {change}")
        self.change = float(change)
        # the largest difference that is no change: grey levels are integers, so a
        # difference >= change is one > ceil(change) - 1 (cv2.threshold's test)
        self._unchanged = float(math.ceil(self.change) - 1)
        self.age: np.ndarray | None = None
        self._ref: np.ndarray | None = None
        self._origin: tuple[int, int] | None = None
        # (after, integral image of age > after) for this frame: share() is asked
        # twice a frame when a tile searches in two parts
        self._total: tuple[int, np.ndarray] | None = None
        self._counts = 0  # counts made and taken: only the last count, untaken, can be
        self._spare: tuple[np.ndarray, np.ndarray] | None = None  # arrays to count into

    def update(self, grey: np.ndarray, origin: tuple[int, int] = (0, 0)) -> np.ndarray:
        """Count one more frame: ``grey`` ``(H, W)`` uint8, its top-left pixel at
        ``origin`` of the full image. A frame of another shape or origin (a crop that
        moved) starts the count again. Returns :attr:`age`."""
        return self.take(self.count(grey, origin))

    def count(self, grey: np.ndarray, origin: tuple[int, int] = (0, 0),
              after: int | None = None) -> tuple:
        """What :meth:`update` would make of ``grey`` at ``origin``, without making it —
        and with ``after``, the integral image :meth:`share` needs then — for
        :meth:`take` (a worker counts its next crop ahead, while it waits). Only the
        last count made can be taken."""
        g = np.ascontiguousarray(grey, np.uint8)
        origin = (int(origin[0]), int(origin[1]))
        self._counts += 1  # any count before this one is stale now
        if self.age is None or self.age.shape != g.shape or self._origin != origin:
            age, ref = np.zeros(g.shape, np.uint16), g.copy()
        else:
            # into the arrays of the frame before the last (nothing holds them now)
            age, ref = (self._spare if self._spare is not None
                        and self._spare[0].shape == g.shape
                        else (np.empty_like(self.age), np.empty_like(self._ref)))
            self._spare = None
            if g.size >= _SMALL:
                # 255 where the grey value moved by `change` or more, as an 8-bit mask for
                # OpenCV's masked writes: a count of a 1080p frame takes 2.4 ms so, 19 with
                # numpy's boolean indexing (the same ages: session 26)
                moved = cv2.threshold(cv2.absdiff(g, self._ref), self._unchanged, 255,
                                      cv2.THRESH_BINARY)[1]
                cv2.add(self.age, 1, dst=age)  # saturating at _CAP
                cv2.subtract(age, age, dst=age, mask=moved)  # 0 where it moved
                np.copyto(ref, self._ref)
                cv2.copyTo(g, moved, dst=ref)  # the new value where it moved
            else:  # OpenCV takes an array of a pixel or so for a scalar: the rule in numpy
                moved = np.abs(g.astype(np.int16) - self._ref) >= self.change
                age[...] = np.where(moved, 0, np.minimum(self.age.astype(np.int64) + 1, _CAP))
                ref[...] = np.where(moved, g, self._ref)
        total = None if after is None else (after, _integral(age, after))
        return (self._counts, age, ref, origin, total)

    def take(self, counted: tuple) -> np.ndarray:
        """Make the last :meth:`count` this frame's (ValueError if another frame was
        counted since, or another count made). Returns :attr:`age` (its array is used
        again two frames on)."""
        which, age, ref, origin, total = counted
        if which != self._counts:
            raise ValueError("StaticAge.take: another frame was counted since this count, "
                             "or another count made")
        if self.age is not None and self._ref is not None and self.age.shape == age.shape:
            self._spare = (self.age, self._ref)
        self.age, self._ref, self._origin, self._total = age, ref, origin, total
        self._counts += 1  # taken: this count is stale now too
        return self.age

    def integral(self, after: int) -> np.ndarray | None:
        """``(H + 1, W + 1)`` int32 integral image of the pixels unchanged for more than
        ``after`` frames, computed once a frame (None before the first frame)."""
        if self.age is None:
            return None
        if self._total is None or self._total[0] != after:
            self._total = (after, _integral(self.age, after))
        return self._total[1]

    def share(self, centres: np.ndarray, half: np.ndarray, after: int) -> np.ndarray:
        """``(N,)`` share of the pixels of each box (centre ``centres`` ``(N, 2)`` px in the
        frame's own coordinates, half-side ``half`` ``(N,)`` px) unchanged for more than
        ``after`` frames; pixels outside the frame count as changing (0 when there is no
        frame yet)."""
        c = np.asarray(centres, np.float64).reshape(-1, 2)
        if self.age is None or not len(c):
            return np.zeros(len(c))
        total = self.integral(after)
        h, w = self.age.shape
        r = np.maximum(np.rint(np.asarray(half, np.float64).reshape(-1)), 1).astype(np.int64)
        cx, cy = np.rint(c[:, 0]).astype(np.int64), np.rint(c[:, 1]).astype(np.int64)
        x0, x1 = clamp(cx - r, 0, w), clamp(cx + r + 1, 0, w)
        y0, y1 = clamp(cy - r, 0, h), clamp(cy + r + 1, 0, h)
        inside = total[y1, x1] - total[y0, x1] - total[y1, x0] + total[y0, x0]
        return inside / (2 * r + 1) ** 2


def _integral(age: np.ndarray, after: int) -> np.ndarray:
    """``(H + 1, W + 1)`` int32 integral image of ``age > after``."""
    return cv2.integral((age > after).astype(np.uint8))
