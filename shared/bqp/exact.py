"""Exact solution of small instances: a MILP solved by HiGHS (``scipy.optimize.milp``).

The one-hot BQP is MAP inference in a pairwise Markov random field (a block is a
variable, its entries are labels, off-block entries of Q are pair potentials),
so it is linearised over the *local marginal polytope*: for every pair of
coupled blocks ``(a, b)`` a continuous ``y_ij >= 0`` for every label pair, with
``sum_j y_ij = x_i`` for ``i`` in ``a`` and ``sum_i y_ij = x_j`` for ``j`` in ``b``.
With binary x this forces ``y_ij = x_i x_j``; its LP relaxation is much tighter
than the McCormick one (which leaves ``y = 0`` free for every penalised pair),
so branch and bound closes fast. Pairs inside one block vanish (only one
variable of a block is 1) and the diagonal joins the linear term (``x_i^2 = x_i``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import Bounds, LinearConstraint, milp

from crowdtrack.bqp._problem import Problem

__all__ = ["solve_exact"]


def solve_exact(problem: Problem, time_limit: float | None = None) -> tuple[np.ndarray, int, str]:
    """Minimise ``x'Qx + c.x`` over one-hot blocks exactly.

    Returns:
        ``(choice, status, message)``: ``(B,)`` global index per block; status 0
        when proven optimal, 1 when the time limit stopped HiGHS with a feasible
        answer, 2 when no answer was found.
    """
    n = problem.n
    Q = problem.Q.tocoo() if sp.issparse(problem.Q) else sp.coo_matrix(problem.Q)
    b = problem.block_of
    off = (b[Q.row] < b[Q.col]) & (Q.data != 0)
    edges = np.unique(np.stack([b[Q.row[off]], b[Q.col[off]]], axis=1), axis=0).reshape(-1, 2)
    Qd = Q.tocsr()
    cost_parts = [problem.c + Q.diagonal()]
    rows, cols, vals = [problem.block_of], [np.arange(n)], [np.ones(n)]
    r = problem.blocks
    nvar = n
    for ea, eb in edges:  # a Python loop over coupled block pairs: exact is for small instances
        ia = np.arange(problem.starts[ea], problem.starts[ea] + problem.sizes[ea])
        ib = np.arange(problem.starts[eb], problem.starts[eb] + problem.sizes[eb])
        na, nb = ia.size, ib.size
        block = 2.0 * np.asarray(Qd[ia][:, ib].todense())
        cost_parts.append(block.ravel())
        y = nvar + np.arange(na * nb).reshape(na, nb)
        # sum_j y_ij - x_i = 0 for i in a
        rr = r + np.repeat(np.arange(na), nb)
        rows += [rr, r + np.arange(na)]
        cols += [y.ravel(), ia]
        vals += [np.ones(na * nb), -np.ones(na)]
        r += na
        # sum_i y_ij - x_j = 0 for j in b
        rr = r + np.tile(np.arange(nb), na)
        rows += [rr, r + np.arange(nb)]
        cols += [y.ravel(), ib]
        vals += [np.ones(na * nb), -np.ones(nb)]
        r += nb
        nvar += na * nb
    A = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, nvar)
    )
    rhs = np.zeros(r)
    rhs[: problem.blocks] = 1.0
    options = {"disp": False}
    if time_limit is not None:
        options["time_limit"] = float(time_limit)
    res = milp(
        np.concatenate(cost_parts),
        integrality=np.concatenate([np.ones(n), np.zeros(nvar - n)]),
        bounds=Bounds(np.zeros(nvar), np.ones(nvar)),
        constraints=LinearConstraint(A, rhs, rhs),
        options=options,
    )
    if res.x is None:
        return np.full(problem.blocks, -1, np.int64), 2, f"HiGHS found no solution: {res.message}"
    choice = problem.block_argmax(res.x[:n])
    status = 0 if res.status == 0 else 1
    return choice, status, str(res.message)
