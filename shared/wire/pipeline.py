"""The pipeline's internal messages: tile workers <-> merger (docs/PROTOCOL.md).

- :class:`Proposals` (``crowdtrack/<stream>/proposals/<tile>``, worker -> merger):
  a tile's answer for one frame (:class:`crowdtrack.tracking.tiled.TileAnswer`).
- :class:`State` (``crowdtrack/<stream>/state``, merger -> workers): the global
  tracker state after a frame (:meth:`crowdtrack.tracking.dynamics.Dynamics.state`
  plus who may learn), from which every tile advances its targets.
- :class:`Handoff` (``crowdtrack/<stream>/handoff/<tile>``, worker -> workers):
  appearance models of a tile's targets crossing into another tile, after a frame;
  sent when some cross (since session 20: the receivers know from the state which
  models to wait for). A tile's checkpoint is a Handoff too
  (``crowdtrack/<stream>/checkpoint/<tile>``).
- :class:`Ghosts` (``crowdtrack/<stream>/ghosts/<tile>``, worker -> workers): the
  candidates of a tile's targets inside other tiles' regions for one frame, which those
  tiles' problems take instead of searching replicas themselves. Every tile sends one
  per frame, possibly empty.
- :class:`Assign` (``crowdtrack/<stream>/assign``, merger -> workers): a tile given to a
  worker — its worker died, or it moves to a worker that joined (``source``).
- :class:`Ready` (``crowdtrack/<stream>/ready/<tile>``, worker -> merger): the worker a
  tile moves to holds the tile's crops from ``frame`` on.

Same codec and version rules as the public messages (``crowdtrack.wire.messages``).
Complex model spectra travel as float32 arrays with a trailing axis (real, imag).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from crowdtrack.wire.codec import WireError
from crowdtrack.wire.messages import Fields, Message, register

__all__ = ["Assign", "Ghosts", "Handoff", "Move", "Proposals", "Ready", "State", "pack_model",
           "unpack_model"]


def _arr(v) -> np.ndarray:
    return np.ascontiguousarray(v)


@register
@dataclass(frozen=True, eq=False)
class Proposals(Message):
    """One tile's answer for one frame.

    Attributes:
        stream, frame, tile: which answer.
        ts: the frame's source timestamp, s; ``frame_published``: when ingest
            published the frame (wall time, s; for latency).
        width, height: the full image, px; ``grid`` ``(rows, cols)``.
        worker: the answering worker's id.
        ids ``(K,)`` int64, pos ``(K, 2)`` float64 px, score ``(K,)`` float64: the owned
            targets' chosen positions.
        iterations, seconds, targets: the solve's iterations, the tile's time for the
            frame (s) and the targets in its problem.
        border ``(B,)``, sizes ``(B,)``, cand_pos ``(M, 2)``, cand_cost ``(M,)``,
            cand_score ``(M,)``: candidates of owned targets inside another tile's
            region (for the merger's border resolution); ``cand_hold`` ``(B, 2)`` px
            where each goes if the merger picks a candidate it is held at, NaN where it
            is never held (``motion.hold``, ``appearance.static_after``; optional:
            absent means NaN); ``cand_held`` ``(M,)`` bool, the candidates it is held at
            (optional: absent means the low-confident ones, as before static background).
        peak_xy ``(P, 2)`` px, peak_strength ``(P,)`` grey levels: the detector's motion
            peaks in the tile's pixels (optional: absent means none).
    """

    kind: ClassVar[str] = "proposals"
    stream: str
    frame: int
    tile: int
    ts: float
    frame_published: float
    width: int
    height: int
    grid: tuple[int, int]
    worker: str
    ids: np.ndarray
    pos: np.ndarray
    score: np.ndarray
    iterations: int = 0
    seconds: float = 0.0
    targets: int = 0
    border: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sizes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    cand_pos: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cand_cost: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cand_score: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cand_hold: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cand_held: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    peak_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    peak_strength: np.ndarray = field(default_factory=lambda: np.zeros(0))

    _ARRAYS: ClassVar[tuple[tuple[str, str, tuple], ...]] = (
        ("ids", "<i8", (None,)), ("pos", "<f8", (None, 2)), ("score", "<f8", (None,)),
        ("border", "<i8", (None,)), ("sizes", "<i8", (None,)), ("cand_pos", "<f8", (None, 2)),
        ("cand_cost", "<f8", (None,)), ("cand_score", "<f8", (None,)),
        ("cand_hold", "<f8", (None, 2)), ("cand_held", "|b1", (None,)),
        ("peak_xy", "<f8", (None, 2)), ("peak_strength", "<f8", (None,)))
    _OPTIONAL: ClassVar[dict[str, tuple[int, ...]]] = {"peak_xy": (0, 2), "peak_strength": (0,),
                                                       "cand_hold": (0, 2), "cand_held": (0,)}
    _NAN_OK: ClassVar[frozenset[str]] = frozenset({"cand_hold"})  # NaN: not held

    def to_wire(self) -> dict[str, Any]:
        out = {**self._head(), "stream": self.stream, "frame": self.frame, "tile": self.tile,
               "ts": self.ts, "frame_published": self.frame_published, "width": self.width,
               "height": self.height, "grid": list(self.grid), "worker": self.worker,
               "iterations": self.iterations, "seconds": self.seconds,
               "targets": self.targets}
        for name, dtype, _ in self._ARRAYS:
            out[name] = _arr(np.asarray(getattr(self, name), dtype))
        if not len(self.cand_hold) and len(self.border):  # not given: nothing is held
            out["cand_hold"] = _arr(np.full((len(self.border), 2), np.nan))
        return out

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Proposals:
        f = Fields(cls.kind, wire)
        arrays = {name: (f.array(name, dtype, shape=shape, finite=name not in cls._NAN_OK)
                         if name in wire or name not in cls._OPTIONAL
                         else np.zeros(cls._OPTIONAL[name], dtype))
                  for name, dtype, shape in cls._ARRAYS}
        if "cand_hold" not in wire:  # from a build before hold: nothing is held
            arrays["cand_hold"] = np.full((len(arrays["border"]), 2), np.nan)
        f.same_length({k: arrays[k] for k in ("border", "cand_hold")})
        if np.isinf(arrays["cand_hold"]).any():
            raise f.error("cand_hold", "an infinite value (NaN marks a target not held)")
        f.same_length({k: arrays[k] for k in ("ids", "pos", "score")})
        f.same_length({k: arrays[k] for k in ("peak_xy", "peak_strength")})
        f.same_length({k: arrays[k] for k in ("border", "sizes")})
        f.same_length({k: arrays[k] for k in ("cand_pos", "cand_cost", "cand_score")})
        if len(arrays["cand_held"]):  # absent (empty): the merger decides by the score
            f.same_length({k: arrays[k] for k in ("cand_pos", "cand_held")})
        if int(arrays["sizes"].sum()) != len(arrays["cand_cost"]):
            raise WireError(f"{cls.kind}: candidate sizes sum to {int(arrays['sizes'].sum())}, "
                            f"{len(arrays['cand_cost'])} candidates sent")
        f.unique("ids", arrays["ids"])
        if arrays["sizes"].size and int(arrays["sizes"].min()) < 1:
            raise f.error("sizes", "a border target with no candidates")
        rows, cols = f.ints("grid", 2, lo=1)
        return cls(stream=f.stream(), frame=f.frame(), tile=f.int("tile", lo=0,
                                                                   hi=rows * cols - 1),
                   ts=f.float("ts"), frame_published=f.float("frame_published"),
                   width=f.int("width", lo=1), height=f.int("height", lo=1),
                   grid=(rows, cols), worker=f.str("worker"),
                   iterations=f.int("iterations", lo=0), seconds=f.float("seconds"),
                   targets=f.int("targets", lo=0), **arrays)


#: State fields: name -> (dtype, shape (None: any size), finite)
_STATE = {"ids": ("<i8", (None,), True), "pos": ("<f8", (None, 2), True),
          "wh": ("<f8", (None, 2), True), "vel": ("<f8", (None, 2), True),
          "low": ("<i8", (None,), True), "score": ("<f8", (None,), True),
          "age": ("<i8", (None,), True), "history": ("<f8", (None, None, 2), False),
          "learn": ("|b1", (None,), True), "edges": ("<i8", (None, 2), True),
          "edge_len": ("<f8", (None,), True), "ended": ("<i8", (None,), True),
          "hits": ("<i8", (None,), True), "fresh": ("|b1", (None,), True)}
#: State fields a sender may leave out (older builds): hits -> every target confirmed,
#: fresh -> no model learnt afresh
_STATE_OPTIONAL = ("hits", "fresh")


@dataclass(frozen=True)
class Move:
    """A scheduled hand-over of ``tile`` to ``worker`` (zenoh id): the worker that serves
    the tile now answers the frames before ``first``, then checkpoints the tile's region
    and lets it go; ``worker`` adopts it and answers from ``first`` on."""

    tile: int
    first: int
    worker: str


def _moves(f: Fields) -> tuple[Move, ...]:
    """The optional ``moves`` field of a State: ``[[tile, first, worker], ...]``."""
    raw = f.wire.get("moves", [])
    if not isinstance(raw, list | tuple):
        raise f.error("moves", f"{raw!r} is not a list")
    out = []
    for m in raw:
        if (not isinstance(m, list | tuple) or len(m) != 3 or not isinstance(m[2], str)
                or any(isinstance(x, bool) or not isinstance(x, int) or x < 0 for x in m[:2])):
            raise f.error("moves", f"{m!r} is not [tile, first frame, worker]")
        out.append(Move(tile=m[0], first=m[1], worker=m[2]))
    return tuple(out)


def _owners(f: Fields) -> tuple[tuple[int, str], ...]:
    """The optional ``owners`` field of a State: ``[[tile, worker], ...]``."""
    raw = f.wire.get("owners", [])
    if not isinstance(raw, list | tuple):
        raise f.error("owners", f"{raw!r} is not a list")
    out = []
    for o in raw:
        if (not isinstance(o, list | tuple) or len(o) != 2 or type(o[0]) is not int
                or not 0 <= o[0] < 1 << 20 or not isinstance(o[1], str)):
            raise f.error("owners", f"{o!r} is not [tile, worker]")
        out.append((o[0], o[1]))
    return tuple(out)


@register
@dataclass(frozen=True, eq=False)
class State(Message):
    """The tracker state after frame ``frame`` (merger -> tile workers): the whole of
    it, or (``tile`` set) the part one tile's worker needs — the targets of that tile's
    region and the group edges between them — on ``state/<tile>``.

    Attributes:
        stream, frame: which state.
        tile: the tile whose region's targets these are; None: every target (the
            merger's checkpoint; optional field, absent means the whole state).
        ts: the frame's source timestamp, s.
        arrays: ``ids`` ``(N,)``, ``pos`` ``(N, 2)`` px, ``wh`` ``(N, 2)`` px, ``vel``
            ``(N, 2)`` px/frame, ``low`` ``(N,)``, ``score`` ``(N,)``, ``age`` ``(N,)``,
            ``history`` ``(N, T, 2)`` px (NaN before a target appeared), ``learn``
            ``(N,)`` bool, ``edges`` ``(E, 2)`` ids, ``edge_len`` ``(E,)`` px, ``ended``
            ``(D,)`` ids that ended in this frame, ``hits`` ``(N,)`` the detector's
            confirmations (optional; absent: :meth:`Dynamics.load` confirms everyone),
            ``fresh`` ``(N,)`` bool whose model is learnt afresh (optional).
        moves: the tile hand-overs scheduled (:class:`Move`), listed in every State from
            the one after the merger fixed them until the new worker has answered
            (optional field: absent means none).
        owners: ``(tile, worker)`` for every tile the merger gave to a worker after the
            start (failover, a completed move): another worker still serving such a tile
            (it was paused or cut off meanwhile) lets it go (optional field).
    """

    kind: ClassVar[str] = "state"
    stream: str
    frame: int
    ts: float
    arrays: dict[str, np.ndarray]
    moves: tuple[Move, ...] = ()
    owners: tuple[tuple[int, str], ...] = ()
    tile: int | None = None

    def to_wire(self) -> dict[str, Any]:
        out = {**self._head(), "stream": self.stream, "frame": self.frame, "ts": self.ts}
        if self.tile is not None:
            out["tile"] = int(self.tile)
        if self.moves:
            out["moves"] = [[m.tile, m.first, m.worker] for m in self.moves]
        if self.owners:
            out["owners"] = [[t, w] for t, w in self.owners]
        for name, (dtype, shape, _) in _STATE.items():
            if name in _STATE_OPTIONAL and name not in self.arrays:
                continue
            a = np.asarray(self.arrays[name], dtype)
            out[name] = _arr(a.reshape((-1,) + a.shape[1:]) if len(shape) > 1
                             else a.reshape(-1))
        return out

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> State:
        f = Fields(cls.kind, wire)
        arrays = {name: f.array(name, dtype, shape=shape, finite=finite)
                  for name, (dtype, shape, finite) in _STATE.items()
                  if name in wire or name not in _STATE_OPTIONAL}
        f.same_length({k: arrays[k] for k in ("ids", "pos", "wh", "vel", "low", "score", "age",
                                              "history", "learn", "hits", "fresh")
                       if k in arrays})
        f.same_length({k: arrays[k] for k in ("edges", "edge_len")})
        f.unique("ids", arrays["ids"])
        return cls(stream=f.stream(), frame=f.frame(), ts=f.float("ts"),
                   arrays=arrays, moves=_moves(f), owners=_owners(f),
                   tile=f.int("tile", lo=0) if "tile" in wire else None)

    def dynamics(self) -> dict[str, np.ndarray]:
        """The arrays as :meth:`Dynamics.load` and the tile trackers take them."""
        out = dict(self.arrays)
        out["frame"] = np.asarray(self.frame, np.int64)
        return out


def pack_model(state: dict[str, np.ndarray]) -> dict[str, Any]:
    """An appearance model's :meth:`state` as wire-ready values: 0-d parameters as
    scalars, complex arrays as float32 ``(..., 2)``."""
    out: dict[str, Any] = {}
    for k, v in state.items():
        a = np.asarray(v)
        if a.ndim == 0:
            out[k] = a.item() if a.dtype.kind != "U" else str(a)
        elif a.dtype.kind == "c":  # complex64's own bytes, seen as (real, imag) pairs
            c = np.ascontiguousarray(a, "<c8")  # no copy of a contiguous complex64
            out[k + ".complex"] = c.view("<f4").reshape(*c.shape, 2)
        else:
            out[k] = _arr(a)
    return out


def unpack_model(packed: dict[str, Any]) -> dict[str, np.ndarray]:
    """The inverse of :func:`pack_model`."""
    out = {}
    for k, v in packed.items():
        if k.endswith(".complex"):
            a = np.asarray(v, np.float32)
            out[k[:-len(".complex")]] = (a[..., 0] + 1j * a[..., 1]).astype(np.complex64)
        else:
            out[k] = np.asarray(v)
    return out


@register
@dataclass(frozen=True, eq=False)
class Handoff(Message):
    """Models of a tile's targets crossing into other tiles after ``frame`` (or, as a
    checkpoint, of every target of its region).

    Attributes:
        stream, frame, tile: which tile's hand-off after which frame.
        ids: ``(K,)`` the targets, in the model's order.
        model: :func:`pack_model` of one appearance model holding those K targets
            (absent when K = 0), or, with ``modelled``, only the modelled ones, in the
            same order (a checkpoint since session 17: a replica's blank rows are not
            sent); absent too when none is modelled. :meth:`model_ids` says which.
        modelled: ``(K,)`` bool, the targets whose model the tile holds; a checkpoint's
            others are replicas whose models are blank there (optional: absent means
            all).
    """

    kind: ClassVar[str] = "handoff"
    stream: str
    frame: int
    tile: int
    ids: np.ndarray
    model: dict[str, Any] | None = None
    modelled: np.ndarray | None = None

    def to_wire(self) -> dict[str, Any]:
        out = {**self._head(), "stream": self.stream, "frame": self.frame, "tile": self.tile,
               "ids": _arr(np.asarray(self.ids, "<i8")), "model": self.model}
        if self.modelled is not None:
            out["modelled"] = _arr(np.asarray(self.modelled, "|b1"))
        return out

    def model_ids(self) -> np.ndarray:
        """``(R,)`` the ids of the model's rows, in order: :attr:`ids`, or those of them
        :attr:`modelled` when the model holds only those (empty without a model)."""
        if self.model is None:
            return self.ids[:0]
        if self.modelled is not None and _model_rows(self.model) != len(self.ids):
            return self.ids[self.modelled]
        return self.ids

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Handoff:
        f = Fields(cls.kind, wire)
        ids = f.array("ids", "<i8")
        f.unique("ids", ids)
        modelled = None
        if "modelled" in wire:
            modelled = f.array("modelled", "|b1")
            f.same_length({"ids": ids, "modelled": modelled})
        held = int(modelled.sum()) if modelled is not None else ids.size
        model = f.get("model")
        if held and not isinstance(model, dict):
            raise WireError(f"{cls.kind}: field 'model': missing for {held} targets")
        if not held or not ids.size:
            model = None
        if model is not None:
            rows = _model_rows(model)
            # every row, or (a checkpoint) only the modelled ones
            _check_model(f, model, ids.size if rows == ids.size else held)
        return cls(stream=f.stream(), frame=f.frame(), tile=f.int("tile", lo=0),
                   ids=ids, model=model, modelled=modelled)


@register
@dataclass(frozen=True, eq=False)
class Ghosts(Message):
    """A tile's targets inside other tiles' regions with their candidates for ``frame``
    (:class:`crowdtrack.tracking.tiled.GhostSet`; since session 18 each target's best
    one): the neighbours' problems hold them there (docs/PIPELINE.md, "Ghost
    candidates").

    Attributes:
        stream, frame, tile: whose candidates for which frame.
        ids: ``(B,)`` int64 the targets; ``origin`` ``(B, 2)`` int64 px their search
            windows' centres; ``sizes`` ``(B,)`` int64 candidates per target (>= 1).
        pos: ``(M, 2)`` float64 px candidate positions; ``cost`` ``(M,)`` float64 their
            linear costs (M = the sum of ``sizes``).
    """

    kind: ClassVar[str] = "ghosts"
    stream: str
    frame: int
    tile: int
    ids: np.ndarray
    origin: np.ndarray
    sizes: np.ndarray
    pos: np.ndarray
    cost: np.ndarray

    _ARRAYS: ClassVar[tuple[tuple[str, str, tuple], ...]] = (
        ("ids", "<i8", (None,)), ("origin", "<i8", (None, 2)), ("sizes", "<i8", (None,)),
        ("pos", "<f8", (None, 2)), ("cost", "<f8", (None,)))

    @classmethod
    def of(cls, stream: str, g) -> Ghosts:
        """The message of a :class:`~crowdtrack.tracking.tiled.GhostSet`."""
        return cls(stream=stream, frame=g.frame, tile=g.tile, ids=g.ids, origin=g.origin,
                   sizes=g.sizes, pos=g.pos, cost=g.cost)

    def to_wire(self) -> dict[str, Any]:
        out = {**self._head(), "stream": self.stream, "frame": self.frame, "tile": self.tile}
        for name, dtype, _ in self._ARRAYS:
            out[name] = _arr(np.asarray(getattr(self, name), dtype))
        return out

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Ghosts:
        f = Fields(cls.kind, wire)
        arrays = {name: f.array(name, dtype, shape=shape) for name, dtype, shape in cls._ARRAYS}
        f.same_length({k: arrays[k] for k in ("ids", "origin", "sizes")})
        f.same_length({k: arrays[k] for k in ("pos", "cost")})
        f.unique("ids", arrays["ids"])
        if arrays["sizes"].size and int(arrays["sizes"].min()) < 1:
            raise f.error("sizes", "a target with no candidates")
        if int(arrays["sizes"].sum()) != len(arrays["cost"]):
            raise WireError(f"{cls.kind}: candidate sizes sum to {int(arrays['sizes'].sum())}, "
                            f"{len(arrays['cost'])} candidates sent")
        return cls(stream=f.stream(), frame=f.frame(), tile=f.int("tile", lo=0), **arrays)


def _model_rows(model: dict) -> int | None:
    """The rows of a packed model: its first array's length (None: it has no array)."""
    for v in model.values():
        if isinstance(v, np.ndarray) and v.ndim:
            return int(v.shape[0])
    return None


def _check_model(f: Fields, model: dict, n: int) -> None:
    """A packed model's shape (:func:`pack_model`): str keys; parameters are numbers or
    text; every array (float or int, finite) has one row per target (``n``), complex
    ones a trailing (real, imag) axis. Whether its parameters match the receiver's is
    the receiver's check (:meth:`crowdtrack.tracking.appearance.KCF.join_problem`)."""
    for k, v in model.items():
        if not isinstance(k, str):
            raise f.error("model", f"key {k!r} is not a string")
        if v is None or isinstance(v, bool | str) or type(v) in (int, float):
            if type(v) is float and not np.isfinite(v) and k != "padding":
                raise f.error("model", f"parameter {k!r} is {v}")
            continue
        if not isinstance(v, np.ndarray):
            raise f.error("model", f"{k!r} is a {type(v).__name__}, expected a number, text "
                          "or an array")
        if v.dtype.kind not in "iuf" or v.ndim < 1 or v.shape[0] != n:
            raise f.error("model", f"{k!r}: array of dtype {v.dtype.str} and shape {v.shape}, "
                          f"expected numbers with {n} rows (one per target)")
        if k.endswith(".complex") and (v.ndim < 2 or v.shape[-1] != 2):
            raise f.error("model", f"{k!r}: shape {v.shape}, expected a trailing (real, imag) "
                          "axis")
        if v.dtype.kind == "f" and not np.isfinite(v).all():
            raise f.error("model", f"{k!r}: non-finite values")


@register
@dataclass(frozen=True, eq=False)
class Assign(Message):
    """The merger gives ``tile`` to ``worker``, after ``frame``: its worker died (``source``
    empty), or it moves from ``source`` to ``worker`` (a worker joined: rebalancing).

    Attributes:
        stream, frame, tile, worker: which tile goes to which worker (zenoh id), and
            the last frame merged when it was decided.
        checkpoint: the tile's latest checkpoint (a Handoff message's bytes: its
            region's appearance models), empty if none yet.
        source: for a move, the worker serving the tile now (it keeps answering until
            the hand-over frame, which the merger fixes once ``worker`` is
            :class:`Ready` and lists in the States' ``moves``); empty for a dead tile
            (optional field, default empty).
    """

    kind: ClassVar[str] = "assign"
    stream: str
    frame: int
    tile: int
    worker: str
    checkpoint: bytes = b""
    source: str = ""

    def to_wire(self) -> dict[str, Any]:
        out = {**self._head(), "stream": self.stream, "frame": self.frame, "tile": self.tile,
               "worker": self.worker, "checkpoint": self.checkpoint}
        if self.source:
            out["source"] = self.source
        return out

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Assign:
        f = Fields(cls.kind, wire)
        ck = f.get("checkpoint")
        if not isinstance(ck, bytes):
            raise WireError(f"{cls.kind}: field 'checkpoint': expected bytes")
        source = f.str("source") if "source" in wire else ""
        return cls(stream=f.stream(), frame=f.frame(), tile=f.int("tile", lo=0),
                   worker=f.str("worker"), checkpoint=ck, source=source)


@register
@dataclass(frozen=True, eq=False)
class Ready(Message):
    """The worker a tile moves to (:class:`Assign` with a ``source``) holds every crop of
    ``tile`` from ``frame`` on: the merger may hand the tile over at a later frame.

    Attributes:
        stream, tile, worker: which tile, which worker (zenoh id).
        frame: the first frame of the tile's crops the worker received.
    """

    kind: ClassVar[str] = "ready"
    stream: str
    tile: int
    worker: str
    frame: int

    def to_wire(self) -> dict[str, Any]:
        return {**self._head(), "stream": self.stream, "tile": self.tile,
                "worker": self.worker, "frame": self.frame}

    @classmethod
    def from_wire(cls, wire: dict[str, Any]) -> Ready:
        f = Fields(cls.kind, wire)
        return cls(stream=f.stream(), tile=f.int("tile", lo=0), worker=f.str("worker"),
                   frame=f.frame())
