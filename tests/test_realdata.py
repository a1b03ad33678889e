"""Real-trajectory motion sources (Grand Central, UCY) and the real PETS 2009 scene.

These need the public data of ``../shared/data`` (or ``$CROWDTRACK_DATA``) and
skip, saying where they looked, when it is absent.
"""

from __future__ import annotations

import gzip
import json

import cv2
import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from crowdtrack import datapaths
from crowdtrack.errors import InputError
from crowdtrack.io.tables import read_ground_truth, read_seeds
from crowdtrack.scenes import pets, realdata
from crowdtrack.scenes.motion import Motion


def _need(*parts: str):
    """The data file ``parts`` under the first root that has it, or skip the test."""
    roots = datapaths.candidate_roots()
    for root in roots:
        p = root.joinpath(*parts)
        if p.exists():
            return p
    pytest.skip(
        f"real data {'/'.join(parts)} not found (looked in {', '.join(map(str, roots))}); "
        "set CROWDTRACK_DATA to the shared data folder"
    )


def _gc_points(ids: set[int]) -> dict[int, np.ndarray]:
    """Annotated ``(k, 3)`` rows ``frame, x, y`` of some Grand Central ids, read independently."""
    path = _need("grand_central", "tracks.csv.gz")
    with gzip.open(path, "rt") as fh:
        table = np.loadtxt(fh, delimiter=",", skiprows=1)
    return {i: table[table[:, 0] == i][:, 1:] for i in ids}


def _vsp_points(name: str) -> list[np.ndarray]:
    """Control points ``(k, 3)`` ``frame, x, y`` (file coordinates) of each UCY spline."""
    lines = _need("ucy", name, "annotation.vsp").read_text().splitlines()
    out, i = [], 1
    for _ in range(int(lines[0].split()[0])):
        n = int(lines[i].split()[0])
        pts = np.array([[float(v) for v in line.split()[:3]] for line in lines[i + 1:i + 1 + n]])
        out.append(pts[:, [2, 0, 1]])
        i += n + 1
    return out


def _check_motion(m: Motion, width: int, height: int, fps: float, frames: int) -> None:
    """Shapes, dtypes and the NaN pattern every loader promises."""
    f, n, two = m.pos.shape
    assert (f, two) == (frames, 2) and n > 0
    assert m.pos.dtype == np.float64 and m.size.dtype == np.float64
    assert m.ids.dtype == np.int64 and m.group.dtype == np.int64
    assert np.all(np.diff(m.ids) > 0)  # unique, ascending
    assert m.fps == fps
    finite = np.isfinite(m.pos)
    assert np.array_equal(finite[..., 0], finite[..., 1])  # x and y NaN together
    present = finite[..., 0]
    assert present.any(axis=0).all()  # everyone is in the window at least once
    # presence is one contiguous run per person (from first to last annotation)
    first = present.argmax(axis=0)
    last = frames - 1 - present[::-1].argmax(axis=0)
    t = np.arange(frames)[:, None]
    assert np.array_equal(present, (t >= first) & (t <= last))
    xy = m.pos[present]
    inside = (xy[:, 0] >= 0) & (xy[:, 0] < width) & (xy[:, 1] >= 0) & (xy[:, 1] < height)
    assert inside.mean() > 0.97
    assert np.all((xy[:, 0] > -20) & (xy[:, 0] < width + 20))
    assert np.all((xy[:, 1] > -20) & (xy[:, 1] < height + 20))


# --------------------------------------------------------------------------- Grand Central


def test_grand_central_window_shapes_and_density():
    _need("grand_central", "tracks.csv.gz")
    m = realdata.grand_central_motion(frames=300)
    _check_motion(m, 1920, 1080, 25.0, 300)
    present = np.isfinite(m.pos[..., 0]).sum(axis=1)
    assert present.min() >= 250  # the busiest window is dense
    assert np.all(m.group == -1)
    assert np.all((m.size > 16.0 * 0.87) & (m.size < 16.0 * 1.13))
    assert m.size.std() > 0


def test_grand_central_passes_through_annotations_and_matches_pchip():
    _need("grand_central", "tracks.csv.gz")
    start = 40_010  # not a multiple of 20: output frame k is source frame start + k
    m = realdata.grand_central_motion(frames=200, start=start)
    cols = np.arange(0, m.people, max(m.people // 25, 1))
    pts = _gc_points({int(m.ids[c]) for c in cols})
    t = np.arange(start, start + 200)
    checked = 0
    for c in cols:
        p = pts[int(m.ids[c])]
        inwin = (p[:, 0] >= start) & (p[:, 0] < start + 200)
        np.testing.assert_allclose(m.pos[(p[inwin, 0] - start).astype(int), c], p[inwin, 1:],
                                   atol=1e-9)
        checked += inwin.sum()
        span = (t >= p[0, 0]) & (t <= p[-1, 0])
        assert np.array_equal(np.isfinite(m.pos[:, c, 0]), span)
        if len(p) >= 2:
            ref = PchipInterpolator(p[:, 0], p[:, 1:])(t[span])
            np.testing.assert_allclose(m.pos[span, c], ref, atol=1e-6)
    assert checked > 50


def test_grand_central_linear_and_determinism():
    _need("grand_central", "tracks.csv.gz")
    a = realdata.grand_central_motion(frames=60, start=1000, seed=3)
    b = realdata.grand_central_motion(frames=60, start=1000, seed=3)
    c = realdata.grand_central_motion(frames=60, start=1000, seed=4)
    lin = realdata.grand_central_motion(frames=60, start=1000, interpolation="linear")
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.size, b.size)
    np.testing.assert_array_equal(a.pos, c.pos)
    assert not np.array_equal(a.size, c.size)
    np.testing.assert_array_equal(np.isnan(a.pos), np.isnan(lin.pos))
    # linear: constant velocity between the annotations at 1000 and 1020
    v = np.diff(lin.pos[:21], axis=0)
    ok = np.isfinite(v).all(axis=(0, 2))
    np.testing.assert_allclose(v[:, ok], np.broadcast_to(v[:1, ok], v[:, ok].shape), atol=1e-9)
    # the same person keeps the same size in another window
    d = realdata.grand_central_motion(frames=60, start=1030, seed=3)
    common, ia, id_ = np.intersect1d(a.ids, d.ids, return_indices=True)
    assert common.size > 10
    np.testing.assert_array_equal(a.size[ia], d.size[id_])


def test_grand_central_background():
    _need("grand_central", "reference.jpg")
    img = realdata.grand_central_background()
    assert img.shape == (1080, 1920, 3) and img.dtype == np.uint8


def test_grand_central_bad_arguments():
    _need("grand_central", "tracks.csv.gz")
    with pytest.raises(InputError, match="frames"):
        realdata.grand_central_motion(frames=0)
    with pytest.raises(InputError, match="start"):
        realdata.grand_central_motion(start=-1)
    with pytest.raises(InputError, match="last annotated frame 120000"):
        realdata.grand_central_motion(start=119_900, frames=300)
    with pytest.raises(InputError, match="interpolation"):
        realdata.grand_central_motion(interpolation="spline")


# --------------------------------------------------------------------------- UCY


@pytest.mark.parametrize("name", ["students03", "zara01", "students01", "zara02"])
def test_ucy_shapes_busiest_window_and_control_points(name):
    _need("ucy", name, "annotation.vsp")
    splines = _vsp_points(name)
    # the default window is the first one with the most person-frames present
    first = np.array([p[0, 0] for p in splines], dtype=int)
    last = np.array([p[-1, 0] for p in splines], dtype=int)
    frames = np.arange(last.max() + 1)
    count = ((frames[:, None] >= first) & (frames[:, None] <= last)).sum(axis=1)
    window = np.convolve(count, np.ones(300, int), mode="valid")
    start = int(np.argmax(window))
    m = realdata.ucy_motion(name, frames=300)
    np.testing.assert_array_equal(m.pos, realdata.ucy_motion(name, frames=300, start=start).pos)
    _check_motion(m, 720, 576, 25.0, 300)
    np.testing.assert_array_equal(m.ids, np.flatnonzero((first < start + 300) & (last >= start))
                                  + 1)  # 1-based file order
    np.testing.assert_array_equal(np.isfinite(m.pos[..., 0]).sum(axis=1), count[start:start + 300])
    # control points inside the window are hit exactly, after x + 360, 288 - y
    hit = 0
    for c, pid in enumerate(m.ids):
        p = splines[pid - 1]
        k = p[:, 0].astype(int) - start
        inwin = (k >= 0) & (k < 300)
        expect = np.column_stack([p[inwin, 1] + 360, 288 - p[inwin, 2]])
        np.testing.assert_allclose(m.pos[k[inwin], c], expect, atol=1e-9)
        hit += inwin.sum()
    assert hit > 20


def test_ucy_explicit_start_and_groups():
    _need("ucy", "zara01", "annotation.vsp")
    m = realdata.ucy_motion("zara01", frames=250, start=100)
    splines = _vsp_points("zara01")
    # spline 1 starts at frame 0: at output frame 0 (source frame 100) it lies between
    # its points, and at its control frames it is exactly on them
    assert 1 in m.ids
    p = splines[0]
    k = p[:, 0].astype(int) - 100
    inwin = (k >= 0) & (k < 250)
    np.testing.assert_allclose(m.pos[k[inwin], 0], np.column_stack(
        [p[inwin, 1] + 360, 288 - p[inwin, 2]]))
    d = realdata.ucy_motion("zara01")  # default window
    labels = d.group[d.group >= 0]
    assert labels.size >= 4
    _, counts = np.unique(labels, return_counts=True)
    assert counts.min() >= 2  # a label is shared by at least two people
    # group mates walk together (checks the 1-based indices of groups.txt)
    dist = []
    for g in np.unique(labels):
        cols = np.flatnonzero(d.group == g)
        a, b = d.pos[:, cols[0]], d.pos[:, cols[1]]
        both = np.isfinite(a[:, 0]) & np.isfinite(b[:, 0])
        if both.any():
            dist.append(np.median(np.hypot(*(a[both] - b[both]).T)))
    assert np.median(dist) < 60


def test_ucy_groups_students03_and_none_for_students01():
    _need("ucy", "students03", "groups.txt")
    m = realdata.ucy_motion("students03")
    assert (m.group >= 0).sum() >= 10
    _need("ucy", "students01", "annotation.vsp")
    assert np.all(realdata.ucy_motion("students01", frames=50).group == -1)


def test_ucy_determinism_and_sizes():
    _need("ucy", "students03", "annotation.vsp")
    a = realdata.ucy_motion("students03", frames=100, seed=1, target_size=24.0)
    b = realdata.ucy_motion("students03", frames=100, seed=1, target_size=24.0)
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.size, b.size)
    np.testing.assert_array_equal(a.group, b.group)
    assert np.all(np.abs(a.size / 24.0 - 1) <= 0.12 + 1e-12)


def test_ucy_backgrounds():
    _need("ucy", "zara01", "bg.png")
    for name in ("zara01", "students03", "zara02"):
        img = realdata.ucy_background(name)
        assert img.shape == (576, 720, 3) and img.dtype == np.uint8
    empty = _need("ucy", "students01", "reference.png")
    if empty.stat().st_size == 0:
        with pytest.raises(InputError, match="empty file") as err:
            realdata.ucy_background("students01")
        assert "\n" not in str(err.value)
    with pytest.raises(InputError, match="students03"):
        realdata.ucy_motion("eth")
    with pytest.raises(InputError, match="zara01"):
        realdata.ucy_background("hotel")


# --------------------------------------------------------------------------- PETS 2009


def test_pets2009_scene(tmp_path):
    _need("pets2009", "vtest.avi")
    _need("pets2009", "PETS2009-S2L1.xml")
    info = pets.pets2009_scene(tmp_path / "scene")
    d = tmp_path / "scene"
    assert json.loads((d / "scene.json").read_text()) == info
    assert set(info) == {"scene", "source", "width", "height", "fps", "frames", "people",
                         "seeded", "video", "target"}
    assert info["target"] == "head"
    assert (info["scene"], info["width"], info["height"], info["fps"], info["frames"]) == (
        "pets2009", 768, 576, 10.0, 795)
    assert info["video"] == "video.avi"
    assert (d / "video.avi").stat().st_size == _need("pets2009", "vtest.avi").stat().st_size
    cap = cv2.VideoCapture(str(d / "video.avi"))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 795
    cap.release()
    gt = read_ground_truth(d / "gt.csv")
    seeds = read_seeds(d / "seeds.csv")
    assert info["people"] == np.unique(gt.ids).size == 19
    assert info["seeded"] == len(seeds) == 3
    np.testing.assert_array_equal(np.sort(gt.ids[gt.frame == 0]), np.sort(seeds.ids))
    assert gt.frame.min() == 0 and gt.frame.max() == 794
    assert np.all((gt.xy >= 0) & (gt.xy < [768, 576]))
    assert np.all(gt.wh > 5) and np.all(gt.wh < 30)
    _, per_frame = np.unique(gt.frame, return_counts=True)
    assert per_frame.max() <= 8
    # frame 0, id 9: box xc=514.7109 yc=195.2731 h=75.17 -> head point (xc, yc - 0.4 h)
    row = np.flatnonzero((gt.frame == 0) & (gt.ids == 9))[0]
    np.testing.assert_allclose(gt.xy[row], [514.711, 195.2731 - 0.4 * 75.17], atol=1e-3)
    np.testing.assert_allclose(gt.wh[row], [0.15 * 75.17] * 2, atol=1e-2)
    # births.csv: every person not seeded, once, at the first frame whose body box is
    # 8 px clear of the image border (a box cut by the border puts the head point
    # beside the head), which is the first frame annotated for those who start inside
    births = np.genfromtxt(d / "births.csv", delimiter=",", names=True)
    later = set(gt.ids.tolist()) - set(seeds.ids.tolist())
    assert sorted(births["id"].astype(int)) == sorted(later)
    start = dict(zip(births["id"].astype(int), births["frame"].astype(int), strict=True))
    for i, f in start.items():
        assert f >= gt.frame[gt.ids == i].min() > 0
        row = np.flatnonzero((gt.frame == f) & (gt.ids == i))[0]
        np.testing.assert_allclose([births["x"][births["id"] == i][0],
                                    births["y"][births["id"] == i][0]], gt.xy[row], atol=1e-3)
    # id 13 walks in at the right border at frame 40, its box 27 px wide reaching
    # x = 765.8; it is born at frame 43, the first frame its box ends 8 px inside
    assert gt.frame[gt.ids == 13].min() == 40 and start[13] == 43
    assert start[3] == gt.frame[gt.ids == 3].min() == 528  # first seen inside the image
    moved = sum(f > gt.frame[gt.ids == i].min() for i, f in start.items())
    assert moved == 7


def test_pets2009_scene_by_body_boxes(tmp_path):
    _need("pets2009", "vtest.avi")
    _need("pets2009", "PETS2009-S2L1.xml")
    info = pets.pets2009_scene(tmp_path / "scene", target="body")
    gt = read_ground_truth(tmp_path / "scene" / "gt.csv")
    assert info["target"] == "body" and info["people"] == 19
    # frame 0, id 9: the box itself, xc=514.7109 yc=195.2731 h=75.17
    row = np.flatnonzero((gt.frame == 0) & (gt.ids == 9))[0]
    np.testing.assert_allclose(gt.xy[row], [514.711, 195.273], atol=1e-3)
    assert gt.wh[row, 1] == pytest.approx(75.17, abs=1e-2)
    with pytest.raises(InputError, match="target 'feet'"):
        pets.pets2009_ground_truth(target="feet")


# --------------------------------------------------------------------------- missing / bad data


def test_missing_data_raises_one_line_input_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CROWDTRACK_DATA", str(tmp_path))
    monkeypatch.setattr(datapaths, "candidate_roots", lambda: [tmp_path])
    calls = [
        realdata.grand_central_motion,
        realdata.grand_central_background,
        lambda: realdata.ucy_motion("zara01"),
        lambda: realdata.ucy_background("zara01"),
        lambda: pets.pets2009_scene(tmp_path / "out"),
    ]
    for call in calls:
        with pytest.raises(InputError) as err:
            call()
        msg = str(err.value)
        assert "\n" not in msg and str(tmp_path) in msg and "CROWDTRACK_DATA" in msg


def test_malformed_data_raises_input_error(tmp_path, monkeypatch):
    monkeypatch.setattr(datapaths, "candidate_roots", lambda: [tmp_path])
    (tmp_path / "ucy" / "zara01").mkdir(parents=True)
    (tmp_path / "ucy" / "zara01" / "annotation.vsp").write_text(
        "2 - the number of splines\n2 - Num of control points\n1 2 0 0\n3 4 10 0\n"
        "2 - Num of control points\n1 2 0 0\nfoo bar\n"
    )
    with pytest.raises(InputError, match=r"annotation.vsp: line 7"):
        realdata.ucy_motion("zara01", frames=5)
    (tmp_path / "grand_central").mkdir()
    with gzip.open(tmp_path / "grand_central" / "tracks.csv.gz", "wt") as fh:
        fh.write("person,t,x,y\n1,0,5,5\n")
    with pytest.raises(InputError, match="header"):
        realdata.grand_central_motion(frames=5)
    (tmp_path / "pets2009").mkdir()
    (tmp_path / "pets2009" / "vtest.avi").write_bytes(b"not a video")
    (tmp_path / "pets2009" / "PETS2009-S2L1.xml").write_text("<dataset><frame number='0'>")
    with pytest.raises(InputError, match="cannot open the video|malformed XML"):
        pets.pets2009_scene(tmp_path / "out")


def test_small_synthetic_vsp_interpolates(tmp_path, monkeypatch):
    """A hand-made spline file: coordinates flipped and shifted, gap held, groups 1-based."""
    monkeypatch.setattr(datapaths, "candidate_roots", lambda: [tmp_path])
    d = tmp_path / "ucy" / "zara02"
    d.mkdir(parents=True)
    d.joinpath("annotation.vsp").write_text(
        "3 - the number of splines\r\n"
        "3 - Num of control points\r\n"
        "0.0 0.0 2 90.0 - (2D point, m_id)\r\n10.0 0.0 12 90.0 - (2D point, m_id)\r\n"
        "10.0 0.5 1000 90.0 - (2D point, m_id)\r\n"
        "2 - Num of control points\r\n"
        "0.0 10.0 0 0.0\r\n20.0 10.0 20 0.0\r\n"
        "2 - Num of control points\r\n"
        "-360.0 288.0 30 0.0\r\n-350.0 280.0 40 0.0\r\n"
    )
    d.joinpath("groups.txt").write_text("1 2\n")
    m = realdata.ucy_motion("zara02", frames=25, start=0)
    np.testing.assert_array_equal(m.ids, [1, 2])  # spline 3 starts at frame 30
    np.testing.assert_array_equal(m.group, [0, 0])
    assert np.isnan(m.pos[:2, 0]).all() and np.isfinite(m.pos[2:, 0]).all()
    np.testing.assert_allclose(m.pos[2, 0], [360, 288])
    np.testing.assert_allclose(m.pos[12, 0], [370, 288])
    # the long gap 12 -> 1000 hardly moves: no overshoot beyond the two points
    assert np.all((m.pos[12:, 0, 0] >= 370 - 1e-9) & (m.pos[12:, 0, 0] <= 370 + 1e-9))
    assert np.all((m.pos[12:, 0, 1] <= 288) & (m.pos[12:, 0, 1] >= 287.5))
    np.testing.assert_allclose(m.pos[[0, 10, 20], 1], [[360, 278], [370, 278], [380, 278]])
    assert np.isnan(m.pos[21:, 1]).all()
    late = realdata.ucy_motion("zara02", frames=11, start=30)
    np.testing.assert_array_equal(late.ids, [1, 3])  # spline 1 stands from 12 to 1000
    np.testing.assert_allclose(late.pos[[0, 10], 1], [[0, 0], [10, 8]])
    assert late.group[1] == -1
