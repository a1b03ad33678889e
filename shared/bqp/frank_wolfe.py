"""Frank-Wolfe, away-step and pairwise (SWAP) Frank-Wolfe on a product of simplices.

The relaxation of the BQP is ``min x'Qx + c.x`` over ``x >= 0`` with every block
summing to one. Each iteration computes the gradient ``g = 2Qx + c`` and, per
block, the Frank-Wolfe vertex ``s`` (``argmin g`` over the block) and, for the
away and SWAP variants, the away vertex ``v`` (``argmax g`` over the block's
support). The vertices of a simplex are its unit vectors, so a block's support
*is* its active set and the barycentric weights are ``x`` itself.

Directions, per block ``b`` (``e_i`` the unit vector of variable ``i``):

- FW: ``e_s - x_b``, step at most 1;
- away: ``x_b - e_v``, step at most ``x_v / (1 - x_v)``;
- SWAP (pairwise): ``e_s - e_v``, step at most ``x_v`` (moves the mass of the
  worst active candidate onto the best one).

Two step rules:

``"block"`` (default) gives every block its own step from the separable
majoriser ``D'QD <= sum_i D_i^2 r_i`` with ``r_i = sum_j |Q_ij|``, so blocks that
are far from their optimum move far even when others are nearly done, and each
method picks per block the direction with the larger predicted decrease (the
SWAP rule of Dehghan & Shah, Alg. 2, applied block by block). The combined
direction then gets one exact line search ``t* = -g.D / (2 D'QD)`` over
``[0, t_max]`` (``t_max`` when ``D'QD <= 0``), so every iteration decreases f.

``"global"`` is the textbook algorithm on the product polytope: one direction
for all blocks (for away/SWAP the better of the FW and the away/SWAP direction
by exact line search) and one step size, at most the smallest per-block bound.

The stopping test is the Frank-Wolfe duality gap ``g.(x - s) <= eps`` (absolute;
for nonconvex Q a stationarity measure). Per iteration the work is one or two
sparse matrix-vector products and per-block reductions; there is no Python loop
over blocks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from crowdtrack.bqp._problem import Problem
from crowdtrack.numeric import clamp

__all__ = ["METHODS", "STEP_RULES", "FWTrace", "frank_wolfe"]

METHODS = ("fw", "away", "swap")
STEP_RULES = ("block", "global")
_TINY = 1e-12
_AT_VERTEX = 1e-9  # a block whose away vertex holds more than 1 - this is at that vertex
_REFRESH = 50  # iterations between exact recomputations of Qx


@dataclass
class FWTrace:
    """Outcome of a Frank-Wolfe run.

    Attributes:
        x: ``(n,)`` float64 relaxed solution.
        gap: Frank-Wolfe duality gap at ``x``.
        iterations: iterations done.
        converged: whether ``gap <= eps``.
        gaps: ``(iterations + 1,)`` gap before each iteration (for benchmarks).
        times: ``(iterations + 1,)`` seconds since the start at each gap.
    """

    x: np.ndarray
    gap: float
    iterations: int
    converged: bool
    gaps: np.ndarray
    times: np.ndarray


def _row_abs_sums(problem: Problem) -> np.ndarray:
    Q = problem.Q
    a = abs(Q) if sp.issparse(Q) else np.abs(Q)
    return np.asarray(a.sum(axis=1), dtype=np.float64).ravel()


def _line_search(gD: float, DQD: float, t_max: float) -> float:
    """argmin over [0, t_max] of ``t gD + t^2 DQD`` (gD < 0)."""
    if DQD <= 0.0:
        return t_max
    return float(min(t_max, -gD / (2.0 * DQD)))


def frank_wolfe(
    problem: Problem,
    x: np.ndarray,
    *,
    method: str = "swap",
    eps: float = 1e-2,
    max_iter: int = 1000,
    step: str = "block",
) -> FWTrace:
    """Minimise the relaxation from the feasible ``x`` (``(n,)``, blocks summing to 1)."""
    t0 = time.perf_counter()
    x = x.astype(np.float64, copy=True)
    Qx = problem.matvec(x)
    r = _row_abs_sums(problem) if step == "block" else None
    gaps, times = [], []
    k = 0
    gap = np.inf
    while True:
        g = 2.0 * Qx + problem.c
        s = problem.block_argmin(g)
        gx = problem.block_sum(g * x)  # (B,)
        gap_b = np.maximum(gx - g[s], 0.0)
        gap = float(gap_b.sum())
        gaps.append(gap)
        times.append(time.perf_counter() - t0)
        if gap <= eps or k >= max_iter:
            break
        if step == "block":
            D, t_max = _block_direction(problem, x, g, s, gx, gap_b, r, method)
            QD = problem.matvec(D)
        else:
            D, QD, t_max = _global_direction(problem, x, Qx, g, s, gx, gap, method)
        gD = float(g @ D)
        if gD >= 0.0:  # no descent left in floating point
            break
        t = _line_search(gD, float(D @ QD), t_max)
        x += t * D
        np.maximum(x, 0.0, out=x)
        x[x < _TINY] = 0.0
        Qx += t * QD
        k += 1
        if k % _REFRESH == 0:  # keep rounding drift off the simplices and out of Qx
            x /= problem.block_sum(x)[problem.block_of]
            Qx = problem.matvec(x)
    return FWTrace(x=x, gap=gap, iterations=k, converged=gap <= eps, gaps=np.asarray(gaps),
                   times=np.asarray(times))


def _away_vertex(problem: Problem, x: np.ndarray, g: np.ndarray) -> np.ndarray:
    return problem.block_argmax(np.where(x > _TINY, g, -np.inf))


def _block_direction(problem, x, g, s, gx, gap_fw, r, method):
    """Per-block directions and steps under the separable majoriser: ``(D, t_max)``."""
    sq = problem.block_sum(x * x * r)  # sum_i x_i^2 r_i per block
    xs = x[s]
    # FW: d = e_s - x_b;  sum d_i^2 r_i = sq - xs^2 r_s + (1 - xs)^2 r_s
    kappa_fw = sq + r[s] * ((1.0 - xs) ** 2 - xs**2)
    lam_fw, dec_fw = _steps(gap_fw, kappa_fw, np.ones_like(xs))
    D = np.zeros(problem.n)
    if method == "fw":
        _add_fw(D, problem, x, s, lam_fw)
        return D, _stretch(lam_fw, np.ones_like(lam_fw))
    v = _away_vertex(problem, x, g)
    xv = x[v]
    if method == "away":
        gain = np.maximum(g[v] - gx, 0.0)
        kappa = sq + r[v] * ((1.0 - xv) ** 2 - xv**2)
        lam_max = np.where(1.0 - xv > _AT_VERTEX, xv / np.maximum(1.0 - xv, _AT_VERTEX), 0.0)
        lam, dec = _steps(gain, kappa, lam_max)
        use = dec > dec_fw
        _add_fw(D, problem, x, s, np.where(use, 0.0, lam_fw))
        la = np.where(use, lam, 0.0)
        D += la[problem.block_of] * x
        D[v] -= la
        return D, _stretch(np.where(use, lam, lam_fw), np.where(use, lam_max, 1.0))
    gain = np.maximum(g[v] - g[s], 0.0)
    kappa = np.where(v == s, 0.0, r[s] + r[v])
    lam, dec = _steps(gain, kappa, xv)
    use = dec > dec_fw
    _add_fw(D, problem, x, s, np.where(use, 0.0, lam_fw))
    lp = np.where(use, lam, 0.0)
    D[s] += lp
    D[v] -= lp
    return D, _stretch(np.where(use, lam, lam_fw), np.where(use, xv, 1.0))


def _stretch(lam, lam_max) -> float:
    """Largest t with ``t * lam <= lam_max`` in every block (the line search's bound)."""
    moving = lam > 0
    if not moving.any():
        return 1.0
    return float(max(1.0, np.min(lam_max[moving] / lam[moving])))


def _steps(gain, kappa, lam_max):
    """Per-block step ``argmin_l -l gain + l^2 kappa`` on ``[0, lam_max]`` and its decrease."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(kappa > 0, gain / (2.0 * kappa), lam_max)
    lam = clamp(lam, 0.0, lam_max)
    return lam, lam * gain - lam * lam * kappa


def _add_fw(D, problem, x, s, lam):
    D -= lam[problem.block_of] * x
    D[s] += lam  # one index per block: no repeats


def _global_direction(problem, x, Qx, g, s, gx, gap, method):
    """Textbook direction on the product polytope: ``(D, QD, t_max)``.

    Vertices are 0/1 vectors with one 1 per block, so ``Q @ vertex`` is a sum of B
    rows of Q (:meth:`Problem.rows_sum`) and, with ``Qx`` kept up to date, no
    iteration needs a full matrix-vector product.
    """
    Qs = problem.rows_sum(s)
    d_fw = -x.copy()
    d_fw[s] += 1.0
    fw = (d_fw, Qs - Qx, 1.0)
    if method == "fw":
        return fw
    v = _away_vertex(problem, x, g)
    xv = x[v]
    if method == "away":
        if float(np.sum(g[v] - gx)) <= gap:
            return fw
        lam_b = np.where(1.0 - xv > _AT_VERTEX, xv / np.maximum(1.0 - xv, _AT_VERTEX), np.inf)
        t_max = float(lam_b.min())
        if not np.isfinite(t_max) or t_max <= 0.0:
            return fw
        d = x.copy()
        d[v] -= 1.0
        return d, Qx - problem.rows_sum(v), t_max
    # SWAP: the better of the FW step and the pairwise step, each with its exact line search
    moving = v != s
    if not moving.any():
        return fw
    d_p = np.zeros(problem.n)
    d_p[s] += 1.0
    d_p[v] -= 1.0
    sw = (d_p, Qs - problem.rows_sum(v), float(xv[moving].min()))
    return max((fw, sw), key=lambda c: _decrease(g, *c))


def _decrease(g, d, Qd, t_max) -> float:
    """Decrease of f along ``d`` after the exact line search on ``[0, t_max]``."""
    gD = float(g @ d)
    if gD >= 0:
        return 0.0
    dQd = float(d @ Qd)
    t = _line_search(gD, dQd, t_max)
    return -(t * gD + t * t * dQd)
