"""The validated problem: ``x'Qx + c.x`` over one-hot blocks, and per-block reductions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from crowdtrack.native import csr_matvec

__all__ = ["Problem", "validate"]


@dataclass(frozen=True)
class Problem:
    """A validated instance.

    Attributes:
        Q: ``(n, n)`` symmetric float64, CSR sparse or dense ndarray.
        c: ``(n,)`` float64 linear term.
        sizes: ``(B,)`` int64 block sizes, >= 1, summing to n.
        starts: ``(B,)`` int64 index of each block's first variable.
        block_of: ``(n,)`` int64 block of each variable.
    """

    Q: sp.csr_matrix | np.ndarray
    c: np.ndarray
    sizes: np.ndarray
    starts: np.ndarray
    block_of: np.ndarray

    @property
    def n(self) -> int:
        return int(self.c.shape[0])

    @property
    def blocks(self) -> int:
        return int(self.sizes.shape[0])

    def matvec(self, v: np.ndarray) -> np.ndarray:
        """``Q @ v`` as a flat float64 array."""
        return dot(self.Q, v)

    def rows_sum(self, rows: np.ndarray) -> np.ndarray:
        """``Q @ v`` for the 0/1 vector ``v`` with ones at ``rows`` (distinct), in time
        proportional to those rows' nonzeros, not to all of Q (Q is symmetric)."""
        Q = self.Q
        if not sp.issparse(Q):
            return Q[rows].sum(axis=0)
        start, stop = Q.indptr[rows], Q.indptr[rows + 1]
        lengths = stop - start
        total = int(lengths.sum())
        if total == 0:
            return np.zeros(self.n)
        offsets = (start - np.concatenate([[0], lengths.cumsum()[:-1]])).repeat(lengths)
        k = np.arange(total) + offsets
        return np.bincount(Q.indices[k], weights=Q.data[k], minlength=self.n)

    def objective(self, x: np.ndarray) -> float:
        """``f(x) = x'Qx + c.x``."""
        return float(x @ self.matvec(x) + self.c @ x)

    def block_sum(self, v: np.ndarray) -> np.ndarray:
        """``(B,)`` sum of ``v`` over each block."""
        return np.add.reduceat(v, self.starts)

    def block_argmin(self, v: np.ndarray) -> np.ndarray:
        """``(B,)`` global index of the first minimum of ``v`` in each block (v has no NaN)."""
        m = np.minimum.reduceat(v, self.starts)
        return self._first(v == m[self.block_of])

    def block_argmax(self, v: np.ndarray) -> np.ndarray:
        """``(B,)`` global index of the first maximum of ``v`` in each block."""
        m = np.maximum.reduceat(v, self.starts)
        return self._first(v == m[self.block_of])

    def _first(self, hit: np.ndarray) -> np.ndarray:
        idx = hit.nonzero()[0]
        b = self.block_of[idx]
        keep = np.empty(idx.shape, bool)
        keep[:1] = True
        keep[1:] = b[1:] != b[:-1]
        return idx[keep]

    def vertex(self, index: np.ndarray) -> np.ndarray:
        """``(n,)`` 0/1 float64 vertex with a one at each of the ``(B,)`` global ``index``."""
        x = np.zeros(self.n)
        x[index] = 1.0
        return x


class Rows:
    """A square float64 CSR matrix as its three arrays, for :func:`dot` alone: what the
    solver builds for itself needs no scipy matrix (whose constructor checks its arrays
    in some 70 calls)."""

    __slots__ = ("data", "indices", "indptr")

    def __init__(self, data: np.ndarray, indices: np.ndarray, indptr: np.ndarray) -> None:
        self.data, self.indices, self.indptr = data, indices, indptr


def dot(M, v: np.ndarray) -> np.ndarray:
    """``M @ v`` as a flat float64 array, for a dense or sparse ``(n, m)`` M (or
    :class:`Rows`) and ``(m,)`` v; a float64 csr_matrix by the compiled kernel (scipy's
    bits, without its dispatch: the solver's rounds make many small products)."""
    if type(M) is Rows:
        return csr_matvec(M.indptr, M.indices, M.data, np.asarray(v, np.float64))
    if (type(M) is sp.csr_matrix and M.dtype == np.float64 and v.ndim == 1
            and v.dtype == np.float64):
        return csr_matvec(M.indptr, M.indices, M.data, v)
    return np.asarray(M @ v, dtype=np.float64).ravel()


def _as_matrix(Q) -> sp.csr_matrix | np.ndarray:
    if type(Q) is sp.csr_matrix and Q.dtype == np.float64:
        return Q  # what the conversion below would make: the same arrays, no new object
    if sp.issparse(Q):
        return sp.csr_matrix(Q, dtype=np.float64)
    try:
        return np.asarray(Q, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("Q: must be a square numeric array or scipy sparse matrix") from None


def validate(Q, c, blocks, x0=None, check: bool = True) -> tuple[Problem, np.ndarray | None]:
    """Check the inputs of :func:`crowdtrack.bqp.solve_bqp`; messages name the argument.

    ``check=False`` skips the O(nnz) finiteness and symmetry checks of Q (shapes are
    always checked)."""
    sizes = np.asarray(blocks)
    if sizes.ndim != 1 or sizes.size == 0:
        raise ValueError("blocks: must be a non-empty 1-D sequence of block sizes")
    if not np.issubdtype(sizes.dtype, np.number) or np.any(sizes != np.round(sizes)):
        raise ValueError("blocks: block sizes must be integers")
    sizes = sizes.astype(np.int64)
    if np.any(sizes <= 0):
        i = int((sizes <= 0).nonzero()[0][0])
        raise ValueError(f"blocks: block {i} has size {sizes[i]}; every block needs >= 1 variable")
    n = int(sizes.sum())
    c = np.asarray(c, dtype=np.float64)
    if c.shape != (n,):
        raise ValueError(f"c: shape {c.shape} does not match the {n} variables of blocks")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"c: entry {int(np.flatnonzero(~np.isfinite(c))[0])} is NaN or inf")
    Q = _as_matrix(Q)
    if Q.shape != (n, n):
        raise ValueError(f"Q: shape {Q.shape} does not match the {n} variables of blocks")
    data = Q.data if sp.issparse(Q) else Q
    if check and not np.all(np.isfinite(data)):
        raise ValueError("Q: contains NaN or inf")
    scale = float(np.abs(data).max()) if check and data.size else 0.0
    asym = abs(Q - Q.T) if check else None
    asym = float(asym.max()) if asym is not None and asym.shape[0] else 0.0
    if asym > 1e-9 * max(scale, 1.0):
        raise ValueError(
            f"Q: not symmetric (max |Q - Q.T| = {asym:.3g}); pass (Q + Q.T) / 2, which has "
            "the same objective"
        )
    starts = np.concatenate([[0], sizes.cumsum()[:-1]]).astype(np.int64)
    problem = Problem(Q=Q, c=c, sizes=sizes, starts=starts,
                      block_of=np.arange(sizes.size).repeat(sizes))
    if x0 is None:
        return problem, None
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.shape != (n,):
        raise ValueError(f"x0: shape {x0.shape} does not match the {n} variables of blocks")
    if not np.all(np.isfinite(x0)) or np.any(x0 < -1e-9):
        raise ValueError("x0: entries must be finite and >= 0")
    sums = problem.block_sum(np.clip(x0, 0, None))
    bad = (np.abs(sums - 1.0) > 1e-6).nonzero()[0]
    if bad.size:
        b = int(bad[0])
        raise ValueError(f"x0: block {b} sums to {sums[b]:.6g}; every block must sum to 1")
    x0 = np.clip(x0, 0, None)
    return problem, x0 / problem.block_sum(x0)[problem.block_of]
