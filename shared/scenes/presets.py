"""Scene presets of the crowd simulator: defaults, geometry and the ranges they promise.

A preset is a frozen dataclass of its defaults (people, frames, image size, target
size, fps), its walking behaviour (preferred speeds, share of people in groups) and
the parameters of its geometry. :meth:`Preset.layout` turns it into a :class:`Layout`:
walls, obstacles, routes and entry regions in **metres**, with the origin at the top
left corner of the image, x right and y down (pixels = metres x ``px_per_m``).

Scale: ``target_size`` pixels are one shoulder width, :data:`SHOULDER_M` = 0.5 m, so
``px_per_m = target_size / 0.5``. The geometry is given as fractions of the image and
lengths in metres; a larger image in metres (smaller ``target_size``) gives a longer
course or a larger hall, not wider roads.

Routes are sequences of *gates*: line segments a person walks towards (to the nearest
point of the segment, kept clear of its ends) and passes by crossing the segment in
the direction of its forward normal. Passing the last gate of a route ends the walk.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "MARGIN_M",
    "PRESETS",
    "SHOULDER_M",
    "ConcoursePreset",
    "CrossingPreset",
    "Entry",
    "Layout",
    "MarathonPreset",
    "Preset",
    "Region",
    "StadiumPreset",
]

SHOULDER_M = 0.5
"""Shoulder width of a person of ``target_size`` pixels, metres."""

MARGIN_M = 4.0
"""Width of the band around the image where people walk in and out of view, metres."""


def _in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test: ``pts`` (N, 2), ``poly`` (V, 2) -> (N,) bool."""
    x = pts[:, 0:1]
    y = pts[:, 1:2]
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    crosses = (y1 > y) != (y2 > y)
    dy = np.where(y2 == y1, 1.0, y2 - y1)
    xint = x1 + (y - y1) * (x2 - x1) / dy
    return ((crosses & (x < xint)).sum(axis=1) % 2) == 1


@dataclass(frozen=True, eq=False)
class Region:
    """An area of the floor: the union of polygons, metres.

    Attributes:
        polygons: tuple of ``(V, 2)`` float64 vertex arrays, metres.
    """

    polygons: tuple[np.ndarray, ...]

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: which of the points ``xy`` (N, 2) metres lie in the region."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        inside = np.zeros(len(xy), dtype=bool)
        for poly in self.polygons:
            inside |= _in_polygon(xy, poly)
        return inside

    def area_in_image(self, width_m: float, height_m: float) -> float:
        """Area in m² of the part of the region inside the image ``[0, width_m] x [0, height_m]``
        (polygons clipped to the image; the polygons must not overlap)."""
        return float(sum(_area(_clip(p, width_m, height_m)) for p in self.polygons))


def _clip(poly: np.ndarray, w: float, h: float) -> np.ndarray:
    """Sutherland-Hodgman clip of polygon ``(V, 2)`` to the rectangle ``[0, w] x [0, h]``."""
    out = np.asarray(poly, dtype=np.float64)
    for axis, bound, keep_below in ((0, 0.0, False), (0, w, True), (1, 0.0, False), (1, h, True)):
        if not len(out):
            break
        nxt = np.roll(out, -1, axis=0)
        side = out[:, axis] - bound
        side_n = nxt[:, axis] - bound
        if keep_below:
            side, side_n = -side, -side_n
        pts = []
        for k in range(len(out)):
            if side[k] >= 0:
                pts.append(out[k])
            if (side[k] >= 0) != (side_n[k] >= 0):
                t = side[k] / (side[k] - side_n[k])
                pts.append(out[k] + t * (nxt[k] - out[k]))
        out = np.array(pts).reshape(-1, 2)
    return out


def _area(poly: np.ndarray) -> float:
    """Shoelace area of a polygon ``(V, 2)``, m²."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))


@dataclass(frozen=True, eq=False)
class Entry:
    """A place where people appear: a rectangle outside (or at the edge of) the image.

    Attributes:
        centre: ``(2,)`` metres.
        axis: ``(2,)`` unit vector, the walking direction of people appearing here.
        half_length: half extent along ``axis``, metres.
        half_width: half extent across ``axis``, metres.
        routes: indices into :attr:`Layout.routes` people appearing here may take.
        route_weights: relative probability of each of ``routes``.
        weight: relative probability that a new arrival appears at this entry.
    """

    centre: np.ndarray
    axis: np.ndarray
    half_length: float
    half_width: float
    routes: tuple[int, ...]
    route_weights: tuple[float, ...]
    weight: float = 1.0

    def sample(self, rng: np.random.Generator, k: int) -> np.ndarray:
        """``(k, 2)`` points uniformly in the rectangle, metres."""
        u = rng.uniform(-self.half_length, self.half_length, k)
        w = rng.uniform(-self.half_width, self.half_width, k)
        perp = np.array([-self.axis[1], self.axis[0]])
        return self.centre + u[:, None] * self.axis + w[:, None] * perp


@dataclass(frozen=True, eq=False)
class Layout:
    """The geometry of one scene, metres (x right, y down, origin at the image's top left).

    Attributes:
        width_m, height_m: image size, metres.
        px_per_m: pixels per metre (``target_size / SHOULDER_M``).
        margin_m: people outside ``[-margin, width+margin] x [-margin, height+margin]``
            are removed.
        walls: tuple of ``(K, 2)`` polylines, metres; people keep off them.
        obstacles: ``(O, 3)`` circles ``cx, cy, radius``, metres.
        routes: tuple of ``(G, 3, 2)`` gate sequences: per gate the end points ``a``,
            ``b`` and the unit forward normal ``n``, metres.
        entries: where people appear.
        regions: named floor areas; ``"walkable"`` is where people can be, and each
            preset's :attr:`Preset.density_region` is where its density is stated.
    """

    width_m: float
    height_m: float
    px_per_m: float
    margin_m: float
    walls: tuple[np.ndarray, ...]
    obstacles: np.ndarray
    routes: tuple[np.ndarray, ...]
    entries: tuple[Entry, ...]
    regions: dict[str, Region] = field(default_factory=dict)

    def walls_px(self) -> list[np.ndarray]:
        """Walls as ``(K, 2)`` polylines in image pixels (for drawing)."""
        return [w * self.px_per_m for w in self.walls]

    def obstacles_px(self) -> np.ndarray:
        """``(O, 3)`` obstacle circles ``cx, cy, radius`` in image pixels (for drawing)."""
        return self.obstacles * self.px_per_m

    def in_image(self, xy: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: points ``xy`` (N, 2) metres inside the image."""
        x, y = xy[:, 0], xy[:, 1]
        return (x >= 0) & (x < self.width_m) & (y >= 0) & (y < self.height_m)


def _gate(a, b, n) -> np.ndarray:
    """One gate as a ``(3, 2)`` array: end points ``a``, ``b`` and the unit forward normal."""
    n = np.asarray(n, dtype=np.float64)
    return np.array([a, b, n / np.linalg.norm(n)], dtype=np.float64)


def _box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Axis-aligned rectangle as a ``(4, 2)`` polygon, metres."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


@dataclass(frozen=True, kw_only=True)
class Preset:
    """Defaults and behaviour of a simulated scene (subclasses add the geometry).

    Attributes:
        name: preset name, the key in :data:`PRESETS`.
        people: target number of people in the image at once.
        frames: number of frames.
        width, height: image size, pixels.
        target_size: mean shoulder width of a person, pixels (= 0.5 m).
        fps: frames per second.
        speed_mean, speed_sd: preferred walking speed distribution, m/s (normal).
        speed_min, speed_max: the preferred speed is clipped to this range, m/s.
        group_share: share of people walking in groups of 2-5.
        group_probs: probability of a group having 2, 3, 4, 5 members.
        side_bias_rad: people steer this much to their right (lane convention), radians.
        warmup_s: seconds simulated before frame 0 so frame 0 is a natural crowd.
        density_region: name of the :attr:`Layout.regions` entry where density is stated.
        density_range: stated people/m² in ``density_region`` (inside the image),
            averaged over the frames, at the default size.
        max_density: ``people`` above ``max_density x walkable area in the image`` is
            refused, people/m².
        min_width_m, min_height_m: smallest image, metres, the geometry fits in.
    """

    name: str
    people: int
    frames: int = 300
    width: int = 1280
    height: int = 720
    target_size: float = 14.0
    fps: float = 25.0
    speed_mean: float = 1.3
    speed_sd: float = 0.2
    speed_min: float = 0.8
    speed_max: float = 1.6
    group_share: float = 0.0
    group_probs: tuple[float, float, float, float] = (0.5, 0.25, 0.15, 0.1)
    side_bias_rad: float = 0.0
    warmup_s: float = 10.0
    density_region: str = "walkable"
    density_range: tuple[float, float] = (0.0, 10.0)
    max_density: float = 4.0
    min_width_m: float = 10.0
    min_height_m: float = 6.0

    def layout(self, width_m: float, height_m: float, px_per_m: float) -> Layout:
        """The scene geometry for an image of ``width_m x height_m`` metres."""
        raise NotImplementedError

    def initial(
        self, lay: Layout, rng: np.random.Generator, k: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``k`` starting points for the people present before warm-up.

        Returns ``(xy (k, 2) metres inside the image, route (k,) int, stage (k,) int)``:
        where each stands, which route it walks and which gate of it is next.
        """
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True)
class MarathonPreset(Preset):
    """One dense stream of runners and walkers along a road curving across the frame.

    The road's centre line is a cubic Bézier curve through the control points
    ``course`` (fractions of the image width, height; the first and last lie
    beyond the image so the road runs out of view at both ends); the road is
    ``road_width_m`` wide with walls (barriers) on both sides. People enter at the
    left end and leave at the right end, where, just out of view, the road narrows to
    ``exit_width_m``: this bottleneck keeps the stream in view dense (congested) rather
    than thinning out. Gates cross the road every ``gate_step_m``.
    """

    name: str = "marathon"
    people: int = 400
    target_size: float = 14.0
    speed_mean: float = 1.6
    speed_sd: float = 0.35
    speed_min: float = 1.0
    speed_max: float = 2.6
    group_share: float = 0.1
    warmup_s: float = 12.0
    density_region: str = "road"
    density_range: tuple[float, float] = (1.5, 3.0)
    min_width_m: float = 16.0
    min_height_m: float = 12.0
    road_width_m: float = 4.5
    exit_width_m: float = 3.0
    gate_step_m: float = 2.5
    course: tuple[tuple[float, float], ...] = ((-0.2, 0.3), (0.35, 1.0), (0.65, 1.0), (1.2, 0.3))

    def _centreline(self, w: float, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arc-length samples of the centre line every ~0.25 m: ``s (M,)``, points
        ``(M, 2)``, unit tangents ``(M, 2)``, metres."""
        p = np.array(self.course, dtype=np.float64) * [w, h]
        t = np.linspace(0.0, 1.0, 4001)[:, None]
        pts = (
            (1 - t) ** 3 * p[0]
            + 3 * (1 - t) ** 2 * t * p[1]
            + 3 * (1 - t) * t**2 * p[2]
            + t**3 * p[3]
        )
        seg = np.hypot(*np.diff(pts, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        su = np.arange(0.0, s[-1], 0.25)
        pu = np.column_stack([np.interp(su, s, pts[:, 0]), np.interp(su, s, pts[:, 1])])
        tan = np.gradient(pu, axis=0)
        tan /= np.linalg.norm(tan, axis=1, keepdims=True)
        return su, pu, tan

    def layout(self, width_m: float, height_m: float, px_per_m: float) -> Layout:
        s, c, tan = self._centreline(width_m, height_m)
        perp = np.column_stack([-tan[:, 1], tan[:, 0]])
        hw = self.road_width_m / 2
        inside = (c[:, 0] >= 0) & (c[:, 0] < width_m) & (c[:, 1] >= 0) & (c[:, 1] < height_m)
        # half width along the course: narrowing to the exit width once out of view
        s_out = s[inside].max() + 2.0
        taper = np.clip((s - s_out) / 2.0, 0.0, 1.0)
        hws = (hw + taper * (self.exit_width_m / 2 - hw))[:, None]
        every = 4  # wall vertices every metre
        left = c[::every] + (hws * perp)[::every]
        right = c[::every] - (hws * perp)[::every]
        gates = []
        for sg in [*np.arange(self.gate_step_m, s[-1] - 0.5, self.gate_step_m), s[-1]]:
            i = min(int(np.searchsorted(s, sg)), len(s) - 1)
            gates.append(_gate(c[i] - hws[i] * perp[i], c[i] + hws[i] * perp[i], tan[i]))
        m = MARGIN_M - 0.3
        cx, cy = c[:, 0], c[:, 1]
        in_domain = (cx > -m) & (cx < width_m + m) & (cy > -m) & (cy < height_m + m)
        s0 = s[np.argmax(in_domain)] + 0.3
        s1 = max(s0 + 0.5, s[np.argmax(inside)] - 0.8)
        i0 = int(np.searchsorted(s, (s0 + s1) / 2))
        entry = Entry(
            centre=c[i0],
            axis=tan[i0],
            half_length=(s1 - s0) / 2,
            half_width=hw - 0.45,
            routes=(0,),
            route_weights=(1.0,),
        )
        road = np.vstack([left, right[::-1]])
        return Layout(
            width_m=width_m,
            height_m=height_m,
            px_per_m=px_per_m,
            margin_m=MARGIN_M,
            walls=(left, right),
            obstacles=np.zeros((0, 3)),
            routes=(np.array(gates),),
            entries=(entry,),
            regions={"walkable": Region((road,)), "road": Region((road,))},
        )

    def initial(self, lay, rng, k):
        s, c, tan = self._centreline(lay.width_m, lay.height_m)
        perp = np.column_stack([-tan[:, 1], tan[:, 0]])
        inside = lay.in_image(c)
        s_in, s_out = s[inside].min(), s[inside].max()
        si = rng.uniform(s_in, s_out, k)
        idx = np.clip(np.searchsorted(s, si), 0, len(s) - 1)
        lat = rng.uniform(-1, 1, k) * (self.road_width_m / 2 - 0.4)
        xy = c[idx] + lat[:, None] * perp[idx]
        gates = lay.routes[0]
        # next gate: the first one whose line lies ahead of the point
        ahead = ((xy[:, None, :] - gates[None, :, 0]) * gates[None, :, 2]).sum(axis=2) < 0
        stage = np.argmax(ahead, axis=1)
        return xy, np.zeros(k, dtype=np.int64), stage.astype(np.int64)


@dataclass(frozen=True, kw_only=True)
class CrossingPreset(Preset):
    """Two opposite streams passing through each other along a corridor (lanes form).

    A horizontal corridor ``corridor_width_m`` wide centred on the image, walls on
    both long sides, open at both ends beyond the image. Stream A enters on the
    left and walks right, stream B enters on the right and walks left, in equal
    numbers; people keep slightly to their right (``side_bias_rad``).
    """

    name: str = "crossing"
    people: int = 500
    target_size: float = 14.0
    group_share: float = 0.15
    side_bias_rad: float = 0.04
    density_region: str = "corridor"
    density_range: tuple[float, float] = (0.5, 1.2)
    corridor_width_m: float = 14.0

    def layout(self, width_m: float, height_m: float, px_per_m: float) -> Layout:
        m = MARGIN_M
        cy = height_m / 2
        hw = min(self.corridor_width_m / 2, height_m / 2 - 0.5)
        y0, y1 = cy - hw, cy + hw
        x0, x1 = -m - 2.0, width_m + m + 2.0
        walls = (np.array([[x0, y0], [x1, y0]]), np.array([[x0, y1], [x1, y1]]))
        routes = (
            np.array([_gate([width_m + m, y0], [width_m + m, y1], [1, 0])]),
            np.array([_gate([-m, y1], [-m, y0], [-1, 0])]),
        )
        entries = (
            Entry(
                np.array([-m / 2 - 0.3, cy]),
                np.array([1.0, 0.0]),
                m / 2 - 0.2,
                hw - 0.5,
                (0,),
                (1.0,),
            ),
            Entry(
                np.array([width_m + m / 2 + 0.3, cy]),
                np.array([-1.0, 0.0]),
                m / 2 - 0.2,
                hw - 0.5,
                (1,),
                (1.0,),
            ),
        )
        corridor = _box(x0, y0, x1, y1)
        return Layout(
            width_m=width_m,
            height_m=height_m,
            px_per_m=px_per_m,
            margin_m=m,
            walls=walls,
            obstacles=np.zeros((0, 3)),
            routes=routes,
            entries=entries,
            regions={"walkable": Region((corridor,)), "corridor": Region((corridor,))},
        )

    def initial(self, lay, rng, k):
        wall_y = np.array([lay.walls[0][0, 1], lay.walls[1][0, 1]])
        y = rng.uniform(wall_y[0] + 0.4, wall_y[1] - 0.4, k)
        x = rng.uniform(0.0, lay.width_m, k)
        # start in lanes of random width (1.5-4 m), 10 % of people in the other lane
        edges = np.cumsum(rng.uniform(1.5, 4.0, 64)) + wall_y[0]
        lane = np.searchsorted(edges, y) % 2
        flip = rng.random(k) < 0.1
        route = (lane ^ flip).astype(np.int64)
        return np.column_stack([x, y]), route, np.zeros(k, dtype=np.int64)


_SIDES = ("top", "bottom", "left", "right")


@dataclass(frozen=True, kw_only=True)
class ConcoursePreset(Preset):
    """A hall with doors on all sides, a kiosk in the middle, mixed directions, many groups.

    Walls run ``wall_inset_m`` inside the image border; ``doors`` are ``(side, fraction)``
    with side one of top/bottom/left/right and fraction the door centre along that
    wall; each door is ``door_width_m`` wide with a short corridor leading out of the
    image. Everyone walks from one door to a different one, chosen uniformly, keeping
    right: in through the right half of a door and ``step_in_m`` straight on before
    turning, out through the other half; a round kiosk of ``kiosk_radius_m`` stands at
    the centre.
    """

    name: str = "concourse"
    people: int = 350
    target_size: float = 16.0
    group_share: float = 0.55
    side_bias_rad: float = 0.04
    warmup_s: float = 25.0
    density_region: str = "hall"
    density_range: tuple[float, float] = (0.2, 0.6)
    min_width_m: float = 24.0
    min_height_m: float = 16.0
    door_width_m: float = 5.0
    step_in_m: float = 2.5
    wall_inset_m: float = 1.0
    kiosk_radius_m: float = 2.5
    doors: tuple[tuple[str, float], ...] = (
        ("top", 0.25),
        ("top", 0.7),
        ("bottom", 0.3),
        ("bottom", 0.75),
        ("left", 0.5),
        ("right", 0.45),
    )

    def _doors(self, w: float, h: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per door: centre (2,), unit direction along the wall (2,), inward normal (2,)."""
        e = self.wall_inset_m
        out = []
        for side, f in self.doors:
            if side == "top":
                out.append((np.array([f * w, e]), np.array([1.0, 0.0]), np.array([0.0, 1.0])))
            elif side == "bottom":
                out.append((np.array([f * w, h - e]), np.array([1.0, 0.0]), np.array([0.0, -1.0])))
            elif side == "left":
                out.append((np.array([e, f * h]), np.array([0.0, 1.0]), np.array([1.0, 0.0])))
            else:
                out.append((np.array([w - e, f * h]), np.array([0.0, 1.0]), np.array([-1.0, 0.0])))
        return out

    def layout(self, width_m: float, height_m: float, px_per_m: float) -> Layout:
        m, e, hw = MARGIN_M, self.wall_inset_m, self.door_width_m / 2
        w, h = width_m, height_m
        doors = self._doors(w, h)
        corners = {
            "top": (np.array([e, e]), np.array([w - e, e])),
            "bottom": (np.array([e, h - e]), np.array([w - e, h - e])),
            "left": (np.array([e, e]), np.array([e, h - e])),
            "right": (np.array([w - e, e]), np.array([w - e, h - e])),
        }
        walls: list[np.ndarray] = []
        for side in _SIDES:
            p0, p1 = corners[side]
            along = (p1 - p0) / np.linalg.norm(p1 - p0)
            length = float(np.linalg.norm(p1 - p0))
            cuts = sorted(
                float((c - p0) @ along)
                for (c, _, _), (sd, _) in zip(doors, self.doors, strict=True)
                if sd == side
            )
            t = 0.0
            for cu in cuts:
                walls.append(np.array([p0 + t * along, p0 + (cu - hw) * along]))
                t = cu + hw
            walls.append(np.array([p0 + t * along, p0 + length * along]))
        corridor_len = e + m + 1.0
        floor = [_box(e, e, w - e, h - e)]
        out_gates = []
        entries_geo = []
        for c, along, n_in in doors:
            for sgn in (-1.0, 1.0):
                edge = c + sgn * hw * along
                walls.append(np.array([edge, edge - corridor_len * n_in]))
            a, b = c - hw * along, c + hw * along
            floor.append(np.array([a, b, b - corridor_len * n_in, a - corridor_len * n_in]))
            # two-way doors: people keep right, so the way in and the way out are the two
            # halves of the door (the walker's right when entering is ``right``)
            right = np.array([-n_in[1], n_in[0]])
            far = c - (e + m) * n_in
            out_gates.append(
                (
                    _gate(c - hw * right, c, -n_in),
                    _gate(far - hw * right, far, -n_in),
                )
            )
            inner = c + self.step_in_m * n_in
            entries_geo.append(
                (
                    (_gate(c, c + hw * right, n_in), _gate(inner, inner + hw * right, n_in)),
                    c - (e + m / 2) * n_in + 0.5 * hw * right,
                    n_in,
                    right,
                )
            )
        routes: list[np.ndarray] = []
        route_of: dict[tuple[int, int], int] = {}
        nd = len(doors)
        for i in range(nd):
            for j in range(nd):
                if i != j:
                    route_of[(i, j)] = len(routes)
                    routes.append(np.array([*entries_geo[i][0], *out_gates[j]]))
        entries = []
        for i in range(nd):
            rs = tuple(route_of[(i, j)] for j in range(nd) if j != i)
            _, centre, n_in, _ = entries_geo[i]
            entries.append(Entry(centre, n_in, m / 2 - 0.5, hw / 2 - 0.3, rs, (1.0,) * len(rs)))
        kiosk = np.array([[w / 2, h / 2, self.kiosk_radius_m]])
        ang = np.linspace(0, 2 * np.pi, 33)[:-1]
        hall = _box(e, e, w - e, h - e)
        return Layout(
            width_m=w,
            height_m=h,
            px_per_m=px_per_m,
            margin_m=m,
            walls=tuple(walls),
            obstacles=kiosk,
            routes=tuple(routes),
            entries=tuple(entries),
            regions={
                "walkable": Region(tuple(floor)),
                "hall": Region((hall,)),
                "kiosk": Region(
                    (kiosk[0, :2] + kiosk[0, 2] * np.column_stack([np.cos(ang), np.sin(ang)]),)
                ),
            },
        )

    def initial(self, lay, rng, k):
        w, h = lay.width_m, lay.height_m
        doors = self._doors(w, h)
        nd = len(doors)
        i = rng.integers(0, nd, k)
        j = (i + rng.integers(1, nd, k)) % nd
        centres = np.array([d[0] for d in doors])
        inward = np.array([d[2] for d in doors])
        p0 = centres[i] + 1.5 * inward[i]
        p1 = centres[j] + 1.5 * inward[j]
        t = rng.uniform(0, 1, k)[:, None]
        xy = p0 + t * (p1 - p0) + rng.normal(0, 1.5, (k, 2))
        e = self.wall_inset_m + 0.5
        xy[:, 0] = np.clip(xy[:, 0], e, w - e)
        xy[:, 1] = np.clip(xy[:, 1], e, h - e)
        ij = {}
        r = 0
        for a in range(nd):
            for b in range(nd):
                if a != b:
                    ij[(a, b)] = r
                    r += 1
        route = np.array([ij[(int(a), int(b))] for a, b in zip(i, j, strict=True)], dtype=np.int64)
        return xy, route, np.full(k, 2, dtype=np.int64)


@dataclass(frozen=True, kw_only=True)
class StadiumPreset(Preset):
    """A stadium emptying: thousands walk down from the stands and funnel through gates.

    A wall crosses the whole frame at ``wall_y`` (fraction of the height) with
    ``gates`` openings of ``gate_width_m``, evenly spaced. Between neighbouring gates
    (and outside the outer ones) the wall rises in a wedge ``funnel_depth_m`` high, so
    each gate is the mouth of a funnel. People appear along the top edge (coming from
    the stands) above a gate's funnel, walk to that gate, pass it and leave over the
    bottom edge. Density is stated in the funnels' last ``gate_zone_m`` before the
    gates (trapezoids between the funnel walls).
    """

    name: str = "stadium"
    people: int = 2500
    width: int = 1920
    height: int = 1080
    target_size: float = 12.0
    speed_mean: float = 1.2
    speed_sd: float = 0.2
    group_share: float = 0.25
    warmup_s: float = 12.0
    density_region: str = "gates"
    density_range: tuple[float, float] = (2.0, 4.0)
    min_width_m: float = 32.0
    min_height_m: float = 20.0
    gates: int = 4
    gate_width_m: float = 4.0
    wall_y: float = 0.8
    funnel_depth_m: float = 8.0
    gate_zone_m: float = 3.0

    def _gate_x(self, w: float) -> np.ndarray:
        return (np.arange(self.gates) + 0.5) / self.gates * w

    def _stands(self, w: float, h: float) -> np.ndarray:
        """The floor above the wall as one polygon (its lower side zig-zags along the
        funnel walls), metres."""
        m = MARGIN_M
        yw = self.wall_y * h
        gx = self._gate_x(w)
        hw = self.gate_width_m / 2
        top = yw - self.funnel_depth_m
        half_gap = w / self.gates / 2 - hw
        low = [[-m, top], [gx[0] - hw - half_gap, top]]
        for i, x in enumerate(gx):
            low += [[x - hw, yw], [x + hw, yw]]
            if i + 1 < len(gx):
                low.append([(x + gx[i + 1]) / 2, top])
        low += [[gx[-1] + hw + half_gap, top], [w + m, top]]
        return np.array([[-m, -m], *low, [w + m, -m]], dtype=np.float64)

    def layout(self, width_m: float, height_m: float, px_per_m: float) -> Layout:
        m, w, h = MARGIN_M, width_m, height_m
        yw = self.wall_y * h
        gx = self._gate_x(w)
        hw = self.gate_width_m / 2
        stands = self._stands(w, h)
        # walls: the lower side of the stands polygon between the gates
        low = stands[1:-1]
        walls = []
        start = 0
        for k in range(len(low) - 1):
            if low[k, 1] == yw and low[k + 1, 1] == yw:  # a gate opening
                walls.append(low[start : k + 1])
                start = k + 1
        walls.append(low[start:])
        walls[0] = np.vstack([[-m - 2.0, walls[0][0, 1]], walls[0]])
        walls[-1] = np.vstack([walls[-1], [w + m + 2.0, walls[-1][-1, 1]]])
        bottom = h + m
        routes = tuple(
            np.array(
                [
                    _gate([x - hw, yw], [x + hw, yw], [0, 1]),
                    _gate([-m, bottom], [w + m, bottom], [0, 1]),
                ]
            )
            for x in gx
        )
        n = self.gates
        entries = tuple(
            Entry(
                np.array([(g + 0.5) / n * w, -m / 2 - 0.2]),
                np.array([0.0, 1.0]),
                m / 2 - 0.4,
                w / n / 2 - 0.3,
                (g,),
                (1.0,),
                1.0,
            )
            for g in range(n)
        )
        run = (w / n / 2 - hw) / self.funnel_depth_m  # horizontal run of a funnel wall per metre
        rz = self.gate_zone_m
        zones = tuple(
            np.array(
                [
                    [x - hw, yw],
                    [x + hw, yw],
                    [x + hw + rz * run, yw - rz],
                    [x - hw - rz * run, yw - rz],
                ]
            )
            for x in gx
        )
        return Layout(
            width_m=w,
            height_m=h,
            px_per_m=px_per_m,
            margin_m=m,
            walls=tuple(walls),
            obstacles=np.zeros((0, 3)),
            routes=routes,
            entries=entries,
            regions={
                "walkable": Region((stands, _box(-m, yw, w + m, h + m))),
                "stands": Region((stands,)),
                "gates": Region(zones),
            },
        )

    def initial(self, lay, rng, k):
        w, h = lay.width_m, lay.height_m
        yw = self.wall_y * h
        gx = self._gate_x(w)
        stands = lay.regions["stands"]
        # denser towards the gates: rejection sampling of 0.15 + exp(-d / 8 m)
        out = np.zeros((0, 2))
        while len(out) < k:
            cand = rng.uniform([0.3, 0.3], [w - 0.3, h - 0.3], (4 * k, 2))
            d = np.min(np.hypot(cand[:, None, 0] - gx, cand[:, None, 1] - yw), axis=1)
            above = stands.contains(cand)
            dens = np.where(above, 0.15 + np.exp(-d / 8.0), 0.12 * np.exp(-d / 6.0))
            keep = rng.random(len(cand)) < dens / 1.15
            keep &= above | (cand[:, 1] > yw + 0.4)
            out = np.vstack([out, cand[keep]])
        xy = out[:k]
        route = np.clip((xy[:, 0] / w * self.gates).astype(np.int64), 0, self.gates - 1)
        stage = (xy[:, 1] > yw).astype(np.int64)
        return xy, route, stage


PRESETS: dict[str, Preset] = {
    p.name: p for p in (MarathonPreset(), CrossingPreset(), ConcoursePreset(), StadiumPreset())
}
"""The scene presets by name."""
