"""Candidate locations per target and their linear costs, for all targets at once.

Every target has a filter window of ``W x W`` pixels whose centre index
``W // 2`` sits on its rounded predicted position. The linear part of the
objective, ``c_a + zeta c_m + eta c_nm``, is evaluated on the whole window as a
``(N, W, W)`` map; candidates are either a dense grid over the search region or,
with the paper's speed-up, the ``m`` best local minima of that map plus a 3x3
set of samples around each. Repeated locations of one target (samples of nearby
minima overlap, offsets clipped onto the region's border coincide) are kept
once, so targets have different numbers of candidates: on the concourse scene
9 distinct of the 27 sampled on average, which cuts the quadratic terms' pairs
about ninefold without changing the problem (a repeat is the same choice).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from crowdtrack import native
from crowdtrack.numeric import clamp

__all__ = ["Candidates", "candidates", "linear_cost_map", "peak_to_sidelobe", "select_candidates",
           "subpixel_shift"]


@dataclass(frozen=True)
class Candidates:
    """Candidate locations of N targets, ``sizes[t]`` of target t, M in all, stored
    target after target (the blocks of the BQP).

    Attributes:
        offset: ``(M, 2)`` int64 window indices (col, row) of each candidate.
        pos: ``(M, 2)`` float64 image positions (x, y), px.
        cost: ``(M,)`` float64 linear cost.
        score: ``(M,)`` float64 appearance response (higher is better).
        sizes: ``(N,)`` int64 candidates per target, each >= 1.
    """

    offset: np.ndarray
    pos: np.ndarray
    cost: np.ndarray
    score: np.ndarray
    sizes: np.ndarray

    @functools.cached_property
    def starts(self) -> np.ndarray:
        """``(N,)`` index of each target's first candidate (made once, read-only)."""
        starts = (self.sizes.cumsum() - self.sizes).astype(np.int64)
        starts.flags.writeable = False
        return starts

    @property
    def block_of(self) -> np.ndarray:
        """``(M,)`` target of each candidate."""
        return np.arange(self.sizes.size).repeat(self.sizes)


def _axis_costs(origin: np.ndarray, target: np.ndarray, window: int, weight,
                sigma: np.ndarray, step: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """The Gaussian cost ``weight |p - target|^2 / 2 sigma^2`` (the negative log of a
    Gaussian likelihood) over window positions p is separable: ``(N, W)`` parts along
    the columns (x) and along the rows (y). ``step``: ``(N,)`` image px per window px."""
    half = window // 2
    grid = np.arange(window, dtype=np.float64) - half
    grid = grid[None, :] if step is None else step[:, None] * grid[None, :]
    scale = (weight / (2.0 * sigma**2))[:, None]
    dx = origin[:, 0, None] + grid - target[:, 0, None]
    dy = origin[:, 1, None] + grid - target[:, 1, None]
    return scale * dx**2, scale * dy**2


def _axis_parts(n: int, w: int, origin, predicted, neighbour_predicted, motion, neighbourhood,
                step=None):
    """``(N, W)`` row and column parts of the motion terms (see :func:`linear_cost_map`)."""
    cols, rows = np.zeros((n, w)), np.zeros((n, w))
    for target, term in [(predicted, motion), (neighbour_predicted, neighbourhood)]:
        if term is not None and target is not None:
            cx, cy = _axis_costs(origin, target, w, term[0], term[1], step)
            cols += cx
            rows += cy
    return rows, cols


def candidates(
    response: np.ndarray, origin: np.ndarray, predicted: np.ndarray,
    neighbour_predicted: np.ndarray | None, radius: np.ndarray, *,
    motion: tuple[float, np.ndarray] | None, neighbourhood: tuple[float, np.ndarray] | None,
    stride: int, speedup: bool, extrema: int, samples_step: int,
    step: np.ndarray | None = None,
) -> Candidates:
    """:func:`select_candidates` on :func:`linear_cost_map` in one step; with the speed-up,
    one compiled pass that never builds the ``(N, W, W)`` cost map (the same
    candidates and costs). ``step``: ``(N,)`` image px per window px of each target's
    window (windows cut at the target's own scale, :class:`~crowdtrack.tracking.patches.Cut`;
    default 1); ``radius`` stays in image px."""
    n, w, _ = response.shape
    if not speedup:
        cost = linear_cost_map(response, origin, predicted, neighbour_predicted,
                               motion=motion, neighbourhood=neighbourhood, step=step)
        return select_candidates(cost, response, origin, radius, stride=stride, speedup=False,
                                 extrema=extrema, samples_step=samples_step, step=step)
    rows, cols = _axis_parts(n, w, origin, predicted, neighbour_predicted, motion,
                             neighbourhood, step)
    r = clamp(np.floor(radius if step is None else radius / step).astype(np.int64), 1,
              w // 2 - 1)
    offset, cost, score, sizes = native.select_candidates(response, rows, cols, r, extrema,
                                                          samples_step)
    target = np.arange(n).repeat(sizes)
    pos = origin[target].astype(np.float64) + _scaled(offset - w // 2, step, target)
    return Candidates(offset=offset, pos=pos, cost=cost, score=score, sizes=sizes)


def _scaled(d: np.ndarray, step: np.ndarray | None, target: np.ndarray) -> np.ndarray:
    """Window offsets ``d`` ``(M, 2)`` of targets ``target`` ``(M,)`` in image px."""
    return d if step is None else d * step[target, None]


def linear_cost_map(
    response: np.ndarray,
    origin: np.ndarray,
    predicted: np.ndarray,
    neighbour_predicted: np.ndarray | None,
    *,
    motion: tuple[float, np.ndarray] | None,
    neighbourhood: tuple[float, np.ndarray] | None,
    step: np.ndarray | None = None,
) -> np.ndarray:
    """``(N, W, W)`` linear cost ``-response + zeta c_m + eta c_nm``.

    Args:
        response: ``(N, W, W)`` appearance response (higher is better).
        origin: ``(N, 2)`` int image position of each window's centre index.
        predicted: ``(N, 2)`` constant-velocity predictions, px.
        neighbour_predicted: ``(N, 2)`` neighbourhood-motion predictions, px.
        motion: ``(zeta, sigma (N,) px)`` or None when the term is off; zeta a scalar or
            ``(N,)`` per target.
        neighbourhood: ``(eta, sigma (N,) px)`` or None when the term is off; eta likewise.
        step: ``(N,)`` image px per window px (default 1).
    """
    n, w, _ = response.shape
    rows, cols = _axis_parts(n, w, origin, predicted, neighbour_predicted, motion,
                             neighbourhood, step)
    cost = rows[:, :, None] + cols[:, None, :]
    cost -= response
    return cost


def _min3x3(a: np.ndarray) -> np.ndarray:
    """``(N, S, S)`` minimum over each 3x3 neighbourhood within each map (what
    ``scipy.ndimage.minimum_filter(a, (1, 3, 3), mode="nearest")`` gives): the maps,
    each framed by +inf, stacked into one tall image for one ``cv2.erode`` — 3x faster
    at thousands of targets."""
    n, h, w = a.shape
    framed = np.full((n, h + 2, w + 2), np.inf)
    framed[:, 1:-1, 1:-1] = a
    out = cv2.erode(framed.reshape(n * (h + 2), w + 2), np.ones((3, 3), np.uint8),
                    borderType=cv2.BORDER_REPLICATE)
    return out.reshape(n, h + 2, w + 2)[:, 1:-1, 1:-1]


def select_candidates(
    cost: np.ndarray,
    response: np.ndarray,
    origin: np.ndarray,
    radius: np.ndarray,
    *,
    stride: int,
    speedup: bool,
    extrema: int,
    samples_step: int,
    step: np.ndarray | None = None,
) -> Candidates:
    """Candidates inside the search region ``|offset| <= radius`` (image px, per target;
    ``step``: ``(N,)`` image px per window px, default 1).

    Dense: a grid of ``stride`` px over the largest region (offsets beyond a
    target's own radius are clipped onto its border; repeats are kept once).
    Speed-up: the ``extrema`` lowest local minima of ``cost`` inside the region and a 3x3 grid of
    ``samples_step`` px around each (clipped into the region).
    """
    n, w, _ = cost.shape
    half = w // 2
    r = clamp(np.floor(radius if step is None else radius / step).astype(np.int64), 1,
              half - 1)
    if speedup:
        big = int(r.max())  # work on the window's central (2 big + 1)^2 crop only
        lo0 = half - big
        sub = cost[:, lo0:half + big + 1, lo0:half + big + 1]
        side = 2 * big + 1
        if np.all(r == big):
            masked = np.ascontiguousarray(sub)
        else:
            grid = np.abs(np.arange(side) - big)
            inside = (grid[None, :, None] <= r[:, None, None]) & (
                grid[None, None, :] <= r[:, None, None])
            masked = np.where(inside, sub, np.inf)
        local = masked <= _min3x3(masked)
        flat = np.where(local, masked, np.inf).reshape(n, -1)
        m = min(extrema, flat.shape[1])
        top = np.argpartition(flat, m - 1, axis=1)[:, :m]
        missing = ~np.isfinite(np.take_along_axis(flat, top, axis=1))
        best = np.argmin(masked.reshape(n, -1), axis=1)
        top = np.where(missing, best[:, None], top)
        rows, cols = np.divmod(top, side)  # (N, m) in the crop
        ring = np.array([-samples_step, 0, samples_step])
        dy, dx = np.meshgrid(ring, ring, indexing="ij")
        rows = lo0 + rows[:, :, None] + dy.ravel()[None, None, :]
        cols = lo0 + cols[:, :, None] + dx.ravel()[None, None, :]
        rows = rows.reshape(n, -1)
        cols = cols.reshape(n, -1)
    else:
        g = np.arange(-int(r.max()), int(r.max()) + 1, stride)
        dy, dx = np.meshgrid(g, g, indexing="ij")
        rows = np.broadcast_to(half + dy.ravel(), (n, dy.size))
        cols = np.broadcast_to(half + dx.ravel(), (n, dx.size))
    lo, hi = half - r[:, None], half + r[:, None]
    rows = clamp(rows, lo, hi)
    cols = clamp(cols, lo, hi)
    # each target's distinct locations, in window order (row-major)
    key = np.sort(rows * w + cols, axis=1)
    first = np.ones(key.shape, bool)
    first[:, 1:] = key[:, 1:] != key[:, :-1]
    target = np.broadcast_to(np.arange(n)[:, None], key.shape)[first]
    rows, cols = np.divmod(key[first], w)
    offset = np.stack([cols, rows], axis=-1).astype(np.int64)
    pos = origin[target].astype(np.float64) + _scaled(offset - half, step, target)
    return Candidates(offset=offset, pos=pos, cost=cost[target, rows, cols],
                      score=response[target, rows, cols].astype(np.float64),
                      sizes=first.sum(axis=1).astype(np.int64))


def subpixel_shift(response: np.ndarray, offset: np.ndarray,
                   which: np.ndarray | None = None) -> np.ndarray:
    """``(N, 2)`` parabolic sub-pixel shift of the response peak at ``offset`` ``(N, 2)``
    (col, row) of each response window ``(N, W, W)``; or, with ``which`` ``(N,)``, of
    window ``which[k]`` of ``response`` ``(R, W, W)`` for offset k (no window copied)."""
    w = response.shape[1]
    col = clamp(offset[:, 0], 1, w - 2)
    row = clamp(offset[:, 1], 1, w - 2)
    i = np.arange(len(offset)) if which is None else np.asarray(which, np.int64)
    centre = response[i, row, col]

    def shift(lo, hi):
        den = lo - 2.0 * centre + hi
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(den < 0, 0.5 * (lo - hi) / den, 0.0)
        return clamp(s, -0.5, 0.5)

    dx = shift(response[i, row, col - 1], response[i, row, col + 1])
    dy = shift(response[i, row - 1, col], response[i, row + 1, col])
    return np.stack([dx, dy], axis=1)


def peak_to_sidelobe(response: np.ndarray) -> np.ndarray:
    """``(N,)`` peak-to-sidelobe ratio of each target's response window ``(N, W, W)``:
    its maximum less its mean, over its standard deviation (Bolme et al., "Visual object
    tracking using adaptive correlation filters", CVPR 2010, whose tracker stops
    trusting a window below about 7). A target in view gives a clear peak, 8-10 on the
    generated crowds; one hidden behind a pillar gives a flat window, 3-6."""
    r = np.asarray(response, np.float64).reshape(len(response), -1)
    if not r.shape[1]:
        return np.zeros(len(r))
    return (r.max(axis=1) - r.mean(axis=1)) / np.maximum(r.std(axis=1), 1e-12)
