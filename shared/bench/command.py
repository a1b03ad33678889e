"""``crowdtrack bench TARGET``: the benchmarks' command line."""

from __future__ import annotations

import argparse

__all__ = ["add_parser"]


def _scenes(args: argparse.Namespace) -> int:
    from crowdtrack.bench.scenes import run_scenes

    return run_scenes(args)


def _solver(args: argparse.Namespace) -> int:
    from crowdtrack.bench.solver import run_solver

    return run_solver(args)


def _tracker(args: argparse.Namespace) -> int:
    from crowdtrack.bench.tracker import run_tracker_bench

    return run_tracker_bench(args)


def _capture(args: argparse.Namespace) -> int:
    from crowdtrack.bench.capture import run_capture

    return run_capture(args)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``bench`` and its targets."""
    p = sub.add_parser(
        "bench",
        help="benchmarks: print a table, optionally write JSON",
        description="Benchmarks. Each prints a table; --json PATH also writes the numbers.",
    )
    targets = p.add_subparsers(dest="target", metavar="TARGET", required=True)
    s = targets.add_parser(
        "scenes",
        help="generate every scene at its defaults: people, density, time",
        description="Generate every scene (or those named) and tabulate people, density, "
        "look-alikes, codec PSNR and generation time.",
    )
    s.add_argument("scenes", nargs="*", help="scenes to generate (default: all)")
    s.add_argument("--frames", type=int, default=None, help="frames per scene (default: its own)")
    s.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    s.add_argument("--out", help="keep the scenes in this folder (default: a temporary one)")
    s.add_argument("--json", help="also write the results as JSON to this path")
    s.set_defaults(run=_scenes)
    v = targets.add_parser(
        "solver",
        help="the BQP solver: quality vs exact, convergence vs OSQP, objective, scaling",
        description="Benchmark crowdtrack.bqp.solve_bqp: rounded objective against the exact "
        "optimum, time and iterations to duality gaps 1e-2..1e-4 for fw/away/swap and OSQP, "
        "objective of each method and relaxation at scale, and time against targets and "
        "candidates per target (docs/SOLVER.md).",
    )
    v.add_argument("--quick", action="store_true",
                   help="small sizes only (~15 s; the full run takes ~10 minutes)")
    v.add_argument("--json", help="also write the results as JSON to this path")
    v.add_argument("--plot", metavar="PNG", help="also draw the convergence plots into this PNG")
    v.add_argument("--instances", metavar="DIR",
                   help="folder of captured instances (.npz: data, indices, indptr, shape, c, "
                   "blocks) to add to the comparison with exact")
    v.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    v.set_defaults(run=_solver)
    t = targets.add_parser(
        "tracker",
        help="tracker accuracy and speed per scene; --ablation for the paper's Table 3",
        description="Generate each scene (or use a scene directory), track it with the "
        "default configuration (or every ablation configuration), evaluate, tabulate.",
    )
    t.add_argument("scenes", nargs="+", help="scene names (generated) or scene directories")
    t.add_argument("--frames", type=int, default=None, help="frames per scene (default: all)")
    t.add_argument("--ablation", action="store_true",
                   help="B, +Mo, +SP, +Gr, all (NCC), all (KCF), all without the speed-up")
    t.add_argument("--dense-frames", type=int, default=20,
                   help="frames for the configuration without the speed-up, whose dense "
                   "candidate grid is ~100x slower (default 20)")
    t.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    t.add_argument("--json", help="also write the results as JSON to this path")
    t.add_argument("--plot", help="accuracy-vs-threshold PNG of the default configuration")
    t.set_defaults(run=_tracker)
    c = targets.add_parser(
        "capture",
        help="save real BQP instances from tracker frames (for bench solver --instances)",
        description="Track VIDEO and save conditioned sub-problems of its frames (a cluster "
        "of coupled targets, the others fixed at the tracker's choice) as .npz files that "
        "`crowdtrack bench solver --instances DIR` compares against the exact optimum.",
    )
    c.add_argument("video", help="video to track")
    c.add_argument("--seeds", required=True, help="seeds CSV of the video")
    c.add_argument("--out", required=True, help="folder for the .npz instances")
    c.add_argument("--config", help="tracker configuration (TOML)")
    c.add_argument("--frames", type=int, default=40, help="frames to track (default 40)")
    c.add_argument("--count", type=int, default=20, help="instances to save (default 20)")
    c.add_argument("--targets", type=int, default=12, help="targets per instance (default 12)")
    c.add_argument("--rate", type=float, default=0.6,
                   help="share of frames an instance is taken from (default 0.6)")
    c.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    c.set_defaults(run=_capture)
