"""Where a crowdtrack run's time goes, stage by stage (``bench speed --stages``).

The tracker is not edited: for the duration of one :func:`run_tracker` call the
functions and methods listed in :data:`STAGES` are replaced by timing wrappers
(and put back afterwards, also on errors). Names are looked up at run time; an
entry whose module, class or attribute does not exist (the core is being
refactored) is skipped and listed under ``missing``.

Time is **exclusive**: when a stage starts inside another (``Tracker.detect``
learning a new target's KCF model, say), the outer stage's clock pauses until
the inner one returns, so no time is counted twice and the stages add up to at
most the run's wall time; ``other`` is the rest (the per-frame glue of
``Tracker.step``/``propose``/``commit``, births, building the rows). Only calls
made on the thread that runs the profile are timed (the appearance model's worker
threads run inside a timed method's call anyway).

``decode`` is the time spent in ``next()`` of the frame stream that
``run_tracker`` gets from ``open_video`` (wrapped in the namespace of
``crowdtrack.tracking.command``); the first frame, decoded inside
``open_video`` before ``run_tracker`` starts its clock, is in neither. Should that
name go, decoding is timed separately on the same frames (``decode_source``:
"separate") and taken out of ``other``.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["ALIASES", "STAGES", "STAGE_NAMES", "StageClock", "patched", "profile_run",
           "table_row"]

#: (stage, module, attribute or "Class.method", kind): what each stage's clock wraps.
#: kind "call" times the call; "stream" times ``next()`` of the iterator that the
#: call returns as the second item of its ``(info, frames)`` result.
STAGES: tuple[tuple[str, str, str, str], ...] = (
    ("decode", "crowdtrack.tracking.command", "open_video", "stream"),
    ("features", "crowdtrack.tracking.patches", "features", "call"),
    ("appearance", "crowdtrack.tracking.appearance", "KCF.respond", "call"),
    ("appearance", "crowdtrack.tracking.appearance", "KCF.update", "call"),
    ("appearance", "crowdtrack.tracking.appearance", "KCF.update_from_last", "call"),
    ("appearance", "crowdtrack.tracking.appearance", "KCF.init", "call"),
    ("appearance", "crowdtrack.tracking.appearance", "NCC.respond", "call"),
    ("appearance", "crowdtrack.tracking.appearance", "NCC.update", "call"),
    ("appearance", "crowdtrack.tracking.appearance", "NCC.update_from_last", "call"),
    ("appearance", "crowdtrack.tracking.appearance", "NCC.init", "call"),
    ("candidates", "crowdtrack.tracking.candidates", "candidates", "call"),
    ("candidates", "crowdtrack.tracking.candidates", "linear_cost_map", "call"),
    ("candidates", "crowdtrack.tracking.candidates", "select_candidates", "call"),
    ("pairs", "crowdtrack.tracking.tracker", "Tracker.pair_matrix", "call"),
    ("solve", "crowdtrack.tracking.tracker", "solve_bqp", "call"),
    ("detector", "crowdtrack.tracking.entries", "MotionPeaks.__call__", "call"),
    ("detector", "crowdtrack.tracking.tracker", "Tracker.detect", "call"),
    ("dynamics", "crowdtrack.tracking.dynamics", "Dynamics.advance", "call"),
    ("dynamics", "crowdtrack.tracking.dynamics", "Dynamics.neighbour_prediction", "call"),
    ("dynamics", "crowdtrack.tracking.dynamics", "Dynamics.rebuild_groups", "call"),
    ("dynamics", "crowdtrack.tracking.dynamics", "Dynamics.update_mask", "call"),
)
#: Modules that import functions by name (``from x import f``): a function of
#: :data:`STAGES` is replaced in each of them that holds the same object too.
ALIASES: tuple[str, ...] = (
    "crowdtrack.tracking.tracker",
    "crowdtrack.tracking.command",
    "crowdtrack.tracking.tiled",
    "crowdtrack.tracking.entries",
    "crowdtrack.tracking.patches",
    "crowdtrack.tracking.candidates",
)
#: Stages in table order (``other`` = the run's wall time minus all of them).
STAGE_NAMES: tuple[str, ...] = tuple(dict.fromkeys(s for s, *_ in STAGES)) + ("other",)


class StageClock:
    """Exclusive wall seconds per stage (``time.perf_counter``) on one thread.

    :meth:`enter` pauses the stage running (if any) and starts ``stage``;
    :meth:`leave` stops the innermost stage and resumes the one it interrupted."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.thread = threading.get_ident()
        self._stack: list[list] = []  # [stage, perf_counter() when it last (re)started]

    def mine(self) -> bool:
        """Whether the calling thread is the one this clock times."""
        return threading.get_ident() == self.thread

    def enter(self, stage: str) -> None:
        """Start timing ``stage`` (pausing the stage it runs inside)."""
        now = time.perf_counter()
        if self._stack:
            outer = self._stack[-1]
            self.seconds[outer[0]] = self.seconds.get(outer[0], 0.0) + now - outer[1]
        self._stack.append([stage, now])
        self.calls[stage] = self.calls.get(stage, 0) + 1

    def leave(self) -> None:
        """Stop the innermost stage; the one it ran inside goes on from now."""
        now = time.perf_counter()
        stage, start = self._stack.pop()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - start
        if self._stack:
            self._stack[-1][1] = now

    def wrap(self, stage: str, fn: Callable) -> Callable:
        """``fn`` with its calls (on this clock's thread) timed as ``stage``."""

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            if not self.mine():
                return fn(*args, **kwargs)
            self.enter(stage)
            try:
                return fn(*args, **kwargs)
            finally:
                self.leave()

        return timed

    def wrap_stream(self, stage: str, fn: Callable) -> Callable:
        """``fn`` returning ``(info, frames)`` with ``next(frames)`` timed as ``stage``."""

        @functools.wraps(fn)
        def opened(*args, **kwargs):
            result = fn(*args, **kwargs)
            if not (isinstance(result, tuple) and len(result) == 2):
                return result
            info, frames = result
            return info, _TimedStream(frames, self, stage)

        return opened


class _TimedStream:
    """An iterator whose ``next()`` calls are timed as ``stage`` on ``clock``."""

    def __init__(self, frames: Iterator, clock: StageClock, stage: str) -> None:
        self._frames = iter(frames)
        self._clock = clock
        self._stage = stage

    def __iter__(self) -> _TimedStream:
        return self

    def __next__(self):
        if not self._clock.mine():
            return next(self._frames)
        self._clock.enter(self._stage)
        try:
            return next(self._frames)
        finally:
            self._clock.leave()

    def close(self) -> None:
        """Close the underlying stream (releases the video)."""
        close = getattr(self._frames, "close", None)
        if close is not None:
            close()


def _module(name: str):
    """The module ``name``, or None when it does not exist (any more)."""
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError:
        return None


def _patch_method(cls: type, name: str, make: Callable[[Callable], Callable],
                  undo: list) -> bool:
    """Replace ``cls.name`` (a plain, static or class method) by ``make(original)``;
    records how to put it back in ``undo``. False when there is no such method."""
    try:
        raw = inspect.getattr_static(cls, name)
    except AttributeError:
        return False
    if isinstance(raw, staticmethod | classmethod):
        new = type(raw)(make(raw.__func__))
    elif inspect.isfunction(raw):
        new = make(raw)
    else:
        return False
    own = name in vars(cls)
    setattr(cls, name, new)
    undo.append(functools.partial(setattr, cls, name, raw) if own
                else functools.partial(delattr, cls, name))
    return True


def _patch_function(module, name: str, make: Callable[[Callable], Callable],
                    undo: list) -> list[str] | None:
    """Replace function ``module.name`` by ``make(original)`` there and in every module
    of :data:`ALIASES` that holds the same object; returns the names of those other
    modules. None when there is no such function."""
    fn = getattr(module, name, None)
    if not callable(fn) or inspect.isclass(fn):
        return None
    new = make(fn)
    holders = [module] + [m for m in map(_module, ALIASES)
                          if m is not None and m is not module and getattr(m, name, None) is fn]
    for m in holders:
        setattr(m, name, new)
        undo.append(functools.partial(setattr, m, name, fn))
    return [m.__name__ for m in holders[1:]]


@contextmanager
def patched(clock: StageClock, stages=STAGES):
    """Wrap every entry of ``stages`` with ``clock`` for the duration of the block.

    Yields ``{"patched": [...], "missing": [...]}`` ("module:attribute" names, a
    function's other holders in brackets); everything is restored on leaving, in
    reverse order, errors included."""
    undo: list[Callable[[], None]] = []
    info: dict[str, list[str]] = {"patched": [], "missing": []}
    try:
        for stage, module_name, attr, kind in stages:
            make = functools.partial(clock.wrap_stream if kind == "stream" else clock.wrap,
                                     stage)
            module = _module(module_name)
            owner, _, name = attr.rpartition(".")
            ok, label = False, f"{module_name}:{attr}"
            if module is not None and owner:
                cls = getattr(module, owner, None)
                ok = inspect.isclass(cls) and _patch_method(cls, name, make, undo)
            elif module is not None:
                also = _patch_function(module, name, make, undo)
                ok = also is not None
                label += f" (also {', '.join(also)})" if also else ""
            info["patched" if ok else "missing"].append(label)
        yield info
    finally:
        for restore in reversed(undo):
            restore()


def profile_run(video: Path, seeds, frames: int, config=None,
                decode_seconds: Callable[[Path, int], float] | None = None) -> dict:
    """One ``run_tracker`` of ``frames`` frames with every stage timed.

    ``decode_seconds(video, frames)`` times decoding separately when the frame stream
    cannot be wrapped. Returns a JSON-ready dict: ``frames``, ``targets``,
    ``seconds`` (the run's own wall seconds, decoding included), ``ms_per_frame``
    (stage -> wall ms per frame, :data:`STAGE_NAMES` order, ``other`` last),
    ``total_ms_per_frame``, ``calls`` (stage -> calls), ``decode_source``
    ("in run" / "separate" / "none"), ``patched`` and ``missing``."""
    from crowdtrack.tracking.command import run_tracker
    from crowdtrack.tracking.config import TrackerConfig

    clock = StageClock()
    with patched(clock) as info:
        _, summary = run_tracker(str(video), seeds, config or TrackerConfig(), frames=frames)
    n = max(summary["frames"], 1)
    seconds = {s: clock.seconds.get(s, 0.0) for s in STAGE_NAMES[:-1]}
    source = "in run" if "decode" in clock.calls else "none"
    if source == "none" and decode_seconds is not None:
        seconds["decode"], source = decode_seconds(video, summary["frames"]), "separate"
    total = summary["seconds"]
    seconds["other"] = max(total - sum(seconds.values()), 0.0)
    return {
        "frames": summary["frames"],
        "targets": summary["targets"],
        "seconds": total,
        "ms_per_frame": {s: 1e3 * v / n for s, v in seconds.items()},
        "total_ms_per_frame": 1e3 * total / n,
        "calls": {s: clock.calls.get(s, 0) for s in STAGE_NAMES[:-1]},
        "decode_source": source,
        **info,
    }


def table_row(profile: dict) -> list:
    """Cells of one printed row: one per stage (ms/frame, :data:`STAGE_NAMES`), then total."""
    return [profile["ms_per_frame"][s] for s in STAGE_NAMES] + [profile["total_ms_per_frame"]]
