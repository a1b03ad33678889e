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

__all__ = ["pair_matrix", "proximity_pairs", "group_pairs"]

_KEEP = 1e-3  # group rewards below this are left out


def proximity_pairs(
    points: np.ndarray, block_of: np.ndarray, sigma: float, cutoff: float, weight: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Penalised pairs ``(i, j, cost)`` of candidates of different targets within
    ``cutoff * sigma`` px. ``points`` is ``(M, 2)``, ``block_of`` ``(M,)``."""
    pairs = cKDTree(points).query_pairs(cutoff * sigma, output_type="ndarray")
    pairs = pairs[block_of[pairs[:, 0]] != block_of[pairs[:, 1]]]
    d2 = np.sum((points[pairs[:, 0]] - points[pairs[:, 1]]) ** 2, axis=1)
    return pairs[:, 0], pairs[:, 1], weight * np.exp(-d2 / (2.0 * sigma**2))


def group_pairs(
    pos: np.ndarray, edges: np.ndarray, length: np.ndarray, sigma: float, weight: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rewarded pairs ``(i, j, -reward)`` between all candidates of the two ends of every
    group edge. ``pos`` is ``(N, K, 2)``; ``edges`` ``(E, 2)`` target indices; ``length``
    ``(E,)`` px. Returns flat candidate indices ``target * K + k``."""
    if not edges.size:
        z = np.zeros(0, np.int64)
        return z, z, np.zeros(0)
    k = pos.shape[1]
    a, b = edges[:, 0], edges[:, 1]
    d = np.linalg.norm(pos[a][:, :, None, :] - pos[b][:, None, :, :], axis=-1)  # (E, K, K)
    value = np.exp(-((d - length[:, None, None]) ** 2) / (2.0 * sigma**2))
    e, ka, kb = np.nonzero(value > _KEEP)
    return a[e] * k + ka, b[e] * k + kb, -weight * value[e, ka, kb]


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
