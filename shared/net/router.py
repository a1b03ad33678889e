"""``crowdtrack router``: a zenoh router (the Python session in router mode) joining hosts."""

from __future__ import annotations

import argparse
import json

from crowdtrack.net.flags import add_zenoh_arguments
from crowdtrack.shutdown import Shutdown

__all__ = ["add_parser", "listen_endpoints"]


def listen_endpoints(conf) -> list[str]:
    """The endpoints a router session of ``conf`` (a zenoh.Config) listens on."""
    value = json.loads(conf.get_json("listen/endpoints"))
    if isinstance(value, dict):
        value = value.get("router", [])
    return [str(e) for e in value]


def _run(args: argparse.Namespace) -> int:
    from crowdtrack.net.options import options_from_args
    from crowdtrack.net.session import open_session, zenoh_config

    opts = options_from_args(args).model_copy(update={"mode": "router"})
    listen = listen_endpoints(zenoh_config(opts))
    with Shutdown() as stop, open_session(opts) as session:
        print(f"crowdtrack router: zid {session.zid()} listening on {', '.join(listen)}; "
              "other processes join with --connect ENDPOINT; Ctrl-C or SIGTERM stops it",
              flush=True)
        stop.wait()
    print("crowdtrack router: stopped", flush=True)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``router``."""
    p = sub.add_parser(
        "router",
        help="run a zenoh router that services on this and other hosts connect to",
        description="A zenoh session in router mode: services connect to it (--connect "
        "tcp/HOST:7447) and it routes frames, proposals and tracks between them and to "
        "other routers (--connect). Without --listen it listens on zenoh's default, "
        "tcp/[::]:7447 (every interface). Runs until Ctrl-C or SIGTERM; exit code 0.",
    )
    add_zenoh_arguments(p, mode=False)
    p.set_defaults(run=_run)
