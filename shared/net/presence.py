"""Liveliness: which services of a stream are up (tokens under ``crowdtrack/<s>/alive/``)."""

from __future__ import annotations

import threading
import time

import zenoh

__all__ = ["Presence", "declare_token"]


def declare_token(session: zenoh.Session, key: str) -> zenoh.LivelinessToken:
    """Declare the liveliness token ``key`` (keys.alive(...)); it lives until undeclared or
    until the session ends (also when the process dies). A context manager."""
    return session.liveliness().declare_token(key)


class Presence:
    """The live tokens matching ``pattern`` (e.g. ``keys.alive_any(stream, "merger")``),
    kept up to date in the background; a context manager.

    Tokens that exist before the declaration are reported too (``history``).
    """

    def __init__(self, session: zenoh.Session, pattern: str) -> None:
        self.session = session
        self.pattern = pattern
        # replaced whole at each change, never changed in place: keys() reads it unlocked
        self._live: frozenset[str] = frozenset()
        self._changed = threading.Condition()
        self._sub: zenoh.Subscriber | None = None

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._live = self._live | {key}
            else:
                self._live = self._live - {key}
            self._changed.notify_all()

    def __enter__(self) -> Presence:
        self._sub = self.session.liveliness().declare_subscriber(
            self.pattern, self._on_sample, history=True)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None

    def keys(self) -> frozenset[str]:
        """The keys of the tokens alive now (the same object until they change: callers
        may cache what they derive from it by identity). No lock: the callback replaces
        the set whole."""
        return self._live

    def wait_until(self, condition, timeout: float) -> bool:
        """Block until ``condition(keys alive)`` holds (True) or ``timeout`` s pass
        (False); woken by every token change, no polling."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not condition(self._live):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)
            return True

    def wait(self, timeout: float, count: int = 1) -> bool:
        """Block until at least ``count`` tokens are alive (True) or ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while len(self._live) < count:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(min(left, 0.1))
            return True
