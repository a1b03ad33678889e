"""From a relaxed solution to a binary one: per-block argmax, then best single-block moves."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from crowdtrack.bqp._problem import Problem, Rows, dot
from crowdtrack.native import block_graph, local_search, pair_moves

__all__ = ["LocalSearch", "improve", "round_blocks"]


def round_blocks(problem: Problem, x: np.ndarray) -> np.ndarray:
    """``(B,)`` global index of each block's largest entry of ``x`` (first on ties)."""
    return problem.block_argmax(x)


class _BlockGraph:
    """The ``(B, B)`` pattern of coupled blocks as CSR arrays (``indptr``, sorted
    ``indices``); the scipy matrix is made only when asked for (:meth:`csr`, the kicks)."""

    __slots__ = ("_csr", "indices", "indptr", "shape")

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, blocks: int) -> None:
        self.indptr, self.indices, self.shape = indptr, indices, (blocks, blocks)
        self._csr: sp.csr_matrix | None = None

    def csr(self) -> sp.csr_matrix:
        if self._csr is None:
            self._csr = sp.csr_matrix((np.ones(self.indices.size), self.indices, self.indptr),
                                      shape=self.shape)
            self._csr.has_sorted_indices = True
        return self._csr


def _structure(problem: Problem
               ) -> tuple[sp.csr_matrix | Rows | np.ndarray | None, _BlockGraph]:
    """One pass over Q's nonzeros: ``(Q_w, graph)`` — Q restricted to pairs inside one
    block (dense when Q is; its CSR arrays when Q is canonical CSR; None when Q has no
    such pair), and the pattern of coupled blocks (compiled,
    :func:`crowdtrack.native.block_graph`)."""
    Q = problem.Q if sp.issparse(problem.Q) else sp.csr_matrix(problem.Q)
    gptr, gidx, within_count = block_graph(Q.indptr, Q.indices, Q.data, problem.block_of,
                                           problem.starts, problem.sizes)
    graph = _BlockGraph(gptr, gidx, problem.blocks)
    if not sp.issparse(problem.Q):
        b = problem.block_of
        within = np.where(b[:, None] == b[None, :], problem.Q, 0.0)
    elif within_count:
        rows = np.arange(Q.shape[0]).repeat(np.diff(Q.indptr))
        same = problem.block_of[rows] == problem.block_of[Q.indices]
        if Q.has_canonical_format:  # already in the order the COO route would sort it to
            indptr = np.zeros(Q.shape[0] + 1, Q.indptr.dtype)
            np.bincount(rows[same], minlength=Q.shape[0]).cumsum(out=indptr[1:])
            within = Rows(Q.data[same], Q.indices[same], indptr)
        else:
            within = sp.csr_matrix((Q.data[same], (rows[same], Q.indices[same])),
                                   shape=Q.shape)
    else:
        within = None  # no pair inside a block (the tracker's problems): no product
    return within, graph


def _upper_edges(graph: _BlockGraph) -> np.ndarray:
    """``(E, 2)`` int64 ``(a, b)`` with ``a < b`` of every entry of the block graph, in its
    row-major order (``sp.triu(graph, k=1).tocoo()``'s, without its conversions)."""
    rows = np.arange(graph.shape[0], dtype=np.int64).repeat(np.diff(graph.indptr))
    cols = graph.indices.astype(np.int64)
    upper = cols > rows
    return np.stack([rows[upper], cols[upper]], axis=1)


def _independent(rank: np.ndarray, touched: list[np.ndarray], graph: _BlockGraph
                 ) -> np.ndarray:
    """Moves (ranked, unique ranks >= 0) whose rank beats every move touching a block
    equal or coupled to one of theirs; ``touched`` lists, per end, each move's block."""
    blocks = graph.shape[0]
    top = np.full(blocks, -1, np.int64)
    for t in touched:
        np.maximum.at(top, t, rank)
    near = top.copy()  # closed neighbourhood maximum
    rows = (np.diff(graph.indptr) > 0).nonzero()[0]
    if rows.size:
        near[rows] = np.maximum(near[rows],
                                np.maximum.reduceat(top[graph.indices], graph.indptr[rows]))
    best = np.max(np.stack([near[t] for t in touched]), axis=0)
    return rank >= best


def _scores(problem: Problem, choice: np.ndarray, Qw, diag) -> np.ndarray:
    """``a`` of :func:`improve`: moving a block from ``k`` to ``j`` changes f by a_j - a_k."""
    x = problem.vertex(choice)
    a = problem.c + 2.0 * problem.matvec(x) + diag
    return a if Qw is None else a - 2.0 * dot(Qw, x)  # (a - 0.0 is a, bit for bit)


def _pair_round(problem, choice, a, graph, edges, k):
    """One round of joint moves of two coupled blocks among their ``k`` best labels each."""
    order = np.lexsort((a, problem.block_of))
    pos = np.arange(problem.n) - problem.starts[problem.block_of[order]]
    top = choice[:, None].repeat(k, axis=1)
    keep = pos < k
    top[problem.block_of[order[keep]], pos[keep]] = order[keep]
    ea, eb = edges[:, 0], edges[:, 1]
    # every label pair of each edge, compiled (crowdtrack.native.pair_moves): f changes by
    # the two single deltas plus 2 (e_ja - e_ka)' Q (e_jb - e_kb)
    best_a, best_b, gain = pair_moves(problem.Q, a, choice, top, edges)
    scale = np.abs(a[choice[ea]]) + np.abs(a[choice[eb]]) + 1.0
    good = (gain > 1e-12 * scale).nonzero()[0]
    if not good.size:
        return choice, 0
    rank = np.empty(good.size, np.int64)
    rank[np.lexsort((good, gain[good]))] = np.arange(good.size)
    take = good[_independent(rank, [ea[good], eb[good]], graph)]
    choice = choice.copy()
    choice[ea[take]] = best_a[take]
    choice[eb[take]] = best_b[take]
    return choice, int(take.size)


class LocalSearch:
    """Best single-block moves, then joint moves of coupled pairs, for one instance.

    Build once per instance (it precomputes the block coupling graph), then call
    :meth:`improve` on any number of starting choices. ``diag``: Q's diagonal, if known.
    """

    def __init__(self, problem: Problem, pair_labels: int = 4,
                 diag: np.ndarray | None = None) -> None:
        Q = problem.Q
        if diag is None:  # (solve_bqp has it already)
            diag = Q.diagonal() if sp.issparse(Q) else np.diag(Q).copy()
        self.diag = diag
        self.Qw, self.graph = _structure(problem)
        self.edges = _upper_edges(self.graph)
        if (not sp.issparse(Q) or not Q.has_canonical_format) and self.edges.size:
            # pair moves look entries up by binary search: sorted, no duplicates
            Qc = sp.csr_matrix(Q, copy=True)
            Qc.sum_duplicates()
            problem = Problem(Q=Qc, c=problem.c, sizes=problem.sizes,
                              starts=problem.starts, block_of=problem.block_of)
        self.problem = problem
        self.pair_labels = pair_labels

    def improve(self, choice: np.ndarray, max_rounds: int = 50) -> tuple[np.ndarray, int]:
        """See :func:`improve`."""
        return _improve(self, choice, max_rounds)


def improve(
    problem: Problem, choice: np.ndarray, max_rounds: int = 50, pair_labels: int = 4
) -> tuple[np.ndarray, int]:
    """Best single-block moves until none improves, then joint moves of coupled pairs.

    Moving block ``b`` from its chosen ``k`` to ``j`` changes f by
    ``a_j - a_k`` with ``a = c + 2Qx + diag(Q) - 2 Q_w x`` (``Q_w``: within-block part).
    Each round applies, at once, the improving moves of blocks whose improvement
    ranks above every coupled block's, so the moves are independent and their
    predicted decreases add up exactly; f never increases. When no single move
    helps, every pair of coupled blocks tries its ``pair_labels`` best labels
    each jointly (``a`` plus the pair's own coupling), with the same rule for
    independence — this escapes the local optima where two neighbours must move
    together (two targets swapping places, a pair of a group shifting as one).

    Args:
        problem: the instance.
        choice: ``(B,)`` global index chosen in each block.
        max_rounds: cap on rounds (each costs two matrix-vector products).
        pair_labels: labels per block tried in joint moves (< 2 turns them off).

    Returns:
        ``(choice, moves)``: the improved ``(B,)`` choice and the number of moves made.
    """
    return LocalSearch(problem, pair_labels).improve(choice, max_rounds)


def _improve(ls: LocalSearch, choice: np.ndarray, max_rounds: int) -> tuple[np.ndarray, int]:
    """:func:`improve`'s rounds: compiled (:func:`crowdtrack.native.local_search`, the same
    moves bit for bit) for a CSR Q, which LocalSearch keeps canonical; else
    :func:`_improve_rounds`."""
    Q, Qw = ls.problem.Q, ls.Qw
    if type(Q) is sp.csr_matrix and Q.dtype == np.float64 and (Qw is None or type(Qw) is Rows
                                                                 or sp.isspmatrix_csr(Qw)):
        p = ls.problem
        return local_search(Q.indptr, Q.indices, Q.data,
                            None if Qw is None else (Qw.data, Qw.indices, Qw.indptr), p.c,
                            ls.diag, p.starts, p.sizes, ls.graph.indptr, ls.graph.indices,
                            ls.edges, ls.pair_labels, max_rounds, choice)
    return _improve_rounds(ls, choice, max_rounds)


def _improve_rounds(ls: LocalSearch, choice: np.ndarray, max_rounds: int
                    ) -> tuple[np.ndarray, int]:
    """:func:`improve`'s rounds in numpy (any Q; the reference of the compiled ones)."""
    problem, graph, edges = ls.problem, ls.graph, ls.edges
    choice = choice.copy()
    moves = 0
    for _ in range(max_rounds):
        a = _scores(problem, choice, ls.Qw, ls.diag)
        best = problem.block_argmin(a)
        gain = a[choice] - a[best]
        scale = np.abs(a[choice]) + np.abs(a[best]) + 1.0
        idx = (gain > 1e-12 * scale).nonzero()[0]
        if idx.size:
            rank = np.empty(idx.size, np.int64)
            rank[np.lexsort((idx, gain[idx]))] = np.arange(idx.size)
            take = idx[_independent(rank, [idx], graph)]
            choice[take] = best[take]
            moves += int(take.size)
            continue
        if ls.pair_labels < 2 or not edges.size:
            break
        choice, made = _pair_round(problem, choice, a, graph, edges, ls.pair_labels)
        if not made:
            break
        moves += made
    return choice, moves


def _components(blocks: np.ndarray, graph: sp.csr_matrix) -> np.ndarray:
    """Component label of each of ``blocks`` in the coupling graph restricted to them."""
    sub = graph[blocks][:, blocks]
    _, labels = sp.csgraph.connected_components(sub, directed=False)
    return labels


def kick(ls: LocalSearch, choice: np.ndarray, rng: np.random.Generator,
         seeds: int, max_rounds: int = 50) -> tuple[np.ndarray, int]:
    """One round of iterated local search, applied where it helps.

    ``seeds`` random blocks and their coupled neighbours get random labels, the
    local search runs from there, and the changed blocks are split into connected
    components of the coupling graph. Components are uncoupled, so their changes
    of f add up exactly; each component is kept if its own change lowers f and
    reverted otherwise. f never increases.

    Returns:
        ``(choice, kept)``: the new ``(B,)`` choice and the number of blocks changed.
    """
    problem, graph = ls.problem, ls.graph.csr()
    B = problem.blocks
    seed = rng.choice(B, size=min(seeds, B), replace=False)
    hit = np.zeros(B, bool)
    hit[seed] = True
    hit[graph[seed].indices] = True
    moved = hit.nonzero()[0]
    trial = choice.copy()
    trial[moved] = problem.starts[moved] + (rng.random(moved.size)
                                            * problem.sizes[moved]).astype(np.int64)
    trial, _ = _improve(ls, trial, max_rounds)
    changed = (trial != choice).nonzero()[0]
    if not changed.size:
        return choice, 0
    labels = _components(changed, graph)
    x = problem.vertex(choice)
    d = problem.vertex(trial[changed]) - problem.vertex(choice[changed])
    g = problem.c + 2.0 * problem.matvec(x)
    per_var = d * (g + problem.matvec(d))
    per_block = np.add.reduceat(per_var, problem.starts)[changed]
    delta = np.bincount(labels, weights=per_block)
    scale = np.abs(per_block).sum() + 1.0
    good = delta < -1e-12 * scale
    keep = changed[good[labels]]
    out = choice.copy()
    out[keep] = trial[keep]
    return out, int(keep.size)
