"""The pipeline's bookkeeping of who serves which tile, as plain state machines (no
zenoh, no locks, no clock): the merger's :class:`TileSchedule` (failover, rebalancing,
whose answers count) and the worker's :class:`TileHosting` (the tiles it serves, adopts,
takes over, hands over and lets go). The services feed them what they receive and carry
out what they decide (docs/PIPELINE.md, "Who serves which tile")."""

from crowdtrack.cluster.hosting import Incoming, Listen, TileHosting, Unlisten, left_behind
from crowdtrack.cluster.schedule import Order, Seen, TileSchedule

__all__ = ["Incoming", "Listen", "Order", "Seen", "TileHosting", "TileSchedule", "Unlisten",
           "left_behind"]
