"""``crowdtrack bench TARGET``: the benchmarks' command line."""

from __future__ import annotations

import argparse

__all__ = ["add_parser"]


def _scenes(args: argparse.Namespace) -> int:
    from crowdtrack.bench.scenes import run_scenes

    return run_scenes(args)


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
