"""Quality of service per key, and declaring publishers and subscribers with it.

Per key (docs/PROTOCOL.md explains each choice):

- frames, offline: reliable, BLOCK, priority DATA: nothing is lost; ingest's credit
  window keeps the queues short.
- frames, live (``--realtime``): reliable, DROP, DATA: a slow link or consumer
  drops frames instead of stalling the source.
- seeds: reliable, BLOCK, DATA: the same priority (one queue) as the frames, so the
  seeds put before frame 0 arrive before it.
- tracks, offline: reliable, BLOCK, DATA_HIGH, express: every frame's tracks arrive
  (they are ingest's credit) and overtake queued frames.
- tracks, live: reliable, DROP, DATA_HIGH, express: a slow subscriber never holds up
  the merger.
- the pipeline's per-frame messages (proposals, state, hand-offs, ghosts): reliable,
  BLOCK, DATA_HIGH: every worker waits for them each frame, so they overtake the crops
  queued for later frames (ingest sends up to its credit window ahead) rather than
  wait behind megabytes of them on every link.
"""

from __future__ import annotations

from dataclasses import dataclass

import zenoh

__all__ = [
    "FRAMES_LIVE",
    "FRAMES_OFFLINE",
    "PIPELINE",
    "SEEDS",
    "TRACKS_LIVE",
    "TRACKS_OFFLINE",
    "QoS",
    "declare_publisher",
    "declare_subscriber",
]


@dataclass(frozen=True)
class QoS:
    """How a publisher's samples travel.

    Attributes:
        block: congestion control BLOCK (wait for queue room: nothing lost) or
            DROP (drop when the queue is full: never wait).
        reliable: zenoh reliability RELIABLE (retransmitted on lossy links) or
            BEST_EFFORT.
        priority: a ``zenoh.Priority`` name (``"DATA"``, ``"DATA_HIGH"``, ...);
            samples of one priority keep their order, different ones may overtake.
        express: send at once instead of batching (lower latency, small messages).
    """

    block: bool
    reliable: bool = True
    priority: str = "DATA"
    express: bool = False

    def publisher_kwargs(self) -> dict:
        """Keyword arguments for ``zenoh.Session.declare_publisher``."""
        return {
            "congestion_control": zenoh.CongestionControl.BLOCK if self.block
            else zenoh.CongestionControl.DROP,
            "reliability": zenoh.Reliability.RELIABLE if self.reliable
            else zenoh.Reliability.BEST_EFFORT,
            "priority": getattr(zenoh.Priority, self.priority),
            "express": self.express,
        }


FRAMES_OFFLINE = QoS(block=True)
FRAMES_LIVE = QoS(block=False)
SEEDS = QoS(block=True)
PIPELINE = QoS(block=True, priority="DATA_HIGH")
TRACKS_OFFLINE = QoS(block=True, priority="DATA_HIGH", express=True)
TRACKS_LIVE = QoS(block=False, priority="DATA_HIGH", express=True)


def declare_publisher(session: zenoh.Session, key: str, qos: QoS) -> zenoh.Publisher:
    """A publisher on ``key`` with ``qos`` (declare once, put many; a context manager)."""
    return session.declare_publisher(key, **qos.publisher_kwargs())


def declare_subscriber(session: zenoh.Session, key: str, *, capacity: int = 64,
                       keep_latest: bool = False) -> zenoh.Subscriber:
    """A subscriber on ``key`` whose samples queue in a bounded channel of ``capacity``.

    ``keep_latest=False``: a FIFO; when it is full the network thread waits, which
    pushes back on BLOCK publishers (offline: nothing lost). ``keep_latest=True``:
    a ring that drops the oldest sample (live: memory bounded, stale data dropped).
    Read with ``try_recv()`` / ``recv()``; use as a context manager.
    """
    handler = (zenoh.handlers.RingChannel(capacity) if keep_latest
               else zenoh.handlers.FifoChannel(capacity))
    return session.declare_subscriber(key, handler)
