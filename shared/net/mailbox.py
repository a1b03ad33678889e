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

import queue
import threading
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
        # a C queue (one call a put or get: the serving thread takes thousands a second);
        # its bounds are kept here, under the lock
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.capacity, self.max_bytes = capacity, max_bytes
        self.drops = drops
        self._held = 0  # messages held
        self._bytes = 0  # nbytes held
        self._lock = threading.Lock()  # guards both: put and get run on other threads

    def put(self, route: str, msg: object, nbytes: int = 0) -> None:
        """File ``msg`` (``nbytes`` of memory) for the reader under ``route`` (which
        handler takes it); never blocks: when full, the message is dropped and counted."""
        with self._lock:
            room = self._held < self.capacity and self._bytes + nbytes <= self.max_bytes
            if room:
                self._held += 1
                self._bytes += nbytes
                self._q.put((route, msg, nbytes))
        if not room:
            self.drops.drop("inbox full", f"{route}: more than {self.capacity} messages or "
                            f"{self.max_bytes / 1e6:g} MB wait for the service (a flood, or "
                            "the service is stuck)")

    def get(self, timeout: float) -> list[tuple[str, object, int]]:
        """Every message waiting, oldest first; waits up to ``timeout`` s for the first
        (an empty list when none came)."""
        q = self._q
        try:
            out = [q.get(timeout=timeout) if timeout > 0 else q.get_nowait()]
        except queue.Empty:
            return []
        take, add = q.get_nowait, out.append
        for _ in range(q.qsize()):  # put only adds: all of them are there
            add(take())
        nbytes = 0
        for item in out:
            nbytes += item[2]
        with self._lock:
            self._held -= len(out)
            self._bytes -= nbytes
        return out

    def pump(self, handle: Callable[[str, object, int], None], timeout: float) -> int:
        """Hand every message waiting (up to ``timeout`` s for the first) to
        ``handle(route, message, nbytes)``, oldest first; how many came."""
        items = self.get(timeout)
        for route, msg, nbytes in items:
            handle(route, msg, nbytes)
        return len(items)

