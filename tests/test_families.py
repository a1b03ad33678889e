"""Scene families: another way of drawing people, cameras and codecs, split into a tuning
half and a report half that never share a seed."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from crowdtrack.cli import main
from crowdtrack.io.tables import read_ground_truth, read_seeds
from crowdtrack.scenes.families import FAMILIES, REPORT_SEED_OFFSET, perspective, stop_and_go
from crowdtrack.scenes.motion import Motion
from crowdtrack.scenes.names import FAMILY_NAMES


def _walkers(frames=50, n=3, speed=2.0):
    pos = np.zeros((frames, n, 2))
    pos[..., 0] = 100 + speed * np.arange(frames)[:, None]
    pos[..., 1] = 100 + 40 * np.arange(n)[None, :]
    return Motion(pos=pos, ids=np.arange(1, n + 1), size=np.full(n, 12.0),
                  group=np.full(n, -1), fps=25.0)


def test_the_names_and_the_split_agree_and_every_difficulty_is_reported():
    assert {n: f.split for n, f in FAMILIES.items()} == FAMILY_NAMES
    report = [f for f in FAMILIES.values() if f.split == "report"]
    assert any(f.view == "slant" and f.sizes[0] <= 8.5 and f.sizes[1] >= 29 for f in report)
    assert any(f.effects.blur for f in report) and any(f.effects.flicker for f in report)
    assert any(f.effects.shake_px for f in report) and any(f.effects.uniform for f in report)
    assert any(f.effects.occluders for f in report) and any(f.stop_go for f in report)
    assert any(f.codec == "h264" for f in report) and any(f.sizes[1] <= 8 for f in report)
    assert {f.base for f in report} >= {"crossing", "stadium"}
    tune = {f.seed(s) for f in FAMILIES.values() if f.split == "tune" for s in range(100)}
    rep = {f.seed(s) for f in report for s in range(100)}
    assert not tune & rep and min(rep) == REPORT_SEED_OFFSET


def test_perspective_makes_people_larger_towards_the_bottom():
    m = _walkers()
    m = Motion(pos=np.stack([np.full((2, 2), 960.0), np.array([[0.0, 1080.0]] * 2).T],
                            axis=-1).transpose(1, 0, 2),
               ids=np.arange(1, 3), size=np.full(2, 12.0), group=np.full(2, -1), fps=25.0)
    seen, sizes = perspective(m, (1920, 1080), (1280, 720), depth=3.75)
    assert seen.pos[0, 0] == pytest.approx([640.0, 0.0], abs=1e-3)
    assert seen.pos[0, 1] == pytest.approx([640.0, 720.0], abs=1e-3)
    assert sizes[0, 0] == pytest.approx(8.0, rel=1e-3)  # top: 12 px x 1280 / 1920
    assert sizes[0, 1] == pytest.approx(30.0, rel=1e-3)  # bottom: 3.75 times that


def test_stop_and_go_slows_people_down_along_their_own_paths():
    m = _walkers(frames=200, speed=2.0)
    w = stop_and_go(m, 0.9, period_s=2.0, wavelength_px=400.0)
    steps = np.hypot(*np.diff(w.pos, axis=0).transpose(2, 0, 1))
    assert steps.min() < 0.5 and steps.max() <= 2.0 + 1e-9  # nearly stopped, never faster
    assert np.allclose(w.pos[..., 1], m.pos[..., 1])  # on the same path
    assert (np.diff(w.pos[..., 0], axis=0) >= -1e-9).all()  # never backwards


@pytest.mark.slow
def test_a_slant_family_scene_has_heads_as_truth_and_refuses_recipe_options(tmp_path):
    out = tmp_path / "s"
    assert main(["synth", "counterflow-pillars", "--frames", "3", "--out", str(out)]) == 0
    meta = json.loads((out / "scene.json").read_text())
    assert meta["kind"] == "family" and meta["split"] == "report" and meta["view"] == "slant"
    assert meta["seed"] == REPORT_SEED_OFFSET
    gt, seeds = read_ground_truth(out / "gt.csv"), read_seeds(out / "seeds.csv")
    assert set(gt.frame.tolist()) == {0, 1, 2} and len(seeds) > 300
    # sizes grow towards the bottom of the image (perspective)
    first = gt.frame == 0
    top = gt.wh[first & (gt.xy[:, 1] < 240), 0]
    bottom = gt.wh[first & (gt.xy[:, 1] > 480), 0]
    if bottom.size:
        assert np.median(bottom) > 1.5 * np.median(top)
    # the H.264 video decodes, frame for frame
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 3
    assert main(["synth", "counterflow-pillars", "--people", "10", "--out", str(out)]) == 2
