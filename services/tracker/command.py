"""``crowdtrack tracker --stream NAME --tiles RxC [--tile T ...]``: a tile worker."""

from __future__ import annotations

import argparse

from crowdtrack.net.flags import add_zenoh_arguments
from crowdtrack.tracking.names import NO_DETECT_HELP

__all__ = ["add_parser"]


def share_tiles(share: str, tiles: str) -> list[int]:
    """The tiles of ``--share K/N`` on the tiling ``tiles`` (``RxC``): those ``t`` with
    ``t % N == K``, round robin as ``crowdtrack run`` shares them. ``K`` may be the name of
    a Kubernetes StatefulSet pod, which ends in ``-K`` (``crowdtrack-tracker-3``)."""
    from crowdtrack.errors import InputError
    from crowdtrack.tiling import parse_tiles, round_robin

    who, _, of = share.rpartition("/")
    ordinal = who.rpartition("-")[2]
    if not (ordinal.isdigit() and of.isdigit()) or int(of) < 1 or int(ordinal) >= int(of):
        raise InputError(f"--share {share}: give K/N with 0 <= K < N (K may be a pod name "
                         "ending in -K, e.g. crowdtrack-tracker-3/8)")
    rows, cols = parse_tiles(tiles)
    k, n = int(ordinal), int(of)
    if n > rows * cols:
        raise InputError(f"--share {share}: {n} workers for {rows * cols} tiles ({tiles}) "
                         f"leaves some without a tile; use at most {rows * cols}, or spares "
                         "(no --tile, no --share)")
    return round_robin(n, rows * cols)[k]


def _run(args: argparse.Namespace) -> int:
    from crowdtrack.errors import InputError
    from crowdtrack.net.options import options_from_args
    from crowdtrack.shutdown import Shutdown
    from crowdtrack.tracker.service import run_worker
    from crowdtrack.tracking.config import load_config

    tiles = list(args.tile)
    if args.share is not None:
        if tiles:
            raise InputError("--share and --tile: give one or the other")
        tiles = share_tiles(args.share, args.tiles)
    config = load_config(args.config, no_detect=args.no_detect)
    with Shutdown() as sd:
        run_worker(args.stream, tiles, args.tiles, config, options_from_args(args),
                   wait_timeout=args.wait_timeout, stop=lambda: sd.requested)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``tracker``."""
    p = sub.add_parser(
        "tracker",
        help="a tracker worker: track tiles of a stream (their targets plus a halo)",
        description="Track the targets of the given tiles of STREAM: each tile's problem holds "
        "the targets it owns and replicas of its neighbours' targets within the halo, solved "
        "jointly per frame; answers go to the merger (crowdtrack/<stream>/proposals/<tile>), "
        "the merged state comes back (crowdtrack/<stream>/state) and targets' appearance "
        "models move between tiles (crowdtrack/<stream>/handoff/<tile>). Runs until Ctrl-C "
        "or SIGTERM. Protocol: docs/PROTOCOL.md.",
    )
    p.add_argument("--stream", required=True, help="stream name")
    p.add_argument("--tiles", required=True, metavar="RxC",
                   help="the stream's tiling, cuts included (the same as ingest's and the "
                   "merger's)")
    p.add_argument("--tile", type=int, action="append", default=[], metavar="T",
                   help="a tile this worker serves (repeatable), 0..R*C-1, row-major; none: a "
                   "spare, given tiles by the merger (a dead worker's, or one of the busiest "
                   "worker's when it joins a running stream)")
    p.add_argument("--share", metavar="K/N", help="serve the tiles t with t mod N = K, "
                   "round robin as crowdtrack run shares them; K may be a pod name ending in "
                   "-K (a StatefulSet's ordinal: --share $(POD_NAME)/8)")
    p.add_argument("--config", help="tracker configuration (TOML, as for crowdtrack track; "
                   "the same file for every worker and the merger)")
    p.add_argument("--no-detect", action="store_true", help=NO_DETECT_HELP)
    p.add_argument("--wait-timeout", type=float, metavar="S",
                   help="give up when the seeds, the merger's state or a hand-off are missing "
                   "for S seconds (default: [pipeline] wait_timeout, 120)")
    add_zenoh_arguments(p)
    p.set_defaults(run=_run)
