"""A one-line progress bar on stderr for long runs (silent when stderr is not a terminal)."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Call with ``(done, total)``; redraws at most ~10 times a second.

    Args:
        label: what is being done, shown before the bar.
        unit: what is counted (``"frames"``).
        enabled: force on/off; default is on when stderr is a terminal.
    """

    def __init__(self, label: str, unit: str = "frames", enabled: bool | None = None) -> None:
        self.label = label
        self.unit = unit
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._t0 = time.perf_counter()
        self._last = 0.0

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if done < total and now - self._last < 0.1:
            return
        self._last = now
        rate = done / max(now - self._t0, 1e-9)
        width = 30
        fill = int(width * done / max(total, 1))
        bar = "#" * fill + "-" * (width - fill)
        sys.stderr.write(
            f"\r{self.label} [{bar}] {done}/{total} {self.unit} {rate:6.1f}/s"
        )
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()
