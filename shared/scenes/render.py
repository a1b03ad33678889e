"""Rendering people's motion into top-down crowd video that is hard the way real crowds are.

Each person is drawn from above: a soft shadow, shoulders (an ellipse across the
walking direction, swaying with the gait) in a clothing colour, sometimes a bag,
and a head in a hair or hat colour. Colours come from small palettes, so many
people look alike. The background is either a real frame or a procedural floor
with tiles, stains and head-like clutter. Every frame then gets a slow
illumination drift (global gain and a drifting cloud shadow), a sub-pixel
camera jitter (a translation that also moves the ground truth), and sensor
noise; the lossy video codec does the rest.

All randomness comes from one ``numpy.random.Generator`` seeded by the scene
seed, so a scene is reproducible to the byte.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from crowdtrack.scenes.motion import Motion

__all__ = ["RenderStyle", "Renderer", "procedural_background"]

_SHIFT = 4  # fixed-point bits for sub-pixel drawing with OpenCV
_ONE = 1 << _SHIFT

# BGR palettes. Clothing is dominated by dark, common colours: look-alikes everywhere.
_CLOTHING = np.array(
    [
        (40, 35, 30), (25, 25, 25), (70, 60, 50), (110, 105, 100), (150, 150, 150),
        (60, 40, 20), (120, 80, 40), (40, 40, 110), (30, 30, 150), (50, 90, 50),
        (150, 170, 190), (200, 200, 200), (90, 120, 160), (20, 60, 100),
    ],
    dtype=np.float64,
)
_CLOTHING_P = np.array([14, 14, 10, 8, 6, 8, 6, 5, 4, 4, 5, 4, 5, 3], dtype=np.float64)
_HAIR = np.array(
    [(20, 20, 25), (30, 35, 45), (40, 55, 75), (70, 110, 150), (150, 150, 150), (200, 200, 205),
     (30, 30, 160)],
    dtype=np.float64,
)
_HAIR_P = np.array([40, 25, 15, 6, 5, 5, 4], dtype=np.float64)


@dataclass(frozen=True)
class RenderStyle:
    """What makes the video hard; defaults are the standard difficulty.

    Attributes:
        noise_sigma: sensor noise standard deviation, grey levels (0-255).
        gain_amplitude: relative amplitude of the global illumination drift.
        gain_period_s: period of the global illumination drift, seconds.
        cloud_strength: darkening at the centre of the drifting cloud shadow (0-1).
        jitter_px: standard deviation of the camera jitter, pixels.
        clutter_per_person: head-like clutter blobs on the procedural floor, per
            person of the scene's mean count.
        sway_deg: amplitude of the shoulders' gait sway, degrees.
    """

    noise_sigma: float = 5.0
    gain_amplitude: float = 0.10
    gain_period_s: float = 12.0
    cloud_strength: float = 0.30
    jitter_px: float = 0.7
    clutter_per_person: float = 0.35
    sway_deg: float = 12.0


def procedural_background(
    width: int, height: int, target_size: float, clutter: int, rng: np.random.Generator
) -> np.ndarray:
    """A textured floor with head-like clutter.

    Args:
        width, height: image size, pixels.
        target_size: people's size in pixels; sets tile and clutter scales.
        clutter: number of head-like blobs (dark and light discs of head size).
        rng: the scene's random generator.

    Returns:
        ``(height, width, 3)`` uint8 BGR image.
    """
    base = rng.uniform(95, 150)
    tint = rng.uniform(-12, 12, size=3)
    img = np.empty((height, width, 3), np.float32)
    img[:] = base + tint
    # low-frequency stains and wear
    for scale, amp in ((0.03, 18.0), (0.12, 10.0), (0.5, 6.0)):
        small = rng.standard_normal(
            (max(2, int(height * scale / 4)), max(2, int(width * scale / 4)))
        ).astype(np.float32)
        img += amp * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)[..., None]
    # tiles with grout lines
    tile = target_size * rng.uniform(3.0, 6.0)
    grout = np.zeros((height, width), np.float32)
    off = rng.uniform(0, tile, size=2)
    for x in np.arange(off[0], width, tile):
        cv2.line(grout, (int(x), 0), (int(x), height - 1), 1.0, 1)
    for y in np.arange(off[1], height, tile):
        cv2.line(grout, (0, int(y)), (width - 1, int(y)), 1.0, 1)
    img -= 22.0 * cv2.GaussianBlur(grout, (3, 3), 0)[..., None]
    # fine texture
    img += 7.0 * rng.standard_normal((height, width, 1)).astype(np.float32)
    # head-like clutter: discs of head size, dark (drains, bins, dirt) and light (markings)
    xs = rng.uniform(0, width, clutter)
    ys = rng.uniform(0, height, clutter)
    rs = target_size * rng.uniform(0.15, 0.35, clutter)
    cols = np.where(
        rng.uniform(size=clutter)[:, None] < 0.7,
        rng.uniform(15, 60, (clutter, 3)),
        rng.uniform(170, 235, (clutter, 3)),
    )
    for x, y, r, c in zip(xs, ys, rs, cols, strict=True):
        cv2.circle(
            img, (int(x * _ONE), int(y * _ONE)), max(1, int(r * _ONE)), c.tolist(), -1,
            cv2.LINE_AA, _SHIFT,
        )
    return np.clip(img, 0, 255).astype(np.uint8)


def _draw_structures(
    img: np.ndarray, walls: list[np.ndarray], obstacles: np.ndarray | None, target: float,
    rng: np.random.Generator,
) -> None:
    """Barriers along ``walls`` and kiosks at ``obstacles``, in place on ``img`` (BGR uint8)."""
    thick = max(2, int(round(0.6 * target)))
    for line in walls:
        pts = np.round(np.asarray(line) * _ONE).astype(np.int32).reshape(-1, 1, 2)
        col = rng.uniform(40, 90, 3).tolist()
        cv2.polylines(img, [pts], False, col, thick, cv2.LINE_AA, _SHIFT)
        cv2.polylines(img, [pts], False, [min(255.0, v + 60) for v in col], max(1, thick // 4),
                      cv2.LINE_AA, _SHIFT)
    if obstacles is not None:
        for cx, cy, r in np.asarray(obstacles).reshape(-1, 3):
            c = (int(cx * _ONE), int(cy * _ONE))
            cv2.circle(img, c, int(r * _ONE), rng.uniform(60, 120, 3).tolist(), -1,
                       cv2.LINE_AA, _SHIFT)
            cv2.circle(img, c, int(0.8 * r * _ONE), rng.uniform(120, 200, 3).tolist(),
                       max(1, int(0.1 * r)), cv2.LINE_AA, _SHIFT)


class Renderer:
    """Renders frames of a :class:`Motion` into an image of ``width x height``.

    Args:
        motion: people's positions, image pixels of the undisturbed camera.
        width, height: output size, pixels.
        seed: scene seed; the renderer owns a generator derived from it.
        background: ``(height, width, 3)`` uint8 BGR real background, or None for a
            procedural floor with clutter.
        style: difficulty knobs.
        walls: ``(K, 2)`` polylines in pixels drawn as barriers on a procedural floor.
        obstacles: ``(O, 3)`` circles ``cx, cy, r`` in pixels drawn on a procedural floor.
    """

    def __init__(
        self,
        motion: Motion,
        width: int,
        height: int,
        *,
        seed: int,
        background: np.ndarray | None = None,
        style: RenderStyle | None = None,
        walls: list[np.ndarray] | None = None,
        obstacles: np.ndarray | None = None,
    ) -> None:
        self.motion = motion
        self.width = int(width)
        self.height = int(height)
        self.style = style or RenderStyle()
        rng = np.random.default_rng([seed, 0x5CE1E])
        self._rng = rng
        n = motion.people
        present = np.isfinite(motion.pos[..., 0])
        mean_people = float(present.sum(axis=1).mean()) if motion.frames else 0.0
        target = float(np.median(motion.size)) if n else 12.0
        if background is None:
            clutter = int(round(self.style.clutter_per_person * max(mean_people, 20.0)))
            background = procedural_background(self.width, self.height, target, clutter, rng)
            _draw_structures(background, walls or [], obstacles, target, rng)
        elif background.shape != (self.height, self.width, 3):
            background = cv2.resize(background, (self.width, self.height),
                                    interpolation=cv2.INTER_AREA)
        self.background = background.astype(np.float32)
        # per-person appearance: look-alikes from small palettes, slight individual variation
        cloth = rng.choice(len(_CLOTHING), n, p=_CLOTHING_P / _CLOTHING_P.sum())
        hair = rng.choice(len(_HAIR), n, p=_HAIR_P / _HAIR_P.sum())
        #: ``(N,)`` int64 appearance class (clothing x hair palette entry) of each person
        self.appearance_class = (cloth * len(_HAIR) + hair).astype(np.int64)
        self._cloth = (_CLOTHING[cloth] + rng.normal(0, 8, (n, 3))).clip(0, 255)
        self._hair = (_HAIR[hair] + rng.normal(0, 6, (n, 3))).clip(0, 255)
        self._bag = rng.uniform(size=n) < 0.25
        self._bag_col = (_CLOTHING[rng.choice(len(_CLOTHING), n)] * 0.8).clip(0, 255)
        self._phase = rng.uniform(0, 2 * np.pi, n)
        self._depth = rng.uniform(0.50, 0.62, n)  # shoulder depth / width
        self._head = rng.uniform(0.40, 0.50, n)  # head diameter / shoulder width
        self._heading = self._headings(motion)
        # slow drifts and jitter, precomputed over all frames
        f = motion.frames
        t = np.arange(f) / motion.fps
        self._gain = 1.0 + self.style.gain_amplitude * np.sin(
            2 * np.pi * t / self.style.gain_period_s + rng.uniform(0, 2 * np.pi)
        )
        start = rng.uniform([0, 0], [self.width, self.height])
        drift = rng.normal(0, 1, 2)
        drift *= 0.25 * max(self.width, self.height) / (np.linalg.norm(drift) + 1e-9) / 10.0
        self._cloud = start + drift * t[:, None]
        self._cloud_r = 0.35 * max(self.width, self.height)
        walk = np.cumsum(rng.normal(0, 1, (f, 2)), axis=0)
        walk -= np.linspace(0, 1, f)[:, None] * walk[-1:]  # pinned random walk: bounded
        walk = cv2.GaussianBlur(walk.astype(np.float64), (1, 9), 0) if f >= 9 else walk
        spread = walk.std(axis=0, keepdims=True)
        # one frame has no jitter (its walk has no spread to normalise: it was 1e9 px)
        scale = np.where(spread > 1e-9, spread + 1e-9, np.inf)
        self.jitter = (walk / scale * self.style.jitter_px).astype(np.float64).reshape(f, 2)
        self._noise_bank = [
            rng.normal(0, self.style.noise_sigma, (self.height, self.width, 3)).astype(np.float32)
            for _ in range(4)
        ]
        yy, xx = np.mgrid[0 : self.height : 8, 0 : self.width : 8]
        self._grid = (xx.astype(np.float32), yy.astype(np.float32))

    @staticmethod
    def _headings(motion: Motion) -> np.ndarray:
        """``(F, N)`` walking direction, radians, smoothed; held while standing still."""
        v = motion.velocity()
        v = np.nan_to_num(v)
        # smooth over ~0.5 s so the body does not flicker with small steps
        k = max(1, int(motion.fps // 2)) | 1
        if motion.frames >= k:
            v = cv2.blur(v.reshape(motion.frames, -1), (1, k)).reshape(v.shape)
        ang = np.arctan2(v[..., 1], v[..., 0])
        still = np.hypot(v[..., 0], v[..., 1]) < 0.05
        for fr in range(1, motion.frames):  # hold the last heading while standing
            ang[fr, still[fr]] = ang[fr - 1, still[fr]]
        return ang

    def truth(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """``(points (N, 2), sizes (N,))`` of the ground truth at ``frame``: where people
        appear in the video (the camera jitter included), and their sizes, px."""
        return self.motion.pos[frame] + self.jitter[frame], self.motion.size

    def render(self, frame: int) -> np.ndarray:
        """The ``(height, width, 3)`` uint8 BGR image of ``frame`` (jitter, noise included)."""
        pos = self.motion.pos[frame]
        live = np.flatnonzero(
            np.isfinite(pos[:, 0])
            & (pos[:, 0] > -self.motion.size)
            & (pos[:, 0] < self.width + self.motion.size)
            & (pos[:, 1] > -self.motion.size)
            & (pos[:, 1] < self.height + self.motion.size)
        )
        img = self.background.copy()
        self._draw_shadows(img, pos, live)
        self._draw_people(img, frame, pos, live)
        self._light(img, frame)
        dx, dy = self.jitter[frame]
        m = np.array([[1, 0, dx], [0, 1, dy]], np.float64)
        img = cv2.warpAffine(img, m, (self.width, self.height), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REFLECT)
        noise = self._noise_bank[frame % len(self._noise_bank)]
        sh = (frame * 7919) % self.height, (frame * 104729) % self.width
        img += np.roll(noise, sh, axis=(0, 1))
        return np.clip(img, 0, 255).astype(np.uint8)

    def _draw_shadows(self, img: np.ndarray, pos: np.ndarray, live: np.ndarray) -> None:
        mask = np.zeros(img.shape[:2], np.float32)
        size = self.motion.size
        for i in live:
            c = (int((pos[i, 0] + 0.18 * size[i]) * _ONE), int((pos[i, 1] + 0.22 * size[i]) * _ONE))
            ax = (int(0.55 * size[i] * _ONE), int(0.42 * size[i] * _ONE))
            cv2.ellipse(mask, c, ax, 35.0, 0, 360, 1.0, -1, cv2.LINE_AA, _SHIFT)
        if live.size:
            mask = cv2.GaussianBlur(mask, (0, 0), max(0.8, 0.12 * float(np.median(size))))
            img *= (1.0 - 0.35 * mask)[..., None]

    def _draw_people(self, img: np.ndarray, frame: int, pos: np.ndarray, live: np.ndarray) -> None:
        size = self.motion.size
        t = frame / self.motion.fps
        heading = self._heading[frame]
        sway = self.style.sway_deg * np.sin(2 * np.pi * 1.8 * t + self._phase)
        for i in live:
            x, y, s = pos[i, 0], pos[i, 1], size[i]
            body_deg = float(np.degrees(heading[i]) + 90.0 + sway[i])
            c = (int(x * _ONE), int(y * _ONE))
            ax = (int(0.5 * s * _ONE), int(0.5 * s * self._depth[i] * _ONE))
            cloth = self._cloth[i].tolist()
            if self._bag[i]:  # a backpack behind the shoulders
                bx = x - 0.28 * s * np.cos(heading[i])
                by = y - 0.28 * s * np.sin(heading[i])
                cv2.ellipse(img, (int(bx * _ONE), int(by * _ONE)),
                            (int(0.26 * s * _ONE), int(0.2 * s * _ONE)), body_deg, 0, 360,
                            self._bag_col[i].tolist(), -1, cv2.LINE_AA, _SHIFT)
            cv2.ellipse(img, c, ax, body_deg, 0, 360, cloth, -1, cv2.LINE_AA, _SHIFT)
            # a lighter rim where the light falls on the shoulders
            hi = [min(255.0, v * 1.25 + 12) for v in cloth]
            cv2.ellipse(img, c, ax, body_deg, 200, 250, hi, max(1, int(0.08 * s)), cv2.LINE_AA,
                        _SHIFT)
            hr = 0.5 * self._head[i] * s
            cv2.circle(img, c, max(1, int(hr * _ONE)), self._hair[i].tolist(), -1, cv2.LINE_AA,
                       _SHIFT)

    def _light(self, img: np.ndarray, frame: int) -> None:
        cx, cy = self._cloud[frame]
        gx, gy = self._grid
        d2 = ((gx - cx) ** 2 + (gy - cy) ** 2) / (2 * self._cloud_r**2)
        shade = self._gain[frame] * (1.0 - self.style.cloud_strength * np.exp(-d2))
        shade = cv2.resize(shade.astype(np.float32), (self.width, self.height),
                           interpolation=cv2.INTER_LINEAR)
        img *= shade[..., None]
