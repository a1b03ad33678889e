"""Maximum-weight bipartite matching on a sparse candidate graph."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_array
from scipy.sparse.csgraph import connected_components, min_weight_full_bipartite_matching

__all__ = ["DENSE_LIMIT", "max_weight_matching"]

DENSE_LIMIT = 250_000
"""Largest component (rows x columns) solved as a dense matrix; larger ones go sparse."""


def max_weight_matching(
    rows: np.ndarray, cols: np.ndarray, weights: np.ndarray, *, dense_limit: int = DENSE_LIMIT
) -> np.ndarray:
    """Choose edges, at most one per row and one per column, of maximum total weight.

    The same optimum as :func:`scipy.optimize.linear_sum_assignment` on the dense
    matrix holding ``weights`` at ``(rows, cols)`` and 0 elsewhere (dropping
    zero-weight pairs from its answer), without building that matrix.

    The optimum splits over the connected components of the candidate graph. A
    component with a single row or a single column (most of them for a good
    tracker: one isolated pair, or one point with a few rivals) takes its
    heaviest edge, vectorised over all such components. Each remaining component
    is solved by :func:`scipy.optimize.linear_sum_assignment` on the dense matrix
    of its own rows and columns only; one with more than ``dense_limit`` entries
    by SciPy's sparse Jonker-Volgenant solver instead (slower, but no dense matrix).

    Args:
        rows: ``(E,)`` int row node of each edge (any integer labels).
        cols: ``(E,)`` int column node of each edge.
        weights: ``(E,)`` float edge weights, > 0. Pairs ``(row, col)`` must be unique.
        dense_limit: see above.

    Returns:
        ``(E,)`` bool, True for the edges of the matching.
    """
    rows = np.asarray(rows)
    cols = np.asarray(cols)
    weights = np.asarray(weights, np.float64)
    n_edges = rows.shape[0]
    chosen = np.zeros(n_edges, bool)
    if n_edges == 0:
        return chosen
    if not np.all(weights > 0):
        raise ValueError("max_weight_matching: weights must be > 0")
    r_lab, r = np.unique(rows, return_inverse=True)
    c_lab, c = np.unique(cols, return_inverse=True)
    nr, nc = r_lab.size, c_lab.size
    graph = coo_array((np.ones(n_edges), (r, nr + c)), shape=(nr + nc, nr + nc))
    n_comp, label = connected_components(graph, directed=False)
    comp = label[r]  # component of each edge
    comp_rows = np.bincount(label[:nr], minlength=n_comp)
    comp_cols = np.bincount(label[nr:], minlength=n_comp)
    # a component with one row or one column: its heaviest edge
    star = (comp_rows[comp] == 1) | (comp_cols[comp] == 1)
    e = np.flatnonzero(star)
    if e.size:
        order = np.lexsort((-weights[e], comp[e]))
        e = e[order]
        first = np.r_[True, comp[e][1:] != comp[e][:-1]]
        chosen[e[first]] = True
    # the rest: one dense assignment per component, on its own rows and columns
    e = np.flatnonzero(~star)
    if e.size == 0:
        return chosen
    big = np.unique(comp[e])  # components left, ascending
    local = np.empty(nr + nc, np.int64)  # node's index among its component's rows (or cols)
    for part in (slice(0, nr), slice(nr, nr + nc)):
        lab = label[part]
        order = np.argsort(lab, kind="stable")
        first = np.searchsorted(lab[order], lab[order])
        local[np.arange(part.start, part.stop)[order]] = np.arange(order.size) - first
    a_r, a_c = comp_rows[big], comp_cols[big]
    size = a_r * a_c
    dense = size <= dense_limit
    offset = np.r_[0, np.cumsum(np.where(dense, size, 0))]
    slot = np.searchsorted(big, comp[e])
    on_dense = dense[slot]
    ed = e[on_dense]
    sd = slot[on_dense]
    flat = offset[sd] + local[r[ed]] * a_c[sd] + local[nr + c[ed]]
    buf = np.zeros(int(offset[-1]))
    buf[flat] = weights[ed]
    where = np.full(int(offset[-1]), -1, np.int64)
    where[flat] = ed
    picked = []
    for k in np.flatnonzero(dense):
        o, h, w = offset[k], a_r[k], a_c[k]
        mr, mc = linear_sum_assignment(buf[o : o + h * w].reshape(h, w), maximize=True)
        picked.append(where[o + mr * w + mc])
    if picked:
        hit = np.concatenate(picked)
        chosen[hit[hit >= 0]] = True
    for k in np.flatnonzero(~dense):
        ek = e[slot == k]
        chosen[ek[_sparse_matching(local[r[ek]], local[nr + c[ek]], weights[ek])]] = True
    return chosen


def _sparse_matching(r: np.ndarray, c: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Maximum-weight matching of one large component with SciPy's sparse LAPJV.

    The usual reduction of a not-necessarily-full matching to a full one: with
    ``W > max(w)``, each row ``i`` gets a private dummy column and each column
    ``j`` a private dummy row at cost ``W``, a real edge costs ``W - w`` and each
    real edge ``(i, j)`` adds a dummy-row-``j`` / dummy-column-``i`` edge at cost
    ``W``. Every full matching then costs ``W (rows + cols) - (matched weight)``.

    Args:
        r, c: ``(E,)`` int64 row and column of each edge as ``0..rows-1``, ``0..cols-1``.
        w: ``(E,)`` float64 weights, > 0.

    Returns:
        ``(E,)`` bool, True for the edges of the matching.
    """
    nr, nc = int(r.max()) + 1, int(c.max()) + 1
    top = float(w.max()) + 1.0
    ar_r, ar_c = np.arange(nr), np.arange(nc)
    i = np.concatenate([r, ar_r, nr + ar_c, nr + c])
    j = np.concatenate([c, nc + ar_r, ar_c, nc + r])
    v = np.concatenate([top - w, np.full(nr + nc + r.size, top)])
    graph = coo_array((v, (i, j)), shape=(nr + nc, nc + nr)).tocsr()
    mr, mc = min_weight_full_bipartite_matching(graph)
    real = (mr < nr) & (mc < nc)
    key = r * nc + c
    order = np.argsort(key)
    pos = np.searchsorted(key[order], mr[real] * nc + mc[real])
    out = np.zeros(r.size, bool)
    out[order[pos]] = True
    return out
