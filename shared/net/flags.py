"""The zenoh command-line flags every service takes, without importing zenoh or pydantic.

:func:`add_zenoh_arguments` adds them to a parser; :func:`crowdtrack.net.options.
options_from_args` turns the parsed flags into :class:`~crowdtrack.net.options.ZenohOptions`.
"""

from __future__ import annotations

import argparse

__all__ = ["DEFAULT_ROUTER", "add_zenoh_arguments"]

#: Where a process connects when it is given neither endpoints nor a config file.
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def add_zenoh_arguments(parser: argparse.ArgumentParser, *, mode: bool = True) -> None:
    """Add ``--connect``, ``--listen``, ``--mode`` (not with ``mode=False``), ``--zenoh-config``."""
    g = parser.add_argument_group(
        "zenoh", "How this process joins the zenoh network. Multicast scouting is off: give "
        "endpoints (one process --listen, the others --connect to it), or run `crowdtrack "
        f"router` and let every process connect to it ({DEFAULT_ROUTER} when no endpoint "
        "or config file is given).")
    g.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                   help="connect to this zenoh endpoint, e.g. tcp/10.0.0.5:7447 (repeatable)")
    g.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                   help="listen on this zenoh endpoint, e.g. tcp/0.0.0.0:7447 (repeatable)")
    if mode:
        g.add_argument("--mode", choices=("peer", "client", "router"), default=None,
                       help="zenoh session mode (default peer)")
    g.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="zenoh JSON5 configuration file (TLS, access control, ...), loaded "
                   "first; the flags above override it")
