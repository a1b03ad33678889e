"""``crowdtrack merger --stream NAME --tiles RxC``: the tiles' answers in, tracks out."""

from __future__ import annotations

import argparse

from crowdtrack.net.flags import add_zenoh_arguments
from crowdtrack.tracking.names import NO_DETECT_HELP

__all__ = ["add_parser"]


def _run(args: argparse.Namespace) -> int:
    from crowdtrack.merger.service import run_merger
    from crowdtrack.net.options import options_from_args
    from crowdtrack.shutdown import Shutdown
    from crowdtrack.tracking.config import load_config

    config = load_config(args.config, no_detect=args.no_detect)
    with Shutdown() as sd:
        run_merger(args.stream, args.tiles, config, options_from_args(args), out=args.out,
                   stats=args.stats, counts=args.counts, wait_timeout=args.wait_timeout,
                   tile_timeout=args.tile_timeout, checkpoint=args.checkpoint,
                   stop=lambda: sd.requested)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``merger``."""
    p = sub.add_parser(
        "merger",
        help="the merger: gather the tiles' answers, resolve borders, publish the tracks",
        description="Wait for a worker on every tile of STREAM, then per frame take each "
        "target's answer from the tile that owns it, re-solve targets of different tiles "
        "driven onto one spot, advance the global state (published to the workers on "
        "crowdtrack/<stream>/state) and publish the track stream on crowdtrack/<stream>/"
        "tracks. Runs until Ctrl-C or SIGTERM; then writes --out and --stats. Protocol: "
        "docs/PROTOCOL.md.",
    )
    p.add_argument("--stream", required=True, help="stream name")
    p.add_argument("--tiles", required=True, metavar="RxC", help="the stream's tiling, cuts "
                   "included (the same as ingest's and the workers')")
    p.add_argument("--config", help="tracker configuration (TOML, the workers' file)")
    p.add_argument("--no-detect", action="store_true", help=NO_DETECT_HELP)
    p.add_argument("--out", help="also write every frame's tracks to this CSV at the end "
                   "(frame,id,x,y,w,h,score,state)")
    p.add_argument("--stats", help="write counters, fps and latency as JSON at the end")
    p.add_argument("--counts", metavar="CSV", help="write the [counting] zones' and lines' "
                   "counts of every frame to this CSV at the end (they are published on "
                   "crowdtrack/<stream>/counts in any case)")
    p.add_argument("--wait-timeout", type=float, metavar="S",
                   help="give up when a tile has no worker for S seconds at start "
                   "(default: [pipeline] wait_timeout, 120)")
    p.add_argument("--tile-timeout", type=float, metavar="S",
                   help="merge a frame without the tiles that have not answered S seconds "
                   "after the first did (their targets coast; counted; default: [pipeline] "
                   "tile_timeout, 60)")
    p.add_argument("--checkpoint", metavar="FILE",
                   help="rewrite this file after every frame (the global state); started "
                   "with an existing one, the merger resumes after its frame")
    add_zenoh_arguments(p)
    p.set_defaults(run=_run)
