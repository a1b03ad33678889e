"""``crowdtrack view STREAM``: a live web page of a stream, served on localhost.

A zenoh session (the same endpoints, TLS and credentials options as every client)
subscribes to the stream's tracks, counts, status reports and frames, each through a
ring that keeps the newest (a slow page never holds up the pipeline). An aiohttp server
sends the page (``view.html``: one canvas, no framework) and pushes to every open page
over a websocket:

- **tracks**, at most ``--fps`` times a second, as one binary message: a 40-byte header
  (type 1, version, frame, ts, published, N, image width and height) then the ids
  (float64), x and y (float32) and the state codes (uint8) of the N people: 17 bytes a
  person, 42 kB for 2,500;
- **the image**, at most ``--image-fps`` times a second: the newest crop of every tile
  pasted into one frame, JPEG (type 2);
- **counts** and **status** as small JSON texts (the Counts message; per service its
  state, frame, frames/s, lag and dropped counts).

The page draws the video, each person's point in their id's colour with a short trail
(tentative: yellow ring, lost: grey cross), the ``[counting]`` zones and lines of
``--config``, a density heatmap and flow arrows, the counts, and frames/s, lag and drops;
it reconnects by itself, and says when the merger has gone quiet (docs/VIEW.md).
aiohttp: one well-kept asyncio library gives both the HTTP server and websockets, no
other dependency and no thread per client.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import struct
import sys
import time
from pathlib import Path

from crowdtrack.errors import InputError
from crowdtrack.net.flags import add_zenoh_arguments

__all__ = ["add_parser", "tracks_packet"]

_PAGE = Path(__file__).with_name("view.html")
_TRACKS, _IMAGE = 1, 2
_VERSION = 1
_HEADER = struct.Struct("<BBHIddIII4x")  # 40 bytes: type, version, 0, frame, ts, published,
#                                        # n, width, height, padding


def tracks_packet(msg, width: int, height: int) -> bytes:
    """The binary message of a Tracks message (layout in the module docstring): the
    header, then ids float64, x float32, y float32, state uint8 (their offsets are
    multiples of their sizes, so the page reads them as typed arrays)."""
    import numpy as np

    n = len(msg.ids)
    head = _HEADER.pack(_TRACKS, _VERSION, 0, msg.frame, msg.ts, msg.published, n,
                        width, height)
    return b"".join([head, np.asarray(msg.ids, "<f8").tobytes(),
                     np.asarray(msg.x, "<f4").tobytes(), np.asarray(msg.y, "<f4").tobytes(),
                     np.asarray(msg.state, "|u1").tobytes()])


def image_packet(frame: int, jpeg: bytes, width: int, height: int) -> bytes:
    """Type 2: frame, width, height, then the JPEG bytes."""
    return struct.pack("<BBHIII", _IMAGE, _VERSION, 0, frame, width, height) + jpeg


class _Feeds:
    """The stream's subscriptions (rings of the newest samples) and what was last taken
    from them."""

    def __init__(self, session, stream: str, log) -> None:
        from crowdtrack.net.qos import declare_subscriber
        from crowdtrack.tracking.config import PipelineConfig
        from crowdtrack.wire import keys
        from crowdtrack.wire.drops import Drops

        self.stream, self.log = stream, log
        self.drops = Drops(f"crowdtrack/{stream}/...", log,
                           max_bytes=int(PipelineConfig().max_message_mb * 1e6))
        self.subs = {
            "tracks": declare_subscriber(session, keys.tracks(stream), capacity=4,
                                         keep_latest=True),
            "counts": declare_subscriber(session, keys.counts(stream), capacity=4,
                                         keep_latest=True),
            "status": declare_subscriber(session, keys.status_any(stream), capacity=64,
                                         keep_latest=True),
            "frames": declare_subscriber(session, keys.frames_any(stream), capacity=16,
                                         keep_latest=True),
        }
        self.status: dict[tuple[str, str], dict] = {}
        self.canvas = None  # the newest image, crops pasted in
        self.size = (0, 0)
        self.image_frame = -1

    def close(self) -> None:
        for s in self.subs.values():
            s.undeclare()

    def _parse(self, sample, kind):
        """The message (of ``kind``, of this stream, not too large), or None: counted and
        the first of its kind logged."""
        return self.drops.accept(sample.payload, sample.key_expr, self.stream, (kind,))

    def newest(self, name: str, kind):
        """The newest parsed message of feed ``name`` since the last call, or None."""
        last = None
        while (sample := self.subs[name].try_recv()) is not None:
            last = sample
        return self._parse(last, kind) if last is not None else None

    def statuses(self) -> dict:
        """Per service instance: state, frame, frames/s, lag, dropped (the newest)."""
        from crowdtrack.wire.status import Status

        while (sample := self.subs["status"].try_recv()) is not None:
            msg = self._parse(sample, Status)
            if msg is None:
                continue
            c = msg.counters
            dropped = c.get("dropped", {})
            self.status[(msg.service, msg.ident)] = {
                "service": msg.service, "ident": msg.ident[:8], "state": msg.state,
                "frame": msg.frame, "fps": c.get("fps"), "lag": c.get("lag"),
                "dropped": sum(dropped.values()) if isinstance(dropped, dict) else dropped,
                "seen": msg.published}
        return {"type": "status", "services": sorted(
            self.status.values(), key=lambda s: (s["service"], s["ident"]))}

    def image(self, quality: int):
        """The newest frame's crops pasted into one image, JPEG; None when none came."""
        import cv2
        import numpy as np

        from crowdtrack.wire.codec import WireError
        from crowdtrack.wire.messages import Frame

        latest = {}
        while (sample := self.subs["frames"].try_recv()) is not None:
            latest[str(sample.key_expr)] = sample
        newest = -1
        for sample in latest.values():
            msg = self._parse(sample, Frame)
            if msg is None:
                continue
            try:
                px = msg.pixels()
            except WireError as exc:
                self.drops.drop(exc.category, f"{sample.key_expr}: {exc}")
                continue
            if px.ndim == 2:
                px = cv2.cvtColor(px, cv2.COLOR_GRAY2BGR)
            x0, y0 = msg.origin
            h = min(px.shape[0], msg.height - y0)
            w = min(px.shape[1], msg.width - x0)
            if px.ndim != 3 or px.shape[2] != 3 or h <= 0 or w <= 0 or x0 < 0 or y0 < 0:
                self.drops.drop("bad image", f"{sample.key_expr}: frame {msg.frame}: a "
                                f"{px.shape} crop at {tuple(msg.origin)} does not fit its "
                                f"{msg.width}x{msg.height} image")
                continue
            if self.canvas is None or self.size != (msg.width, msg.height):
                self.size = (msg.width, msg.height)
                self.canvas = np.zeros((msg.height, msg.width, 3), np.uint8)
            self.canvas[y0:y0 + h, x0:x0 + w] = px[:h, :w]
            newest = max(newest, msg.frame)
        if newest < 0:
            return None
        self.image_frame = newest
        ok, jpeg = cv2.imencode(".jpg", self.canvas, [cv2.IMWRITE_JPEG_QUALITY, quality])
        return image_packet(newest, jpeg.tobytes(), *self.size) if ok else None


async def _pump(feeds: _Feeds, clients: set, args) -> None:
    """Push what came to every page: tracks at --fps, the image at --image-fps, counts
    when new, status every second."""
    from crowdtrack.wire.messages import Counts, Tracks

    tick = 1.0 / args.fps
    next_image = next_status = 0.0
    while True:
        t0 = time.monotonic()
        if not clients:  # nobody looking: nothing decoded or encoded (the rings keep the newest)
            await asyncio.sleep(tick)
            continue
        out: list = []
        tracks = feeds.newest("tracks", Tracks)
        if tracks is not None:
            w, h = feeds.size
            out.append(tracks_packet(tracks, w, h))
        counts = feeds.newest("counts", Counts)
        if counts is not None:
            out.append(json.dumps({
                "type": "counts", "frame": counts.frame, "zones": list(counts.zones),
                "inside": counts.inside.tolist(), "entered": counts.entered.tolist(),
                "density": None if counts.density is None else counts.density.tolist(),
                "dwell_mean": counts.dwell_mean.tolist(),
                "dwell_max": counts.dwell_max.tolist(), "alarm": counts.alarm.tolist(),
                "lines": list(counts.lines), "forward": counts.forward.tolist(),
                "backward": counts.backward.tolist()}))
        if t0 >= next_image:
            next_image = t0 + 1.0 / args.image_fps
            img = feeds.image(args.quality)
            if img is not None:
                out.append(img)
        if t0 >= next_status:
            next_status = t0 + 1.0
            st = feeds.statuses()
            st["now"] = time.time()
            st["dropped_here"] = feeds.drops.total()
            out.append(json.dumps(st))
        for ws in list(clients):
            for item in out:
                try:
                    if isinstance(item, bytes):
                        await ws.send_bytes(item)
                    else:
                        await ws.send_str(item)
                except ConnectionError:  # the page went away: its handler cleans up
                    clients.discard(ws)
                    break
        await asyncio.sleep(max(tick - (time.monotonic() - t0), 0.005))


def _geometry(config_path) -> dict:
    """The zones and lines to draw (image px), from the configuration's [counting]."""
    from crowdtrack.tracking.config import load_config

    cfg = load_config(config_path).counting
    if not cfg.enabled:
        return {"zones": [], "lines": []}
    from crowdtrack.analytics.counting import CrowdCounter

    c = CrowdCounter(cfg, 25.0)  # maps metres into the image, checks the homography
    return {"zones": [{"name": n, "polygon": p.tolist()}
                      for n, p in zip(c.zone_names, c.polygons, strict=True)],
            "lines": [{"name": n, "a": a.tolist(), "b": b.tolist()}
                      for n, (a, b) in zip(c.line_names, c.segments, strict=True)]}


def _serve(args: argparse.Namespace) -> int:
    from aiohttp import WSMsgType, web

    from crowdtrack.net.options import options_from_args
    from crowdtrack.net.session import open_session
    from crowdtrack.wire import keys

    stream = keys.check_stream(args.stream)
    for name, v, lo, hi in (("--fps", args.fps, 0.5, 60), ("--image-fps", args.image_fps, 0.1,
                                                           30), ("--quality", args.quality, 10,
                                                                 100)):
        if not lo <= v <= hi:
            raise InputError(f"{name} {v:g}: give {lo:g}-{hi:g}")
    page = _PAGE.read_text(encoding="utf-8").replace(
        "/*CONFIG*/null", json.dumps({"stream": stream, "fps": args.fps,
                                      **_geometry(args.config)}))

    def log(text: str) -> None:
        print(f"view: {text}", file=sys.stderr, flush=True)

    async def main() -> None:
        clients: set = set()
        with open_session(options_from_args(args)) as session:
            feeds = _Feeds(session, stream, log)

            async def index(request):
                return web.Response(text=page, content_type="text/html")

            async def socket(request):
                ws = web.WebSocketResponse(heartbeat=10.0)
                await ws.prepare(request)
                clients.add(ws)
                try:
                    async for msg in ws:
                        if msg.type == WSMsgType.ERROR:
                            break
                finally:
                    clients.discard(ws)
                return ws

            app = web.Application()
            app.router.add_get("/", index)
            app.router.add_get("/ws", socket)
            runner = web.AppRunner(app)
            await runner.setup()
            site = web.TCPSite(runner, args.host, args.port)
            try:
                await site.start()
            except OSError as exc:
                raise InputError(f"--port {args.port}: cannot listen on {args.host} "
                                 f"({exc.strerror}); pick another port") from None
            log(f"stream {stream}: http://{args.host}:{args.port}/ (Ctrl-C stops)")
            pump = asyncio.create_task(_pump(feeds, clients, args))
            stop = asyncio.Event()
            for sig in (signal.SIGINT, signal.SIGTERM):  # Ctrl-C, or a service manager
                asyncio.get_running_loop().add_signal_handler(sig, stop.set)
            try:
                await stop.wait()
            finally:
                pump.cancel()
                await runner.cleanup()
                feeds.close()
                if feeds.drops.total():
                    log(feeds.drops.summary())

    asyncio.run(main())
    log("stopped")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``view``."""
    p = sub.add_parser(
        "view", help="a live web page of a stream: video, tracks, heatmap, flow, counts",
        description="Serve a web page on --host:--port that shows STREAM live: the video (at "
        "--image-fps), every person's point, id and trail (tentative and lost marked), the "
        "[counting] zones and lines of --config with their counts, a density heatmap, flow "
        "arrows, and the services' frames/s, lag and dropped messages. Open it in a browser; "
        "Ctrl-C stops. docs/VIEW.md.")
    p.add_argument("stream", help="stream name")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default "
                   "127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8090, help="port to serve on (default 8090)")
    p.add_argument("--fps", type=float, default=10.0, help="track updates a second to the "
                   "page (default 10)")
    p.add_argument("--image-fps", type=float, default=2.0, help="video images a second to "
                   "the page (default 2)")
    p.add_argument("--quality", type=int, default=70, help="JPEG quality of the images "
                   "(default 70)")
    p.add_argument("--config", type=Path, help="tracker configuration whose [counting] zones "
                   "and lines are drawn")
    add_zenoh_arguments(p)
    p.set_defaults(run=_serve)
