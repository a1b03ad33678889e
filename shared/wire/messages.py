"""The versioned messages of the crowdtrack protocol (docs/PROTOCOL.md).

Every message is a msgpack map (codec.py) with ``"v"`` (the schema version,
:data:`SCHEMA_VERSION`), ``"kind"`` (which message) and the message's fields.
:func:`parse` checks all of it and returns the message object; anything wrong
raises :class:`~crowdtrack.wire.codec.WireError` naming the problem, and a
receiver counts and drops that message (once-per-category log) and carries on.

Receivers ignore fields they do not know: adding an optional field keeps the
version; removing, renaming or retyping a field bumps it.

Adding a message kind: a frozen dataclass subclass of :class:`Message` with a
``kind`` class attribute, ``to_wire`` and ``from_wire`` (validate with
:class:`Fields`), decorated with :func:`register`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self

import numpy as np

from crowdtrack.wire.codec import WireError, decode, encode, wire_dtype
from crowdtrack.wire.image import ENCODINGS, decode_image, encode_image
from crowdtrack.wire.keys import chunk_problem

__all__ = [
    "MAX_FRAME",
    "MESSAGES",
    "SCHEMA_VERSION",
    "STATES",
    "Counts",
    "Fields",
    "Frame",
    "Message",
    "Seeds",
    "Tracks",
    "parse",
    "register",
    "state_codes",
]

#: The schema version this build writes and the only one it reads.
SCHEMA_VERSION = 1

#: The largest frame number a message may carry (2^53 - 1: exact as a float64 and in
#: every JSON reader; 10^7 years of 25 frames/s).
MAX_FRAME = 2**53 - 1

#: Every int field fits int64 (numpy's index type); larger msgpack ints are refused.
_INT64 = (-(2**63), 2**63 - 1)

#: Track lifecycle states; a Tracks message carries the index (uint8) into this tuple.
STATES = ("tentative", "active", "lost", "ended")

#: kind -> message class, filled by :func:`register`.
MESSAGES: dict[str, type[Message]] = {}


def register(cls: type[Message]) -> type[Message]:
    """Class decorator: make ``cls`` (with a unique ``kind``) known to :func:`parse`."""
    kind = getattr(cls, "kind", "")
    if not kind or kind in MESSAGES:
        raise ValueError(f"message kind {kind!r} is empty or already registered")
    MESSAGES[kind] = cls
    return cls


def state_codes(names: Iterable[str]) -> np.ndarray:
    """``(N,)`` uint8 codes of state names (indices into :data:`STATES`)."""
    index = {s: i for i, s in enumerate(STATES)}
    try:
        return np.fromiter((index[str(n)] for n in names), dtype=np.uint8)
    except KeyError as exc:
        raise ValueError(f"unknown track state {exc.args[0]!r}; one of {', '.join(STATES)}") \
            from None


# --------------------------------------------------------------------------- validation


class Fields:
    """Typed, checked access to the fields of a wire map of message ``kind``.

    Each getter raises :class:`WireError` ``"<kind>: field '<name>': <problem>"``.
    Arrays may arrive as array maps (exact dtype required) or as plain msgpack
    lists of numbers (converted), so clients without numpy can send them.
    """

    def __init__(self, kind: str, wire: dict[str, Any]) -> None:
        self.kind = kind
        self.wire = wire

    def error(self, name: str, problem: str) -> WireError:
        """The error for field ``name``."""
        return WireError(f"{self.kind}: field {name!r}: {problem}")

    def get(self, name: str) -> Any:
        """The raw value of ``name``; a missing field is an error."""
        if name not in self.wire:
            raise WireError(f"{self.kind}: missing field {name!r}")
        return self.wire[name]

    def int(self, name: str, *, lo: int | None = None, hi: int | None = None) -> int:
        """An int in ``[lo, hi]`` and in int64's range (bools and floats are not ints)."""
        v = self.get(name)
        if type(v) is not int:
            raise self.error(name, f"{v!r} is not an int")
        if not _INT64[0] <= v <= _INT64[1]:
            raise self.error(name, f"{v} does not fit a 64-bit signed int")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.error(name, f"{v} is outside {lo if lo is not None else '-inf'}.."
                             f"{hi if hi is not None else 'inf'}")
        return v

    def frame(self, name: str = "frame") -> int:
        """A frame number: an int in ``[0, MAX_FRAME]``."""
        return self.int(name, lo=0, hi=MAX_FRAME)

    def float(self, name: str) -> float:
        """A finite float (an int is accepted)."""
        v = self.get(name)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(name, f"{v!r} is not a number")
        if not math.isfinite(v):
            raise self.error(name, f"{v!r} is not finite")
        return float(v)

    def str(self, name: str, *, choices: Iterable[str] | None = None) -> str:
        """A str, one of ``choices`` when given."""
        v = self.get(name)
        if not isinstance(v, str):
            raise self.error(name, f"{v!r} is not a string")
        if choices is not None and v not in choices:
            raise self.error(name, f"{v!r} is not one of {', '.join(choices)}")
        return v

    def stream(self, name: str = "stream") -> str:
        """A stream name (one key chunk, see keys.py)."""
        v = self.get(name)
        problem = chunk_problem(v)
        if problem:
            raise self.error(name, f"stream name {v!r} {problem}")
        return v

    def bytes(self, name: str) -> bytes:
        """Non-empty bin bytes."""
        v = self.get(name)
        if not isinstance(v, bytes) or not v:
            raise self.error(name, f"expected non-empty bin bytes, got {type(v).__name__}")
        return v

    def ints(self, name: str, n: int, *, lo: int | None = None) -> tuple[int, ...]:
        """A list of ``n`` ints, each ``>= lo``."""
        v = self.get(name)
        if (not isinstance(v, list | tuple) or len(v) != n
                or not all(type(x) is int and _INT64[0] <= x <= _INT64[1] for x in v)):
            raise self.error(name, f"{v!r} is not a list of {n} 64-bit ints")
        if lo is not None and any(x < lo for x in v):
            raise self.error(name, f"{list(v)} has a value below {lo}")
        return tuple(v)

    def array(self, name: str, dtype: str, *, ndim: int = 1, shape: tuple | None = None,
              finite: bool = True) -> np.ndarray:
        """An array of ``dtype`` (a numpy type string) and ``ndim`` dimensions, or of
        ``shape`` (ints where the size is fixed, None where it is free: ``(None, 2)``
        for points)."""
        if shape is not None:
            ndim = len(shape)
        v = self.get(name)
        want = wire_dtype(dtype)
        if isinstance(v, np.ndarray):
            if v.dtype != want:
                raise self.error(name, f"array of dtype {v.dtype.str}, expected {want.str}")
            a = v
        elif isinstance(v, list):
            try:
                a = np.asarray(v)
            except ValueError:
                raise self.error(name, "a ragged list, expected a list of numbers") from None
            if a.size == 0:
                a = np.zeros(a.shape, want)
            if want.kind == "b":
                ok = a.dtype.kind == "b"
            elif want.kind in "iu":
                ok = a.dtype.kind in "iu"
            else:
                ok = a.dtype.kind in "iuf"
            if not ok:
                raise self.error(name, f"list of {a.dtype} values, expected {want.name}")
            if want.kind in "iu" and a.size and (a.min() < np.iinfo(want).min
                                                 or a.max() > np.iinfo(want).max):
                raise self.error(name, f"a value does not fit {want.name}")
            a = a.astype(want)
        else:
            raise self.error(name, f"{type(v).__name__} is not an array")
        if a.ndim != ndim:
            raise self.error(name, f"{a.ndim}-d array of shape {a.shape}, expected {ndim}-d")
        if shape is not None:
            for got, n in zip(a.shape, shape, strict=True):
                if n is not None and got != n:
                    want_shape = ("(" + ", ".join("N" if n is None else str(n) for n in shape)
                                  + ")")
                    raise self.error(name, f"array of shape {a.shape}, expected {want_shape}")
        # one pass over a float array; the offending value is looked for only on failure
        if finite and want.kind == "f" and a.size and not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a.reshape(-1)))
            raise self.error(name, f"non-finite value {a.reshape(-1)[bad[0]]} at index "
                             f"{int(bad[0])} ({bad.size} in all)")
        return a

    def same_length(self, arrays: dict[str, np.ndarray]) -> int:
        """The common length of ``arrays`` (name -> array); a mismatch is an error."""
        lengths = {k: int(a.shape[0]) for k, a in arrays.items()}
        if len(set(lengths.values())) > 1:
            shown = ", ".join(f"{k} {n}" for k, n in lengths.items())
            raise WireError(f"{self.kind}: per-target arrays differ in length ({shown})")
        return next(iter(lengths.values()), 0)

    def unique(self, name: str, a: np.ndarray) -> None:
        """Every value of ``a`` distinct."""
        if a.size > 1:
            s = np.sort(a)
            same = s[1:] == s[:-1]
            if same.any():
                raise self.error(name, f"duplicate value {s[np.flatnonzero(same)[0]]}")

    def positive(self, name: str, a: np.ndarray) -> None:
        """Every value of ``a`` > 0."""
        bad = np.flatnonzero(a <= 0)
        if bad.size:
            raise self.error(name, f"value {a[bad[0]]} at index {int(bad[0])} is not > 0")


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True, eq=False)
class Message:
    """Base of every message: ``kind`` names it on the wire."""

    kind: ClassVar[str] = ""

    def to_wire(self) -> dict[str, Any]:
        """The msgpack-ready map, ``v`` and ``kind`` included."""
        raise NotImplementedError

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Self:
        """The message from a decoded map (``v`` already checked); WireError if invalid."""
        raise NotImplementedError

    def encode(self) -> bytes:
        """The message's bytes on the wire."""
        return encode(self.to_wire())

    def _head(self) -> dict[str, Any]:
        return {"v": SCHEMA_VERSION, "kind": self.kind}


def _coerce(obj: Message, names: Iterable[str], dtype: str) -> None:
    """Senders may pass lists or other dtypes: store ``(N,)`` arrays of ``dtype``."""
    want = np.dtype(dtype)
    for n in names:
        a = np.asarray(getattr(obj, n))
        if a.dtype != want:
            if not a.size:
                a = np.zeros(a.shape, want)
            elif want.kind in "iu" and a.dtype.kind in "iu":
                info = np.iinfo(want)
                if a.min() < info.min or a.max() > info.max:
                    raise ValueError(f"{obj.kind}: {n}: a value does not fit {want.name}")
                a = a.astype(want)
            else:
                a = a.astype(want, casting="same_kind")
        object.__setattr__(obj, n, a.reshape(-1) if a.ndim == 0 else a)


@register
@dataclass(frozen=True, eq=False)
class Frame(Message):
    """One image (or one tile's crop of it), ingest -> tracker workers.

    Attributes:
        stream: stream name.
        frame: 0-based index of the decoded source frame.
        ts: source timestamp of the frame, seconds (video position, or capture
            wall time for cameras and network streams).
        width, height: size of the full image, px.
        image: the pixels in ``encoding``: ``raw`` = ``(h, w, 3)`` uint8 BGR array,
            else the compressed bytes (image.py); :meth:`pixels` decodes.
        size: ``(w, h)`` of this image or crop, px.
        tile: tile index in ``grid`` (row-major), -1 for the whole frame.
        origin: ``(x0, y0)`` of this crop in the full image, px (a pixel at
            ``(col, row)`` of the crop is at ``(x0 + col, y0 + row)``).
        grid: ``(rows, cols)`` of the tiling, ``(1, 1)`` for none.
        margin: halo around the tile included in the crop, px (clipped at borders).
        encoding: one of ``raw``, ``zlib``, ``png``, ``jpeg``.
        published: wall time (``time.time()``) when ingest published it, s.
    """

    kind: ClassVar[str] = "frame"
    stream: str
    frame: int
    ts: float
    width: int
    height: int
    image: np.ndarray | bytes
    size: tuple[int, int]
    tile: int = -1
    origin: tuple[int, int] = (0, 0)
    grid: tuple[int, int] = (1, 1)
    margin: int = 0
    encoding: str = "raw"
    published: float = field(default_factory=time.time)

    @classmethod
    def from_image(cls, stream: str, frame: int, ts: float, image: np.ndarray, *,
                   width: int | None = None, height: int | None = None, tile: int = -1,
                   origin: tuple[int, int] = (0, 0), grid: tuple[int, int] = (1, 1),
                   margin: int = 0, encoding: str = "raw", level: int | None = None,
                   published: float | None = None) -> Frame:
        """A Frame carrying ``image`` (``(h, w, 3)`` uint8 BGR) encoded as ``encoding``.

        ``width``/``height`` of the full image default to the image's (a whole frame).
        """
        h, w = image.shape[:2]
        return cls(stream=stream, frame=int(frame), ts=float(ts),
                   width=int(w if width is None else width),
                   height=int(h if height is None else height),
                   image=encode_image(image, encoding, level), size=(int(w), int(h)),
                   tile=int(tile), origin=(int(origin[0]), int(origin[1])),
                   grid=(int(grid[0]), int(grid[1])), margin=int(margin), encoding=encoding,
                   published=time.time() if published is None else float(published))

    def pixels(self) -> np.ndarray:
        """The ``(h, w, 3)`` uint8 BGR pixels (read-only for ``raw``); WireError if corrupt."""
        return decode_image(self.image, self.encoding, self.size)

    @property
    def rect(self) -> tuple[int, int, int, int]:
        """``(x0, y0, x1, y1)`` of this crop in the full image, px, half-open."""
        return (self.origin[0], self.origin[1], self.origin[0] + self.size[0],
                self.origin[1] + self.size[1])

    def to_wire(self) -> dict[str, Any]:
        return {**self._head(), "stream": self.stream, "frame": self.frame, "ts": self.ts,
                "published": self.published, "width": self.width, "height": self.height,
                "tile": self.tile, "grid": list(self.grid), "margin": self.margin,
                "origin": list(self.origin), "size": list(self.size),
                "encoding": self.encoding, "image": self.image}

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Frame:
        f = Fields(cls.kind, wire)
        width, height = f.int("width", lo=1), f.int("height", lo=1)
        rows, cols = f.ints("grid", 2, lo=1)
        tile = f.int("tile", lo=-1, hi=rows * cols - 1)
        x0, y0 = f.ints("origin", 2, lo=0)
        w, h = f.ints("size", 2, lo=1)
        if x0 + w > width or y0 + h > height:
            raise f.error("size", f"crop at ({x0}, {y0}) of {w}x{h} leaves the "
                          f"{width}x{height} image")
        encoding = f.str("encoding", choices=ENCODINGS)
        if encoding == "raw":
            image = f.array("image", "|u1", ndim=3)
            if image.shape != (h, w, 3):
                raise f.error("image", f"shape {image.shape}, the message says {w}x{h} BGR "
                              f"({h}, {w}, 3)")
        else:
            image = f.bytes("image")
        return cls(stream=f.stream(), frame=f.frame(), ts=f.float("ts"),
                   width=width, height=height, image=image, size=(w, h), tile=tile,
                   origin=(x0, y0), grid=(rows, cols), margin=f.int("margin", lo=0),
                   encoding=encoding, published=f.float("published"))


@register
@dataclass(frozen=True, eq=False)
class Seeds(Message):
    """Targets to start tracking at ``frame`` (ingest or an operator -> workers).

    Attributes:
        stream: stream name.
        frame: the frame index the seeds apply to (0 for a seeds file).
        ids: ``(N,)`` int64 target ids, unique.
        x, y: ``(N,)`` float64 target centres, px.
        w, h: ``(N,)`` float64 box sizes, px, > 0.
        width, height: the stream's image size, px (optional fields; 0: not said).
            Ingest says it in frame 0's seeds: a worker takes only crops of that image.
    """

    kind: ClassVar[str] = "seeds"
    stream: str
    frame: int
    ids: np.ndarray
    x: np.ndarray
    y: np.ndarray
    w: np.ndarray
    h: np.ndarray
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        _coerce(self, ("ids",), "<i8")
        _coerce(self, ("x", "y", "w", "h"), "<f8")

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def to_wire(self) -> dict[str, Any]:
        out = {**self._head(), "stream": self.stream, "frame": self.frame, "ids": self.ids,
               "x": self.x, "y": self.y, "w": self.w, "h": self.h}
        if self.width and self.height:
            out["width"], out["height"] = self.width, self.height
        return out

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Seeds:
        f = Fields(cls.kind, wire)
        cols = {"ids": f.array("ids", "<i8")}
        cols.update({k: f.array(k, "<f8") for k in ("x", "y", "w", "h")})
        f.same_length(cols)
        f.unique("ids", cols["ids"])
        f.positive("w", cols["w"])
        f.positive("h", cols["h"])
        size = {k: f.int(k, lo=1, hi=1 << 20) for k in ("width", "height") if k in wire}
        if len(size) == 1:
            raise WireError(f"{cls.kind}: field 'width' and 'height' come together")
        return cls(stream=f.stream(), frame=f.frame(), **cols, **size)


@register
@dataclass(frozen=True, eq=False)
class Tracks(Message):
    """Every live target of one frame: the global track stream (merger -> subscribers).

    Attributes:
        stream: stream name.
        frame: 0-based frame index.
        ts: source timestamp of the frame, s (copied from its Frame).
        ids: ``(N,)`` int64 target ids, unique.
        x, y: ``(N,)`` float64 target centres, px.
        w, h: ``(N,)`` float64 box sizes, px, > 0.
        score: ``(N,)`` float32 confidence, higher is better.
        state: ``(N,)`` uint8 index into :data:`STATES` (0 tentative, 1 active,
            2 lost, 3 ended).
        published: wall time (``time.time()``) when the merger published it, s;
            ``time.time() - published`` is the subscriber's latency.
    """

    kind: ClassVar[str] = "tracks"
    stream: str
    frame: int
    ts: float
    ids: np.ndarray
    x: np.ndarray
    y: np.ndarray
    w: np.ndarray
    h: np.ndarray
    score: np.ndarray
    state: np.ndarray
    published: float = field(default_factory=time.time)

    def __post_init__(self) -> None:
        _coerce(self, ("ids",), "<i8")
        _coerce(self, ("x", "y", "w", "h"), "<f8")
        _coerce(self, ("score",), "<f4")
        _coerce(self, ("state",), "|u1")

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def state_names(self) -> np.ndarray:
        """``(N,)`` str state names."""
        return np.asarray(STATES, dtype=object)[self.state].astype(str)

    def to_wire(self) -> dict[str, Any]:
        return {**self._head(), "stream": self.stream, "frame": self.frame, "ts": self.ts,
                "published": self.published, "ids": self.ids, "x": self.x, "y": self.y,
                "w": self.w, "h": self.h, "score": self.score, "state": self.state}

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Tracks:
        f = Fields(cls.kind, wire)
        cols = {"ids": f.array("ids", "<i8")}
        cols.update({k: f.array(k, "<f8") for k in ("x", "y", "w", "h")})
        cols["score"] = f.array("score", "<f4")
        cols["state"] = f.array("state", "|u1")
        f.same_length(cols)
        f.unique("ids", cols["ids"])
        f.positive("w", cols["w"])
        f.positive("h", cols["h"])
        bad = np.flatnonzero(cols["state"] >= len(STATES))
        if bad.size:
            raise f.error("state", f"code {cols['state'][bad[0]]} at index {int(bad[0])} is "
                          f"not one of 0..{len(STATES) - 1} ({', '.join(STATES)})")
        return cls(stream=f.stream(), frame=f.frame(), ts=f.float("ts"),
                   published=f.float("published"), **cols)


@register
@dataclass(frozen=True, eq=False)
class Counts(Message):
    """The counts of one frame (merger -> subscribers, ``crowdtrack/<stream>/counts``):
    :class:`crowdtrack.analytics.counting.FrameCounts` on the wire.

    Attributes:
        stream, frame, ts: as the frame's Tracks.
        zones: ``Z`` zone names; ``inside``, ``entered`` ``(Z,)`` int64 people now and
            since the start; ``density`` ``(Z,)`` float64 people/m2, absent without a
            homography; ``dwell_mean``, ``dwell_max`` ``(Z,)`` float64 s; ``alarm``
            ``(Z,)`` bool.
        lines: ``L`` line names; ``forward``, ``backward`` ``(L,)`` int64 crossings since
            the start.
    """

    kind: ClassVar[str] = "counts"
    stream: str
    frame: int
    ts: float
    zones: tuple[str, ...]
    inside: np.ndarray
    entered: np.ndarray
    density: np.ndarray | None
    dwell_mean: np.ndarray
    dwell_max: np.ndarray
    alarm: np.ndarray
    lines: tuple[str, ...]
    forward: np.ndarray
    backward: np.ndarray

    _ZONE: ClassVar[tuple] = (("inside", "<i8"), ("entered", "<i8"), ("dwell_mean", "<f8"),
                              ("dwell_max", "<f8"), ("alarm", "|b1"))
    _LINE: ClassVar[tuple] = (("forward", "<i8"), ("backward", "<i8"))

    @classmethod
    def of(cls, stream: str, ts: float, c) -> Counts:
        """The message of a :class:`~crowdtrack.analytics.counting.FrameCounts`."""
        density = None if np.isnan(c.density).any() else c.density
        return cls(stream=stream, frame=c.frame, ts=ts, zones=tuple(c.zones),
                   inside=c.inside, entered=c.entered, density=density,
                   dwell_mean=c.dwell_mean, dwell_max=c.dwell_max, alarm=c.alarm,
                   lines=tuple(c.lines), forward=c.forward, backward=c.backward)

    def to_wire(self) -> dict[str, Any]:
        out = {**self._head(), "stream": self.stream, "frame": self.frame, "ts": self.ts,
               "zones": list(self.zones), "lines": list(self.lines)}
        for name, dtype in (*self._ZONE, *self._LINE):
            out[name] = np.asarray(getattr(self, name), dtype)
        if self.density is not None:
            out["density"] = np.asarray(self.density, "<f8")
        return out

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Counts:
        f = Fields(cls.kind, wire)
        names = {}
        for group in ("zones", "lines"):
            v = f.get(group)
            if not isinstance(v, list) or not all(isinstance(n, str) and n for n in v):
                raise f.error(group, "expected a list of names")
            names[group] = tuple(v)
        zone = {n: f.array(n, d) for n, d in cls._ZONE}
        if "density" in wire:
            zone["density"] = f.array("density", "<f8")
        line = {n: f.array(n, d) for n, d in cls._LINE}
        for group, arrays in (("zones", zone), ("lines", line)):
            n = len(names[group])
            bad = [k for k, a in arrays.items() if len(a) != n]
            if bad:
                raise f.error(bad[0], f"{len(arrays[bad[0]])} values for {n} {group}")
        return cls(stream=f.stream(), frame=f.frame(), ts=f.float("ts"), zones=names["zones"],
                   lines=names["lines"], density=zone.pop("density", None), **zone, **line)


# --------------------------------------------------------------------------- parsing


def parse(data: bytes | bytearray | memoryview, expect: type[Message] | None = None) -> Message:
    """The message in ``data`` (bytes from the wire).

    Checks, in order: msgpack, a map, the schema version ``v``, the ``kind`` (and
    that it is ``expect``'s when given), then the kind's fields. Raises
    :class:`WireError` naming the problem; its ``category`` says which check failed.
    """
    wire = decode(data)
    if not isinstance(wire, dict):
        raise WireError(f"not a crowdtrack message (a msgpack {type(wire).__name__}, expected "
                        "a map with 'v' and 'kind')", "undecodable")
    if "v" not in wire:
        raise WireError("no schema version field 'v'", "version")
    v = wire["v"]
    if type(v) is not int or v != SCHEMA_VERSION:
        raise WireError(f"unknown schema version {v!r} (this build speaks {SCHEMA_VERSION})",
                        "version")
    kind = wire.get("kind")
    cls = MESSAGES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise WireError(f"unknown message kind {kind!r} (known: {', '.join(sorted(MESSAGES))})",
                        "kind")
    if expect is not None and cls is not expect:
        raise WireError(f"expected a {expect.kind} message, got {kind}", "kind")
    return cls.from_wire(wire)
