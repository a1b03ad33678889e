"""A service's inbox channel: what zenoh's callback threads receive, handed first in
first out to the one thread that serves the stream.

The callbacks only parse (and, for crops, decode: that work stays off the serving
thread) and :meth:`Mailbox.put`; everything a service keeps — buffers by frame, the
tile schedule, hosting — is then read and changed by its serving thread alone, so none
of it needs a lock. The channel is bounded in messages and in bytes: when the serving
thread falls that far behind (a flood), further messages are dropped and counted
(``inbox full``).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

__all__ = ["Mailbox"]


class Mailbox:
    """A bounded FIFO of ``(route, message, nbytes)`` from any thread to one reader.

    Args:
        capacity: messages held at most (more are dropped, counted in ``drops``).
        drops: a :class:`crowdtrack.wire.drops.Drops` to count them in.
        max_bytes: the ``nbytes`` of the messages held, at most.
    """

    def __init__(self, capacity: int, drops, max_bytes: int = 2**62) -> None:
        # a deque under one condition (queue.Queue's own primitives): a put is an append,
        # a get takes every message in two calls. Not queue.SimpleQueue: a merger told to
        # stop (SIGTERM) while it waited for the seeds stayed blocked in its
        # get(timeout=0.005) for good, once in 10 runs of the suite (session 24; the cause
        # not found)
        self._items: deque = deque()
        self._ready = threading.Condition(threading.Lock())
        self.capacity, self.max_bytes = capacity, max_bytes
        self.drops = drops
        self._bytes = 0  # nbytes held

    def put(self, route: str, msg: object, nbytes: int = 0) -> None:
        """File ``msg`` (``nbytes`` of memory) for the reader under ``route`` (which
        handler takes it); never blocks: when full, the message is dropped and counted."""
        with self._ready:
            room = (len(self._items) < self.capacity
                    and self._bytes + nbytes <= self.max_bytes)
            if room:
                self._bytes += nbytes
                self._items.append((route, msg, nbytes))
                self._ready.notify()
        if not room:
            self.drops.drop("inbox full", f"{route}: more than {self.capacity} messages or "
                            f"{self.max_bytes / 1e6:g} MB wait for the service (a flood, or "
                            "the service is stuck)")

    def get(self, timeout: float) -> list[tuple[str, object, int]]:
        """Every message waiting, oldest first; waits up to ``timeout`` s for the first
        (an empty list when none came)."""
        with self._ready:
            if not self._items and timeout > 0:
                self._ready.wait(timeout)
            out = list(self._items)
            self._items.clear()
            nbytes = 0
            for item in out:
                nbytes += item[2]
            self._bytes -= nbytes
        return out

    def pump(self, handle: Callable[[str, object, int], None], timeout: float) -> int:
        """Hand every message waiting (up to ``timeout`` s for the first) to
        ``handle(route, message, nbytes)``, oldest first; how many came."""
        items = self.get(timeout)
        for route, msg, nbytes in items:
            handle(route, msg, nbytes)
        return len(items)

