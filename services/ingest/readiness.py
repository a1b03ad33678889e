"""When ingest may publish: the readiness condition before frame 0 and the credit window.

The merger plugs in here (docs/PROTOCOL.md, "Flow control"):

1. **Readiness.** Before frame 0 ingest waits until :func:`consumers_ready`: a
   liveliness token under ``crowdtrack/<stream>/alive/merger/*`` (the merger
   declares it once every tile has a live worker, its tracks publisher is
   declared and it is subscribed to the proposals) *and* a subscriber for every
   frames key ingest publishes on. ``--no-wait`` drops the merger part. Offline,
   a timeout is an error; live (``--realtime``), ingest starts anyway.
2. **Credit.** With a window of K frames, frame f is published only once a
   Tracks message for a frame >= f - K has been seen on
   ``crowdtrack/<stream>/tracks`` (:class:`CreditWindow`). The merger must
   publish one Tracks message for every frame, in frame order, even when it
   holds no target; in offline mode with BLOCK, so none is lost.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Sequence

import zenoh

from crowdtrack.net.presence import Presence
from crowdtrack.wire.codec import WireError
from crowdtrack.wire.messages import Tracks, parse

__all__ = ["CreditWindow", "consumers_ready"]


def consumers_ready(merger: Presence | None, publishers: Sequence[zenoh.Publisher]) -> str | None:
    """None when the pipeline can take frame 0, else what is still missing (for the log).

    Args:
        merger: the live merger tokens (``Presence`` on ``keys.alive_any(stream,
            "merger")``), or None not to wait for a merger (``--no-wait``).
        publishers: ingest's frames publishers; each needs a matching subscriber.
    """
    if merger is not None and not merger.keys():
        return f"a merger (a liveliness token on {merger.pattern})"
    missing = [str(p.key_expr) for p in publishers if not p.matching_status.matching]
    if missing:
        return f"a subscriber of {', '.join(missing)}"
    return None


class CreditWindow:
    """Frame ``f`` may go out once tracks of frame ``f - window`` have been seen.

    Feed it the samples of the tracks key (:meth:`on_sample`, a zenoh callback);
    messages that do not parse are counted in :attr:`errors` (by category) and
    dropped. ``window = 0`` allows every frame.
    """

    def __init__(self, stream: str, window: int) -> None:
        self.stream = stream
        self.window = window
        self.errors: Counter[str] = Counter()
        self.first_error: dict[str, str] = {}
        self._seen = -1
        self._newest = 0  # the newest frame being published (frame 0's tracks: the seeds)
        self._sent: deque[int] = deque()  # frames published whose tracks are not in yet
        self._cond = threading.Condition()

    @property
    def seen(self) -> int:
        """The highest frame whose tracks have arrived (-1: none yet)."""
        with self._cond:
            return self._seen

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh callback for the tracks key."""
        try:
            msg = parse(sample.payload.to_bytes(), expect=Tracks)
        except WireError as exc:
            with self._cond:
                self.errors[exc.category] += 1
                self.first_error.setdefault(exc.category, str(exc))
            return
        if msg.stream != self.stream:
            with self._cond:
                self.errors["invalid"] += 1
                self.first_error.setdefault("invalid", f"tracks of stream {msg.stream!r} on "
                                            f"the key of {self.stream!r}")
            return
        self.saw(msg.frame)

    def publishing(self, frame: int) -> None:
        """``frame`` is about to go out: tracks of it may come from now on."""
        with self._cond:
            self._newest = max(self._newest, frame)

    def saw(self, frame: int) -> None:
        """Record tracks of ``frame``. Tracks of a frame not published yet cannot be the
        merger's: counted (``ahead of ingest``) and ignored, so nothing a subscriber
        publishes can open the window past what was sent."""
        with self._cond:
            if frame > self._newest:
                self.errors["ahead of ingest"] += 1
                self.first_error.setdefault("ahead of ingest", f"tracks of frame {frame}, "
                                            f"ingest has published up to {self._newest}")
                return
            if frame > self._seen:
                self._seen = frame
                self._cond.notify_all()

    def allows(self, frame: int) -> bool:
        """Whether ``frame`` may be published now (offline: frames go out in order)."""
        with self._cond:
            return self.window == 0 or self._seen >= frame - self.window

    def sent(self, frame: int) -> None:
        """Record that ``frame`` was published (for :meth:`allows_live`)."""
        with self._cond:
            self._sent.append(frame)
            self._newest = max(self._newest, frame)

    def allows_live(self) -> bool:
        """Live mode: whether fewer than ``window`` published frames still await their
        tracks. Counted in frames sent, not in source indices: frames dropped before
        they went out never come back, so counting indices would starve the pipeline."""
        with self._cond:
            while self._sent and self._sent[0] <= self._seen:
                self._sent.popleft()
            return self.window == 0 or len(self._sent) < self.window

    def wait(self, frame: int, timeout: float) -> bool:
        """Block until tracks of ``frame`` (not ``frame - window``) have been seen, or
        ``timeout`` s pass without any new tracks (False)."""
        with self._cond:
            last_change = time.monotonic()
            last = self._seen
            while self._seen < frame:
                if self._seen != last:
                    last, last_change = self._seen, time.monotonic()
                left = last_change + timeout - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.25))
            return True

    def wait_for_credit(self, frame: int, timeout: float) -> bool:
        """Block until ``frame`` is allowed, or no tracks arrive for ``timeout`` s (False)."""
        return self.window == 0 or self.wait(frame - self.window, timeout)
