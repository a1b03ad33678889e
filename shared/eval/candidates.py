"""Candidate pairs: ground-truth and track points of the same frame closer than a radius."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["candidate_pairs", "estimate_pairs"]

_GAP = 1.0e6  # frame spacing of the lifted points, px


def _lift(frame: np.ndarray, xy: np.ndarray, radius: float) -> np.ndarray:
    """``(M, 3)`` points ``(x, y, frame * gap)``: only same-frame points lie within ``radius``.

    Frames are exact float64 integers times a power-of-ten gap, so differences of
    equal frames are exactly 0 and of different frames at least the gap.
    """
    gap = max(_GAP, 4.0 * float(radius))
    return np.column_stack([np.asarray(xy, np.float64), np.asarray(frame, np.float64) * gap])


def estimate_pairs(
    gt_frame: np.ndarray,
    gt_xy: np.ndarray,
    tr_frame: np.ndarray,
    tr_xy: np.ndarray,
    radius: float,
    *,
    sample: int = 20_000,
) -> float:
    """Expected number of :func:`candidate_pairs` at ``radius``, without listing them.

    Counts the exact pairs of a fixed random sample of at most ``sample``
    ground-truth rows (``cKDTree.count_neighbors``) and scales up: cheap, and
    enough to refuse a radius whose pairs would not fit in memory.
    """
    m = len(gt_frame)
    if m == 0 or len(tr_frame) == 0:
        return 0.0
    rows = np.arange(m)
    if m > sample:
        rows = np.sort(np.random.default_rng(0).choice(m, sample, replace=False))
    a = cKDTree(_lift(np.asarray(gt_frame)[rows], np.asarray(gt_xy)[rows], radius))
    b = cKDTree(_lift(tr_frame, tr_xy, radius))
    return float(a.count_neighbors(b, float(radius))) * m / rows.size


def candidate_pairs(
    gt_frame: np.ndarray,
    gt_xy: np.ndarray,
    tr_frame: np.ndarray,
    tr_xy: np.ndarray,
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (ground-truth row, track row) pair of one frame within ``radius`` px.

    All frames are searched by one k-d tree query: each point is lifted to
    ``(x, y, frame * gap)`` with ``gap`` far beyond ``radius``, so points of
    different frames can never pair and the distance of a same-frame pair is
    exactly its 2-D Euclidean distance (the third coordinate differs by 0).

    Args:
        gt_frame: ``(M,)`` int frame of each ground-truth row.
        gt_xy: ``(M, 2)`` float ground-truth points, px.
        tr_frame: ``(N,)`` int frame of each track row.
        tr_xy: ``(N, 2)`` float track points, px.
        radius: search radius, px (> 0); pairs at exactly ``radius`` are kept.

    Returns:
        ``(gi, ti, d)``: ``(E,)`` int64 ground-truth row, ``(E,)`` int64 track row,
        ``(E,)`` float64 distance in px, sorted by ground-truth row then track row.
    """
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if len(gt_frame) == 0 or len(tr_frame) == 0:
        return empty
    a, b = _lift(gt_frame, gt_xy, radius), _lift(tr_frame, tr_xy, radius)
    pairs = cKDTree(a).sparse_distance_matrix(cKDTree(b), float(radius), output_type="ndarray")
    gi = pairs["i"].astype(np.int64)
    ti = pairs["j"].astype(np.int64)
    order = np.lexsort((ti, gi))
    gi, ti = gi[order], ti[order]
    # recompute distances in 2-D so they do not depend on the tree's arithmetic
    d = np.hypot(*(np.asarray(gt_xy, np.float64)[gi] - np.asarray(tr_xy, np.float64)[ti]).T)
    keep = d <= radius
    return gi[keep], ti[keep], d[keep]
