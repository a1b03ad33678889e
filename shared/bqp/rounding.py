"""From a relaxed solution to a binary one: per-block argmax, then best single-block moves."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from crowdtrack.bqp._problem import Problem

__all__ = ["improve", "round_blocks"]


def round_blocks(problem: Problem, x: np.ndarray) -> np.ndarray:
    """``(B,)`` global index of each block's largest entry of ``x`` (first on ties)."""
    return problem.block_argmax(x)


def _within_block(problem: Problem) -> sp.csr_matrix | np.ndarray:
    """``Q`` restricted to pairs inside one block (zero elsewhere)."""
    b = problem.block_of
    if sp.issparse(problem.Q):
        coo = problem.Q.tocoo()
        keep = b[coo.row] == b[coo.col]
        return sp.csr_matrix((coo.data[keep], (coo.row[keep], coo.col[keep])),
                             shape=problem.Q.shape)
    return np.where(b[:, None] == b[None, :], problem.Q, 0.0)


def _block_graph(problem: Problem) -> sp.csr_matrix:
    """``(B, B)`` CSR pattern of blocks coupled by a nonzero of ``Q`` (no diagonal)."""
    Q = problem.Q if sp.issparse(problem.Q) else sp.csr_matrix(problem.Q)
    coo = Q.tocoo()
    br, bc = problem.block_of[coo.row], problem.block_of[coo.col]
    keep = (br != bc) & (coo.data != 0)
    g = sp.csr_matrix((np.ones(int(keep.sum())), (br[keep], bc[keep])),
                      shape=(problem.blocks, problem.blocks))
    g.sum_duplicates()
    return g


def improve(problem: Problem, choice: np.ndarray, max_rounds: int = 50) -> tuple[np.ndarray, int]:
    """Best single-block moves until none improves (or ``max_rounds``).

    Moving block ``b`` from its chosen ``k`` to ``j`` changes f by
    ``a_j - a_k`` with ``a = c + 2Qx + diag(Q) - 2 Q_w x`` (``Q_w``: within-block part).
    Each round applies, at once, the improving moves of blocks whose improvement
    ranks above every coupled block's, so the moves are independent and their
    predicted decreases add up exactly; f never increases.

    Args:
        problem: the instance.
        choice: ``(B,)`` global index chosen in each block.
        max_rounds: cap on rounds (each costs two matrix-vector products).

    Returns:
        ``(choice, moves)``: the improved ``(B,)`` choice and the number of moves made.
    """
    choice = choice.copy()
    Qw = _within_block(problem)
    diag = problem.Q.diagonal() if sp.issparse(problem.Q) else np.diag(problem.Q).copy()
    graph = _block_graph(problem)
    order_key = np.arange(problem.blocks)
    moves = 0
    for _ in range(max_rounds):
        x = problem.vertex(choice)
        a = problem.c + 2.0 * problem.matvec(x) + diag - 2.0 * np.asarray(Qw @ x).ravel()
        best = problem.block_argmin(a)
        gain = a[choice] - a[best]
        scale = np.abs(a[choice]) + np.abs(a[best]) + 1.0
        better = gain > 1e-12 * scale
        if not better.any():
            break
        rank = np.full(problem.blocks, -1, np.int64)
        idx = np.flatnonzero(better)
        rank[idx[np.lexsort((order_key[idx], gain[idx]))]] = np.arange(idx.size)
        nb_max = np.full(problem.blocks, -1, np.int64)
        rows = np.flatnonzero(np.diff(graph.indptr) > 0)
        if rows.size:
            nb_max[rows] = np.maximum.reduceat(rank[graph.indices], graph.indptr[rows])
        take = better & (rank > nb_max)
        choice[take] = best[take]
        moves += int(take.sum())
    return choice, moves
