"""Coherent-motion neighbours and groups from recent track history (SPEC §3).

Two targets move coherently when they are close and their velocities over the
last frames correlate. Neighbourhood motion uses up to ``k`` coherent neighbours
of each target with weights ``w_j = exp(-d_j/s) / sum_k exp(-d_k/s)``; groups are
the connected components of the strongly coherent pairs, each held in formation
by its minimum spanning tree (one ``minimum_spanning_tree`` call over the whole
graph: the MST of a forest is the MST of each of its trees).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import cKDTree

from crowdtrack import native

__all__ = ["coherence", "group_edges", "neighbour_motion", "neighbour_weights"]

_STILL = 0.05  # px/frame: below this mean speed a target counts as standing


def coherence(
    pos: np.ndarray, history: np.ndarray, radius: float, only: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of targets within ``radius`` and the correlation of their velocities.

    Args:
        pos: ``(N, 2)`` current positions, px.
        history: ``(N, T, 2)`` positions over the last T frames (oldest first), NaN
            where a target was not yet tracked.
        radius: pair distance limit, px.
        only: ``(N,)`` bool: only the pairs with one of these targets (default all).

    Returns:
        ``(pairs, dist, corr)``: ``(P, 2)`` int64 index pairs (i < j), ``(P,)``
        distances px, ``(P,)`` velocity correlation in [-1, 1] (cosine of the
        stacked per-frame velocities over the frames both were tracked; two
        standing targets correlate 1, a standing and a walking one 0).
    """
    n = pos.shape[0]
    if n < 2:
        return np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0)
    pairs = cKDTree(pos).query_pairs(radius, output_type="ndarray").astype(np.int64)
    if only is not None and pairs.size:
        pairs = pairs[only[pairs[:, 0]] | only[pairs[:, 1]]]
    if not pairs.size:
        return np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0)
    vel = np.diff(history, axis=1)  # (N, T-1, 2)
    known = np.isfinite(vel[..., 0])
    vel = np.where(known[..., None], vel, 0.0)
    a, b = pairs[:, 0], pairs[:, 1]
    both = known[a] & known[b]  # (P, T-1)
    va, vb = vel[a] * both[..., None], vel[b] * both[..., None]
    dot = (va * vb).sum(axis=(1, 2))
    na = np.sqrt((va * va).sum(axis=(1, 2)))
    nb = np.sqrt((vb * vb).sum(axis=(1, 2)))
    steps = np.maximum(both.sum(axis=1), 1)
    still_a = na / steps < _STILL
    still_b = nb / steps < _STILL
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(na * nb > 0, dot / (na * nb), 0.0)
    corr = np.where(still_a & still_b, 1.0, np.where(still_a | still_b, 0.0, corr))
    corr = np.where(both.any(axis=1), corr, 0.0)
    dist = np.linalg.norm(pos[a] - pos[b], axis=1)
    return pairs, dist, corr


def _by_row_and_distance(pairs: np.ndarray, dist: np.ndarray, coherent: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``coherent`` pairs both ways, ``(i, j, d)`` ``(2P',)`` each, sorted by row ``i``
    then distance ``d`` (ties in pair order)."""
    i = np.concatenate([pairs[coherent, 0], pairs[coherent, 1]])
    j = np.concatenate([pairs[coherent, 1], pairs[coherent, 0]])
    d = np.concatenate([dist[coherent], dist[coherent]])
    order = np.lexsort((d, i))
    return i[order], j[order], d[order]


def neighbour_weights(
    n: int, pairs: np.ndarray, dist: np.ndarray, coherent: np.ndarray, k: int, scale: float
) -> sp.csr_matrix:
    """``(N, N)`` row-stochastic weights over each target's ``k`` nearest coherent neighbours.

    Rows of targets without coherent neighbours are empty. Weights are
    ``exp(-d/scale)`` normalised per row (the minus sign the paper drops).
    """
    i, j, d = _by_row_and_distance(pairs, dist, coherent)
    if not i.size:
        return sp.csr_matrix((n, n))
    first = i.searchsorted(i)  # index of each row's first entry
    rank = np.arange(i.size) - first
    near = rank < k
    i, j, d = i[near], j[near], d[near]
    w = np.exp(-(d - d.min()) / scale)  # shifting d changes no normalised weight
    sums = np.bincount(i, weights=w, minlength=n)
    # CSR as scipy's COO route builds it (each row's columns ascending; the pairs are
    # distinct), without that route's conversions
    order = np.lexsort((j, i))
    indptr = np.zeros(n + 1, np.int64)
    np.bincount(i, minlength=n).cumsum(out=indptr[1:])
    W = sp.csr_matrix(((w / sums[i])[order], j[order], indptr), shape=(n, n))
    W.has_canonical_format = True
    return W


def neighbour_motion(
    pos: np.ndarray, vel: np.ndarray, pairs: np.ndarray, dist: np.ndarray,
    coherent: np.ndarray, k: int, scale: float
) -> np.ndarray:
    """``(N, 2)`` neighbourhood-motion prediction ``pos + W @ vel`` with the weights
    :func:`neighbour_weights` gives (``pos + vel`` for a target without coherent
    neighbours), bit for bit, in one compiled pass instead of a sparse matrix and its
    product. ``pos``, ``vel`` ``(N, 2)`` px and px/frame; the rest as there."""
    i, j, d = _by_row_and_distance(pairs, dist, coherent)
    if not i.size:
        return pos + vel
    # each row's nearest is among its first k: the least of all is the kept entries' least
    w = np.exp(-(d - d.min()) / scale)
    return native.neighbour_motion(i.astype(np.int64, copy=False),
                                   j.astype(np.int64, copy=False), w, k, pos, vel)


def group_edges(
    n: int, pairs: np.ndarray, dist: np.ndarray, coherent: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-spanning-tree edges of the groups formed by ``coherent`` pairs.

    Returns:
        ``(edges, length)``: ``(E, 2)`` int64 target index pairs and ``(E,)`` their
        current lengths, px (the formation the group term keeps).
    """
    keep = coherent
    if not keep.any():
        return np.zeros((0, 2), np.int64), np.zeros(0)
    a, b, d = pairs[keep, 0], pairs[keep, 1], dist[keep]
    graph = sp.csr_matrix((np.maximum(d, 1e-6), (a, b)), shape=(n, n))
    tree = minimum_spanning_tree(graph).tocoo()
    edges = np.stack([tree.row, tree.col], axis=1).astype(np.int64)
    return edges, tree.data.astype(np.float64)  # the tree's weights are the distances
