"""crowdtrack's zenoh layer: options and flags, sessions, QoS per key, liveliness.

The one shared module that imports zenoh; ``crowdtrack.wire`` (messages, keys)
is transport-free. The names below are loaded on first use, so that importing
:mod:`crowdtrack.net.flags` (the command-line flags) does not load zenoh.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from crowdtrack._lazy import lazy_exports

if TYPE_CHECKING:
    from crowdtrack.net.options import (
        DEFAULT_ROUTER,
        ZenohOptions,
        add_zenoh_arguments,
        options_from_args,
    )
    from crowdtrack.net.presence import Presence, declare_token
    from crowdtrack.net.qos import (
        FRAMES_LIVE,
        FRAMES_OFFLINE,
        SEEDS,
        TRACKS_LIVE,
        TRACKS_OFFLINE,
        QoS,
        declare_publisher,
        declare_subscriber,
    )
    from crowdtrack.net.session import (
        free_port,
        free_ports,
        open_session,
        poll_until,
        session_mode,
        zenoh_config,
        zenoh_error,
    )

_EXPORTS = {
    "crowdtrack.net.options": (
        "DEFAULT_ROUTER", "ZenohOptions", "add_zenoh_arguments", "options_from_args",
    ),
    "crowdtrack.net.presence": ("Presence", "declare_token"),
    "crowdtrack.net.qos": (
        "FRAMES_LIVE", "FRAMES_OFFLINE", "SEEDS", "TRACKS_LIVE", "TRACKS_OFFLINE", "QoS",
        "declare_publisher", "declare_subscriber",
    ),
    "crowdtrack.net.session": (
        "free_port", "free_ports", "open_session", "poll_until", "session_mode",
        "zenoh_config", "zenoh_error",
    ),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
_SUBMODULES = ("options", "presence", "qos", "session")

__all__ = [
    "DEFAULT_ROUTER",
    "FRAMES_LIVE",
    "FRAMES_OFFLINE",
    "SEEDS",
    "TRACKS_LIVE",
    "TRACKS_OFFLINE",
    "Presence",
    "QoS",
    "ZenohOptions",
    "add_zenoh_arguments",
    "declare_publisher",
    "declare_subscriber",
    "declare_token",
    "free_port",
    "free_ports",
    "open_session",
    "options_from_args",
    "poll_until",
    "session_mode",
    "zenoh_config",
    "zenoh_error",
]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE, _SUBMODULES, __all__)
