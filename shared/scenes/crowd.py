"""Deterministic crowd simulator: social forces with following, groups and hard contacts.

:func:`simulate` runs one of the :data:`PRESETS` and returns a
:class:`~crowdtrack.scenes.motion.Motion` (image pixels, y down, NaN where a person
is not in the scene). Internally everything is in metres and seconds, with
``px_per_m = target_size / 0.5`` (``target_size`` = one shoulder width). The model
and its parameters are described in ``docs/SIMULATOR.md``.

Per person ``i`` (radius ``r_i`` = half its shoulder width) the acceleration is

* driving: ``(v_des_i e_i + eta_i - v_i) / TAU`` towards the next gate of its route
  (``e_i``, turned around obstacles), where the desired speed ``v_des_i =
  min(v0_i, max(0, gap_i - HEADWAY_GAP) / HEADWAY_T)`` follows the nearest person
  ahead (within a cone; standing, or walking our way) at body gap ``gap_i``, and
  ``eta_i`` is Ornstein-Uhlenbeck noise;
* social repulsion from every neighbour ``j`` within ``R_SOCIAL``:
  ``A_SOCIAL exp(-gap_ij / B_SOCIAL) w(phi) n_ji`` (shifted to vanish at
  ``R_SOCIAL``) with the anisotropy ``w = LAMBDA + (1 - LAMBDA)(1 + cos phi) / 2``;
* evasion: a sideways push ``A_EVADE exp(-gap_ij / B_EVADE) cos phi`` away from
  people coming towards ``i`` (to the right when they are straight ahead);
* walls and obstacles: ``A_WALL exp((r_i - d_iw) / B_WALL) n_wi`` from the nearest
  point of each wall polyline and obstacle;
* groups: pull to the centroid of the present members beyond a group radius, and a
  pull onto the line through the centroid across the walking direction (side by side).

Speeds are capped at ``SPEED_CAP x v0_i``. Steps are semi-implicit Euler of at most
``DT_MAX`` seconds (sub-steps of a frame); after every step a projection pushes apart
every pair closer than ``MIN_DISTANCE x (r_i + r_j)`` and pushes people off walls.
Neighbours come from one :class:`scipy.spatial.cKDTree` pair query per frame with a
skin larger than any relative motion within the frame. Everything is vectorised over
people and pairs; all randomness comes from one ``numpy.random.Generator(seed)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from crowdtrack.errors import InputError
from crowdtrack.scenes.motion import Motion
from crowdtrack.scenes.presets import PRESETS, SHOULDER_M, Layout, Preset

__all__ = ["MIN_DISTANCE", "PRESETS", "SPEED_CAP", "layout", "simulate"]

TAU = 0.5
"""Relaxation time of the driving force, s."""
A_SOCIAL = 1.2
"""Strength of the repulsion between two people at contact, m/s²."""
B_SOCIAL = 0.2
"""Range of the repulsion between people, m."""
LAMBDA = 0.35
"""Weight of the repulsion from people behind relative to people ahead (0..1)."""
R_SOCIAL = 1.4
"""Distance between centres beyond which people ignore each other, m."""
A_WALL = 4.0
"""Strength of the wall and obstacle repulsion at contact, m/s²."""
B_WALL = 0.15
"""Range of the wall and obstacle repulsion, m."""
R_WALL = 1.2
"""Distance beyond which walls are ignored, m."""
A_EVADE = 1.5
"""Sideways acceleration away from an oncoming person at contact, m/s²."""
B_EVADE = 0.6
"""Range of that evasion, m (body gap)."""
HEADWAY_T = 0.3
"""Time gap kept to the person ahead: desired speed = gap / HEADWAY_T, s."""
HEADWAY_GAP = 0.03
"""Body gap to the person ahead at which a person stops, m."""
HEADWAY_COS = 0.7
"""Cosine of the half angle of the cone in which people ahead are followed."""
FOLLOW_STILL = 0.3
"""People ahead slower than this (m/s) are followed whatever their direction."""
FOLLOW_COS = 0.5
"""Otherwise they are followed only if walking within acos(FOLLOW_COS) of our direction."""
K_COHESION = 2.0
"""Pull of a group member towards its group's centroid per metre beyond the group radius, 1/s²."""
K_ABREAST = 0.8
"""Pull of a group member onto the line across the walking direction through the centroid, 1/s²."""
NOISE_SD = 0.08
"""Standard deviation of the noise added to the desired velocity, m/s."""
NOISE_T = 1.5
"""Correlation time of that noise, s."""
SPEED_CAP = 1.25
"""Speed cap as a multiple of the person's preferred speed."""
DT_MAX = 0.02
"""Longest integration step, s (a frame is split into sub-steps of at most this)."""
MIN_DISTANCE = 0.7
"""No two people are closer than ``MIN_DISTANCE x`` the mean of their shoulder widths."""
_PROJECT_TO = 0.74
"""Overlapping pairs are pushed apart to this fraction of the sum of radii."""
WARMUP_DT = 0.1
"""Frame interval used while warming up before frame 0, s."""
GROUP_SPEED_SD = 0.03
"""Spread of the preferred speeds within a group, m/s."""
GROUP_SPACING = 0.65
"""Spacing of group members when they appear, m."""
SPAWN_CLEARANCE = 1.0
"""New people appear only where no one is closer than this x the sum of radii."""
WAITING_SHARE = 0.2
"""At most this share of ``people`` is kept waiting outside the image to walk in."""
SPAWN_CONTROL_T = 5.0
"""Time constant of the control of arrivals that keeps ``people`` in the image, s."""
SPAWN_PATIENCE = 120
"""Tries to find room for an arrival before another one is drawn."""
SIZE_SD = 0.07
"""Relative standard deviation of people's size (clipped to +-15 %)."""

_LIMITS = {
    "people": (1, 20000),
    "frames": (1, 100000),
    "width": (64, 8192),
    "height": (64, 8192),
    "target_size": (4.0, 64.0),
    "fps": (1.0, 120.0),
    "seed": (0, 2**63 - 1),
}


def _check_int(name: str, value, default: int) -> int:
    if value is None:
        return default
    lo, hi = _LIMITS[name]
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InputError(f"simulate: {name}={value!r} is not an integer; give one in [{lo}, {hi}]")
    if not lo <= int(value) <= hi:
        raise InputError(f"simulate: {name}={value} is out of range; give one in [{lo}, {hi}]")
    return int(value)


def _check_float(name: str, value, default: float) -> float:
    if value is None:
        return default
    lo, hi = _LIMITS[name]
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"simulate: {name}={value!r} is not a number; give one in [{lo}, {hi}]")
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise InputError(f"simulate: {name}={value} is out of range; give one in [{lo}, {hi}]")
    return v


def _preset(name) -> Preset:
    if not isinstance(name, str) or name not in PRESETS:
        raise InputError(
            f"simulate: unknown preset {name!r}; choose one of {', '.join(sorted(PRESETS))}"
        )
    return PRESETS[name]


def layout(
    preset: str,
    *,
    width: int | None = None,
    height: int | None = None,
    target_size: float | None = None,
) -> Layout:
    """The geometry (metres; walls, routes, regions) :func:`simulate` uses for ``preset``
    at this image size and target size (None = the preset's default)."""
    p = _preset(preset)
    w = _check_int("width", width, p.width)
    h = _check_int("height", height, p.height)
    ts = _check_float("target_size", target_size, p.target_size)
    ppm = ts / SHOULDER_M
    if w / ppm < p.min_width_m or h / ppm < p.min_height_m:
        raise InputError(
            f"simulate: a {w}x{h} image at target_size={ts:g} is {w / ppm:.1f} x {h / ppm:.1f} m, "
            f"too small for preset {preset!r} (at least {p.min_width_m:g} x {p.min_height_m:g} m);"
            f" give width >= {math.ceil(p.min_width_m * ppm)} and height >= "
            f"{math.ceil(p.min_height_m * ppm)} or a smaller target_size"
        )
    return p.layout(w / ppm, h / ppm, ppm)


def simulate(
    preset: str,
    *,
    people: int | None = None,
    frames: int | None = None,
    width: int | None = None,
    height: int | None = None,
    target_size: float | None = None,
    fps: float | None = None,
    seed: int = 0,
) -> Motion:
    """Simulate a crowd scene.

    Args:
        preset: one of :data:`PRESETS` (``marathon``, ``crossing``, ``concourse``, ``stadium``).
        people: target number of people in the image at once (None = preset default).
        frames: number of frames F.
        width, height: image size, pixels.
        target_size: mean shoulder width, pixels (= 0.5 m; sizes vary +-15 %).
        fps: frames per second.
        seed: random seed; the same arguments give identical output.

    Returns:
        A :class:`Motion`: ``pos (F, N, 2)`` pixels (NaN before a person appears and
        after it leaves; positions may lie outside the image), ids ``1..N`` in order of
        first appearance, sizes in pixels, group labels (-1 alone), ``fps``.

    Raises:
        InputError: unknown preset, an argument of the wrong type or out of range, more
            people than fit, or an image too small (in metres) for the preset's geometry.
    """
    p = _preset(preset)
    n_people = _check_int("people", people, p.people)
    n_frames = _check_int("frames", frames, p.frames)
    rate = _check_float("fps", fps, float(p.fps))
    seed = _check_int("seed", seed, 0)
    lay = layout(preset, width=width, height=height, target_size=target_size)
    area = lay.regions["walkable"].area_in_image(lay.width_m, lay.height_m)
    cap = int(p.max_density * area)
    if n_people > cap:
        raise InputError(
            f"simulate: people={n_people} does not fit preset {preset!r} at this size "
            f"({area:.0f} m² walkable in the image, at most {p.max_density:g}/m²); "
            f"give people in [1, {cap}] or a larger image / smaller target_size"
        )
    sim = _Crowd(p, lay, np.random.default_rng(seed), n_people)
    return sim.run(n_frames, rate)


@dataclass
class _People:
    """Per-person state of the people currently simulated (metres, seconds)."""

    x: np.ndarray  # (n, 2) position
    v: np.ndarray  # (n, 2) velocity
    v0: np.ndarray  # (n,) preferred speed
    r: np.ndarray  # (n,) radius (half shoulder width)
    route: np.ndarray  # (n,) route index
    stage: np.ndarray  # (n,) next gate of the route
    group: np.ndarray  # (n,) group label, -1 alone
    pid: np.ndarray  # (n,) person index (order of creation)
    eta: np.ndarray  # (n, 2) noise on the desired velocity
    entered: np.ndarray  # (n,) bool, has been inside the image
    wseg: np.ndarray  # (n, P) nearest segment of each wall polyline (recently)

    @classmethod
    def empty(cls, n_walls: int) -> _People:
        z2 = np.zeros((0, 2))
        zi = np.zeros(0, dtype=np.int64)
        return cls(
            z2,
            z2.copy(),
            np.zeros(0),
            np.zeros(0),
            zi,
            zi.copy(),
            zi.copy(),
            zi.copy(),
            z2.copy(),
            np.zeros(0, dtype=bool),
            np.zeros((0, n_walls), dtype=np.int64),
        )

    def take(self, keep: np.ndarray) -> _People:
        return _People(**{k: getattr(self, k)[keep] for k in self.__dataclass_fields__})

    def extend(self, other: _People) -> _People:
        return _People(
            **{
                k: np.concatenate([getattr(self, k), getattr(other, k)])
                for k in self.__dataclass_fields__
            }
        )

    def __len__(self) -> int:
        return int(self.x.shape[0])


class _Crowd:
    """One simulation run: geometry, people and the recording of their positions."""

    def __init__(self, preset: Preset, lay: Layout, rng: np.random.Generator, target: int):
        self.p = preset
        self.lay = lay
        self.rng = rng
        self.target = target
        # at most this many people wait outside the image to come in
        self.buffer = max(8, int(math.ceil(WAITING_SHARE * target)))
        walk = lay.regions["walkable"].area_in_image(lay.width_m, lay.height_m)
        box = sum(4 * e.half_length * e.half_width for e in lay.entries)
        self.extra = min(float(self.buffer), 0.5 * target / max(walk, 1.0) * box)
        self.ppm = lay.px_per_m
        self.radius_m = SHOULDER_M / 2
        # routes padded to (R, G, 3, 2)
        g = max(len(r) for r in lay.routes)
        self.gates = np.zeros((len(lay.routes), g, 3, 2))
        self.n_gates = np.array([len(r) for r in lay.routes], dtype=np.int64)
        for i, r in enumerate(lay.routes):
            self.gates[i, : len(r)] = r
        # wall polylines padded to (P, K) segments
        k = max((len(w) - 1 for w in lay.walls), default=0)
        n_w = len(lay.walls)
        self.wa = np.zeros((n_w, max(k, 1), 2))
        self.wb = np.ones((n_w, max(k, 1), 2))
        self.wvalid = np.zeros((n_w, max(k, 1)), dtype=bool)
        for i, w in enumerate(lay.walls):
            self.wa[i, : len(w) - 1] = w[:-1]
            self.wb[i, : len(w) - 1] = w[1:]
            self.wvalid[i, : len(w) - 1] = True
        ab = self.wb - self.wa
        self.wab = ab
        self.wl2 = np.where(self.wvalid, (ab * ab).sum(axis=2), 1.0)
        self.obst = lay.obstacles
        probs = np.asarray(preset.group_probs, dtype=np.float64)
        self.group_probs = probs / probs.sum()
        mean_g = float((np.arange(2, 6) * self.group_probs).sum())
        s = preset.group_share
        self.unit_group_p = s / (mean_g - s * (mean_g - 1)) if s > 0 else 0.0
        self.people = _People.empty(len(self.lay.walls))
        self.next_pid = 0
        self.next_group = 0
        self.sizes: list[np.ndarray] = []
        self.groups_of: list[np.ndarray] = []
        w, h, m = lay.width_m, lay.height_m, lay.margin_m
        self.domain = (-m - 1.0, -m - 1.0, w + m + 1.0, h + m + 1.0)
        self.near_wall = np.zeros(0, dtype=bool)
        self.n_groups = 0
        self.pending: list[int] | None = None  # next arrival: entry, size, route, tries

    # ---------------------------------------------------------------- creation

    def _new_units(self, k: int) -> np.ndarray:
        """``(k,)`` unit sizes: 1 for people alone, 2-5 for groups."""
        is_group = self.rng.random(k) < self.unit_group_p
        sizes = self.rng.choice(np.arange(2, 6), size=k, p=self.group_probs)
        return np.where(is_group, sizes, 1)

    def _members(
        self, centres: np.ndarray, heading: np.ndarray, sizes: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Member positions of units: up to 3 abreast across ``heading``, a second row behind.

        Returns ``(xy (M, 2), unit (M,))`` with ``M = sizes.sum()``."""
        unit = np.repeat(np.arange(len(sizes)), sizes)
        first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        j = np.arange(len(unit)) - first[unit]
        n = sizes[unit]
        per_row = np.minimum(n, 3)
        row = j // 3
        in_row = np.where(row == 0, per_row, n - 3)
        col = j % 3
        across = (col - (in_row - 1) / 2) * GROUP_SPACING
        behind = -row * GROUP_SPACING
        hd = heading[unit]
        perp = np.column_stack([-hd[:, 1], hd[:, 0]])
        xy = centres[unit] + across[:, None] * perp + behind[:, None] * hd
        return xy, unit

    def _make(self, xy, route, stage, sizes, unit, heading, in_image) -> _People:
        """People at ``xy`` (M, 2) from units (route/stage/heading per unit, index ``unit``)."""
        m = len(xy)
        rel = np.clip(self.rng.normal(1.0, SIZE_SD, m), 0.85, 1.15)
        p = self.p
        # one preferred speed per unit (a group walks together), members differ by ~3 %
        base = self.rng.normal(p.speed_mean, p.speed_sd, len(sizes))
        jitter = np.where(sizes[unit] > 1, self.rng.normal(0.0, GROUP_SPEED_SD, m), 0.0)
        v0 = np.clip(base[unit] + jitter, p.speed_min, p.speed_max)
        labels = np.where(sizes > 1, self.next_group + np.cumsum(sizes > 1) - 1, -1)
        self.next_group += int((sizes > 1).sum())
        pid = self.next_pid + np.arange(m)
        self.next_pid += m
        self.sizes.append(rel * self.ppm * SHOULDER_M)
        self.groups_of.append(labels[unit])
        return _People(
            x=xy.astype(np.float64),
            v=heading[unit] * v0[:, None] * 0.8,
            v0=v0,
            r=rel * self.radius_m,
            route=route[unit].astype(np.int64),
            stage=stage[unit].astype(np.int64),
            group=labels[unit].astype(np.int64),
            pid=pid.astype(np.int64),
            eta=self.rng.normal(0, NOISE_SD, (m, 2)),
            entered=in_image,
            wseg=self._walls_nearest(xy)[2],
        )

    def _wall_distance(self, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        """``(N,)`` smallest distance minus radius from points to any wall or obstacle, m."""
        out = np.full(len(x), np.inf)
        if len(self.lay.walls):
            d, _, _ = self._walls_nearest(x)
            out = d.min(axis=1) - r
        if len(self.obst):
            dob = np.hypot(*(x[:, None, :] - self.obst[None, :, :2]).transpose(2, 0, 1))
            out = np.minimum(out, (dob - self.obst[None, :, 2]).min(axis=1) - r)
        return out

    def _populate(self) -> None:
        """Place the initial crowd (``target`` people in the image) and resolve overlaps."""
        got = _People.empty(len(self.lay.walls))
        tries = 0
        while len(got) < self.target and tries < 20:
            tries += 1
            need = self.target - len(got)
            k = need + 8
            centres, route, stage = self.p.initial(self.lay, self.rng, k)
            sizes = self._new_units(k)
            take = np.searchsorted(np.cumsum(sizes), need) + 1
            centres, route, stage, sizes = centres[:take], route[:take], stage[:take], sizes[:take]
            heading, _ = self._aim(centres, np.full(take, self.radius_m), route, stage)
            xy, unit = self._members(centres, heading, sizes)
            r = np.full(len(xy), self.radius_m * 1.15)
            bad_m = (self._wall_distance(xy, r) < 0.05) | ~self.lay.in_image(xy)
            bad_m |= ~self.lay.regions["walkable"].contains(xy)
            bad = np.zeros(take, dtype=bool)
            np.logical_or.at(bad, unit, bad_m)
            ok_u = ~bad
            keep_m = ok_u[unit]
            remap = np.cumsum(ok_u) - 1
            new = self._make(
                xy[keep_m],
                route[ok_u],
                stage[ok_u],
                sizes[ok_u],
                remap[unit[keep_m]],
                heading[ok_u],
                np.ones(keep_m.sum(), bool),
            )
            got = got.extend(new)
        self.people = got
        for _ in range(60):
            pairs = cKDTree(self.people.x).query_pairs(0.6, output_type="ndarray")
            if not self._project(pairs, iterations=10, to=0.9):
                break

    def _spawn(self, frame_dt: float) -> None:
        """Bring new people in at the entries, where there is room, to keep ``target`` present."""
        ppl = self.people
        in_img = int(self.lay.in_image(ppl.x).sum())
        waiting = int((~ppl.entered).sum())
        # integral control of how many may wait outside, so the count in the image
        # settles at the target whatever the entry's density
        self.extra = float(
            np.clip(
                self.extra + (self.target - in_img) * frame_dt / SPAWN_CONTROL_T, 0.0, self.buffer
            )
        )
        deficit = min(
            self.target + int(round(self.extra)) - in_img - waiting, self.buffer - waiting
        )
        if deficit <= 0:
            return
        entries = self.lay.entries
        ew = np.array([e.weight for e in entries])
        ew = ew / ew.sum()
        tree = cKDTree(ppl.x) if len(ppl) else None
        placed: list[np.ndarray] = []
        n_units = min(deficit, 40)
        clear = 2 * self.radius_m * SPAWN_CLEARANCE
        tries = 0
        new_all = []
        while deficit > 0 and tries < min(3 * n_units, 12):
            tries += 1
            if self.pending is None or self.pending[3] >= SPAWN_PATIENCE:
                # the next arrival: entry, size and route (kept until placed, so groups,
                # which need more room, are not crowded out by people alone)
                ei = int(self.rng.choice(len(entries), p=ew))
                size = int(self._new_units(1)[0])
                rw = np.asarray(entries[ei].route_weights, dtype=np.float64)
                route = int(self.rng.choice(np.asarray(entries[ei].routes), p=rw / rw.sum()))
                self.pending = [ei, size, route, 0]
            ei, size, route, _ = self.pending
            self.pending[3] += 1
            ent = entries[ei]
            centre = ent.sample(self.rng, 1)
            heading = ent.axis[None, :]
            xy, unit = self._members(centre, heading, np.array([size]))
            if tree is not None and (tree.query(xy, k=1)[0] < clear).any():
                continue
            if placed:
                others = np.vstack(placed)
                if (np.hypot(*(xy[:, None] - others[None]).transpose(2, 0, 1)) < clear).any():
                    continue
            if (self._wall_distance(xy, np.full(len(xy), self.radius_m * 1.15)) < 0.05).any():
                continue
            placed.append(xy)
            self.pending = None
            new_all.append(
                self._make(
                    xy,
                    np.array([route]),
                    np.array([0]),
                    np.array([size]),
                    unit,
                    heading,
                    np.zeros(len(xy), dtype=bool),
                )
            )
            deficit -= size
        for new in new_all:
            self.people = self.people.extend(new)

    # ---------------------------------------------------------------- forces

    def _walls_nearest(
        self, x: np.ndarray, base: np.ndarray | None = None, half: int = 1
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest point of each wall polyline to the points ``x`` (N, 2).

        Returns ``(N, P)`` distances, ``(N, P, 2)`` unit vectors from the wall towards
        the point and ``(N, P)`` the index of the nearest segment. With ``base`` (N, P)
        only segments within ``half`` of ``base`` are searched (people move less than a
        segment between searches)."""
        n_w, k_max = self.wvalid.shape
        if not n_w:
            z = np.zeros((len(x), 0))
            return z, np.zeros((len(x), 0, 2)), z.astype(np.int64)
        if base is None or k_max <= 4 * half + 2:
            k = None
            wa, wab, wl2, valid = self.wa[None], self.wab[None], self.wl2[None], self.wvalid[None]
        else:
            k = np.clip(base[..., None] + np.arange(-half, half + 1), 0, k_max - 1)
            p = np.arange(n_w)[None, :, None]
            wa, wab, wl2, valid = self.wa[p, k], self.wab[p, k], self.wl2[p, k], self.wvalid[p, k]
        ax = x[:, None, None, :] - wa
        t = np.clip((ax * wab).sum(axis=3) / wl2, 0.0, 1.0)
        dv = ax - t[..., None] * wab
        d2 = np.where(valid, (dv * dv).sum(axis=3), np.inf)
        best = np.argmin(d2, axis=2)[..., None]
        d = np.sqrt(np.take_along_axis(d2, best, axis=2)[..., 0])
        dv = np.take_along_axis(dv, best[..., None], axis=2)[:, :, 0, :]
        u = dv / np.maximum(d, 1e-9)[..., None]
        if k is None:
            return d, u, best[..., 0]
        return d, u, np.take_along_axis(k, best, axis=2)[..., 0]

    def _aim(self, x, r, route, stage) -> tuple[np.ndarray, np.ndarray]:
        """Walking direction towards the current gate: ``e (N, 2)`` unit, distance ``(N,)`` m."""
        st = np.minimum(stage, self.n_gates[route] - 1)
        g = self.gates[route, st]
        a, b, n = g[:, 0], g[:, 1], g[:, 2]
        ab = b - a
        l2 = (ab * ab).sum(axis=1)
        length = np.sqrt(l2)
        t = ((x - a) * ab).sum(axis=1) / l2
        mt = np.minimum((0.3 + r) / length, 0.5)
        tc = np.clip(t, mt, 1 - mt)
        to = a + tc[:, None] * ab - x
        dist = np.hypot(to[:, 0], to[:, 1])
        e = np.where((dist > 0.25)[:, None], to / np.maximum(dist, 1e-9)[:, None], n)
        done = stage >= self.n_gates[route]
        e[done] = n[done]
        if len(self.obst):
            e = self._around_obstacles(x, r, e, dist)
        if self.p.side_bias_rad:
            c, s = math.cos(self.p.side_bias_rad), math.sin(self.p.side_bias_rad)
            e = np.column_stack([c * e[:, 0] - s * e[:, 1], s * e[:, 0] + c * e[:, 1]])
        return e, dist

    def _around_obstacles(self, x, r, e, dist) -> np.ndarray:
        """Turn ``e`` to the tangent of the first obstacle that blocks the way to the gate."""
        u = self.obst[None, :, :2] - x[:, None, :]  # (N, O, 2) towards the obstacle
        du = np.hypot(u[..., 0], u[..., 1])
        rad = self.obst[None, :, 2] + r[:, None] + 0.35
        along = (u * e[:, None, :]).sum(axis=2)
        cross = e[:, None, 0] * u[..., 1] - e[:, None, 1] * u[..., 0]
        hit = (along > 0) & (np.abs(cross) < rad) & (along < dist[:, None] + rad)
        if not hit.any():
            return e
        key = np.where(hit, along, np.inf)
        o = np.argmin(key, axis=1)
        rows = np.nonzero(hit[np.arange(len(x)), o])[0]
        oo = o[rows]
        uu = u[rows, oo] / du[rows, oo, None]
        alpha = np.arcsin(np.clip(rad[rows, oo] / du[rows, oo], 0.0, 1.0))
        theta = -np.sign(cross[rows, oo] + 1e-12) * alpha
        c, s = np.cos(theta), np.sin(theta)
        e = e.copy()
        e[rows] = np.column_stack([c * uu[:, 0] - s * uu[:, 1], s * uu[:, 0] + c * uu[:, 1]])
        return e

    def _accel(self, pairs: np.ndarray, e: np.ndarray, dt: float) -> np.ndarray:
        """``(N, 2)`` acceleration of everyone, m/s², for the pair list ``pairs`` (P, 2).

        Also keeps in ``self.close`` the pairs near contact, for :meth:`_project`."""
        ppl = self.people
        x, v, r = ppl.x, ppl.v, ppl.r
        n = len(x)
        i, j = pairs[:, 0], pairs[:, 1]
        px, py = x[:, 0], x[:, 1]
        dx = px[j] - px[i]
        dy = py[j] - py[i]
        d2 = dx * dx + dy * dy
        act = d2 < R_SOCIAL * R_SOCIAL
        i, j, dx, dy = i[act], j[act], dx[act], dy[act]
        d = np.maximum(np.sqrt(d2[act]), 1e-6)
        rij = r[i] + r[j]
        gap = d - rij
        near = gap < rij * (_PROJECT_TO - 1) + 0.15
        self.close = (i[near], j[near])
        nx = dx / d  # unit vector from i towards j
        ny = dy / d
        ex, ey = e[:, 0], e[:, 1]
        cos_i = nx * ex[i] + ny * ey[i]  # > 0: j is ahead of i
        cos_j = -(nx * ex[j] + ny * ey[j])
        # exponential repulsion, shifted to reach zero at R_SOCIAL
        mag = A_SOCIAL * (np.exp(-gap / B_SOCIAL) - np.exp((rij - R_SOCIAL) / B_SOCIAL))
        half = 0.5 * (1 - LAMBDA) * mag
        base = (LAMBDA + 0.5 * (1 - LAMBDA)) * mag
        fi = base + half * cos_i
        fj = base + half * cos_j
        ax = np.bincount(j, fj * nx, n) - np.bincount(i, fi * nx, n)
        ay = np.bincount(j, fj * ny, n) - np.bincount(i, fi * ny, n)
        # evasion: step aside (to the side away from the other, else right) from oncoming people
        vx, vy = v[:, 0], v[:, 1]
        for a_, b_, cos_a, sgn in ((i, j, cos_i, 1.0), (j, i, cos_j, -1.0)):
            onc = (cos_a > 0.3) & (vx[b_] * ex[a_] + vy[b_] * ey[a_] < -0.1)
            if not onc.any():
                continue
            a_, b_, c_ = a_[onc], b_[onc], cos_a[onc]
            rx, ry = -ey[a_], ex[a_]  # the walker's right
            lat = sgn * (nx[onc] * rx + ny[onc] * ry)  # > 0: the other is on the right
            side = np.where(lat > 0.1, -1.0, 1.0)
            f = A_EVADE * np.exp(-np.maximum(gap[onc], 0.0) / B_EVADE) * c_ * side
            ax += np.bincount(a_, f * rx, n)
            ay += np.bincount(a_, f * ry, n)
        # following: nearest body gap ahead, among people standing or walking our way
        # (people crossing or coming towards us are left to repulsion and evasion)
        sp = np.hypot(vx, vy)
        gap_ahead = np.full(n, np.inf)
        sel = (cos_i > HEADWAY_COS) & (
            (sp[j] < FOLLOW_STILL) | (vx[j] * ex[i] + vy[j] * ey[i] > FOLLOW_COS * sp[j])
        )
        np.minimum.at(gap_ahead, i[sel], gap[sel])
        sel = (cos_j > HEADWAY_COS) & (
            (sp[i] < FOLLOW_STILL) | (vx[i] * ex[j] + vy[i] * ey[j] > FOLLOW_COS * sp[i])
        )
        np.minimum.at(gap_ahead, j[sel], gap[sel])
        v_des = np.minimum(ppl.v0, np.maximum(0.0, gap_ahead - HEADWAY_GAP) / HEADWAY_T)
        # noise (Ornstein-Uhlenbeck on the desired velocity)
        k = dt / NOISE_T
        ppl.eta += -k * ppl.eta + NOISE_SD * math.sqrt(2 * k) * self.rng.standard_normal((n, 2))
        want = v_des[:, None] * e + ppl.eta * (v_des / np.maximum(ppl.v0, 1e-9))[:, None]
        a = (want - v) / TAU
        a[:, 0] += ax
        a[:, 1] += ay
        a += self._wall_accel(x, r)
        if self.n_groups:
            a += self._group_accel(x, e)
        return a

    def _wall_accel(self, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        a = np.zeros_like(x)
        near = self.near_wall
        if len(self.lay.walls) and near.any():
            rows = np.nonzero(near)[0]
            d, u, _ = self._walls_nearest(x[rows], self.people.wseg[rows])
            mag = np.where(d < R_WALL, A_WALL * np.exp((r[near, None] - d) / B_WALL), 0.0)
            a[near] += (mag[..., None] * u).sum(axis=1)
        if len(self.obst):
            ov = x[:, None, :] - self.obst[None, :, :2]
            do = np.maximum(np.hypot(ov[..., 0], ov[..., 1]), 1e-9)
            gap = do - self.obst[None, :, 2]
            mag = np.where(gap < R_WALL, A_WALL * np.exp((r[:, None] - gap) / B_WALL), 0.0)
            a += (mag[..., None] * ov / do[..., None]).sum(axis=1)
        return a

    def _group_accel(self, x: np.ndarray, e: np.ndarray) -> np.ndarray:
        a = np.zeros_like(x)
        m = self.gmask
        gi = self.gcode
        ng = self.n_groups
        cnt = self.gcount
        cx = np.bincount(gi, x[m, 0], ng) / cnt
        cy = np.bincount(gi, x[m, 1], ng) / cnt
        ux = np.bincount(gi, e[m, 0], ng)
        uy = np.bincount(gi, e[m, 1], ng)
        un = np.maximum(np.hypot(ux, uy), 1e-9)
        rel = x[m] - np.column_stack([cx[gi], cy[gi]])
        dist = np.maximum(np.hypot(rel[:, 0], rel[:, 1]), 1e-9)
        c = cnt[gi]
        radius = 0.35 + 0.15 * (c - 1)
        pull = K_COHESION * np.maximum(0.0, dist - radius) / dist
        u = np.column_stack([ux[gi] / un[gi], uy[gi] / un[gi]])
        along = (rel * u).sum(axis=1)
        acc = -pull[:, None] * rel - K_ABREAST * along[:, None] * u
        acc[c < 2] = 0.0
        a[m] = acc
        return a

    # ---------------------------------------------------------------- constraints

    def _project(
        self,
        pairs: tuple[np.ndarray, np.ndarray] | np.ndarray,
        iterations: int = 12,
        to: float = _PROJECT_TO,
    ) -> bool:
        """Push apart pairs closer than ``to x (r_i + r_j)`` and people off walls (in place).

        ``pairs``: candidate pairs, a ``(P, 2)`` array or a tuple ``(i, j)`` of index
        arrays. Returns True if a pair is still closer than ``MIN_DISTANCE x (r_i + r_j)``."""
        x, r = self.people.x, self.people.r
        if isinstance(pairs, tuple):
            i, j = pairs
        elif len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
        else:
            i = j = np.zeros(0, dtype=np.int64)
        self._project_pairs(i, j, iterations, to)
        if self._project_walls(x, r):
            return self._project_pairs(i, j, iterations, to)
        return self._project_pairs(i, j, 0, to)

    def _project_pairs(self, i: np.ndarray, j: np.ndarray, iterations: int, to: float) -> bool:
        """Jacobi passes over the candidate pairs ``i, j``; True if one is still too close."""
        x, r = self.people.x, self.people.r
        rij = r[i] + r[j]
        for it in range(iterations + 1):
            if not len(i):
                return False
            dx = x[j] - x[i]
            d = np.maximum(np.hypot(dx[:, 0], dx[:, 1]), 1e-9)
            viol = d < rij * to
            if not viol.any():
                return False
            if it == iterations:
                return bool((d < rij * (MIN_DISTANCE + 1e-3)).any())
            push = (0.5 * (rij[viol] * to - d[viol]) / d[viol])[:, None] * dx[viol]
            np.add.at(x, j[viol], push)
            np.subtract.at(x, i[viol], push)
        return False

    def _project_walls(self, x: np.ndarray, r: np.ndarray) -> bool:
        """Push people off walls and obstacles to ``0.8 r`` (in place); True if anyone moved."""
        moved = False
        near = self.near_wall if len(self.near_wall) == len(x) else np.ones(len(x), bool)
        if len(self.lay.walls) and near.any():
            rows = np.nonzero(near)[0]
            d, u, _ = self._walls_nearest(x[rows], self.people.wseg[rows])
            need = np.maximum(0.0, 0.8 * r[rows, None] - d)
            if need.any():
                x[rows] += (need[..., None] * u).sum(axis=1)
                moved = True
        if len(self.obst):
            ov = x[:, None, :] - self.obst[None, :, :2]
            do = np.maximum(np.hypot(ov[..., 0], ov[..., 1]), 1e-9)
            need = np.maximum(0.0, self.obst[None, :, 2] + 0.8 * r[:, None] - do)
            if need.any():
                x += (need[..., None] * ov / do[..., None]).sum(axis=1)
                moved = True
        return moved

    # ---------------------------------------------------------------- stepping

    def _frame_setup(self) -> None:
        """Per-frame bookkeeping: group codes and who is near a wall."""
        ppl = self.people
        self.gmask = ppl.group >= 0
        if self.gmask.any():
            _, self.gcode = np.unique(ppl.group[self.gmask], return_inverse=True)
            self.n_groups = int(self.gcode.max()) + 1
            self.gcount = np.bincount(self.gcode, minlength=self.n_groups).astype(np.float64)
        else:
            self.n_groups = 0
        if len(self.lay.walls) and len(ppl):
            d, _, ppl.wseg = self._walls_nearest(ppl.x, ppl.wseg, half=2)
            self.near_wall = d.min(axis=1) < R_WALL + 0.5
        else:
            self.near_wall = np.zeros(len(ppl), dtype=bool)

    def _despawn(self) -> None:
        ppl = self.people
        x0, y0, x1, y1 = self.domain
        x = ppl.x
        inside = (x[:, 0] > x0) & (x[:, 0] < x1) & (x[:, 1] > y0) & (x[:, 1] < y1)
        done = ppl.stage >= self.n_gates[ppl.route]
        keep = inside & ~done
        if not keep.all():
            self.people = ppl.take(keep)

    def _frame(self, frame_dt: float, spawn: bool = True) -> None:
        """Advance the crowd by one frame of ``frame_dt`` seconds."""
        self._despawn()
        if spawn:
            self._spawn(frame_dt)
        ppl = self.people
        if not len(ppl):
            return
        self._frame_setup()
        vmax = float((ppl.v0 * SPEED_CAP).max())
        skin = 2 * vmax * frame_dt + 0.15
        pairs = cKDTree(ppl.x).query_pairs(R_SOCIAL + skin, output_type="ndarray")
        if pairs.size == 0:
            pairs = np.zeros((0, 2), dtype=np.int64)
        steps = max(1, math.ceil(frame_dt / DT_MAX - 1e-9))
        dt = frame_dt / steps
        cap = ppl.v0 * SPEED_CAP
        for _ in range(steps):
            self._advance_stages()
            e, _ = self._aim(ppl.x, ppl.r, ppl.route, ppl.stage)
            a = self._accel(pairs, e, dt)
            v = ppl.v + a * dt
            sp = np.hypot(v[:, 0], v[:, 1])
            v *= np.minimum(1.0, cap / np.maximum(sp, 1e-9))[:, None]
            x_old = ppl.x.copy()
            ppl.x += v * dt
            self._project(self.close)
            v = (ppl.x - x_old) / dt
            sp = np.hypot(v[:, 0], v[:, 1])
            v *= np.minimum(1.0, cap / np.maximum(sp, 1e-9))[:, None]
            ppl.v = v
        ppl.entered |= self.lay.in_image(ppl.x)

    def _advance_stages(self) -> None:
        """Move people who crossed their current gate on to the next gate."""
        ppl = self.people
        live = ppl.stage < self.n_gates[ppl.route]
        st = np.minimum(ppl.stage, self.n_gates[ppl.route] - 1)
        g = self.gates[ppl.route, st]
        a, b, n = g[:, 0], g[:, 1], g[:, 2]
        ab = b - a
        t = ((ppl.x - a) * ab).sum(axis=1) / (ab * ab).sum(axis=1)
        crossed = (((ppl.x - a) * n).sum(axis=1) > 0) & (t > -0.25) & (t < 1.25) & live
        ppl.stage = ppl.stage + crossed

    def run(self, n_frames: int, fps: float) -> Motion:
        """Populate, warm up for ``warmup_s`` and record ``n_frames`` frames at ``fps``."""
        self._populate()
        for _ in range(int(round(self.p.warmup_s / WARMUP_DT))):
            self._frame(WARMUP_DT)
        rec_pid: list[np.ndarray] = []
        rec_x: list[np.ndarray] = []
        for f in range(n_frames):
            if f:
                self._frame(1.0 / fps)
            rec_pid.append(self.people.pid.copy())
            rec_x.append(self.people.x.copy())
        return self._motion(rec_pid, rec_x, fps)

    def _motion(self, rec_pid, rec_x, fps: float) -> Motion:
        sizes = np.concatenate(self.sizes) if self.sizes else np.zeros(0)
        groups = np.concatenate(self.groups_of) if self.groups_of else np.zeros(0, np.int64)
        all_pid = np.concatenate(rec_pid) if rec_pid else np.zeros(0, np.int64)
        frame_of = np.concatenate([np.full(len(p), f) for f, p in enumerate(rec_pid)])
        # columns in order of first appearance (frame, then creation order)
        order = np.lexsort((all_pid, frame_of))
        _, first = np.unique(all_pid[order], return_index=True)
        cols_pid = all_pid[order][np.sort(first)]
        col_of = np.full(self.next_pid, -1, dtype=np.int64)
        col_of[cols_pid] = np.arange(len(cols_pid))
        pos = np.full((len(rec_pid), len(cols_pid), 2), np.nan)
        for f, (pid, x) in enumerate(zip(rec_pid, rec_x, strict=True)):
            pos[f, col_of[pid]] = x * self.ppm
        g = groups[cols_pid]
        labels = np.full(len(g), -1, dtype=np.int64)
        grouped = g >= 0
        if grouped.any():
            uniq, first_g = np.unique(g[grouped], return_index=True)
            rank = np.argsort(np.argsort(first_g))
            labels[grouped] = rank[np.searchsorted(uniq, g[grouped])]
        return Motion(
            pos=pos,
            ids=np.arange(1, len(cols_pid) + 1, dtype=np.int64),
            size=sizes[cols_pid].astype(np.float64),
            group=labels,
            fps=float(fps),
        )
