"""Optical flow for first moves, and windows cut at each target's own scale."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from drawn import people_frame

from crowdtrack.io.tables import Seeds
from crowdtrack.tracking.candidates import candidates, linear_cost_map, select_candidates
from crowdtrack.tracking.config import TrackerConfig
from crowdtrack.tracking.flow import FlowMoves
from crowdtrack.tracking.patches import Cut, extract_patches, scaled_patches
from crowdtrack.tracking.tracker import Tracker

SIZE = 12.0


def _texture(shape=(120, 160), seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), 2.0)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    img[:, 110:] = 128  # a flat strip: no texture to follow
    return img.astype(np.uint8)


def test_flow_measures_moves_and_rejects_what_it_cannot_see():
    a = _texture()
    b = cv2.warpAffine(a, np.float32([[1, 0, 3], [0, 1, -2]]), (a.shape[1], a.shape[0]),
                       borderMode=cv2.BORDER_REFLECT)
    b[:, 110:] = 128
    pos = np.array([[40.0, 50.0], [70.0, 60.0], [135.0, 60.0], [-20.0, 10.0]])
    flow = FlowMoves(SIZE)
    move, ok = flow.moves(a, pos)  # the first frame: nothing to compare with
    assert not ok.any() and not move.any()
    move, ok = flow.moves(b, pos)
    assert ok.tolist() == [True, True, False, False]  # flat strip, outside the image
    np.testing.assert_allclose(move[:2], [[3, -2], [3, -2]], atol=0.15)
    assert not move[2:].any()
    _, ok = flow.moves(a, pos, which=np.array([False, True, True, True]))
    assert ok.tolist() == [False, True, False, False]  # only the targets asked for
    _, ok = flow.moves(b, pos, origin=(5, 0))  # another crop: no last frame of it
    assert not ok.any()


@pytest.mark.parametrize("flow", ["off", "first"])
def test_a_fast_first_move_is_found_with_flow(flow):
    """Two people walking 10 px a frame (0.83 sizes, near the search window's edge) from
    their seeds: constant velocity knows nothing of the first move, its response is low,
    the move does not teach the velocity and the tracks stay behind; the flow centres the
    first window on them."""
    f, v = 12, 10.0
    x = 40 + v * np.arange(f)
    truth = np.stack([np.stack([x, np.full(f, 80.0)], 1),
                      np.stack([x, np.full(f, 80.0 + 1.2 * SIZE)], 1)], 1)
    cfg = TrackerConfig.model_validate({"motion": {"flow": flow},
                                        "detector": {"enabled": False}})
    tracker = Tracker(Seeds(ids=np.arange(2), xy=truth[0], wh=np.full((2, 2), SIZE)),
                      people_frame(truth[0], (160, 240), size=SIZE), cfg)
    err = [np.abs(tracker.step(people_frame(truth[k], (160, 240), size=SIZE, seed=k)).xy
                  - truth[k]).max() for k in range(1, f)]
    if flow == "first":
        assert max(err) < 1.0
    else:
        assert max(err) > 2 * SIZE  # what the flow is for


def test_scaled_patches_at_step_one_are_the_pixels_and_sample_a_ramp_exactly():
    rng = np.random.default_rng(1)
    img = rng.random((60, 80, 3)).astype(np.float32)
    centres = rng.uniform(-5, 85, (40, 2))
    np.testing.assert_array_equal(scaled_patches(img, centres, 16, np.ones(40)),
                                  extract_patches(img, centres, 16))
    # a linear ramp is interpolated exactly, also from the half-resolution level
    yy, xx = np.mgrid[0:200, 0:240].astype(np.float32)
    ramp = np.stack([xx, yy, xx + yy], axis=-1)
    c = np.array([[120.0, 100.0], [100.0, 90.0], [130.0, 110.0]])
    step = np.array([0.5, 1.5, 2.5])
    got = scaled_patches(ramp, c, 16, step)
    g = np.arange(16) - 8
    for k in range(3):
        np.testing.assert_allclose(got[k, 0, :, 0], c[k, 0] + step[k] * g, atol=0.05)
        np.testing.assert_allclose(got[k, :, 0, 1], c[k, 1] + step[k] * g, atol=0.05)
    # Cut with steps cuts the same patches
    np.testing.assert_array_equal(Cut(ramp, c, 16, step)[slice(None)], got)
    with pytest.raises(ValueError, match="step has shape"):
        Cut(ramp, c, 16, np.ones(2))


def test_scaled_patches_of_a_crop_are_the_full_image_s_bit_for_bit():
    """A tile's crop starts at an even pixel of the frame: the windows it samples at
    scale, shifted by the crop's origin, are the frame's, whichever way OpenCV rounds
    (OpenCV 5's remap interpolates with the float fractions themselves). More windows
    than one remap call takes (32,767 rows) are sampled block by block."""
    rng = np.random.default_rng(4)
    img = rng.random((300, 420, 3)).astype(np.float32)
    x0, y0 = 134, 88
    crop = np.ascontiguousarray(img[y0:, x0:])
    n, window = 1100, 32  # 35,200 rows of coordinates
    # every window inside the crop (at most 2.6 x 16 px from its centre)
    centres = np.column_stack([rng.uniform(180, 370, n), rng.uniform(135, 250, n)])
    step = rng.uniform(0.6, 2.6, n)
    full = scaled_patches(img, centres, window, step)
    shifted = scaled_patches(crop, centres - [x0, y0], window, step)
    np.testing.assert_array_equal(shifted, full)
    np.testing.assert_array_equal(full[-7:], scaled_patches(img, centres[-7:], window,
                                                            step[-7:]))


def test_candidates_of_scaled_windows_are_in_image_pixels():
    rng = np.random.default_rng(2)
    n, w = 6, 24
    response = rng.random((n, w, w)).astype(np.float32)
    origin = rng.integers(50, 100, (n, 2))
    step = np.array([0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    radius = np.full(n, 12.0)  # px
    for speedup in (True, False):
        cand = candidates(response, origin, origin.astype(float), None, radius, motion=None,
                          neighbourhood=None, stride=2, speedup=speedup, extrema=3,
                          samples_step=2, step=step)
        target = cand.block_of
        np.testing.assert_allclose(cand.pos, origin[target] + (cand.offset - w // 2)
                                   * step[target, None])
        inside = np.abs(cand.pos - origin[target]).max(axis=1)
        assert (inside <= np.maximum(radius[target], step[target]) + 1e-9).all()
    # the compiled speed-up and the cost map's give the same candidates at every step
    ref = select_candidates(linear_cost_map(response, origin, origin.astype(float), None,
                                            motion=None, neighbourhood=None, step=step),
                            response, origin, radius, stride=2, speedup=True, extrema=3,
                            samples_step=2, step=step)
    fast = candidates(response, origin, origin.astype(float), None, radius, motion=None,
                      neighbourhood=None, stride=2, speedup=True, extrema=3, samples_step=2,
                      step=step)
    np.testing.assert_array_equal(fast.sizes, ref.sizes)
    np.testing.assert_allclose(fast.pos, ref.pos)


def test_window_steps_follow_each_target_size_in_quarter_octaves():
    cfg = TrackerConfig.model_validate({"appearance": {"scale": True},
                                        "detector": {"enabled": False}})
    seeds = Seeds(ids=np.arange(3), xy=np.array([[40.0, 40.0], [80.0, 40.0], [120.0, 40.0]]),
                  wh=np.full((3, 2), SIZE))
    tracker = Tracker(seeds, people_frame(seeds.xy, (100, 160), size=SIZE), cfg)
    assert tracker.steps(np.full((3, 2), SIZE * 1.05)) is None  # within 9 %: 1 px
    step = tracker.steps(np.array([[6.0, 6.0], [12.0, 12.0], [24.0, 48.0], [100.0, 100.0]]))
    np.testing.assert_allclose(step, [0.5, 1.0, 2.0 ** 1.5, 3.0])


def test_anchor_moves_the_windows_down_by_whole_pixels():
    cfg = TrackerConfig.model_validate({"appearance": {"anchor": 0.3},
                                        "detector": {"enabled": False}})
    seeds = Seeds(ids=np.arange(2), xy=np.array([[40.0, 40.0], [80.0, 40.0]]),
                  wh=np.full((2, 2), SIZE))
    tracker = Tracker(seeds, people_frame(seeds.xy, (100, 160), size=SIZE), cfg)
    pos = np.array([[10.2, 20.7], [30.0, 40.0]])
    np.testing.assert_array_equal(tracker.at(pos, np.array([[12.0, 12.0], [20.0, 30.0]])),
                                  [[10.2, 24.7], [30.0, 48.0]])  # rint(0.3 x size)


def test_auto_anchor_is_chosen_from_the_seeds_perspective():
    from crowdtrack.tracking.camera import AUTO_ANCHOR, size_gradient, window_anchor

    auto = TrackerConfig()
    rng = np.random.default_rng(3)
    xy = rng.uniform([0, 0], [1280, 720], (200, 2))
    flat = np.full((200, 2), 14.0) + rng.normal(0, 0.5, (200, 1))  # seen from above
    near = (10.0 + 16.0 * xy[:, 1] / 720)[:, None] * np.ones((1, 2))  # 10 -> 26 px down
    assert abs(size_gradient(xy, flat, 720)) < 0.05
    assert size_gradient(xy, near, 720) > 0.5  # 16 px over a median of ~18
    assert window_anchor(auto, xy, flat, 720) == 0.0
    assert window_anchor(auto, xy, near, 720) == AUTO_ANCHOR
    bodies = near * np.array([1.0, 2.5])  # tall boxes: their centre is the body's middle
    assert window_anchor(auto, xy, bodies, 720) == 0.0
    assert window_anchor(auto, xy[:1], near[:1], 720) == 0.0  # one seed says nothing
    fixed = TrackerConfig.model_validate({"appearance": {"anchor": 0.1}})
    assert window_anchor(fixed, xy, flat, 720) == 0.1
