"""Large samples that nobody waits for, put off the caller's thread and out of the way of
the samples that are waited for.

A tile's checkpoint (its region's appearance models: 4 MB at 2,700 people on 2x4 tiles,
23 MB on one tile) goes every ``checkpoint_every`` frames and is read only when a worker
dies. Put like the frame's own messages it held up the whole pipeline: a reliable put
with congestion control BLOCK returns once zenoh has queued it on the link, and a router
forwards each session's samples in order, waiting for the slowest link on the way — so
the ghosts a worker sent next queued behind its checkpoint until the merger's link had
taken every tile's (33 MB at once; on the emulated hosts' 1 Gbit/s links +300 ms on every
tenth frame of 180, docs/PIPELINE.md "Session 25"). A :class:`BulkSender` puts them from
a thread of its own, at zenoh's BACKGROUND priority and, through a router, on a session
of its own (another link at the router, whose waits hold nothing else up).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable

import zenoh

from crowdtrack.net.qos import QoS, declare_publisher

__all__ = ["BULK", "BulkSender"]

#: reliable, BLOCK (nothing lost), BACKGROUND: behind every other priority on a link
BULK = QoS(block=True, priority="BACKGROUND")


class BulkSender:
    """Put ``(key, payload)`` from one background thread, newest first per key.

    Args:
        session: the session to put on (its own, through a router: see the module).
        log: called with a line when a put fails (the sender goes on with the next).
        qos: how the samples travel (default :data:`BULK`).

    Payloads go oldest first. One still waiting when a newer one of the same key comes is
    superseded: only the newer is sent, in its own turn (counted in :attr:`superseded`).
    Use as a context manager; on exit the payloads still waiting are sent (up to
    ``drain_timeout`` s), then the thread stops.
    """

    def __init__(self, session: zenoh.Session, log: Callable[[str], None] = print,
                 qos: QoS = BULK, drain_timeout: float = 30.0) -> None:
        self.session, self.log, self.qos = session, log, qos
        self.drain_timeout = drain_timeout
        self.sent = 0  # payloads put
        self.superseded = 0  # payloads replaced by a newer one of their key before going
        self.failed = 0  # puts zenoh refused
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._waiting: dict[str, bytes] = {}  # key -> its newest payload, oldest first
        self._ready = threading.Condition()
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="bulk", daemon=True)
        self._thread.start()

    def put(self, key: str, payload: bytes) -> bool:
        """Queue ``payload`` on ``key`` and return at once: True when it superseded an
        older one of ``key`` that was still waiting (the caller counts that drop)."""
        with self._ready:
            if self._closing:
                raise RuntimeError("BulkSender.put after close")
            older = self._waiting.pop(key, None) is not None
            self.superseded += older
            self._waiting[key] = payload
            self._ready.notify()
        return older

    def pending(self) -> int:
        """Payloads waiting to be put."""
        with self._ready:
            return len(self._waiting)

    def _run(self) -> None:
        while True:
            with self._ready:
                while not self._waiting and not self._closing:
                    self._ready.wait()
                if not self._waiting:
                    return
                key = next(iter(self._waiting))
                payload = self._waiting.pop(key)
            try:
                pub = self._publishers.get(key)
                if pub is None:
                    pub = self._publishers[key] = declare_publisher(self.session, key, self.qos)
                pub.put(payload)  # zenoh lets go of the GIL while it waits for the link
                self.sent += 1
            except zenoh.ZError as exc:
                self.failed += 1
                self.log(f"{key}: could not put {len(payload)} bytes ({exc}); the next one "
                         "of this key goes as usual")

    def close(self) -> None:
        """Send what waits (up to ``drain_timeout`` s), stop the thread, undeclare."""
        with self._ready:
            self._closing = True
            self._ready.notify()
        self._thread.join(self.drain_timeout)
        if self._thread.is_alive():
            with self._ready:
                left = len(self._waiting)
                self._waiting.clear()
            self.log(f"bulk sender: {left} payload(s) not sent within "
                     f"{self.drain_timeout:g} s at exit")
            return  # the thread is in a put: its publisher goes with the session
        for pub in self._publishers.values():
            with contextlib.suppress(zenoh.ZError):
                pub.undeclare()
        self._publishers.clear()

    def __enter__(self) -> BulkSender:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
