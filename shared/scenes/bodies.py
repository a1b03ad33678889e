"""A second way of drawing crowds: people seen at a slant, and what cameras do to video.

:class:`FamilyRenderer` draws the scene families of :mod:`crowdtrack.scenes.families`,
scenes the tracker is *not* tuned on (docs/SCENES.md, "Families"):

- ``view="slant"``: a camera looking down at an angle. Each person stands on the
  floor at their feet: legs swinging with the gait, a torso, shoulders and a head on
  top, drawn far to near so nearer people hide the bodies of those behind. The ground
  truth is the head (as in PETS and most crowd data sets). Sizes may change along the
  trajectory (``sizes``: perspective).
- ``view="top"``: the people of :class:`crowdtrack.scenes.render.Renderer`, seen from
  above.

and, for either view, :class:`Effects`: motion blur over the exposure, flicker and
auto-exposure, camera shake (translation and rotation; the ground truth moves with
it), occluding pillars and signs in front of the people, and uniform crowds (everyone
in one of two team colours).

All randomness from the scene seed, as in :mod:`crowdtrack.scenes.render`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from crowdtrack.scenes.motion import Motion
from crowdtrack.scenes.render import _ONE, _SHIFT, Renderer, RenderStyle

__all__ = ["Effects", "FamilyRenderer"]

_TEAMS = np.array([(40, 40, 170), (200, 200, 205), (150, 90, 30), (30, 120, 230)], np.float64)
_LEGS = np.array([(30, 30, 35), (60, 50, 45), (110, 80, 50), (90, 90, 95)], np.float64)


@dataclass(frozen=True)
class Effects:
    """What the camera and the place add (0 / False: none).

    Attributes:
        blur: exposure as a share of the frame interval; people are drawn at three
            instants over it and averaged (motion blur along each one's motion).
        flicker: relative amplitude of the light's flicker (a beat of mains flicker
            with the frame rate) plus auto-exposure steps of up to 3x that amplitude.
        shake_px: camera shake, standard deviation of the translation, px (plus a
            rotation of ``shake_px / 10`` degrees); replaces the sub-pixel jitter.
        occluders: pillars and hanging signs drawn in front of the people.
        uniform: everyone wears one of two team colours.
    """

    blur: float = 0.0
    flicker: float = 0.0
    shake_px: float = 0.0
    occluders: int = 0
    uniform: bool = False


class FamilyRenderer(Renderer):
    """Renders a family scene.

    Args:
        motion: where people are, image pixels: their heads seen from above (``view
            "top"``) or their feet on the floor (``"slant"``).
        width, height, seed, background, style, walls, obstacles: as
            :class:`~crowdtrack.scenes.render.Renderer`.
        view: ``"top"`` or ``"slant"``.
        sizes: ``(F, N)`` shoulder width per frame, px (perspective); None: ``motion.size``.
        effects: :class:`Effects`.
    """

    def __init__(self, motion: Motion, width: int, height: int, *, seed: int,
                 view: str = "slant", sizes: np.ndarray | None = None,
                 effects: Effects | None = None, background: np.ndarray | None = None,
                 style: RenderStyle | None = None, walls=None, obstacles=None) -> None:
        if view not in ("top", "slant"):
            raise ValueError(f"view: {view!r} is not 'top' or 'slant'")
        self.view = view
        self.effects = effects or Effects()
        e = self.effects
        style = style or RenderStyle()
        if e.shake_px > 0:  # the shake replaces the jitter (both are the camera moving)
            style = replace(style, jitter_px=0.0)
        if view == "slant":  # less head-like clutter on a floor seen at a slant
            style = replace(style, clutter_per_person=0.15)
        super().__init__(motion, width, height, seed=seed, background=background, style=style,
                         walls=walls if view == "top" else None,
                         obstacles=obstacles if view == "top" else None)
        rng = np.random.default_rng([seed, 0xFA417])
        n, f = motion.people, motion.frames
        self.sizes = (np.broadcast_to(motion.size, (f, n)).copy() if sizes is None
                      else np.asarray(sizes, np.float64))
        if self.sizes.shape != (f, n):
            raise ValueError(f"sizes: {self.sizes.shape}, expected {(f, n)}")
        if e.uniform:
            team = rng.integers(0, 2, n)
            colours = _TEAMS[rng.choice(len(_TEAMS), 2, replace=False)]
            self._cloth = (colours[team] + rng.normal(0, 5, (n, 3))).clip(0, 255)
            self.appearance_class = team.astype(np.int64)
        self._legs = (_LEGS[rng.integers(0, len(_LEGS), n)] + rng.normal(0, 5, (n, 3))).clip(0, 255)
        self._height = rng.uniform(2.5, 2.9, n)  # image height of a person / shoulder width
        # the camera: shake (translation + rotation, smooth), flicker and exposure steps
        t = np.arange(f)
        self._shake = np.zeros((f, 3))
        if e.shake_px > 0 and f:
            walk = np.cumsum(rng.normal(0, 1, (f, 3)), axis=0)
            walk -= np.linspace(0, 1, f)[:, None] * walk[-1:]
            if f >= 5:
                walk = cv2.GaussianBlur(walk, (1, 5), 0)
            walk /= np.maximum(walk.std(axis=0, keepdims=True), 1e-9)
            self._shake = walk * np.array([e.shake_px, e.shake_px, e.shake_px / 10.0])
        self._exposure = np.ones(f)
        if e.flicker > 0 and f:
            beat = rng.uniform(0.05, 0.2)  # cycles per frame of the mains flicker's alias
            steps = np.cumsum(rng.uniform(size=f) < 1 / 40.0)  # a new exposure now and then
            level = rng.uniform(-3 * e.flicker, 3 * e.flicker, steps[-1] + 1)[steps]
            lag = cv2.GaussianBlur(level.reshape(1, -1), (7, 1), 0).ravel() if f >= 7 else level
            self._exposure = 1.0 + e.flicker * np.sin(2 * np.pi * beat * t) + lag
        self._occluders = self._place_occluders(rng, e.occluders)

    # ------------------------------------------------------------------ truth

    def _camera(self, frame: int) -> np.ndarray:
        """The ``(2, 3)`` affine map of the camera's shake (or jitter) at ``frame``."""
        if self.effects.shake_px > 0:
            dx, dy, deg = self._shake[frame]
            m = cv2.getRotationMatrix2D((self.width / 2, self.height / 2), float(deg), 1.0)
            m[:, 2] += (dx, dy)
            return m
        dx, dy = self.jitter[frame]
        return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])

    def heads(self, frame: int) -> np.ndarray:
        """``(N, 2)`` where each head is drawn at ``frame``, before the camera moves."""
        pos = self.motion.pos[frame]
        if self.view == "top":
            return pos
        s = self.sizes[frame]
        bob = 0.03 * s * np.abs(np.sin(np.pi * 1.8 * frame / self.motion.fps + self._phase))
        return np.stack([pos[:, 0], pos[:, 1] - (self._height - 0.25) * s - bob], axis=1)

    def truth(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """``(points (N, 2), sizes (N,))`` of the ground truth at ``frame``: the heads
        where they appear in the video (the camera's motion included), shoulder widths."""
        p = self.heads(frame)
        m = self._camera(frame)
        return p @ m[:, :2].T + m[:, 2], self.sizes[frame]

    # ------------------------------------------------------------------ drawing

    def render(self, frame: int) -> np.ndarray:
        img = self.background.copy()
        e = self.effects
        if e.blur > 0 and self.motion.frames > 1:
            layers = [self._people(img.copy(), frame + d) for d in (-e.blur / 2, 0.0, e.blur / 2)]
            img = sum(layers) / 3.0
        else:
            img = self._people(img, float(frame))
        self._draw_occluders(img)
        self._light(img, frame)
        img *= self._exposure[frame]
        img = cv2.warpAffine(img, self._camera(frame), (self.width, self.height),
                             flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        noise = self._noise_bank[frame % len(self._noise_bank)]
        sh = (frame * 7919) % self.height, (frame * 104729) % self.width
        img += np.roll(noise, sh, axis=(0, 1))
        return np.clip(img, 0, 255).astype(np.uint8)

    def _at(self, t: float) -> tuple[np.ndarray, np.ndarray, int]:
        """Positions and sizes at (fractional) time ``t`` frames, and the nearest frame."""
        f = self.motion.frames
        t = min(max(t, 0.0), f - 1.0)
        f0 = int(np.floor(t))
        f1 = min(f0 + 1, f - 1)
        a = t - f0
        p0, p1 = self.motion.pos[f0], self.motion.pos[f1]
        pos = np.where(np.isfinite(p1), (1 - a) * p0 + a * p1, p0)
        size = (1 - a) * self.sizes[f0] + a * self.sizes[f1]
        return pos, size, int(round(t))

    def _people(self, img: np.ndarray, t: float) -> np.ndarray:
        pos, size, frame = self._at(t)
        margin = 3.0 * size
        live = np.flatnonzero(
            np.isfinite(pos[:, 0]) & (pos[:, 0] > -margin) & (pos[:, 0] < self.width + margin)
            & (pos[:, 1] > -margin) & (pos[:, 1] < self.height + 3 * margin))
        if self.view == "top":
            self._draw_shadows(img, pos, live)
            self._draw_people(img, frame, pos, live)
            return img
        live = live[np.argsort(pos[live, 1], kind="stable")]  # far (up) first: near hides far
        self._draw_feet_shadows(img, pos, size, live)
        phase = 2 * np.pi * 1.8 * t / self.motion.fps + self._phase
        heading = self._heading[frame]
        for i in live:
            self._draw_standing(img, pos[i], size[i], i, phase[i], heading[i])
        return img

    def _draw_feet_shadows(self, img, pos, size, live) -> None:
        mask = np.zeros(img.shape[:2], np.float32)
        for i in live:
            c = (int(pos[i, 0] * _ONE), int(pos[i, 1] * _ONE))
            ax = (int(0.45 * size[i] * _ONE), int(0.16 * size[i] * _ONE))
            cv2.ellipse(mask, c, ax, 0.0, 0, 360, 1.0, -1, cv2.LINE_AA, _SHIFT)
        if live.size:
            mask = cv2.GaussianBlur(mask, (0, 0), 1.2)
            img *= (1.0 - 0.4 * mask)[..., None]

    def _draw_standing(self, img, feet, s: float, i: int, phase: float, heading: float) -> None:
        """One person standing at ``feet``: legs, torso, arms, shoulders, head."""
        x, y = float(feet[0]), float(feet[1])
        h = self._height[i] * s
        top = y - h
        hip_y = y - 0.42 * h
        swing = 0.16 * s * np.sin(phase) * (0.5 + 0.5 * abs(np.cos(heading)))
        legs = self._legs[i].tolist()
        lw = max(1, int(round(0.2 * s)))
        for side in (-1.0, 1.0):
            p0 = (int((x + side * 0.14 * s) * _ONE), int(hip_y * _ONE))
            p1 = (int((x + side * 0.14 * s + side * swing) * _ONE), int((y - 0.02 * s) * _ONE))
            cv2.line(img, p0, p1, legs, lw, cv2.LINE_AA, _SHIFT)
        cloth = self._cloth[i].tolist()
        sh_y = top + 0.55 * s  # shoulders
        torso = np.array([[x - 0.48 * s, sh_y], [x + 0.48 * s, sh_y],
                          [x + 0.36 * s, hip_y + 0.05 * s], [x - 0.36 * s, hip_y + 0.05 * s]])
        cv2.fillConvexPoly(img, np.round(torso * _ONE).astype(np.int32), cloth, cv2.LINE_AA,
                           _SHIFT)
        cv2.ellipse(img, (int(x * _ONE), int(sh_y * _ONE)),
                    (int(0.5 * s * _ONE), int(0.16 * s * _ONE)), 0.0, 0, 360, cloth, -1,
                    cv2.LINE_AA, _SHIFT)
        dark = [0.7 * v for v in cloth]
        aw = max(1, int(round(0.12 * s)))
        for side in (-1.0, 1.0):  # arms swinging against the legs
            a0 = (int((x + side * 0.46 * s) * _ONE), int((sh_y + 0.05 * s) * _ONE))
            a1 = (int((x + side * 0.5 * s - side * swing * 0.6) * _ONE),
                  int((sh_y + 0.75 * s) * _ONE))
            cv2.line(img, a0, a1, dark, aw, cv2.LINE_AA, _SHIFT)
        if self._bag[i]:
            bx = x + 0.3 * s * (1 if np.cos(heading) >= 0 else -1)
            cv2.ellipse(img, (int(bx * _ONE), int((sh_y + 0.45 * s) * _ONE)),
                        (int(0.2 * s * _ONE), int(0.28 * s * _ONE)), 0.0, 0, 360,
                        self._bag_col[i].tolist(), -1, cv2.LINE_AA, _SHIFT)
        hr = 0.5 * self._head[i] * s * 1.05
        hc = (int(x * _ONE), int((top + 0.25 * s) * _ONE))
        skin = [95.0, 130.0, 175.0] if (i % 3) else [60.0, 85.0, 120.0]
        cv2.circle(img, hc, max(1, int(hr * _ONE)), skin, -1, cv2.LINE_AA, _SHIFT)
        # hair on the back and top of the head (the face shows when walking down)
        start = 180 if np.sin(heading) > 0 else 120
        cv2.ellipse(img, hc, (max(1, int(hr * _ONE)), max(1, int(hr * _ONE))), 0.0, start,
                    360, self._hair[i].tolist(), -1, cv2.LINE_AA, _SHIFT)

    def _place_occluders(self, rng: np.random.Generator, count: int) -> list[tuple]:
        """``count`` pillars (full height) and signs (upper third), in image pixels."""
        out = []
        s = float(np.median(self.sizes[np.isfinite(self.sizes)])) if self.sizes.size else 12.0
        for k in range(count):
            if k % 2 == 0:  # a pillar
                w = s * rng.uniform(1.2, 2.2)
                x = rng.uniform(0.1, 0.9) * self.width
                out.append(("pillar", x - w / 2, 0.0, x + w / 2, float(self.height),
                            rng.uniform(70, 150, 3).tolist()))
            else:  # a sign hanging from the ceiling
                w, h = s * rng.uniform(3, 6), s * rng.uniform(1.2, 2.0)
                x, y = rng.uniform(0.1, 0.9) * self.width, rng.uniform(0.1, 0.5) * self.height
                out.append(("sign", x - w / 2, y - h / 2, x + w / 2, y + h / 2,
                            rng.uniform(20, 230, 3).tolist()))
        return out

    def _draw_occluders(self, img: np.ndarray) -> None:
        for kind, x0, y0, x1, y1, col in self._occluders:
            p0, p1 = (int(x0 * _ONE), int(y0 * _ONE)), (int(x1 * _ONE), int(y1 * _ONE))
            cv2.rectangle(img, p0, p1, col, -1, cv2.LINE_AA, _SHIFT)
            edge = [min(255.0, v + 40) for v in col]
            cv2.rectangle(img, p0, p1, edge, 1, cv2.LINE_AA, _SHIFT)
            if kind == "sign":  # a pictogram or text line on it
                cy = int(0.5 * (y0 + y1) * _ONE)
                cv2.line(img, (int((x0 + 0.2 * (x1 - x0)) * _ONE), cy),
                         (int((x1 - 0.2 * (x1 - x0)) * _ONE), cy),
                         [255.0 - v for v in col], 2, cv2.LINE_AA, _SHIFT)
