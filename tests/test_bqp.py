"""crowdtrack.bqp.solve_bqp against brute force, warm starts, and its input errors."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.sparse as sp

from crowdtrack.bqp import solve_bqp
from crowdtrack.bqp.instances import random_instance, tracking_instance

FW_VARIANTS = [
    {"method": m, "convexify": cv, "step": st}
    for m in ("fw", "away", "swap")
    for cv, st in ((False, "global"), (True, "block"), (False, "block"), (True, "global"))
]


def brute_force(Q, c, blocks) -> tuple[float, np.ndarray]:
    Q = Q.toarray() if sp.issparse(Q) else np.asarray(Q)
    starts = np.concatenate([[0], np.cumsum(blocks)[:-1]])
    best, arg = np.inf, None
    for comb in itertools.product(*[range(b) for b in blocks]):
        x = np.zeros(int(np.sum(blocks)))
        x[starts + np.array(comb)] = 1.0
        f = x @ Q @ x + c @ x
        if f < best:
            best, arg = f, x
    return float(best), arg


def _small_random(rng, count):
    out = []
    while len(out) < count:
        blocks = rng.integers(1, 5, size=rng.integers(2, 6))
        if blocks.sum() <= 12:
            Q, c = random_instance(blocks, rng, density=rng.choice([0.3, 0.7]),
                                   scale=rng.choice([0.5, 2.0]))
            out.append((Q, c, blocks))
    return out


def _check_result(r, Q, c, blocks):
    x = r.x.astype(float)
    starts = np.concatenate([[0], np.cumsum(blocks)[:-1]])
    np.testing.assert_array_equal(np.add.reduceat(x, starts), np.ones(len(blocks)))
    np.testing.assert_array_equal(np.flatnonzero(x), starts + r.choice)
    Qd = Q.toarray() if sp.issparse(Q) else Q
    assert r.objective == pytest.approx(x @ Qd @ x + c @ x, abs=1e-9)


def test_exact_is_optimal_on_random_instances():
    rng = np.random.default_rng(0)
    for Q, c, blocks in _small_random(rng, 60):
        opt, _ = brute_force(Q, c, blocks)
        r = solve_bqp(Q, c, blocks, method="exact")
        assert r.status == 0 and r.success
        _check_result(r, Q, c, blocks)
        assert r.objective == pytest.approx(opt, abs=1e-9)


@pytest.mark.parametrize("kw", FW_VARIANTS, ids=lambda k: f"{k['method']}-{k['step']}-"
                         f"{'cvx' if k['convexify'] else 'ncvx'}")
def test_frank_wolfe_variants_against_brute_force(kw):
    """Positive and negative couplings, <= 12 variables: with the default kicks every
    variant reaches the optimum on every instance; without them the objective is
    still honest (never below the optimum) and the optimum is found on nearly all."""
    rng = np.random.default_rng(1)
    instances = _small_random(rng, 24)  # x 12 variants: one of the suite's largest costs
    instances += [tracking_instance(3, rng, candidates=4, spacing=0.8)[:3] for _ in range(12)]
    plain = 0
    for Q, c, blocks in instances:
        opt, _ = brute_force(Q, c, blocks)
        r = solve_bqp(Q, c, blocks, **kw, eps=1e-6)
        _check_result(r, Q, c, blocks)
        assert r.objective == pytest.approx(opt, abs=1e-9)
        r0 = solve_bqp(Q, c, blocks, **kw, eps=1e-6, kicks=0)
        assert r0.objective >= opt - 1e-9
        plain += r0.objective <= opt + 1e-9
    assert plain >= 0.9 * len(instances)


def test_kicks_escape_a_local_optimum_and_are_reproducible():
    """The benchmark's worst instance without kicks (random-13-positive, 14.6% above the
    optimum after rounding and local search): kicks reach the exact optimum."""
    rng = np.random.default_rng([0, 1, 13])
    blocks = rng.integers(2, 6, size=int(rng.integers(6, 9)))
    Q, c = random_instance(blocks, rng)
    Q = np.abs(Q)
    opt, _ = brute_force(Q, c, blocks)
    stuck = solve_bqp(Q, c, blocks, kicks=0)
    assert stuck.objective > opt + 0.1 * abs(opt)
    kicked = solve_bqp(Q, c, blocks)
    assert kicked.objective == pytest.approx(opt, abs=1e-9)
    again = solve_bqp(Q, c, blocks)
    np.testing.assert_array_equal(kicked.x, again.x)
    for seed in range(5):  # whatever the seed: never worse than without kicks
        assert solve_bqp(Q, c, blocks, seed=seed, kicks=5).objective <= stuck.objective + 1e-12


def test_kicks_never_worsen_a_large_instance():
    rng = np.random.default_rng(6)
    Q, c, blocks, _ = tracking_instance(120, rng, candidates=9, spacing=0.9)
    base = solve_bqp(Q, c, blocks)
    assert base.moves >= 0
    kicked = solve_bqp(Q, c, blocks, kicks=5)
    assert kicked.objective <= base.objective + 1e-9
    _check_result(kicked, Q, c, blocks)


def test_exact_on_a_tracking_instance_matches_brute_force_and_fw_is_close():
    rng = np.random.default_rng(2)
    Q, c, blocks, _ = tracking_instance(4, rng, candidates=9, spacing=0.8)
    opt, _ = brute_force(Q, c, blocks)
    assert solve_bqp(Q, c, blocks, method="exact").objective == pytest.approx(opt)
    for method in ("fw", "away", "swap"):
        assert solve_bqp(Q, c, blocks, method=method).objective <= opt + 0.01 * abs(opt)


def test_dense_and_sparse_agree():
    rng = np.random.default_rng(3)
    Q, c, blocks, _ = tracking_instance(20, rng, candidates=9)
    a = solve_bqp(Q, c, blocks)
    b = solve_bqp(Q.toarray(), c, blocks)
    assert a.objective == pytest.approx(b.objective)
    np.testing.assert_array_equal(a.x, b.x)


@pytest.mark.parametrize("method", ["fw", "away", "swap"])
def test_warm_starts_never_worsen_the_objective(method):
    rng = np.random.default_rng(4)
    for trial in range(25):
        if trial % 2:
            Q, c, blocks, _ = tracking_instance(6, rng, candidates=9)
        else:
            blocks = rng.integers(1, 6, size=6)
            Q, c = random_instance(blocks, rng)
        starts = np.concatenate([[0], np.cumsum(blocks)[:-1]])
        x0 = np.zeros(int(np.sum(blocks)))
        x0[starts + rng.integers(0, blocks)] = 1.0
        Qd = Q.toarray() if sp.issparse(Q) else Q
        f0 = x0 @ Qd @ x0 + c @ x0
        for convexify in (False, True):
            r = solve_bqp(Q, c, blocks, method=method, x0=x0, convexify=convexify,
                          max_iter=int(rng.integers(0, 5)))
            assert r.objective <= f0 + 1e-9
        best = solve_bqp(Q, c, blocks, method="exact")
        again = solve_bqp(Q, c, blocks, method=method, x0=best.x.astype(float))
        assert again.objective <= best.objective + 1e-9


def test_gap_and_status():
    rng = np.random.default_rng(5)
    Q, c, blocks, _ = tracking_instance(30, rng, candidates=9)
    r = solve_bqp(Q, c, blocks, method="swap", convexify=True, eps=1e-4, max_iter=5000)
    assert r.status == 0 and r.gap <= 1e-4 and "converged" in r.message
    assert r.relaxed_objective <= r.objective + 1e-9  # a relaxation's value is a lower bound
    capped = solve_bqp(Q, c, blocks, method="fw", convexify=True, eps=1e-9, max_iter=3)
    assert capped.status == 1 and capped.iterations == 3 and not capped.success
    assert "iteration limit" in capped.message


@pytest.mark.parametrize(
    ("args", "kwargs", "needle"),
    [
        ((np.eye(3), np.zeros(3), [2, 2]), {}, "c: shape"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"method": "cplex"}, "method:"),
        ((np.eye(2), np.zeros(4), [2, 2]), {}, "Q: shape"),
        ((np.eye(4), [0, np.nan, 0, 0], [2, 2]), {}, "c: entry 1"),
        ((np.full((4, 4), np.inf), np.zeros(4), [2, 2]), {}, "Q: contains NaN or inf"),
        ((np.triu(np.ones((4, 4))), np.zeros(4), [2, 2]), {}, "Q: not symmetric"),
        ((np.eye(4), np.zeros(4), []), {}, "blocks: must be a non-empty"),
        ((np.eye(4), np.zeros(4), [4, 0]), {}, "blocks: block 1 has size 0"),
        ((np.eye(4), np.zeros(4), [2.5, 1.5]), {}, "blocks: block sizes must be integers"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"eps": 0}, "eps:"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"max_iter": -1}, "max_iter:"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"x0": [1, 0, 0, 0]}, "x0: block 1 sums to 0"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"x0": [1, 0, 0]}, "x0: shape"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"x0": [2, -1, 0, 1]}, "x0: entries"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"step": "big"}, "step:"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"method": "exact", "time_limit": 0}, "time_limit"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"kicks": -1}, "kicks:"),
        ((np.eye(4), np.zeros(4), [2, 2]), {"kicks": 2.5}, "kicks:"),
    ],
)
def test_input_errors_name_the_argument(args, kwargs, needle):
    with pytest.raises(ValueError, match=None) as err:
        solve_bqp(*args, **kwargs)
    assert needle in str(err.value)
