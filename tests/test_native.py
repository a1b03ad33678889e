"""The compiled kernels (shared/_native.c) give what the numpy code they replaced gives,
and the tracker's threads change nothing in its answers."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import scipy.sparse as sp
from drawn import people_frame

from crowdtrack.io.ahead import read_ahead
from crowdtrack.io.tables import Seeds
from crowdtrack.native import block_graph, cut_windowed, pair_moves
from crowdtrack.tracking.candidates import candidates, linear_cost_map, select_candidates
from crowdtrack.tracking.config import ComputeConfig, TrackerConfig
from crowdtrack.tracking.pairwise import candidate_pairs, group_pairs, pair_matrix, proximity_pairs
from crowdtrack.tracking.patches import extract_patches
from crowdtrack.tracking.tracker import Tracker


def _crowd(rng, n=400, r=11, extent=600.0):
    origin = np.rint(rng.uniform(0, extent, (n, 2)))
    sizes = rng.integers(1, 16, n)
    offsets = [rng.integers(-r, r + 1, (k, 2)) for k in sizes]
    pos = np.concatenate([o + origin[t] for t, o in enumerate(offsets)]).astype(float)
    return origin, sizes, pos


def test_pair_matrix_in_one_pass_equals_the_triples():
    rng = np.random.default_rng(3)
    origin, sizes, pos = _crowd(rng)
    n, r, sigma, cutoff = len(sizes), 11, 8.0, 2.5
    anchor = origin + rng.normal(0, 2, origin.shape)
    edges = np.array([[i, i + 1] for i in range(0, n - 1, 3)] + [[5, 300]])
    length = rng.uniform(5, 40, len(edges))
    block_of = np.repeat(np.arange(n), sizes)
    ref = pair_matrix(pos.shape[0], [
        proximity_pairs(pos, block_of, sigma, cutoff, 1.0, anchor=anchor, keep_close=3.0),
        group_pairs(pos, sizes, edges, length, 8.0, 0.5)])
    got = candidate_pairs(pos, sizes, origin, 2 * r + cutoff * sigma,
                          proximity=(sigma, cutoff, 1.0, anchor, 3.0),
                          group=(edges, length, 8.0, 0.5))
    assert got.has_sorted_indices and abs(got - got.T).max() == 0
    np.testing.assert_array_equal(got.indptr, ref.indptr)
    np.testing.assert_array_equal(got.indices, ref.indices)
    np.testing.assert_allclose(got.data, ref.data, rtol=0, atol=1e-15)
    only_prox = candidate_pairs(pos, sizes, origin, 2 * r + cutoff * sigma,
                                proximity=(sigma, cutoff, 1.0, anchor, 3.0), group=None)
    ref_prox = pair_matrix(pos.shape[0], [
        proximity_pairs(pos, block_of, sigma, cutoff, 1.0, anchor=anchor, keep_close=3.0)])
    assert abs(only_prox - ref_prox).max() < 1e-15


def test_pair_matrix_refuses_inconsistent_targets():
    rng = np.random.default_rng(4)
    origin, sizes, pos = _crowd(rng, n=20)
    with pytest.raises(ValueError, match="disagree"):
        candidate_pairs(pos, sizes, origin[:-1], 40.0, proximity=(8.0, 2.5, 1.0, None, 0.0),
                        group=None)
    with pytest.raises(ValueError, match="edges outside"):
        candidate_pairs(pos, sizes, origin, 40.0, proximity=None,
                        group=(np.array([[0, 20]]), np.array([10.0]), 8.0, 0.5))


@pytest.mark.parametrize("w", [24, 32])
def test_candidate_speedup_in_one_pass_equals_the_cost_map(w):
    import cv2

    rng = np.random.default_rng(w)
    n = 300
    resp = np.stack([cv2.GaussianBlur(m, (5, 5), 1.5)
                     for m in rng.random((n, w, w)).astype(np.float32)])
    origin = rng.integers(0, 1000, (n, 2))
    pred = origin + rng.normal(0, 1, (n, 2))
    nb = origin + rng.normal(0, 1, (n, 2))
    radius = rng.uniform(4, 20, n)
    terms = {"motion": (0.3 * (rng.random(n) > 0.2), np.full(n, 8.0)),
             "neighbourhood": (0.2 * np.ones(n), np.full(n, 8.0))}
    ref = select_candidates(linear_cost_map(resp, origin, pred, nb, **terms), resp, origin,
                            radius, stride=2, speedup=True, extrema=3, samples_step=2)
    got = candidates(resp, origin, pred, nb, radius, stride=2, speedup=True, extrema=3,
                     samples_step=2, **terms)
    for name in ("offset", "pos", "cost", "score", "sizes"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)


def test_windowed_cut_is_the_gathered_patch_less_its_mean_times_the_window():
    rng = np.random.default_rng(5)
    image = rng.random((90, 120, 3), dtype=np.float32)
    centres = rng.uniform(-10, 130, (50, 2))  # some windows leave the image
    w = 24
    hann = np.outer(np.hanning(w), np.hanning(w)).astype(np.float32)
    cx = np.floor(centres[:, 0] + 0.5).astype(np.int64)
    cy = np.floor(centres[:, 1] + 0.5).astype(np.int64)
    got, norms = cut_windowed(image, cx, cy, hann)
    p = extract_patches(image, centres, w).transpose(0, 3, 1, 2).astype(np.float64)
    ref = (p - p.mean(axis=(2, 3), keepdims=True)) * hann  # in float64: the exact answer
    np.testing.assert_allclose(got, ref, atol=2e-7)
    np.testing.assert_allclose(norms, (ref**2).sum(axis=(1, 2, 3)), rtol=1e-5)


def _random_bqp(rng, blocks=40):
    sizes = rng.integers(1, 6, blocks)
    n = int(sizes.sum())
    dense = rng.normal(0, 1, (n, n)) * (rng.random((n, n)) < 0.15)
    dense = np.triu(dense, 1)
    block_of = np.repeat(np.arange(blocks), sizes)
    dense[block_of[:, None] == block_of[None, :]] = 0.0
    dense = dense + dense.T
    return sp.csr_matrix(dense), dense, sizes, block_of


def test_block_graph_lists_the_coupled_blocks():
    rng = np.random.default_rng(6)
    Q, dense, sizes, block_of = _random_bqp(rng)
    starts = np.cumsum(sizes) - sizes
    ptr, idx, within = block_graph(Q.indptr, Q.indices, Q.data, block_of, starts, sizes)
    assert within == 0
    for b in range(len(sizes)):
        rows = dense[block_of == b]
        want = sorted(set(block_of[np.flatnonzero(np.abs(rows).sum(axis=0))]) - {b})
        assert idx[ptr[b]:ptr[b + 1]].tolist() == want


def test_pair_moves_find_the_best_joint_move_of_each_edge():
    rng = np.random.default_rng(7)
    Q, dense, sizes, block_of = _random_bqp(rng)
    starts = np.cumsum(sizes) - sizes
    choice = starts + (rng.random(len(sizes)) * sizes).astype(np.int64)
    a = rng.normal(0, 1, dense.shape[0])
    k = 3
    top = starts[:, None] + np.minimum(np.arange(k)[None, :], sizes[:, None] - 1)  # (B, k)
    edges = np.array([[0, 1], [2, 5], [7, 30]])
    best_a, best_b, gain = pair_moves(Q, a, choice, top, edges)
    for e, (ea, eb) in enumerate(edges):
        ka, kb = choice[ea], choice[eb]
        deltas = [((a[ja] - a[ka]) + (a[jb] - a[kb]))
                  + 2 * (dense[ja, jb] - dense[ja, kb] - dense[ka, jb] + dense[ka, kb])
                  for ja in top[ea] for jb in top[eb]]
        i = int(np.argmin(deltas))
        assert (best_a[e], best_b[e]) == (top[ea][i // k], top[eb][i % k])
        assert gain[e] == pytest.approx(-deltas[i], abs=1e-12)


def test_read_ahead_keeps_order_raises_in_place_and_stops_when_closed():
    assert [f for f, _ in read_ahead(iter(range(10)), None)] == list(range(10))
    assert [p for _, p in read_ahead(iter(range(5)), lambda v: v * v)] == [0, 1, 4, 9, 16]

    def broken():
        yield 1
        raise RuntimeError("decoder died")

    it = read_ahead(broken())
    assert next(it) == (1, None)
    with pytest.raises(RuntimeError, match="decoder died"):
        next(it)
    taken = []

    def endless():
        i = 0
        while True:
            taken.append(i)
            yield i
            i += 1

    gen = read_ahead(endless(), depth=2)
    assert next(gen)[0] == 0
    gen.close()
    assert not any(t.name == "read-ahead" and t.is_alive() for t in threading.enumerate())
    assert len(taken) <= 5  # stopped a few frames ahead, not running on


def test_threads_change_nothing_in_the_tracks():
    """compute.threads = 1 (one thread, stage after stage) and the default (every core,
    read-ahead, detector beside) give the same tracks bit for bit."""
    rng = np.random.default_rng(8)
    n, frames, size = 40, 12, 12.0
    start = rng.uniform(30, 290, (n, 2))
    vel = rng.normal(0, 1.0, (n, 2))
    truth = [start + f * vel for f in range(frames)]
    imgs = [people_frame(p, (200, 320), size=size, seed=f) for f, p in enumerate(truth)]
    seeds = Seeds(ids=np.arange(n), xy=start, wh=np.full((n, 2), size))
    out = {}
    for threads in (1, 0):
        cfg = TrackerConfig().model_copy(update={"compute": ComputeConfig(threads=threads)})
        tracker = Tracker(seeds, imgs[0], cfg)
        out[threads] = [tracker.step(img) for img in imgs[1:]]
    for a, b in zip(out[1], out[0], strict=True):
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.xy, b.xy)
        np.testing.assert_array_equal(a.score, b.score)


def test_csr_matvec_gives_scipy_s_product_bit_for_bit_and_refuses_a_column_beyond_x():
    from crowdtrack.bqp._problem import dot
    from crowdtrack.native import csr_matvec

    rng = np.random.default_rng(3)
    for trial in range(60):
        n, m = (int(v) for v in rng.integers(1, 300, 2))
        A = sp.random(n, m, density=float(rng.random()) * 0.2, random_state=trial,
                      format="csr")
        A.data = rng.standard_normal(A.nnz) * rng.choice([1e-3, 1.0, 1e3], A.nnz)
        x = rng.standard_normal(m) * 100.0
        want = np.asarray(A @ x).ravel()
        assert np.array_equal(csr_matvec(A.indptr, A.indices, A.data, x), want)
        assert np.array_equal(dot(A, x), want)
    dense = rng.standard_normal((5, 4))
    assert np.array_equal(dot(dense, np.ones(4)), dense @ np.ones(4))  # not CSR: numpy's
    A = sp.csr_matrix((np.ones(2), np.array([0, 7]), np.array([0, 1, 2])), shape=(2, 8))
    with pytest.raises(ValueError, match="column index is beyond x's 5"):
        csr_matvec(A.indptr, A.indices, A.data, np.ones(5))
    with pytest.raises(ValueError, match="disagree"):  # rows beyond the stored entries
        csr_matvec(np.array([0, 1, 3]), A.indices, A.data, np.ones(8))
    with pytest.raises(ValueError, match="disagree"):  # rows that go backwards
        csr_matvec(np.array([0, 2, 1]), A.indices, A.data, np.ones(8))


def test_the_appearance_models_ffts_are_scipy_fft_s_bit_for_bit():
    import scipy.fft as sfft

    from crowdtrack.tracking import appearance

    assert appearance._FAST_FFT  # the direct calls are in use on this scipy
    rng = np.random.default_rng(4)
    for shape in ((7, 3, 24, 24), (1, 1, 32, 32), (5, 2, 17, 17), (0, 3, 24, 24)):
        x = rng.standard_normal(shape).astype(np.float32)
        f = appearance._rfft2(x)
        want = sfft.rfft2(x, axes=(-2, -1), workers=1)
        assert f.dtype == want.dtype and np.array_equal(f, want)
        w = shape[-1]
        assert np.array_equal(appearance._irfft2(want, w),
                              sfft.irfft2(want, s=(w, w), axes=(-2, -1), workers=1))
    strided = rng.standard_normal((6, 3, 24, 24))[::2]  # float64, not contiguous
    assert np.array_equal(appearance._rfft2(strided),
                          sfft.rfft2(strided, axes=(-2, -1), workers=1))


def test_block_graph_edges_and_sparse_rows_built_directly_equal_scipy_s_routes():
    from crowdtrack.bqp.rounding import _BlockGraph, _upper_edges
    from crowdtrack.tracking.groups import neighbour_motion, neighbour_weights

    rng = np.random.default_rng(5)
    for trial in range(40):
        b = int(rng.integers(1, 60))
        A = sp.random(b, b, density=float(rng.random()) * 0.3, random_state=trial, format="csr")
        A = (A + A.T).tocsr()
        A.sort_indices()
        graph = _BlockGraph(A.indptr, A.indices, b)
        upper = sp.triu(graph.csr(), k=1).tocoo()
        assert np.array_equal(_upper_edges(graph), np.stack([upper.row, upper.col], axis=1))
        n = int(rng.integers(2, 200))
        a, c = rng.integers(0, n, (2, 4 * n))
        pairs = np.unique(np.stack([a[a < c], c[a < c]], axis=1), axis=0)
        if not len(pairs):
            continue
        dist = rng.random(len(pairs)) * 30.0
        coherent = rng.random(len(pairs)) < 0.7
        W = neighbour_weights(n, pairs, dist, coherent, 5, 10.0)
        # the COO route of scipy: each row's columns sorted, no duplicates
        coo = sp.csr_matrix((W.data, (np.repeat(np.arange(n), np.diff(W.indptr)), W.indices)),
                            shape=(n, n))
        for name in ("indptr", "indices", "data"):
            assert np.array_equal(getattr(W, name), getattr(coo, name))
        # the compiled neighbourhood motion: pos + W @ vel where a row has neighbours
        pos, vel = rng.random((n, 2)) * 100.0, rng.standard_normal((n, 2))
        has = np.diff(W.indptr) > 0
        assert np.array_equal(neighbour_motion(pos, vel, pairs, dist, coherent, 5, 10.0),
                              pos + np.where(has[:, None], W @ vel, vel))


def test_neighbour_motion_refuses_unsorted_entries_and_neighbours_beyond_the_targets():
    from crowdtrack.native import neighbour_motion

    pos, vel = np.zeros((3, 2)), np.ones((3, 2))
    w = np.ones(2)
    with pytest.raises(ValueError, match="not sorted by row"):
        neighbour_motion(np.array([2, 0]), np.array([0, 2]), w, 5, pos, vel)
    with pytest.raises(ValueError, match="beyond the 3 targets"):
        neighbour_motion(np.array([0, 1]), np.array([1, 7]), w, 5, pos, vel)
    with pytest.raises(ValueError, match="disagree"):
        neighbour_motion(np.array([0]), np.array([1, 2]), w, 5, pos, vel)
    # two neighbours of target 0 with equal weights: it moves by their mean velocity
    vel = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 2.0]])
    out = neighbour_motion(np.array([0, 0]), np.array([2, 1]), w, 5, pos, vel)
    assert np.array_equal(out, [[2.0, 1.0], [1.0, 0.0], [3.0, 2.0]])


def test_compiled_local_search_makes_the_numpy_rounds_moves_bit_for_bit():
    from crowdtrack.bqp import rounding
    from crowdtrack.bqp._problem import validate

    rng = np.random.default_rng(11)
    for trial in range(120):
        b = int(rng.integers(1, 80))
        sizes = rng.integers(1, 9, b)
        n = int(sizes.sum())
        A = sp.random(n, n, density=float(rng.random()) * 0.1, random_state=trial, format="csr")
        A.data = rng.standard_normal(A.data.size)
        Q = (A + A.T).tocsr()
        if trial % 2:  # no pair inside a block, as the tracker's problems
            block = np.repeat(np.arange(b), sizes)
            coo = Q.tocoo()
            apart = block[coo.row] != block[coo.col]
            Q = sp.csr_matrix((coo.data[apart], (coo.row[apart], coo.col[apart])), shape=(n, n))
        problem, _ = validate(Q, rng.standard_normal(n), sizes)
        search = rounding.LocalSearch(problem, pair_labels=int(rng.integers(0, 6)))
        start = problem.starts + (rng.random(b) * sizes).astype(np.int64)
        before = start.copy()
        compiled, moves = rounding._improve(search, start, 50)
        assert np.array_equal(start, before)  # the caller's choice is left as it was
        reference, moves_ref = rounding._improve_rounds(search, start, 50)
        assert np.array_equal(compiled, reference) and moves == moves_ref


def test_the_kernels_refuse_arrays_that_would_corrupt_memory_naming_the_argument():
    """The extension checks what it hands to C: a strict input of another dtype, an output
    that cannot be written, lengths that disagree, rows or labels out of range, CSR
    indices that do not fit int32 — each a clear error, never a write out of bounds."""
    from crowdtrack.native import blend_model, csr_matvec, gauss_arg, local_search

    rng = np.random.default_rng(5)
    image = rng.random((40, 50, 3)).astype(np.float32)
    hann = np.ones((8, 8), np.float32)
    centres = np.array([10, 20])
    out, norms = cut_windowed(image, centres, centres, hann)  # ints of any kind converted
    assert out.shape == (2, 3, 8, 8) and norms.dtype == np.float32
    with pytest.raises(TypeError, match="cut_windowed: image: expected a C-contiguous "
                                        "float32 array, got float64"):
        cut_windowed(image.astype(np.float64), centres, centres, hann)
    with pytest.raises(TypeError, match="hann: .* strided"):
        cut_windowed(image, centres, centres, np.ones((8, 16), np.float32)[:, ::2])
    with pytest.raises(ValueError, match="disagree"):  # one centre short
        cut_windowed(image, centres, centres[:1], hann)
    xz = np.zeros((2, 9), np.float32)
    xz.flags.writeable = False
    with pytest.raises(TypeError, match="gauss_arg: xz: .*writable.* read-only"):
        gauss_arg(xz, np.ones(2), np.ones(2), 0.5)
    n, nc, w, h = 3, 2, 4, 3
    xfc = np.zeros((n, nc, w, h), np.complex64)
    alphaf, xx = np.zeros((n, w, h), np.float32), np.zeros(n, np.float32)
    new_xf, new_alpha = np.ones((1, nc, w, h), np.complex64), np.ones((1, w, h), np.float32)
    blend_model(xfc, alphaf, xx, [2], new_xf, new_alpha, [0.5], np.ones(h, np.float32))
    assert np.all(xfc[2] == 0.5) and np.all(xfc[:2] == 0)
    assert xx[2] > 0 and xx[0] == 0
    with pytest.raises(IndexError, match="row out of range"):
        blend_model(xfc, alphaf, xx, [3], new_xf, new_alpha, [0.5], np.ones(h, np.float32))
    with pytest.raises(ValueError, match="disagree in length"):
        blend_model(xfc, alphaf, xx, [0, 1], new_xf, new_alpha, [0.5], np.ones(h, np.float32))
    A = sp.random(6, 6, density=0.5, random_state=1, format="csr")
    wide = A.indices.astype(np.int64)
    assert np.array_equal(csr_matvec(A.indptr.astype(np.int64), wide, A.data, np.ones(6)),
                          np.asarray(A @ np.ones(6)).ravel())
    wide[0] = 2**31  # cast to int32 it would wrap to a valid-looking column
    with pytest.raises(ValueError, match="indices: values beyond int32"):
        csr_matvec(A.indptr, wide, A.data, np.ones(6))
    with pytest.raises(ValueError, match="local_search: Q, c, blocks and choice disagree"):
        local_search(A.indptr, A.indices, A.data, None, np.zeros(6), np.zeros(6),
                     np.array([0, 3]), np.array([3, 3]), np.array([0, 0, 0]),
                     np.zeros(0, np.int64), np.zeros((0, 2)), 2, 3, np.array([0, 6]))


def test_pair_rows_gives_scipy_s_own_index_dtype():
    """The pair matrix's index arrays come back as int32, which scipy's csr_matrix keeps
    as they are (int64 ones it checks and casts, in twice the calls)."""
    rng = np.random.default_rng(2)
    origin, sizes, pos = _crowd(rng, n=60)
    Q = candidate_pairs(pos, sizes, origin, 60.0, proximity=(8.0, 3.0, 1.0, None, 0.0),
                        group=None)
    assert Q.indices.dtype == np.int32 and Q.indptr.dtype == np.int32 and Q.nnz > 0


def test_csr_diagonal_is_scipy_s_bit_for_bit_duplicates_summed_in_storage_order():
    from crowdtrack.native import csr_diagonal

    rng = np.random.default_rng(4)
    for trial in range(40):
        n = int(rng.integers(1, 120))
        A = sp.random(n, n, density=float(rng.random()) * 0.3, random_state=trial,
                      format="csr")
        A.data = rng.standard_normal(A.nnz)
        assert np.array_equal(csr_diagonal(A.indptr, A.indices, A.data), A.diagonal())
    # not canonical: row 0 holds (0, 0) three times, unsorted, in an order where the sum
    # depends on it (1e16 + 1 - 1e16 is 0 in that order, 1 in another)
    A = sp.csr_matrix((np.array([1e16, 5.0, 1.0, -1e16]), np.array([0, 1, 0, 0]),
                       np.array([0, 4, 4])), shape=(2, 2))
    assert not A.has_canonical_format
    assert np.array_equal(csr_diagonal(A.indptr, A.indices, A.data), A.diagonal())
    with pytest.raises(ValueError, match="disagree"):
        csr_diagonal(np.array([0, 5, 4]), A.indices, A.data)


def test_both_ways_rows_are_lexsort_s_with_repeated_and_distinct_pairs():
    """The undirected pairs' CSR rows come in lexsort's order (by row, then the other
    end, equal pairs as given) whether the pairs are distinct (one vectorised sort of one
    key) or repeat (a stable sort)."""
    from crowdtrack.tracking.pairwise import _both_ways

    rng = np.random.default_rng(6)
    for trial in range(60):
        n = int(rng.integers(1, 200))
        pairs = rng.integers(0, n, (int(rng.integers(0, 400)), 2))
        if trial % 2:
            pairs = np.unique(np.sort(pairs, axis=1), axis=0)
        values = rng.standard_normal(len(pairs))
        a = np.concatenate([pairs[:, 0], pairs[:, 1]])
        b = np.concatenate([pairs[:, 1], pairs[:, 0]])
        order = np.lexsort((b, a))
        ptr, other, vals = _both_ways(pairs, n, values)
        assert np.array_equal(other, b[order])
        assert np.array_equal(vals, np.concatenate([values, values])[order])
        assert np.array_equal(ptr, np.concatenate([[0], np.bincount(a, minlength=n).cumsum()]))
