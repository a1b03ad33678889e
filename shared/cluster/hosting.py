"""The tiles a worker serves, and how they come and go: the worker's side of failover
and rebalancing, as a plain state machine (no zenoh, no locks, no clock).

A tile is in one of three places (docs/PIPELINE.md, "Adding a worker"):

- **serving**: the worker tracks it (its value: the tile's tracker, opaque here);
- **pending**: the merger gave it to this worker because its worker died; it is adopted
  at the first frame whose crop is in (:meth:`TileHosting.adoptable`), from the
  merger's last state and the tile's checkpoint;
- **incoming**: the merger moves it here from a busier worker; this worker receives its
  crops, says from which frame (:meth:`TileHosting.ready_due`), and takes it at the
  hand-over frame the States name (:meth:`TileHosting.takes`).

A served tile leaves at a hand-over to another worker (:meth:`TileHosting.releases`,
checkpointed), or without one when the merger gave it away while this worker was
paused or cut off (:meth:`TileHosting.given_away`, :func:`left_behind`). The worker's
service carries out what these return (subscriptions, tokens, checkpoints, trackers).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from crowdtrack.wire.pipeline import Assign, Move

__all__ = ["Incoming", "Listen", "TileHosting", "Unlisten", "left_behind"]


@dataclass(frozen=True)
class Listen:
    """Receive ``tile``'s crops (and, ``checkpoints``, its checkpoints: a tile moving here)."""

    tile: int
    checkpoints: bool = False


@dataclass(frozen=True)
class Unlisten:
    """Stop receiving ``tile``'s crops and forget those held."""

    tile: int


@dataclass
class Incoming:
    """A tile the merger moves to this worker (``assign.source``: from whom)."""

    assign: Assign
    ready_sent: bool = False


@dataclass
class TileHosting:
    """Which tiles worker ``worker`` serves, waits to adopt and waits to take over.

    Args:
        worker: this worker's id (the merger's Assign and Move name it).
        serving: tile -> its tracker, the tiles served from the start.
        log: called with one line per change.
    """

    worker: str
    serving: dict[int, Any] = field(default_factory=dict)
    log: Callable[[str], None] = field(default=lambda _: None, repr=False)
    pending: dict[int, Assign] = field(default_factory=dict)
    incoming: dict[int, Incoming] = field(default_factory=dict)

    @property
    def idle(self) -> bool:
        """Nothing served, nothing coming: a spare."""
        return not (self.serving or self.pending or self.incoming)

    def waited(self) -> list[int]:
        """The tiles whose crops the next frame needs: those served, or (none served
        yet) those coming."""
        return list(self.serving) or [*self.pending, *self.incoming]

    def assigned(self, a: Assign) -> list[Listen | Unlisten]:
        """An Assign from the merger (for this worker or another): what to listen to.

        A tile given to another worker while pending or incoming here is no longer
        waited for; a dead tile given here becomes pending; a tile moving here
        incoming (an Assign repeated by the merger asks for Ready again)."""
        t = a.tile
        if t in self.serving:
            return []
        if a.worker != self.worker:
            if t not in self.pending and t not in self.incoming:
                return []
            self.pending.pop(t, None)
            self.incoming.pop(t, None)
            self.log(f"tile {t} went to worker {a.worker[:8]} instead")
            return [Unlisten(t)]
        if a.source:  # a move here; the merger repeats it until this worker is ready
            if t in self.incoming:
                self.incoming[t].ready_sent = False
                return []
            if t in self.pending:
                return []
            self.incoming[t] = Incoming(a)
            self.log(f"tile {t} moves here from worker {a.source[:8]} (decided after frame "
                     f"{a.frame}): receiving its crops")
            return [Listen(t, checkpoints=True)]
        if t in self.pending:
            return []
        self.incoming.pop(t, None)  # a move that failed: the tile's worker died
        self.pending[t] = a
        self.log(f"tile {t} assigned to this worker after frame {a.frame}")
        return [Listen(t)]

    def ready_due(self, first_crop: Mapping[int, int]) -> list[tuple[int, int]]:
        """``(tile, frame)`` for every tile moving here whose crops are in from
        ``first_crop[tile]`` on and that has not said so yet: send Ready for each."""
        out = []
        for t, inc in self.incoming.items():
            g0 = first_crop.get(t)
            if inc.ready_sent or g0 is None:
                continue
            inc.ready_sent = True
            out.append((t, g0))
            self.log(f"tile {t}: crops received from frame {g0} on; ready to take it")
        return out

    def given_away(self, owners: Iterable[tuple[int, str]], moves: Iterable[Move]) -> list[int]:
        """Served tiles a State's ``owners`` gives to another worker (and does not move
        here): taken while this worker was away; let them go."""
        mine = {m.tile for m in moves if m.worker == self.worker}
        return sorted({t for t, w in owners
                       if t in self.serving and w != self.worker and t not in mine})

    def releases(self, moves: Iterable[Move], frame: int) -> list[Move]:
        """Served tiles a State moves to another worker from a frame <= ``frame``: hand
        them over (checkpoint after the frame before, then stop serving)."""
        return [m for m in moves
                if m.worker != self.worker and m.tile in self.serving and frame >= m.first]

    def takes(self, moves: Iterable[Move], frame: int) -> list[Move]:
        """Tiles a State moves here from a frame <= ``frame``: take them over now."""
        return [m for m in moves
                if m.worker == self.worker and m.tile in self.incoming and frame >= m.first]

    def adoptable(self, has_crop: Callable[[int], bool]) -> list[tuple[int, Assign]]:
        """Pending tiles whose crop of the frame being tracked is in: adopt them."""
        return [(t, a) for t, a in self.pending.items() if has_crop(t)]

    def unserved(self, dead: set[int], moving: set[int]) -> set[int]:
        """Tiles whose hand-offs will not come, for the hand-off wait: tiles no live
        worker declares (``dead``) and tiles given here not adopted yet, less those
        served here and those handed over between live workers (``moving``)."""
        return (set(dead) | set(self.pending)) - set(self.serving) - set(moving)

    def serve(self, t: int, tracker: Any) -> None:
        """``t`` is served from now on (adopted or taken over)."""
        self.serving[t] = tracker
        self.pending.pop(t, None)
        self.incoming.pop(t, None)

    def stop(self, t: int) -> Any:
        """``t`` is no longer served; its tracker."""
        return self.serving.pop(t, None)


def left_behind(states: Iterable[int], prev: int) -> bool:
    """Whether, of the States received (their frames), there is one after ``prev`` but
    not ``prev``'s: the merger merged the frame without this worker (its tiles were given
    away while it was paused or cut off, or the answer came too late)."""
    frames = set(states)
    return prev not in frames and any(g > prev for g in frames)
