"""CSV tables of SPEC section 4: seeds, ground truth and tracks.

Every file has a header row; coordinates are pixels; ``frame`` is the 0-based
index of the decoded video frame. Readers validate as they parse and raise
:class:`crowdtrack.errors.InputError` with a one-line message naming the file,
the line and the problem. Extra columns are allowed and ignored.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from crowdtrack.errors import InputError

__all__ = [
    "Births",
    "GroundTruth",
    "Seeds",
    "Tracks",
    "atomic_text",
    "read_births",
    "read_ground_truth",
    "read_seeds",
    "read_tracks",
    "write_ground_truth",
    "write_seeds",
    "write_tracks",
]

TRACK_STATES = ("tentative", "active", "lost", "ended")


@dataclass(frozen=True)
class Seeds:
    """Initial targets at frame 0.

    Attributes:
        ids: ``(N,)`` int64 target ids, unique.
        xy: ``(N, 2)`` float64 target centres, pixels.
        wh: ``(N, 2)`` float64 box sizes (width, height), pixels, > 0.
    """

    ids: np.ndarray
    xy: np.ndarray
    wh: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])


@dataclass(frozen=True)
class GroundTruth:
    """Ground-truth points, one row per person per frame they are in the image.

    Attributes:
        frame: ``(M,)`` int64 frame indices, >= 0.
        ids: ``(M,)`` int64 person ids.
        xy: ``(M, 2)`` float64 points, pixels.
        wh: ``(M, 2)`` float64 box sizes, pixels; NaN where the file has none.
    """

    frame: np.ndarray
    ids: np.ndarray
    xy: np.ndarray
    wh: np.ndarray

    def __len__(self) -> int:
        return int(self.frame.shape[0])


@dataclass(frozen=True)
class Tracks:
    """Tracker output, one row per live target per frame.

    Attributes:
        frame: ``(M,)`` int64 frame indices.
        ids: ``(M,)`` int64 target ids.
        xy: ``(M, 2)`` float64 target centres, pixels.
        wh: ``(M, 2)`` float64 box sizes, pixels.
        score: ``(M,)`` float64 confidence, higher is better.
        state: ``(M,)`` str lifecycle state (one of ``TRACK_STATES``) or None
            when the file has no ``state`` column.
    """

    frame: np.ndarray
    ids: np.ndarray
    xy: np.ndarray
    wh: np.ndarray
    score: np.ndarray
    state: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.frame.shape[0])


# --------------------------------------------------------------------------- reading


def _read_rows(path: Path, required: Sequence[str], optional: Sequence[str]):
    """Return ``(columns, lines)``: column name -> list of strings, and line numbers."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None or not any(h.strip() for h in header):
                raise InputError(
                    f"{path}: empty file; expected a header row with columns "
                    f"{','.join(required)}"
                )
            header = [h.strip().lower() for h in header]
            missing = [c for c in required if c not in header]
            if missing:
                raise InputError(
                    f"{path}: missing column{'s' if len(missing) > 1 else ''} "
                    f"{', '.join(repr(c) for c in missing)} (header is: {','.join(header)}); "
                    f"expected {','.join(required)}"
                )
            wanted = [c for c in list(required) + list(optional) if c in header]
            index = {c: header.index(c) for c in wanted}
            columns: dict[str, list[str]] = {c: [] for c in wanted}
            lines: list[int] = []
            width = len(header)
            for row in reader:
                if not row or (len(row) == 1 and not row[0].strip()):
                    continue
                if len(row) != width:
                    raise InputError(
                        f"{path}: line {reader.line_num}: {len(row)} fields, the header has "
                        f"{width}"
                    )
                for c, i in index.items():
                    columns[c].append(row[i].strip())
                lines.append(reader.line_num)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a CSV file") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text CSV file (cannot decode as UTF-8)") from None
    except csv.Error as exc:
        raise InputError(f"{path}: malformed CSV: {exc}") from None
    return columns, lines


def _as_int(path: Path, name: str, values: list[str], lines: list[int]) -> np.ndarray:
    try:
        return np.asarray(values, dtype=str).astype(np.int64) if values else np.zeros(0, np.int64)
    except (ValueError, OverflowError):
        for value, line in zip(values, lines, strict=True):
            try:
                int(value)
            except ValueError:
                raise InputError(
                    f"{path}: line {line}: column '{name}': {value!r} is not an integer"
                ) from None
        raise


def _as_float(
    path: Path, name: str, values: list[str], lines: list[int], empty_ok: bool = False
) -> np.ndarray:
    """Parse a float column; with ``empty_ok`` an empty field is NaN (no value)."""
    empty = np.asarray(values, dtype=str) == "" if empty_ok else None
    if empty is not None and empty.any():
        values = ["nan" if e else v for v, e in zip(values, empty, strict=True)]
    try:
        arr = np.asarray(values, dtype=str).astype(np.float64) if values else np.zeros(0)
    except ValueError:
        for value, line in zip(values, lines, strict=True):
            try:
                float(value)
            except ValueError:
                raise InputError(
                    f"{path}: line {line}: column '{name}': {value!r} is not a number"
                ) from None
        raise
    bad = ~np.isfinite(arr)
    if empty is not None:
        bad &= ~empty
    bad = np.flatnonzero(bad)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{path}: line {lines[i]}: column '{name}': {values[i]!r} is not a finite number"
        )
    return arr


def _check_positive(path: Path, name: str, arr: np.ndarray, lines: list[int]) -> None:
    bad = np.flatnonzero(arr <= 0)
    if bad.size:
        i = int(bad[0])
        raise InputError(f"{path}: line {lines[i]}: column '{name}': {arr[i]:g} must be > 0")


def _check_unique(path: Path, keys: np.ndarray, lines: list[int], what: str) -> None:
    """Raise on the first repeated row of ``keys`` (``(M,)`` or ``(M, k)`` int64)."""
    if keys.shape[0] < 2:
        return
    order = np.lexsort(keys.T[::-1]) if keys.ndim == 2 else np.argsort(keys, kind="stable")
    sk = keys[order]
    same = np.all(sk[1:] == sk[:-1], axis=1) if keys.ndim == 2 else sk[1:] == sk[:-1]
    dup = np.flatnonzero(same)
    if dup.size:
        first, second = sorted((int(order[dup[0]]), int(order[dup[0] + 1])))
        value = keys[second].tolist()
        shown = ", ".join(map(str, value)) if isinstance(value, list) else str(value)
        raise InputError(
            f"{path}: line {lines[second]}: duplicate {what} {shown} "
            f"(first on line {lines[first]})"
        )


def _targets(path: Path, cols, lines) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ids, xy, wh)`` of the ``id,x,y,w,h`` columns: boxes > 0, ids unique."""
    ids = _as_int(path, "id", cols["id"], lines)
    xy = np.stack([_as_float(path, c, cols[c], lines) for c in ("x", "y")], axis=1)
    wh = np.stack([_as_float(path, c, cols[c], lines) for c in ("w", "h")], axis=1)
    _check_positive(path, "w", wh[:, 0], lines)
    _check_positive(path, "h", wh[:, 1], lines)
    _check_unique(path, ids, lines, "id")
    return ids, xy, wh


def read_seeds(path: str | Path) -> Seeds:
    """Read a seeds file ``id,x,y,w,h`` (SPEC section 4)."""
    path = Path(path)
    cols, lines = _read_rows(path, ("id", "x", "y", "w", "h"), ())
    if not lines:
        raise InputError(f"{path}: no seeds (the file has a header but no rows)")
    return Seeds(*_targets(path, cols, lines))


@dataclass(frozen=True)
class Births:
    """Targets that appear after frame 0: ``frame`` ``(K,)`` the frame each is seen in
    (tracked from the next), then as :class:`Seeds`."""

    frame: np.ndarray
    ids: np.ndarray
    xy: np.ndarray
    wh: np.ndarray

    def at(self, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ids, xy, wh)`` of the births seen in ``frame``."""
        m = self.frame == frame
        return self.ids[m], self.xy[m], self.wh[m]


def read_births(path: str | Path) -> Births:
    """Read a births file ``frame,id,x,y,w,h``: a seeds file whose rows appear at ``frame``
    (>= 1) — for ``crowdtrack track --births`` and ``crowdtrack ingest --births``."""
    path = Path(path)
    cols, lines = _read_rows(path, ("frame", "id", "x", "y", "w", "h"), ())
    frame = _as_int(path, "frame", cols["frame"], lines)
    _check_nonnegative_frames(path, frame, lines)
    return Births(frame, *_targets(path, cols, lines))


def read_ground_truth(path: str | Path) -> GroundTruth:
    """Read a ground-truth file ``frame,id,x,y`` (optional ``w,h``)."""
    path = Path(path)
    cols, lines = _read_rows(path, ("frame", "id", "x", "y"), ("w", "h"))
    if not lines:
        raise InputError(f"{path}: no ground-truth rows (the file has only a header)")
    frame = _as_int(path, "frame", cols["frame"], lines)
    _check_nonnegative_frames(path, frame, lines)
    ids = _as_int(path, "id", cols["id"], lines)
    xy = np.stack([_as_float(path, c, cols[c], lines) for c in ("x", "y")], axis=1)
    if "w" in cols and "h" in cols:  # optional box: an empty field means "no box"
        wh = np.stack(
            [_as_float(path, c, cols[c], lines, empty_ok=True) for c in ("w", "h")],
            axis=1,
        )
    else:
        wh = np.full_like(xy, np.nan)
    _check_unique(path, np.stack([frame, ids], axis=1), lines, "(frame, id)")
    return GroundTruth(frame=frame, ids=ids, xy=xy, wh=wh)


def read_tracks(path: str | Path) -> Tracks:
    """Read a tracks file ``frame,id,x,y,w,h,score`` (optional ``state``; without a
    ``score`` column every score is 1)."""
    path = Path(path)
    cols, lines = _read_rows(path, ("frame", "id", "x", "y", "w", "h"), ("score", "state"))
    frame = _as_int(path, "frame", cols["frame"], lines)
    _check_nonnegative_frames(path, frame, lines)
    ids = _as_int(path, "id", cols["id"], lines)
    xy = np.stack([_as_float(path, c, cols[c], lines) for c in ("x", "y")], axis=1).reshape(-1, 2)
    wh = np.stack([_as_float(path, c, cols[c], lines) for c in ("w", "h")], axis=1).reshape(-1, 2)
    score = (_as_float(path, "score", cols["score"], lines) if "score" in cols
             else np.ones(len(lines)))
    state = None
    if "state" in cols:
        state = np.asarray(cols["state"], dtype=str)
        bad = np.flatnonzero(~np.isin(state, TRACK_STATES))
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"{path}: line {lines[i]}: column 'state': {str(state[i])!r} is not one of "
                f"{', '.join(TRACK_STATES)}"
            )
    _check_unique(path, np.stack([frame, ids], axis=1), lines, "(frame, id)")
    return Tracks(frame=frame, ids=ids, xy=xy, wh=wh, score=score, state=state)


def _check_nonnegative_frames(path: Path, frame: np.ndarray, lines: list[int]) -> None:
    bad = np.flatnonzero(frame < 0)
    if bad.size:
        i = int(bad[0])
        raise InputError(f"{path}: line {lines[i]}: column 'frame': {frame[i]} is negative")


# --------------------------------------------------------------------------- writing


@contextmanager
def atomic_text(path: str | Path) -> Iterator[TextIO]:
    """A text file to write ``path`` through: a temp file beside it, renamed over
    ``path`` when the block ends without an error (removed when it fails)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    try:
        with tmp.open("w", encoding="utf-8", newline="\n") as fh:
            yield fh
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def _write(
    path: Path, header: str | None, rows: np.ndarray, fmt: str,
    extra: Sequence[str] | None = None
) -> None:
    """Write ``rows`` (``(M, k)`` float64) with a printf ``fmt`` under ``header`` (None:
    no header row); atomic via a temp file."""
    with atomic_text(path) as fh:
        if header is not None:
            fh.write(header + "\n")
        if extra is not None:
            for row, tail in zip(rows, extra, strict=True):
                fh.write(fmt % tuple(row) + "," + tail + "\n")
        elif rows.shape[0]:
            np.savetxt(fh, rows, fmt=fmt, delimiter=",")


def write_seeds(path: str | Path, seeds: Seeds) -> None:
    """Write ``seeds`` as ``id,x,y,w,h`` (positions to 1/1000 px)."""
    rows = np.column_stack([seeds.ids, seeds.xy, seeds.wh]).astype(np.float64)
    _write(Path(path), "id,x,y,w,h", rows, "%d,%.3f,%.3f,%.2f,%.2f")


def write_ground_truth(path: str | Path, gt: GroundTruth) -> None:
    """Write ``gt`` as ``frame,id,x,y,w,h`` sorted by frame then id.

    Without any box (``wh`` all NaN) the file is ``frame,id,x,y``; a missing box
    among others is an empty ``w,h``.
    """
    order = np.lexsort((gt.ids, gt.frame))
    boxed = ~np.isnan(gt.wh[order]).any(axis=1)
    if not boxed.any():
        rows = np.column_stack([gt.frame, gt.ids, gt.xy])[order].astype(np.float64)
        _write(Path(path), "frame,id,x,y", rows, "%d,%d,%.3f,%.3f")
    elif boxed.all():
        rows = np.column_stack([gt.frame, gt.ids, gt.xy, gt.wh])[order].astype(np.float64)
        _write(Path(path), "frame,id,x,y,w,h", rows, "%d,%d,%.3f,%.3f,%.2f,%.2f")
    else:
        rows = np.column_stack([gt.frame, gt.ids, gt.xy])[order].astype(np.float64)
        boxes = [f"{w:.2f},{h:.2f}" if ok else "," for (w, h), ok in zip(gt.wh[order], boxed,
                                                                           strict=True)]
        _write(Path(path), "frame,id,x,y,w,h", rows, "%d,%d,%.3f,%.3f", boxes)


def write_tracks(path: str | Path, tracks: Tracks) -> None:
    """Write ``tracks`` as ``frame,id,x,y,w,h,score[,state]`` sorted by frame then id."""
    order = np.lexsort((tracks.ids, tracks.frame))
    rows = np.column_stack(
        [tracks.frame, tracks.ids, tracks.xy, tracks.wh, tracks.score]
    )[order].astype(np.float64)
    fmt = "%d,%d,%.3f,%.3f,%.2f,%.2f,%.4f"
    if tracks.state is None:
        _write(Path(path), "frame,id,x,y,w,h,score", rows, fmt)
    else:
        _write(Path(path), "frame,id,x,y,w,h,score,state", rows, fmt, tracks.state[order])
