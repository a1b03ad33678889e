"""Synthetic BQP instances for tests and benchmarks.

``random_instance`` draws dense couplings of both signs (a worst case with no
structure); ``tracking_instance`` builds the structure of a crowd-tracking frame
(SPEC section 3): targets on a plane, a grid of candidates around each, a noisy
appearance-like linear term with look-alike peaks, a proximity penalty between
candidates of different targets and a group reward along group edges.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

__all__ = ["random_instance", "tracking_instance"]


def random_instance(
    blocks: np.ndarray, rng: np.random.Generator, *, density: float = 0.5, scale: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Dense symmetric ``Q`` (``(n, n)``, N(0,1) entries kept with ``density``) and ``c``
    (``(n,)``, N(0, scale^2))."""
    n = int(np.sum(blocks))
    A = rng.normal(size=(n, n)) * (rng.random((n, n)) < density)
    return (A + A.T) / 2.0, rng.normal(size=n) * scale


def tracking_instance(
    targets: int,
    rng: np.random.Generator,
    *,
    candidates: int = 25,
    size: float = 12.0,
    spacing: float = 1.3,
    proximity: float = 1.0,
    group: float = 0.5,
    lookalikes: float = 0.3,
) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray, np.ndarray]:
    """A frame of crowd tracking as a BQP.

    Args:
        targets: number of targets B.
        rng: random generator.
        candidates: candidates per target (a square grid over a search region of
            twice the target size).
        size: target size, pixels; proximity sigma is half of it.
        spacing: mean distance between neighbouring targets, in target sizes.
        proximity: weight of the proximity penalty.
        group: weight of the group reward (pairs of neighbours in groups of ~3).
        lookalikes: strength of the look-alike peaks of the linear term.

    Returns:
        ``(Q, c, blocks, positions)``: CSR ``(n, n)``, ``(n,)``, ``(B,)`` block sizes
        and ``(n, 2)`` candidate positions, pixels.
    """
    side = np.sqrt(targets) * spacing * size
    centres = rng.uniform(0, side, (targets, 2))
    truth = centres + rng.normal(0, 0.25 * size, (targets, 2))
    k = int(round(np.sqrt(candidates)))
    offs = np.linspace(-size, size, k)
    grid = np.stack(np.meshgrid(offs, offs), axis=-1).reshape(-1, 2)
    pos = (centres[:, None, :] + grid[None]).reshape(-1, 2)
    block_of = np.repeat(np.arange(targets), grid.shape[0])
    sigma = 0.5 * size
    # appearance-like: a peak at the truth, weaker peaks at neighbours (look-alikes)
    d_true = np.linalg.norm(pos - truth[block_of], axis=1)
    c = -np.exp(-(d_true**2) / (2 * sigma**2))
    tree = cKDTree(truth)
    near = tree.query(pos, k=min(3, targets))[1].reshape(pos.shape[0], -1)
    for col in range(1, near.shape[1]):
        d = np.linalg.norm(pos - truth[near[:, col]], axis=1)
        c -= lookalikes * np.exp(-(d**2) / (2 * sigma**2))
    c += rng.normal(0, 0.05, c.shape)
    # proximity between candidates of different targets within 3 sigma
    ctree = cKDTree(pos)
    pairs = ctree.query_pairs(3 * sigma, output_type="ndarray")
    pairs = pairs[block_of[pairs[:, 0]] != block_of[pairs[:, 1]]]
    dp = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    vals = [proximity * np.exp(-(dp**2) / (2 * sigma**2))]
    rows, cols = [pairs[:, 0]], [pairs[:, 1]]
    # groups: each target joined to its nearest neighbour with probability 1/2
    if group > 0 and targets > 1:
        nn = tree.query(truth, k=2)[1][:, 1]
        joined = np.flatnonzero(rng.random(targets) < 0.5)
        for a in joined:
            b = nn[a]
            e = np.linalg.norm(truth[a] - truth[b])
            ia = np.flatnonzero(block_of == a)
            ib = np.flatnonzero(block_of == b)
            dd = np.linalg.norm(pos[ia][:, None] - pos[ib][None], axis=2)
            gv = np.exp(-((dd - e) ** 2) / (2 * sigma**2))
            keep = gv > 1e-3
            ii, jj = np.nonzero(keep)
            rows.append(ia[ii])
            cols.append(ib[jj])
            vals.append(-group * gv[keep])
    r = np.concatenate(rows)
    cc = np.concatenate(cols)
    v = np.concatenate(vals)
    n = pos.shape[0]
    upper = sp.coo_matrix((v, (r, cc)), shape=(n, n)).tocsr()
    Q = ((upper + upper.T) * 0.5).tocsr()
    Q.sum_duplicates()
    blocks = np.full(targets, grid.shape[0])
    return Q, c, blocks, pos
