"""``crowdtrack status STREAM``: the services of a stream and their counters, as a table."""

from __future__ import annotations

import argparse
import sys
import time
from typing import TYPE_CHECKING

from crowdtrack.errors import InputError
from crowdtrack.net.flags import add_zenoh_arguments
from crowdtrack.shutdown import Shutdown

if TYPE_CHECKING:
    from crowdtrack.wire.status import Status

__all__ = ["add_parser", "format_status", "run_status"]

_STALE = 5.0  # s without a report: the service is shown as stale (dead or cut off)


def _log(text: str) -> None:
    print(f"crowdtrack status: {text}", file=sys.stderr, flush=True)


def _value(v) -> str:
    if isinstance(v, dict):
        return " ".join(f"{k}:{_value(x)}" for k, x in sorted(v.items()))
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    return f"{v:,}" if isinstance(v, int) else str(v)


def format_status(reports: dict[tuple[str, str], Status], now: float | None = None) -> str:
    """One row per service instance: service, id, state, frame, age of the report, uptime,
    and its counters."""
    from crowdtrack.bench.table import format_table

    now = time.time() if now is None else now
    order = {"ingest": 0, "tracker": 1, "merger": 2}
    rows = []
    for (service, ident), s in sorted(reports.items(), key=lambda kv: (order.get(kv[0][0], 9),
                                                                        kv[0][1])):
        age = now - s.published
        state = "stale" if age > _STALE and s.state != "stopping" else s.state
        counters = ", ".join(f"{k} {_value(v)}" for k, v in s.counters.items())
        rows.append([service, ident[:8], state, s.frame, f"{age:.1f}", f"{s.uptime:.0f}",
                     counters])
    if not rows:
        return "no service has reported yet"
    return format_table(["service", "id", "state", "frame", "age s", "up s", "counters"], rows)


def run_status(args: argparse.Namespace) -> int:
    """Collect the stream's Status reports; print the table every ``--interval`` s (or once)."""
    from crowdtrack.net.options import options_from_args
    from crowdtrack.net.qos import declare_subscriber
    from crowdtrack.net.session import open_session
    from crowdtrack.wire import keys
    from crowdtrack.wire.codec import WireError
    from crowdtrack.wire.drops import Drops
    from crowdtrack.wire.messages import parse
    from crowdtrack.wire.status import Status

    stream = keys.check_stream(args.stream)
    if args.interval <= 0:
        raise InputError(f"--interval: {args.interval:g} must be > 0")
    key = keys.status_any(stream)
    drops = Drops(key, _log)
    reports: dict[tuple[str, str], Status] = {}
    with Shutdown() as stop, open_session(options_from_args(args)) as session, \
            declare_subscriber(session, key, capacity=256, keep_latest=True) as sub:
        next_print = time.monotonic() + (args.wait if args.once else 0.0)
        while not stop.requested:
            sample = sub.try_recv()
            if sample is not None:
                try:
                    msg = parse(sample.payload.to_bytes(), expect=Status)
                except WireError as exc:
                    drops.drop(exc.category, str(exc))
                    continue
                reports[(msg.service, msg.ident)] = msg
                continue
            if time.monotonic() >= next_print:
                table = format_status(reports)
                if args.once:
                    print(table)
                    break
                print("\x1b[2J\x1b[H" if sys.stdout.isatty() else "", end="")
                print(f"stream {stream} — {time.strftime('%H:%M:%S')}\n{table}", flush=True)
                next_print = time.monotonic() + args.interval
            time.sleep(0.01)
    if drops.total():
        _log(drops.summary())
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``status``."""
    p = sub.add_parser(
        "status",
        help="the services of a stream and their counters, as a table that refreshes",
        description="Listen to crowdtrack/<STREAM>/status/** (every service reports about "
        "once a second: state, last frame, frames in/out, dropped, decode errors, solve "
        "time, targets per tile, lag) and print one row per service instance, refreshed "
        f"every --interval seconds; a service silent for {_STALE:g} s is shown as stale. "
        "Ctrl-C stops.",
    )
    p.add_argument("stream", help="stream name")
    p.add_argument("--interval", type=float, default=1.0, metavar="S",
                   help="refresh every S seconds (default 1)")
    p.add_argument("--once", action="store_true",
                   help="collect reports for --wait seconds, print the table once and exit")
    p.add_argument("--wait", type=float, default=2.0, metavar="S",
                   help="with --once: how long to collect (default 2)")
    add_zenoh_arguments(p)
    p.set_defaults(run=run_status)
