"""Real BQP instances captured from tracker frames, cut to sizes an exact solver handles.

A frame's problem couples hundreds of targets; ``exact`` cannot solve it whole.
A *sub-problem* keeps a connected cluster of targets (a seed target and its
nearest coupled neighbours) and conditions on the rest: every other target is
fixed at the candidate the tracker chose, so its couplings become part of the
linear term (``c_i += 2 sum_j Q_ij x_j``). The sub-problem is exactly the frame's
objective restricted to the cluster.

Files are ``.npz`` with ``data, indices, indptr, shape`` (CSR of Q), ``c`` and
``blocks`` — the format ``crowdtrack bench solver --instances DIR`` reads.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import scipy.sparse as sp

__all__ = ["conditioned_subproblem", "run_capture"]


def conditioned_subproblem(
    Q: sp.csr_matrix, c: np.ndarray, blocks: np.ndarray, choice: np.ndarray, keep: np.ndarray
) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """The problem over the blocks ``keep`` with every other block fixed at ``choice``.

    Args:
        Q, c, blocks: the frame's problem (``(n, n)``, ``(n,)``, ``(B,)``).
        choice: ``(B,)`` local index chosen in each block.
        keep: ``(b,)`` block indices to keep, sorted.
    """
    starts = np.concatenate([[0], np.cumsum(blocks)[:-1]])
    fixed = np.zeros(c.size)
    others = np.setdiff1d(np.arange(blocks.size), keep)
    fixed[starts[others] + choice[others]] = 1.0
    var = np.concatenate([np.arange(starts[b], starts[b] + blocks[b]) for b in keep])
    c_sub = c[var] + 2.0 * (Q @ fixed)[var]
    Q_sub = Q[var][:, var].tocsr()
    return Q_sub, c_sub, blocks[keep]


def run_capture(args: argparse.Namespace) -> int:
    """Track ``args.video`` and save conditioned sub-problems of its frames."""
    from scipy.sparse.csgraph import breadth_first_order

    from crowdtrack.bench.solver import write_instance
    from crowdtrack.io.tables import read_seeds
    from crowdtrack.tracking.command import run_tracker
    from crowdtrack.tracking.config import load_config

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    saved = []

    def grab(Q, c, blocks, choice):
        if len(saved) >= args.count or rng.random() > args.rate:
            return
        block_of = np.repeat(np.arange(blocks.size), blocks)
        coo = Q.tocoo()
        graph = sp.csr_matrix((np.ones(coo.nnz), (block_of[coo.row], block_of[coo.col])),
                              shape=(blocks.size, blocks.size))
        seed = int(rng.integers(blocks.size))
        order = breadth_first_order(graph, seed, directed=False, return_predecessors=False)
        keep = np.sort(order[: args.targets])
        if keep.size < 2:
            return
        Qs, cs, bs = conditioned_subproblem(Q, c, blocks, choice, keep)
        name = out / f"frame{len(saved):04d}.npz"
        write_instance(name, Qs, cs, bs)
        saved.append(name)

    seeds = read_seeds(args.seeds)
    run_tracker(args.video, seeds, load_config(args.config), frames=args.frames,
                on_problem=grab)
    print(f"{out}: {len(saved)} instances of up to {args.targets} targets from "
          f"{args.video}")
    return 0
