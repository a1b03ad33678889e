"""Track and ground-truth files in the formats other tools read: MOTChallenge text and
JSON lines, besides crowdtrack's own CSV (:mod:`crowdtrack.io.tables`).

- **crowdtrack CSV** (``.csv``): SPEC section 4, a header row; frames from 0;
  ``x, y`` the box centre.
- **MOTChallenge** (``.txt``): no header, one box a line, frames from 1, the box by its
  top-left corner. Tracks (a tracker's results, as TrackEval reads them):
  ``frame,id,bb_left,bb_top,bb_width,bb_height,conf,-1,-1,-1``. Ground truth (``gt.txt``
  of MOT16/17/20): ``frame,id,bb_left,bb_top,bb_width,bb_height,consider,class,
  visibility``; read, only rows to consider (flag 1) of class 1 (pedestrian) are kept,
  when the file has those columns.
- **JSON lines** (``.jsonl``, ``.ndjson``): one object a row, crowdtrack's columns as
  keys (``{"frame": 0, "id": 7, "x": 10.5, "y": 20.0, "w": 12.0, "h": 12.0,
  "score": 0.9}``; ``state`` when known; ground truth without ``score``, its box
  optional).

The format is given (``fmt``: ``"csv"``, ``"mot"``, ``"jsonl"``), or told by the file's
extension, or else by its first line. Readers raise
:class:`~crowdtrack.errors.InputError` naming the file, the line and the problem.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from crowdtrack.errors import InputError
from crowdtrack.io.tables import (
    TRACK_STATES,
    GroundTruth,
    Tracks,
    _check_unique,
    _write,
    atomic_text,
    read_ground_truth,
    read_tracks,
    write_ground_truth,
    write_tracks,
)

__all__ = [
    "FORMATS",
    "file_format",
    "read_ground_truth_file",
    "read_tracks_file",
    "write_ground_truth_file",
    "write_tracks_file",
]

#: the formats, by name
FORMATS = ("csv", "mot", "jsonl")

_BY_SUFFIX = {".csv": "csv", ".txt": "mot", ".jsonl": "jsonl", ".ndjson": "jsonl"}


def file_format(path: str | Path, fmt: str | None = None) -> str:
    """The format of ``path``: ``fmt`` when given, else told by its extension."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise InputError(f"format {fmt!r}: expected one of {', '.join(FORMATS)}")
        return fmt
    suffix = Path(path).suffix.lower()
    if suffix in _BY_SUFFIX:
        return _BY_SUFFIX[suffix]
    sniffed = _sniff(Path(path))
    if sniffed is None:
        raise InputError(f"{path}: cannot tell the format from the extension {suffix!r} or "
                         "the first line: name it .csv (crowdtrack), .txt (MOTChallenge) or "
                         ".jsonl (JSON lines), or give the format")
    return sniffed


def _sniff(path: Path) -> str | None:
    """The format of an existing file by its first non-empty line: ``{`` JSON lines, only
    numbers MOTChallenge, a header crowdtrack CSV; None when unreadable."""
    try:
        with path.open(encoding="utf-8") as fh:
            first = next((ln.strip() for ln in fh if ln.strip()), "")
    except (OSError, UnicodeDecodeError):
        return None
    if not first:
        return None
    if first.startswith("{"):
        return "jsonl"
    try:
        [float(v) for v in first.split(",")]
    except ValueError:
        return "csv"
    return "mot"


# --------------------------------------------------------------------------- reading


def read_tracks_file(path: str | Path, fmt: str | None = None) -> Tracks:
    """Tracks from a crowdtrack CSV, a MOTChallenge results file or JSON lines."""
    fmt = file_format(path, fmt)
    if fmt == "csv":
        return read_tracks(path)
    if fmt == "mot":
        a, lines = _read_mot(Path(path), 7)
        frame, ids, xy, wh = _mot_boxes(Path(path), a, lines)
        return Tracks(frame=frame, ids=ids, xy=xy, wh=wh, score=a[:, 6].copy())
    rows = _read_jsonl(Path(path), ("frame", "id", "x", "y", "w", "h"),
                       ("score", "state"))
    n = len(rows["frame"])
    score = rows["score"] if rows["score"] is not None else np.ones(n)
    state = rows["state"]
    return Tracks(frame=rows["frame"], ids=rows["id"],
                  xy=np.column_stack([rows["x"], rows["y"]]).reshape(-1, 2),
                  wh=np.column_stack([rows["w"], rows["h"]]).reshape(-1, 2), score=score,
                  state=state)


def read_ground_truth_file(path: str | Path, fmt: str | None = None) -> GroundTruth:
    """Ground truth from a crowdtrack CSV, a MOTChallenge ``gt.txt`` or JSON lines."""
    fmt = file_format(path, fmt)
    if fmt == "csv":
        return read_ground_truth(path)
    if fmt == "mot":
        a, lines = _read_mot(Path(path), 6)
        keep = np.ones(len(a), bool)
        if a.shape[1] >= 8:  # consider flag and class: pedestrians to consider
            keep = (a[:, 6] != 0) & (a[:, 7] == 1)
        elif a.shape[1] >= 7:
            keep = a[:, 6] != 0
        frame, ids, xy, wh = _mot_boxes(Path(path), a[keep], lines[keep])
        if not len(frame):
            raise InputError(f"{path}: no ground-truth rows to consider (flag 1, class 1)")
        return GroundTruth(frame=frame, ids=ids, xy=xy, wh=wh)
    rows = _read_jsonl(Path(path), ("frame", "id", "x", "y"), ("w", "h"))
    n = len(rows["frame"])
    if not n:
        raise InputError(f"{path}: no ground-truth rows")
    wh = (np.column_stack([rows["w"], rows["h"]]) if rows["w"] is not None
          and rows["h"] is not None else np.full((n, 2), np.nan))
    return GroundTruth(frame=rows["frame"], ids=rows["id"],
                       xy=np.column_stack([rows["x"], rows["y"]]), wh=wh)


def _read_text(path: Path, what: str) -> str:
    """The text of ``path`` (``what`` it should be, for the error)."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected {what}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (cannot decode as UTF-8)") from None


def _read_mot(path: Path, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """``(rows (M, k) float64, their line numbers (M,))`` of a MOTChallenge file, at
    least ``columns`` numbers a line."""
    lines = _read_text(path, "a MOTChallenge text file").splitlines()
    keep = [i for i, ln in enumerate(lines) if ln.strip()]
    if not keep:
        return np.zeros((0, columns)), np.zeros(0, np.int64)
    fields = [lines[i].replace(" ", "").split(",") for i in keep]
    width = len(fields[0])
    for i, f in zip(keep, fields, strict=True):
        if len(f) != width or width < columns:
            raise InputError(
                f"{path}: line {i + 1}: {len(f)} fields, expected "
                + (f"{width} like line {keep[0] + 1}" if width >= columns
                   else f"at least {columns}")
                + " (MOTChallenge: frame,id,bb_left,bb_top,bb_width,bb_height,...)")
    try:
        a = np.asarray(fields, dtype=str).astype(np.float64)
    except ValueError:
        for i, f in zip(keep, fields, strict=True):
            for k, v in enumerate(f):
                try:
                    float(v)
                except ValueError:
                    raise InputError(f"{path}: line {i + 1}: field {k + 1}: {v!r} is not a "
                                     "number") from None
        raise
    bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
    if bad.size:
        raise InputError(f"{path}: line {keep[int(bad[0])] + 1}: a value is not finite")
    return a, np.asarray(keep, np.int64) + 1


def _mot_boxes(path: Path, a: np.ndarray, lines: np.ndarray):
    """Frames from 0, ids, centres and sizes of MOTChallenge rows ``a``."""
    for k, name in ((0, "frame"), (1, "id")):
        bad = np.flatnonzero(a[:, k] != np.round(a[:, k]))
        if bad.size:
            raise InputError(f"{path}: line {lines[bad[0]]}: the {name} "
                             f"{a[bad[0], k]:g} is not an integer")
    bad = np.flatnonzero(a[:, 0] < 1)
    if bad.size:
        raise InputError(f"{path}: line {lines[bad[0]]}: frame {a[bad[0], 0]:g}: "
                         "MOTChallenge frames count from 1")
    frame = a[:, 0].astype(np.int64) - 1
    ids = a[:, 1].astype(np.int64)
    wh = a[:, 4:6].copy()
    xy = a[:, 2:4] + wh / 2
    order = np.lexsort((ids, frame))
    same = np.flatnonzero((frame[order][1:] == frame[order][:-1])
                          & (ids[order][1:] == ids[order][:-1]))
    if same.size:
        dup = int(order[same[0] + 1])
        raise InputError(f"{path}: line {lines[dup]}: id {ids[dup]} twice in frame "
                         f"{frame[dup] + 1}")
    return frame, ids, xy, wh


def _read_jsonl(path: Path, required: tuple[str, ...], optional: tuple[str, ...]) -> dict:
    """Columns of a JSON-lines file: ``required`` keys in every object, ``optional``
    ones in all or none (None when absent)."""
    text = _read_text(path, "a JSON-lines file")
    cols: dict[str, list] = {k: [] for k in (*required, *optional)}
    seen_optional: dict[str, int] = {}
    lines: list[int] = []  # the line of each row
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise InputError(f"{path}: line {i}: not JSON ({exc.msg})") from None
        if not isinstance(obj, dict):
            raise InputError(f"{path}: line {i}: expected an object with keys "
                             f"{', '.join(required)}")
        for k in required:
            if k not in obj:
                raise InputError(f"{path}: line {i}: no {k!r} (each line needs "
                                 f"{', '.join(required)})")
        for k in optional:
            if (k in obj) != (seen_optional.setdefault(k, int(k in obj)) == 1):
                raise InputError(f"{path}: line {i}: {k!r} is in some lines and not in "
                                 "others: give it on every line or none")
        for k in cols:
            if k in obj:
                v = obj[k]
                if k == "state":
                    if v not in TRACK_STATES:
                        raise InputError(f"{path}: line {i}: state {v!r} is not one of "
                                         f"{', '.join(TRACK_STATES)}")
                elif k in ("frame", "id"):
                    if type(v) is not int:
                        raise InputError(f"{path}: line {i}: {k} {v!r} is not an integer")
                    if k == "frame" and v < 0:
                        raise InputError(f"{path}: line {i}: frame {v} is negative")
                elif (isinstance(v, bool) or not isinstance(v, int | float)
                      or not math.isfinite(v)):
                    raise InputError(f"{path}: line {i}: {k} {v!r} is not a finite number")
                cols[k].append(v)
        lines.append(i)
    out: dict = {}
    for k, v in cols.items():
        if k in optional and not seen_optional.get(k):
            out[k] = None
        elif k == "state":
            out[k] = np.asarray(v, dtype=str)
        elif k in ("frame", "id"):
            out[k] = np.asarray(v, np.int64).reshape(-1)
        else:
            out[k] = np.asarray(v, np.float64).reshape(-1)
    _check_unique(path, np.stack([out["frame"], out["id"]], axis=1), lines, "(frame, id)")
    return out


# --------------------------------------------------------------------------- writing


def write_tracks_file(path: str | Path, tracks: Tracks, fmt: str | None = None) -> None:
    """Write ``tracks`` in ``fmt`` (default: told by the extension), by frame then id."""
    fmt = file_format(path, fmt)
    if fmt == "csv":
        write_tracks(path, tracks)
        return
    order = np.lexsort((tracks.ids, tracks.frame))
    if fmt == "mot":
        left = tracks.xy - tracks.wh / 2
        rows = np.column_stack([tracks.frame + 1, tracks.ids, left, tracks.wh,
                                tracks.score])[order].astype(np.float64)
        _write(Path(path), None, rows, "%d,%d,%.3f,%.3f,%.2f,%.2f,%.4f,-1,-1,-1")
        return
    lines = []
    for i in order:
        obj = {"frame": int(tracks.frame[i]), "id": int(tracks.ids[i]),
               "x": round(float(tracks.xy[i, 0]), 3), "y": round(float(tracks.xy[i, 1]), 3),
               "w": round(float(tracks.wh[i, 0]), 2), "h": round(float(tracks.wh[i, 1]), 2),
               "score": round(float(tracks.score[i]), 4)}
        if tracks.state is not None:
            obj["state"] = str(tracks.state[i])
        lines.append(json.dumps(obj) + "\n")
    with atomic_text(path) as fh:
        fh.writelines(lines)


def write_ground_truth_file(path: str | Path, gt: GroundTruth, fmt: str | None = None, *,
                            box: tuple[float, float] | None = None) -> None:
    """Write ``gt`` in ``fmt``. MOTChallenge needs a box on every row: rows without one
    get ``box`` (width, height px); without it such rows are an error."""
    fmt = file_format(path, fmt)
    if fmt == "csv":
        write_ground_truth(path, gt)
        return
    order = np.lexsort((gt.ids, gt.frame))
    if fmt == "mot":
        wh = gt.wh.copy()
        none = np.isnan(wh).any(axis=1)
        if none.any():
            if box is None:
                raise InputError(f"{path}: {int(none.sum())} ground-truth rows have no box, "
                                 "and MOTChallenge needs one: give a box size (--box WxH)")
            wh[none] = box
        left = gt.xy - wh / 2
        rows = np.column_stack([gt.frame + 1, gt.ids, left, wh])[order].astype(np.float64)
        _write(Path(path), None, rows, "%d,%d,%.3f,%.3f,%.2f,%.2f,1,1,1")
        return
    boxed = ~np.isnan(gt.wh).any(axis=1)
    if boxed.any() and not boxed.all():
        raise InputError(f"{path}: some ground-truth rows have a box and others none: JSON "
                         "lines carry w, h on every line or none")
    lines = []
    for i in order:
        obj = {"frame": int(gt.frame[i]), "id": int(gt.ids[i]),
               "x": round(float(gt.xy[i, 0]), 3), "y": round(float(gt.xy[i, 1]), 3)}
        if not np.isnan(gt.wh[i]).any():
            obj.update(w=round(float(gt.wh[i, 0]), 2), h=round(float(gt.wh[i, 1]), 2))
        lines.append(json.dumps(obj) + "\n")
    with atomic_text(path) as fh:
        fh.writelines(lines)
