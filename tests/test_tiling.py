"""crowdtrack.tiling: tiles cover the image exactly; ownership, crops, neighbours."""

from __future__ import annotations

import numpy as np
import pytest

from crowdtrack.errors import InputError
from crowdtrack.tiling import Grid, balanced_tiling, parse_tiles, parse_tiling

SHAPES = [(1920, 1080, 2, 2), (320, 240, 1, 1), (101, 37, 3, 4), (7, 5, 5, 7), (640, 480, 1, 4)]


@pytest.mark.parametrize(("w", "h", "rows", "cols"), SHAPES)
def test_tiles_cover_the_image_exactly_once(w, h, rows, cols):
    g = Grid(w, h, rows, cols)
    cover = np.zeros((h, w), np.int32)
    for t in range(g.tiles):
        x0, y0, x1, y1 = g.rect(t)
        assert all(isinstance(v, int) for v in (x0, y0, x1, y1))
        assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
        cover[y0:y1, x0:x1] += 1
    assert (cover == 1).all()


@pytest.mark.parametrize(("w", "h", "rows", "cols"), SHAPES)
def test_tile_of_agrees_with_rect(w, h, rows, cols):
    g = Grid(w, h, rows, cols)
    rng = np.random.default_rng(0)
    xy = rng.uniform([0, 0], [w, h], size=(500, 2))
    xy = np.vstack([xy, [[0, 0], [w - 1e-9, h - 1e-9]]])
    t = g.tile_of(xy)
    assert t.dtype == np.int64 and t.shape == (len(xy),)
    for (x, y), ti in zip(xy, t, strict=True):
        x0, y0, x1, y1 = g.rect(int(ti))
        assert x0 <= x < x1 and y0 <= y < y1


def test_tile_edges_belong_to_the_next_tile():
    g = Grid(100, 100, 2, 2)
    assert g.rect(0) == (0, 0, 50, 50) and g.rect(3) == (50, 50, 100, 100)
    assert g.tile_of(np.array([[50.0, 49.999], [49.999, 50.0], [50, 50]])).tolist() == [1, 2, 3]


def test_points_outside_go_to_the_nearest_tile():
    g = Grid(100, 60, 2, 3)
    xy = np.array([[-5, -5], [150, -1], [-1, 80], [1e6, 1e6], [50, -3], [-2, 45]])
    assert g.tile_of(xy).tolist() == [0, 2, 3, 5, 1, 3]
    with pytest.raises(ValueError, match="finite"):
        g.tile_of(np.array([[np.nan, 1.0]]))
    assert g.tile_of(np.zeros((0, 2))).shape == (0,)


def test_crop_grows_by_the_margin_and_clips():
    g = Grid(1920, 1080, 2, 2)
    assert g.crop(0, 120) == (0, 0, 1080, 660)
    assert g.crop(3, 120) == (840, 420, 1920, 1080)
    assert g.crop(1, 0) == g.rect(1)
    assert g.crop(0, 10_000) == (0, 0, 1920, 1080)
    for t in range(g.tiles):
        x0, y0, x1, y1 = g.rect(t)
        c0, d0, c1, d1 = g.crop(t, 50)
        assert c0 <= x0 and d0 <= y0 and c1 >= x1 and d1 >= y1
    with pytest.raises(ValueError):
        g.crop(0, -1)


def test_neighbours():
    g = Grid(300, 300, 3, 3)
    assert g.neighbours(4) == (0, 1, 2, 3, 5, 6, 7, 8)
    assert g.neighbours(0) == (1, 3, 4)
    assert g.neighbours(8) == (4, 5, 7)
    assert Grid(10, 10, 1, 1).neighbours(0) == ()
    assert Grid(40, 10, 1, 4).neighbours(1) == (0, 2)
    for t in range(g.tiles):
        assert all(t in g.neighbours(n) for n in g.neighbours(t))  # symmetric
    with pytest.raises(ValueError, match="tile 9 is not one of 0..8"):
        g.neighbours(9)


def test_parse_tiles():
    assert parse_tiles("2x2") == (2, 2)
    assert parse_tiles("1X4") == (1, 4)
    assert parse_tiles(" 3x1 ") == (3, 1)
    for bad in ("2", "0x2", "2x", "axb", "2x2x2", "-1x2", ""):
        with pytest.raises(InputError, match="expected ROWSxCOLS"):
            parse_tiles(bad)


def test_bad_grids():
    with pytest.raises(InputError, match="do not fit"):
        Grid(4, 4, 1, 5)
    with pytest.raises(ValueError, match="width"):
        Grid(0, 4)


def test_tilings_with_cuts_parse_print_and_cut_there():
    t = parse_tiling(" 2x4 @x=540,1036,1358 @y=648 ")
    assert (t.rows, t.cols, t.xs, t.ys) == (2, 4, (540, 1036, 1358), (648,))
    assert parse_tiling(str(t)) == t and str(t) == "2x4@x=540,1036,1358@y=648"
    assert parse_tiles(str(t)) == (2, 4)
    assert parse_tiling("1x3@x=10,20") == parse_tiling("1x3@x=10,20@y=")
    g = t.grid(1920, 1080)
    assert g.rect(0) == (0, 0, 540, 648) and g.rect(7) == (1358, 648, 1920, 1080)
    cover = np.zeros((1080, 1920), np.int32)
    for k in range(g.tiles):
        x0, y0, x1, y1 = g.rect(k)
        cover[y0:y1, x0:x1] += 1
    assert (cover == 1).all()
    xy = np.random.default_rng(1).uniform([0, 0], [1920, 1080], (400, 2))
    for (x, y), k in zip(xy, g.tile_of(xy), strict=True):
        x0, y0, x1, y1 = g.rect(int(k))
        assert x0 <= x < x1 and y0 <= y < y1
    assert parse_tiling("2x2@y=10").grid(100, 100).rect(3) == (50, 10, 100, 100)


@pytest.mark.parametrize(("text", "needle"), [
    ("2x4@x=540", "gives 1 cuts, 2x4 tiles have 3"), ("2x4@x=9,5,7", "increasing"),
    ("2x2@x=0", "> 0"), ("2x2@x=5@x=6", "given twice"), ("2x2@z=4", "expected ROWSxCOLS"),
    ("2x2@x=a", "expected ROWSxCOLS")])
def test_bad_cuts_are_refused_naming_the_problem(text, needle):
    with pytest.raises(InputError, match=needle):
        parse_tiling(text)


def test_cuts_that_do_not_fit_the_image_are_refused():
    with pytest.raises(InputError, match="do not cut a 500x300 image"):
        parse_tiling("1x2@x=700").grid(500, 300)


def test_balanced_tiling_gives_every_tile_about_as_many_people():
    rng = np.random.default_rng(0)
    # a crowd packed into the lower right: even tiles hold 5 to 1000+ people
    xy = np.vstack([rng.uniform([0, 0], [1920, 1080], (200, 2)),
                    rng.normal([1500, 900], [150, 80], (2300, 2)).clip([0, 0], [1919, 1079])])
    even = Grid(1920, 1080, 2, 4)
    counts = np.bincount(even.tile_of(xy), minlength=8)
    assert counts.max() > 10 * counts.min()
    g = balanced_tiling(xy, 2, 4, 1920, 1080).grid(1920, 1080)
    # rows and columns are cut at quantiles (to the pixel): each holds its share
    rows = np.searchsorted(g.y_edges[1:-1], xy[:, 1], side="right")
    cols = np.searchsorted(g.x_edges[1:-1], xy[:, 0], side="right")
    assert np.ptp(np.bincount(rows)) <= 0.01 * len(xy)
    assert np.ptp(np.bincount(cols)) <= 0.01 * len(xy)
    counts = np.bincount(g.tile_of(xy), minlength=8)
    assert counts.max() < 3 * counts.min()
    # too few people to say: even cuts
    assert balanced_tiling(xy[:3], 2, 4, 1920, 1080).grid(1920, 1080) == even


def test_cuts_with_a_halo_give_the_middle_columns_fewer_people_and_even_work():
    """With a halo, a column's work counts its replicas (the people within the halo
    beyond its inner cuts) at their share: on an even crowd the middle columns, with
    replicas on both sides, get fewer people of their own, and the works come out equal
    where the people's quantiles leave them 4 % apart."""
    from crowdtrack.tiling import REPLICA_SHARE, _loads

    rng = np.random.default_rng(0)
    xy = rng.uniform([0, 0], [1920, 1080], (2700, 2))
    plain = balanced_tiling(xy, 2, 4, 1920, 1080)
    tiled = balanced_tiling(xy, 2, 4, 1920, 1080, halo=57.0)
    v = np.sort(xy[:, 0])
    before = _loads(v, np.array(plain.xs, float), 57.0, REPLICA_SHARE)
    after = _loads(v, np.array(tiled.xs, float), 57.0, REPLICA_SHARE)
    assert np.ptp(before) > 0.03 * before.mean() and np.ptp(after) < 0.01 * after.mean()
    own = np.diff(np.searchsorted(v, [0, *tiled.xs, 1920]))
    assert own[1:3].max() < own[[0, 3]].min()  # the middle ones hold fewer of their own
    assert tiled.ys == plain.ys  # two rows: one cut, replicas on one side of each


def test_a_worker_refuses_crops_cut_for_other_cuts_naming_the_way_out():
    from crowdtrack.tracker.service import _check_crop
    from crowdtrack.tracking.config import TrackerConfig
    from crowdtrack.wire.messages import Frame

    config = TrackerConfig()
    even, cut = Grid(640, 400, 1, 2), parse_tiling("1x2@x=200").grid(640, 400)
    x0, y0, x1, y1 = even.crop(1, 80)
    fr = Frame.from_image("s", 0, 0.0, np.zeros((y1 - y0, x1 - x0, 3), np.uint8), width=640,
                          height=400, tile=1, origin=(x0, y0), grid=(1, 2), margin=80)
    _check_crop(fr, even, config, 12.0)  # cut as this worker cuts
    with pytest.raises(InputError, match="the same --tiles .with the same @x=/@y= cuts"):
        _check_crop(fr, cut, config, 12.0)
