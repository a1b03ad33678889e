"""Static pixels (crowdtrack.tracking.occlusion): how long each pixel has stayed
unchanged, and the share of a box that has."""

from __future__ import annotations

import numpy as np
import pytest

from crowdtrack.tracking.occlusion import StaticAge


def test_a_pixel_counts_the_frames_it_stays_within_the_change_of_its_value():
    age = StaticAge(change=12)
    img = np.full((4, 6), 100, np.uint8)
    assert age.update(img).max() == 0  # the first frame: nothing is known yet
    for k in range(1, 4):
        img[0, 0] = 100 + 4 * k  # drifts 4 levels a frame: 12 from its value at frame 3
        a = age.update(img)
        assert a[1, 1] == k
    assert a[0, 0] == 0  # changed by 12 at frame 3: counted again from there
    img[0, 0] = 120  # 8 from the value it changed to
    assert age.update(img)[0, 0] == 1
    # a crop that moved (another origin or shape) starts again
    assert age.update(img, origin=(5, 0)).max() == 0
    assert age.update(img[:, :4], origin=(5, 0)).max() == 0


def test_the_share_of_a_box_unchanged_for_longer_than_asked():
    age = StaticAge(change=10)
    rng = np.random.default_rng(0)
    static = np.full((40, 60), 90, np.uint8)
    for _ in range(6):
        img = static.copy()
        img[:, 30:] = rng.integers(0, 255, (40, 30))  # the right half keeps changing
        age.update(img)
    share = age.share(np.array([[10.0, 20.0], [45.0, 20.0], [30.0, 20.0], [0.0, 0.0]]),
                      np.full(4, 3.0), after=3)
    assert share[0] == 1.0 and share[1] == 0.0
    assert share[2] == pytest.approx(3 / 7)  # columns 27-29 of 27-33
    assert share[3] == pytest.approx(16 / 49)  # a corner: outside counts as changing
    assert age.share(np.zeros((2, 2)), np.ones(2), after=10).max() == 0.0  # not yet
    assert StaticAge(5).share(np.zeros((1, 2)), np.ones(1), after=0).tolist() == [0.0]


def test_a_change_must_be_positive():
    with pytest.raises(ValueError, match="change"):
        StaticAge(0)


def test_a_share_asked_again_in_a_frame_is_the_same_and_the_next_frame_counts_anew():
    """share() keeps the frame's integral image for the next ask (a tile searching in two
    parts asks twice); another threshold, or the next frame, computes it again."""
    rng = np.random.default_rng(1)
    age = StaticAge(change=10)
    frames = [rng.integers(0, 255, (30, 40)).astype(np.uint8) for _ in range(3)]
    frames[1][:, :20] = frames[0][:, :20]
    frames[2][:, :20] = frames[0][:, :20]  # the left half stays, the right one changes
    centres, half = np.array([[10.0, 15.0], [30.0, 15.0], [20.0, 15.0]]), np.full(3, 4.0)
    for img in frames:
        age.update(img)
        first = age.share(centres, half, after=0)
        fresh = StaticAge(change=10)
        fresh.age = age.age.copy()  # the same ages, nothing kept
        assert np.array_equal(age.share(centres, half, after=0), first)
        assert np.array_equal(fresh.share(centres, half, after=0), first)
        assert np.array_equal(age.share(centres, half, after=1),
                              fresh.share(centres, half, after=1))
    assert first[0] == 1.0 and first[1] < 0.2  # the right half: a few stay by chance


def test_a_count_made_ahead_and_taken_is_the_update_and_a_stale_one_is_refused():
    """count() leaves the ages as they are; take() then makes them what update() would
    have (with the integral image for share); a count made before another frame was
    counted, or before another count, is refused."""
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 256, (20, 30), dtype=np.uint8) for _ in range(4)]
    frames[2][:10] = frames[1][:10]  # half of the pixels stay
    plain, ahead = StaticAge(12.0), StaticAge(12.0)
    centres, half = np.array([[5.0, 5.0], [20.0, 15.0]]), np.array([3.0, 4.0])
    for g in frames:
        plain.update(g, (4, 2))
        before = None if ahead.age is None else ahead.age.copy()
        counted = ahead.count(g, (4, 2), after=0)
        if before is not None:
            np.testing.assert_array_equal(ahead.age, before)
        ahead.take(counted)
        np.testing.assert_array_equal(ahead.age, plain.age)
        np.testing.assert_array_equal(ahead.share(centres, half, 0), plain.share(centres, half, 0))
    stale = ahead.count(frames[0], (4, 2))
    ahead.update(frames[1], (4, 2))
    with pytest.raises(ValueError, match="another frame was counted"):
        ahead.take(stale)
    first = ahead.count(frames[2], (4, 2))  # counted into the same spare arrays
    ahead.count(frames[3], (4, 2))
    with pytest.raises(ValueError, match="another count made"):
        ahead.take(first)


@pytest.mark.parametrize(("change", "shape"), [(1, (37, 53)), (7.5, (37, 53)), (8, (37, 53)),
                                             (254.5, (37, 53)), (300, (37, 53)),
                                             (8, (1, 1)), (8, (2, 3)), (8, (0, 4))])
def test_the_count_is_the_per_pixel_rule_for_any_change_and_saturates(change, shape):
    # OpenCV's masked writes against the rule written out in numpy: a pixel moved when its
    # grey value is `change` or more from its reference (integer levels, fractional
    # changes), its age then 0 and its reference the new value; else age + 1, at most
    # 65535
    rng = np.random.default_rng(int(2 * change))
    age = StaticAge(change=change)
    img = rng.integers(0, 256, shape).astype(np.uint8)
    age.update(img)
    want_age, want_ref = np.zeros(img.shape, np.int64), img.astype(np.int64)
    for k in range(8):
        step = rng.integers(-12, 13, img.shape)
        step[rng.random(img.shape) < 0.1] = 255  # some jump all the way
        img = np.clip(img.astype(np.int64) + step, 0, 255).astype(np.uint8)
        if k == 5:  # near saturation: the next frames stay at the cap
            age.age[...] = np.iinfo(np.uint16).max - 1
            want_age[...] = np.iinfo(np.uint16).max - 1
        moved = np.abs(img.astype(np.int64) - want_ref) >= change
        want_age = np.where(moved, 0, np.minimum(want_age + 1, np.iinfo(np.uint16).max))
        want_ref = np.where(moved, img, want_ref)
        got = age.update(img)
        assert got.dtype == np.uint16
        np.testing.assert_array_equal(got, want_age)
