"""Progress of long runs (``crowdtrack.progress``): a bar with the rate and ETA on a
terminal, plain lines every few seconds elsewhere."""

from __future__ import annotations

import io
import re

import pytest

from crowdtrack import progress as progress_mod
from crowdtrack.progress import Progress, format_eta


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def clock(monkeypatch):
    c = _Clock()
    monkeypatch.setattr(progress_mod.time, "perf_counter", c)
    return c


def test_eta_reads_as_seconds_minutes_and_hours():
    assert [format_eta(s) for s in (None, float("inf"), -1, 0, 12.4, 247, 3903)] == [
        "?", "?", "?", "0 s", "12 s", "4:07", "1:05:03"]


def test_lines_every_few_seconds_when_not_a_terminal(clock):
    out = io.StringIO()
    p = Progress("run", lines=True, every=5.0, stream=out)
    assert p.enabled and not p.tty
    clock.t += 2.0
    p(1, 100)  # the first frame: the clock starts at the start
    for done in range(2, 60):
        clock.t += 0.5
        p(done, 100)
    lines = out.getvalue().splitlines()
    # 2 s, then 58 frames over 29 s: a line every 5 s, none at the start
    assert len(lines) == 5, lines
    m = re.fullmatch(r"run: (\d+)/100 frames, ([\d.]+) frames/s, ETA (.+)", lines[-1])
    assert m, lines[-1]
    done, rate = int(m.group(1)), float(m.group(2))
    assert rate == pytest.approx(done / (2.0 + 0.5 * (done - 1)), rel=0.01)
    assert m.group(3) == format_eta((100 - done) / rate)
    p.close(100, 100)
    assert out.getvalue().splitlines()[-1].startswith("run: 100/100 frames, ")
    p(100, 100)  # closed: nothing more
    assert len(out.getvalue().splitlines()) == 6


def test_silent_when_not_a_terminal_unless_asked(clock):
    out = io.StringIO()
    p = Progress("track", stream=out)
    for done in range(1, 30):
        clock.t += 1.0
        p(done, 30)
    p.close()
    assert out.getvalue() == ""


def test_a_bar_with_the_rate_and_time_left_on_a_terminal(clock):
    out = _Tty()
    p = Progress("track", stream=out)
    for done in range(1, 11):
        clock.t += 0.5
        p(done, 10)
    text = out.getvalue()
    frames = [f for f in text.split("\r") if f]
    assert frames[0].startswith("track [###")
    assert "1/10 frames" in frames[0] and "ETA" in frames[0]
    assert frames[-1].startswith("track [" + "#" * 30 + "] 10/10 frames")
    assert text.endswith("\n")  # the bar is left on its line at the end
    assert "2.0/s" in frames[-1]  # 10 frames in 5 s


def test_an_unknown_total_counts_without_a_bar(clock):
    out = io.StringIO()
    p = Progress("run", lines=True, every=1.0, stream=out)
    for done in range(1, 5):
        clock.t += 1.0
        p(done, None)
    assert out.getvalue().splitlines()[-1] == "run: 4 frames, 1.0 frames/s"
