"""Counts over the tracks, frame by frame: people per zone, entries, dwell time, density
and its alarm, crossings per line and direction (``[counting]`` in the configuration,
:class:`~crowdtrack.tracking.config.CountingConfig`).

Everything is computed in image pixels; a homography (image px -> ground metres) gives
the zones' areas in m2, hence densities, and maps zones and lines given in metres into
the image. Active and lost targets count, tentative ones do not (they are not confirmed
people yet).

- **Inside**: a target whose point lies in the zone's polygon (even-odd rule; a point on
  an edge may fall either way).
- **Entered**: targets inside now that were not inside the frame before (cumulative;
  the first frame's people count as entered).
- **Dwell**: for the targets inside, the time since they came in and stayed, s (0 on the
  frame they come in; frames / fps, or the frames' timestamps); mean and max.
- **Crossings**: a target's step from one frame to the next crossing the segment a-b;
  ``forward`` from the left of a->b to its right as seen on the image, ``backward`` the
  other way; cumulative. A point exactly on the line is on its right side.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crowdtrack.errors import InputError

__all__ = ["CrowdCounter", "FrameCounts", "count_tracks", "load_homography", "polygon_area",
           "write_counts"]

#: the states that count
COUNTED = ("active", "lost")


def load_homography(path: str | Path) -> np.ndarray:
    """The ``(3, 3)`` image-px-to-metres homography in ``path``: JSON ``{"homog": ...}``
    (grand-central's ``H.json``), a bare 3x3 JSON list, or 3 lines of 3 numbers (UCY's
    ``H.txt``). InputError naming the problem otherwise."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"counting.homography {path}: cannot read it ({exc.strerror})") from None
    try:
        obj = json.loads(text)
        if isinstance(obj, dict):
            obj = obj.get("homog", obj.get("H"))
        h = np.asarray(obj, np.float64)
    except (ValueError, TypeError):
        try:
            h = np.asarray([[float(v) for v in ln.replace(",", " ").split()]
                            for ln in text.splitlines() if ln.strip()], np.float64)
        except ValueError:
            h = np.zeros(0)
    if h.shape != (3, 3) or not np.isfinite(h).all():
        raise InputError(f"counting.homography {path}: expected a 3x3 matrix (JSON "
                         '{"homog": [[...], [...], [...]]}, a 3x3 list or 3 lines of 3 '
                         f"numbers), got shape {h.shape}")
    if abs(np.linalg.det(h)) < 1e-15:
        raise InputError(f"counting.homography {path}: the matrix is singular")
    return h


def _apply(h: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = np.column_stack([xy, np.ones(len(xy))]) @ h.T
    return p[:, :2] / p[:, 2:3]


def polygon_area(xy: np.ndarray) -> float:
    """The area of the polygon with corners ``xy`` ``(K, 2)`` (shoelace), in their units²."""
    x, y = xy[:, 0], xy[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2)


def _inside(poly: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: points ``xy`` inside ``poly`` ``(K, 2)`` (even-odd ray casting; the
    loop is over the polygon's edges, every point at once)."""
    out = np.zeros(len(xy), bool)
    x, y = xy[:, 0], xy[:, 1]
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        spans = (y0 > y) != (y1 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            at = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        out ^= spans & (x < at)
    return out


def _side(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Cross product (b - a) x (p - a): > 0 right of a->b on the image (y down)."""
    return (b[0] - a[0]) * (p[:, 1] - a[1]) - (b[1] - a[1]) * (p[:, 0] - a[0])


@dataclass(frozen=True)
class FrameCounts:
    """The counts after one frame. Zones ``(Z,)`` in the configuration's order, lines
    ``(L,)`` likewise.

    Attributes:
        frame: the frame.
        zones, lines: their names.
        inside: ``(Z,)`` int64 people in each zone now.
        entered: ``(Z,)`` int64 people who came in, since the start.
        density: ``(Z,)`` float64 people/m2 (NaN without a homography).
        dwell_mean, dwell_max: ``(Z,)`` float64 s since the people inside came in (0
            when empty).
        alarm: ``(Z,)`` bool density above the zone's alarm.
        forward, backward: ``(L,)`` int64 crossings since the start.
    """

    frame: int
    zones: tuple[str, ...]
    lines: tuple[str, ...]
    inside: np.ndarray
    entered: np.ndarray
    density: np.ndarray
    dwell_mean: np.ndarray
    dwell_max: np.ndarray
    alarm: np.ndarray
    forward: np.ndarray
    backward: np.ndarray


class CrowdCounter:
    """Counts frame after frame (call :meth:`update` once per frame, in order).

    Args:
        config: the ``[counting]`` section.
        fps: frames a second, for dwell times.
    """

    def __init__(self, config, fps: float) -> None:
        if not fps > 0:
            raise ValueError(f"fps {fps!r} must be > 0")
        self.config, self.fps = config, float(fps)
        self.h = load_homography(config.homography) if config.homography else None
        to_image = (np.linalg.inv(self.h) if config.units == "m" else None)

        def image(points) -> np.ndarray:
            xy = np.asarray(points, np.float64).reshape(-1, 2)
            return _apply(to_image, xy) if to_image is not None else xy

        self.zone_names = tuple(z.name for z in config.zones)
        self.line_names = tuple(ln.name for ln in config.lines)
        self.polygons = [image(z.polygon) for z in config.zones]
        self.segments = [(image([ln.a])[0], image([ln.b])[0]) for ln in config.lines]
        self.area_m2 = np.array([polygon_area(_apply(self.h, p)) if self.h is not None
                                 else np.nan for p in self.polygons], np.float64)
        self.alarms = np.array([z.alarm or config.alarm or np.inf for z in config.zones],
                               np.float64)
        z, n = len(self.polygons), len(self.segments)
        self.entered = np.zeros(z, np.int64)
        self.forward, self.backward = np.zeros(n, np.int64), np.zeros(n, np.int64)
        # per zone: the ids inside (sorted) and the frame each came in
        self._in = [(np.zeros(0, np.int64), np.zeros(0)) for _ in range(z)]  # ids, since (s)
        self._prev = (np.zeros(0, np.int64), np.zeros((0, 2)))  # ids (sorted), positions

    def state(self) -> dict[str, np.ndarray]:
        """What :meth:`restore` needs to go on counting (a merger's checkpoint): the
        cumulative counts, who is in each zone since when, the last positions."""
        inside = [ids for ids, _ in self._in]
        return {"entered": self.entered.copy(), "forward": self.forward.copy(),
                "backward": self.backward.copy(),
                "in_ids": np.concatenate([np.zeros(0, np.int64), *inside]),
                "in_since": np.concatenate([np.zeros(0), *(t for _, t in self._in)]),
                "in_sizes": np.array([len(i) for i in inside], np.int64),
                "prev_ids": self._prev[0], "prev_xy": self._prev[1]}

    def restore(self, state) -> None:
        """Go on from :meth:`state` (of a counter of the same zones and lines);
        ValueError when it does not fit them."""
        sizes = np.asarray(state["in_sizes"], np.int64)
        if (len(sizes) != len(self.polygons) or len(state["forward"]) != len(self.segments)
                or len(state["entered"]) != len(self.polygons)):
            raise ValueError("the saved counts are of other zones or lines")
        self.entered = np.asarray(state["entered"], np.int64).copy()
        self.forward = np.asarray(state["forward"], np.int64).copy()
        self.backward = np.asarray(state["backward"], np.int64).copy()
        cut = np.cumsum(sizes)[:-1]
        self._in = list(zip(np.split(np.asarray(state["in_ids"], np.int64), cut),
                            np.split(np.asarray(state["in_since"], np.float64), cut),
                            strict=True))
        self._prev = (np.asarray(state["prev_ids"], np.int64),
                      np.asarray(state["prev_xy"], np.float64).reshape(-1, 2))

    def update(self, frame: int, ids: np.ndarray, xy: np.ndarray,
               state: np.ndarray | None = None, ts: float | None = None) -> FrameCounts:
        """The counts after ``frame``, whose live targets are ``ids`` ``(N,)`` at ``xy``
        ``(N, 2)`` px in ``state`` ``(N,)`` (None: all count); ``ts``: its time, s
        (default ``frame / fps``), for dwell times."""
        ts = frame / self.fps if ts is None else float(ts)
        ids = np.asarray(ids, np.int64).reshape(-1)
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        if state is not None:
            keep = np.isin(np.asarray(state).astype(str), COUNTED)
            ids, xy = ids[keep], xy[keep]
        order = np.argsort(ids, kind="stable")
        ids, xy = ids[order], xy[order]
        z = len(self.polygons)
        inside = np.zeros(z, np.int64)
        dwell_mean, dwell_max = np.zeros(z), np.zeros(z)
        for k, poly in enumerate(self.polygons):
            now = ids[_inside(poly, xy)]
            was, since = self._in[k]
            if len(was):
                at = np.minimum(np.searchsorted(was, now), len(was) - 1)
                kept = was[at] == now
                start = np.where(kept, since[at], ts)
            else:
                kept, start = np.zeros(len(now), bool), np.full(len(now), ts)
            self.entered[k] += int((~kept).sum())
            self._in[k] = (now, start)
            inside[k] = len(now)
            if len(now):
                dwell = ts - start
                dwell_mean[k], dwell_max[k] = float(dwell.mean()), float(dwell.max())
        density = inside / self.area_m2
        pids, pxy = self._prev
        if self.segments and len(pids) and len(ids):
            at = np.minimum(np.searchsorted(pids, ids), len(pids) - 1)
            both = pids[at] == ids
            p0, p1 = pxy[at[both]], xy[both]
            for k, (a, b) in enumerate(self.segments):
                s0, s1 = _side(a, b, p0), _side(a, b, p1)
                # the step's ends on either side of the line, and the line's ends on
                # either side of the step: the segments cross
                d = p1 - p0
                ta = d[:, 0] * (a[1] - p0[:, 1]) - d[:, 1] * (a[0] - p0[:, 0])
                tb = d[:, 0] * (b[1] - p0[:, 1]) - d[:, 1] * (b[0] - p0[:, 0])
                within = (ta * tb) <= 0
                self.forward[k] += int(((s0 < 0) & (s1 >= 0) & within).sum())
                self.backward[k] += int(((s0 >= 0) & (s1 < 0) & within).sum())
        self._prev = (ids, xy)
        with np.errstate(invalid="ignore"):
            alarm = density > self.alarms
        return FrameCounts(frame=int(frame), zones=self.zone_names, lines=self.line_names,
                           inside=inside, entered=self.entered.copy(), density=density,
                           dwell_mean=dwell_mean, dwell_max=dwell_max,
                           alarm=np.asarray(alarm, bool),
                           forward=self.forward.copy(), backward=self.backward.copy())


def count_tracks(tracks, config, fps: float) -> list[FrameCounts]:
    """The counts of every frame of a tracks table (:class:`~crowdtrack.io.tables.Tracks`,
    frames 0 to its last), as the merger counts them live; times are ``frame / fps``."""
    counter = CrowdCounter(config, fps)
    order = np.lexsort((tracks.ids, tracks.frame))
    frame = tracks.frame[order]
    last = int(frame.max()) if len(frame) else -1
    bounds = np.searchsorted(frame, np.arange(last + 2))
    out = []
    for f in range(last + 1):  # one vectorised update a frame
        rows = order[bounds[f]:bounds[f + 1]]
        state = tracks.state[rows] if tracks.state is not None else None
        out.append(counter.update(f, tracks.ids[rows], tracks.xy[rows], state))
    return out


_HEADER = ("frame,kind,name,inside,entered,density_per_m2,dwell_mean_s,dwell_max_s,alarm,"
           "forward,backward")


def write_counts(path: str | Path, counts) -> None:
    """Write :class:`FrameCounts` (an iterable, frame order) as CSV: a row per zone
    (``kind`` zone: inside, entered, density, dwell, alarm) and per line (``kind`` line:
    forward, backward) each frame; empty fields where a value does not apply."""
    from crowdtrack.io.tables import atomic_text

    with atomic_text(path) as fh:
        fh.write(_HEADER + "\n")
        for c in counts:
            for k, name in enumerate(c.zones):
                dens = "" if np.isnan(c.density[k]) else f"{c.density[k]:.4f}"
                fh.write(f"{c.frame},zone,{name},{c.inside[k]},{c.entered[k]},{dens},"
                         f"{c.dwell_mean[k]:.3f},{c.dwell_max[k]:.3f},{int(c.alarm[k])},,\n")
            for k, name in enumerate(c.lines):
                fh.write(f"{c.frame},line,{name},,,,,,,{c.forward[k]},{c.backward[k]}\n")
