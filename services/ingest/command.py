"""``crowdtrack ingest SOURCE --stream NAME``: publish a video source over zenoh."""

from __future__ import annotations

import argparse

from crowdtrack.encodings import ENCODINGS
from crowdtrack.net.flags import add_zenoh_arguments

__all__ = ["add_parser"]


def _run(args: argparse.Namespace) -> int:
    from crowdtrack.ingest.config import load_ingest_config, validate_config
    from crowdtrack.ingest.service import run_ingest
    from crowdtrack.net.options import options_from_args
    from crowdtrack.shutdown import Shutdown

    base = load_ingest_config(args.config)
    data = base.model_dump()
    flags = {"tiles": args.tiles, "margin": args.margin, "encoding": args.encoding,
             "level": args.level, "frames": args.frames, "window": args.window,
             "rate": args.rate,
             "wait_timeout": args.wait_timeout, "stall_timeout": args.stall_timeout}
    data.update({k: v for k, v in flags.items() if v is not None})
    if args.realtime:
        data["realtime"] = True
    if args.no_wait:
        data["wait"] = False
    data["zenoh"] = options_from_args(args, base.zenoh).model_dump()
    config = validate_config(data)
    with Shutdown(raise_interrupt=True):  # SIGTERM like Ctrl-C: the counters are still logged
        run_ingest(args.source, args.stream, config, seeds=args.seeds, births=args.births)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``ingest``."""
    p = sub.add_parser(
        "ingest",
        help="publish a video, image folder, camera or stream over zenoh (frames, seeds)",
        description="Decode SOURCE and publish its frames on crowdtrack/<stream>/frames/all, "
        "or with --tiles one crop per tile (tile plus --margin) on crowdtrack/<stream>/"
        "frames/<tile>, and the seeds on crowdtrack/<stream>/seeds (put before frame 0 and "
        "served to late joiners). Offline (default): nothing is lost, frames go as fast as "
        "the slowest consumer allows (credit window: frame f waits for the tracks of frame "
        "f-K), and frame 0 waits for a merger. --realtime: paced to the source fps, late "
        "frames dropped and counted. Protocol: docs/PROTOCOL.md.",
    )
    p.add_argument("source", help="video file, image folder (sorted images), camera index "
                   "(0, 1, ...) or RTSP/HTTP URL: anything OpenCV opens")
    p.add_argument("--stream", required=True, help="stream name: one key chunk (no / * $ # ? "
                   "or spaces)")
    p.add_argument("--seeds", help="seeds CSV (id,x,y,w,h) to publish before frame 0")
    p.add_argument("--births", help="births CSV (frame,id,x,y,w,h): each row published as a "
                   "seeds message for its frame, right after that frame")
    p.add_argument("--tiles", metavar="RxC", help="cut each frame into R x C tiles and publish "
                   "one crop per tile (default: whole frames); cuts may be given in px: "
                   "2x4@x=540,1036,1358@y=648 (as crowdtrack run --balance makes them)")
    p.add_argument("--margin", type=int, metavar="PX", help="pixels around each tile in its "
                   "crop (default 120; the workers say what they need)")
    p.add_argument("--encoding", choices=ENCODINGS, help="frame pixels on the wire (default "
                   "raw; zlib and png are lossless and smaller, jpeg is lossy; "
                   "docs/PROTOCOL.md measures them)")
    p.add_argument("--level", type=int, help="zlib/png compression level 0..9 (default 1) or "
                   "jpeg quality (default 95)")
    p.add_argument("--realtime", action="store_true", help="live mode: pace to the source "
                   "fps, congestion control DROP, drop late frames (counted)")
    p.add_argument("--rate", type=float, metavar="FPS", help="offline: publish at most FPS "
                   "frames per second, dropping nothing (a replay at camera speed); default: "
                   "as fast as the pipeline takes them")
    p.add_argument("--frames", type=int, metavar="N", help="stop after the first N frames of the "
                   "source")
    p.add_argument("--window", type=int, metavar="K", help="credit window: frame f waits "
                   "for the tracks of frame f-K (default 4; 0: off)")
    p.add_argument("--no-wait", action="store_true", help="do not wait for a merger before "
                   "frame 0 and use no credit window (still wait for a subscriber of every "
                   "frames key), e.g. with your own consumer")
    p.add_argument("--wait-timeout", type=float, metavar="S", help="stop waiting for "
                   "consumers before frame 0 after S seconds: offline an error, --realtime "
                   "a warning (default 60)")
    p.add_argument("--stall-timeout", type=float, metavar="S", help="give up when no tracks "
                   "arrive for S seconds while the window is full (default 60)")
    p.add_argument("--config", metavar="TOML", help="ingest configuration file (keys as the "
                   "long flags with _ for -, and a [zenoh] section); flags override it")
    add_zenoh_arguments(p)
    p.set_defaults(run=_run)
