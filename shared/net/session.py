"""Opening zenoh sessions from :class:`~crowdtrack.net.options.ZenohOptions`."""

from __future__ import annotations

import argparse
import json
import random
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import zenoh

from crowdtrack.errors import InputError
from crowdtrack.net.options import DEFAULT_ROUTER, ZenohOptions, options_from_args

__all__ = ["free_port", "free_ports", "open_session", "poll_until", "session_mode",
           "zenoh_config", "zenoh_error"]


def zenoh_error(exc: BaseException) -> str:
    """The first line of a zenoh error, without the Rust source location."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text.split(" at /", 1)[0].strip()


def _options(source: ZenohOptions | argparse.Namespace) -> ZenohOptions:
    return source if isinstance(source, ZenohOptions) else options_from_args(source)


def zenoh_config(source: ZenohOptions | argparse.Namespace) -> zenoh.Config:
    """The ``zenoh.Config`` of ``source`` (options, or parsed :func:`add_zenoh_arguments` flags).

    The config file (if any) is loaded first; then the mode and the endpoints
    given replace its values; multicast scouting is switched off unless the file
    sets ``scouting.multicast.enabled`` itself. Without endpoints and file, the
    session connects to :data:`DEFAULT_ROUTER`.
    """
    opts = _options(source)
    if opts.config_file is not None:
        path = opts.config_file
        if not path.is_file():
            raise InputError(f"--zenoh-config {path}: no such file")
        try:
            conf = zenoh.Config.from_file(str(path))
        except zenoh.ZError as exc:
            raise InputError(f"--zenoh-config {path}: not a valid zenoh JSON5 configuration "
                             f"({zenoh_error(exc)})") from None
    else:
        conf = zenoh.Config()

    def put(key: str, value: object, flag: str) -> None:
        try:
            conf.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:
            raise InputError(f"{flag} {value}: {zenoh_error(exc)}") from None

    if opts.mode is not None or opts.config_file is None:
        put("mode", opts.mode or "peer", "--mode")
    mode = json.loads(conf.get_json("mode")) or "peer"
    if json.loads(conf.get_json("scouting/multicast/enabled")) is None:
        put("scouting/multicast/enabled", False, "scouting")
    connect = list(opts.connect)
    if not connect and not opts.listen and opts.config_file is None and mode != "router":
        connect = [DEFAULT_ROUTER]
    if connect:
        put("connect/endpoints", connect, "--connect")
    if opts.listen:
        put("listen/endpoints", list(opts.listen), "--listen")
    return conf


def session_mode(source: ZenohOptions | argparse.Namespace) -> str:
    """The mode a session of ``source`` opens in: ``peer``, ``client`` or ``router`` (the
    options' own, else the config file's, else peer)."""
    return json.loads(zenoh_config(source).get_json("mode")) or "peer"


@contextmanager
def open_session(source: ZenohOptions | argparse.Namespace | zenoh.Config) -> Iterator[
        zenoh.Session]:
    """A zenoh session for ``source``, closed on exit. InputError if it cannot open
    (an endpoint in use, no router reachable in client mode, ...)."""
    conf = source if isinstance(source, zenoh.Config) else zenoh_config(source)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        where = ""
        if not isinstance(source, zenoh.Config):
            opts = _options(source)
            where = (f" (mode {opts.mode or 'peer'}; connect {', '.join(opts.connect) or '-'}; "
                     f"listen {', '.join(opts.listen) or '-'})")
        raise InputError(f"cannot open the zenoh session{where}: {zenoh_error(exc)}; check "
                         "the endpoints (a port in use? a router not running?)") from None
    with session:
        yield session


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that was free a moment ago (for tests and local runs). For
    several at once use :func:`free_ports`: ports asked for one after the other may be
    the same one (the first is closed before the second is asked)."""
    return free_ports(1, host)[0]


#: where :func:`free_ports` looks first: below Linux's default ephemeral range (32768+)
_LISTEN_PORTS = (20000, 32768)


def _ephemeral_start() -> int:
    """The first port the system hands to outgoing connections (Linux's
    ``ip_local_port_range``; its default elsewhere)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as fh:
            return int(fh.read().split()[0])
    except (OSError, ValueError, IndexError):
        return _LISTEN_PORTS[1]


def free_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct TCP ports on ``host`` that were free a moment ago: all are held open
    together while they are picked, so no two are the same. They come from below the
    system's ephemeral range where it leaves room: a port the system picked itself could
    be handed a moment later to another process's outgoing connection (the peers of
    ``crowdtrack run`` connect to each other while they start), and a listener, or a
    worker restarted on the same port, could then not bind it."""
    lo, hi = _LISTEN_PORTS[0], min(_LISTEN_PORTS[1], _ephemeral_start())
    candidates = list(range(lo, hi))
    random.shuffle(candidates)
    socks, ports = [], []
    try:
        for port in candidates:
            if len(ports) == n:
                break
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                s.bind((host, port))
            except OSError:
                s.close()
                continue
            socks.append(s)
            ports.append(port)
        while len(ports) < n:  # no room below the ephemeral range: the system's choice
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind((host, 0))
            socks.append(s)
            ports.append(int(s.getsockname()[1]))
        return ports
    finally:
        for s in socks:
            s.close()


def poll_until(condition: Callable[[], bool], timeout: float, interval: float = 0.002) -> bool:
    """Call ``condition`` until it is true (returns True) or ``timeout`` s pass (False)."""
    deadline = time.monotonic() + timeout
    while True:
        if condition():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(interval)
