"""Real pedestrian trajectories as :class:`~crowdtrack.scenes.motion.Motion`.

Two public sources of ``../shared/data`` (found with :func:`crowdtrack.datapaths.data_path`,
never copied into the repository; see ``docs/DATA.md``):

- **Grand Central** (Yi, Li & Wang, CVPR 2015): ``grand_central/tracks.csv.gz``,
  ``id,frame,x,y`` in pixels of a 1920x1080 view, one annotated point every 20
  frames of a 25 fps video; 12,684 people.
- **UCY Crowds-by-Example** (Lerner, Chrysanthou & Lischinski, 2007):
  ``ucy/NAME/annotation.vsp`` control points ``x y frame gaze`` of a 720x576,
  25 fps video with (0, 0) at the image centre and y pointing up, and
  ``ucy/NAME/groups.txt``, people walking together.

Positions between annotated points are interpolated at every video frame with a
piecewise cubic Hermite interpolant whose slopes are those of PCHIP
(Fritsch-Carlson, as :class:`scipy.interpolate.PchipInterpolator`), applied to x
and y separately. It passes through every annotated point, has continuous
velocity, and never overshoots: between two annotated points each coordinate
stays between its two values. That matters here because standing people are
annotated sparsely (gaps of up to 69,280 frames in Grand Central, 1,343 in UCY
between two points a few pixels apart): a Catmull-Rom spline carries the walking
speed of the neighbouring segments into such a gap and swings the person far
away and back. A person is present (finite position) from their first to their
last annotated frame, NaN outside; nothing is extrapolated.
"""

from __future__ import annotations

import functools
import gzip
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from crowdtrack.datapaths import data_path
from crowdtrack.errors import InputError
from crowdtrack.scenes.motion import Motion

__all__ = [
    "GRAND_CENTRAL_FPS",
    "GRAND_CENTRAL_SHAPE",
    "INTERPOLATIONS",
    "UCY_FPS",
    "UCY_SCENES",
    "UCY_SHAPE",
    "grand_central_background",
    "grand_central_motion",
    "ucy_background",
    "ucy_motion",
]

GRAND_CENTRAL_SHAPE = (1080, 1920)
"""``(height, width)`` of the Grand Central view, pixels."""
GRAND_CENTRAL_FPS = 25.0
UCY_SHAPE = (576, 720)
"""``(height, width)`` of the UCY videos, pixels."""
UCY_FPS = 25.0
UCY_SCENES = ("students01", "students03", "zara01", "zara02")
"""UCY sequences available in ``../shared/data/ucy``."""
INTERPOLATIONS = ("pchip", "linear")
"""Interpolation between annotated points: monotone cubic (default) or straight lines."""

_SIZE_SPREAD = 0.12  # person size = target_size * U(1 - spread, 1 + spread)
_UCY_GROUP_BASE = 1  # groups.txt indices are 1-based (measured, see docs/DATA.md)


# --------------------------------------------------------------------------- trajectories


@dataclass(frozen=True)
class _Trajectories:
    """Annotated points of every person, sorted by person then frame.

    Attributes:
        ids: ``(P,)`` int64 person ids, ascending.
        person: ``(M,)`` int64 index into ``ids`` of each point (non-decreasing).
        frame: ``(M,)`` float64 video frame of each point, strictly increasing per person.
        xy: ``(M, 2)`` float64 image position, pixels (x right, y down).
        slope: ``(M, 2)`` float64 PCHIP derivative at each point, pixels per frame.
        first: ``(P,)`` float64 first annotated frame of each person.
        last: ``(P,)`` float64 last annotated frame of each person.
    """

    ids: np.ndarray
    person: np.ndarray
    frame: np.ndarray
    xy: np.ndarray
    slope: np.ndarray
    first: np.ndarray
    last: np.ndarray

    @classmethod
    def build(cls, ids: np.ndarray, person: np.ndarray, frame: np.ndarray,
              xy: np.ndarray) -> _Trajectories:
        """From sorted points (``person`` non-decreasing, frames increasing per person)."""
        starts = np.flatnonzero(np.r_[True, person[1:] != person[:-1]])
        ends = np.r_[starts[1:], person.size] - 1
        arrays = dict(
            ids=ids, person=person, frame=frame, xy=xy, slope=_pchip_slopes(person, frame, xy),
            first=frame[starts], last=frame[ends],
        )
        for a in arrays.values():
            a.setflags(write=False)  # shared through the cache
        return cls(**arrays)

    def present(self, start: int, frames: int) -> np.ndarray:
        """``(frames,)`` int64 people present at each frame of ``[start, start+frames)``."""
        first = np.ceil(self.first).astype(np.int64) - start
        last = np.floor(self.last).astype(np.int64) - start
        keep = (last >= 0) & (first < frames)
        count = np.zeros(frames + 1, np.int64)
        np.add.at(count, np.clip(first[keep], 0, frames), 1)
        np.add.at(count, np.clip(last[keep] + 1, 0, frames), -1)
        return np.cumsum(count)[:frames]

    def busiest_start(self, frames: int) -> int:
        """First start of the ``frames``-long window with the most person-frames present."""
        lo = int(np.ceil(self.first.min()))
        hi = int(np.floor(self.last.max()))
        span = hi - lo + 1
        if frames >= span:
            return lo
        csum = np.r_[0, np.cumsum(self.present(lo, span))]
        return lo + int(np.argmax(csum[frames:] - csum[:-frames]))

    def sample(self, start: int, frames: int, method: str) -> tuple[np.ndarray, np.ndarray]:
        """Positions at every frame of ``[start, start+frames)``.

        Returns ``(pos, cols)``: ``pos`` ``(frames, N, 2)`` float64 pixels, NaN where a
        person is absent, and ``cols`` ``(N,)`` int64 indices into ``ids`` of the N
        people present at least once in the window.
        """
        end = start + frames
        cols = np.flatnonzero((self.first < end) & (self.last >= start))
        pos = np.full((frames, cols.size, 2), np.nan)
        if cols.size == 0:
            return pos, cols
        # Pieces: each point i with its successor j (j = i for a person's last point).
        # A piece covers integer frames [ceil(t_i), ceil(t_j)), or {t_i} for the last point.
        inside = np.isin(self.person, cols)
        idx = np.flatnonzero(inside)
        nxt = np.minimum(idx + 1, self.person.size - 1)
        is_last = (nxt == idx) | (self.person[nxt] != self.person[idx])
        j = np.where(is_last, idx, nxt)
        t0, t1 = self.frame[idx], self.frame[j]
        lo = np.ceil(t0).astype(np.int64)
        hi = np.where(is_last, np.floor(t0).astype(np.int64) + 1, np.ceil(t1).astype(np.int64))
        lo = np.maximum(lo, start)
        hi = np.minimum(hi, end)
        n = np.maximum(hi - lo, 0)
        piece = np.repeat(np.arange(idx.size), n)
        t = lo[piece] + (np.arange(piece.size) - np.repeat(np.cumsum(n) - n, n))
        i, k = idx[piece], j[piece]
        h = (self.frame[k] - self.frame[i])[:, None]
        u = np.divide(t - self.frame[i], h[:, 0], out=np.zeros(piece.size), where=h[:, 0] > 0)
        u = u[:, None]
        p0, p1 = self.xy[i], self.xy[k]
        if method == "linear":
            xy = p0 + u * (p1 - p0)
        else:
            u2, u3 = u * u, u * u * u
            xy = ((2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * h * self.slope[i]
                  + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * h * self.slope[k])
        col = np.searchsorted(cols, self.person[i])
        pos[t - start, col] = xy
        return pos, cols


def _pchip_slopes(person: np.ndarray, frame: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """``(M, 2)`` PCHIP derivatives at the points, per person and coordinate.

    The same slopes as :class:`scipy.interpolate.PchipInterpolator` (Fritsch-Carlson
    weighted harmonic mean inside, the three-point shape-preserving rule at the ends,
    straight lines for two-point people, zero for one-point people), for all
    people at once. ``person`` ``(M,)``, ``frame`` ``(M,)``, ``xy`` ``(M, 2)``.
    """
    m = person.size
    d = np.zeros((m, 2))
    if m < 2:
        return d
    same = person[1:] == person[:-1]  # (M-1,) segment i -> i+1 inside one person
    h = np.diff(frame)[:, None]  # (M-1, 1)
    delta = np.divide(np.diff(xy, axis=0), h, out=np.zeros((m - 1, 2)), where=h > 0)
    # interior points i (1..M-2) with segments i-1 and i in the same person
    h0, h1 = h[:-1], h[1:]
    m0, m1 = delta[:-1], delta[1:]
    w1, w2 = 2 * h1 + h0, h1 + 2 * h0
    ok = (np.sign(m0) == np.sign(m1)) & (m0 != 0) & (m1 != 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        whmean = (w1 / m0 + w2 / m1) / (w1 + w2)
        interior = np.where(ok, 1.0 / whmean, 0.0)
    both = (same[:-1] & same[1:])[:, None]
    d[1:-1] = np.where(both, interior, 0.0)
    # ends: a segment with a same-person neighbour on one side only
    starts = np.flatnonzero(np.r_[True, ~same])  # first point of each person
    ends = np.r_[starts[1:], m] - 1
    npts = ends - starts + 1
    two = npts == 2
    d[starts[two]] = delta[starts[two]]
    d[ends[two]] = delta[starts[two]]
    many = npts >= 3
    s, e = starts[many], ends[many]
    d[s] = _edge_slope(h[s], h[s + 1], delta[s], delta[s + 1])
    d[e] = _edge_slope(h[e - 1], h[e - 2], delta[e - 1], delta[e - 2])
    return d


def _edge_slope(h0: np.ndarray, h1: np.ndarray, m0: np.ndarray, m1: np.ndarray) -> np.ndarray:
    """PCHIP end slope from the end segment (``h0``, ``m0``) and its neighbour (``h1``, ``m1``)."""
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    d = np.where(np.sign(d) != np.sign(m0), 0.0, d)
    clip = (np.sign(m0) != np.sign(m1)) & (np.abs(d) > 3 * np.abs(m0))
    return np.where(clip, 3 * m0, d)


def _window(traj: _Trajectories, frames: int, start: int | None, target_size: float,
            interpolation: str, what: str) -> tuple[int, np.ndarray, np.ndarray]:
    """Check the arguments; return ``(start, pos, cols)`` of the window."""
    if isinstance(frames, bool) or not isinstance(frames, int | np.integer) or frames < 1:
        raise InputError(f"{what}: frames={frames!r} must be a positive integer")
    if not np.isfinite(target_size) or target_size <= 0:
        raise InputError(f"{what}: target_size={target_size!r} must be a positive number of pixels")
    if interpolation not in INTERPOLATIONS:
        raise InputError(
            f"{what}: interpolation={interpolation!r} is not one of {', '.join(INTERPOLATIONS)}"
        )
    last = int(np.floor(traj.last.max()))
    if start is None:
        start = traj.busiest_start(int(frames))
    elif isinstance(start, bool) or not isinstance(start, int | np.integer) or start < 0:
        raise InputError(f"{what}: start={start!r} must be a non-negative integer or None")
    if start + frames - 1 > last:
        raise InputError(
            f"{what}: window start={start}, frames={frames} ends at frame {start + frames - 1}, "
            f"after the last annotated frame {last}; use start <= {max(last - frames + 1, 0)} "
            f"or fewer frames"
        )
    pos, cols = traj.sample(int(start), int(frames), interpolation)
    return int(start), pos, cols


def _sizes(ids: np.ndarray, target_size: float, seed: int) -> np.ndarray:
    """``(N,)`` float64 sizes around ``target_size``, a fixed draw per (seed, id)."""
    rng = np.random.default_rng(seed)
    factor = rng.uniform(1 - _SIZE_SPREAD, 1 + _SIZE_SPREAD, size=int(ids.max(initial=0)) + 1)
    return target_size * factor[ids]


def _image(path: Path, shape: tuple[int, int], what: str) -> np.ndarray:
    """Read a BGR uint8 image of ``shape`` (height, width) or raise InputError."""
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file (0 bytes), no image of {what}")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path}: not an image OpenCV can read ({what})")
    if img.shape[:2] != shape:
        raise InputError(
            f"{path}: image is {img.shape[1]}x{img.shape[0]}, expected {shape[1]}x{shape[0]}"
        )
    return img


# --------------------------------------------------------------------------- Grand Central


@functools.lru_cache(maxsize=2)
def _grand_central_trajectories(path: Path) -> _Trajectories:
    """Parse ``tracks.csv.gz`` (``id,frame,x,y``) once per path."""
    try:
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            header = fh.readline().strip().lower().replace(" ", "")
            if header != "id,frame,x,y":
                raise InputError(f"{path}: line 1: header {header!r}, expected 'id,frame,x,y'")
            table = np.loadtxt(fh, delimiter=",", dtype=np.float64, ndmin=2)
    except (OSError, EOFError, zlib.error) as exc:
        raise InputError(f"{path}: cannot read the gzip file: {exc}") from None
    except ValueError as exc:
        raise InputError(f"{path}: malformed row: {exc}") from None
    if table.shape[0] == 0 or table.shape[1] != 4:
        raise InputError(f"{path}: expected rows of 4 numbers id,frame,x,y")
    order = np.lexsort((table[:, 1], table[:, 0]))
    table = table[order]
    pid = table[:, 0].astype(np.int64)
    frame = table[:, 1]
    dup = np.flatnonzero((pid[1:] == pid[:-1]) & (frame[1:] <= frame[:-1]))
    if dup.size:
        i = int(dup[0]) + 1
        raise InputError(f"{path}: person {pid[i]} has two points at frame {frame[i]:g}")
    ids, person = np.unique(pid, return_inverse=True)
    return _Trajectories.build(ids, person.astype(np.int64), frame, table[:, 2:4].copy())


def grand_central_motion(*, frames: int = 300, start: int | None = None,
                         target_size: float = 16.0, seed: int = 0,
                         interpolation: str = "pchip") -> Motion:
    """Real Grand Central concourse motion at 25 fps for the frames ``[start, start+frames)``.

    Args:
        frames: window length F, frames of the 25 fps video.
        start: first source frame (output frame 0); None picks the window with the
            most person-frames present (the first such, so deterministic).
        target_size: mean person size, pixels; each person gets a fixed factor in
            ``[0.88, 1.12]`` drawn from ``seed`` and their id.
        seed: seed of the size variation.
        interpolation: ``"pchip"`` (monotone cubic, default) or ``"linear"``.

    Returns:
        :class:`Motion` with ``pos`` ``(F, N, 2)`` pixels of the 1920x1080 view, NaN
        outside each person's annotated span, for the N people present at least once;
        ``ids`` the source ids (ascending); ``group`` all -1; ``fps`` 25.

    Raises:
        InputError: the data is missing or unreadable, or an argument is out of range.
    """
    path = data_path("grand_central", "tracks.csv.gz", what="the Grand Central trajectories")
    traj = _grand_central_trajectories(path)
    start, pos, cols = _window(traj, frames, start, target_size, interpolation,
                               "grand_central_motion")
    ids = traj.ids[cols]
    return Motion(pos=pos, ids=ids, size=_sizes(ids, target_size, seed),
                  group=np.full(ids.size, -1, np.int64), fps=GRAND_CENTRAL_FPS)


def grand_central_background() -> np.ndarray:
    """``(1080, 1920, 3)`` uint8 BGR real frame of the concourse (people visible in it)."""
    path = data_path("grand_central", "reference.jpg", what="the Grand Central reference frame")
    return _image(path, GRAND_CENTRAL_SHAPE, "the Grand Central reference frame")


# --------------------------------------------------------------------------- UCY


def _check_ucy(name: str) -> None:
    if name not in UCY_SCENES:
        raise InputError(f"UCY scene {name!r} is unknown; choose one of {', '.join(UCY_SCENES)}")


@functools.lru_cache(maxsize=8)
def _ucy_trajectories(path: Path) -> _Trajectories:
    """Parse an ``annotation.vsp`` spline file once per path (image coordinates, y down)."""
    try:
        lines = path.read_text(encoding="utf-8", errors="strict").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the spline file: {exc}") from None

    def number(lineno: int, what: str) -> int:
        if lineno >= len(lines):
            raise InputError(f"{path}: ends at line {len(lines)}, expected {what}")
        token = lines[lineno].split(" - ", 1)[0].split()
        try:
            value = int(token[0])
        except (IndexError, ValueError):
            raise InputError(
                f"{path}: line {lineno + 1}: {lines[lineno]!r} is not {what}"
            ) from None
        if value < 1:
            raise InputError(f"{path}: line {lineno + 1}: {what} {value} must be >= 1")
        return value

    count = number(0, "the number of splines")
    rows: list[list[float]] = []
    person: list[int] = []
    line = 1
    for k in range(count):
        n = number(line, f"the number of control points of spline {k + 1}")
        block = lines[line + 1:line + 1 + n]
        if len(block) < n:
            raise InputError(f"{path}: spline {k + 1} (line {line + 1}) is cut short")
        for off, text in enumerate(block):
            values = text.split(" - ", 1)[0].split()[:4]
            try:
                rows.append([float(v) for v in values[:3]])
            except ValueError:
                values = []
            if len(values) < 3:
                raise InputError(
                    f"{path}: line {line + 2 + off}: {text!r} is not 'x y frame gaze'"
                )
        person.extend([k] * n)
        line += 1 + n
    pts = np.asarray(rows, dtype=np.float64)
    pid = np.asarray(person, dtype=np.int64)
    bad = np.flatnonzero((pid[1:] == pid[:-1]) & (np.diff(pts[:, 2]) <= 0))
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(
            f"{path}: spline {pid[i] + 1}: frame {pts[i, 2]:g} does not follow "
            f"{pts[i - 1, 2]:g}; frames must increase along a spline"
        )
    h, w = UCY_SHAPE
    xy = np.column_stack([pts[:, 0] + w / 2, h / 2 - pts[:, 1]])
    return _Trajectories.build(np.arange(1, count + 1, dtype=np.int64), pid, pts[:, 2], xy)


@functools.lru_cache(maxsize=8)
def _ucy_groups(path: Path, people: int) -> np.ndarray:
    """``(people,)`` int64 group label per person in file order, -1 alone.

    ``groups.txt`` lists one group a line by 1-based person index (file order).
    Groups sharing a person are merged; indices beyond the file are dropped; a
    label is the line number (0-based) of the group's first line.
    """
    try:
        text = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the groups file: {exc}") from None
    members: list[int] = []
    line_of: list[int] = []
    for lineno, raw in enumerate(text):
        try:
            idx = [int(v) - _UCY_GROUP_BASE for v in raw.split()]
        except ValueError:
            raise InputError(
                f"{path}: line {lineno + 1}: {raw!r} is not a list of person indices"
            ) from None
        idx = [i for i in idx if 0 <= i < people]
        members.extend(idx)
        line_of.extend([lineno] * len(idx))
    labels = np.full(people, -1, np.int64)
    if not members:
        return labels
    mem = np.asarray(members, np.int64)
    line_arr = np.asarray(line_of, np.int64)
    # people are nodes, each group line a node too; edges person -- line
    n = people + len(text)
    graph = coo_matrix((np.ones(mem.size), (mem, people + line_arr)), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    comp_people = comp[:people]
    size = np.bincount(comp_people, minlength=n)
    first_line = np.full(n, np.iinfo(np.int64).max)
    np.minimum.at(first_line, comp[mem], line_arr)
    grouped = size[comp_people] >= 2
    labels[grouped] = first_line[comp_people[grouped]]
    labels.setflags(write=False)
    return labels


def ucy_motion(name: str, *, frames: int = 300, start: int | None = None,
               target_size: float = 20.0, seed: int = 0, interpolation: str = "pchip") -> Motion:
    """Real UCY (Crowds-by-Example) motion at 25 fps for the frames ``[start, start+frames)``.

    Args:
        name: one of :data:`UCY_SCENES` (``students03`` and ``zara01`` have the most
            use: a dense plaza and a street with a clean background).
        frames: window length F, frames of the 25 fps video.
        start: first source frame (output frame 0); None picks the window with the
            most person-frames present.
        target_size: mean person size, pixels; a fixed factor in ``[0.88, 1.12]`` per
            person from ``seed`` and their id.
        seed: seed of the size variation.
        interpolation: ``"pchip"`` (monotone cubic through the control points,
            default) or ``"linear"``.

    Returns:
        :class:`Motion` with ``pos`` ``(F, N, 2)`` image pixels of the 720x576 video
        (x = x_file + 360, y = 288 - y_file), NaN outside each spline's frames; ``ids``
        1-based spline order in the file; ``group`` from ``groups.txt`` (-1 alone, or
        for every person when the scene has no groups file); ``fps`` 25.

    Raises:
        InputError: unknown scene, missing or malformed data, or an argument out of range.
    """
    _check_ucy(name)
    path = data_path("ucy", name, "annotation.vsp", what=f"the UCY {name} splines")
    traj = _ucy_trajectories(path)
    start, pos, cols = _window(traj, frames, start, target_size, interpolation,
                               f"ucy_motion({name!r})")
    group = np.full(cols.size, -1, np.int64)
    try:
        gpath = data_path("ucy", name, "groups.txt", what=f"the UCY {name} groups")
    except InputError:
        gpath = None  # students01 has no groups file: everyone walks alone
    if gpath is not None:
        group = _ucy_groups(gpath, traj.ids.size)[cols].copy()
    ids = traj.ids[cols]
    return Motion(pos=pos, ids=ids, size=_sizes(ids, target_size, seed), group=group,
                  fps=UCY_FPS)


def ucy_background(name: str) -> np.ndarray:
    """``(576, 720, 3)`` uint8 BGR frame of UCY scene ``name``.

    ``zara01`` has an empty background (``bg.png``); the others give their
    ``reference.png``, a real frame with people in it. ``students01`` has none
    (its ``reference.png`` is an empty file) and raises InputError pointing to the
    renderer's procedural background; ``students03`` films the same campus, but
    its layout differs (students01 paths cross a planter of students03's frame),
    so it is no stand-in.
    """
    _check_ucy(name)
    file = "bg.png" if name == "zara01" else "reference.png"
    path = data_path("ucy", name, file, what=f"the UCY {name} background")
    if path.stat().st_size == 0:
        raise InputError(
            f"{path}: empty file (0 bytes), so {name} has no background frame; render it "
            f"on the procedural background (background=None) or use another UCY scene"
        )
    return _image(path, UCY_SHAPE, f"the UCY {name} background")
