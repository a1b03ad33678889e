"""The ingest loop: decode a source, publish seeds and frames (or tile crops) over zenoh."""

from __future__ import annotations

import sys
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crowdtrack.errors import CrowdtrackError, InputError
from crowdtrack.ingest.config import IngestConfig
from crowdtrack.ingest.readiness import CreditWindow, consumers_ready
from crowdtrack.io.tables import read_births, read_seeds
from crowdtrack.io.video import open_timed_video
from crowdtrack.net import qos
from crowdtrack.net.health import Health
from crowdtrack.net.presence import Presence, declare_token
from crowdtrack.net.session import open_session, poll_until
from crowdtrack.tiling import Grid, parse_tiling
from crowdtrack.wire import keys
from crowdtrack.wire.messages import Frame, Seeds

__all__ = ["Counters", "IngestPlan", "plan_ingest", "run_ingest"]


def _log(text: str) -> None:
    print(f"crowdtrack ingest: {text}", file=sys.stderr, flush=True)


@dataclass
class Counters:
    """What one ingest run did (logged on one line at the end).

    Attributes:
        frames: source frames published (each as one or more messages).
        messages: Frame messages put (one per tile crop per frame).
        bytes: payload bytes put.
        late: frames dropped for being late (``--realtime``: decoding fell behind
            the source clock by more than a frame period).
        behind: frames dropped because the pipeline was more than ``window``
            frames behind (``--realtime``).
        decode_errors: messages received on the tracks key that were dropped (did not
            parse, or were of a frame not published yet).
        credit_wait: seconds spent waiting for credit (offline).
        seconds: wall time from frame 0 to the end.
    """

    frames: int = 0
    messages: int = 0
    bytes: int = 0
    late: int = 0
    behind: int = 0
    decode_errors: int = 0
    credit_wait: float = 0.0
    seconds: float = 0.0
    frame: int = -1  # the last frame published
    state: str = "starting"

    def report(self, credit: CreditWindow) -> tuple[str, int, dict]:
        """``(state, frame, counters)`` for the health reports."""
        lag = self.frame - credit.seen if self.frame >= 0 and credit.seen >= 0 else 0
        return (self.state, self.frame, {
            "frames_out": self.frames, "messages": self.messages,
            "mb_out": round(self.bytes / 1e6, 1),
            "dropped": {"late": self.late, "behind": self.behind},
            "decode_errors": sum(credit.errors.values()),
            "credit_wait_s": round(self.credit_wait, 2), "lag": lag})

    def line(self, stream: str) -> str:
        """The one-line summary."""
        rate = self.frames / max(self.seconds, 1e-9)
        return (f"stream {stream}: {self.frames} frames published ({self.messages} messages, "
                f"{self.bytes / 1e6:.1f} MB) in {self.seconds:.1f} s ({rate:.1f} frames/s); "
                f"dropped {self.late + self.behind} ({self.late} late, {self.behind} pipeline "
                f"behind); {self.decode_errors} tracks messages dropped; {self.credit_wait:.1f} s "
                "waiting for credit")


@dataclass(frozen=True)
class IngestPlan:
    """What will be published, worked out before any network traffic.

    Attributes:
        grid: the tiling (1x1 without ``--tiles``).
        tiled: whether frames go out as tile crops (``frames/<t>``) or whole (``frames/all``).
        crops: ``(x0, y0, x1, y1)`` of each message of a frame, px.
        keys: the frames key of each message.
    """

    grid: Grid
    tiled: bool
    crops: tuple[tuple[int, int, int, int], ...]
    keys: tuple[str, ...]


def plan_ingest(stream: str, width: int, height: int, config: IngestConfig) -> IngestPlan:
    """The crops and keys of every frame of a ``width x height`` source."""
    if config.tiles is None:
        grid = Grid(width, height, 1, 1)
        return IngestPlan(grid, False, ((0, 0, width, height),), (keys.frames(stream),))
    grid = parse_tiling(config.tiles).grid(width, height)
    return IngestPlan(grid, True, tuple(grid.crop(t, config.margin) for t in range(grid.tiles)),
                      tuple(keys.frames(stream, t) for t in range(grid.tiles)))


def _seeds_message(stream: str, path: str | Path, width: int, height: int) -> Seeds:
    s = read_seeds(path)
    x, y = s.xy[:, 0], s.xy[:, 1]
    out = np.flatnonzero((x < 0) | (y < 0) | (x >= width) | (y >= height))
    if out.size:
        i = int(out[0])
        raise InputError(f"{path}: id {s.ids[i]} at ({x[i]:g}, {y[i]:g}) is outside the "
                         f"{width}x{height} video ({out.size} outside); is this the seeds "
                         "file of this video?")
    return Seeds(stream=stream, frame=0, ids=s.ids, x=x, y=y, w=s.wh[:, 0], h=s.wh[:, 1],
                 width=width, height=height)


def run_ingest(source: str, stream: str, config: IngestConfig, *,
               seeds: str | Path | None = None, births: str | Path | None = None,
               log=_log) -> Counters:
    """Publish ``source`` on ``stream`` as ``config`` says; returns the counters.

    Bad input (source, seeds, stream name, tiles) fails before the session opens,
    with :class:`InputError`; no consumers before the timeout, or no tracks for
    ``stall_timeout`` s while the window is full, is a :class:`CrowdtrackError`.
    """
    keys.check_stream(stream)
    info, video = open_timed_video(source)
    plan = plan_ingest(stream, info.width, info.height, config)
    seeds_msg = _seeds_message(stream, seeds, info.width, info.height) if seeds else None
    born = read_births(births) if births else None
    counters = Counters()
    credit = CreditWindow(stream, config.window if config.wait else 0)
    frames_qos = qos.FRAMES_LIVE if config.realtime else qos.FRAMES_OFFLINE
    what = (f"{plan.grid.rows}x{plan.grid.cols} tiles (margin {config.margin} px) on "
            f"{keys.frames_any(stream)}" if plan.tiled else f"whole frames on {plan.keys[0]}")
    log(f"{info.source}: {info.width}x{info.height} @ {info.fps:g} fps"
        f"{f', {info.frames} frames' if info.frames else ''}; {what}, {config.encoding}; "
        f"{'realtime' if config.realtime else 'offline'}"
        f"{f', window {credit.window}' if credit.window else ''}")
    with ExitStack() as stack:
        session = stack.enter_context(open_session(config.zenoh))
        stack.enter_context(declare_token(session, keys.alive(stream, "ingest",
                                                              str(session.zid()))))
        stack.enter_context(session.declare_subscriber(keys.tracks(stream), credit.on_sample))
        publishers = [stack.enter_context(qos.declare_publisher(session, k, frames_qos))
                      for k in plan.keys]
        if seeds_msg is not None or born is not None:
            seeds_payload = seeds_msg.encode() if seeds_msg is not None else b""
            seeds_key = keys.seeds(stream)
            seeds_pub = stack.enter_context(qos.declare_publisher(session, seeds_key, qos.SEEDS))

            held: dict[int, bytes] = {}  # births published, by frame, until long merged
            held_lock = threading.Lock()

            def answer(query) -> None:
                # the frame-0 seeds; with ``?after=F`` (a merger resuming after frame F)
                # also the births of later frames published so far: put while no merger
                # ran, they would be lost
                after_text = query.parameters.get("after")
                with query:
                    if seeds_payload:
                        query.reply(seeds_key, seeds_payload)
                    if after_text is not None:
                        try:
                            after_frame = int(after_text)
                        except ValueError:
                            return
                        with held_lock:
                            replay = [b for g, b in sorted(held.items()) if g > after_frame]
                        for b in replay:
                            query.reply(seeds_key, b)

            stack.enter_context(session.declare_queryable(seeds_key, answer))
        merger = (stack.enter_context(Presence(session, keys.alive_any(stream, "merger")))
                  if config.wait else None)
        stack.enter_context(Health(session, stream, "ingest", str(session.zid()),
                                   lambda: counters.report(credit)))
        try:
            counters.state = "waiting"
            _wait_ready(merger, publishers, config, log)
            counters.state = "running"
            if seeds_msg is not None:
                seeds_pub.put(seeds_payload)
            after = None
            if born is not None:
                def after(f: int) -> None:  # births seen in frame f, right after it
                    ids, xy, wh = born.at(f)
                    if ids.size:
                        payload = Seeds(stream=stream, frame=f, ids=ids, x=xy[:, 0],
                                        y=xy[:, 1], w=wh[:, 0], h=wh[:, 1]).encode()
                        with held_lock:  # kept for a resuming merger (bounded: see below)
                            held[f] = payload
                        seeds_pub.put(payload)
                    with held_lock:  # merged long ago (tracks seen): no merger resumes there
                        for g in [g for g in held if g < credit.seen - _HELD_FRAMES]:
                            held.pop(g)
            _publish(video, stream, info, plan, config, publishers, credit, counters, log,
                     after=after)
        finally:
            counters.decode_errors = sum(credit.errors.values())
            for category, text in credit.first_error.items():
                log(f"dropped {credit.errors[category]} {category} message(s) on "
                    f"{keys.tracks(stream)}, the first: {text}")
            log(counters.line(stream))
    return counters


#: births are kept for a resuming merger until tracks this many frames later were seen
_HELD_FRAMES = 64


def _wait_ready(merger: Presence | None, publishers, config: IngestConfig, log) -> None:
    """Wait for :func:`consumers_ready`; offline a timeout is an error, live a warning."""
    missing = consumers_ready(merger, publishers)
    if missing is None:
        return
    log(f"waiting up to {config.wait_timeout:g} s for {missing}")
    if poll_until(lambda: consumers_ready(merger, publishers) is None, config.wait_timeout,
                  interval=0.01):
        return
    missing = consumers_ready(merger, publishers)
    if config.realtime:
        log(f"starting without {missing} after {config.wait_timeout:g} s (--wait-timeout); "
            "frames nobody receives are lost")
        return
    hint = ("start the merger and tracker workers of this stream, or pass --no-wait"
            if merger is not None and not merger.keys()
            else "start the consumers of this stream (or check --connect/--listen)")
    raise CrowdtrackError(f"gave up after {config.wait_timeout:g} s (--wait-timeout) waiting "
                          f"for {missing}; {hint}")


def _publish(video, stream: str, info, plan: IngestPlan, config: IngestConfig, publishers,
             credit: CreditWindow, counters: Counters, log, after=None) -> None:
    period = 1.0 / info.fps
    pace = config.realtime and not info.source.isdigit() and "://" not in info.source
    t_start = ts0 = None
    last = -1
    for f, (ts, img) in enumerate(video):
        if config.frames is not None and f >= config.frames:
            break
        if img.shape[:2] != (info.height, info.width):
            raise InputError(f"{info.source}: frame {f} is {img.shape[1]}x{img.shape[0]}, the "
                             f"video started at {info.width}x{info.height}")
        now = time.monotonic()
        if t_start is None:
            t_start, ts0 = now, ts
        elif config.realtime:
            if pace:
                due = t_start + (ts - ts0)
                if now < due:
                    time.sleep(due - now)
                elif now - due > period:
                    counters.late += 1
                    if after is not None:  # its births still count: born at the next merge
                        after(f)
                    continue
            if not credit.allows_live():
                counters.behind += 1
                if after is not None:
                    after(f)
                continue
        else:
            if config.rate is not None and now < t_start + f / config.rate:
                time.sleep(t_start + f / config.rate - now)  # paced offline: nothing dropped
            if not credit.allows(f):
                t0 = time.monotonic()
                ok = credit.wait_for_credit(f, config.stall_timeout)
                counters.credit_wait += time.monotonic() - t0
                if not ok:
                    raise CrowdtrackError(_stall_message(stream, f, credit, config))
        published = time.time()
        credit.publishing(f)
        for t, ((x0, y0, x1, y1), pub) in enumerate(zip(plan.crops, publishers, strict=True)):
            crop = img[y0:y1, x0:x1]
            msg = Frame.from_image(stream, f, ts, crop, width=info.width, height=info.height,
                                   tile=t if plan.tiled else -1, origin=(x0, y0),
                                   grid=(plan.grid.rows, plan.grid.cols),
                                   margin=config.margin if plan.tiled else 0,
                                   encoding=config.encoding, level=config.level,
                                   published=published)
            payload = msg.encode()
            pub.put(payload)
            counters.messages += 1
            counters.bytes += len(payload)
        credit.sent(f)
        if after is not None:
            after(f)
        counters.frames += 1
        counters.frame = last = f
        counters.seconds = time.monotonic() - t_start
    if last >= 0 and credit.window and not config.realtime:
        t0 = time.monotonic()
        ok = credit.wait(last, config.stall_timeout)
        counters.credit_wait += time.monotonic() - t0
        if not ok:
            raise CrowdtrackError(_stall_message(stream, last + credit.window, credit, config))
    if t_start is not None:
        counters.seconds = time.monotonic() - t_start


def _stall_message(stream: str, frame: int, credit: CreditWindow, config: IngestConfig) -> str:
    need = frame - credit.window
    seen = "none yet" if credit.seen < 0 else f"the last for frame {credit.seen}"
    return (f"no tracks for frame {need} on {keys.tracks(stream)} within "
            f"{config.stall_timeout:g} s ({seen}); is the merger running? (--stall-timeout, "
            "or --no-wait to publish without credit)")
