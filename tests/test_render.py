"""The renderer and the scene writer: ground truth where people appear, same seed same bytes."""

from __future__ import annotations

import hashlib

import cv2
import numpy as np
import pytest

from crowdtrack.io.tables import read_ground_truth, read_seeds
from crowdtrack.scenes.motion import Motion
from crowdtrack.scenes.render import Renderer, RenderStyle
from crowdtrack.scenes.scene import find_scene, write_scene


def _walkers(frames=20, n=30, width=320, height=240, seed=0) -> Motion:
    rng = np.random.default_rng(seed)
    start = np.stack([rng.uniform(20, width - 20, n), rng.uniform(20, height - 20, n)], axis=1)
    vel = rng.normal(0, 0.8, (n, 2))
    pos = start[None] + vel[None] * np.arange(frames)[:, None, None]
    pos[: frames // 2, -3:] = np.nan  # three people enter halfway
    return Motion(pos=pos, ids=np.arange(1, n + 1) * 10, size=rng.uniform(12, 16, n),
                  group=np.full(n, -1), fps=25.0)


def _digest(directory) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.iterdir())
    }


def test_same_seed_same_bytes_other_seed_other_video(tmp_path):
    m = _walkers()
    a = write_scene(m, tmp_path / "a", width=320, height=240, seed=7, meta={"scene": "t"})
    write_scene(m, tmp_path / "b", width=320, height=240, seed=7, meta={"scene": "t"})
    write_scene(m, tmp_path / "c", width=320, height=240, seed=8, meta={"scene": "t"})
    da, db, dc = (_digest(tmp_path / k) for k in "abc")
    assert set(da) == {"video.mp4", "gt.csv", "seeds.csv", "scene.json"}
    assert da == db
    assert da["video.mp4"] != dc["video.mp4"]
    assert a["frames"] == 20 and a["people"] == 30 and a["seeded"] == 27


def test_ground_truth_and_seeds_follow_the_contract(tmp_path):
    m = _walkers(frames=30)
    write_scene(m, tmp_path, width=320, height=240, seed=1, meta={"scene": "t"})
    files = find_scene(tmp_path)
    gt, seeds = read_ground_truth(files.gt), read_seeds(files.seeds)
    inside = (gt.xy[:, 0] >= 0) & (gt.xy[:, 0] < 320) & (gt.xy[:, 1] >= 0) & (gt.xy[:, 1] < 240)
    assert inside.all()
    np.testing.assert_array_equal(np.sort(seeds.ids), np.sort(gt.ids[gt.frame == 0]))
    late = gt.ids[gt.frame == 29]
    assert {280, 290, 300} <= set(late.tolist())  # entered later, still in the ground truth
    assert not {280, 290, 300} & set(seeds.ids.tolist())
    cap = cv2.VideoCapture(str(files.video))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 30


def test_ground_truth_is_where_people_appear_despite_jitter():
    """The drawn body's centre of mass is within a pixel of its ground-truth point."""
    m = _walkers(frames=6, n=12)
    quiet = RenderStyle(noise_sigma=0.0, gain_amplitude=0.0, cloud_strength=0.0, jitter_px=1.5)
    r = Renderer(m, 320, 240, seed=3, style=quiet)
    empty = Motion(pos=np.full_like(m.pos, np.nan), ids=m.ids, size=m.size, group=m.group,
                   fps=m.fps)
    r0 = Renderer(empty, 320, 240, seed=3, style=quiet)  # same background, same jitter
    np.testing.assert_allclose(r.jitter, r0.jitter)
    assert np.abs(r.jitter).max() > 0.5
    errors = []
    for f in range(m.frames):
        diff = np.abs(r.render(f).astype(float) - r0.render(f).astype(float)).sum(axis=2)
        for i in np.flatnonzero(np.isfinite(m.pos[f, :, 0])):
            gx, gy = m.pos[f, i] + r.jitter[f]
            rad = 0.3 * m.size[i]
            yy, xx = np.mgrid[0:240, 0:320]
            near = (xx - gx) ** 2 + (yy - gy) ** 2 <= rad**2
            w = diff * near
            if w.sum() == 0 or not (rad < gx < 320 - rad and rad < gy < 240 - rad):
                continue
            cx, cy = (w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()
            errors.append(np.hypot(cx - gx, cy - gy))
    assert len(errors) > 30
    assert np.median(errors) < 0.5 and max(errors) < 1.5


@pytest.mark.parametrize("size", [(320, 240), (200, 160)])
def test_real_background_is_used_and_resized(size):
    m = _walkers(frames=2)
    bg = np.full((240, 320, 3), 77, np.uint8)
    r = Renderer(m, *size, seed=0, background=bg)
    assert r.background.shape == (size[1], size[0], 3)
    assert np.allclose(r.background, 77)
