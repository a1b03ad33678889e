"""The pipeline's bookkeeping of who serves which tile, as plain state machines (no
zenoh, no locks, no clock): the merger's :class:`TileSchedule` (failover, rebalancing,
whose answers count) and the worker's :class:`TileHosting` (the tiles it serves, adopts,
takes over, hands over and lets go). The services feed them what they receive and carry
out what they decide."""

from crowdtrack.cluster.schedule import Order, Seen, TileSchedule

__all__ = ["Order", "Seen", "TileSchedule"]
