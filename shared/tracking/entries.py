"""Births without seeds: people entering the image, found by their motion (SPEC §3).

Two stages, so that the tile workers of the pipeline and the single process find
exactly the same people:

1. :class:`MotionPeaks` — pixels only. In the *entry zones* (a band along the
   image border, from ``inset`` to ``inset + border`` target sizes in from the
   edge, plus configured rectangles such as doors) it measures motion as the mean
   absolute colour change, relative to the brightness, between the frame and the one
   ``gap`` frames before, averaged over a target-sized box, less the most of the
   eight boxes one size away (a person is a blob of motion; a shadow moves a broad
   area, camera jitter lights up long edges), and returns the local maxima where the
   two exceed ``min_motion`` and half of it, grey levels (:class:`Peaks`). A tile
   computes them on its crop for the pixels it owns; the union over tiles is the full
   frame's set.
2. :func:`births` and :func:`confirm` — positions only, on the whole stream's
   :class:`~crowdtrack.tracking.dynamics.Dynamics` (the single process's, or the
   merger's). A peak farther than ``clear`` target sizes from every live target
   (active, lost or tentative) becomes a *tentative* target (strongest first, no
   two within ``clear`` of each other): it joins the joint problem from the next
   frame. Each frame a tentative target earns a hit when a motion peak lies
   within ``match`` sizes of it and, near the border, it did not move towards
   the border; ``confirm`` hits make it active, and one still tentative after
   ``window`` frames is dropped (it ends).

Why motion and not a background model: in a dense scene the entry zones are full
of people all the time, so a background model learns the crowd; a person moving
in always changes the pixels, and everyone already tracked is excluded by
position. Static clutter (head-like floor marks, bags) never moves, and a peak
that does not keep moving with its target is never confirmed.

Detected targets take ids from ``detector.first_id`` upwards, from a counter that
only goes up (and travels in the merger's checkpoint); ids users give in seeds
files and messages must lie below it (:func:`user_id_problem`), so the two never
collide and no id is ever reused — without remembering every id of a stream that
runs for days.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from crowdtrack.tracking.config import DetectorConfig
from crowdtrack.tracking.dynamics import Dynamics

__all__ = ["MotionPeaks", "Peaks", "births", "confirm", "detect", "entry_rects", "head_climb",
           "recentre", "user_id_problem"]

Rect = tuple[int, int, int, int]  # x0, y0, x1, y1 px, half-open


@dataclass(frozen=True)
class Peaks:
    """Motion peaks of one frame.

    Attributes:
        xy: ``(P, 2)`` float64 peak positions (pixel centres), px, full-image coordinates.
        strength: ``(P,)`` float64 mean relative change over a target's box around
            each, less the most of the eight boxes one size away, grey levels.
    """

    xy: np.ndarray
    strength: np.ndarray

    @classmethod
    def empty(cls) -> Peaks:
        """No peaks."""
        return cls(np.zeros((0, 2)), np.zeros(0))

    @classmethod
    def union(cls, parts: list[Peaks]) -> Peaks:
        """All peaks of ``parts`` (tiles own disjoint pixels: no duplicates)."""
        parts = [p for p in parts if len(p.strength)]
        if not parts:
            return cls.empty()
        return cls(np.concatenate([p.xy for p in parts]).reshape(-1, 2),
                   np.concatenate([p.strength for p in parts])).ordered()

    def ordered(self) -> Peaks:
        """The same peaks in raster order (by y, then x): an order that does not depend
        on how the image was cut into tiles or in which order their answers came."""
        order = np.lexsort((self.xy[:, 0], self.xy[:, 1]))
        return Peaks(self.xy[order], self.strength[order])

    def __len__(self) -> int:
        return len(self.strength)


def entry_rects(config: DetectorConfig, size: float, width: int, height: int) -> list[Rect]:
    """The entry zones as half-open pixel rectangles: four strips of the border band
    (corners in the top and bottom strips) and the configured zones, clipped to the
    ``width x height`` image; empty ones left out."""
    rects: list[Rect] = []
    if config.border > 0:
        i = int(round(config.inset * size))
        b = max(int(round(config.border * size)), 1)
        rects += [(i, i, width - i, i + b), (i, height - i - b, width - i, height - i),
                  (i, i + b, i + b, height - i - b), (width - i - b, i + b, width - i,
                                                      height - i - b)]
    for x0, y0, x1, y1 in config.zones:
        rects.append((int(np.floor(x0)), int(np.floor(y0)), int(np.ceil(x1)), int(np.ceil(y1))))
    out = []
    for x0, y0, x1, y1 in rects:
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
        if x1 > x0 and y1 > y0:
            out.append((x0, y0, x1, y1))
    return out


def _intersect(a: Rect, b: Rect) -> Rect | None:
    x0, y0, x1, y1 = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def _relative_change(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(H, W)`` uint16: the sum over the colour channels of ``|a - b|`` relative to the
    brightness, each as uint8 grey levels at mid-grey (``255 |a - b| / max(a + b,
    160)``): a lighting change (a gain) changes bright and dark pixels alike, so a broad
    shadow over a bright floor beside a dark wall is one even change, not a blob (below
    80 grey levels the change stays absolute: no relative noise in the dark). Integer
    valued, so box sums are exact anywhere."""
    diff = cv2.absdiff(a, b)
    both = cv2.max(cv2.add(a, b, dtype=cv2.CV_16U), 160)
    rel = cv2.divide(diff.astype(np.uint16), both, scale=255, dtype=cv2.CV_8U)
    if rel.ndim == 2:
        return rel.astype(np.uint16)
    parts = cv2.split(rel)
    total = parts[0].astype(np.uint16)
    for c in parts[1:]:
        total = cv2.add(total, c, dtype=cv2.CV_16U)
    return total


def head_climb(config: DetectorConfig, anchor: float) -> float:
    """How far, in target sizes, :class:`MotionPeaks` climbs from a motion peak to the
    head above it: ``config.body`` where ``config.heads`` is on (``"auto"``: the window
    ``anchor`` is above 0, a camera at a slant tracking heads), else 0."""
    on = anchor > 0 if config.heads == "auto" else bool(config.heads)
    return float(config.body) if on else 0.0


class MotionPeaks:
    """Stage 1: motion peaks in the entry zones, from consecutive frames or crops.

    Args:
        config: the detector configuration.
        size: the stream's target size, px.
        image_size: ``(width, height)`` of the full image, px.
        area: the rectangle ``(x0, y0, x1, y1)`` px whose peaks are wanted (a tile; the
            default is the whole image). Frames given to :meth:`__call__` must cover it
            grown by :attr:`reach` (clipped to the image).
        climb: target sizes (0: none). Seen at a slant, a walking person's motion is
            their body, which hangs below the tracked head: each peak then moves up its
            column to the head, half a size below where the motion (unmasked: a tracked
            person's body climbs to its own, tracked head) falls under half the peak's,
            at most ``climb`` sizes up (:func:`head_climb`).
    """

    def __init__(self, config: DetectorConfig, size: float, image_size: tuple[int, int],
                 area: Rect | None = None, climb: float = 0.0) -> None:
        self.config = config
        self.size = float(size)
        self.climb = int(np.ceil(max(float(climb), 0.0) * self.size))  # px
        self.width, self.height = (int(v) for v in image_size)
        self.area = area or (0, 0, self.width, self.height)
        self.box = max(int(round(size)) | 1, 3)  # odd box, about a target
        self.shift = self.box  # the eight neighbouring boxes are this far, px
        self.radius = max(int(round(0.5 * size)), 1)  # peaks at least this far apart
        # a square neighbourhood: separable, so the maximum filter is cheap
        self.kernel = cv2.getStructuringElement(cv2.MORPH_RECT,
                                                (2 * self.radius + 1, 2 * self.radius + 1))
        # the eight points one shift away, on the axes and the diagonals (_around)
        k, d = self.shift, int(round(self.shift / np.sqrt(2.0)))
        self._ring = np.zeros((2 * k + 1, 2 * k + 1), np.uint8)
        for dx, dy in ((k, 0), (-k, 0), (0, k), (0, -k), (d, d), (d, -d), (-d, d), (-d, -d)):
            self._ring[k + dy, k + dx] = 1
        self.rects = [r for r in (_intersect(z, self.area)
                                  for z in entry_rects(config, size, self.width, self.height))
                      if r is not None]
        self._past: list[tuple[np.ndarray, tuple[int, int]]] = []

    @property
    def reach(self) -> int:
        """Pixels around a zone whose values a peak depends on (the neighbourhood of the
        peak, the eight boxes around it and their half width): computing on a zone grown
        by this is exact inside the zone."""
        return self.radius + self.shift + self.box // 2 + 1 + self.climb

    def _around(self, energy: np.ndarray) -> np.ndarray:
        """Per pixel the largest of ``energy`` at the eight points ``shift`` px away
        (axes and diagonals; nothing moves beyond the image: 0 there — the computed
        area reaches that far beyond the zones everywhere else): one dilation by the
        eight points (:attr:`_ring`), the maximum of the eight shifted copies exactly."""
        k = self.shift
        return cv2.dilate(energy.astype(np.float32), self._ring, anchor=(k, k),
                          borderType=cv2.BORDER_CONSTANT, borderValue=0)

    def __call__(self, frame_bgr: np.ndarray, origin: tuple[int, int] = (0, 0),
                 targets: np.ndarray | None = None, young: np.ndarray | None = None) -> Peaks:
        """Peaks of ``frame_bgr`` ``(H, W, 3)`` uint8 (a crop whose top-left pixel is at
        ``origin``) against the frame ``gap`` calls ago (the oldest kept, at first);
        remembers this one. No peaks on the first call. ``targets`` ``(M, 2)`` px: where
        the tracked targets are predicted now and where they were ``gap`` frames before
        (every target near the area: :meth:`Dynamics.footprints`); the motion within
        ``explained`` sizes of them is theirs and left out — 1.5 times that around ``young``
        ``(M,)`` bool ones (detected at the border, they may sit on the visible part of a
        person still coming in)."""
        origin = (int(origin[0]), int(origin[1]))
        past = self._past[0] if self._past else None
        self._past.append((frame_bgr, origin))
        if len(self._past) > self.config.gap:
            self._past.pop(0)
        if past is None or past[0].shape != frame_bgr.shape or past[1] != origin:
            if past is not None:  # the crop moved: start again from this frame
                self._past = self._past[-1:]
            return Peaks.empty()
        pts = np.zeros((0, 2)) if targets is None else np.asarray(targets, float).reshape(-1, 2)
        wide = np.zeros(len(pts), bool) if young is None else np.asarray(young, bool)
        ok = np.isfinite(pts).all(axis=1)
        pts, wide = pts[ok], wide[ok]
        found = [self._zone(r, past[0], frame_bgr, origin, pts, wide) for r in self.rects]
        peaks = Peaks.union(found)
        if len(peaks) > 1:  # a pixel in two overlapping zones: once
            _, first = np.unique(peaks.xy, axis=0, return_index=True)
            peaks = Peaks(peaks.xy[first], peaks.strength[first]).ordered()
        return peaks

    def _zone(self, rect: Rect, before: np.ndarray, now: np.ndarray,
              origin: tuple[int, int], targets: np.ndarray, wide: np.ndarray) -> Peaks:
        ox, oy = origin
        h, w = now.shape[:2]
        g = self.reach
        # the zone grown by the reach, clipped to the image and to the crop
        x0, y0 = max(rect[0] - g, 0, ox), max(rect[1] - g, 0, oy)
        x1, y1 = min(rect[2] + g, self.width, ox + w), min(rect[3] + g, self.height, oy + h)
        if x1 <= x0 or y1 <= y0:
            return Peaks.empty()
        a = before[y0 - oy:y1 - oy, x0 - ox:x1 - ox]
        b = now[y0 - oy:y1 - oy, x0 - ox:x1 - ox]
        diff = _relative_change(a, b)
        channels = a.shape[2] if a.ndim == 3 else 1
        # the climb to the head reads all motion, a tracked person's too
        raw = (cv2.boxFilter(diff, cv2.CV_32F, (self.box, self.box),
                             borderType=cv2.BORDER_REPLICATE) / channels if self.climb else None)
        r = self.config.explained * self.size
        keep = None  # 0 where the motion is a tracked target's
        if r > 0 and len(targets):
            near = ((targets[:, 0] > x0 - 2 * r) & (targets[:, 0] < x1 + 2 * r)
                    & (targets[:, 1] > y0 - 2 * r) & (targets[:, 1] < y1 + 2 * r))
            if near.any():  # motion around tracked targets is theirs
                keep = np.full(diff.shape[:2], 255, np.uint8)
                shift = 4  # sub-pixel circle centres, 1/16 px
                centres = np.rint((targets[near] - (x0, y0)) * (1 << shift)).astype(np.int64)
                rad = np.rint(np.where(wide[near], 1.5 * r, r) * (1 << shift)).astype(np.int64)
                circle, line = cv2.circle, cv2.LINE_8  # one call a person: the lists made once
                for c, rr in zip(centres.tolist(), rad.tolist(), strict=True):
                    circle(keep, c, rr, 0, -1, line, shift)
                diff = cv2.bitwise_and(diff, diff, mask=keep)
        energy = cv2.boxFilter(diff, cv2.CV_32F, (self.box, self.box),
                               borderType=cv2.BORDER_REPLICATE) / channels
        # a person is a blob of motion; a shadow moves broad areas and the jitter of the
        # camera lights up long edges (walls, kerbs): what counts is the change over a
        # target's box above the most over any of the eight boxes one size away
        blob = (energy - self._around(energy)).astype(np.float32)
        # peaks stand out over a target's radius (among all pixels, not just the zone's)
        top = cv2.dilate(blob, self.kernel, borderType=cv2.BORDER_REPLICATE)
        inside = np.zeros(energy.shape, bool)
        inside[rect[1] - y0:rect[3] - y0, rect[0] - x0:rect[2] - x0] = True
        m = self.config.min_motion
        rows, cols = np.nonzero(inside & (blob >= top) & (energy >= m) & (blob >= 0.5 * m))
        strength = blob[rows, cols].astype(np.float64)
        if raw is not None and rows.size:
            rows, theirs = self._to_head(raw, rows, cols, keep)
            rows, cols, strength = rows[~theirs], cols[~theirs], strength[~theirs]
        xy = np.stack([cols + x0, rows + y0], axis=1).astype(np.float64)
        return Peaks(xy, strength)

    def _to_head(self, energy: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                 keep: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The rows of the heads above peaks at ``(rows, cols)`` of the box-filtered
        ``energy``, and whether each is a tracked person's (the climb passes through
        their own motion, 0 in ``keep``): the first row up the column whose energy is
        under half the peak's is the blob's top edge; the head is half a box below it
        (never below the peak)."""
        steps = np.arange(1, self.climb + 1)
        ys = np.maximum(rows[:, None] - steps[None, :], 0)
        vals = energy[ys, cols[:, None]]
        below = (vals < 0.5 * energy[rows, cols][:, None]) | (rows[:, None] < steps[None, :])
        edge = np.where(below.any(axis=1), np.argmax(below, axis=1) + 1, self.climb)
        theirs = np.zeros(len(rows), bool)
        if keep is not None:
            on = steps[None, :] <= edge[:, None]  # the column up to the edge
            theirs = ((keep[ys, cols[:, None]] == 0) & on).any(axis=1)
        return rows - np.maximum(edge - self.box // 2, 0), theirs


def user_id_problem(config: DetectorConfig, ids: np.ndarray) -> str | None:
    """Why ``ids`` given by a user (seeds, births) cannot be used while the detector is
    on — ids from ``first_id`` up are the detector's — or None."""
    ids = np.asarray(ids, np.int64).reshape(-1)
    if not config.enabled or not ids.size or ids.max() < config.first_id:
        return None
    return (f"id {int(ids.max())} is in the detector's range (ids from [detector] first_id "
            f"= {config.first_id} up are given to people it finds entering); give seeds and "
            "births smaller ids, raise first_id, or switch the detector off (--no-detect)")


def _border_distance(xy: np.ndarray, width: int, height: int) -> np.ndarray:
    return np.minimum(np.minimum(xy[:, 0], width - xy[:, 0]),
                      np.minimum(xy[:, 1], height - xy[:, 1]))


def recentre(dyn: Dynamics, peaks: Peaks, config: DetectorConfig, width: int,
             height: int) -> np.ndarray:
    """Move each tentative target of ``dyn`` onto the nearest motion peak within half a
    target size (in place: ``pos`` and the newest ``history`` entry), inside the
    ``width x height`` image. Someone detected while still coming in is first seen by
    the part inside; as more of them comes in, their motion's centre moves to theirs.
    Returns ``(N,)`` bool: the targets moved (their appearance models learn afresh)."""
    moved = np.zeros(len(dyn), bool)
    t = dyn.tentative().nonzero()[0]
    if not t.size or not len(peaks):
        return moved
    d, best = cKDTree(peaks.xy).query(dyn.pos[t], k=1)
    near = d <= 0.5 * dyn.size
    t, best = t[near], best[near]
    new = np.clip(peaks.xy[best], 0.0, [width - 1.0, height - 1.0])
    moved[t] = True
    dyn.pos[t] = new
    dyn.history[t, -1] = new
    return moved


def confirm(dyn: Dynamics, config: DetectorConfig, width: int, height: int,
            moving: np.ndarray | None = None) -> np.ndarray:
    """Count this frame's hits of the tentative targets of ``dyn`` (in place: ``hits``)
    and return ``(N,)`` bool: the tentative targets to drop.

    A hit: appearance response at least ``lifecycle.min_score``, no other target within
    half a size, and no move towards the image border while inside the border band. A
    tentative target reaches ``confirm`` hits (active) only once it is seen whole —
    its centre ``inset`` plus half a size in from the border — and is making its way:
    ``travel`` sizes further in from the border than where it was born in the band (or
    ``travel`` sizes from where it was born in an inner zone). It is dropped ``window``
    frames after its birth unless it is making its way (slow walkers take a while to
    come in whole) or still on the motion of someone (``moving`` ``(N,)``: re-centred
    on a motion peak this frame, :func:`recentre`; a birth placed ahead of a person
    walking in waits for them instead of being dropped and born again), and at
    ``3 x window`` anyway; what is left inside of someone walking out, and clutter,
    never qualify."""
    tentative = dyn.tentative()
    if not tentative.any():
        return tentative
    t = tentative.nonzero()[0]
    pos = dyn.pos[t]
    ok = dyn.score[t] >= dyn.config.lifecycle.min_score
    if len(dyn) > 1:  # farther than half a size: inf, which passes too
        d, _ = cKDTree(dyn.pos).query(pos, k=2, distance_upper_bound=0.5 * dyn.size)
        ok &= d[:, 1] >= 0.5 * dyn.size
    prev = dyn.history[t, -2]
    band = (config.inset + config.border) * dyn.size
    now_d = _border_distance(pos, width, height)
    before_d = _border_distance(np.where(np.isfinite(prev), prev, pos), width, height)
    ok &= ~((now_d < before_d) & (np.minimum(now_d, before_d) < band))
    start = dyn.oldest()[t]  # where it was born (a tentative target is young)
    start_d = _border_distance(start, width, height)
    travel = config.travel * dyn.size
    # born in the border band: it must come in; born in an inner zone: it must move
    making = np.where(start_d < band, now_d - start_d >= travel,
                      np.linalg.norm(pos - start, axis=1) >= travel)
    whole = now_d >= (config.inset + 0.5) * dyn.size
    hits = dyn.hits[t] + ok
    dyn.hits[t] = np.where(making & whole, hits, np.minimum(hits, config.confirm - 1))
    age = dyn.age[t]
    still = ~making if moving is None else ~making & ~moving[t]
    drop = dyn.tentative()[t] & (((age >= config.window) & still) | (age >= 3 * config.window))
    out = np.zeros(len(dyn), bool)
    out[t] = drop
    return out


def births(pos: np.ndarray, wh: np.ndarray, size: float, peaks: Peaks,
           config: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """The peaks that are new people: farther than ``clear`` target sizes (``size`` px)
    from every live target (positions ``pos`` ``(N, 2)``, boxes ``wh`` ``(N, 2)`` px)
    and from each other, strongest first. Returns their positions ``(K, 2)`` px and
    boxes ``(K, 2)`` px (the median box of the nearest targets, or ``size`` square when
    there are none)."""
    none = np.zeros((0, 2)), np.zeros((0, 2))
    if not len(peaks):
        return none
    clear = config.clear * size
    # strongest first; ties in raster order (the same in one process and in tiles)
    order = np.lexsort((peaks.xy[:, 0], peaks.xy[:, 1], -peaks.strength))
    xy = peaks.xy[order]
    tree = cKDTree(pos) if len(pos) else None
    if tree is not None:
        d, _ = tree.query(xy, k=1)
        xy = xy[d > clear]
    chosen: list[int] = []
    for i in range(len(xy)):
        if all(np.hypot(*(xy[i] - xy[j])) > clear for j in chosen):
            chosen.append(i)
    xy = xy[chosen]
    if not len(xy):
        return none
    if tree is not None:
        k = min(5, len(pos))
        _, near = tree.query(xy, k=k)
        box = np.median(np.asarray(wh)[np.asarray(near).reshape(len(xy), k)], axis=1)
    else:
        box = np.full((len(xy), 2), float(size))
    return xy, box


def detect(dyn: Dynamics, peaks: Peaks, config: DetectorConfig, width: int, height: int,
           next_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One frame's detector stage 2 on the stream's targets, after the frame and its
    explicit births: re-centres the tentative targets (:func:`recentre`), counts their
    hits (:func:`confirm`), then finds the
    new people among ``peaks`` (:func:`births`) ignoring the targets dropped now.

    Returns ``drop`` ``(N,)`` bool (tentative targets that end now), ``fresh`` ``(N,)``
    bool (tentative targets re-centred: :func:`recentre`), and the new targets' ``ids``
    ``(K,)`` (``next_id`` and up: the caller's counter of detector ids, which never go
    back), ``xy`` ``(K, 2)`` and ``wh`` ``(K, 2)`` px. ``dyn`` is changed in its
    tentative targets' ``hits`` and positions."""
    fresh = recentre(dyn, peaks, config, width, height)
    drop = confirm(dyn, config, width, height, moving=fresh)
    xy, wh = births(dyn.pos[~drop], dyn.wh[~drop], dyn.size, peaks, config)
    return drop, fresh, np.arange(next_id, next_id + len(xy), dtype=np.int64), xy, wh
