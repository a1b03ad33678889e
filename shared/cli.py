"""The ``crowdtrack`` console script: one subcommand per job.

Each command module exposes ``add_parser(subparsers)``, which registers its
subcommand and sets ``run`` (a function of the parsed arguments returning an
exit code). Errors of :class:`crowdtrack.errors.CrowdtrackError` become one
line on stderr and their exit code (2 for bad input); nothing else is caught.
"""

from __future__ import annotations

import os

# One BLAS thread: the per-frame work is many small products, and on a busy 2-core
# machine BLAS threads oversubscribe it (the FW loop at 1,000 targets took 1.6 s
# with threads vs 0.1 s without, docs/SOLVER.md). Set before numpy is imported;
# an explicit setting in the environment wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402
from collections.abc import Sequence  # noqa: E402

from crowdtrack import __version__  # noqa: E402
from crowdtrack.errors import CrowdtrackError  # noqa: E402

__all__ = ["build_parser", "main"]

_COMMAND_MODULES = (
    "crowdtrack.demo",
    "crowdtrack.scenes.command",
    "crowdtrack.tracking.command",
    "crowdtrack.eval.command",
    "crowdtrack.io.convert",
    "crowdtrack.annotate",
    "crowdtrack.bench.command",
    "crowdtrack.ingest.command",
    "crowdtrack.client.subscribe",
    "crowdtrack.client.status",
    "crowdtrack.client.view",
    "crowdtrack.net.router",
    "crowdtrack.tracker.command",
    "crowdtrack.merger.command",
    "crowdtrack.run",
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="crowdtrack",
        description="Track hundreds to thousands of people in dense crowd video.",
    )
    parser.add_argument("--version", action="version", version=f"crowdtrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in _COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except CrowdtrackError as exc:
        print(f"crowdtrack {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"crowdtrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
