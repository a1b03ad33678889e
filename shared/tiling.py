"""Spatial tiles of an image: which tracker worker owns which pixels.

A :class:`Grid` cuts a ``width x height`` image into ``rows x cols`` tiles,
numbered row-major (tile ``t`` is row ``t // cols``, column ``t % cols``). Tile
edges are integers, the tiles are half-open rectangles ``[x0, x1) x [y0, y1)``
and cover the image exactly, without overlap. A worker receives its tile's
:meth:`Grid.crop` (the tile plus a margin, the halo) and owns the targets whose
centre :meth:`Grid.tile_of` puts in its tile.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from crowdtrack.errors import InputError

__all__ = ["Grid", "parse_tiles", "round_robin"]

Rect = tuple[int, int, int, int]


def round_robin(workers: int, tiles: int) -> list[list[int]]:
    """The tiles of each of ``workers`` workers, round robin: worker ``w`` serves the
    tiles ``t`` with ``t % workers == w`` (``crowdtrack run``, ``tracker --share``)."""
    return [[t for t in range(tiles) if t % workers == w] for w in range(workers)]


def parse_tiles(text: str) -> tuple[int, int]:
    """``"RxC"`` (e.g. ``"2x2"``, ``"1x4"``) -> ``(rows, cols)``; InputError otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise InputError(f"--tiles {text!r}: expected ROWSxCOLS with both >= 1, e.g. 2x2 or 1x4")
    return int(m.group(1)), int(m.group(2))


@dataclass(frozen=True)
class Grid:
    """``rows x cols`` tiles over a ``width x height`` image (pixels).

    Tile column ``c`` spans ``x`` in ``[c * width // cols, (c + 1) * width // cols)``,
    rows likewise; every tile is at least 1 px wide and high.
    """

    width: int
    height: int
    rows: int = 1
    cols: int = 1

    def __post_init__(self) -> None:
        for name in ("width", "height", "rows", "cols"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"Grid {name} {v!r} must be an int >= 1")
        if self.cols > self.width or self.rows > self.height:
            raise InputError(f"{self.rows}x{self.cols} tiles do not fit a {self.width}x"
                             f"{self.height} image (at most one tile per pixel); use fewer tiles")

    @property
    def tiles(self) -> int:
        """Number of tiles, ``rows * cols``."""
        return self.rows * self.cols

    @property
    def x_edges(self) -> np.ndarray:
        """``(cols + 1,)`` int64 column edges, px, from 0 to width."""
        return np.arange(self.cols + 1, dtype=np.int64) * self.width // self.cols

    @property
    def y_edges(self) -> np.ndarray:
        """``(rows + 1,)`` int64 row edges, px, from 0 to height."""
        return np.arange(self.rows + 1, dtype=np.int64) * self.height // self.rows

    def _check(self, t: int) -> tuple[int, int]:
        if isinstance(t, bool) or not isinstance(t, int | np.integer) or not 0 <= t < self.tiles:
            raise ValueError(f"tile {t!r} is not one of 0..{self.tiles - 1}")
        return int(t) // self.cols, int(t) % self.cols

    def rect(self, t: int) -> Rect:
        """``(x0, y0, x1, y1)`` of tile ``t``, px, half-open."""
        r, c = self._check(t)
        xe, ye = self.x_edges, self.y_edges
        return int(xe[c]), int(ye[r]), int(xe[c + 1]), int(ye[r + 1])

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
        c = np.searchsorted(self.x_edges[1:-1], xy[:, 0], side="right")
        r = np.searchsorted(self.y_edges[1:-1], xy[:, 1], side="right")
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
