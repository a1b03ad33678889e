"""Scene families the tracker was not tuned on, split into a tuning half and a report
half (docs/SCENES.md, "Families"; docs/TRACKER.md reports on the report half only).

A family is a recipe: a motion source (the crowd simulator's presets, optionally under
stop-and-go waves), a camera (seen from above, or at a slant with a perspective size
gradient), a way of drawing people (:class:`crowdtrack.scenes.bodies.FamilyRenderer`),
what the camera and the place add (:class:`crowdtrack.scenes.bodies.Effects`) and a
codec at a camera-like bitrate. ``crowdtrack synth FAMILY --out DIR`` writes one like
any other scene.

**The split.** Tuning (``split="tune"``) and report (``"report"``) families differ in
their recipes (each difficulty appears in the report half, combined differently and
on other base scenes) and in their seeds: a report family adds
:data:`REPORT_SEED_OFFSET` to the seed asked for, so no report scene is ever the
scene a setting was tried on.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from crowdtrack.scenes.bodies import Effects
from crowdtrack.scenes.motion import Motion

__all__ = ["FAMILIES", "REPORT_SEED_OFFSET", "Family", "family_motion", "perspective",
           "stop_and_go"]

REPORT_SEED_OFFSET = 1000
"""Added to the seed of every report family: their scenes never share a seed with a
tuning scene."""


@dataclass(frozen=True)
class Family:
    """One family of scenes.

    Attributes:
        name: the scene name (``crowdtrack synth NAME``).
        split: ``"tune"`` or ``"report"``.
        about: one line for the docs.
        base: the simulator preset whose crowd walks the floor.
        view: ``"top"`` or ``"slant"``.
        size: the video, ``(width, height)`` px.
        ground: the simulated floor, ``(width, height)`` px at ``ground_target`` px a
            person (slant: the camera sees a trapezoid of it, wide far away).
        ground_target: a person's shoulder width on the simulated floor, px.
        people: people on the floor at once (None: the preset's default).
        depth: slant: how many times larger people appear at the bottom row than at the
            top (whose size is ``ground_target`` scaled by ``size[0] / ground[0]``).
        effects: what the camera and the place add.
        stop_go: stop-and-go waves: the share of walking speed a wave takes away (0: none).
        codec: ``"mp4v"`` (OpenCV's MPEG-4 Part 2), ``"mpeg4"`` or ``"h264"`` (PyAV, at
            ``bitrate``).
        bitrate: bits per second for ``mpeg4``/``h264``.
    """

    name: str
    split: str
    about: str
    base: str
    view: str = "slant"
    size: tuple[int, int] = (1280, 720)
    ground: tuple[int, int] | None = None
    ground_target: float = 12.0
    people: int | None = None
    depth: float = 2.5
    effects: Effects = field(default_factory=Effects)
    stop_go: float = 0.0
    codec: str = "h264"
    bitrate: int = 3_000_000

    @property
    def sizes(self) -> tuple[float, float]:
        """A typical person's shoulder width at the video's top and bottom rows, px."""
        top = self.ground_target * self.size[0] / (self.ground or self.size)[0]
        return (top, top * self.depth) if self.view == "slant" else (top, top)

    def seed(self, seed: int) -> int:
        """The seed a scene of this family is made with when ``seed`` is asked for."""
        return seed + (REPORT_SEED_OFFSET if self.split == "report" else 0)


FAMILIES: dict[str, Family] = {f.name: f for f in (
    # ---------------------------------------------------------------- tuning half
    Family("slant-concourse", "tune", "concourse crowd seen at a slant, 10 to 26 px, H.264 "
           "at 3 Mbit/s", "concourse", ground=(1280, 720), ground_target=10.0, people=500,
           depth=2.6),
    Family("blur-marathon", "tune", "marathon from above with motion blur (exposure 0.8), "
           "MPEG-4 at 2 Mbit/s", "marathon", view="top", ground=(1280, 720),
           ground_target=14.0, effects=Effects(blur=0.8), codec="mpeg4", bitrate=2_000_000),
    Family("uniform-stadium", "tune", "stadium from above, everyone in two team colours, "
           "1920x1080", "stadium", view="top", size=(1920, 1080), ground=(1920, 1080),
           effects=Effects(uniform=True), bitrate=6_000_000),
    Family("shake-crossing", "tune", "counter-flow from above, camera shake 2.5 px and "
           "flicker", "crossing", view="top", ground=(1280, 720), ground_target=14.0,
           effects=Effects(shake_px=2.5, flicker=0.06)),
    Family("pillars-concourse", "tune", "concourse from above, 5 pillars and signs in front, "
           "H.264 at 3 Mbit/s", "concourse", view="top", ground=(1280, 720),
           ground_target=12.0, effects=Effects(occluders=5)),
    Family("stopgo-crossing", "tune", "counter-flow from above in stop-and-go waves, "
           "auto-exposure flicker", "crossing", view="top", ground=(1280, 720),
           ground_target=14.0, stop_go=0.8, effects=Effects(flicker=0.04)),
    Family("small-marathon", "tune", "marathon from above with people 9 px small, H.264 at "
           "2 Mbit/s", "marathon", view="top", ground=(1280, 720), ground_target=9.0,
           bitrate=2_000_000),
    Family("slant-marathon", "tune", "marathon crowd seen at a slant with a deep "
           "perspective, 8 to 28 px, H.264 at 2.5 Mbit/s", "marathon", ground=(1280, 720),
           ground_target=11.0, people=700, depth=3.5, bitrate=2_500_000),
    # ---------------------------------------------------------------- report half
    Family("slant-stadium", "report", "stadium crowd seen at a slant, perspective 8 to 30 px, "
           "H.264 at 2 Mbit/s", "stadium", ground=(1920, 1080), ground_target=12.0,
           depth=3.75, bitrate=2_000_000),
    Family("counterflow-pillars", "report", "two opposite streams at a slant (the paper's "
           "sequence 9), pillars and signs in front, 10 to 24 px", "crossing",
           ground=(1280, 720), ground_target=10.0, people=600, depth=2.4,
           effects=Effects(occluders=6)),
    Family("stopgo-marathon", "report", "marathon from above in stop-and-go waves, flicker "
           "and auto-exposure, MPEG-4 at 1.5 Mbit/s", "marathon", view="top",
           ground=(1280, 720), ground_target=14.0, stop_go=0.85,
           effects=Effects(flicker=0.05), codec="mpeg4", bitrate=1_500_000),
    Family("tiny-concourse", "report", "concourse from above with people 8 px small, H.264 "
           "at 1.5 Mbit/s", "concourse", view="top", ground=(1280, 720), ground_target=8.0,
           people=900, bitrate=1_500_000),
    Family("uniform-blur-crossing", "report", "counter-flow from above in team colours, "
           "motion blur and camera shake", "crossing", view="top", ground=(1280, 720),
           ground_target=14.0, effects=Effects(uniform=True, blur=0.6, shake_px=1.5)),
)}


def perspective(motion: Motion, ground: tuple[int, int], size: tuple[int, int],
                depth: float) -> tuple[Motion, np.ndarray]:
    """The floor ``motion`` (``ground`` px) seen by a camera at a slant: where the feet
    appear in a ``size`` video, and each person's shoulder width per frame.

    The camera sees a trapezoid of the floor (a homography): its far edge (the video's
    top row) is the floor's whole width, its near edge (the bottom row) the middle
    ``1 / depth`` of it, so people appear ``depth`` times larger at the bottom than at
    the top. A person's size at a point is their floor size times the homography's
    scale across the view there (they stand upright: not foreshortened).

    Returns:
        ``(motion in video px, sizes (F, N) px)``.
    """
    import cv2

    (gw, gh), (w, h) = ground, size
    near = gw / depth
    src = np.float32([[0, 0], [gw, 0], [gw / 2 + near / 2, gh], [gw / 2 - near / 2, gh]])
    dst = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    hm = cv2.getPerspectiveTransform(src, dst)
    f, n, _ = motion.pos.shape
    p = motion.pos.reshape(-1, 2)
    ok = np.isfinite(p[:, 0])
    out = np.full_like(p, np.nan)
    out[ok] = cv2.perspectiveTransform(p[ok].reshape(-1, 1, 2), hm).reshape(-1, 2)
    # people stand upright: they scale as a floor segment across the view does (1 /
    # distance), not with the floor's foreshortening: |d(x', y') / dx|
    num = p @ hm[:2, :2].T + hm[:2, 2]
    den = hm[2, 0] * p[:, 0] + hm[2, 1] * p[:, 1] + hm[2, 2]
    col = (hm[:2, 0][None, :] * den[:, None] - hm[2, 0] * num) / den[:, None] ** 2
    scale = np.hypot(col[:, 0], col[:, 1]).reshape(f, n)
    sizes = np.where(ok.reshape(f, n), scale * motion.size[None, :], np.nan)
    typical = np.nanmedian(sizes, axis=0) if ok.any() else motion.size
    typical = np.where(np.isfinite(typical), typical, motion.size)
    seen = replace(motion, pos=out.reshape(f, n, 2), size=typical)
    return seen, np.where(np.isfinite(sizes), sizes, typical[None, :])


def stop_and_go(motion: Motion, amount: float, period_s: float = 6.0,
                wavelength_px: float = 600.0) -> Motion:
    """``motion`` under stop-and-go waves: each person's progress along their own path
    slows by up to ``amount`` (1: a full stop) as a wave passes, the waves travelling
    across the image (``wavelength_px`` apart, ``period_s`` s at a point), so neighbours
    stop and go together, as in a queue."""
    f, n, _ = motion.pos.shape
    if f < 2 or amount <= 0:
        return motion
    pos = motion.pos
    t = np.arange(f) / motion.fps
    x = np.nan_to_num(pos[..., 0], nan=0.0)
    rate = 1.0 - amount * 0.5 * (1.0 + np.sin(2 * np.pi * (t[:, None] / period_s
                                                          - x / wavelength_px)))
    # each person's own clock, from its first frame: its path is replayed at that rate
    present = np.isfinite(pos[..., 0])
    first = np.argmax(present, axis=0)
    clock = np.cumsum(np.where(present, rate, 0.0), axis=0)
    clock -= clock[first, np.arange(n)][None, :]
    clock = first[None, :] + np.maximum(clock, 0.0)
    lo = np.floor(clock).astype(np.int64).clip(0, f - 1)
    hi = (lo + 1).clip(0, f - 1)
    a = (clock - lo)[..., None]
    cols = np.arange(n)[None, :]
    p0, p1 = pos[lo, cols], pos[hi, cols]
    warped = np.where(np.isfinite(p1), (1 - a) * p0 + a * p1, p0)
    warped[~present] = np.nan  # who is there stays as the simulator has it
    return replace(motion, pos=warped)


def family_motion(family: Family, frames: int, seed: int) -> tuple[Motion, np.ndarray | None]:
    """The people of a ``family`` scene: ``(motion in video px, sizes (F, N) or None)``
    (feet for a slant view, heads from above otherwise)."""
    from crowdtrack.scenes.crowd import simulate

    gw, gh = family.ground or family.size
    motion = simulate(family.base, people=family.people, frames=frames, width=gw, height=gh,
                      target_size=family.ground_target, seed=family.seed(seed))
    if family.stop_go > 0:
        motion = stop_and_go(motion, family.stop_go)
    if family.view == "slant":
        return perspective(motion, (gw, gh), family.size, family.depth)
    if (gw, gh) != family.size:
        sx, sy = family.size[0] / gw, family.size[1] / gh
        motion = replace(motion, pos=motion.pos * np.array([sx, sy]),
                         size=motion.size * 0.5 * (sx + sy))
    return motion, None
