"""Invariants of the crowd simulator (crowdtrack.scenes.crowd) on every preset.

The ranges checked here are the ones stated in docs/SIMULATOR.md and in each preset
(``density_range``); speeds are frame-to-frame displacements converted to m/s.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scipy.spatial import cKDTree

from crowdtrack.errors import InputError
from crowdtrack.scenes.crowd import MIN_DISTANCE, PRESETS, layout, simulate
from crowdtrack.scenes.motion import Motion

# Full default size, fewer frames; the stadium (2,500 people) is marked slow.
RUNS = {
    "marathon": {"frames": 100},
    "crossing": {"frames": 100},
    "concourse": {"frames": 100},
    "stadium": {"frames": 40},
}
SLOW = {"stadium"}

SPEED_P99_FACTOR = 1.1  # 99 % of speeds <= 1.1 x the preset's speed_max
SPEED_CAP_FACTOR = 1.5  # no speed above 1.5 x speed_max
GROUP_P99_M = 2.5  # 99 % of member-to-centroid distances <= 2.5 m
GROUP_MAX_M = 5.0  # and never more than 5 m
COUNT_TOLERANCE = 0.15  # people in the image within +-15 % of the target


def _params():
    return [pytest.param(name, marks=pytest.mark.slow) if name in SLOW else name for name in RUNS]


@cache
def _run(name: str) -> Motion:
    return simulate(name, seed=3, **RUNS[name])


def _in_image(m: Motion, name: str) -> np.ndarray:
    p = PRESETS[name]
    x, y = m.pos[..., 0], m.pos[..., 1]
    return (x >= 0) & (x < p.width) & (y >= 0) & (y < p.height)


def _ppm(name: str) -> float:
    return layout(name).px_per_m


@pytest.mark.parametrize("name", _params())
def test_motion_shape_ids_sizes(name):
    m = _run(name)
    p = PRESETS[name]
    assert m.frames == RUNS[name]["frames"]
    assert m.fps == p.fps
    assert np.array_equal(m.ids, np.arange(1, m.people + 1))
    assert np.all(m.size >= 0.85 * p.target_size - 1e-9)
    assert np.all(m.size <= 1.15 * p.target_size + 1e-9)
    assert m.size.std() > 0.02 * p.target_size
    present = np.isfinite(m.pos[..., 0])
    assert np.array_equal(present, np.isfinite(m.pos[..., 1]))
    assert present.any(axis=0).all()
    # columns in order of first appearance
    first = np.argmax(present, axis=0)
    assert np.all(np.diff(first) >= 0)


@pytest.mark.parametrize("name", _params())
def test_no_two_people_too_close(name):
    m = _run(name)
    for f in range(m.frames):
        ok = np.isfinite(m.pos[f, :, 0])
        xy, s = m.pos[f, ok], m.size[ok]
        pairs = cKDTree(xy).query_pairs(MIN_DISTANCE * s.max(), output_type="ndarray")
        if len(pairs):
            d = np.hypot(*(xy[pairs[:, 0]] - xy[pairs[:, 1]]).T)
            limit = MIN_DISTANCE * (s[pairs[:, 0]] + s[pairs[:, 1]]) / 2
            assert np.all(d >= limit - 1e-6), f"frame {f}: {np.min(d / limit):.3f} of the minimum"


@pytest.mark.parametrize("name", _params())
def test_speeds_in_range(name):
    m = _run(name)
    p = PRESETS[name]
    step = np.diff(m.pos, axis=0)
    speed = np.hypot(step[..., 0], step[..., 1]) * m.fps / _ppm(name)
    speed = speed[np.isfinite(speed)]
    assert len(speed) > 1000
    assert np.percentile(speed, 99) <= SPEED_P99_FACTOR * p.speed_max
    assert speed.max() <= SPEED_CAP_FACTOR * p.speed_max
    assert np.median(speed) > 0.2  # a crowd that moves, even when dense


@pytest.mark.parametrize("name", _params())
def test_density_and_count(name):
    m = _run(name)
    p = PRESETS[name]
    lay = layout(name)
    region = lay.regions[p.density_region]
    area = region.area_in_image(lay.width_m, lay.height_m)
    inside = _in_image(m, name)
    dens = [
        region.contains(m.pos[f, inside[f]] / lay.px_per_m).sum() / area
        for f in range(0, m.frames, 5)
    ]
    lo, hi = p.density_range
    assert lo <= np.mean(dens) <= hi, f"density {np.mean(dens):.2f}/m² not in [{lo}, {hi}]"
    count = inside.sum(axis=1)
    assert abs(count[0] - p.people) <= COUNT_TOLERANCE * p.people  # frame 0 already full
    assert abs(count.mean() - p.people) <= COUNT_TOLERANCE * p.people


@pytest.mark.parametrize("name", _params())
def test_groups_stay_together(name):
    m = _run(name)
    p = PRESETS[name]
    labels, counts = np.unique(m.group[m.group >= 0], return_counts=True)
    assert counts.max(initial=0) <= 5
    if p.group_share == 0:
        assert len(labels) == 0
        return
    assert (counts >= 2).sum() >= 3
    ppm = _ppm(name)
    dists = []
    for lab in labels[counts >= 2]:
        pos = m.pos[:, m.group == lab]
        ok = np.isfinite(pos[..., 0])
        both = ok.sum(axis=1) >= 2
        pts = np.where(ok[..., None], pos, 0.0)[both]
        n = ok[both].sum(axis=1)[:, None]
        centroid = pts.sum(axis=1) / n
        d = np.hypot(*(pts - centroid[:, None]).transpose(2, 0, 1)) / ppm
        dists.append(d[ok[both]])
    dists = np.concatenate(dists)
    assert np.percentile(dists, 99) <= GROUP_P99_M
    assert dists.max() <= GROUP_MAX_M


@pytest.mark.parametrize("name", _params())
def test_people_enter_and_leave_outside_the_image(name):
    m = _run(name)
    p = PRESETS[name]
    present = np.isfinite(m.pos[..., 0])
    first = np.argmax(present, axis=0)
    last = m.frames - 1 - np.argmax(present[::-1], axis=0)
    # one contiguous presence per id: ids are never reused
    assert np.array_equal(present.sum(axis=0), last - first + 1)
    late, early = first > 0, last < m.frames - 1
    assert late.sum() >= 5 and early.sum() >= 5
    cols = np.arange(m.people)
    x0, y0 = m.pos[first[late], cols[late]].T
    assert not np.any((x0 >= 0) & (x0 < p.width) & (y0 >= 0) & (y0 < p.height))
    x1, y1 = m.pos[last[early], cols[early]].T
    assert not np.any((x1 >= 0) & (x1 < p.width) & (y1 >= 0) & (y1 < p.height))


@pytest.mark.parametrize("name", list(PRESETS))
def test_deterministic_in_seed(name):
    small = {"people": max(40, PRESETS[name].people // 8), "frames": 12}
    a = simulate(name, seed=5, **small)
    b = simulate(name, seed=5, **small)
    c = simulate(name, seed=6, **small)
    for field in ("pos", "ids", "size", "group"):
        assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True)
    assert a.pos.shape != c.pos.shape or not np.array_equal(a.pos, c.pos, equal_nan=True)


def test_other_fps_and_size():
    m = simulate(
        "crossing", people=120, frames=30, width=640, height=480, target_size=12, fps=10, seed=1
    )
    assert m.fps == 10.0 and m.frames == 30
    ppm = layout("crossing", width=640, height=480, target_size=12).px_per_m
    assert ppm == pytest.approx(24.0)
    step = np.diff(m.pos, axis=0)
    speed = np.hypot(step[..., 0], step[..., 1]) * m.fps / ppm
    speed = speed[np.isfinite(speed)]
    assert speed.max() <= SPEED_CAP_FACTOR * PRESETS["crossing"].speed_max
    assert np.median(speed) > 0.5
    assert np.all(np.abs(m.size / 12 - 1) <= 0.15 + 1e-9)


def test_layout_in_pixels():
    lay = layout("concourse")
    assert lay.px_per_m == pytest.approx(PRESETS["concourse"].target_size / 0.5)
    walls = lay.walls_px()
    assert len(walls) == len(lay.walls)
    assert np.allclose(walls[0], lay.walls[0] * lay.px_per_m)
    assert lay.obstacles_px().shape == (1, 3)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"preset": "disco"}, "marathon"),
        ({"people": 0}, "people"),
        ({"people": 2.5}, "people"),
        ({"people": True}, "people"),
        ({"people": 100000}, "people"),
        ({"people": 3000}, "people"),  # does not fit the marathon road
        ({"frames": 0}, "frames"),
        ({"width": 10}, "width"),
        ({"width": 200}, "width"),  # 14.3 m: too narrow for the marathon course
        ({"height": "720"}, "height"),
        ({"target_size": 0.5}, "target_size"),
        ({"fps": float("nan")}, "fps"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_arguments(kwargs, word):
    kwargs = {"preset": "marathon", **kwargs}
    with pytest.raises(InputError, match=word):
        simulate(kwargs.pop("preset"), **kwargs)
