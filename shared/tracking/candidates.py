"""Candidate locations per target and their linear costs, for all targets at once.

Every target has a filter window of ``W x W`` pixels whose centre index
``W // 2`` sits on its rounded predicted position. The linear part of the
objective, ``c_a + zeta c_m + eta c_nm``, is evaluated on the whole window as a
``(N, W, W)`` map; candidates are either a dense grid over the search region or,
with the paper's speed-up, the ``m`` best local minima of that map plus a 3x3
set of samples around each.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter

__all__ = ["Candidates", "linear_cost_map", "select_candidates"]


@dataclass(frozen=True)
class Candidates:
    """Candidate locations of N targets, K each.

    Attributes:
        offset: ``(N, K, 2)`` int64 window indices (col, row) of each candidate.
        pos: ``(N, K, 2)`` float64 image positions (x, y), px.
        cost: ``(N, K)`` float64 linear cost.
        score: ``(N, K)`` float64 appearance response (higher is better).
    """

    offset: np.ndarray
    pos: np.ndarray
    cost: np.ndarray
    score: np.ndarray

    @property
    def per_target(self) -> int:
        return int(self.offset.shape[1])


def _gauss_cost(origin: np.ndarray, target: np.ndarray, window: int, sigma: np.ndarray):
    """``(N, W, W)`` Gaussian cost ``|p - target|^2 / 2 sigma^2`` (the negative log of a
    Gaussian likelihood) over window positions p."""
    half = window // 2
    grid = np.arange(window, dtype=np.float64) - half
    dx = origin[:, 0, None] + grid[None, :] - target[:, 0, None]  # (N, W) along columns
    dy = origin[:, 1, None] + grid[None, :] - target[:, 1, None]  # (N, W) along rows
    inv = 1.0 / (2.0 * sigma**2)
    return (dy[:, :, None] ** 2 + dx[:, None, :] ** 2) * inv[:, None, None]


def linear_cost_map(
    response: np.ndarray,
    origin: np.ndarray,
    predicted: np.ndarray,
    neighbour_predicted: np.ndarray | None,
    *,
    motion: tuple[float, np.ndarray] | None,
    neighbourhood: tuple[float, np.ndarray] | None,
) -> np.ndarray:
    """``(N, W, W)`` linear cost ``-response + zeta c_m + eta c_nm``.

    Args:
        response: ``(N, W, W)`` appearance response (higher is better).
        origin: ``(N, 2)`` int image position of each window's centre index.
        predicted: ``(N, 2)`` constant-velocity predictions, px.
        neighbour_predicted: ``(N, 2)`` neighbourhood-motion predictions, px.
        motion: ``(zeta, sigma (N,) px)`` or None when the term is off.
        neighbourhood: ``(eta, sigma (N,) px)`` or None when the term is off.
    """
    cost = -response.astype(np.float64)
    w = response.shape[1]
    if motion is not None:
        cost += motion[0] * _gauss_cost(origin, predicted, w, motion[1])
    if neighbourhood is not None and neighbour_predicted is not None:
        cost += neighbourhood[0] * _gauss_cost(origin, neighbour_predicted, w, neighbourhood[1])
    return cost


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
) -> Candidates:
    """Candidates inside the search region ``|offset| <= radius`` (px, per target).

    Dense: a grid of ``stride`` px over the largest region (offsets beyond a
    target's own radius are clipped onto its border). Speed-up: the ``extrema``
    lowest local minima of ``cost`` inside the region and a 3x3 grid of
    ``samples_step`` px around each (clipped into the region).
    """
    n, w, _ = cost.shape
    half = w // 2
    r = np.clip(np.floor(radius).astype(np.int64), 1, half - 1)
    if speedup:
        grid = np.arange(w) - half
        inside = (np.abs(grid)[None, :, None] <= r[:, None, None]) & (
            np.abs(grid)[None, None, :] <= r[:, None, None])
        masked = np.where(inside, cost, np.inf)
        local = masked <= minimum_filter(masked, size=(1, 3, 3), mode="nearest")
        flat = np.where(local & inside, masked, np.inf).reshape(n, -1)
        m = min(extrema, flat.shape[1])
        top = np.argpartition(flat, m - 1, axis=1)[:, :m]
        missing = ~np.isfinite(np.take_along_axis(flat, top, axis=1))
        best = np.argmin(masked.reshape(n, -1), axis=1)
        top = np.where(missing, best[:, None], top)
        rows, cols = np.divmod(top, w)  # (N, m)
        step = np.array([-samples_step, 0, samples_step])
        dy, dx = np.meshgrid(step, step, indexing="ij")
        rows = rows[:, :, None] + dy.ravel()[None, None, :]
        cols = cols[:, :, None] + dx.ravel()[None, None, :]
        rows = rows.reshape(n, -1)
        cols = cols.reshape(n, -1)
    else:
        g = np.arange(-int(r.max()), int(r.max()) + 1, stride)
        dy, dx = np.meshgrid(g, g, indexing="ij")
        rows = np.broadcast_to(half + dy.ravel(), (n, dy.size))
        cols = np.broadcast_to(half + dx.ravel(), (n, dx.size))
    lo, hi = half - r[:, None], half + r[:, None]
    rows = np.clip(rows, lo, hi)
    cols = np.clip(cols, lo, hi)
    idx = np.arange(n)[:, None]
    offset = np.stack([cols, rows], axis=-1).astype(np.int64)
    pos = origin[:, None, :].astype(np.float64) + (offset - half)
    return Candidates(offset=offset, pos=pos, cost=cost[idx, rows, cols],
                      score=response[idx, rows, cols].astype(np.float64))
