"""Each term of the objective decides a constructed case it must decide.

Frames are drawn here: a grey, slightly noisy floor and people as discs of one
colour (look-alikes). The truth is known, the tracker runs for real.
"""

from __future__ import annotations

import numpy as np
import pytest
from drawn import people_frame

from crowdtrack.io.tables import Seeds
from crowdtrack.tracking.config import TrackerConfig
from crowdtrack.tracking.tracker import Tracker

SIZE = 12.0


def _frame(points, *, hidden=(), clutter=(), clutter_kind="faint", shape=(160, 240), seed=0):
    return people_frame(points, shape, size=SIZE, seed=seed, hidden=hidden, clutter=clutter,
                        clutter_kind=clutter_kind)


def _run(truth, config, *, hidden=lambda f: (), clutter=(), clutter_kind="faint"):
    """Track ``truth`` (``(F, N, 2)``); returns tracked positions ``(F, N, 2)``."""
    n = truth.shape[1]
    seeds = Seeds(ids=np.arange(n), xy=truth[0].copy(), wh=np.full((n, 2), SIZE))
    tracker = Tracker(seeds, _frame(truth[0], clutter=clutter, clutter_kind=clutter_kind),
                      config)
    out = [truth[0]]
    for f in range(1, truth.shape[0]):
        r = tracker.step(_frame(truth[f], hidden=hidden(f), clutter=clutter,
                                clutter_kind=clutter_kind, seed=f))
        assert r.ids.tolist() == list(range(n))  # nobody ends inside the image
        out.append(r.xy)
    return np.stack(out)


def _terms(*names):
    return TrackerConfig().with_terms(set(names))


def test_proximity_keeps_two_look_alikes_apart():
    """Two identical people side by side; the left one is hidden for a while. Without
    the proximity term its track jumps onto its neighbour; with it, they stay apart."""
    f = 30
    t = np.arange(f)[:, None]
    left = np.concatenate([60 + 1.0 * t, np.full_like(t, 80.0)], axis=1)
    right = left + [0.8 * SIZE, 0.0]
    truth = np.stack([left, right], axis=1).astype(float)

    def hidden(fr):
        return (0,) if 4 <= fr < 16 else ()

    apart = _run(truth, _terms("motion", "proximity"), hidden=hidden)
    without = _terms("motion")
    without = without.model_copy(update={"lifecycle": without.lifecycle.model_copy(
        update={"merge_distance": 0.0})})  # let the collapsed pair live on, to measure it
    merged = _run(truth, without, hidden=hidden)
    gap_with = np.linalg.norm(apart[:, 0] - apart[:, 1], axis=1)
    gap_without = np.linalg.norm(merged[:, 0] - merged[:, 1], axis=1)
    assert gap_with.min() > 0.5 * SIZE
    assert gap_without.min() < 0.3 * SIZE
    assert np.linalg.norm(apart[-1] - truth[-1], axis=1).max() < 0.5 * SIZE


def test_group_term_keeps_formation_through_a_turn():
    """Three people walk abreast round a bend; the middle one is invisible during the
    turn. Constant velocity carries it off the bend; the group term (its two spanning-tree
    edges, one to each neighbour) keeps it in the row."""
    f = 40
    ang = np.linspace(0, 1.6, f)  # radians along an arc of radius 60 px
    centre = np.array([120.0, 130.0])
    lead = centre + 60 * np.stack([np.sin(ang), -np.cos(ang)], axis=1)
    heading = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    side = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
    truth = np.stack([lead - 1.1 * SIZE * side, lead, lead + 1.1 * SIZE * side], axis=1)

    def hidden(fr):
        return (1,) if fr >= 12 else ()

    grouped = _run(truth, _terms("motion", "proximity", "group"), hidden=hidden)
    alone = _run(truth, _terms("motion", "proximity"), hidden=hidden)
    err_group = np.linalg.norm(grouped[12:, 1] - truth[12:, 1], axis=1)
    err_alone = np.linalg.norm(alone[-1, 1] - truth[-1, 1])
    # distances alone pin the middle of a row only loosely (sliding 8 px forward changes
    # each edge by 2 px), so "in formation" is about a target size, not exact
    assert err_group.max() < 1.5 * SIZE
    assert err_alone > 2.0 * SIZE  # off the row by two sizes and more
    assert err_group.max() < 0.5 * err_alone


@pytest.mark.parametrize(("appearance", "kind"), [("kcf", "faint"), ("ncc", "head")])
def test_motion_carries_a_target_through_clutter(appearance, kind):
    """A person walks through clutter that looks like them and is hidden there for a few
    frames: appearance alone locks onto the clutter; the motion term carries the track on.

    What looks alike depends on the model: for KCF a faint copy of the person, for NCC
    (contrast-invariant, so a faint copy is a *perfect* match that no weight of motion
    should overrule) a dark head-sized disc."""
    f = 36
    t = np.arange(f)[:, None].astype(float)
    truth = np.concatenate([40 + 2.0 * t, np.full_like(t, 80.0)], axis=1)[:, None, :]
    clutter = [(40 + 2.0 * fr + dx, 80 + dy) for fr in (11, 13, 15)
               for dx, dy in ((0, SIZE), (0, -SIZE))]  # beside the path where it is hidden

    def hidden(fr):
        return (0,) if 10 <= fr < 16 else ()

    def config(*terms):
        c = _terms(*terms)
        return c.model_copy(update={"appearance": c.appearance.model_copy(
            update={"model": appearance})})

    with_motion = _run(truth, config("motion"), hidden=hidden, clutter=clutter,
                       clutter_kind=kind)
    without = _run(truth, config(), hidden=hidden, clutter=clutter, clutter_kind=kind)
    assert np.linalg.norm(with_motion[-1, 0] - truth[-1, 0]) < 0.5 * SIZE
    assert np.linalg.norm(without[-1, 0] - truth[-1, 0]) > 1.5 * SIZE


def test_a_target_gone_for_good_is_lost_then_ends():
    """A person who vanishes (leaves through a door, say) is marked lost after
    ``lost_after`` low-confidence frames and ends after ``dead_after``; the other stays."""
    f = 40
    t = np.arange(f)[:, None]
    a = np.concatenate([60 + 1.0 * t, np.full_like(t, 50.0)], axis=1)
    b = np.concatenate([60 + 1.0 * t, np.full_like(t, 120.0)], axis=1)
    truth = np.stack([a, b], axis=1).astype(float)
    cfg = TrackerConfig()
    cfg = cfg.model_copy(update={"lifecycle": cfg.lifecycle.model_copy(
        update={"lost_after": 5, "dead_after": 15})})
    seeds = Seeds(ids=np.arange(2), xy=truth[0].copy(), wh=np.full((2, 2), SIZE))
    tracker = Tracker(seeds, _frame(truth[0]), cfg)
    states, ended_at = [], None
    for fr in range(1, f):
        r = tracker.step(_frame(truth[fr], hidden=(0,) if fr >= 5 else (), seed=fr))
        if 0 in r.ended.tolist():
            ended_at = fr
        states.append(dict(zip(r.ids.tolist(), r.state.tolist(), strict=True)))
    assert states[3][0] == "active"
    assert "lost" in [s.get(0) for s in states[8:20]]
    assert ended_at is not None and 15 <= ended_at <= 25
    assert all(s[1] == "active" for s in states)


def test_two_tracks_on_one_person_merge_into_one():
    """A second seed 1 px beside a person (two births of one person, or a track that
    found someone already tracked) follows the same person; after ``merge_after``
    frames together the one that responds less ends and the person keeps one track.
    Two people walking side by side, their discs overlapping, are not merged."""
    f = 30
    t = np.arange(f)[:, None]
    a = np.concatenate([60 + 1.0 * t, np.full_like(t, 50.0)], axis=1)
    b = np.concatenate([60 + 1.0 * t, np.full_like(t, 110.0)], axis=1)
    c = b + [0.0, 0.6 * SIZE]
    truth = np.stack([a, b, c], axis=1).astype(float)
    xy = np.concatenate([truth[0], truth[0, :1] + [1.0, 0.0]])
    seeds = Seeds(ids=np.array([0, 1, 2, 9]), xy=xy, wh=np.full((4, 2), SIZE))
    cfg = TrackerConfig.model_validate({"detector": {"enabled": False}})
    tracker = Tracker(seeds, _frame(truth[0]), cfg)
    ended, gap = {}, []
    for fr in range(1, f):
        r = tracker.step(_frame(truth[fr], seed=fr))
        ended.update({int(i): fr for i in r.ended})
        if {0, 9} <= set(r.ids.tolist()):
            gap.append(np.linalg.norm(r.xy[r.ids == 0][0] - r.xy[r.ids == 9][0]))
    assert max(gap) < cfg.lifecycle.merge_distance * SIZE  # they did follow one person
    assert len(ended) == 1 and set(ended) <= {0, 9}
    assert ended.popitem()[1] == cfg.lifecycle.merge_after - 1  # 10 positions: frames 0-9
    assert len(r.ids) == 3 and {1, 2} <= set(r.ids.tolist())
    survivor = np.flatnonzero(~np.isin(r.ids, [1, 2]))[0]
    assert np.abs(r.xy[survivor] - truth[-1, 0]).max() < 0.2 * SIZE
    assert np.abs(r.xy[r.ids == 1][0] - truth[-1, 1]).max() < 0.2 * SIZE
    assert np.abs(r.xy[r.ids == 2][0] - truth[-1, 2]).max() < 0.2 * SIZE


def test_merge_after_must_fit_the_history():
    with pytest.raises(ValueError, match="neighbourhood.history"):
        TrackerConfig.model_validate({"lifecycle": {"merge_after": 20}})
    TrackerConfig.model_validate({"lifecycle": {"merge_after": 20},
                                  "neighbourhood": {"history": 20}})


def _behind_a_pillar(config: dict) -> float:
    """Two people walk behind a pillar drawn in front of them (hidden for ~28 frames from
    frame ~28): the largest distance, px, of their tracks from them at frame 69."""
    import cv2

    def frame(points, seed):
        img = _frame(points, shape=(120, 200), seed=seed)
        cv2.rectangle(img, (90, 0), (112, 119), (90, 110, 100), -1)
        cv2.rectangle(img, (90, 0), (112, 119), (130, 150, 140), 1)
        return img

    f = 70
    t = np.arange(f)[:, None]
    truth = np.stack([np.concatenate([50 + 1.2 * t, 60 + 0.3 * t], axis=1),
                      np.concatenate([50 + 1.2 * t, np.full_like(t, 90.0)], axis=1)], axis=1)
    cfg = TrackerConfig.model_validate({**config, "detector": {"enabled": False}})
    tracker = Tracker(Seeds(ids=np.arange(2), xy=truth[0], wh=np.full((2, 2), SIZE)),
                      frame(truth[0], 0), cfg)
    for k in range(1, f):
        out = tracker.step(frame(truth[k], k))
    return float(np.abs(out.xy - truth[-1]).max())


def test_hold_carries_two_people_behind_a_pillar():
    """Behind the pillar their models find nothing: without ``motion.hold`` (and without
    the static-background test) the tracks stay at the pillar's edge and the people walk
    out of them; with it they coast on their velocity and are found again when the
    people come out. The drawn pillar's edges give a hidden person's window a
    peak-to-sidelobe ratio of 3-5, above the default gate (4, from the generated
    pillars), so the gate is opened to 6 here."""
    final = {hold: _behind_a_pillar({"motion": {"hold": hold, "hold_psr": 6.0},
                                     "appearance": {"static_after": 0}})
             for hold in (False, True)}
    assert final[True] < 1.0
    assert final[False] > 2 * SIZE


def test_static_background_carries_two_people_behind_a_pillar():
    """With the defaults (``motion.hold`` off), the pillar has not changed for longer
    than ``appearance.static_after`` frames when they reach it: the spots on it are no
    evidence of people who walk, so the tracks coast through and find them on the other
    side. With the test off they stay at the pillar's edge."""
    assert _behind_a_pillar({}) < 1.0
    assert _behind_a_pillar({"appearance": {"static_after": 0}}) > 2 * SIZE
    # a pillar not yet static while they pass it (it has stood 28-56 frames by then)
    assert _behind_a_pillar({"appearance": {"static_after": 60}}) > 2 * SIZE


def test_peak_to_sidelobe_tells_a_peak_from_a_flat_window():
    """A clear peak scores high; noise, or a window with nothing in it, scores low."""
    from crowdtrack.tracking.candidates import peak_to_sidelobe

    rng = np.random.default_rng(0)
    y, x = np.mgrid[:32, :32]
    peak = np.exp(-((x - 16) ** 2 + (y - 16) ** 2) / (2 * 1.5**2)) + rng.normal(0, 0.02,
                                                                              (32, 32))
    flat = rng.normal(0, 0.02, (32, 32))
    psr = peak_to_sidelobe(np.stack([peak, flat, np.zeros((32, 32))]))
    assert psr[0] > 10 and psr[1] < 5 and psr[2] == 0


def test_subpixel_shift_of_indexed_windows_equals_that_of_copied_ones():
    """``which``: each offset's window is read in place (a tile refines its border
    targets' candidates without copying a response window per candidate)."""
    from crowdtrack.tracking.candidates import subpixel_shift

    rng = np.random.default_rng(5)
    response = rng.random((6, 16, 16)).astype(np.float32)
    which = np.array([0, 0, 3, 5, 5, 5, 2])
    offset = rng.integers(0, 16, (7, 2))
    assert np.array_equal(subpixel_shift(response, offset, which=which),
                          subpixel_shift(response[which], offset))
