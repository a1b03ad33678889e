"""Binary quadratic programs over one-hot blocks: ``min x'Qx + c.x``, one 1 per block.

One public function, :func:`solve_bqp`, after scipy.optimize's ``milp``: inputs are
validated with messages that name the argument (``ValueError``), and the outcome
is returned as a :class:`BQPResult` (status, message, x, objective), never raised.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from crowdtrack.bqp._problem import Problem, validate
from crowdtrack.bqp.exact import solve_exact
from crowdtrack.bqp.frank_wolfe import METHODS, STEP_RULES, frank_wolfe
from crowdtrack.bqp.rounding import LocalSearch, kick, round_blocks
from crowdtrack.native import csr_diagonal

__all__ = ["BQPResult", "solve_bqp"]

_ALL_METHODS = (*METHODS, "exact")
AUTO_KICKS = 30  # kicks by default on problems of at most AUTO_KICKS_BLOCKS blocks
AUTO_KICKS_BLOCKS = 64


@dataclass(frozen=True)
class BQPResult:
    """The outcome of :func:`solve_bqp`.

    Attributes:
        x: ``(n,)`` int8 binary solution, exactly one 1 per block.
        choice: ``(B,)`` int64 index of the chosen variable inside each block.
        objective: ``x'Qx + c.x`` at the binary ``x``.
        relaxed_objective: objective of the relaxation at ``x_relaxed`` (of the
            convexified problem when ``convexify`` was on; NaN for ``exact``).
        x_relaxed: ``(n,)`` float64 relaxed solution (the binary x for ``exact``).
        gap: Frank-Wolfe duality gap at ``x_relaxed`` (0 for ``exact`` when optimal).
        iterations: Frank-Wolfe iterations (0 for ``exact``).
        status: 0 converged (gap <= eps) or proven optimal; 1 iteration or time
            limit reached, ``x`` is the best found; 2 no solution found.
        message: what happened, in words.
        method: the method used.
        moves: block changes made by the local improvement after rounding and kept
            by the kicks.
        seconds: wall time of the solve.
        gaps: ``(iterations + 1,)`` duality gap before each iteration (benchmarks).
    """

    x: np.ndarray
    choice: np.ndarray
    objective: float
    relaxed_objective: float
    x_relaxed: np.ndarray
    gap: float
    iterations: int
    status: int
    message: str
    method: str
    moves: int = 0
    seconds: float = 0.0
    gaps: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    @property
    def success(self) -> bool:
        """True when status is 0."""
        return self.status == 0


def _convexified(problem: Problem) -> Problem:
    """Same binary objective, convex relaxation: ``Q + diag(u)``, ``c - u``.

    ``u_i = max(0, sum_{j != i} |Q_ij| - Q_ii)`` makes ``Q + diag(u)`` diagonally
    dominant, hence positive semidefinite; for binary x, ``x_i^2 = x_i`` so
    ``x'diag(u)x - u.x = 0``.
    """
    Q = problem.Q
    if sp.issparse(Q):
        diag = Q.diagonal()
        off = np.asarray(abs(Q).sum(axis=1)).ravel() - np.abs(diag)
        u = np.maximum(0.0, off - diag)
        Qc = (Q + sp.diags(u)).tocsr()
    else:
        diag = np.diag(Q)
        off = np.abs(Q).sum(axis=1) - np.abs(diag)
        u = np.maximum(0.0, off - diag)
        Qc = Q + np.diag(u)
    return Problem(Q=Qc, c=problem.c - u, sizes=problem.sizes, starts=problem.starts,
                   block_of=problem.block_of)


def _diagonal(Q) -> np.ndarray:
    if type(Q) is sp.csr_matrix and Q.dtype == np.float64 and Q.shape[0] == Q.shape[1]:
        return csr_diagonal(Q.indptr, Q.indices, Q.data)  # scipy's bits, one call
    return Q.diagonal() if sp.issparse(Q) else np.diag(Q).copy()


def _check_options(method, eps, max_iter, step, time_limit, kicks) -> None:
    if method not in _ALL_METHODS:
        raise ValueError(f"method: {method!r} is not one of {', '.join(_ALL_METHODS)}")
    if step not in STEP_RULES:
        raise ValueError(f"step: {step!r} is not one of {', '.join(STEP_RULES)}")
    if not (isinstance(eps, int | float) and np.isfinite(eps) and eps > 0):
        raise ValueError(f"eps: {eps!r} must be a positive finite number")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int | np.integer) or max_iter < 0:
        raise ValueError(f"max_iter: {max_iter!r} must be an integer >= 0")
    if time_limit is not None and not time_limit > 0:
        raise ValueError(f"time_limit: {time_limit!r} must be > 0 seconds")
    if kicks is not None and (isinstance(kicks, bool) or not isinstance(kicks, int | np.integer)
                              or kicks < 0):
        raise ValueError(f"kicks: {kicks!r} must be None or an integer >= 0")


def solve_bqp(
    Q,
    c,
    blocks,
    *,
    method: str = "swap",
    eps: float = 1e-2,
    max_iter: int = 1000,
    x0=None,
    step: str | None = None,
    convexify: bool = False,
    local_search: bool = True,
    time_limit: float | None = None,
    check: bool = True,
    kicks: int | None = None,
    seed: int = 0,
) -> BQPResult:
    """Minimise ``x'Qx + c.x`` over binary x with exactly one 1 in each block.

    Args:
        Q: ``(n, n)`` symmetric matrix, dense array or scipy sparse, any sign.
        c: ``(n,)`` linear term.
        blocks: ``(B,)`` block sizes (consecutive variables), each >= 1, summing to n.
        method: ``"swap"`` (Frank-Wolfe with SWAP/pairwise steps, default), ``"away"``
            (away steps), ``"fw"`` (classic), or ``"exact"`` (MILP, small instances).
        eps: stop when the Frank-Wolfe duality gap is at most ``eps`` (absolute).
        max_iter: cap on Frank-Wolfe iterations.
        x0: ``(n,)`` warm start, nonnegative with blocks summing to 1 (e.g. last
            frame's binary solution); default: the vertex that minimises the linear
            part ``c + diag(Q)`` in every block. The result is never worse than
            ``x0`` rounded (both roundings go through the local improvement).
        step: ``"global"`` (textbook: one step for all blocks) or ``"block"``
            (per-block steps); default ``"block"`` on the convexified relaxation,
            where it converges orders of magnitude faster, else ``"global"``, which
            reaches a stationary point of the nonconvex one in a few dozen
            iterations (see :mod:`crowdtrack.bqp.frank_wolfe`, ``docs/SOLVER.md``).
        convexify: run Frank-Wolfe on the convexified relaxation (same binary
            objective, convex relaxation). Off by default: on tracking instances of
            300-2,000 targets the nonconvex relaxation gave equal or lower objectives
            (convex 0.03-0.1% worse) and was 1.4-2x faster; at 100 targets and on
            small exact-checked instances convex was slightly better
            (``docs/SOLVER.md``, section C).
        local_search: after rounding, apply best single-block moves while they help.
        time_limit: seconds, for ``exact`` only.
        check: validate Q's finiteness and symmetry (O(nnz)); a caller that builds Q
            symmetric and finite by construction may pass False.
        kicks: rounds of iterated local search after the local search: random
            blocks (a tenth of them) and their coupled neighbours get random labels,
            the local search runs again, and each connected group of changes is kept
            only if it lowers f (:func:`crowdtrack.bqp.rounding.kick`). Default
            (None): 30 on problems of at most 64 blocks, where it reached the exact
            optimum on all 55 proven benchmark instances for ~1 ms a kick; 0 above,
            where a kick costs 20-200 ms and gained 0.03-0.05% (``docs/SOLVER.md``).
            Needs ``local_search``.
        seed: seed of the kicks' random generator (results are reproducible).

    Returns:
        A :class:`BQPResult`.

    Raises:
        ValueError: an argument is malformed; the message names it.
    """
    t0 = time.perf_counter()
    if step is None:
        step = "block" if convexify else "global"
    _check_options(method, eps, max_iter, step, time_limit, kicks)
    problem, x0 = validate(Q, c, blocks, x0, check=check)
    if method == "exact":
        choice, status, message = solve_exact(problem, time_limit)
        if status == 2:
            nan = np.full(problem.n, np.nan)
            return BQPResult(x=np.zeros(problem.n, np.int8), choice=choice, objective=np.nan,
                             relaxed_objective=np.nan, x_relaxed=nan, gap=np.nan, iterations=0,
                             status=2, message=message, method=method,
                             seconds=time.perf_counter() - t0)
        x = problem.vertex(choice)
        return BQPResult(
            x=x.astype(np.int8), choice=choice - problem.starts, objective=problem.objective(x),
            relaxed_objective=np.nan, x_relaxed=x, gap=0.0 if status == 0 else np.nan,
            iterations=0, status=status, message=message, method=method,
            seconds=time.perf_counter() - t0,
        )
    relaxed = _convexified(problem) if convexify else problem
    diag = _diagonal(problem.Q)
    if x0 is None:  # the vertex that is best for the linear part alone
        x0 = problem.vertex(problem.block_argmin(problem.c + diag))
    trace = frank_wolfe(relaxed, x0, method=method, eps=eps, max_iter=max_iter, step=step)
    candidates = [round_blocks(problem, trace.x)]
    start_choice = round_blocks(problem, x0)
    if not np.array_equal(start_choice, candidates[0]):
        candidates.append(start_choice)
    search = LocalSearch(problem, diag=diag) if local_search else None
    moves = 0
    best, best_f = None, np.inf
    for choice in candidates:
        made = 0
        if search is not None:
            choice, made = search.improve(choice)
        f = problem.objective(problem.vertex(choice))
        if f < best_f:
            best, best_f, moves = choice, f, made
    if kicks is None:
        kicks = AUTO_KICKS if problem.blocks <= AUTO_KICKS_BLOCKS else 0
    if search is not None and kicks:
        rng = np.random.default_rng(seed)
        seeds = max(1, problem.blocks // 10)
        for _ in range(kicks):
            best, made = kick(search, best, rng, seeds)
            moves += made
        best_f = problem.objective(problem.vertex(best))
    x = problem.vertex(best)
    if trace.converged:
        status, message = 0, f"converged: duality gap {trace.gap:.3g} <= eps {eps:g}"
    else:
        status, message = 1, (
            f"iteration limit: {trace.iterations} iterations, duality gap {trace.gap:.3g} "
            f"> eps {eps:g}"
        )
    return BQPResult(
        x=x.astype(np.int8), choice=best - problem.starts, objective=best_f,
        relaxed_objective=relaxed.objective(trace.x), x_relaxed=trace.x, gap=trace.gap,
        iterations=trace.iterations, status=status, message=message, method=method, moves=moves,
        seconds=time.perf_counter() - t0, gaps=trace.gaps,
    )
