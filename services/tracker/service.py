"""The tracker worker: tiles of a stream tracked on their crops, over zenoh.

The arithmetic is :class:`crowdtrack.tracking.tiled.TileTracker`; this module only
moves messages. Per frame ``f`` (docs/PROTOCOL.md, "Pipeline"):

1. wait for the crop of frame ``f`` of every tile served (``frames/<tile>``);
2. from the second frame on: wait for the merger's :class:`State` of the frame tracked
   before (``p``; ``f - 1`` unless live mode skipped frames), apply it to every tile,
   publish each tile's :class:`Handoff` of ``p`` when targets cross from it into
   another tile (the models of those), wait for the hand-offs carrying the models of
   the targets entering the tiles' regions (the state says which), admit them;
3. propose every tile's answer and publish it (``proposals/<tile>``).

Tiles change hands (docs/PIPELINE.md, "Adding a worker"): a tile whose worker died is
adopted at the first crop received (:func:`_adopt`); a tile the merger moves here from a
busier worker is taken at the hand-over frame the State names (:func:`_take`), and one
moved away is checkpointed and released after the frame before it (:func:`_release`). A
worker started without tiles is a spare: it waits for the merger to give it one.

Messages that do not parse are counted per category, the first of each logged,
and dropped; the worker carries on.
"""

from __future__ import annotations

import functools
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass, field

import numpy as np

from crowdtrack.cluster.hosting import Listen, TileHosting, left_behind
from crowdtrack.errors import CrowdtrackError, InputError
from crowdtrack.io.tables import Seeds as SeedTable
from crowdtrack.net import qos
from crowdtrack.net.bulk import BulkSender
from crowdtrack.net.health import Health
from crowdtrack.net.mailbox import Mailbox
from crowdtrack.net.options import ZenohOptions
from crowdtrack.net.presence import Presence, declare_token
from crowdtrack.net.session import open_session, session_mode
from crowdtrack.tiling import Grid, Tiling
from crowdtrack.tracking.camera import window_anchor
from crowdtrack.tracking.config import PipelineConfig, TrackerConfig
from crowdtrack.tracking.tiled import (
    TileTracker,
    crop_margin,
    halo_width,
    model_check,
    neighbours,
    stream_size,
)
from crowdtrack.wire import keys
from crowdtrack.wire.codec import WireError
from crowdtrack.wire.drops import Drops
from crowdtrack.wire.messages import Frame, Seeds, parse
from crowdtrack.wire.pipeline import (
    Assign,
    Ghosts,
    Handoff,
    Proposals,
    Ready,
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
    taken: int = 0  # tiles moved here from a busier worker (rebalancing)
    released: int = 0  # tiles moved from here to another worker
    proposals: int = 0
    handoffs_sent: int = 0
    models_sent: int = 0
    dropped: Counter = field(default_factory=Counter)
    seconds_solving: float = 0.0
    last_solve: float = 0.0  # s, the last frame's solve over every tile served
    ghost_wait: float = 0.0  # s waited for the neighbours' ghosts, in all
    ghosts_missing: int = 0  # replicas solved without their owner's ghost (fixed)
    responded_ahead: int = 0  # targets responded on before the state came (respond_ahead)
    ahead_taken: int = 0  # of them, responses the searches took
    frame: int = -1  # the last frame proposed
    newest: int = -1  # the newest frame whose crops have arrived
    state: str = "starting"
    targets: dict = field(default_factory=dict)  # tile -> targets in its problem

    def report(self, inbox) -> tuple[str, int, dict]:
        """``(state, frame, counters)`` for the health reports."""
        return (self.state, self.frame, {
            "frames_in": self.frames, "skipped": self.skipped, "proposals": self.proposals,
            "models_sent": self.models_sent, "adopted": self.adopted,
            "taken": self.taken, "released": self.released,
            "solve_s": round(self.seconds_solving, 2),
            "ghost_wait_s": round(self.ghost_wait, 2), "ghosts_missing": self.ghosts_missing,
            "responded_ahead": self.responded_ahead, "ahead_taken": self.ahead_taken,
            "last_solve_ms": round(1e3 * self.last_solve, 1),
            "targets": {str(t): n for t, n in dict(self.targets).items()},
            "dropped": dict(inbox.drops.counts),
            "lag": max(self.newest - self.frame, 0) if self.frame >= 0 else 0})

    def line(self, tiles) -> str:
        drops = ", ".join(f"{n} {k}" for k, n in sorted(self.dropped.items())) or "none"
        return (f"tiles {','.join(map(str, tiles))}: {self.frames} frames ({self.skipped} "
                f"skipped), {self.proposals} "
                f"proposals, {self.models_sent} models handed off, "
                f"{self.seconds_solving:.1f} s solving, {self.ghost_wait:.1f} s waiting for "
                f"neighbours' ghosts ({self.ghosts_missing} replicas without), "
                f"{self.responded_ahead} responded ahead of the state ({self.ahead_taken} "
                f"taken); dropped: {drops}")


class _Inbox:
    """Samples of the worker's subscriptions: parsed and decoded on zenoh's threads
    (:meth:`callback`), filed by frame by the serving thread alone (:meth:`pump`)."""

    def __init__(self, stream: str, log, grid_rc: tuple[int, int] = (1, 1),
                 limits: PipelineConfig | None = None) -> None:
        self.stream = stream
        self.grid_rc = tuple(grid_rc)
        self.tiles = grid_rc[0] * grid_rc[1]
        self.limits = limits or PipelineConfig()
        self.done = -1  # the last frame tracked: the windows' start
        self.newest_state = -1  # the newest State taken (a spare's windows start there)
        self.model_check = None  # (ids, model state) -> problem or None, once models exist
        self.frames: dict[tuple[int, int], Frame] = {}
        self.pixels: dict[tuple[int, int], np.ndarray] = {}  # decoded, same keys
        # frame -> tile -> the tile's part of the merger's state (None: a whole state)
        self.states: dict[int, dict[int | None, State]] = {}
        self.handoffs: dict[int, dict[int, Handoff]] = {}
        self.ghosts: dict[int, dict[int, Ghosts]] = {}  # frame -> tile -> its ghosts
        self.seeds: Seeds | None = None
        self.drops = Drops(f"{keys.ROOT}/{stream}/...", log,
                           max_bytes=int(self.limits.max_message_mb * 1e6))
        # callbacks parse and decode, the serving thread files (nothing here is locked)
        self.mailbox = Mailbox(_MAILBOX, self.drops, _MAILBOX_BYTES)
        self.expect: dict[int, tuple] = {}  # tile -> (width, height, crop rect) from frame 0
        self.assigns: list[Assign] = []  # tiles the merger gives (to this worker or others)
        self.first_crop: dict[int, int] = {}  # tile -> first frame of its crops received
        self.listening: set[int] = set()  # tiles whose crops this worker subscribes to
        self.checkpoints: dict[int, Handoff] = {}  # tile -> newest checkpoint (tiles taken)
        self.alternates: dict[tuple[int, int], list] = {}  # other images' crops, pre-seeds

    def callback(self, want: type):
        """A zenoh subscriber callback: parse the sample, refuse what does not fit this
        stream (:meth:`foreign`) and decode a crop (a 2 MB crop takes milliseconds: off
        the serving thread), then hand it to the serving thread (:meth:`pump`)."""
        def receive(sample) -> None:
            item = self._receive(sample, want)
            if item is not None:
                pixels = item[1]
                self.mailbox.put(str(sample.key_expr), item,
                                 len(sample.payload) + (pixels.nbytes if pixels is not None
                                                        else 0))
        return receive

    def _receive(self, sample, want: type):
        """``(message, pixels or None, the model check it passed)``, or None (dropped)."""
        msg = self.drops.accept(sample.payload, sample.key_expr, self.stream, (want,))
        if msg is None:
            return None
        check = self.model_check
        problem = self.foreign(msg)
        if problem is not None:
            self.drops.drop(problem[0], f"{sample.key_expr}: {problem[1]}")
            return None
        pixels = None
        if isinstance(msg, Frame):
            try:  # a corrupt image is dropped, not fatal
                pixels = msg.pixels()
            except WireError as exc:
                self.drops.drop(exc.category, f"{sample.key_expr}: frame {msg.frame}: {exc}")
                return None
        return msg, pixels, check

    def take(self, sample, want: type) -> None:
        """Parse and file ``sample`` on the serving thread (a query's reply)."""
        item = self._receive(sample, want)
        if item is not None:
            self._take(str(sample.key_expr), item, 0)

    def pump(self, timeout: float) -> int:
        """File what came (waiting up to ``timeout`` s for the first); how many."""
        return self.mailbox.pump(self._take, timeout)

    def _take(self, key: str, item, nbytes: int) -> None:
        """File a received message (the serving thread): checked again against what
        this worker holds now (its windows moved on, the seeds came meanwhile)."""
        msg, pixels, check = item
        problem = self.foreign(msg, models=check is not self.model_check)
        if problem is not None:
            self.drops.drop(problem[0], f"{key}: {problem[1]}")
            return
        if type(msg) is Frame:
            if msg.tile not in self.listening:
                # a crop still queued when its tile went: filed, it would tell a later
                # move of the tile here that crops from its frame on are held
                self.drops.drop("tile not listened to", f"{key}: frame {msg.frame} of tile "
                                f"{msg.tile}, whose crops this worker no longer takes")
                return
            known = self.expect.get(msg.tile)
            size = self._image_size()
            filed = self.frames.get((msg.tile, msg.frame))
            if size is not None and (msg.width, msg.height) != size:
                self.drops.drop("wrong size", f"{key}: frame {msg.frame} is of a "
                                f"{msg.width}x{msg.height} image, the seeds say "
                                f"{size[0]}x{size[1]}")
                return
            if filed is not None and (size is not None or _geometry(filed) == _geometry(msg)):
                self.drops.drop("duplicate", f"{key}: frame {msg.frame} again")
                return
            if known is not None and (msg.width, msg.height, tuple(msg.rect)) != known:
                self.drops.drop("wrong size", f"{key}: frame {msg.frame} is a "
                                f"{msg.width}x{msg.height} image cut at {tuple(msg.rect)}, "
                                f"this stream's tile is {known}")
                return
        self._file(msg, pixels, key)

    def foreign(self, msg, models: bool = True) -> tuple[str, str] | None:
        """``(category, reason)`` when a well-formed message does not fit this stream:
        another tiling, a tile outside the grid, a model this worker's cannot take
        (``models``: checked), a frame outside the window (crops: ``crops_ahead`` frames
        past the last one tracked; states and hand-offs: ``frames_ahead``)."""
        kind = type(msg)  # the wire's classes are final: one lookup, not a chain of tests
        crop = kind is Frame
        frame = getattr(msg, "frame", None)
        if frame is not None and kind is not Seeds and kind is not Assign:
            if crop and frame <= self.done:
                return "late", f"frame {frame}: frame {self.done} is tracked already"
            ahead = self.limits.crops_ahead if crop else self.limits.frames_ahead
            # from the last frame tracked; a spare (none tracked) takes states of any frame
            # (it keeps only the newest) and crops and hand-offs near the newest state
            state = kind is State
            ref = self.done if state else max(self.done, self.newest_state)
            if not (state and self.done < 0) and frame > ref + ahead:
                return "too far ahead", (f"frame {frame}: more than {ahead} frames past frame "
                                         f"{ref} ([pipeline] "
                                         f"{'crops' if crop else 'frames'}"
                                         "_ahead)")
        if crop and tuple(msg.grid) != self.grid_rc:
            return "wrong grid", (f"frame {msg.frame}: a {msg.grid[0]}x{msg.grid[1]} tiling, "
                                  f"this worker's is {self.grid_rc[0]}x{self.grid_rc[1]}")
        tile = getattr(msg, "tile", None)
        if tile is not None and not 0 <= tile < self.tiles:
            return "no such tile", (f"tile {tile} of a {self.grid_rc[0]}x{self.grid_rc[1]} "
                                    f"grid (0..{self.tiles - 1})")
        if models and kind is Handoff and msg.model is not None:
            check = self.model_check
            problem = (check(msg.model_ids(), unpack_model(msg.model)) if check is not None
                       else None)
            if problem:
                return "invalid model", f"frame {msg.frame}, tile {msg.tile}: {problem}"
        return None

    def set_model_check(self, check) -> None:
        """From now on hand-offs and checkpoints must pass ``check(ids, model state)``
        (None: fine; else the problem); those filed before are checked now."""
        self.model_check = check
        bad = [(g, t) for g, hs in self.handoffs.items() for t, h in hs.items()
               if self.foreign(h) is not None]
        for g, t in bad:
            del self.handoffs[g][t]
        stale = [t for t, h in self.checkpoints.items() if self.foreign(h) is not None]
        for t in stale:
            del self.checkpoints[t]
        for _ in range(len(bad) + len(stale)):
            self.drops.drop("invalid model", "a hand-off or checkpoint received before the "
                            "seeds: its model does not fit this tracker's")

    def _image_size(self) -> tuple[int, int] | None:
        """The stream's image size as the seeds say it (None: not said yet)."""
        s = self.seeds
        return (s.width, s.height) if s is not None and s.width else None

    def _file(self, msg, pixels: np.ndarray | None, key: str) -> None:
        kind = type(msg)
        if kind is Frame:
            k = (msg.tile, msg.frame)
            if k in self.frames:  # the same crop twice, or another image's before the seeds
                if self._image_size() is None and _geometry(self.frames[k]) != _geometry(msg):
                    alt = self.alternates.setdefault(k, [])
                    if len(alt) < 4:  # the seeds will say which image is this stream's
                        alt.append((msg, pixels))
                        return
                self.drops.drop("duplicate", f"{key}: frame {msg.frame} again")
                return
            self.frames[(msg.tile, msg.frame)] = msg
            self.pixels[(msg.tile, msg.frame)] = pixels
            self.first_crop.setdefault(msg.tile, msg.frame)
        elif kind is State:
            self.states.setdefault(msg.frame, {})[msg.tile] = msg
            self.newest_state = max(self.newest_state, msg.frame)
        elif kind is Handoff and "/checkpoint/" in key:
            old = self.checkpoints.get(msg.tile)
            if old is None or msg.frame >= old.frame:
                self.checkpoints[msg.tile] = msg
        elif kind is Handoff:
            self.handoffs.setdefault(msg.frame, {})[msg.tile] = msg
        elif kind is Ghosts:
            if msg.frame > self.done:  # a frame tracked already needs them no more
                self.ghosts.setdefault(msg.frame, {})[msg.tile] = msg
        elif kind is Assign:
            if len(self.assigns) < 1000:  # bounded; every loop empties it
                self.assigns.append(msg)
            else:
                self.drops.drop("too many assign messages", f"{key}: tile {msg.tile}")
        elif kind is Seeds and msg.frame == 0 and self.seeds is None and msg.width:
            self.seeds = msg  # says the image size: crops of another image go
            self._keep_crops_of((msg.width, msg.height), key)
        elif kind is Seeds and msg.frame == 0 and self.seeds is None:
            self.seeds = msg  # the stream's first targets; later seeds are births: the
            # merger adds them to the state, and they join the tiles from there

    def _keep_crops_of(self, size: tuple[int, int], key: str) -> None:
        """The seeds said the image size: crops filed of another image are dropped (a
        crop of this image held aside takes the place), counted as ``wrong size``."""
        for k, fr in list(self.frames.items()):
            if (fr.width, fr.height) == size:
                continue
            good = [(m, px) for m, px in self.alternates.get(k, []) if (m.width, m.height) == size]
            self.drops.drop("wrong size", f"{key}: tile {k[0]} frame {k[1]} was of a "
                            f"{fr.width}x{fr.height} image, the seeds say "
                            f"{size[0]}x{size[1]}")
            if good:
                self.frames[k], self.pixels[k] = good[0]
            else:
                del self.frames[k], self.pixels[k]
        self.alternates.clear()

    def state_of(self, frame: int, tile: int) -> State | None:
        """The merger's state after ``frame`` for ``tile`` (its part, or a whole state),
        None if not in."""
        parts = self.states.get(frame, {})
        return parts.get(tile, parts.get(None))

    def has_states(self, frame: int, tiles) -> bool:
        """Whether the state after ``frame`` of every one of ``tiles`` is in (some state
        of the frame, for no tiles)."""
        return (all(self.state_of(frame, t) is not None for t in tiles) if tiles
                else frame in self.states)

    def newest(self) -> int:
        """The newest frame of which some crop has arrived (-1: none)."""
        return max((g for _, g in self.frames), default=-1)

    def first_complete(self, tiles, after: int) -> int | None:
        """The first frame after ``after`` with a crop of every one of ``tiles``."""
        have: dict[int, set[int]] = {}
        for t, g in self.frames:
            if g > after:
                have.setdefault(g, set()).add(t)
        done = [g for g, ts in have.items() if ts >= set(tiles)]
        return min(done) if done else None

    def forget(self, before: int) -> None:
        """Drop crops and ghosts of frames up to ``before`` and states and hand-offs
        before it."""
        self.done = max(self.done, before)
        self.frames = {k: v for k, v in self.frames.items() if k[1] > before}
        self.pixels = {k: v for k, v in self.pixels.items() if k[1] > before}
        self.ghosts = {k: v for k, v in self.ghosts.items() if k > before}
        self.states = {k: v for k, v in self.states.items() if k >= before}
        self.handoffs = {k: v for k, v in self.handoffs.items() if k >= before}


def _geometry(fr: Frame) -> tuple:
    """What two crops of one tile and frame of the same stream share."""
    return (fr.width, fr.height, tuple(fr.rect))


def run_worker(stream: str, tiles: list[int], grid_text: str, config: TrackerConfig,
               zenoh: ZenohOptions, *, wait_timeout: float | None = None, log=_log,
               stop=lambda: False) -> WorkerCounters:
    """Serve ``tiles`` of ``stream`` until ``stop()`` is true or the process is interrupted.

    Args:
        stream: the stream name.
        tiles: the tiles this worker tracks.
        grid_text: the stream's tiling, ``"RxC"`` (as given to ingest and the merger).
        config: the tracker configuration (the same as the merger's).
        zenoh: session options.
        wait_timeout: seconds to wait for the seeds and for each message a frame needs
            before giving up with an error naming what is missing (default: the
            configuration's ``[pipeline] wait_timeout``).
    """
    from crowdtrack.tiling import parse_tiling

    keys.check_stream(stream)
    tiling = parse_tiling(grid_text)
    rows, cols = tiling.rows, tiling.cols
    for t in tiles:
        if not 0 <= t < rows * cols:
            raise InputError(f"--tile {t}: not one of the {rows}x{cols} grid's tiles "
                             f"0..{rows * cols - 1}")
    if len(set(tiles)) != len(tiles):
        raise InputError(f"--tile: give each tile once ({tiles})")
    if wait_timeout is None:
        wait_timeout = config.pipeline.wait_timeout
    counters = WorkerCounters()
    inbox = _Inbox(stream, log, (rows, cols), config.pipeline)
    with ExitStack() as stack:
        session = stack.enter_context(open_session(zenoh))
        worker = str(session.zid())
        links = _Links(session, stack, stream, worker, inbox)
        # the periodic checkpoints (megabytes nobody waits for) from a thread of their own;
        # through a router on a session of their own, so that the router's wait for the
        # merger's link to take them holds up none of this worker's other samples
        bulk = (stack.enter_context(open_session(zenoh)) if session_mode(zenoh) == "client"
                else session)
        links.bulk = stack.enter_context(BulkSender(bulk, log, drain_timeout=5.0))
        for t in tiles:
            links.listen(t)
        links.follow(None)  # every tile's ghosts and hand-offs until the grid is known
        stack.enter_context(session.declare_subscriber(keys.seeds(stream),
                                                       inbox.callback(Seeds)))
        stack.enter_context(session.declare_subscriber(keys.assign(stream),
                                                       inbox.callback(Assign)))
        links.tiles_live = stack.enter_context(Presence(session, keys.tile_alive_any(stream)))
        links.workers = stack.enter_context(Presence(session, keys.alive_any(stream, "tracker")))
        mergers = stack.enter_context(Presence(session, keys.alive_any(stream, "merger")))
        resend = _Resender(mergers, links.props)
        stack.callback(links.close)
        for t in tiles:
            links.announce(t)
        # this worker is up (with tiles or as a spare): the merger may give it tiles
        stack.enter_context(declare_token(session, keys.alive(stream, "tracker", worker)))
        log(f"stream {stream}: serving tiles {','.join(map(str, tiles)) or 'none (a spare)'} "
            f"of {grid_text} (worker {worker})")
        stack.enter_context(Health(session, stream, "tracker", worker,
                                   lambda: counters.report(inbox)))
        try:
            counters.state = "waiting"
            _serve(session, stream, tiles, tiling, config, inbox, links, counters,
                   wait_timeout, worker, log, stop, resend)
        except KeyboardInterrupt:
            pass
        finally:
            counters.dropped.update(inbox.drops.counts)
            log(counters.line(sorted(counters.targets)))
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
        self.ready: dict[int, object] = {}
        self.ghost_pubs: dict[int, object] = {}
        self.subs: dict[int, list] = {}  # tile -> its frames (and checkpoint) subscribers
        self.state_subs: dict[int, object] = {}  # tile -> its part of the merger's state
        self.tokens: dict[int, object] = {}
        # tile (None: every tile) -> its ghosts' and hand-offs' subscribers
        self.near: dict[int | None, tuple] = {}
        self.following: frozenset[int] | None = frozenset()  # what near follows
        self.tiles_live: Presence | None = None
        self.workers: Presence | None = None  # every live worker's alive/tracker token
        self.bulk: BulkSender | None = None  # the periodic checkpoints' sender
        self._dead: tuple | None = None  # (tokens, tiles, dead tiles) of dead_tiles' last

    def listen(self, t: int, checkpoints: bool = False) -> None:
        """Subscribe to the tile's frames (and, ``checkpoints``, to its checkpoints: a tile
        moving here) and declare its publishers."""
        s, st = self.session, self.stream
        if t not in self.subs:
            self.inbox.listening.add(t)
            self.state_subs[t] = s.declare_subscriber(keys.tile_state(st, t),
                                                      self.inbox.callback(State))
            self.subs[t] = [s.declare_subscriber(keys.frames(st, t),
                                                 self.inbox.callback(Frame))]
            if checkpoints:
                self.subs[t].append(s.declare_subscriber(
                    keys.checkpoint(st, t), self.inbox.callback(Handoff)))
        if t in self.props:
            return
        self.props[t] = self.stack.enter_context(qos.declare_publisher(
            s, keys.proposals(st, t), qos.PIPELINE))
        self.hands[t] = self.stack.enter_context(qos.declare_publisher(
            s, keys.handoff(st, t), qos.PIPELINE))
        self.ckpts[t] = self.stack.enter_context(qos.declare_publisher(
            s, keys.checkpoint(st, t), qos.SEEDS))
        self.ready[t] = self.stack.enter_context(qos.declare_publisher(
            s, keys.ready(st, t), qos.SEEDS))
        self.ghost_pubs[t] = self.stack.enter_context(qos.declare_publisher(
            s, keys.ghosts(st, t), qos.PIPELINE))


    def follow(self, tiles: set[int] | None) -> None:
        """Receive the ghosts and hand-offs of ``tiles`` only (None: of every tile): a
        worker needs those of its tiles' neighbours, not every tile's (each costs its
        decoding and, through a router, a copy on the worker's link)."""
        tiles = None if tiles is None else frozenset(tiles)
        if tiles == self.following:
            return
        s, st, cb = self.session, self.stream, self.inbox.callback
        keys_of = ({None: (keys.ghosts_any(st), keys.handoff_any(st))} if tiles is None else
                   {u: (keys.ghosts(st, u), keys.handoff(st, u)) for u in tiles})
        new = {u: self.near.get(u) or (s.declare_subscriber(g, cb(Ghosts)),
                                       s.declare_subscriber(h, cb(Handoff)))
               for u, (g, h) in keys_of.items()}
        for u, subs in self.near.items():  # the new ones first: nothing missed between
            if u not in new:
                for sub in subs:
                    sub.undeclare()
        self.near, self.following = new, tiles

    def unlisten(self, t: int) -> None:
        """Stop receiving the tile's frames (its publishers stay declared)."""
        for sub in self.subs.pop(t, []):
            sub.undeclare()
        if t in self.state_subs:
            self.state_subs.pop(t).undeclare()
        self.inbox.listening.discard(t)
        self.inbox.first_crop.pop(t, None)
        self.inbox.checkpoints.pop(t, None)
        for k in [k for k in self.inbox.frames if k[0] == t]:
            del self.inbox.frames[k], self.inbox.pixels[k]

    def announce(self, t: int) -> None:
        """Tell the merger this worker serves ``t`` (its liveliness token)."""
        if t not in self.tokens:
            self.tokens[t] = declare_token(self.session,
                                           keys.tile_alive(self.stream, t, self.worker))

    def release(self, t: int) -> None:
        """Stop serving ``t``: its token goes, its frames are no longer received."""
        token = self.tokens.pop(t, None)
        if token is not None:
            token.undeclare()
        self.unlisten(t)

    def close(self) -> None:
        """Undeclare every tile token and subscriber (at exit)."""
        for t in list(self.tokens):
            self.tokens.pop(t).undeclare()
        for t in list(self.subs):
            for sub in self.subs.pop(t):
                sub.undeclare()
        for t in list(self.state_subs):
            self.state_subs.pop(t).undeclare()
        for subs in self.near.values():
            for sub in subs:
                sub.undeclare()
        self.near = {}

    def alive(self, worker: str) -> bool:
        """Whether ``worker``'s process is up (its alive/tracker token)."""
        return keys.alive(self.stream, "tracker", worker) in self.workers.keys()  # noqa: SIM118

    def dead_tiles(self, tiles: int) -> set[int]:
        """Tiles of the grid no live worker serves (worked out again only when the
        tokens change: the waits ask at every message)."""
        live = self.tiles_live.keys()
        if self._dead is None or self._dead[0] is not live or self._dead[1] != tiles:
            served = {int(k.split("/")[-2]) for k in live}
            self._dead = (live, tiles, frozenset(set(range(tiles)) - served))
        return set(self._dead[2])


class _Resender:
    """The last proposals of every tile served, sent again when a new merger appears (a
    restarted merger resumes from its checkpoint and needs the answers it missed)."""

    def __init__(self, mergers: Presence, publishers: dict) -> None:
        self.mergers, self.publishers = mergers, publishers
        self.last: dict[int, bytes] = {}
        self.ever = set(mergers.keys())  # every merger token seen
        self._seen = None  # the tokens at the last call
        self.resent = 0

    def sent(self, tile: int, payload: bytes) -> None:
        self.last[tile] = payload

    def __call__(self) -> None:
        """Send the last answers again if a merger appeared after another one was seen
        (the first one seen is the stream's own: its token may reach this worker after
        the first answers went out, and needs nothing again)."""
        now = self.mergers.keys()
        if now is self._seen:  # no token came or went since the last call
            return
        self._seen = now
        if now - self.ever and self.ever and self.last:
            for t, payload in self.last.items():
                self.publishers[t].put(payload)
            self.resent += 1
        self.ever |= now


_MAILBOX = 4096  # messages waiting for the worker's thread at most (a flood: dropped)
_MAILBOX_BYTES = 2 << 30  # and their bytes, decoded crops included
_TICK = 0.05  # s: the longest a wait sleeps without news (stop, liveliness, time-outs)


def _wait(inbox: _Inbox, condition, what: str, timeout: float, stop) -> bool:
    """Wait until ``condition()`` (tested again whenever a message is filed, and every
    ``_TICK`` s); False if ``stop()``; CrowdtrackError on timeout."""
    if _wait_until(inbox, condition, timeout, stop):
        return True
    if stop():
        return False
    raise CrowdtrackError(f"no {what} within {timeout:g} s; is the pipeline running "
                          "(ingest, merger, the other workers)?")


def _seed_table(msg: Seeds) -> SeedTable:
    return SeedTable(ids=msg.ids, xy=np.stack([msg.x, msg.y], axis=1),
                     wh=np.stack([msg.w, msg.h], axis=1))


def _serve(session, stream, tiles, tiling, config, inbox: _Inbox, links: _Links, counters,
           wait_timeout, worker, log, stop, resend) -> None:
    def query_seeds() -> bool:
        if inbox.seeds is None:
            for reply in session.get(keys.seeds(stream), timeout=0.5):
                if reply.ok is not None:
                    inbox.take(reply.ok, Seeds)
        return inbox.seeds is not None

    if not tiles:  # a spare: the merger gives it tiles (a dead worker's, or a busy one's)
        if not _wait(inbox, query_seeds, f"seeds on {keys.seeds(stream)}", wait_timeout, stop):
            return
        seeds = _seed_table(inbox.seeds)
        size = stream_size(seeds)
        halo = halo_width(config, size)
        inbox.set_model_check(model_check(config, size))
        ctx = _Context(stream, None, tiling, config, size, halo, TileHosting(worker, log=log),
                       inbox, links, counters,
                       wait_timeout, worker, stop, resend, log)
        _loop(ctx, None)
        return
    # the seeds (from the put before frame 0, or the ingest's queryable: they say the
    # image size, so crops of another image sent first are not taken), then frame 0
    if not _wait(inbox, query_seeds, f"seeds on {keys.seeds(stream)}", wait_timeout, stop):
        return
    if not _wait(inbox, lambda: all((t, 0) in inbox.frames for t in tiles), "frame 0",
                 wait_timeout, stop):
        return
    seeds = _seed_table(inbox.seeds)
    first = inbox.frames[(tiles[0], 0)]
    try:
        grid = tiling.grid(first.width, first.height)
    except InputError as exc:
        raise InputError(f"--tiles {tiling}: {exc}") from None
    size = stream_size(seeds)
    halo = halo_width(config, size)
    inbox.set_model_check(model_check(config, size))
    trackers = {}
    for t in tiles:
        fr = inbox.frames[(t, 0)]
        _check_crop(fr, grid, config, size)
        trackers[t] = TileTracker(t, grid, config, seeds, inbox.pixels[(t, 0)], tuple(fr.origin),
                                  size, halo)
        inbox.expect[t] = (fr.width, fr.height, tuple(fr.rect))
    counters.state = "running"
    log(f"{len(seeds.ids)} seeds; halo {halo:.0f} px; targets per tile "
        + ", ".join(f"{t}: {len(trackers[t].ids)}" for t in tiles))
    ctx = _Context(stream, grid, tiling, config, size, halo,
                   TileHosting(worker, trackers, log), inbox, links, counters, wait_timeout,
                   worker, stop, resend, log)
    _loop(ctx, 0)


def _check_crop(fr: Frame, grid: Grid, config, size: float) -> None:
    """InputError if the crop is cut for another grid (or other cuts) or with too small
    a margin."""
    t = fr.tile
    if tuple(fr.grid) != (grid.rows, grid.cols):
        raise InputError(f"frames of tile {t} are cut for a {fr.grid[0]}x{fr.grid[1]} grid, "
                         f"this worker was started for {grid.rows}x{grid.cols}: give "
                         "ingest, merger and workers the same --tiles")
    if tuple(fr.rect) != grid.crop(t, fr.margin):
        raise InputError(f"frames of tile {t} are cut at {tuple(fr.rect)}, this worker's "
                         f"tiling cuts it at {grid.crop(t, fr.margin)}: give ingest, merger "
                         "and workers the same --tiles (with the same @x=/@y= cuts)")
    need = crop_margin(config, size)
    if fr.margin < need:
        raise InputError(f"frames of tile {t} carry a {fr.margin} px margin; this "
                         f"configuration needs {need} px (the search windows of the "
                         f"tile's targets): start ingest with --margin {need}")


def _loop(ctx: _Context, prev: int | None) -> None:
    """Track frame after frame from the one after ``prev`` until stopped; a worker with
    nothing to serve (``prev`` None: a spare) waits for the merger to give it a tile."""
    inbox, counters = ctx.inbox, ctx.counters
    while not ctx.stop():
        if ctx.hosting.idle:
            prev = _idle(ctx)
        if prev is None:
            return
        f = _next_frame(ctx, prev)
        if f is None:
            continue
        serving = bool(ctx.trackers)
        if not _frame(ctx, f, prev):
            return
        counters.frames += 1
        if serving:
            counters.skipped += f - prev - 1
        counters.frame = f
        counters.newest = inbox.newest()
        counters.targets = {t: len(tt.ids) for t, tt in ctx.trackers.items()}
        inbox.forget(f)
        prev = f


def _idle(ctx: _Context) -> int | None:
    """A worker without tiles: wait (keeping only the newest state) until a tile the merger
    gave it has a crop in; that crop's frame (its loop starts after it), None if stopped."""
    inbox = ctx.inbox
    ctx.counters.state = "waiting"
    ctx.log("no tiles: waiting for the merger to give this worker one")
    while not ctx.stop():
        ctx.take_assignments()
        ctx.send_ready()
        wanted = set(ctx.hosting.waited())
        have = sorted((g, t) for t, g in inbox.frames if t in wanted)
        fr = inbox.frames[have[0][::-1]] if have else None
        newest = max(inbox.states, default=None)
        if fr is not None:
            if ctx.grid is None:
                try:
                    ctx.grid = ctx.tiling.grid(fr.width, fr.height)
                except InputError as exc:
                    raise InputError(f"--tiles {ctx.tiling}: {exc}") from None
            _check_crop(fr, ctx.grid, ctx.config, ctx.size)
            ctx.counters.state = "running"
            # the loop goes on from a frame whose state is (or will be) here: states
            # older than the newest were let go while idle
            return max(fr.frame, newest if newest is not None else -1)
        if newest is not None:
            inbox.forget(newest)  # nothing to track: keep only what a hand-over may need
        inbox.pump(_TICK)
    return None


@dataclass
class _Context:
    """What a worker's frame loop works with."""

    stream: str
    grid: Grid | None  # None until a spare sees its first crop
    tiling: Tiling
    config: TrackerConfig
    size: float
    halo: float
    hosting: TileHosting
    inbox: _Inbox
    links: _Links
    counters: WorkerCounters
    wait_timeout: float
    worker: str
    stop: object
    resend: _Resender
    log: object

    @property
    def grid_rc(self) -> tuple[int, int]:
        """``(rows, cols)`` of the stream's tiling."""
        return self.tiling.rows, self.tiling.cols

    @property
    def anchor(self) -> float:
        """The stream's window anchor, as its tiles started with: decided from its seeds
        (for a tile taken over, whose state holds only its region)."""
        seeds = _seed_table(self.inbox.seeds)
        return window_anchor(self.config, seeds.xy, seeds.wh, self.grid.height)

    @property
    def trackers(self) -> dict:
        """Tile -> its tracker, for the tiles served."""
        return self.hosting.serving

    def take_assignments(self) -> None:
        """Tiles the merger gave (to this worker or another): listen to their frames as
        :class:`TileHosting` says. A dead tile is adopted when a crop of the frame being
        tracked is in (:func:`_adopt`); a tile moved here is taken at the hand-over frame
        (:func:`_take`)."""
        assigns, self.inbox.assigns = self.inbox.assigns, []
        for a in assigns:
            for step in self.hosting.assigned(a):
                if isinstance(step, Listen):
                    self.links.listen(step.tile, checkpoints=step.checkpoints)
                else:
                    self.links.unlisten(step.tile)
        if assigns:
            self.follow_neighbours()

    def follow_neighbours(self) -> None:
        """Receive the ghosts and hand-offs of the served tiles' neighbours only; of
        every tile while a tile is coming here (its neighbours' first ones must not be
        missed while the subscriptions spread) or the grid is not known yet."""
        h = self.hosting
        if self.grid is None or h.pending or h.incoming or not h.serving:
            self.links.follow(None)
        else:
            self.links.follow(set().union(*(neighbours(self.grid, t, self.halo)
                                            for t in h.serving)))

    def send_ready(self) -> None:
        """Tell the merger, for every tile moving here, from which frame on this worker
        holds its crops (it fixes the hand-over frame after that)."""
        for t, g0 in self.hosting.ready_due(self.inbox.first_crop):
            self.links.ready[t].put(Ready(stream=self.stream, tile=t, worker=self.worker,
                                          frame=g0).encode())


def _next_frame(ctx: _Context, prev: int) -> int | None:
    """The first frame after ``prev`` whose crops of every tile served (a spare: of the
    tiles coming to it) are in (live mode skips frames: ingest drops them whole); None
    when stopped or when there is nothing left to serve."""
    while not ctx.stop():
        ctx.take_assignments()
        ctx.send_ready()
        tiles = ctx.hosting.waited()
        if not tiles:
            return None
        g = ctx.inbox.first_complete(tiles, prev)
        if g is not None:
            return g
        ctx.inbox.pump(_TICK)
    return None


def _checkpoint_msg(ctx: _Context, t: int, frame: int) -> tuple[bytes, int]:
    """Tile ``t``'s region's models as a Handoff after ``frame``, and how many: every
    target of the region in order, the model of the modelled ones only (a replica's is
    blank here: at 2x4 tiles 3 rows in 10, 8.7 kB each at 12 px people)."""
    tt = ctx.trackers[t]
    modelled = tt.modelled()
    _, model = tt.handoff(tt.ids[modelled])
    return Handoff(stream=ctx.stream, frame=frame, tile=t, ids=tt.ids.copy(),
                   model=pack_model(model) if model is not None else None,
                   modelled=modelled).encode(), int(modelled.sum())


def _adopt(ctx: _Context, f: int, prev: int) -> None:
    """Take over the pending tiles whose crop of frame ``f`` and state after ``prev`` are
    in: targets from that state, models from the tile's checkpoint (the others learnt
    from the crop)."""
    if prev < 1:
        return
    inbox = ctx.inbox
    crops = [t for t, _ in ctx.hosting.adoptable(lambda t: (t, f) in inbox.frames)]
    if crops:  # their parts of the state come with this worker's own, a moment apart
        _wait_until(inbox, lambda: all(inbox.state_of(prev, t) is not None for t in crops),
                    ctx.config.pipeline.relearn_wait, ctx.stop)
    for t, a in ctx.hosting.adoptable(lambda t: (t, f) in inbox.frames
                                      and inbox.state_of(prev, t) is not None):
        fr = ctx.inbox.frames[(t, f)]
        ck = None
        if a.checkpoint:
            try:
                h = parse(a.checkpoint, expect=Handoff)
                problem = ctx.inbox.foreign(h)
                if problem is not None:
                    raise WireError(problem[1], problem[0])
                ck = (h.ids, unpack_model(h.model) if h.model is not None else None, h.modelled)
            except WireError as exc:  # the tile is still taken over: models from the crop
                ctx.inbox.drops.drop(exc.category, f"checkpoint of tile {t}: {exc}")
        tt = TileTracker.resume(t, ctx.grid, ctx.config, inbox.state_of(prev, t).dynamics(),
                                inbox.pixels[(t, f)], tuple(fr.origin), ctx.size, ctx.halo, ck,
                                anchor=ctx.anchor)
        ctx.hosting.serve(t, tt)
        ctx.inbox.expect[t] = (fr.width, fr.height, tuple(fr.rect))
        ctx.links.announce(t)
        ctx.counters.adopted += 1
        ctx.log(f"frame {f}: took over tile {t} ({len(tt.ids)} targets, {tt.restored} models "
                "from its checkpoint)")


def _stop_serving(ctx: _Context, t: int) -> None:
    """Tile ``t`` is no longer served here: its tracker, last answer, token, crops
    subscription and expected geometry go."""
    ctx.hosting.stop(t)
    ctx.resend.last.pop(t, None)
    ctx.links.release(t)
    ctx.inbox.expect.pop(t, None)
    ctx.counters.released += 1


def _let_go(ctx: _Context, tiles: list[int], why: str) -> None:
    """Stop serving ``tiles`` without a hand-over (their new workers have them already):
    a worker left with none is a spare the merger may give tiles again."""
    for t in tiles:
        _stop_serving(ctx, t)
    ctx.log(f"let tile{'s' if len(tiles) > 1 else ''} {', '.join(map(str, tiles))} go: {why}")


def _release(ctx: _Context, f: int, prev: int, moves) -> None:
    """Tiles the State of ``prev`` moves to another worker from a frame <= ``f``: publish
    the tile's region's models after ``prev`` (the hand-over checkpoint: the new worker
    starts from exactly these) and stop serving it; this worker answered up to ``prev``."""
    for m in ctx.hosting.releases(moves, f):
        payload, n = _checkpoint_msg(ctx, m.tile, prev)
        ctx.links.ckpts[m.tile].put(payload)
        _stop_serving(ctx, m.tile)
        ctx.log(f"after frame {prev}: tile {m.tile} handed to worker {m.worker[:8]}, which "
                f"answers from frame {m.first} ({n} models in the hand-over checkpoint)")


def _take(ctx: _Context, f: int, prev: int, moves) -> bool:
    """Tiles the State of ``prev`` moves here from a frame <= ``f``: adopt them from that
    state and the hand-over checkpoint their last worker published after ``prev`` (if it
    died first: its latest checkpoint, the others learnt from the crop). False if stopped."""
    inbox = ctx.inbox
    if prev < 1:
        return True
    for m in ctx.hosting.takes(moves, f):
        t = m.tile
        incoming = ctx.hosting.incoming[t].assign
        source = incoming.source
        if not _wait(inbox, lambda t=t: (t, f) in inbox.frames
                     and inbox.state_of(prev, t) is not None,
                     f"crop of frame {f} and state after frame {prev} of tile {t} (moving "
                     "here)", ctx.wait_timeout, ctx.stop):
            return False

        def checkpoint_in(t=t) -> bool:
            h = inbox.checkpoints.get(t)
            return h is not None and h.frame >= prev

        exact = _wait_until(inbox, lambda s=source: checkpoint_in() or not ctx.links.alive(s),
                            ctx.wait_timeout, ctx.stop) and checkpoint_in()
        if ctx.stop():
            return False
        h = inbox.checkpoints.get(t)
        if h is None and incoming.checkpoint:
            try:
                h = parse(incoming.checkpoint, expect=Handoff)
            except WireError as exc:
                inbox.drops.drop(exc.category, f"checkpoint of tile {t}: {exc}")
        if not exact:
            why = "gone" if not ctx.links.alive(source) else "silent"
            ctx.log(f"frame {f}: no hand-over checkpoint of tile {t} after frame {prev} "
                    f"from worker {source[:8]} ({why}); models from "
                    f"{f'its checkpoint of frame {h.frame}' if h else 'the crop'}")
        ck = ((h.ids, unpack_model(h.model) if h.model is not None else None, h.modelled)
              if h else None)
        fr = inbox.frames[(t, f)]
        tt = TileTracker.resume(t, ctx.grid, ctx.config, inbox.state_of(prev, t).dynamics(),
                                inbox.pixels[(t, f)], tuple(fr.origin), ctx.size, ctx.halo, ck,
                                anchor=ctx.anchor)
        ctx.hosting.serve(t, tt)
        inbox.expect[t] = (fr.width, fr.height, tuple(fr.rect))
        for sub in ctx.links.subs.get(t, [])[1:]:  # its checkpoints: this worker's own now
            sub.undeclare()
        ctx.links.subs[t] = ctx.links.subs.get(t, [])[:1]
        ctx.links.announce(t)
        ctx.counters.taken += 1
        ctx.log(f"frame {f}: took over tile {t} from worker {source[:8]} ({len(tt.ids)} "
                f"targets, {tt.restored} models from "
                f"{'the hand-over checkpoint' if exact else 'an older checkpoint'} of frame "
                f"{h.frame if h else '-'})")
    return True


def _frame(ctx: _Context, f: int, prev: int) -> bool:
    """Track frame ``f`` (the last one tracked was ``prev``) on every tile served; False
    when stopped while waiting."""
    inbox, trackers, counters, stream = ctx.inbox, ctx.trackers, ctx.counters, ctx.stream
    moves = ()
    moving: set[int] = set()
    due: list[int] = []
    # the crops' pixel work that needs no targets (features, the static pixels' ages) is
    # done while the merger's state comes in: on a thread that the state's application
    # runs beside, or with one thread, here if the state is not in yet (a tile adopted
    # or taken below does its own in prepare)
    crops = {t: (inbox.pixels[(t, f)], tuple(inbox.frames[(t, f)].origin)) for t in trackers}
    looks = ({t: _look_pool().submit(tt.look, *crops[t]) for t, tt in trackers.items()}
             if ctx.config.compute.thread_count() != 1 else {})
    if prev >= 1:
        def state_in() -> bool:
            ctx.resend()  # a new merger (restarted) gets the answers again
            ctx.take_assignments()  # a tile given here: its crops from now on
            return (inbox.has_states(prev, ctx.hosting.waited())
                    or left_behind(inbox.states, prev))

        if not looks and not state_in():
            for t, tt in trackers.items():
                tt.look(*crops[t])
        if ctx.config.pipeline.respond_ahead and not state_in():
            def arrived() -> bool:
                inbox.pump(0.0)
                return state_in()

            # the next crop's responses, guessing the state keeps this worker's answers:
            # its search takes what the state bears out; the guess stops when it comes
            for t, tt in trackers.items():
                if t in looks:
                    looks[t].result()
                if arrived():
                    break
                counters.responded_ahead += tt.respond_ahead(*crops[t], stop=arrived)
        if not _wait(inbox, state_in, f"state of frame {prev} from the merger", ctx.wait_timeout,
                     ctx.stop):
            return False
        if not inbox.has_states(prev, ctx.hosting.waited()):  # merged without us (paused...)
            _let_go(ctx, list(trackers), f"the merger is past frame {prev} without this "
                    "worker's answers")
            return True
        some = next(iter(inbox.states[prev].values()))  # every part says the same of these
        moves = some.moves
        owners = dict(some.owners)
        taken = ctx.hosting.given_away(owners.items(), moves)
        if taken:
            _let_go(ctx, taken, "given to worker(s) "
                    + ", ".join(sorted({owners[t][:8] for t in taken}))
                    + " while this one was away")
            if not trackers:
                return True
        # each tile's part of the state: its region's targets
        st = {t: inbox.state_of(prev, t).dynamics() for t in trackers}
        for t, tt in trackers.items():
            ids, model = tt.handoff(tt.apply(st[t]))
            if not len(ids):  # nobody waits for what is not there: the state says who
                continue      # needs which model (needs_models), so no empty hand-off
            ctx.links.hands[t].put(Handoff(stream=stream, frame=prev, tile=t, ids=ids,
                                           model=pack_model(model) if model is not None
                                           else None).encode())
            counters.handoffs_sent += 1
            counters.models_sent += len(ids)
        want = set()
        for t, tt in trackers.items():
            want.update(int(i) for i in tt.needs_models(st[t]))
        moving = {m.tile for m in moves if ctx.links.alive(m.worker)}  # handed over, not dead
        # tiles nobody serves send no hand-offs: a dead worker's, and one given to this
        # worker that it has not adopted yet (no crop of it in: it missed the frames ingest
        # sent before it subscribed)
        # (its old worker's token may be back: paused, it woke and declares it again)
        dead = ctx.hosting.unserved(ctx.links.dead_tiles(ctx.grid.tiles), moving)

        def have() -> bool:
            ctx.take_assignments()  # a dead tile given here meanwhile: its crops from now on
            got = set()
            for h in inbox.handoffs.get(prev, {}).values():
                got.update(int(i) for i in h.ids)
            return want <= got

        def settled() -> bool:  # the models are in, or a tile died while they were waited for
            return have() or bool(ctx.hosting.unserved(ctx.links.dead_tiles(ctx.grid.tiles),
                                                       moving))

        # a dead tile's worker sends nothing: wait briefly, then learn those from the crop
        relearn = False
        if want and dead:
            relearn = not _wait_until(inbox, have, ctx.config.pipeline.relearn_wait, ctx.stop)
        elif want:
            if not _wait(inbox, settled, f"models of entering targets {sorted(want)[:5]} "
                         f"after frame {prev}", ctx.wait_timeout, ctx.stop):
                return False
            if not have():  # their sender died meanwhile (paused, cut off): as for a dead one
                relearn = not _wait_until(inbox, have, ctx.config.pipeline.relearn_wait,
                                          ctx.stop)
        # only the hand-offs holding a model wanted here are unpacked
        received = [h for h in inbox.handoffs.get(prev, {}).values()
                    if h.model is not None and want.intersection(h.ids.tolist())]
        offers = [(h.ids, unpack_model(h.model)) for h in received]
        for t, tt in trackers.items():
            tt.admit(st[t], offers, relearn=relearn)
        # the tiles whose region's models go out after this frame's answers (below)
        due = [t for t in trackers
               if checkpoint_due(t, prev, ctx.config.pipeline.checkpoint_every, ctx.grid.tiles)]
        _release(ctx, f, prev, moves)
    _adopt(ctx, f, prev)
    if not _take(ctx, f, prev, moves):
        return False
    counters.last_solve = 0.0
    spent = {}
    local = []
    for t, tt in trackers.items():  # each tile searches its own targets, tells neighbours
        fr = inbox.frames[(t, f)]
        t0 = time.perf_counter()
        if t in looks:
            looks[t].result()  # the look is done (its tracker takes it in prepare)
        # the ghosts go out as soon as they are searched, before the tile's other targets
        taken = tt.tracker.reused
        g = tt.prepare(inbox.pixels[(t, f)], tuple(fr.origin), f,
                       on_ghosts=lambda g, t=t: ctx.links.ghost_pubs[t].put(
                           Ghosts.of(stream, g).encode()))
        counters.ahead_taken += tt.tracker.reused - taken
        local.append(g)
        spent[t] = time.perf_counter() - t0
    ghosts = _neighbours_ghosts(ctx, f, local, moving)
    if ghosts is None:
        return False
    for t, tt in trackers.items():
        fr = inbox.frames[(t, f)]
        t0 = time.perf_counter()
        ans = tt.finish(ghosts)
        dt = spent[t] + time.perf_counter() - t0
        counters.ghosts_missing += tt.missing_ghosts
        counters.seconds_solving += dt
        counters.last_solve += dt
        payload = Proposals(
            stream=stream, frame=f, tile=t, ts=fr.ts, frame_published=fr.published,
            width=ctx.grid.width, height=ctx.grid.height, grid=ctx.grid_rc, worker=ctx.worker,
            ids=ans.ids, pos=ans.pos, score=ans.score, iterations=ans.iterations,
            seconds=dt, targets=ans.targets, border=ans.border, sizes=ans.sizes,
            cand_pos=ans.cand_pos, cand_cost=ans.cand_cost, cand_score=ans.cand_score,
            cand_hold=ans.cand_hold, cand_held=ans.cand_held, peak_xy=ans.peaks.xy,
            peak_strength=ans.peaks.strength,
        ).encode()
        ctx.links.props[t].put(payload)
        ctx.resend.sent(t, payload)
        counters.proposals += 1
    for tt in trackers.values():  # while the merger merges: what apply will learn
        tt.learn_ahead()
    for t in due:  # the checkpoints: off the frame's critical path, sent in the background
        if t in trackers:  # (not handed over meanwhile); the models are still those after
            _send_checkpoint(ctx, t, prev)  # prev: searching and solving learn nothing
    ctx.follow_neighbours()  # the tiles served may have changed in this frame
    return True


def checkpoint_due(tile: int, frame: int, every: int, tiles: int) -> bool:
    """Whether ``tile`` checkpoints its region's models after ``frame``: every ``every``
    frames, the tiles in turn (tile t when ``frame + t * every // tiles`` is a multiple
    of ``every``), so that a frame carries one tile's models or a few, not every tile's
    at once (33 MB at 2,700 people on 2x4 tiles, through the merger's one link)."""
    return (frame + tile * every // max(tiles, 1)) % every == 0


def _send_checkpoint(ctx: _Context, t: int, frame: int) -> None:
    """Tile ``t``'s region's models after ``frame`` to the merger (and a worker taking the
    tile over), in the background: nobody waits for them, and a newer one replaces an
    older one still waiting (counted as dropped)."""
    payload = _checkpoint_msg(ctx, t, frame)[0]
    if ctx.links.bulk.put(keys.checkpoint(ctx.stream, t), payload):
        ctx.inbox.drops.drop("checkpoint superseded", f"tile {t}: an older checkpoint was "
                             f"still waiting to be sent when the one after frame {frame} came")


def _neighbours_ghosts(ctx: _Context, f: int, local: list, moving: set[int]) -> list | None:
    """This worker's tiles' ghosts of frame ``f`` (``local``) and those of the other
    tiles their problems need, once each is in — or its tile has no live worker, or is
    given to this worker and not adopted yet, or its worker is past ``f`` (it took the
    tile over later), or the merger merged ``f`` without this worker. A live tile silent
    for ``[pipeline] ghost_wait`` s is left out (a lost message: its targets stay at
    their predictions in this worker's problems, counted). None when stopped."""
    inbox = ctx.inbox
    need = set().union(*(tt.sources() for tt in ctx.trackers.values())) - set(ctx.trackers)

    def missing() -> set[int]:
        got = set(inbox.ghosts.get(f, {}))
        later = {u for g, by in inbox.ghosts.items() if g > f for u in by}
        silent = ctx.hosting.unserved(ctx.links.dead_tiles(ctx.grid.tiles), moving)
        return need - got - later - silent

    def arrived() -> bool:
        nonlocal late
        late = missing()
        return not late or any(g >= f for g in inbox.states)

    t0 = time.perf_counter()
    late = missing()
    if late:
        wait = ctx.config.pipeline.ghost_wait
        if not _wait_until(inbox, arrived, wait, ctx.stop) and ctx.stop():
            return None
        if late and not any(g >= f for g in inbox.states):
            ctx.log(f"frame {f}: no ghosts from tile(s) {', '.join(map(str, sorted(late)))} "
                    f"within {wait:g} s: their targets stay at their predictions in this "
                    "worker's problems")
    ctx.counters.ghost_wait += time.perf_counter() - t0
    return local + [g for u, g in inbox.ghosts.get(f, {}).items() if u in need]


@functools.cache
def _look_pool() -> ThreadPoolExecutor:
    """The thread a worker looks at its crops on (one for the process)."""
    return ThreadPoolExecutor(1, thread_name_prefix="look")


def _wait_until(inbox: _Inbox, condition, timeout: float, stop) -> bool:
    """Wait up to ``timeout`` s for ``condition()``, tested again whenever a message is
    filed and every ``_TICK`` s; its last value (False when stopped)."""
    deadline = time.monotonic() + timeout
    while not condition():
        left = deadline - time.monotonic()
        if stop() or left < 0:
            return False
        inbox.pump(min(_TICK, left))
    return True
