"""MOTChallenge text and JSON lines, both ways (``crowdtrack.io.formats``,
``crowdtrack convert``), and ``crowdtrack eval`` on them and on tracks without a score."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crowdtrack.io.formats import (
    file_format,
    read_ground_truth_file,
    read_tracks_file,
    write_ground_truth_file,
    write_tracks_file,
)
from crowdtrack.io.tables import GroundTruth, Tracks, read_tracks, write_ground_truth, write_tracks


def _tracks(rng, people=6, frames=5, states=True) -> Tracks:
    frame = np.repeat(np.arange(frames), people)
    ids = np.tile(np.arange(people) * 3 + 1, frames)
    xy = rng.uniform(20, 300, (len(frame), 2)).round(3)
    wh = rng.uniform(8, 20, (len(frame), 2)).round(2)
    score = rng.uniform(0, 1, len(frame)).round(4)
    state = (np.asarray(["active", "tentative", "lost"])[rng.integers(0, 3, len(frame))]
             if states else None)
    return Tracks(frame=frame, ids=ids, xy=xy, wh=wh, score=score, state=state)


def _same(a: Tracks, b: Tracks, state=True) -> None:
    oa, ob = np.lexsort((a.ids, a.frame)), np.lexsort((b.ids, b.frame))
    assert np.array_equal(a.frame[oa], b.frame[ob]) and np.array_equal(a.ids[oa], b.ids[ob])
    assert np.allclose(a.xy[oa], b.xy[ob], atol=2e-3)
    assert np.allclose(a.wh[oa], b.wh[ob], atol=1e-2)
    assert np.allclose(a.score[oa], b.score[ob], atol=1e-4)
    if state:
        assert np.array_equal(a.state[oa], b.state[ob])


def test_motchallenge_tracks_are_what_trackeval_reads_and_come_back(tmp_path):
    t = Tracks(frame=np.array([0, 0, 3]), ids=np.array([7, 2, 7]),
               xy=np.array([[10.0, 20.0], [50.5, 60.25], [12.0, 22.0]]),
               wh=np.array([[4.0, 6.0], [10.0, 12.0], [4.0, 6.0]]),
               score=np.array([0.5, 0.25, 1.0]))
    path = tmp_path / "res.txt"
    write_tracks_file(path, t)
    # by frame (from 1) then id; the top-left corner; conf; x, y, z unused
    assert path.read_text().splitlines() == [
        "1,2,45.500,54.250,10.00,12.00,0.2500,-1,-1,-1",
        "1,7,8.000,17.000,4.00,6.00,0.5000,-1,-1,-1",
        "4,7,10.000,19.000,4.00,6.00,1.0000,-1,-1,-1",
    ]
    back = read_tracks_file(path)
    _same(t, back, state=False)


@pytest.mark.parametrize("suffix", [".txt", ".jsonl", ".csv"])
def test_tracks_round_trip_through_every_format(tmp_path, suffix):
    t = _tracks(np.random.default_rng(1), states=suffix != ".txt")
    path = tmp_path / f"t{suffix}"
    write_tracks_file(path, t)
    back = read_tracks_file(path)
    _same(t, back, state=suffix != ".txt")
    assert file_format(path) == {".txt": "mot", ".jsonl": "jsonl", ".csv": "csv"}[suffix]


def test_jsonl_rows_are_objects_with_crowdtrack_columns(tmp_path):
    t = _tracks(np.random.default_rng(2), people=2, frames=1)
    path = tmp_path / "t.jsonl"
    write_tracks_file(path, t)
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    assert len(rows) == 2
    assert set(rows[0]) == {"frame", "id", "x", "y", "w", "h", "score", "state"}


def test_motchallenge_ground_truth_keeps_pedestrians_to_consider(tmp_path):
    path = tmp_path / "gt.txt"
    path.write_text(
        "1,1,10,20,4,6,1,1,1.0\n"      # a pedestrian: kept
        "1,2,30,40,4,6,0,1,1.0\n"      # not to consider: dropped
        "2,1,12,22,4,6,1,1,0.5\n"      # kept
        "2,3,50,50,4,6,1,7,1.0\n")     # a static person (class 7): dropped
    gt = read_ground_truth_file(path)
    assert gt.frame.tolist() == [0, 1] and gt.ids.tolist() == [1, 1]
    assert gt.xy.tolist() == [[12.0, 23.0], [14.0, 25.0]]
    assert gt.wh.tolist() == [[4.0, 6.0], [4.0, 6.0]]


def test_ground_truth_round_trips_and_points_need_a_box_for_mot(tmp_path, run_cli):
    gt = GroundTruth(frame=np.array([0, 0, 1]), ids=np.array([1, 2, 1]),
                     xy=np.array([[10.0, 20.0], [30.0, 40.0], [11.0, 21.0]]),
                     wh=np.full((3, 2), np.nan))
    src = tmp_path / "gt.csv"
    write_ground_truth(src, gt)
    for suffix in (".jsonl", ".csv"):
        write_ground_truth_file(tmp_path / f"g{suffix}", gt)
        back = read_ground_truth_file(tmp_path / f"g{suffix}")
        assert back.frame.tolist() == [0, 0, 1] and np.allclose(back.xy, gt.xy)
        assert np.isnan(back.wh).all()
    code, _, err = run_cli("convert", src, tmp_path / "g.txt", "--gt")
    assert code == 2 and "no box" in err and "--box" in err
    code, _, err = run_cli("convert", src, tmp_path / "g.txt", "--gt", "--box", "12x16")
    assert code == 0, err
    back = read_ground_truth_file(tmp_path / "g.txt")
    assert np.allclose(back.xy, gt.xy) and back.wh.tolist() == [[12.0, 16.0]] * 3


def test_convert_and_eval_agree_across_formats(tmp_path, run_cli):
    rng = np.random.default_rng(3)
    frames, people = 12, 15
    frame = np.repeat(np.arange(frames), people)
    ids = np.tile(np.arange(1, people + 1), frames)
    xy = (rng.uniform(50, 350, (people, 2))[None] + np.arange(frames)[:, None, None] * 2
          ).reshape(-1, 2)
    gt = GroundTruth(frame=frame, ids=ids, xy=xy, wh=np.full((len(frame), 2), 10.0))
    noisy = xy + rng.normal(0, 2, xy.shape)
    noisy[ids == 3] += 40  # one person tracked badly
    tracks = Tracks(frame=frame, ids=ids, xy=noisy, wh=np.full((len(frame), 2), 10.0),
                    score=np.ones(len(frame)))
    write_ground_truth(tmp_path / "gt.csv", gt)
    write_tracks(tmp_path / "tracks.csv", tracks)
    for a, b, extra in (("tracks.csv", "tracks.txt", []), ("gt.csv", "gt.txt", ["--gt"]),
                        ("tracks.csv", "tracks.jsonl", [])):
        code, _, err = run_cli("convert", tmp_path / a, tmp_path / b, *extra)
        assert code == 0 and "rows" in err
    # a CSV without the score column: every score 1
    (tmp_path / "noscore.csv").write_text("\n".join(
        ["frame,id,x,y,w,h"] + [f"{f},{i},{x:.3f},{y:.3f},10,10"
                                for f, i, (x, y) in zip(frame, ids, noisy, strict=True)]) + "\n")
    assert np.all(read_tracks(tmp_path / "noscore.csv").score == 1.0)
    docs = []
    for g, t in (("gt.csv", "tracks.csv"), ("gt.txt", "tracks.txt"),
                 ("gt.csv", "tracks.jsonl"), ("gt.txt", "noscore.csv")):
        code, out, err = run_cli("eval", "--gt", tmp_path / g, "--tracks", tmp_path / t, "--json")
        assert code == 0, err
        docs.append(json.loads(out))
    for d in docs[1:]:
        assert d["accuracy"] == pytest.approx(docs[0]["accuracy"], abs=1e-6)
        assert d["clear"]["mota"] == pytest.approx(docs[0]["clear"]["mota"], abs=1e-6)
        assert d["identity"]["idf1"] == pytest.approx(docs[0]["identity"]["idf1"], abs=1e-6)
    assert docs[0]["accuracy"]["acc@15"] == pytest.approx(14 / 15, abs=1e-6)


BAD = [
    ("mot text field", "res.txt", "1,1,10,20,4,6,1,-1,-1,-1\n2,1,ten,20,4,6,1,-1,-1,-1\n",
     ["res.txt", "line 2", "field 3", "'ten'"]),
    ("mot frame 0", "res.txt", "0,1,10,20,4,6,1,-1,-1,-1\n",
     ["line 1", "frame 0", "count from 1"]),
    ("mot short line", "res.txt", "1,1,10,20\n", ["line 1", "4 fields", "at least 7"]),
    ("mot ragged", "res.txt", "1,1,10,20,4,6,1,-1,-1,-1\n1,2,10,20,4,6,1\n",
     ["line 2", "7 fields", "10 like line 1"]),
    ("mot id twice", "res.txt", "1,1,10,20,4,6,1,-1,-1,-1\n1,1,11,20,4,6,1,-1,-1,-1\n",
     ["line 2", "id 1 twice in frame 1"]),
    ("jsonl not json", "t.jsonl", '{"frame": 0, "id": 1, "x": 1, "y": 2, "w": 3, "h": 4}\n{oops\n',
     ["t.jsonl", "line 2", "not JSON"]),
    ("jsonl missing key", "t.jsonl", '{"frame": 0, "id": 1, "x": 1, "y": 2, "w": 3}\n',
     ["line 1", "no 'h'"]),
    ("jsonl bad state", "t.jsonl",
     '{"frame": 0, "id": 1, "x": 1, "y": 2, "w": 3, "h": 4, "state": "gone"}\n',
     ["line 1", "state 'gone'", "tentative"]),
    ("jsonl score on some", "t.jsonl",
     '{"frame": 0, "id": 1, "x": 1, "y": 2, "w": 3, "h": 4, "score": 1}\n'
     '{"frame": 0, "id": 2, "x": 1, "y": 2, "w": 3, "h": 4}\n',
     ["line 2", "'score' is in some lines"]),
]


@pytest.mark.parametrize(("what", "name", "text", "words"), BAD, ids=[b[0] for b in BAD])
def test_bad_files_get_one_line_naming_the_problem(tmp_path, run_cli, what, name, text, words):
    (tmp_path / name).write_text(text)
    code, _, err = run_cli("convert", tmp_path / name, tmp_path / "out.csv")
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


def test_the_format_comes_from_the_first_line_when_the_extension_says_nothing(tmp_path):
    (tmp_path / "a.dat").write_text("1,1,10,20,4,6,1,-1,-1,-1\n")
    (tmp_path / "b.dat").write_text('{"frame": 0}\n')
    (tmp_path / "c.dat").write_text("frame,id,x,y,w,h,score\n")
    assert [file_format(tmp_path / n) for n in ("a.dat", "b.dat", "c.dat")] == [
        "mot", "jsonl", "csv"]
    with pytest.raises(Exception, match="cannot tell the format"):
        file_format(tmp_path / "missing.dat")
    assert file_format(tmp_path / "a.dat", "csv") == "csv"
