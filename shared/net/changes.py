"""Waiting for news without polling: a count of changes under a lock, and a condition."""

from __future__ import annotations

import threading

__all__ = ["Changes"]


class Changes:
    """How many times the state guarded by ``lock`` changed, to wait on.

    The changer calls :meth:`note` with ``lock`` held (a zenoh callback filing a
    message); a waiter reads :attr:`count` *before* testing what it waits for, then
    ``seen = changes.wait(seen, timeout)``: a change made between the test and the wait
    is not missed, and nothing sleeps in a polling loop."""

    def __init__(self, lock: threading.Lock) -> None:
        self._cond = threading.Condition(lock)
        self.count = 0

    def note(self) -> None:
        """One change (call with the lock held): wake every waiter."""
        self.count += 1
        self._cond.notify_all()

    def wait(self, seen: int, timeout: float) -> int:
        """Block until :attr:`count` differs from ``seen`` (at most ``timeout`` s); the
        count now."""
        with self._cond:
            if self.count == seen:
                self._cond.wait(timeout)
            return self.count
