"""Spatial tiles of an image: which tracker worker owns which pixels.

A :class:`Grid` cuts a ``width x height`` image into ``rows x cols`` tiles,
numbered row-major (tile ``t`` is row ``t // cols``, column ``t % cols``). Tile
edges are integers, the tiles are half-open rectangles ``[x0, x1) x [y0, y1)``
and cover the image exactly, without overlap. A worker receives its tile's
:meth:`Grid.crop` (the tile plus a margin) and owns the targets whose centre
:meth:`Grid.tile_of` puts in its tile.

The cuts are even unless a tiling says where they go (``"2x4@x=540,1036,1358@y=648"``,
:func:`parse_tiling`): :func:`balanced_tiling` puts them where every tile has about
as much work — as many people, counting those it holds as replicas at their share — (a
crowd is rarely even, and the busiest tile sets the pace of the frame).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from crowdtrack.errors import InputError

__all__ = ["REPLICA_SHARE", "Grid", "Tiling", "balanced_tiling", "parse_tiles", "parse_tiling",
           "round_robin"]

Rect = tuple[int, int, int, int]


def round_robin(workers: int, tiles: int) -> list[list[int]]:
    """The tiles of each of ``workers`` workers, round robin: worker ``w`` serves the
    tiles ``t`` with ``t % workers == w`` (``crowdtrack run``, ``tracker --share``)."""
    return [[t for t in range(tiles) if t % workers == w] for w in range(workers)]


def parse_tiles(text: str) -> tuple[int, int]:
    """``"RxC"`` (e.g. ``"2x2"``, ``"1x4"``, with or without cuts, :func:`parse_tiling`)
    -> ``(rows, cols)``; InputError otherwise."""
    t = parse_tiling(text)
    return t.rows, t.cols


_TILING = re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*((?:@\s*[xy]\s*=\s*[\d,\s]*)*)")


@dataclass(frozen=True)
class Tiling:
    """A tiling as services are given it: ``rows x cols`` tiles, with the inner column
    cuts ``xs`` (``cols - 1`` px, increasing) and row cuts ``ys`` (``rows - 1``), or
    empty for even ones."""

    rows: int
    cols: int
    xs: tuple[int, ...] = ()
    ys: tuple[int, ...] = ()

    def grid(self, width: int, height: int) -> Grid:
        """The tiles of a ``width x height`` image (InputError if the cuts do not fit)."""
        return Grid(width, height, self.rows, self.cols, xs=self.xs, ys=self.ys)

    def __str__(self) -> str:
        text = f"{self.rows}x{self.cols}"
        if self.xs:
            text += "@x=" + ",".join(map(str, self.xs))
        if self.ys:
            text += "@y=" + ",".join(map(str, self.ys))
        return text


def parse_tiling(text: str) -> Tiling:
    """``"RxC"`` with even cuts, or ``"RxC@x=X1,X2,...@y=Y1,..."`` with the inner
    column and row cuts in px (either list may be left out: even cuts there), as
    :func:`balanced_tiling` writes them. InputError naming the problem otherwise."""
    m = _TILING.fullmatch(str(text))
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise InputError(f"--tiles {text!r}: expected ROWSxCOLS with both >= 1, e.g. 2x2 or "
                         "1x4 (optionally with cuts: 2x4@x=540,1036,1358@y=648)")
    rows, cols = int(m.group(1)), int(m.group(2))
    cuts: dict[str, tuple[int, ...]] = {}
    for part in filter(None, (p.strip() for p in m.group(3).split("@"))):
        axis, _, values = part.partition("=")
        axis = axis.strip()
        if axis in cuts:
            raise InputError(f"--tiles {text!r}: @{axis}= given twice")
        try:
            cuts[axis] = tuple(int(v) for v in values.split(",") if v.strip())
        except ValueError:
            raise InputError(f"--tiles {text!r}: @{axis}= takes integers, px") from None
    xs, ys = cuts.get("x", ()), cuts.get("y", ())
    for axis, vals, n in (("x", xs, cols), ("y", ys, rows)):
        if vals and len(vals) != n - 1:
            raise InputError(f"--tiles {text!r}: @{axis}= gives {len(vals)} cuts, "
                             f"{rows}x{cols} tiles have {n - 1}")
        if any(b <= a for a, b in zip(vals, vals[1:], strict=False)) or any(v <= 0 for v in vals):
            raise InputError(f"--tiles {text!r}: @{axis}= cuts must be > 0 and increasing")
    return Tiling(rows, cols, xs, ys)


#: a replica's share of an owned target's work in a tile: it joins the tile's problem
#: (pairs, solve) but is searched and learnt by its owner (docs/PIPELINE.md, session 13)
REPLICA_SHARE = 0.3


def balanced_tiling(xy: np.ndarray, rows: int, cols: int, width: int, height: int,
                    halo: float = 0.0, replica_share: float = REPLICA_SHARE) -> Tiling:
    """``rows x cols`` tiles of a ``width x height`` image cut where each row, and each
    column, has about as much work: the points ``xy`` ``(N, 2)`` px (the seeds) it holds
    and, ``halo`` px beyond its inner cuts, ``replica_share`` of each it holds as a
    replica. With ``halo`` 0 the cuts are at the points' quantiles. A middle column has
    replicas on both sides and an outer one on one: it gets fewer people of its own.
    Even cuts where there are too few points to say."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    share = float(replica_share) if halo > 0 else 0.0

    def cuts(v: np.ndarray, n: int, size: int) -> tuple[int, ...]:
        if n < 2 or len(v) < 2 * n:
            return ()  # even
        v = np.sort(v)
        q = (_even_work(v, n, halo, share) if share else
             np.quantile(v, np.arange(1, n) / n))
        c = np.clip(np.rint(q).astype(int), 1, size - 1)
        if np.any(np.diff(c) < 1):  # many people on one line: even cuts
            return ()
        return tuple(int(x) for x in c)

    ok = np.isfinite(xy).all(axis=1)
    return Tiling(rows, cols, cuts(xy[ok, 0], cols, width), cuts(xy[ok, 1], rows, height))


def _loads(v: np.ndarray, cuts: np.ndarray, halo: float, share: float) -> np.ndarray:
    """The work of each part of the sorted points ``v`` between ``cuts``: its points, and
    ``share`` of those within ``halo`` beyond each inner cut."""
    edges = np.concatenate([[-np.inf], cuts, [np.inf]])
    count = np.diff(v.searchsorted(edges)).astype(np.float64)
    below = v.searchsorted(cuts) - v.searchsorted(cuts - halo)  # left of a cut
    above = v.searchsorted(cuts + halo) - v.searchsorted(cuts)  # right of it
    count[1:] += share * below  # the part right of a cut holds those as replicas
    count[:-1] += share * above
    return count


def _even_work(v: np.ndarray, n: int, halo: float, share: float) -> np.ndarray:
    """The ``n - 1`` cuts of the sorted points ``v`` that give every part the same
    :func:`_loads`: for a trial work, each cut in turn where its part reaches it (the
    part's work grows with its cut), and the trial work bisected until the last part
    gets it too."""
    lo_v, hi_v = float(v[0]), float(v[-1]) + 1.0

    def sweep(work: float) -> tuple[np.ndarray, float]:
        out = []
        for _ in range(n - 1):
            lo, hi = (out[-1] if out else lo_v), hi_v
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                if _loads(v, np.array([*out, mid]), halo, share)[len(out)] < work:
                    lo = mid
                else:
                    hi = mid
            out.append(hi)
        return np.array(out), _loads(v, np.array(out), halo, share)[-1]

    lo_w, hi_w = 0.0, float(len(v)) * (1.0 + 2.0 * share)
    for _ in range(40):
        work = 0.5 * (lo_w + hi_w)
        if sweep(work)[1] > work:  # the last part is left too much: every part takes more
            lo_w = work
        else:
            hi_w = work
    return sweep(0.5 * (lo_w + hi_w))[0]


@dataclass(frozen=True)
class Grid:
    """``rows x cols`` tiles over a ``width x height`` image (pixels).

    Tile column ``c`` spans ``x`` in ``[c * width // cols, (c + 1) * width // cols)``,
    rows likewise, unless ``xs`` (``cols - 1`` inner column cuts, px) and ``ys`` (row
    cuts) say where; every tile is at least 1 px wide and high.
    """

    width: int
    height: int
    rows: int = 1
    cols: int = 1
    xs: tuple[int, ...] = ()
    ys: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        for name in ("width", "height", "rows", "cols"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"Grid {name} {v!r} must be an int >= 1")
        if self.cols > self.width or self.rows > self.height:
            raise InputError(f"{self.rows}x{self.cols} tiles do not fit a {self.width}x"
                             f"{self.height} image (at most one tile per pixel); use fewer tiles")
        for axis, cuts, n, size in (("x", self.xs, self.cols, self.width),
                                    ("y", self.ys, self.rows, self.height)):
            if cuts and (len(cuts) != n - 1 or cuts[0] <= 0 or cuts[-1] >= size
                         or any(b <= a for a, b in zip(cuts, cuts[1:], strict=False))):
                raise InputError(f"tile cuts {axis}={','.join(map(str, cuts))} do not cut a "
                                 f"{self.width}x{self.height} image into {self.rows}x"
                                 f"{self.cols} tiles (give {n - 1} increasing cuts inside "
                                 f"0..{size})")

    @property
    def tiles(self) -> int:
        """Number of tiles, ``rows * cols``."""
        return self.rows * self.cols

    @property
    def x_edges(self) -> np.ndarray:
        """``(cols + 1,)`` int64 column edges, px, from 0 to width (read-only)."""
        return self._edges[0]

    @property
    def y_edges(self) -> np.ndarray:
        """``(rows + 1,)`` int64 row edges, px, from 0 to height (read-only)."""
        return self._edges[1]

    @cached_property
    def _edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The column and row edges, then the inner ones, made once (a frame asks for
        them in every :meth:`rect` and :meth:`tile_of`)."""
        xe = (np.array([0, *self.xs, self.width], np.int64) if self.xs else
              np.arange(self.cols + 1, dtype=np.int64) * self.width // self.cols)
        ye = (np.array([0, *self.ys, self.height], np.int64) if self.ys else
              np.arange(self.rows + 1, dtype=np.int64) * self.height // self.rows)
        out = (xe, ye, xe[1:-1], ye[1:-1])
        for a in out:
            a.flags.writeable = False
        return out

    @cached_property
    def _rects(self) -> tuple[Rect, ...]:
        xe, ye = self.x_edges.tolist(), self.y_edges.tolist()
        return tuple((xe[t % self.cols], ye[t // self.cols], xe[t % self.cols + 1],
                      ye[t // self.cols + 1]) for t in range(self.tiles))

    def _check(self, t: int) -> tuple[int, int]:
        if isinstance(t, bool) or not isinstance(t, int | np.integer) or not 0 <= t < self.tiles:
            raise ValueError(f"tile {t!r} is not one of 0..{self.tiles - 1}")
        return int(t) // self.cols, int(t) % self.cols

    def rect(self, t: int) -> Rect:
        """``(x0, y0, x1, y1)`` of tile ``t``, px, half-open."""
        if type(t) is int and 0 <= t < self.rows * self.cols:  # the usual case: one lookup
            return self._rects[t]
        r, c = self._check(t)
        return self._rects[r * self.cols + c]

    def crop(self, t: int, margin: int = 0) -> Rect:
        """Tile ``t`` grown by ``margin`` px on every side and clipped to the image."""
        if margin < 0:
            raise ValueError(f"margin {margin} must be >= 0")
        x0, y0, x1, y1 = self.rect(t)
        return (max(0, x0 - margin), max(0, y0 - margin), min(self.width, x1 + margin),
                min(self.height, y1 + margin))

    def tile_of(self, xy: np.ndarray) -> np.ndarray:
        """``(N,)`` int64 tile of each point of ``xy`` (``(N, 2)`` px, x then y).

        A point outside the image goes to the nearest tile (coordinates clipped);
        NaN or infinite coordinates are a ValueError.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if not np.isfinite(xy).all():
            raise ValueError("tile_of: coordinates must be finite")
        _, _, xi, yi = self._edges
        c = xi.searchsorted(xy[:, 0], side="right")
        r = yi.searchsorted(xy[:, 1], side="right")
        return (r * self.cols + c).astype(np.int64)

    def neighbours(self, t: int) -> tuple[int, ...]:
        """The tiles touching tile ``t`` at an edge or a corner, ascending."""
        r, c = self._check(t)
        return tuple(
            rr * self.cols + cc
            for rr in range(max(0, r - 1), min(self.rows, r + 2))
            for cc in range(max(0, c - 1), min(self.cols, c + 2))
            if (rr, cc) != (r, c)
        )
