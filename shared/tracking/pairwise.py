"""The quadratic terms of SPEC §3 as one sparse symmetric matrix over all candidates.

``x'Qx`` with ``Q = P - G``: the spatial-proximity penalty ``P`` between
candidates of *different* targets, ``exp(-|p_i - p_j|^2 / 2 sigma^2)`` (zero inside
a target's own block, *not* the paper's normalised Laplacian, which rewards
near pairs), and the group reward ``G`` on candidate pairs of targets joined in
a group's minimum spanning tree, ``exp(-(|p_i - p_j| - e_ij)^2 / 2 sigma^2)`` (the
deviation squared). Each unordered pair's cost is split over ``Q_ij`` and
``Q_ji`` so that choosing both costs exactly ``weight * value``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from crowdtrack.native import pair_rows

__all__ = ["candidate_pairs", "pair_matrix", "proximity_pairs", "group_pairs"]

_KEEP = 1e-3  # group rewards below this are left out


def proximity_pairs(
    points: np.ndarray, block_of: np.ndarray, sigma: float, cutoff: float, weight: float,
    *, anchor: np.ndarray | None = None, keep_close: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Penalised pairs ``(i, j, cost)`` of candidates of different targets within
    ``cutoff * sigma`` px. ``points`` is ``(M, 2)``, ``block_of`` ``(M,)``.

    With ``anchor`` (``(N, 2)`` the targets' current positions) and ``keep_close`` k > 0,
    a pair of targets ``d`` px apart gets ``sigma_ab = min(sigma, max(d / k, 0.5))``: the
    penalty of staying at ``d`` is at most ``exp(-k^2 / 2)`` (0.011 at k = 3), so people
    who really are that close are not pushed apart, while collapsing onto one spot
    still costs the full weight."""
    pairs = cKDTree(points).query_pairs(cutoff * sigma, output_type="ndarray")
    pairs = pairs[block_of[pairs[:, 0]] != block_of[pairs[:, 1]]]
    d2 = np.sum((points[pairs[:, 0]] - points[pairs[:, 1]]) ** 2, axis=1)
    s = np.full(len(pairs), float(sigma))
    if anchor is not None and keep_close > 0 and len(pairs):
        ta, tb = block_of[pairs[:, 0]], block_of[pairs[:, 1]]
        d = np.linalg.norm(anchor[ta] - anchor[tb], axis=1)
        s = np.minimum(s, np.maximum(d / keep_close, 0.5))
        keep = d2 <= (cutoff * s) ** 2
        pairs, d2, s = pairs[keep], d2[keep], s[keep]
    return pairs[:, 0], pairs[:, 1], weight * np.exp(-d2 / (2.0 * s**2))


def group_pairs(
    points: np.ndarray, sizes: np.ndarray, edges: np.ndarray, length: np.ndarray,
    sigma: float, weight: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rewarded pairs ``(i, j, -reward)`` between all candidates of the two ends of every
    group edge. ``points`` is ``(M, 2)``, the candidates of target t being the ``sizes[t]``
    rows after those of the targets before it; ``edges`` ``(E, 2)`` target indices;
    ``length`` ``(E,)`` px. Returns candidate (row) indices."""
    if not edges.size:
        z = np.zeros(0, np.int64)
        return z, z, np.zeros(0)
    starts = (sizes.cumsum() - sizes).astype(np.int64)
    a, b = edges[:, 0], edges[:, 1]
    na, nb = sizes[a], sizes[b]
    count = na * nb  # every candidate pair of each edge
    e = np.arange(edges.shape[0]).repeat(count)
    within = np.arange(int(count.sum())) - (count.cumsum() - count).repeat(count)
    i = starts[a][e] + within // nb[e]
    j = starts[b][e] + within % nb[e]
    d = np.linalg.norm(points[i] - points[j], axis=1)
    value = np.exp(-((d - length[e]) ** 2) / (2.0 * sigma**2))
    keep = value > _KEEP
    return i[keep], j[keep], -weight * value[keep]


def pair_matrix(n: int, parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> sp.csr_matrix:
    """Symmetric ``(n, n)`` CSR with each pair's cost split over both triangles."""
    rows = [np.concatenate([i, j]) for i, j, _ in parts]
    cols = [np.concatenate([j, i]) for i, j, _ in parts]
    vals = [np.concatenate([0.5 * v, 0.5 * v]) for _, _, v in parts]
    if not rows:
        return sp.csr_matrix((n, n))
    Q = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    Q.sum_duplicates()
    return Q


# --------------------------------------------------------------------------- compiled


def _both_ways(pairs: np.ndarray, n: int, values: np.ndarray | None = None):
    """CSR of undirected pairs ``(P, 2)`` over ``n`` nodes, each pair in both rows, each
    row sorted by the other end: ``(ptr (n+1,), other (2P,))``, plus ``values`` ``(P,)``
    in the same order when given."""
    a = np.concatenate([pairs[:, 0], pairs[:, 1]]).astype(np.int64)
    b = np.concatenate([pairs[:, 1], pairs[:, 0]]).astype(np.int64)
    # lexsort((b, a))'s order from one key: distinct pairs (the usual case) have distinct
    # keys, whose order any sort gives (numpy's vectorised one is ~8x faster than two
    # stable passes); equal pairs keep theirs by the stable sort
    key = a * n + b
    order = key.argsort()
    if order.size > 1 and (key[order[1:]] == key[order[:-1]]).any():
        order = key.argsort(kind="stable")
    ptr = np.zeros(n + 1, np.int64)
    np.bincount(a, minlength=n).cumsum(out=ptr[1:])
    if values is None:
        return ptr, b[order]
    return ptr, b[order], np.concatenate([values, values]).astype(np.float64)[order]


def _near_targets(origin: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """CSR ``(ptr (N+1,), index)`` of the other targets within Chebyshev distance ``reach``
    of each target's ``origin`` ``(N, 2)``, each row sorted."""
    pairs = cKDTree(origin).query_pairs(reach, p=np.inf, output_type="ndarray")
    return _both_ways(pairs.reshape(-1, 2), origin.shape[0])


def candidate_pairs(
    pos: np.ndarray, sizes: np.ndarray, origin: np.ndarray, reach: float, *,
    proximity: tuple[float, float, float, np.ndarray | None, float] | None,
    group: tuple[np.ndarray, np.ndarray, float, float] | None,
) -> sp.csr_matrix:
    """``Q = P - G`` over every candidate in one compiled pass (the same numbers as
    :func:`pair_matrix` of :func:`proximity_pairs` and :func:`group_pairs`, without a
    k-d tree over all candidates, a COO triple list or a sort).

    Args:
        pos: ``(M, 2)`` candidate positions px, target after target.
        sizes: ``(N,)`` candidates per target.
        origin: ``(N, 2)`` px, a point per target that each of its candidates lies within
            ``reach / 2 - cutoff * sigma / 2`` of (Chebyshev); targets farther apart than
            ``reach`` have no proximity pair.
        reach: px, see ``origin``.
        proximity: ``(sigma px, cutoff, weight, anchor (N, 2) or None, keep_close)``, or
            None when the term is off (see :func:`proximity_pairs`).
        group: ``(edges (E, 2) target indices, length (E,) px, sigma px, weight)``, or None
            (see :func:`group_pairs`).
    """
    pos = np.ascontiguousarray(pos, np.float64).reshape(-1, 2)
    sizes = np.ascontiguousarray(sizes, np.int64)
    n, m = sizes.size, pos.shape[0]
    starts = (sizes.cumsum() - sizes).astype(np.int64)
    origin = np.ascontiguousarray(origin, np.float64).reshape(-1, 2)
    if origin.shape[0] != n or int(sizes.sum()) != m or (n and sizes.min() < 1):
        raise ValueError(f"candidate_pairs: {origin.shape[0]} origins, {n} targets and {m} "
                         "candidates disagree (every target needs a candidate)")
    if proximity is not None and n > 1:
        near_ptr, near = _near_targets(origin, float(reach))
    else:
        near_ptr, near = np.zeros(n + 1, np.int64), np.zeros(0, np.int64)
    if group is not None and len(group[0]):
        edges = np.asarray(group[0], np.int64).reshape(-1, 2)
        if edges.min() < 0 or edges.max() >= n:
            raise ValueError(f"candidate_pairs: group edges outside the {n} targets")
        edge_ptr, edge_to, edge_len = _both_ways(edges, n, np.asarray(group[1]))
        g_sigma, g_weight = float(group[2]), float(group[3])
    else:
        edge_to, edge_len = np.zeros(0, np.int64), np.zeros(0)
        edge_ptr = np.zeros(n + 1, np.int64)
        g_sigma, g_weight = 1.0, 0.0
    if proximity is not None:
        sigma, cutoff, weight, anchor, keep_close = proximity
        anchor = (np.zeros((n, 2)) if anchor is None
                  else np.ascontiguousarray(anchor, np.float64).reshape(-1, 2))
        keep_close = float(keep_close) if proximity[3] is not None else 0.0
    else:
        sigma, cutoff, weight, anchor, keep_close = 1.0, 0.0, 0.0, np.zeros((n, 2)), 0.0
    indptr, indices, data = pair_rows(
        pos, starts, sizes, near_ptr, near, edge_ptr, edge_to, edge_len, anchor,
        prox=proximity is not None, sigma=float(sigma), cutoff=float(cutoff),
        weight=float(weight), keep_close=keep_close, group=group is not None and len(edge_to) > 0,
        g_sigma=g_sigma, g_weight=g_weight, keep_min=_KEEP)
    Q = sp.csr_matrix((data, indices, indptr), shape=(m, m))
    Q.has_sorted_indices = True
    return Q
