"""Progress of long runs on stderr: a bar with the rate and the time left on a terminal,
and, where asked (``lines=True``), one plain line every few seconds when stderr is not
a terminal (a log file, CI)."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress", "format_eta"]


def format_eta(seconds: float | None) -> str:
    """``"1:05:03"``, ``"4:07"`` or ``"12 s"``; ``"?"`` when unknown."""
    if seconds is None or not seconds >= 0 or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class Progress:
    """Call with ``(done, total)`` (``total`` None: unknown); :meth:`close` at the end.

    On a terminal the bar is redrawn at most ~10 times a second: ``label [####--] 120/500
    frames 9.8/s ETA 39 s``. Elsewhere, with ``lines``, one line every ``every`` seconds
    and one at the end (``label: 120/500 frames, 9.8 frames/s, ETA 39 s``); without, it
    is silent there.

    Args:
        label: what is being done, shown first.
        unit: what is counted (``"frames"``).
        enabled: force on/off; default is on when stderr is a terminal, or ``lines``.
        lines: print plain lines when stderr is not a terminal.
        every: seconds between those lines.
        stream: where to write (default ``sys.stderr``).
    """

    def __init__(self, label: str, unit: str = "frames", enabled: bool | None = None, *,
                 lines: bool = False, every: float = 5.0, stream=None) -> None:
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = (self.tty or lines) if enabled is None else enabled
        self.every = float(every)
        self._t0 = time.perf_counter()
        self._last = 0.0
        self._first: tuple[float, int] | None = None  # (time, done) the rate counts from
        self._shown: tuple[int, int | None] | None = None
        self._closed = False

    def rate(self, done: int) -> float:
        """Units a second since the first unit was done (the start-up left out)."""
        if self._first is None:
            return 0.0
        t, d = self._first
        elapsed = time.perf_counter() - t
        return (done - d) / elapsed if elapsed > 0 and done > d else 0.0

    def __call__(self, done: int, total: int | None) -> None:
        if not self.enabled or self._closed:
            return
        now = time.perf_counter()
        if self._first is None:
            if done <= 0:
                return
            # the clock starts at the first unit done; it counts from the start
            self._first = (self._t0, 0) if done == 1 else (now, done)
            if not self.tty:  # the first line once there is a rate to tell
                self._last = now
        finished = total is not None and done >= total
        gap = 0.1 if self.tty else self.every
        if not finished and now - self._last < gap:
            return
        self._last = now
        self._shown = (done, total)
        self.stream.write(self._text(done, total))
        if finished:
            self._end()
        self.stream.flush()

    def _text(self, done: int, total: int | None) -> str:
        rate = self.rate(done)
        eta = (total - done) / rate if total is not None and rate > 0 else None
        if self.tty:
            if total:
                width = 30
                fill = int(width * min(done, total) / total)
                bar = "[" + "#" * fill + "-" * (width - fill) + "] "
            else:
                bar = ""
            of = f"/{total}" if total is not None else ""
            left = f" ETA {format_eta(eta)}" if total is not None else ""
            return f"\r{self.label} {bar}{done}{of} {self.unit} {rate:6.1f}/s{left}\x1b[K"
        of = f"/{total}" if total is not None else ""
        left = f", ETA {format_eta(eta)}" if total is not None and done < total else ""
        return f"{self.label}: {done}{of} {self.unit}, {rate:.1f} {self.unit}/s{left}\n"

    def _end(self) -> None:
        if self.tty:
            self.stream.write("\n")
        self._closed = True

    def close(self, done: int | None = None, total: int | None = None) -> None:
        """The last state (``done``, ``total``; default the last shown), then the end."""
        if not self.enabled or self._closed:
            return
        if done is None and self._shown is None:
            self._closed = True
            return
        if done is None:
            done, total = self._shown
        self.stream.write(self._text(done, total))
        self._end()
        self.stream.flush()
