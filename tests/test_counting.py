"""Counting zones and lines (``crowdtrack.analytics.counting``, ``[counting]``): known
counts on constructed tracks, the wire message, and ``track``/``run --counts``."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from pydantic import ValidationError

from crowdtrack.analytics.counting import CrowdCounter, count_tracks, polygon_area
from crowdtrack.io.tables import Tracks
from crowdtrack.tracking.config import CountingConfig, TrackerConfig
from crowdtrack.wire.codec import WireError
from crowdtrack.wire.messages import Counts, parse

SQUARE = [[100, 100], [200, 100], [200, 200], [100, 200]]


def _counter(fps=10.0, **kw) -> CrowdCounter:
    return CrowdCounter(CountingConfig(**kw), fps)


def test_people_in_a_zone_their_entries_and_dwell():
    c = _counter(zones=[{"name": "hall", "polygon": SQUARE}])
    # id 1 inside from frame 0; id 2 walks in at frame 2 and out at frame 4; id 3 outside
    path2 = {0: (90, 150), 1: (95, 150), 2: (105, 150), 3: (150, 150), 4: (210, 150)}
    got = []
    for f in range(5):
        ids = [1, 2, 3]
        xy = [(150, 150), path2[f], (300, 300)]
        got.append(c.update(f, ids, xy, np.array(["active"] * 3)))
    assert [int(g.inside[0]) for g in got] == [1, 1, 2, 2, 1]
    assert [int(g.entered[0]) for g in got] == [1, 1, 2, 2, 2]
    # dwell: id 1 since frame 0 (0.1 s a frame); id 2 since frame 2
    assert got[0].dwell_max[0] == pytest.approx(0.0)
    assert got[3].dwell_max[0] == pytest.approx(0.3)
    assert got[3].dwell_mean[0] == pytest.approx((0.3 + 0.1) / 2)
    assert np.isnan(got[3].density[0]) and not got[3].alarm[0]


def test_a_person_who_leaves_and_comes_back_enters_twice_and_dwell_restarts():
    c = _counter(zones=[{"name": "z", "polygon": SQUARE}])
    xs = [150, 150, 250, 150, 150]
    got = [c.update(f, [7], [(x, 150)]) for f, x in enumerate(xs)]
    assert [int(g.entered[0]) for g in got] == [1, 1, 1, 2, 2]
    assert got[4].dwell_max[0] == pytest.approx(0.1)


def test_crossings_by_direction_and_only_within_the_segment():
    # a vertical line x = 100 from y = 0 to y = 100, pointing down the image: its left
    # (as seen on the image, y down) is x > 100, its right x < 100
    c = _counter(lines=[{"name": "gate", "a": [100, 0], "b": [100, 100]}])
    tracks = {
        1: [(120, 50), (90, 50), (80, 50)],     # right-to-left in image: left of a->b to right
        2: [(80, 20), (110, 20), (130, 20)],    # the other way
        3: [(120, 150), (90, 150), (80, 150)],  # crosses x = 100 below the segment: no
        4: [(120, 60), (100, 60), (90, 60)],    # onto the line, then over: counted once
        5: [(90, 70), (110, 70), (90, 70)],     # over and back: one each way
    }
    got = None
    for f in range(3):
        ids = list(tracks)
        xy = [tracks[i][f] for i in ids]
        got = c.update(f, ids, xy)
    assert int(got.forward[0]) == 3   # ids 1, 4 and 5's return
    assert int(got.backward[0]) == 2  # ids 2 and 5's first step


def test_a_target_first_seen_beyond_the_line_crosses_nothing():
    c = _counter(lines=[{"name": "l", "a": [0, 50], "b": [100, 50]}])
    c.update(0, [1], [(50, 40)])
    got = c.update(1, [2], [(50, 60)])  # another id: no step
    assert int(got.forward[0]) == 0 and int(got.backward[0]) == 0


def test_tentative_targets_do_not_count():
    c = _counter(zones=[{"name": "z", "polygon": SQUARE}])
    got = c.update(0, [1, 2, 3], [(150, 150)] * 3,
                   np.array(["active", "tentative", "lost"]))
    assert int(got.inside[0]) == 2


def test_density_in_people_per_square_metre_and_its_alarm(tmp_path):
    h = tmp_path / "H.json"  # 10 px a metre
    h.write_text(json.dumps({"homog": [[0.1, 0, 0], [0, 0.1, 0], [0, 0, 1]]}))
    c = _counter(zones=[{"name": "a", "polygon": SQUARE},
                        {"name": "b", "polygon": [[300, 0], [400, 0], [400, 100], [300, 100]],
                         "alarm": 0.05}],
                 homography=h, alarm=0.4)
    assert c.area_m2.tolist() == pytest.approx([100.0, 100.0])
    rng = np.random.default_rng(0)
    xy = np.concatenate([rng.uniform(101, 199, (50, 2)),          # 50 in a: 0.5 / m2
                         rng.uniform(301, 399, (4, 1)) * [1, 0] + [0, 50]])  # 4 in b: 0.04
    got = c.update(0, np.arange(len(xy)), xy)
    assert got.density.tolist() == pytest.approx([0.5, 0.04])
    assert got.alarm.tolist() == [True, False]


def test_zones_and_lines_in_metres_are_mapped_into_the_image(tmp_path):
    h = tmp_path / "H.txt"  # UCY style: 3 lines; 2 px a metre, origin at (10, 20) px
    h.write_text("0.5 0 -5\n0 0.5 -10\n0 0 1\n")
    c = _counter(zones=[{"name": "m", "polygon": [[0, 0], [10, 0], [10, 10], [0, 10]]}],
                 lines=[{"name": "l", "a": [0, 5], "b": [10, 5]}], homography=h, units="m")
    assert np.allclose(c.polygons[0], [[10, 20], [30, 20], [30, 40], [10, 40]])
    c.update(0, [1, 2], [(15, 25), (50, 25)])
    got = c.update(1, [1, 2], [(15, 35), (50, 35)])  # id 1 crosses y = 30 px (5 m)
    assert int(got.inside[0]) == 1 and got.density[0] == pytest.approx(0.01)
    assert int(got.forward[0]) + int(got.backward[0]) == 1
    assert polygon_area(np.array([[0, 0], [4, 0], [4, 3]], float)) == pytest.approx(6.0)


@pytest.mark.parametrize(("kw", "words"), [
    ({"zones": [{"name": "a", "polygon": SQUARE}], "lines": [{"name": "a", "a": [0, 0],
                                                              "b": [1, 1]}]},
     "used twice"),
    ({"units": "m", "zones": [{"name": "a", "polygon": SQUARE}]}, "needs counting.homography"),
    ({"alarm": 2.0, "zones": [{"name": "a", "polygon": SQUARE}]}, "needs counting.homography"),
    ({"lines": [{"name": "l", "a": [3, 3], "b": [3, 3]}]}, "ends are the same point"),
    ({"zones": [{"name": "bad name", "polygon": SQUARE}]}, "pattern"),
    ({"zones": [{"name": "a", "polygon": [[0, 0], [1, 1]]}]}, "at least 3"),
])
def test_bad_counting_configurations_are_refused(kw, words):
    with pytest.raises(ValidationError, match=words):
        CountingConfig(**kw)


def test_a_bad_homography_file_names_the_problem(tmp_path):
    from crowdtrack.errors import InputError

    bad = tmp_path / "H.json"
    bad.write_text("[[1, 0], [0, 1]]")
    with pytest.raises(InputError, match="expected a 3x3 matrix"):
        _counter(zones=[{"name": "a", "polygon": SQUARE}], homography=bad)
    with pytest.raises(InputError, match="cannot read"):
        _counter(zones=[{"name": "a", "polygon": SQUARE}], homography=tmp_path / "none.json")


def test_counts_on_the_wire_round_trip_and_bad_ones_are_refused(tmp_path):
    c = _counter(zones=[{"name": "hall", "polygon": SQUARE}],
                 lines=[{"name": "gate", "a": [100, 0], "b": [100, 100]}])
    fc = c.update(3, [1, 2], [(150, 150), (50, 50)])
    msg = parse(Counts.of("s", 0.12, fc).encode(), expect=Counts)
    assert msg.frame == 3 and msg.zones == ("hall",) and msg.lines == ("gate",)
    assert msg.inside.tolist() == [1] and msg.density is None
    assert msg.forward.tolist() == [0] and msg.alarm.tolist() == [False]
    wire = Counts.of("s", 0.12, fc).to_wire()
    wire["inside"] = np.array([1, 2])
    from crowdtrack.wire.codec import encode

    with pytest.raises(WireError, match="2 values for 1 zones"):
        parse(encode(wire), expect=Counts)


def test_a_restored_counter_goes_on_as_if_it_never_stopped():
    kw = {"zones": [{"name": "z", "polygon": SQUARE}, {"name": "y", "polygon": [
        [0, 0], [120, 0], [120, 120], [0, 120]]}],
        "lines": [{"name": "l", "a": [150, 0], "b": [150, 300]}]}
    rng = np.random.default_rng(5)
    steps = [(np.arange(30), rng.uniform(0, 300, (30, 2)))]
    for _ in range(9):
        steps.append((steps[-1][0], steps[-1][1] + rng.normal(0, 20, (30, 2))))
    whole, first = _counter(**kw), _counter(**kw)
    for f, (ids, xy) in enumerate(steps[:5]):
        whole.update(f, ids, xy)
        first.update(f, ids, xy)
    again = _counter(**kw)
    again.restore(first.state())
    for f, (ids, xy) in enumerate(steps[5:], 5):
        a, b = whole.update(f, ids, xy), again.update(f, ids, xy)
        for k in ("inside", "entered", "forward", "backward", "dwell_mean", "dwell_max"):
            assert np.array_equal(getattr(a, k), getattr(b, k)), (f, k)
    other = _counter(zones=[{"name": "z", "polygon": SQUARE}])
    with pytest.raises(ValueError, match="other zones or lines"):
        other.restore(first.state())


def test_count_tracks_counts_a_table_frame_by_frame():
    frame = np.array([0, 0, 1, 1, 2])
    ids = np.array([1, 2, 1, 2, 1])
    xy = np.array([[150, 150], [50, 50], [150, 150], [150, 150], [250, 150]], float)
    t = Tracks(frame=frame, ids=ids, xy=xy, wh=np.ones((5, 2)), score=np.ones(5),
               state=np.array(["active"] * 5))
    got = count_tracks(t, CountingConfig(zones=[{"name": "z", "polygon": SQUARE}]), fps=25)
    assert [int(g.inside[0]) for g in got] == [1, 2, 0]
    assert got[1].dwell_max[0] == pytest.approx(0.04)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "crowdtrack", *args], capture_output=True,
                          text=True, timeout=900, check=False)


@pytest.mark.slow
def test_track_and_run_write_the_same_counts(tmp_path):
    scene = tmp_path / "scene"
    r = _cli("synth", "crossing", "--out", str(scene), "--frames", "25", "--size", "480x320",
             "--target-size", "12", "--people", "80")
    assert r.returncode == 0, r.stderr
    video = next(scene.glob("video.*"))
    conf = tmp_path / "count.toml"
    cfg = TrackerConfig(counting={
        "zones": [{"name": "left", "polygon": [[0, 0], [240, 0], [240, 320], [0, 320]]}],
        "lines": [{"name": "middle", "a": [240, 0], "b": [240, 320]}]})
    conf.write_text(cfg.to_toml())
    a, b = tmp_path / "track.csv", tmp_path / "run.csv"
    r = _cli("track", str(video), "--seeds", str(scene / "seeds.csv"), "--out",
             str(tmp_path / "t.csv"), "--config", str(conf), "--counts", str(a), "--quiet")
    assert r.returncode == 0, r.stderr
    r = _cli("run", str(video), "--seeds", str(scene / "seeds.csv"), "--out",
             str(tmp_path / "r.csv"), "--config", str(conf), "--counts", str(b))
    assert r.returncode == 0, r.stderr + r.stdout
    rows_a = list(csv.DictReader(a.open()))
    rows_b = list(csv.DictReader(b.open()))
    assert len(rows_a) == len(rows_b) == 2 * 25
    zone = [r for r in rows_a if r["kind"] == "zone"]
    line = [r for r in rows_a if r["kind"] == "line"]
    assert int(zone[0]["inside"]) > 5  # people on the left at the start
    assert int(line[-1]["forward"]) + int(line[-1]["backward"]) > 0  # a crossing scene
    for x, y in zip(rows_a, rows_b, strict=True):
        for k in ("frame", "kind", "name", "inside", "entered", "forward", "backward"):
            assert x[k] == y[k], (k, x, y)
        if x["kind"] == "zone":  # the timestamps may differ by rounding
            assert float(x["dwell_max_s"]) == pytest.approx(float(y["dwell_max_s"]), abs=0.01)
    # without zones or lines, --counts is refused up front
    r = _cli("track", str(video), "--seeds", str(scene / "seeds.csv"), "--out",
             str(tmp_path / "t2.csv"), "--counts", str(tmp_path / "c.csv"))
    assert r.returncode == 2 and "no [counting] zones" in r.stderr
