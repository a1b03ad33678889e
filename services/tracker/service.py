"""The tracker worker: tiles of a stream tracked on their crops, over zenoh.

The arithmetic is :class:`crowdtrack.tracking.tiled.TileTracker`; this module only
moves messages. Per frame ``f`` (docs/PROTOCOL.md, "Pipeline"):

1. wait for the crop of frame ``f`` of every tile served (``frames/<tile>``);
2. from the second frame on: wait for the merger's :class:`State` of the frame tracked
   before (``p``; ``f - 1`` unless live mode skipped frames), apply it to every tile,
   publish each tile's :class:`Handoff` of ``p`` (always, possibly
   empty), wait for the hand-offs carrying the models of the targets entering the
   tiles' regions, admit them;
3. propose every tile's answer and publish it (``proposals/<tile>``).

Messages that do not parse are counted per category, the first of each logged,
and dropped; the worker carries on.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import Counter
from contextlib import ExitStack
from dataclasses import dataclass, field

import numpy as np

from crowdtrack.errors import CrowdtrackError, InputError
from crowdtrack.io.tables import Seeds as SeedTable
from crowdtrack.net import qos
from crowdtrack.net.health import Health
from crowdtrack.net.options import ZenohOptions
from crowdtrack.net.presence import Presence, declare_token
from crowdtrack.net.session import open_session
from crowdtrack.tiling import Grid
from crowdtrack.tracking.config import TrackerConfig
from crowdtrack.tracking.tiled import TileTracker, crop_margin, halo_width, stream_size
from crowdtrack.wire import keys
from crowdtrack.wire.codec import WireError
from crowdtrack.wire.drops import Drops
from crowdtrack.wire.messages import Frame, Seeds, parse
from crowdtrack.wire.pipeline import (
    Assign,
    Handoff,
    Proposals,
    State,
    pack_model,
    unpack_model,
)

__all__ = ["WorkerCounters", "run_worker"]


def _log(text: str) -> None:
    print(f"tracker: {text}", file=sys.stderr, flush=True)


@dataclass
class WorkerCounters:
    """What a worker did and dropped."""

    frames: int = 0
    skipped: int = 0  # frame indices never received whole (live mode drops frames)
    adopted: int = 0  # tiles taken over from a dead worker
    proposals: int = 0
    handoffs_sent: int = 0
    models_sent: int = 0
    dropped: Counter = field(default_factory=Counter)
    seconds_solving: float = 0.0
    last_solve: float = 0.0  # s, the last frame's solve over every tile served
    frame: int = -1  # the last frame proposed
    newest: int = -1  # the newest frame whose crops have arrived
    state: str = "starting"
    targets: dict = field(default_factory=dict)  # tile -> targets in its problem

    def report(self, inbox) -> tuple[str, int, dict]:
        """``(state, frame, counters)`` for the health reports."""
        return (self.state, self.frame, {
            "frames_in": self.frames, "skipped": self.skipped, "proposals": self.proposals,
            "models_sent": self.models_sent, "adopted": self.adopted,
            "solve_s": round(self.seconds_solving, 2),
            "last_solve_ms": round(1e3 * self.last_solve, 1),
            "targets": {str(t): n for t, n in dict(self.targets).items()},
            "dropped": dict(inbox.drops.counts),
            "lag": max(self.newest - self.frame, 0) if self.frame >= 0 else 0})

    def line(self, tiles) -> str:
        drops = ", ".join(f"{n} {k}" for k, n in sorted(self.dropped.items())) or "none"
        return (f"tiles {','.join(map(str, tiles))}: {self.frames} frames ({self.skipped} "
                f"skipped), {self.proposals} "
                f"proposals, {self.models_sent} models handed off, "
                f"{self.seconds_solving:.1f} s solving; dropped: {drops}")


class _Inbox:
    """Samples of the worker's subscriptions, parsed and filed by frame."""

    def __init__(self, stream: str, log) -> None:
        self.stream = stream
        self.frames: dict[tuple[int, int], Frame] = {}
        self.pixels: dict[tuple[int, int], np.ndarray] = {}  # decoded, same keys
        self.states: dict[int, State] = {}
        self.handoffs: dict[int, dict[int, Handoff]] = {}
        self.seeds: Seeds | None = None
        self.drops = Drops(f"{keys.ROOT}/{stream}/...", log)
        self.lock = threading.Lock()  # callbacks run on zenoh's threads
        self.expect: dict[int, tuple] = {}  # tile -> (width, height, crop rect) from frame 0
        self.assigns: list[Assign] = []  # tiles the merger gives this worker
        self.worker = ""

    def take(self, sample, want: type) -> None:
        with self.lock:
            self._take(sample, want)

    def _take(self, sample, want: type) -> None:
        msg = self.drops.accept(bytes(sample.payload), sample.key_expr, self.stream, (want,))
        if msg is None:
            return
        if isinstance(msg, Frame):
            if (msg.tile, msg.frame) in self.frames:
                self.drops.drop("duplicate", f"{sample.key_expr}: frame {msg.frame} again")
                return
            want = self.expect.get(msg.tile)
            if want is not None and (msg.width, msg.height, tuple(msg.rect)) != want:
                self.drops.drop("wrong size", f"{sample.key_expr}: frame {msg.frame} is a "
                                f"{msg.width}x{msg.height} image cut at {tuple(msg.rect)}, "
                                f"this stream's tile is {want}")
                return
            try:  # decode here, on zenoh's thread: a corrupt image is dropped, not fatal
                pixels = msg.pixels()
            except WireError as exc:
                self.drops.drop(exc.category, f"{sample.key_expr}: frame {msg.frame}: {exc}")
                return
            self.frames[(msg.tile, msg.frame)] = msg
            self.pixels[(msg.tile, msg.frame)] = pixels
        elif isinstance(msg, State):
            self.states[msg.frame] = msg
        elif isinstance(msg, Handoff):
            self.handoffs.setdefault(msg.frame, {})[msg.tile] = msg
        elif isinstance(msg, Assign):
            if msg.worker == self.worker:
                self.assigns.append(msg)
        elif isinstance(msg, Seeds) and msg.frame == 0 and self.seeds is None:
            self.seeds = msg  # the stream's first targets; later seeds are births: the
            # merger adds them to the state, and they join the tiles from there

    def newest(self) -> int:
        """The newest frame of which some crop has arrived (-1: none)."""
        with self.lock:
            return max((g for _, g in self.frames), default=-1)

    def first_complete(self, tiles, after: int) -> int | None:
        """The first frame after ``after`` with a crop of every one of ``tiles``."""
        with self.lock:
            have: dict[int, set[int]] = {}
            for t, g in self.frames:
                if g > after:
                    have.setdefault(g, set()).add(t)
        done = [g for g, ts in have.items() if ts >= set(tiles)]
        return min(done) if done else None

    def forget(self, before: int) -> None:
        """Drop crops of frames up to ``before`` and states and hand-offs before it."""
        with self.lock:
            self._forget(before)

    def _forget(self, before: int) -> None:
        self.frames = {k: v for k, v in self.frames.items() if k[1] > before}
        self.pixels = {k: v for k, v in self.pixels.items() if k[1] > before}
        self.states = {k: v for k, v in self.states.items() if k >= before}
        self.handoffs = {k: v for k, v in self.handoffs.items() if k >= before}


def run_worker(stream: str, tiles: list[int], grid_text: str, config: TrackerConfig,
               zenoh: ZenohOptions, *, wait_timeout: float = 120.0, log=_log,
               stop=lambda: False) -> WorkerCounters:
    """Serve ``tiles`` of ``stream`` until ``stop()`` is true or the process is interrupted.

    Args:
        stream: the stream name.
        tiles: the tiles this worker tracks.
        grid_text: the stream's tiling, ``"RxC"`` (as given to ingest and the merger).
        config: the tracker configuration (the same as the merger's).
        zenoh: session options.
        wait_timeout: seconds to wait for the seeds and for each message a frame needs
            before giving up with an error naming what is missing.
    """
    from crowdtrack.tiling import parse_tiles

    keys.check_stream(stream)
    rows, cols = parse_tiles(grid_text)
    for t in tiles:
        if not 0 <= t < rows * cols:
            raise InputError(f"--tile {t}: not one of the {rows}x{cols} grid's tiles "
                             f"0..{rows * cols - 1}")
    if len(set(tiles)) != len(tiles) or not tiles:
        raise InputError(f"--tile: give each tile once, at least one ({tiles})")
    counters = WorkerCounters()
    inbox = _Inbox(stream, log)
    with ExitStack() as stack:
        session = stack.enter_context(open_session(zenoh))
        worker = str(session.zid())
        inbox.worker = worker
        links = _Links(session, stack, stream, worker, inbox)
        for t in tiles:
            links.listen(t)
        stack.enter_context(session.declare_subscriber(keys.state(stream),
                                                       lambda s: inbox.take(s, State)))
        stack.enter_context(session.declare_subscriber(keys.handoff_any(stream),
                                                       lambda s: inbox.take(s, Handoff)))
        stack.enter_context(session.declare_subscriber(keys.seeds(stream),
                                                       lambda s: inbox.take(s, Seeds)))
        stack.enter_context(session.declare_subscriber(keys.assign(stream),
                                                       lambda s: inbox.take(s, Assign)))
        links.tiles_live = stack.enter_context(Presence(session, keys.tile_alive_any(stream)))
        mergers = stack.enter_context(Presence(session, keys.alive_any(stream, "merger")))
        resend = _Resender(mergers, links.props)
        for t in tiles:
            links.announce(t)
        log(f"stream {stream}: serving tiles {','.join(map(str, tiles))} of {grid_text} "
            f"(worker {worker})")
        stack.enter_context(Health(session, stream, "tracker", worker,
                                   lambda: counters.report(inbox)))
        try:
            counters.state = "waiting"
            _serve(session, stream, tiles, (rows, cols), config, inbox, links, counters,
                   wait_timeout, worker, log, stop, resend)
        except KeyboardInterrupt:
            pass
        finally:
            counters.dropped.update(inbox.drops.counts)
            log(counters.line(sorted(links.props)))
    return counters


class _Links:
    """A worker's per-tile declarations: frames subscriber, proposals, hand-off and
    checkpoint publishers, liveliness token — made at start or when a tile is adopted."""

    def __init__(self, session, stack: ExitStack, stream: str, worker: str, inbox) -> None:
        self.session, self.stack, self.stream, self.worker = session, stack, stream, worker
        self.inbox = inbox
        self.props: dict[int, object] = {}
        self.hands: dict[int, object] = {}
        self.ckpts: dict[int, object] = {}
        self.tiles_live: Presence | None = None

    def listen(self, t: int) -> None:
        """Subscribe to the tile's frames and declare its publishers."""
        if t in self.props:
            return
        s, st = self.session, self.stream
        self.stack.enter_context(s.declare_subscriber(keys.frames(st, t),
                                                      lambda x: self.inbox.take(x, Frame)))
        self.props[t] = self.stack.enter_context(qos.declare_publisher(
            s, keys.proposals(st, t), qos.SEEDS))
        self.hands[t] = self.stack.enter_context(qos.declare_publisher(
            s, keys.handoff(st, t), qos.SEEDS))
        self.ckpts[t] = self.stack.enter_context(qos.declare_publisher(
            s, keys.checkpoint(st, t), qos.SEEDS))

    def announce(self, t: int) -> None:
        """Tell the merger this worker serves ``t`` (its liveliness token)."""
        self.stack.enter_context(declare_token(self.session,
                                               keys.tile_alive(self.stream, t, self.worker)))

    def dead_tiles(self, tiles: int) -> set[int]:
        """Tiles of the grid no live worker serves."""
        live = {int(k.split("/")[-2]) for k in self.tiles_live.keys()}  # noqa: SIM118
        return set(range(tiles)) - live


class _Resender:
    """The last proposals of every tile served, sent again when a new merger appears (a
    restarted merger resumes from its checkpoint and needs the answers it missed)."""

    def __init__(self, mergers: Presence, publishers: dict) -> None:
        self.mergers, self.publishers = mergers, publishers
        self.last: dict[int, bytes] = {}
        self.known = mergers.keys()
        self.resent = 0

    def sent(self, tile: int, payload: bytes) -> None:
        self.last[tile] = payload

    def __call__(self) -> None:
        now = self.mergers.keys()
        if now - self.known and self.last:
            for t, payload in self.last.items():
                self.publishers[t].put(payload)
            self.resent += 1
        self.known = now


def _wait(condition, what: str, timeout: float, stop) -> bool:
    """Poll ``condition`` until true; False if ``stop()``; CrowdtrackError on timeout."""
    deadline = time.monotonic() + timeout
    while not condition():
        if stop():
            return False
        if time.monotonic() > deadline:
            raise CrowdtrackError(f"no {what} within {timeout:g} s; is the pipeline running "
                                  "(ingest, merger, the other workers)?")
        time.sleep(0.0005)
    return True


def _seed_table(msg: Seeds) -> SeedTable:
    return SeedTable(ids=msg.ids, xy=np.stack([msg.x, msg.y], axis=1),
                     wh=np.stack([msg.w, msg.h], axis=1))


def _serve(session, stream, tiles, grid_rc, config, inbox: _Inbox, links: _Links, counters,
           wait_timeout, worker, log, stop, resend) -> None:
    def query_seeds() -> bool:
        if inbox.seeds is None:
            for reply in session.get(keys.seeds(stream), timeout=0.5):
                if reply.ok is not None:
                    inbox.take(reply.ok, Seeds)
        return inbox.seeds is not None

    # frame 0 and the seeds (from the put before frame 0, or the ingest's queryable)
    if not _wait(lambda: all((t, 0) in inbox.frames for t in tiles), "frame 0",
                 wait_timeout, stop):
        return
    if not _wait(query_seeds, f"seeds on {keys.seeds(stream)}", wait_timeout, stop):
        return
    seeds = _seed_table(inbox.seeds)
    first = inbox.frames[(tiles[0], 0)]
    grid = Grid(first.width, first.height, *grid_rc)
    size = stream_size(seeds)
    halo = halo_width(config, size)
    need = crop_margin(config, size, halo)
    trackers = {}
    for t in tiles:
        fr = inbox.frames[(t, 0)]
        if tuple(fr.grid) != grid_rc:
            raise InputError(f"frames of tile {t} are cut for a {fr.grid[0]}x{fr.grid[1]} grid, "
                             f"this worker was started for {grid_rc[0]}x{grid_rc[1]}: give "
                             "ingest, merger and workers the same --tiles")
        if fr.margin < need:
            raise InputError(f"frames of tile {t} carry a {fr.margin} px margin; this "
                             f"configuration needs {need} px (halo {halo:.0f} px + search "
                             f"window): start ingest with --margin {need}")
        trackers[t] = TileTracker(t, grid, config, seeds, inbox.pixels[(t, 0)], tuple(fr.origin),
                                  size, halo)
        with inbox.lock:
            inbox.expect[t] = (fr.width, fr.height, tuple(fr.rect))
    counters.state = "running"
    log(f"{len(seeds.ids)} seeds; halo {halo:.0f} px; targets per tile "
        + ", ".join(f"{t}: {len(trackers[t].ids)}" for t in tiles))
    ctx = _Context(stream, grid, grid_rc, config, size, halo, trackers, inbox, links,
                   counters, wait_timeout, worker, stop, resend, log)
    prev = 0
    while not stop():
        ctx.take_assignments()
        f = _next_frame(inbox, list(trackers), prev, stop)
        if f is None or not _frame(ctx, f, prev):
            return
        counters.frames += 1
        counters.skipped += f - prev - 1
        counters.frame = f
        counters.newest = inbox.newest()
        counters.targets = {t: len(tt.ids) for t, tt in trackers.items()}
        inbox.forget(f)
        prev = f


@dataclass
class _Context:
    """What a worker's frame loop works with."""

    stream: str
    grid: Grid
    grid_rc: tuple[int, int]
    config: TrackerConfig
    size: float
    halo: float
    trackers: dict
    inbox: _Inbox
    links: _Links
    counters: WorkerCounters
    wait_timeout: float
    worker: str
    stop: object
    resend: _Resender
    log: object
    checkpoint_every: int = 10
    pending: dict = field(default_factory=dict)  # tile -> Assign, not adopted yet

    def take_assignments(self) -> None:
        """Tiles the merger gave this worker: listen to their frames now, adopt them when
        a crop of the frame being tracked is in (see :func:`_adopt`)."""
        with self.inbox.lock:
            new, self.inbox.assigns = self.inbox.assigns, []
        for a in new:
            if a.tile in self.trackers or a.tile in self.pending:
                continue
            self.links.listen(a.tile)
            self.pending[a.tile] = a
            self.log(f"tile {a.tile} assigned to this worker after frame {a.frame}")


def _next_frame(inbox: _Inbox, tiles, prev: int, stop) -> int | None:
    """The first frame after ``prev`` whose crops of every tile served are in (live mode
    skips frames: ingest drops them whole); None when stopped."""
    while not stop():
        g = inbox.first_complete(tiles, prev)
        if g is not None:
            return g
        time.sleep(0.0005)
    return None


def _adopt(ctx: _Context, f: int, st) -> None:
    """Take over the pending tiles whose crop of frame ``f`` is in: state from the merger's
    last ``st``, models from the tile's checkpoint (the others learnt from the crop)."""
    for t, a in list(ctx.pending.items()):
        fr = ctx.inbox.frames.get((t, f))
        if fr is None or st is None:
            continue
        ck = None
        if a.checkpoint:
            try:
                h = parse(a.checkpoint, expect=Handoff)
                ck = (h.ids, unpack_model(h.model) if h.model is not None else None)
            except WireError as exc:
                ctx.inbox.drops.drop(exc.category, f"checkpoint of tile {t}: {exc}")
        tt = TileTracker.resume(t, ctx.grid, ctx.config, st, ctx.inbox.pixels[(t, f)],
                                tuple(fr.origin), ctx.size, ctx.halo, ck)
        ctx.trackers[t] = tt
        with ctx.inbox.lock:
            ctx.inbox.expect[t] = (fr.width, fr.height, tuple(fr.rect))
        ctx.links.announce(t)
        del ctx.pending[t]
        ctx.counters.adopted += 1
        ctx.log(f"frame {f}: took over tile {t} ({len(tt.ids)} targets, {tt.restored} models "
                "from its checkpoint)")


def _frame(ctx: _Context, f: int, prev: int) -> bool:
    """Track frame ``f`` (the last one tracked was ``prev``) on every tile served; False
    when stopped while waiting."""
    inbox, trackers, counters, stream = ctx.inbox, ctx.trackers, ctx.counters, ctx.stream
    st = None
    if prev >= 1:
        def state_in() -> bool:
            ctx.resend()  # a new merger (restarted) gets the answers again
            return prev in inbox.states

        if not _wait(state_in, f"state of frame {prev} from the merger", ctx.wait_timeout,
                     ctx.stop):
            return False
        st = inbox.states[prev].dynamics()
        for t, tt in trackers.items():
            ids, model = tt.handoff(tt.apply(st))
            ctx.links.hands[t].put(Handoff(stream=stream, frame=prev, tile=t, ids=ids,
                                           model=pack_model(model) if model is not None
                                           else None).encode())
            counters.handoffs_sent += 1
            counters.models_sent += len(ids)
        want = set()
        for tt in trackers.values():
            want.update(int(i) for i in tt.needs_models(st))
        dead = ctx.links.dead_tiles(ctx.grid.tiles) - set(trackers) - set(ctx.pending)

        def have() -> bool:
            got = set()
            with inbox.lock:
                for h in inbox.handoffs.get(prev, {}).values():
                    got.update(int(i) for i in h.ids)
            return want <= got

        # a dead tile's worker sends nothing: wait briefly, then learn those from the crop
        relearn = False
        if want and dead:
            relearn = not _wait_until(have, 2.0, ctx.stop)
        elif want and not _wait(have, f"models of entering targets {sorted(want)[:5]} after "
                                f"frame {prev}", ctx.wait_timeout, ctx.stop):
            return False
        with inbox.lock:
            received = list(inbox.handoffs.get(prev, {}).values())
        offers = [(h.ids, unpack_model(h.model) if h.model is not None else None)
                  for h in received]
        for tt in trackers.values():
            tt.admit(st, offers, relearn=relearn)
        if ctx.checkpoint_every and prev % ctx.checkpoint_every == 0:
            for t, tt in trackers.items():  # the region's models, for a worker taking over
                ids, model = tt.handoff(tt.ids)
                ctx.links.ckpts[t].put(Handoff(stream=stream, frame=prev, tile=t, ids=ids,
                                               model=pack_model(model) if model is not None
                                               else None).encode())
    _adopt(ctx, f, st)
    counters.last_solve = 0.0
    for t, tt in trackers.items():
        fr = inbox.frames[(t, f)]
        t0 = time.perf_counter()
        ans = tt.propose(inbox.pixels[(t, f)], tuple(fr.origin), f)
        dt = time.perf_counter() - t0
        counters.seconds_solving += dt
        counters.last_solve += dt
        payload = Proposals(
            stream=stream, frame=f, tile=t, ts=fr.ts, frame_published=fr.published,
            width=ctx.grid.width, height=ctx.grid.height, grid=ctx.grid_rc, worker=ctx.worker,
            ids=ans.ids, pos=ans.pos, score=ans.score, iterations=ans.iterations,
            seconds=dt, targets=ans.targets, border=ans.border, sizes=ans.sizes,
            cand_pos=ans.cand_pos, cand_cost=ans.cand_cost, cand_score=ans.cand_score,
            peak_xy=ans.peaks.xy, peak_strength=ans.peaks.strength,
        ).encode()
        ctx.links.props[t].put(payload)
        ctx.resend.sent(t, payload)
        counters.proposals += 1
    return True


def _wait_until(condition, timeout: float, stop) -> bool:
    """Poll ``condition`` up to ``timeout`` s; its last value (False when stopped)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if stop() or time.monotonic() > deadline:
            return False
        time.sleep(0.0005)
    return True
