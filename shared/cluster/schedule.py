"""Which worker answers which tile, frame by frame: the merger's side of failover and
rebalancing, as a plain state machine (no zenoh, no locks, no clock).

The merger's service feeds a :class:`TileSchedule` what it sees (:class:`Seen`: the
tiles' liveliness tokens and the live workers; :class:`Ready` messages; the time) and
carries out what it returns (:class:`Order`: an Assign to publish). The rules
(docs/PIPELINE.md, "Adding a worker"; docs/LIFECYCLE.md):

- **Failover.** A tile nobody serves goes to the live worker (spares included) with
  the fewest tiles; the order is repeated every ``resend`` s while the tile is
  uncovered, and goes to another worker at once if the chosen one dies. Until someone
  serves it the merger does not wait for it (its targets coast).
- **Rebalancing.** While every tile is served and nothing moves, if the busiest worker
  serves two tiles more than the least loaded one, one tile moves: an order naming the
  ``source``; the new worker answers Ready with the first frame of the tile's crops it
  holds; the hand-over frame is ``F = max(that + 1, last merged + 2)``, listed in every
  State from the next one on (:meth:`TileSchedule.moves`), so the source reads it in the
  State it applies before frame F whatever the timing. One move at a time.
- **Whose answers count** (:meth:`TileSchedule.accepts`): the source of a move answers
  the frames before the hand-over, the new worker the others; a tile given to a worker
  (failover, a completed move) only from that worker, so a worker it was taken from
  while paused or cut off, that comes back and declares it again, neither counts nor
  is waited for (it lets the tile go on the next State's ``owners``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

__all__ = ["Order", "Seen", "TileSchedule"]


@dataclass(frozen=True)
class Seen:
    """What the merger sees of the workers now.

    Attributes:
        tokens: ``(tile, worker)`` for every tile liveliness token (a worker serving it).
        workers: every worker whose process token is alive (spares included).
    """

    tokens: frozenset[tuple[int, str]] = frozenset()
    workers: frozenset[str] = frozenset()

    @classmethod
    def of(cls, tokens: Iterable[tuple[int, str]] = (), workers: Iterable[str] = ()) -> Seen:
        return cls(frozenset((int(t), str(w)) for t, w in tokens), frozenset(workers))


@dataclass(frozen=True)
class Order:
    """An Assign to publish: ``tile`` goes to ``worker`` after frame ``frame``; ``source``
    names the worker it moves from (rebalancing; empty: the tile has no worker)."""

    tile: int
    worker: str
    frame: int
    source: str = ""


@dataclass
class _Move:
    """A tile moving from ``source`` to ``target``; ``first``: the hand-over frame, fixed
    once the target is ready; ``sent``/``since``: when the order was last sent / decided."""

    source: str
    target: str
    first: int | None = None
    sent: float = 0.0
    since: float = 0.0


@dataclass
class TileSchedule:
    """The merger's tile schedule for a grid of ``tiles`` tiles.

    Args:
        tiles: how many tiles the grid has.
        move_timeout: s a tile moving to a worker waits for its Ready before the move is
            given up.
        resend: s between two sends of the same order.
        log: called with one line per decision.
    """

    tiles: int
    move_timeout: float = 30.0
    resend: float = 1.0
    log: Callable[[str], None] = field(default=lambda _: None, repr=False)
    failovers: int = 0  # tiles given to another worker (theirs died)
    rebalanced: int = 0  # tiles moved to a less loaded worker
    _sent: dict[int, tuple[str, float]] = field(default_factory=dict, repr=False)
    _moves: dict[int, _Move] = field(default_factory=dict, repr=False)
    _owner: dict[int, tuple[int, str]] = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ who is there

    def holders(self, seen: Seen) -> dict[int, set[str]]:
        """Tile -> the workers serving it (normally one): its tokens, less the workers a
        tile was taken from (failover, a completed move) other than the one it moves to."""
        moving = {t: m.target for t, m in self._moves.items()}
        out: dict[int, set[str]] = {}
        for t, w in seen.tokens:
            owner = self._owner.get(t)
            if owner is not None and w != owner[1] and moving.get(t) != w:
                continue
            out.setdefault(t, set()).add(w)
        return out

    def alive(self, seen: Seen, holders: dict[int, set[str]] | None = None) -> set[str]:
        """Every live worker: a process token or a tile it serves."""
        holders = self.holders(seen) if holders is None else holders
        return {w for ws in holders.values() for w in ws} | set(seen.workers)

    def owners(self) -> tuple[tuple[int, str], ...]:
        """``(tile, worker)`` of the tiles given to a worker after the start (for State)."""
        return tuple((t, w) for t, (_, w) in sorted(self._owner.items()))

    def moves(self) -> tuple[tuple[int, int, str], ...]:
        """``(tile, hand-over frame, new worker)`` of the scheduled moves (for State)."""
        return tuple((t, m.first, m.target) for t, m in sorted(self._moves.items())
                     if m.first is not None)

    # ------------------------------------------------------------------ answers

    def accepts(self, frame: int, tile: int, worker: str) -> bool:
        """Whether ``worker``'s answer for ``tile`` at ``frame`` counts."""
        m = self._moves.get(tile)
        if m is not None:
            return worker == (m.target if m.first is not None and frame >= m.first
                              else m.source)
        owner = self._owner.get(tile)
        if owner is not None and frame >= owner[0]:
            return worker == owner[1]
        return True

    def expected(self, frames: Iterable[int], seen: Seen) -> dict[int, set[int]]:
        """Frame -> the tiles whose answers the merger waits for: those served, and a
        moving tile's from the worker that answers that frame while it is alive."""
        holders = self.holders(seen)
        alive = self.alive(seen, holders)
        out = {}
        for g in frames:
            e = set(holders)
            for t, m in self._moves.items():
                if m.first is None:
                    continue
                if (m.target if g >= m.first else m.source) in alive:
                    e.add(t)
                else:
                    e.discard(t)
            out[g] = e
        return out

    # ------------------------------------------------------------------ decisions

    def restore(self, moves: Iterable[tuple[int, int, str]], last: int, seen: Seen,
                now: float) -> None:
        """Moves listed in the State a restarted merger resumes from (``(tile, first,
        worker)``): the source is the tile's other holder."""
        holders = self.holders(seen)
        for t, first, worker in moves:
            src = sorted(holders.get(t, set()) - {worker})
            self._moves[t] = _Move(source=src[0] if src else "", target=worker,
                                   first=first, since=now)

    def ready(self, tile: int, worker: str, frame: int, last: int) -> int | None:
        """``worker`` holds ``tile``'s crops from ``frame`` on (a Ready message), ``last``
        merged: the hand-over frame now fixed, or None (not a move waiting for it)."""
        m = self._moves.get(tile)
        if m is None or m.target != worker or m.first is not None:
            return None
        m.first = max(frame + 1, last + 2)
        self.log(f"tile {tile}: worker {worker[:8]} holds its crops from frame {frame}; "
                 f"hand-over at frame {m.first} (after frame {last})")
        return m.first

    def tick(self, last: int, seen: Seen, now: float) -> list[Order]:
        """After frame ``last`` was merged, at time ``now`` (s): follow the moves in
        flight, give every uncovered tile to a worker, or else rebalance; the orders to
        send."""
        holders = self.holders(seen)
        alive = self.alive(seen, holders)
        orders = self._follow(last, holders, alive, now)
        covered = set(holders) | {t for t, m in self._moves.items()
                                  if m.first is not None and m.target in alive}
        dead = [t for t in range(self.tiles) if t not in covered]
        for t in [t for t in self._sent if t in holders]:
            del self._sent[t]
        if dead:
            orders += self._assign(dead, last, holders, alive, now)
        elif not self._moves and not self._sent:
            orders += self._rebalance(last, holders, alive, now)
        return orders

    def _load(self, holders, alive) -> dict[str, int]:
        load = {w: 0 for w in alive}
        for ws in holders.values():
            for w in ws:
                if w in load:
                    load[w] += 1
        for m in self._moves.values():  # a tile being handed over counts at its new worker
            if m.first is not None and m.target in load and m.source in load:
                load[m.target] += 1
                load[m.source] -= 1
        return load

    def _follow(self, last: int, holders, alive, now: float) -> list[Order]:
        """Moves in flight: re-send, complete, or give up (a worker died, or silent)."""
        orders = []
        for t, m in list(self._moves.items()):
            why = None
            if m.first is None:
                if m.target not in alive:
                    why = f"worker {m.target[:8]} is gone"
                elif m.source not in holders.get(t, set()):
                    why = f"worker {m.source[:8]} no longer serves it"
                elif now - m.since > self.move_timeout:
                    why = f"worker {m.target[:8]} not ready after {self.move_timeout:g} s"
                elif now - m.sent >= self.resend:
                    orders.append(self._order(t, m, last, now))
            elif m.target not in alive:
                why = f"worker {m.target[:8]} is gone"
                if last >= m.first - 1:  # the source read the move: the tile fails over
                    why += f" after State({m.first - 1}); the tile fails over"
            elif m.target in holders.get(t, set()) and last >= m.first:
                del self._moves[t]
                self._owner[t] = (m.first, m.target)
                self.log(f"tile {t} moved to worker {m.target[:8]}: it answered from frame "
                         f"{m.first}")
                continue
            if why is not None:
                del self._moves[t]
                self.log(f"move of tile {t} to worker {m.target[:8]} given up: {why}")
        return orders

    def _order(self, t: int, m: _Move, last: int, now: float) -> Order:
        m.sent = now
        return Order(tile=t, worker=m.target, frame=last, source=m.source)

    def _assign(self, dead, last: int, holders, alive, now: float) -> list[Order]:
        """Give every uncovered tile to the least loaded live worker."""
        if not alive:
            return []
        orders = []
        load = self._load(holders, alive)
        for t in dead:
            prev = self._sent.get(t)
            if prev is not None and prev[0] in alive and now - prev[1] < self.resend:
                continue
            again = prev is not None and prev[0] in alive
            w = prev[0] if again else min(load, key=lambda k: (load[k], k))
            self._owner[t] = (last + 1, w)
            orders.append(Order(tile=t, worker=w, frame=last))
            if prev is None:
                self.failovers += 1
            if not again:
                self.log(f"tile {t} has no worker: assigned to {w[:8]} after frame {last}"
                         + (f"; {prev[0][:8]} is gone" if prev is not None else ""))
            self._sent[t] = (w, now)
            load[w] += 1
        return orders

    def _rebalance(self, last: int, holders, alive, now: float) -> list[Order]:
        """Every tile served, nothing moving: one tile of the busiest worker to the least
        loaded one if they differ by two tiles or more."""
        if len(alive) < 2 or any(len(ws) > 1 for ws in holders.values()):
            return []
        load = self._load(holders, alive)
        busiest = max(load, key=lambda w: (load[w], w))
        idlest = min(load, key=lambda w: (load[w], w))
        if load[busiest] - load[idlest] < 2:
            return []
        t = max(t for t, ws in holders.items() if busiest in ws)
        m = self._moves[t] = _Move(source=busiest, target=idlest, since=now)
        self.rebalanced += 1
        self.log(f"rebalancing after frame {last}: tile {t} moves from worker {busiest[:8]} "
                 f"({load[busiest]} tiles) to worker {idlest[:8]} ({load[idlest]} tiles)")
        return [self._order(t, m, last, now)]
