"""Counting the messages a receiver drops, and logging the first of each kind."""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable

__all__ = ["Drops"]


class Drops:
    """Counts of dropped messages by :class:`WireError` category; logs the first of each."""

    def __init__(self, key: str, log: Callable[[str], None],
                 max_bytes: int | None = None) -> None:
        self.key = key
        self.log = log
        self.max_bytes = max_bytes  # larger payloads are dropped before decoding
        self.counts: Counter[str] = Counter()
        self._lock = threading.Lock()  # receivers call it from zenoh's threads

    def drop(self, category: str, reason: str) -> None:
        """Count one dropped message (log it if it is the first of its category)."""
        with self._lock:
            first = not self.counts[category]
            self.counts[category] += 1
        if first:
            self.log(f"dropped a message on {self.key}: {reason} (further {category} "
                     "messages are counted, not logged)")

    def accept(self, payload, key: object, stream: str, kinds: tuple[type, ...]):
        """The message in ``payload`` (bytes or zenoh's ZBytes, received on ``key``) if it
        is not too large, parses, is one of ``kinds`` and belongs to ``stream``; else
        None, the drop counted."""
        from crowdtrack.wire.codec import WireError
        from crowdtrack.wire.messages import parse

        try:
            if self.max_bytes is not None and len(payload) > self.max_bytes:
                raise WireError(f"{len(payload) / 1e6:.1f} MB, more than the "
                                f"{self.max_bytes / 1e6:g} MB allowed ([pipeline] "
                                "max_message_mb)", "too large")
            msg = parse(payload if isinstance(payload, bytes) else bytes(payload))
            if not isinstance(msg, kinds):
                raise WireError(f"a {msg.kind} message on {key}", "wrong kind")
            if msg.stream != stream:
                raise WireError(f"stream {msg.stream!r} on {key}", "wrong stream")
        except WireError as exc:
            self.drop(exc.category, f"{key}: {exc}")
            return None
        return msg

    def total(self) -> int:
        """All dropped messages."""
        return sum(self.counts.values())

    def summary(self) -> str:
        """``"3 dropped (2 version, 1 undecodable)"`` or ``"none dropped"``."""
        if not self.counts:
            return "none dropped"
        parts = ", ".join(f"{n} {c}" for c, n in sorted(self.counts.items()))
        return f"{self.total()} dropped ({parts})"
