"""The merger: the tiles' answers in, the global state and the track stream out.

The arithmetic is :class:`crowdtrack.tracking.tiled.TileMerger`; this module moves
messages (docs/PROTOCOL.md, "Pipeline"):

1. wait until every tile of the grid has a live worker (liveliness tokens under
   ``crowdtrack/<stream>/alive/tile/<t>/*``), then declare the merger's own token,
   which tells ingest the pipeline is ready;
2. on the seeds: publish the tracks of frame 0 (the seeds themselves);
3. per frame: once every tile's :class:`Proposals` is in, merge, publish the
   :class:`State` (for the workers) and then the :class:`Tracks` (the stream);
4. keep every tile served (:class:`_Failover`): a dead worker's tiles go to the least
   loaded live worker; a worker that joins gets tiles of the busiest one, handed over at
   a frame the States name (docs/PIPELINE.md, "Adding a worker").

Messages that do not parse are counted per category, the first logged, and dropped.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import Counter, deque
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from crowdtrack.cluster.schedule import Seen, TileSchedule
from crowdtrack.errors import CrowdtrackError, InputError
from crowdtrack.io.tables import Seeds as SeedTable
from crowdtrack.io.tables import write_tracks
from crowdtrack.net import qos
from crowdtrack.net.health import Health
from crowdtrack.net.mailbox import Mailbox
from crowdtrack.net.options import ZenohOptions
from crowdtrack.net.presence import Presence, declare_token
from crowdtrack.net.session import open_session
from crowdtrack.tiling import Tiling, parse_tiling
from crowdtrack.tracking.command import tracks_table
from crowdtrack.tracking.config import PipelineConfig, TrackerConfig
from crowdtrack.tracking.entries import Peaks
from crowdtrack.tracking.tiled import (
    TileAnswer,
    TileMerger,
    halo_width,
    iter_tile_parts,
    stream_size,
)
from crowdtrack.tracking.tracker import FrameTracks
from crowdtrack.wire import keys
from crowdtrack.wire.drops import Drops
from crowdtrack.wire.messages import Counts, Seeds, Tracks, parse, state_codes
from crowdtrack.wire.pipeline import Assign, Handoff, Move, Proposals, Ready, State

__all__ = ["MergerCounters", "run_merger"]


def _log(text: str) -> None:
    print(f"merger: {text}", file=sys.stderr, flush=True)


@dataclass
class MergerCounters:
    """What the merger did, dropped and measured."""

    frames: int = 0
    births: int = 0
    detected: int = 0  # tentative targets the detector found
    unconfirmed: int = 0  # of them, dropped without being confirmed
    failovers: int = 0  # tiles given to another worker (theirs died)
    rebalanced: int = 0  # tiles moved to a worker with fewer tiles (one that joined)
    skipped: int = 0  # frame indices never answered (live mode drops frames)
    missing: int = 0
    conflicts: int = 0
    foreign: int = 0
    dropped: Counter = field(default_factory=Counter)
    # ingest publish -> tracks publish, s; the last 100,000 frames (memory stays flat)
    latency: deque = field(default_factory=lambda: deque(maxlen=100_000))
    seconds: float = 0.0
    bytes_in: Counter = field(default_factory=Counter)  # per tile, proposals bytes
    state_bytes: int = 0  # State parts published (each worker receives its tiles')
    tracks_bytes: int = 0
    frame: int = -1  # the last frame merged
    newest: int = -1  # the newest frame some tile has answered
    targets: int = 0
    state: str = "starting"

    def report(self, inbox) -> tuple[str, int, dict]:
        """``(state, frame, counters)`` for the health reports."""
        lat = np.asarray(list(self.latency)[-100:])
        return (self.state, self.frame, {
            "frames_out": self.frames, "skipped": self.skipped, "targets": self.targets,
            "births": self.births, "detected": self.detected,
            "unconfirmed": self.unconfirmed, "failovers": self.failovers,
            "rebalanced": self.rebalanced,
            "missing_answers": self.missing, "conflicts": self.conflicts,
            "foreign": self.foreign, "dropped": dict(inbox.drops.counts),
            "fps": round(self.frames / max(self.seconds, 1e-9), 2),
            "latency_p50_ms": round(float(np.median(lat)) * 1e3, 1) if lat.size else 0.0,
            "lag": max(self.newest - self.frame, 0) if self.frame >= 0 else 0})

    def summary(self) -> dict:
        lat = np.asarray(self.latency)
        return {
            "frames": self.frames, "skipped_frames": self.skipped, "births": self.births,
            "detected": self.detected, "unconfirmed": self.unconfirmed,
            "missing_answers": self.missing,
            "conflicts_resolved": self.conflicts, "foreign_answers": self.foreign,
            "dropped": dict(self.dropped), "seconds": self.seconds,
            "fps": self.frames / max(self.seconds, 1e-9),
            "latency_p50_ms": float(np.percentile(lat, 50) * 1e3) if lat.size else None,
            "latency_p99_ms": float(np.percentile(lat, 99) * 1e3) if lat.size else None,
            # the first and the last third's medians: a pipeline that keeps up with its
            # source has the same latency at the end as at the start, one that does not
            # queues frames and its latency grows
            "latency_first_ms": (float(np.median(lat[:len(lat) // 3]) * 1e3)
                                 if len(lat) >= 3 else None),
            "latency_last_ms": (float(np.median(lat[-(len(lat) // 3):]) * 1e3)
                                if len(lat) >= 3 else None),
            "proposal_bytes_per_frame": {str(k): v / max(self.frames, 1)
                                         for k, v in sorted(self.bytes_in.items())},
            "state_bytes_per_frame": self.state_bytes / max(self.frames, 1),
            "tracks_bytes_per_frame": self.tracks_bytes / max(self.frames, 1),
        }

    def line(self) -> str:
        s = self.summary()
        drops = ", ".join(f"{n} {k}" for k, n in sorted(self.dropped.items())) or "none"
        lat = (f"latency p50 {s['latency_p50_ms']:.1f} ms, p99 {s['latency_p99_ms']:.1f} ms"
               if s["latency_p50_ms"] is not None else "no latency measured")
        return (f"{self.frames} frames merged ({s['fps']:.1f} frames/s), {lat}; "
                f"{self.detected} people detected entering ({self.unconfirmed} not "
                f"confirmed), {self.conflicts} border conflicts re-solved, {self.missing} "
                "target answers "
                f"missing, {self.foreign} from a non-owner; dropped: {drops}")


class _Inbox:
    """What the merger receives: parsed on zenoh's threads (:meth:`callback`), then filed
    by the serving thread alone (:meth:`pump`), so nothing here needs a lock."""

    def __init__(self, stream: str, log, limits: PipelineConfig | None = None) -> None:
        self.stream = stream
        self.limits = limits or PipelineConfig()
        self.last = 0  # the last frame merged (frame 0: the seeds): the windows' start
        self.held = 0  # ids in the births held
        self.proposals: dict[int, dict[int, Proposals]] = {}
        self.seeds: Seeds | None = None
        self.births: list[Seeds] = []
        self._births_seen: set[tuple] = set()  # (frame, ids) of births messages taken
        self.checkpoints: dict[int, bytes] = {}  # tile -> its latest checkpoint (bytes)
        self.checkpoint_frames: dict[int, int] = {}  # tile -> that checkpoint's frame
        self.readies: list[Ready] = []  # workers ready to take a tile moving to them
        self.accepts = None  # (frame, tile, worker) -> bool: whose answers count (schedule)
        self.drops = Drops(f"{keys.ROOT}/{stream}/...", log,
                           max_bytes=int(self.limits.max_message_mb * 1e6))
        self.mailbox = Mailbox(_MAILBOX, self.drops)
        self.sizes: Counter = Counter()

    def callback(self, kinds: tuple[type, ...]):
        """A zenoh subscriber callback: parse the sample (drops counted) and hand it to
        the serving thread."""
        def receive(sample) -> None:
            msg = self.drops.accept(sample.payload, sample.key_expr, self.stream, kinds)
            if msg is not None:
                raw = bytes(sample.payload) if isinstance(msg, Handoff) else None
                self.mailbox.put(str(sample.key_expr), (msg, raw), len(sample.payload))
        return receive

    def pump(self, timeout: float) -> int:
        """File what came (waiting up to ``timeout`` s for something); how many."""
        return self.mailbox.pump(self._file, timeout)

    def take(self, sample) -> None:
        """Parse and file a reply on the serving thread (queryable answers)."""
        msg = self.drops.accept(sample.payload, sample.key_expr, self.stream,
                                (Proposals, Seeds))
        if msg is not None:
            self._file(str(sample.key_expr), (msg, None), len(sample.payload))

    def forget_births_before(self, frame: int) -> None:
        """Forget which births messages of frames before ``frame`` were taken."""
        self._births_seen = {k for k in self._births_seen if k[0] >= frame}

    def _window(self, msg) -> tuple[str, str] | None:
        """``(category, reason)`` for an answer or births outside the frames this merger
        may still use: answers of frames merged already, anything more than
        ``frames_ahead`` frames past the last merged, births past ``max_targets``."""
        ahead = self.limits.frames_ahead
        if isinstance(msg, Proposals) and msg.frame <= self.last:
            return "already merged", f"frame {msg.frame} answered again (merged up to {self.last})"
        if (msg.frame > self.last + ahead) and not (isinstance(msg, Seeds) and msg.frame == 0):
            return "too far ahead", (f"frame {msg.frame}: more than {ahead} frames past the "
                                     f"last merged, {self.last} ([pipeline] frames_ahead)")
        if isinstance(msg, Seeds) and msg.frame > 0 and (
                self.held + len(msg.ids) > self.limits.max_targets):
            return "too many births", (f"frame {msg.frame}: {len(msg.ids)} more births "
                                       f"while {self.held} wait ([pipeline] max_targets "
                                       f"{self.limits.max_targets})")
        if (isinstance(msg, Proposals) and self.accepts is not None
                and not self.accepts(msg.frame, msg.tile, msg.worker)):
            return "not the tile's worker", (f"frame {msg.frame} answered by worker "
                                             f"{msg.worker[:8]}, not the one serving it")
        return None

    def _file(self, key: str, item, nbytes: int) -> None:
        msg, raw = item
        if isinstance(msg, Handoff):  # a tile's checkpoint: kept as bytes for an Assign
            # the newest by frame: periodic ones go in the background, a hand-over's at
            # once, so an older one may come after a newer one
            if msg.frame >= self.checkpoint_frames.get(msg.tile, -1):
                self.checkpoints[msg.tile] = raw
                self.checkpoint_frames[msg.tile] = msg.frame
            return
        if isinstance(msg, Ready):  # a worker holds the crops of a tile moving to it
            if len(self.readies) >= 1000:  # bounded; every loop empties it
                self.drops.drop("too many ready messages", f"{key}: from worker "
                                f"{msg.worker[:8]}")
            else:
                self.readies.append(msg)
            return
        problem = self._window(msg)
        if problem is not None:
            self.drops.drop(problem[0], f"{key}: {problem[1]}")
        elif isinstance(msg, Seeds) and msg.frame == 0:
            if self.seeds is None:
                self.seeds = msg
        elif isinstance(msg, Seeds):  # births at run time: seen in frame msg.frame
            k = (msg.frame, tuple(msg.ids.tolist()))
            if k not in self._births_seen:  # the same births live and replayed: once
                self._births_seen.add(k)
                self.births.append(msg)
                self.held += len(msg.ids)
        else:
            self.proposals.setdefault(msg.frame, {})[msg.tile] = msg
            self.sizes[msg.tile] += nbytes


_MAILBOX = 10_000  # messages waiting for the merger's thread at most (a flood: dropped)


def _tracks_msg(stream: str, frame: int, ts: float, ft: FrameTracks,
                ended: FrameTracks | None = None) -> Tracks:
    """The stream's message: every live target, then those that ended in this frame (state
    ``ended``, at their last positions)."""
    parts = [ft] if ended is None or not len(ended.ids) else [ft, ended]
    xy = np.concatenate([p.xy.reshape(-1, 2) for p in parts])
    wh = np.concatenate([p.wh.reshape(-1, 2) for p in parts])
    return Tracks(stream=stream, frame=frame, ts=ts,
                  ids=np.concatenate([p.ids for p in parts]), x=xy[:, 0], y=xy[:, 1],
                  w=wh[:, 0], h=wh[:, 1], score=np.concatenate([p.score for p in parts]),
                  state=state_codes(np.concatenate([p.state for p in parts])))


def _births_for(inbox: _Inbox, merger: TileMerger, frame: int, counters, log):
    """The births of seeds messages for frames up to ``frame`` (a late one is applied now,
    logged), checked: refused ones counted in ``dropped`` by reason."""
    due = [m for m in inbox.births if m.frame <= frame]
    inbox.births = [m for m in inbox.births if m.frame > frame]
    inbox.held = sum(len(m.ids) for m in inbox.births)
    # a replay only repeats births after a checkpoint: older keys can go (bounded)
    inbox.forget_births_before(frame - 64)
    if not due:
        return None
    for m in due:
        if m.frame < frame:
            log(f"seeds for frame {m.frame} arrived after it was merged; born at frame {frame}")
    ids = np.concatenate([m.ids for m in due])
    xy = np.concatenate([np.stack([m.x, m.y], axis=1) for m in due])
    wh = np.concatenate([np.stack([m.w, m.h], axis=1) for m in due])
    born, refused = merger.check_births(ids, xy, wh)
    room = max(inbox.limits.max_targets - len(merger.dyn), 0)
    if len(born[0]) > room:  # the stream tracks at most max_targets people at once
        refused[f"more than [pipeline] max_targets = {inbox.limits.max_targets} people"] = (
            len(born[0]) - room)
        born = tuple(a[:room] for a in born)
    for reason, n in refused.items():
        counters.dropped[f"seed: {reason}"] += n
        log(f"frame {frame}: refused {n} seed(s): {reason}")
    counters.births += len(born[0])
    return born


def _answer(p: Proposals) -> TileAnswer:
    return TileAnswer(tile=p.tile, frame=p.frame, ids=p.ids, pos=p.pos, score=p.score,
                      iterations=p.iterations, border=p.border, sizes=p.sizes,
                      cand_pos=p.cand_pos, cand_cost=p.cand_cost, cand_score=p.cand_score,
                      cand_hold=p.cand_hold, cand_held=p.cand_held, seconds=p.seconds,
                      targets=p.targets,
                      peaks=Peaks(p.peak_xy, p.peak_strength))


class _Counting:
    """The ``[counting]`` zones and lines over each merged frame: a Counts message on
    ``crowdtrack/<stream>/counts``, and the rows of ``--counts`` (written at the end)."""

    def __init__(self, session, stack: ExitStack, stream: str, config: TrackerConfig,
                 out: str | Path | None) -> None:
        from crowdtrack.analytics.counting import CrowdCounter

        self.stream, self.out = stream, out
        # dwell times from the frames' timestamps (fps only names the default)
        self.counter = CrowdCounter(config.counting, fps=25.0)
        self.pub = stack.enter_context(qos.declare_publisher(session, keys.counts(stream),
                                                             qos.TRACKS_OFFLINE))
        self.rows: list = []

    def __call__(self, frame: int, ts: float, ft: FrameTracks) -> None:
        c = self.counter.update(frame, ft.ids, ft.xy, ft.state, ts=ts)
        self.pub.put(Counts.of(self.stream, ts, c).encode())
        if self.out is not None:
            self.rows.append(c)

    def write(self, log) -> None:
        if self.out is not None and self.rows:
            from crowdtrack.analytics.counting import write_counts

            write_counts(self.out, self.rows)
            log(f"{self.out}: counts of {len(self.rows)} frames")


def run_merger(stream: str, grid_text: str, config: TrackerConfig, zenoh: ZenohOptions, *,
               out: str | Path | None = None, stats: str | Path | None = None,
               counts: str | Path | None = None,
               wait_timeout: float | None = None, tile_timeout: float | None = None,
               checkpoint: str | Path | None = None, log=_log,
               stop=lambda: False) -> MergerCounters:
    """Merge ``stream``'s tiles until ``stop()``; write ``out`` (tracks CSV) and ``stats``
    (JSON) at the end. With ``[counting]`` zones or lines, publish each frame's counts
    and write them to ``counts`` (CSV) at the end.

    ``checkpoint``: a file the merger rewrites after every frame (the frame's State and
    the ids used); a merger started with an existing one resumes after that frame
    (the workers re-send their answers to a new merger), so a restarted merger
    carries on where the last one stopped.

    Args:
        grid_text: the tiling ``"RxC"`` (the same as ingest's and the workers').
        wait_timeout: seconds to wait for a worker on every tile before giving up.
        tile_timeout: seconds to wait for a frame's last answers once the first is in;
            then the frame is merged without them (their targets coast; counted).
        Both default to the configuration's ``[pipeline]`` values.
    """
    keys.check_stream(stream)
    tiling = parse_tiling(grid_text)
    rows, cols = tiling.rows, tiling.cols
    tiles = rows * cols
    limits = config.pipeline
    wait_timeout = limits.wait_timeout if wait_timeout is None else wait_timeout
    tile_timeout = limits.tile_timeout if tile_timeout is None else tile_timeout
    counters = MergerCounters()
    inbox = _Inbox(stream, log, limits)
    frames: list[FrameTracks] | None = [] if out is not None else None  # only for --out
    with ExitStack() as stack:
        session = stack.enter_context(open_session(zenoh))
        answers = inbox.callback((Proposals, Seeds))
        stack.enter_context(session.declare_subscriber(keys.proposals_any(stream), answers))
        stack.enter_context(session.declare_subscriber(keys.seeds(stream), answers))
        tracks_pub = stack.enter_context(qos.declare_publisher(session, keys.tracks(stream),
                                                               qos.TRACKS_OFFLINE))
        state_pub = _StatePublisher(session, stack, stream, tiles, config)
        workers = stack.enter_context(Presence(session, keys.tile_alive_any(stream)))
        stack.enter_context(Health(session, stream, "merger", str(session.zid()),
                                   lambda: counters.report(inbox)))
        counters.state = "waiting"
        counting = (_Counting(session, stack, stream, config, counts)
                    if config.counting.enabled else None)
        if counts is not None and counting is None:
            log(f"{counts}: the configuration has no [counting] zones or lines: not written")

        def every_tile(live: set[str]) -> bool:
            return set(range(tiles)) <= {int(k.split("/")[-2]) for k in live}

        log(f"stream {stream}: waiting for workers on all {tiles} tiles of {grid_text}")
        deadline = time.monotonic() + wait_timeout
        while not workers.wait_until(every_tile, min(0.1, deadline - time.monotonic())):
            if stop():
                return counters
            if time.monotonic() > deadline:
                have = {int(k.split("/")[-2]) for k in workers.keys()}  # noqa: SIM118
                raise CrowdtrackError(
                    f"no worker for tiles {sorted(set(range(tiles)) - have)} of "
                    f"{grid_text} within {wait_timeout:g} s; start `crowdtrack tracker "
                    f"--stream {stream} --tiles {grid_text} --tile T` for each")
        stack.enter_context(declare_token(session, keys.alive(stream, "merger",
                                                              str(session.zid()))))
        log("every tile has a worker; ready")
        counters.state = "running"
        try:
            assign_pub = stack.enter_context(qos.declare_publisher(session, keys.assign(stream),
                                                                   qos.SEEDS))
            stack.enter_context(session.declare_subscriber(keys.checkpoint_any(stream),
                                                           inbox.callback((Handoff,))))
            stack.enter_context(session.declare_subscriber(keys.ready_any(stream),
                                                           inbox.callback((Ready,))))
            trackers = stack.enter_context(Presence(session, keys.alive_any(stream, "tracker")))
            failover = _Failover(stream, tiles, workers, assign_pub, inbox, counters, log,
                                 trackers)
            _serve(session, stream, tiling, config, inbox, tracks_pub, state_pub,
                   counters, frames, tile_timeout, log, stop,
                   Path(checkpoint) if checkpoint else None, failover, counting)
        except KeyboardInterrupt:
            pass
        finally:
            counters.dropped.update(inbox.drops.counts)
            counters.bytes_in.update(inbox.sizes)
            if out is not None and frames:  # kept in memory: --out is for offline jobs
                write_tracks(out, tracks_table(frames))
                log(f"{out}: {len(frames)} frames")
            if counting is not None:
                counting.write(log)
            if stats is not None:
                Path(stats).write_text(json.dumps(counters.summary(), indent=2) + "\n")
            log(counters.line())
    return counters


class _Failover:
    """The tile schedule (:class:`crowdtrack.cluster.schedule.TileSchedule`: failover,
    rebalancing, whose answers count) fed from the liveliness tokens and the Ready
    messages, its orders published as Assign messages with the tile's last checkpoint.
    Called by the serving thread only."""

    def __init__(self, stream, tiles, workers: Presence, assign_pub, inbox, counters, log,
                 trackers: Presence | None = None):
        self.stream, self.workers, self.trackers = stream, workers, trackers
        self.pub, self.inbox, self.counters, self.log = assign_pub, inbox, counters, log
        self.schedule = TileSchedule(tiles, move_timeout=inbox.limits.move_timeout, log=log)
        inbox.accepts = self.schedule.accepts

    def seen(self) -> Seen:
        """The tile tokens (``alive/tile/<t>/<worker>``) and process tokens now."""
        tokens = []
        for k in self.workers.keys():  # noqa: SIM118 - a method, not a dict
            *_, t, w = k.split("/")
            tokens.append((int(t), w))
        procs = ([k.rsplit("/", 1)[-1] for k in self.trackers.keys()]  # noqa: SIM118
                 if self.trackers is not None else [])
        return Seen.of(tokens, procs)

    def expected(self, frames) -> dict[int, set[int]]:
        """Frame -> the tiles whose answers the merger waits for."""
        return self.schedule.expected(frames, self.seen())

    def moves(self) -> tuple[Move, ...]:
        """The hand-overs to list in the next State."""
        return tuple(Move(tile=t, first=f, worker=w) for t, f, w in self.schedule.moves())

    def owner_list(self) -> tuple[tuple[int, str], ...]:
        """``(tile, worker)`` of the tiles given to a worker after the start (for State)."""
        return self.schedule.owners()

    def restore(self, moves, last: int) -> None:
        """Hand-overs listed in the State a restarted merger resumes from."""
        self.schedule.restore(((m.tile, m.first, m.worker) for m in moves), last,
                              self.seen(), time.monotonic())

    def tick(self, last: int) -> None:
        """After frame ``last`` was merged: fix the hand-over frames of workers now ready,
        then publish what the schedule decides."""
        readies, self.inbox.readies = self.inbox.readies, []
        for r in readies:
            self.schedule.ready(r.tile, r.worker, r.frame, last)
        for o in self.schedule.tick(last, self.seen(), time.monotonic()):
            self.pub.put(Assign(stream=self.stream, frame=o.frame, tile=o.tile,
                                worker=o.worker, source=o.source,
                                checkpoint=self.inbox.checkpoints.get(o.tile, b"")).encode())
        self.counters.failovers = self.schedule.failovers
        self.counters.rebalanced = self.schedule.rebalanced


_EVER: dict[int, np.ndarray] = {}  # len(ever) -> its sorted array: re-sorted on change only


class _StatePublisher:
    """Each tile's part of the merged state (:func:`tile_parts`), on ``state/<tile>``: a
    worker receives its tiles' regions only, not every target once per worker (8
    workers took 8 copies of the whole state through the router, 6 MB a frame at 2,700
    people)."""

    def __init__(self, session, stack: ExitStack, stream: str, tiles: int,
                 config: TrackerConfig) -> None:
        self.stream, self.config = stream, config
        self.pubs = [stack.enter_context(qos.declare_publisher(
            session, keys.tile_state(stream, t), qos.PIPELINE)) for t in range(tiles)]

    def put(self, st: State, merger: TileMerger) -> int:
        """Publish ``st`` (a whole State) cut into ``merger``'s tiles' parts; the bytes
        sent."""
        halo = halo_width(self.config, merger.size)
        sent = 0
        for t, arrays in iter_tile_parts(st.arrays, merger.grid, halo):  # each as cut
            payload = State(stream=st.stream, frame=st.frame, ts=st.ts, arrays=arrays,
                            moves=st.moves, owners=st.owners, tile=t).encode()
            self.pubs[t].put(payload)
            sent += len(payload)
        return sent


def _save_checkpoint(path: Path, frame: int, state_payload: bytes, merger: TileMerger,
                     counting: _Counting | None = None) -> None:
    """Atomically: the frame, its State message, the users' ids used, the detector's next
    id, the grid and size, and the counts so far (``count_*``: a restarted merger goes on
    counting)."""
    ever = _EVER.get(len(merger.ever))
    if ever is None:
        _EVER.clear()
        ever = _EVER[len(merger.ever)] = np.array(sorted(merger.ever), np.int64)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as fh:
        np.savez(fh, frame=np.int64(frame), state=np.frombuffer(state_payload, np.uint8),
                 ever=ever, next_id=np.int64(merger.next_id),
                 grid=np.array([merger.grid.width, merger.grid.height], np.int64),
                 size=np.float64(merger.size),
                 **({f"count_{k}": v for k, v in counting.counter.state().items()}
                    if counting is not None else {}))
    os.replace(tmp, path)


def _load_checkpoint(path: Path, config, tiling: Tiling, stream: str,
                     counting: _Counting | None = None):
    """``(frame, State payload, TileMerger)`` from a checkpoint; InputError if unreadable.
    ``counting`` goes on from the counts saved (if any, and of the same zones and lines)."""
    try:
        with np.load(path) as z:
            frame, payload = int(z["frame"]), z["state"].tobytes()
            ever, (width, height), size = z["ever"], z["grid"].tolist(), float(z["size"])
            next_id = int(z["next_id"]) if "next_id" in z.files else None  # older: derived
            counts = {k[6:]: z[k] for k in z.files if k.startswith("count_")}
        st = parse(payload, expect=State)
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"{path}: not a merger checkpoint ({exc}); remove it to start "
                         "afresh") from None
    if st.stream != stream:
        raise InputError(f"{path}: a checkpoint of stream {st.stream!r}, not {stream!r}")
    if counting is not None and counts:
        try:
            counting.counter.restore(counts)
        except (ValueError, KeyError):
            raise InputError(f"{path}: its counts are of other [counting] zones or lines; "
                             "remove it to start afresh, or use the configuration it was "
                             "made with") from None
    grid = tiling.grid(int(width), int(height))
    return frame, payload, TileMerger.restored(st.dynamics(), config, grid, size, ever,
                                               next_id)


def _serve(session, stream, tiling, config, inbox: _Inbox, tracks_pub, state_pub, counters,
           frames, tile_timeout, log, stop, checkpoint: Path | None = None,
           failover: _Failover | None = None, counting: _Counting | None = None) -> None:
    tiles = tiling.rows * tiling.cols
    merger = None
    last = 0
    if checkpoint is not None and checkpoint.is_file():
        last, payload, merger = _load_checkpoint(checkpoint, config, tiling, stream, counting)
        inbox.last = last
        if failover is not None:  # hand-overs in flight when the last merger stopped
            failover.restore(parse(payload, expect=State).moves, last)
        # for workers that wait for it; a state applied already is ignored
        state_pub.put(parse(payload, expect=State), merger)
        log(f"resuming from {checkpoint} after frame {last} ({len(merger.dyn)} targets)")
        seeds = None
        # births put while no merger ran (or held by the one that died): ingest keeps
        # them and answers them again; its queryable may take a moment to be reachable
        deadline = time.monotonic() + 10.0
        answered = False
        while not answered and time.monotonic() < deadline and not stop():
            # every reply counts: they share one key, which zenoh would otherwise
            # consolidate to the latest
            for reply in session.get(f"{keys.seeds(stream)}?after={last}", timeout=0.5,
                                     consolidation=zenoh.ConsolidationMode.NONE):
                if reply.ok is not None:
                    answered = True
                    inbox.take(reply.ok)
        held = sum(len(m.ids) for m in inbox.births)
        log(f"births after frame {last} from ingest: {held}" if answered else
            "no answer from ingest's seeds queryable: births put while no merger ran "
            "(if any) are lost")
    else:
        while inbox.seeds is None:
            if stop():
                return
            for reply in session.get(keys.seeds(stream), timeout=0.5):
                if reply.ok is not None:
                    inbox.take(reply.ok)
            inbox.pump(0.005)  # or from ingest's put
        s = inbox.seeds
        seeds = SeedTable(ids=s.ids, xy=np.stack([s.x, s.y], axis=1),
                          wh=np.stack([s.w, s.h], axis=1))
        first = FrameTracks(frame=0, ids=seeds.ids.copy(), xy=seeds.xy.copy(),
                            wh=seeds.wh.copy(), score=np.ones(len(seeds.ids)),
                            state=np.full(len(seeds.ids), "active"),
                            ended=np.zeros(0, np.int64))
        if frames is not None:
            frames.append(first)
        tracks_pub.put(_tracks_msg(stream, 0, 0.0, first).encode())
        if counting is not None:
            counting(0, 0.0, first)
        log(f"{len(seeds.ids)} seeds; tracks of frame 0 published")
    t_start = time.monotonic()
    first_seen: dict[int, float] = {}
    while not stop():
        inbox.pump(0.0)
        pending = {g: ps for g, ps in inbox.proposals.items() if g > last}
        now = time.monotonic()
        for g in pending:
            first_seen.setdefault(g, now)
        # the first frame every tile answered, or the oldest one waited for too long; frames
        # skipped by live mode never come, and older incomplete ones give way to it
        if failover is not None:
            failover.tick(last)
            expected = failover.expected(pending)
        else:
            expected = {g: set(range(tiles)) for g in pending}
        # the first frame every live tile answered, or the oldest one waited for too long;
        # frames skipped by live mode never come, and older incomplete ones give way to it
        done = [g for g, ps in pending.items() if expected[g] and expected[g] <= set(ps)]
        late = [g for g in pending if now - first_seen[g] > tile_timeout]
        if not done and not late:
            # woken by the next message, or after a tick for time-outs and liveliness
            wait = min([0.05, *(first_seen[g] + tile_timeout - now for g in pending)])
            inbox.pump(max(wait, 0.001))
            continue
        f = min(done + late)
        got = pending[f]
        if len(got) < tiles and f in late:
            log(f"frame {f}: no answer from tiles {sorted(set(range(tiles)) - set(got))} "
                f"after {tile_timeout:g} s; merging without them")
        if merger is None:
            p = next(iter(got.values()))
            grid = tiling.grid(p.width, p.height)
            try:
                merger = TileMerger(seeds, config, grid, stream_size(seeds))
            except ValueError as exc:  # seeds in the detector's id range
                raise InputError(f"stream {stream}: {exc}") from None
        born = _births_for(inbox, merger, f, counters, log)
        result = merger.merge({t: _answer(p) for t, p in got.items()}, frame=f, births=born)
        ts = next(iter(got.values())).ts
        st = State(stream=stream, frame=f, ts=ts,
                   arrays={**result.state, "ended": result.tracks.ended},
                   moves=failover.moves() if failover is not None else (),
                   owners=failover.owner_list() if failover is not None else ())
        counters.state_bytes += state_pub.put(st, merger)
        ft = result.tracks
        if frames is not None:
            frames.append(ft)
        payload = _tracks_msg(stream, f, ts, ft, result.ended).encode()
        tracks_pub.put(payload)
        if counting is not None:
            counting(f, ts, ft)
        counters.tracks_bytes += len(payload)
        if checkpoint is not None:  # after the tracks: a restart resumes after this frame
            _save_checkpoint(checkpoint, f, st.encode(), merger, counting)
        published = min(p.frame_published for p in got.values())
        counters.latency.append(time.time() - published)
        counters.frames += 1
        counters.missing += result.missing
        counters.conflicts += result.conflicts
        counters.detected += result.detected
        counters.unconfirmed += result.unconfirmed
        counters.foreign += result.foreign
        counters.seconds = time.monotonic() - t_start
        counters.skipped += f - last - 1
        counters.frame, counters.targets = f, len(ft.ids)
        counters.newest = max(pending)
        for g in [g for g in inbox.proposals if g <= f]:
            inbox.proposals.pop(g)
        for g in [g for g in first_seen if g <= f]:
            first_seen.pop(g)
        last = f
        inbox.last = f
