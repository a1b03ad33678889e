"""``crowdtrack draw`` (``crowdtrack.annotate``): pixels where the people are, states
marked, the ground-truth panel, the heatmap, and a real video written and read back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from crowdtrack.io.tables import GroundTruth, Tracks, write_ground_truth, write_tracks
from crowdtrack.overlay import _GT, _LOST, _PALETTE, _TENTATIVE, Annotator

W, H = 200, 150


def _tracks() -> Tracks:
    # id 1 active walking right, id 2 tentative, id 3 lost at frame 2
    rows = []
    for f in range(4):
        rows += [(f, 1, 40 + 10 * f, 50, "active"), (f, 2, 150, 100, "tentative"),
                 (f, 3, 100, 80, "lost" if f == 2 else "active")]
    frame, ids, x, y, state = zip(*rows, strict=True)
    return Tracks(frame=np.array(frame), ids=np.array(ids),
                  xy=np.column_stack([x, y]).astype(float), wh=np.full((len(rows), 2), 12.0),
                  score=np.ones(len(rows)), state=np.array(state))


def _near(img, x, y, colour, r=1) -> bool:
    patch = img[y - r:y + r + 1, x - r:x + r + 1].reshape(-1, 3).astype(int)
    return bool((np.abs(patch - np.asarray(colour)).sum(axis=1) <= 3).any())


def test_people_are_drawn_where_they_are_in_their_state():
    ann = Annotator(_tracks(), trail=3, ids_up_to=0, size=12)
    img = np.full((H, W, 3), 80, np.uint8)
    out = ann.frame(img, 2)
    assert out.shape == (H, W, 3) and (img == 80).all()  # the input is left alone
    assert _near(out, 60, 50, _PALETTE[1 % len(_PALETTE)])  # id 1 at frame 2: its colour
    assert _near(out, 150 + 4, 100, _TENTATIVE)  # a ring around the tentative one
    assert not _near(out, 150, 100, _TENTATIVE, r=0)  # open: not at its centre
    assert _near(out, 100, 80, _LOST, r=0)  # a cross on the lost one
    # the trail: id 1's last frames, behind it
    assert not (out[50, 42:56] == 80).all()
    # nothing far from everyone
    assert (out[120:140, 10:30] == 80).all()


def test_the_ground_truth_panel_and_the_heatmap():
    gt = GroundTruth(frame=np.array([1, 1]), ids=np.array([1, 3]),
                     xy=np.array([[52.0, 61.0], [100.0, 80.0]]), wh=np.full((2, 2), np.nan))
    ann = Annotator(_tracks(), gt, trail=0, ids_up_to=10, heatmap=True, size=12)
    img = np.full((H, W, 3), 80, np.uint8)
    out = ann.frame(img, 1)
    assert out.shape == (H, 2 * W, 3)
    right = out[:, W:]
    assert _near(right, 52, 61, _GT, r=0) and _near(right, 100, 80, _GT, r=0)
    assert (right[120:140, 150:180] == 80).all()  # no heatmap on the panel
    left = out[:, :W]
    assert not (left[60:70, 45:60] == 80).all()  # warm where people are
    assert (left[140:149, 0:20] == 80).all()      # nothing where nobody is


def _video(path, frames=6) -> None:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (W, H))
    assert w.isOpened()
    for f in range(frames):
        w.write(np.full((H, W, 3), 60 + 10 * f, np.uint8))
    w.release()




def test_draw_writes_a_video_that_reads_back(tmp_path, run_cli):
    video, tracks, gt = tmp_path / "in.avi", tmp_path / "t.csv", tmp_path / "gt.csv"
    _video(video)
    write_tracks(tracks, _tracks())
    write_ground_truth(gt, GroundTruth(frame=np.array([0, 1]), ids=np.array([1, 1]),
                                       xy=np.array([[40.0, 50.0], [50.0, 50.0]]),
                                       wh=np.full((2, 2), np.nan)))
    out = tmp_path / "a.mp4"
    code, stdout, err = run_cli("draw", video, tracks, "--out", out, "--gt", gt)
    assert code == 0, err
    assert "4 frames" in stdout and "draw: 4/4 frames" in err  # the tracks' 4 frames
    cap = cv2.VideoCapture(str(out))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
    ok, img = cap.read()
    cap.release()
    assert ok and img.shape == (H, 2 * W, 3)
    bg = img[130:145, 5:25].astype(int).mean(axis=(0, 1))
    at = img[47:54, 37:44].astype(int).mean(axis=(0, 1))  # id 1 at frame 0
    assert np.abs(at - bg).sum() > 60


@pytest.mark.parametrize(("extra", "words"), [
    (["--out", "{tmp}/a.mkv"], ["a.mkv", ".mp4 or .avi"]),
    (["--out", "{tmp}/a.mp4", "--trail", "-1"], ["--trail -1"]),
    (["--out", "{tmp}/a.mp4", "--frames", "0"], ["--frames 0"]),
])
def test_bad_arguments_are_one_line(tmp_path, run_cli, extra, words):
    video, tracks = tmp_path / "in.avi", tmp_path / "t.csv"
    _video(video)
    write_tracks(tracks, _tracks())
    code, _, err = run_cli("draw", video, tracks, *[e.format(tmp=tmp_path) for e in extra])
    assert code == 2 and err.count("\n") == 1
    for w in words:
        assert w in err


def test_tracks_of_another_video_are_refused(tmp_path, run_cli):
    video, tracks = tmp_path / "in.avi", tmp_path / "t.csv"
    _video(video)
    t = _tracks()
    write_tracks(tracks, Tracks(frame=t.frame, ids=t.ids, xy=t.xy + 5000, wh=t.wh,
                                score=t.score, state=t.state))
    code, _, err = run_cli("draw", video, tracks, "--out", tmp_path / "a.mp4")
    assert code == 2 and "outside the 200x150 video" in err
