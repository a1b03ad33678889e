"""``crowdtrack subscribe STREAM``: print or save the live track stream.

One summary line per frame on stdout; ``--csv`` writes the SPEC tracks format
(``frame,id,x,y,w,h,score,state``), ``--jsonl`` one JSON object per frame.
Messages that do not parse (not msgpack, another schema version, another kind,
a bad field) are counted and dropped: the first of each category is logged, the
counts at exit.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from crowdtrack.errors import InputError
from crowdtrack.net.flags import add_zenoh_arguments
from crowdtrack.shutdown import Shutdown

if TYPE_CHECKING:
    from crowdtrack.wire.drops import Drops
    from crowdtrack.wire.messages import Tracks

__all__ = ["Drops", "TracksWriter", "add_parser", "run_subscribe", "summary_line"]

_CSV_FMT = "%d,%d,%.3f,%.3f,%.2f,%.2f,%.4f,%s\n"


def __getattr__(name: str) -> Any:
    # Drops is re-exported, loaded on first use: crowdtrack.wire needs msgpack and numpy
    if name == "Drops":
        from crowdtrack.wire.drops import Drops

        return Drops
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _log(text: str) -> None:
    print(f"crowdtrack subscribe: {text}", file=sys.stderr, flush=True)


def summary_line(msg: Tracks, now: float | None = None) -> str:
    """One line about a Tracks message: frame, time, targets by state, latency."""
    import numpy as np

    now = time.time() if now is None else now
    names, counts = np.unique(msg.state_names(), return_counts=True)
    states = ", ".join(f"{n} {s}" for s, n in zip(names, counts, strict=True))
    return (f"frame {msg.frame} t={msg.ts:.3f}s {len(msg)} targets"
            f"{f' ({states})' if states else ''} latency {1e3 * (now - msg.published):.1f} ms")


class TracksWriter:
    """Writes Tracks messages to ``--csv`` and ``--jsonl`` files as they come (line-flushed);
    a context manager that closes them."""

    def __init__(self, csv_path: str | None, jsonl_path: str | None) -> None:
        self._files = ExitStack()
        self._csv: TextIO | None = None
        self._jsonl: TextIO | None = None
        try:
            if csv_path:
                fh = Path(csv_path).open("w", encoding="utf-8", newline="\n")  # noqa: SIM115
                self._csv = self._files.enter_context(fh)  # closed on exit
                self._csv.write("frame,id,x,y,w,h,score,state\n")
            if jsonl_path:
                fh = Path(jsonl_path).open("w", encoding="utf-8", newline="\n")  # noqa: SIM115
                self._jsonl = self._files.enter_context(fh)
        except OSError as exc:
            self._files.close()
            raise InputError(f"{exc.filename}: cannot write ({exc.strerror})") from None

    def __enter__(self) -> TracksWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self._files.close()

    def write(self, msg: Tracks) -> None:
        """Append one frame's rows."""
        import numpy as np

        names = msg.state_names()
        if self._csv is not None:
            order = np.argsort(msg.ids, kind="stable")
            self._csv.writelines(
                _CSV_FMT % (msg.frame, msg.ids[i], msg.x[i], msg.y[i], msg.w[i], msg.h[i],
                            msg.score[i], names[i]) for i in order)
            self._csv.flush()
        if self._jsonl is not None:
            row = {"stream": msg.stream, "frame": msg.frame, "ts": msg.ts,
                   "published": msg.published, "ids": msg.ids.tolist(), "x": msg.x.tolist(),
                   "y": msg.y.tolist(), "w": msg.w.tolist(), "h": msg.h.tolist(),
                   "score": [round(float(s), 6) for s in msg.score],
                   "state": names.tolist()}
            self._jsonl.write(json.dumps(row) + "\n")
            self._jsonl.flush()


def run_subscribe(args: argparse.Namespace) -> int:
    """The ``subscribe`` command: receive until N frames, the idle timeout, or a signal."""
    from crowdtrack.net.options import options_from_args
    from crowdtrack.net.qos import declare_subscriber
    from crowdtrack.net.session import open_session
    from crowdtrack.wire import keys
    from crowdtrack.wire.codec import WireError
    from crowdtrack.wire.drops import Drops
    from crowdtrack.wire.messages import Tracks, parse

    stream = keys.check_stream(args.stream)
    if args.frames is not None and args.frames < 1:
        raise InputError(f"--frames: {args.frames} must be >= 1")
    if args.timeout is not None and args.timeout <= 0:
        raise InputError(f"--timeout: {args.timeout:g} must be > 0")
    key = keys.tracks(stream)
    drops = Drops(key, _log)
    received = 0
    started = False
    try:
        with TracksWriter(args.csv, args.jsonl) as writer, Shutdown() as stop, \
                open_session(options_from_args(args)) as session, \
                declare_subscriber(session, key, capacity=256) as sub:
            started = True
            _log(f"listening on {key}")
            last = time.monotonic()
            while not stop.requested:
                sample = sub.try_recv()
                if sample is None:
                    if args.timeout is not None and time.monotonic() - last > args.timeout:
                        _log(f"no tracks for {args.timeout:g} s (--timeout): stopping")
                        break
                    time.sleep(0.001)
                    continue
                last = time.monotonic()
                try:
                    msg = parse(sample.payload.to_bytes(), expect=Tracks)
                except WireError as exc:
                    drops.drop(exc.category, str(exc))
                    continue
                if msg.stream != stream:
                    drops.drop("invalid", f"tracks of stream {msg.stream!r}")
                    continue
                received += 1
                writer.write(msg)
                if not args.quiet:
                    print(summary_line(msg), flush=True)
                if args.frames is not None and received >= args.frames:
                    break
    finally:
        if started:
            _log(f"{received} frames received; {drops.summary()}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``subscribe``."""
    p = sub.add_parser(
        "subscribe",
        help="print or save the live track stream of a stream",
        description="Receive the Tracks messages of crowdtrack/<STREAM>/tracks: one summary "
        "line per frame on stdout, optionally every row to --csv (frame,id,x,y,w,h,score,"
        "state) and --jsonl. Undecodable and wrong-version messages are counted and dropped. "
        "Stops after --frames N, after --timeout S without tracks, or on Ctrl-C/SIGTERM "
        "(exit code 0).",
    )
    p.add_argument("stream", help="stream name")
    p.add_argument("--csv", metavar="FILE", help="write the rows to this CSV file")
    p.add_argument("--jsonl", metavar="FILE", help="write one JSON object per frame here")
    p.add_argument("--frames", type=int, metavar="N", help="stop after N frames")
    p.add_argument("--timeout", type=float, metavar="S", help="stop after S seconds without "
                   "a tracks message (also before the first)")
    p.add_argument("--quiet", action="store_true", help="no line per frame")
    add_zenoh_arguments(p)
    p.set_defaults(run=run_subscribe)
