"""The CSV formats of SPEC section 4: round trips and one-line errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest

from crowdtrack.errors import InputError
from crowdtrack.io.tables import (
    GroundTruth,
    Seeds,
    Tracks,
    read_ground_truth,
    read_seeds,
    read_tracks,
    write_ground_truth,
    write_seeds,
    write_tracks,
)


def test_round_trips(tmp_path):
    seeds = Seeds(ids=np.array([3, 1]), xy=np.array([[1.5, 2.25], [10.0, 20.0]]),
                  wh=np.array([[12.0, 12.0], [14.0, 15.0]]))
    write_seeds(tmp_path / "s.csv", seeds)
    back = read_seeds(tmp_path / "s.csv")
    np.testing.assert_array_equal(back.ids, seeds.ids)
    np.testing.assert_allclose(back.xy, seeds.xy)
    np.testing.assert_allclose(back.wh, seeds.wh)

    gt = GroundTruth(frame=np.array([1, 0, 0]), ids=np.array([5, 7, 5]),
                     xy=np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]), wh=np.ones((3, 2)) * 12)
    write_ground_truth(tmp_path / "gt.csv", gt)
    back = read_ground_truth(tmp_path / "gt.csv")
    np.testing.assert_array_equal(back.frame, [0, 0, 1])  # sorted by frame, then id
    np.testing.assert_array_equal(back.ids, [5, 7, 5])
    assert (tmp_path / "gt.csv").read_text().splitlines()[0] == "frame,id,x,y,w,h"

    tr = Tracks(frame=np.array([0, 0]), ids=np.array([1, 2]), xy=np.zeros((2, 2)),
                wh=np.ones((2, 2)), score=np.array([0.5, 1.0]),
                state=np.array(["active", "lost"]))
    write_tracks(tmp_path / "t.csv", tr)
    back = read_tracks(tmp_path / "t.csv")
    assert back.state.tolist() == ["active", "lost"]
    np.testing.assert_allclose(back.score, [0.5, 1.0])


def test_ground_truth_without_boxes(tmp_path):
    p = tmp_path / "gt.csv"
    p.write_text("frame,id,x,y,extra\n0,1,2.5,3.5,foo\n")
    gt = read_ground_truth(p)
    assert np.isnan(gt.wh).all() and gt.xy.tolist() == [[2.5, 3.5]]


@pytest.mark.parametrize(
    ("text", "reader", "needle"),
    [
        ("", read_seeds, "empty file"),
        ("id,x,y,w\n1,2,3,4\n", read_seeds, "missing column 'h'"),
        ("id,x,y,w,h\n1,2,abc,4,4\n", read_seeds, "line 2: column 'y': 'abc' is not a number"),
        ("id,x,y,w,h\n1,2,nan,4,4\n", read_seeds, "line 2: column 'y': 'nan' is not a finite"),
        ("id,x,y,w,h\n1,2,3,4,4\n1,5,6,4,4\n", read_seeds, "line 3: duplicate id 1"),
        ("id,x,y,w,h\n1,2,3,0,4\n", read_seeds, "column 'w': 0 must be > 0"),
        ("id,x,y,w,h\n", read_seeds, "no seeds"),
        ("id,x,y,w,h\n1.5,2,3,4,4\n", read_seeds, "'1.5' is not an integer"),
        ("frame,id,x,y\n0,1,2\n", read_ground_truth, "line 2: 3 fields, the header has 4"),
        ("frame,id,x,y\n-1,1,2,3\n", read_ground_truth, "'frame': -1 is negative"),
        ("frame,id,x,y\n0,1,2,3\n0,1,4,5\n", read_ground_truth, "duplicate (frame, id) 0, 1"),
        ("frame,id,x,y,w,h,score,state\n0,1,2,3,4,4,1,gone\n", read_tracks, "'gone' is not one"),
    ],
)
def test_bad_input_is_one_line_naming_file_and_line(tmp_path, text, reader, needle):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(InputError) as err:
        reader(p)
    msg = str(err.value)
    assert needle in msg
    assert str(p) in msg and "\n" not in msg


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_seeds(tmp_path / "nope.csv")
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(InputError, match="not a text CSV"):
        read_tracks(p)


def test_ground_truth_with_missing_boxes_round_trips(tmp_path):
    wh = np.array([[12.0, 12.0], [np.nan, np.nan]])
    gt = GroundTruth(frame=np.array([0, 0]), ids=np.array([1, 2]), xy=np.ones((2, 2)), wh=wh)
    write_ground_truth(tmp_path / "a.csv", gt)
    back = read_ground_truth(tmp_path / "a.csv")
    np.testing.assert_array_equal(np.isnan(back.wh), np.isnan(wh))
    none = GroundTruth(frame=np.array([0]), ids=np.array([1]), xy=np.ones((1, 2)),
                       wh=np.full((1, 2), np.nan))
    write_ground_truth(tmp_path / "b.csv", none)
    assert (tmp_path / "b.csv").read_text().splitlines()[0] == "frame,id,x,y"
    assert np.isnan(read_ground_truth(tmp_path / "b.csv").wh).all()


def test_ground_truth_boxes_may_be_empty_but_not_nan(tmp_path):
    p = tmp_path / "gt.csv"
    p.write_text("frame,id,x,y,w,h\n0,1,2,3,,\n0,2,4,5,12,12\n")
    assert np.isnan(read_ground_truth(p).wh[0]).all()
    p.write_text("frame,id,x,y,w,h\n0,1,2,3,inf,12\n")
    with pytest.raises(InputError, match="line 2: column 'w': 'inf' is not a finite"):
        read_ground_truth(p)
