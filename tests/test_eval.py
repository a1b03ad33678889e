"""crowdtrack.eval: acc@T, CLEAR, Identity and HOTA on hand-computed cases, and the CLI."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from crowdtrack import cli
from crowdtrack.eval import (
    ALPHAS,
    checks,
    draw_accuracy_plot,
    evaluate,
    format_per_target,
    format_summary,
    max_weight_matching,
    similarity,
)
from crowdtrack.eval.accuracy import lost_run_length, per_target
from crowdtrack.eval.candidates import candidate_pairs, estimate_pairs
from crowdtrack.io.tables import (
    GroundTruth,
    Seeds,
    Tracks,
    write_ground_truth,
    write_seeds,
    write_tracks,
)

# --------------------------------------------------------------------------- helpers


def gt_of(rows) -> GroundTruth:
    """Ground truth from ``(frame, id, x, y)`` tuples."""
    a = np.asarray(rows, np.float64).reshape(-1, 4)
    xy = a[:, 2:4]
    return GroundTruth(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), xy,
                       np.full_like(xy, 12.0))


def tracks_of(rows) -> Tracks:
    """Tracks from ``(frame, id, x, y)`` tuples."""
    a = np.asarray(rows, np.float64).reshape(-1, 4)
    xy = a[:, 2:4]
    n = a.shape[0]
    return Tracks(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), xy,
                  np.full_like(xy, 12.0), np.ones(n))


def as_tracks(gt: GroundTruth) -> Tracks:
    return Tracks(gt.frame, gt.ids, gt.xy, np.full_like(gt.xy, 12.0), np.ones(len(gt)))


def random_gt(rng, people=60, frames=40, size=250.0) -> GroundTruth:
    """Random walkers in a small square (dense: many neighbours within 2T)."""
    pos = rng.uniform(0, size, (people, 2))[None] + np.cumsum(
        rng.normal(0, 1.5, (frames, people, 2)), axis=0
    )
    fr, ids = np.meshgrid(np.arange(frames), np.arange(people), indexing="ij")
    enter = rng.integers(0, frames // 2, people)
    enter[: people // 2] = 0
    keep = fr >= enter[None]
    return gt_of(np.column_stack([fr[keep], ids[keep] + 1, pos[keep]]))


# --------------------------------------------------------------------------- building blocks


def test_similarity_is_half_at_threshold():
    s = similarity(np.array([0.0, 7.5, 15.0, 30.0, 45.0]), 15.0)
    np.testing.assert_allclose(s, [1.0, 0.75, 0.5, 0.0, 0.0])


def test_candidate_pairs_match_brute_force():
    rng = np.random.default_rng(3)
    gf = rng.integers(0, 5, 300)
    tf = rng.integers(0, 5, 280)
    gxy = rng.uniform(0, 200, (300, 2))
    txy = rng.uniform(0, 200, (280, 2))
    gi, ti, d = candidate_pairs(gf, gxy, tf, txy, 25.0)
    full = np.hypot(*(gxy[:, None] - txy[None]).transpose(2, 0, 1))
    want = np.argwhere((full <= 25.0) & (gf[:, None] == tf[None]))
    np.testing.assert_array_equal(np.column_stack([gi, ti]), want)
    np.testing.assert_allclose(d, full[want[:, 0], want[:, 1]])


def test_estimate_pairs_counts_candidate_pairs():
    rng = np.random.default_rng(4)
    gf, tf = rng.integers(0, 20, 4000), rng.integers(0, 20, 4000)
    gxy, txy = rng.uniform(0, 300, (4000, 2)), rng.uniform(0, 300, (4000, 2))
    exact = candidate_pairs(gf, gxy, tf, txy, 20.0)[0].size
    assert estimate_pairs(gf, gxy, tf, txy, 20.0) == exact  # sample covers every row
    assert estimate_pairs(gf, gxy, tf, txy, 20.0, sample=1000) == pytest.approx(exact, rel=0.15)


@pytest.mark.parametrize("dense_limit", [4_000_000, 4])
def test_matching_equals_dense_assignment(dense_limit):
    rng = np.random.default_rng(11)
    for _ in range(300):
        nr, nc = rng.integers(1, 14, 2)
        w = np.where(rng.random((nr, nc)) < 0.5 * rng.random(), rng.random((nr, nc)) + 0.01, 0)
        r, c = np.nonzero(w)
        pick = max_weight_matching(r * 5 - 3, c + 100, w[r, c], dense_limit=dense_limit)
        a, b = linear_sum_assignment(w, maximize=True)
        assert w[r[pick], c[pick]].sum() == pytest.approx(w[a, b].sum(), abs=1e-12)
        assert np.unique(r[pick]).size == pick.sum() == np.unique(c[pick]).size


def test_lost_run_length_rule():
    # max(10 frames, 10% of presence), but never more than the presence itself
    np.testing.assert_array_equal(
        lost_run_length(np.array([4, 10, 50, 100, 101, 300])), [4, 10, 10, 10, 11, 30]
    )


def test_per_target_lost_for_good():
    # target 7: 30 frames, hit until frame 17, then 12 misses (>= 10) -> lost from 18
    # target 8: 30 frames, misses at 3..5 and the last 9 frames (< 10) -> not lost
    # target 9: 5 frames, all missed -> lost (the run is its whole presence)
    f = np.r_[np.arange(30), np.arange(30), np.arange(5)]
    ids = np.r_[np.full(30, 7), np.full(30, 8), np.full(5, 9)]
    hit7 = np.arange(30) < 18
    hit8 = ~np.isin(np.arange(30), [3, 4, 5]) & (np.arange(30) < 21)
    hit = np.r_[hit7, hit8, np.zeros(5, bool)]
    order = np.random.default_rng(0).permutation(f.size)  # input order must not matter
    t = per_target(f[order], ids[order], hit[order])
    np.testing.assert_array_equal(t.ids, [7, 8, 9])
    np.testing.assert_array_equal(t.frames, [30, 30, 5])
    np.testing.assert_array_equal(t.hits, [18, 18, 0])
    np.testing.assert_array_equal(t.first_miss, [18, 3, 0])
    np.testing.assert_array_equal(t.lost_for_good, [True, False, True])
    np.testing.assert_array_equal(t.lost_from, [18, -1, 0])


# --------------------------------------------------------------------------- identity


def test_ground_truth_against_itself_is_perfect():
    gt = random_gt(np.random.default_rng(5))
    r = evaluate(gt, as_tracks(gt))
    assert all(v == 1.0 for v in r.accuracy.values())
    np.testing.assert_array_equal(r.curve, np.ones(30))
    assert r.clear.mota == r.identity.idf1 == r.hota.hota == 1.0
    assert r.hota.deta == r.hota.assa == r.hota.loca == 1.0
    assert r.clear.idsw == r.clear.frag == r.clear.fp == r.clear.fn == 0
    assert r.clear.motp_px == 0.0 and r.lost_count == 0
    assert r.clear.mt == r.gt_ids


# --------------------------------------------------------------------------- hand-computed cases
#
# T = 15 px, so a CLEAR/Identity match is d <= 15 and similarity s = 1 - d/30.


def test_hand_case_shift_and_missing_point():
    # Target 1 at (0,0) and target 2 at (100,0), frames 0..3 (8 gt points).
    # Track 1: exact in frames 0,1; 13 px off in frames 2,3. Track 2: exact, no row in frame 2.
    gt = gt_of([(f, i, x, 0) for f in range(4) for i, x in ((1, 0), (2, 100))])
    tr = tracks_of(
        [(0, 1, 0, 0), (1, 1, 0, 0), (2, 1, 13, 0), (3, 1, 13, 0),
         (0, 2, 100, 0), (1, 2, 100, 0), (3, 2, 100, 0)]
    )
    r = evaluate(gt, tr)
    # acc: hits within 5 or 10 px: 2 (track 1) + 3 (track 2) = 5 of 8; within 15 or 20: 7 of 8
    assert r.accuracy == {5.0: 5 / 8, 10.0: 5 / 8, 15.0: 7 / 8, 20.0: 7 / 8}
    assert r.curve[11] == 5 / 8 and r.curve[12] == 7 / 8  # T = 12 misses, 13 hits (d <= T)
    # CLEAR: 7 matches, 1 miss, no false positive, no switch -> MOTA = 7/8
    assert (r.clear.tp, r.clear.fn, r.clear.fp, r.clear.idsw) == (7, 1, 0, 0)
    assert r.clear.mota == pytest.approx(7 / 8)
    assert r.clear.motp_px == pytest.approx(26 / 7)  # (13 + 13) / 7
    assert r.clear.frag == 1  # target 2 is matched in frames 0-1, then again in 3
    assert (r.clear.mt, r.clear.pt, r.clear.ml) == (1, 1, 0)  # 4/4 > 0.8, 3/4 in 0.2..0.8
    # Identity: IDTP 7 (4 + 3), IDFN 1, IDFP 0 -> IDF1 = 7 / 7.5
    assert (r.identity.idtp, r.identity.idfn, r.identity.idfp) == (7, 1, 0)
    assert r.identity.idf1 == pytest.approx(14 / 15)
    # HOTA: the 13 px points have s = 17/30 = 0.567, a match for alpha 0.05..0.55 (11 alphas).
    # alpha <= 0.55: TP 7, FN 1, FP 0 -> DetA 7/8; AssA = (4 * 4/4 + 3 * 3/4) / 7 = 6.25/7
    # alpha >= 0.60: TP 5, FN 3, FP 2 -> DetA 5/10; pair (1,1) has 2 matches of 4+4 dets ->
    #   2/(4+4-2) = 1/3, pair (2,2) 3/(4+3-3) = 3/4 -> AssA = (2/3 + 9/4) / 5
    low, high = (7 / 8, 6.25 / 7), (0.5, (2 / 3 + 9 / 4) / 5)
    assert r.hota.deta == pytest.approx((11 * low[0] + 8 * high[0]) / 19)
    assert r.hota.assa == pytest.approx((11 * low[1] + 8 * high[1]) / 19)
    assert r.hota.hota == pytest.approx(
        (11 * math.sqrt(low[0] * low[1]) + 8 * math.sqrt(high[0] * high[1])) / 19
    )
    # LocA: alpha <= 0.55 mean s = (5 + 2 * 17/30) / 7; alpha >= 0.6: 1
    assert r.hota.loca == pytest.approx((11 * (5 + 34 / 30) / 7 + 8 * 1.0) / 19)
    assert r.lost_count == 0


def test_hand_case_id_swap_halfway():
    # Targets 1 at (0,0) and 2 at (40,0), frames 0..3 (40 px > 2T: no cross candidates).
    # The tracker swaps their ids from frame 2 on.
    gt = gt_of([(f, i, x, 0) for f in range(4) for i, x in ((1, 0), (2, 40))])
    tr = tracks_of(
        [(f, i if f < 2 else 3 - i, x, 0) for f in range(4) for i, x in ((1, 0), (2, 40))]
    )
    r = evaluate(gt, tr)
    # same-id: frames 2,3 are 40 px off for both -> 4 of 8 at every T
    assert set(r.accuracy.values()) == {0.5}
    # CLEAR: every point matched (8 TP), both gt ids switch once -> MOTA = (8 - 2) / 8
    assert (r.clear.tp, r.clear.fn, r.clear.fp, r.clear.idsw, r.clear.frag) == (8, 0, 0, 2, 0)
    assert r.clear.mota == 0.75
    # Identity: every (gt, track) pair co-occurs 2 frames -> IDTP 4 of 8 -> IDF1 0.5
    assert r.identity.idtp == 4 and r.identity.idf1 == 0.5
    # HOTA: all s = 1, DetA 1; each of the 4 pairs: 2 matches / (4 + 4 - 2) -> AssA 1/3
    assert r.hota.deta == 1.0
    assert r.hota.assa == pytest.approx(1 / 3)
    assert r.hota.hota == pytest.approx(math.sqrt(1 / 3))
    # a final run of 2 misses out of 4 frames is not "lost for good" (needs all 4)
    assert r.lost_count == 0


def test_hand_case_missing_target_and_false_track():
    # Targets 1 (0,0) and 2 (100,0) in frames 0..3; target 3 (200,0) enters at frame 2.
    # Tracks: 1 exact; nothing for 2; 3 exact; a false track 9 at (300,0) in frames 0..3.
    gt = gt_of([(f, i, x, 0) for f in range(4) for i, x in ((1, 0), (2, 100))]
               + [(2, 3, 200, 0), (3, 3, 200, 0)])
    tr = tracks_of([(f, 1, 0, 0) for f in range(4)] + [(f, 9, 300, 0) for f in range(4)]
                   + [(2, 3, 200, 0), (3, 3, 200, 0)])
    r = evaluate(gt, tr)
    # seeded = ids at frame 0 = {1, 2}: 4 hits of 8 gt points
    assert r.seeded_targets == 2 and r.seeded_points == 8
    assert set(r.accuracy.values()) == {0.5}
    assert r.lost_count == 1 and r.lost_share == 0.5  # target 2, never tracked
    # CLEAR: TP 6 (4 + 2), FN 4 (target 2), FP 4 (track 9) -> MOTA = (6 - 4) / 10
    assert (r.clear.tp, r.clear.fn, r.clear.fp, r.clear.idsw) == (6, 4, 4, 0)
    assert r.clear.mota == pytest.approx(0.2)
    assert (r.clear.mt, r.clear.pt, r.clear.ml) == (2, 0, 1)
    # Identity: IDTP 6, IDFN 4, IDFP 4 -> 6 / (6 + 4)
    assert r.identity.idf1 == pytest.approx(0.6)
    # seeding from a seeds file with all three ids: (4 + 0 + 2) of 10
    r3 = evaluate(gt, tr, seeds_ids=[1, 2, 3])
    assert r3.accuracy[15.0] == pytest.approx(0.6) and r3.seeded_from == "seeds"
    t = r3.targets
    np.testing.assert_array_equal(t.ids, [1, 2, 3])
    np.testing.assert_array_equal(t.lost_for_good, [False, True, False])
    np.testing.assert_array_equal(t.first_miss, [-1, 0, -1])


def test_hand_case_clear_keeps_previous_match():
    # Targets 1 at (0,0) and 2 at (10,0), frames 0,1. Frame 0: tracks exact.
    # Frame 1: track 1 at (9,0), track 2 at (1,0). By distance alone 1<->track 2 and
    # 2<->track 1 (d = 1 each) would win; CLEAR first keeps last frame's pairs (d = 9 each).
    gt = gt_of([(0, 1, 0, 0), (0, 2, 10, 0), (1, 1, 0, 0), (1, 2, 10, 0)])
    tr = tracks_of([(0, 1, 0, 0), (0, 2, 10, 0), (1, 1, 9, 0), (1, 2, 1, 0)])
    r = evaluate(gt, tr)
    assert r.clear.idsw == 0 and r.clear.tp == 4 and r.clear.mota == 1.0
    assert r.clear.motp_px == pytest.approx(18 / 4)
    assert r.accuracy[5.0] == 0.5 and r.accuracy[10.0] == 1.0


def test_no_tracks_scores_zero():
    gt = gt_of([(f, 1, 0, 0) for f in range(3)])
    r = evaluate(gt, tracks_of([]))
    assert r.accuracy[15.0] == 0.0 and r.clear.mota == 0.0 and r.hota.hota == 0.0
    assert r.clear.fn == 3 and r.lost_count == 1
    assert r.to_dict()["clear"]["motp_px"] is None  # NaN -> null in JSON


def test_evaluate_rejects_bad_arguments():
    gt = gt_of([(0, 1, 0, 0)])
    with pytest.raises(ValueError, match="threshold"):
        evaluate(gt, tracks_of([(0, 1, 0, 0)]), threshold=0)
    with pytest.raises(ValueError, match="repeat"):
        evaluate(gt, tracks_of([(0, 1, 0, 0), (0, 1, 1, 0)]))
    with pytest.raises(ValueError, match="seeded"):
        evaluate(gt, tracks_of([(0, 1, 0, 0)]), seeds_ids=[5])


def test_alphas_are_trackevals():
    np.testing.assert_array_equal(ALPHAS, np.arange(0.05, 0.99, 0.05))  # bit for bit
    np.testing.assert_allclose(ALPHAS, np.linspace(0.05, 0.95, 19))


# --------------------------------------------------------------------------- reports


def test_summary_and_per_target_tables():
    gt = gt_of([(f, i, x, 0) for f in range(4) for i, x in ((1, 0), (2, 100))])
    r = evaluate(gt, tracks_of([(f, 1, 0, 0) for f in range(4)]))
    text = format_summary(r, gt_name="gt.csv", tracks_name="tr.csv")
    for word in ("acc@5", "acc@20", "MOTA", "IDF1", "HOTA", "DetA", "AssA", "lost for good",
                 "gt.csv", "tr.csv"):
        assert word in text
    lines = format_per_target(r).splitlines()
    assert lines[0].split()[:4] == ["id", "frames", "hits", "acc@15"]
    assert lines[1].split() == ["1", "4", "4", "1.0000", "0", "3", "-", "-", "no"]
    assert lines[2].split() == ["2", "4", "0", "0.0000", "0", "3", "0", "0", "yes"]


def test_plot_image_has_curve_and_axes():
    t = np.arange(1, 31)
    img = draw_accuracy_plot({"a": (t, 1 - np.exp(-t / 5))}, threshold=15, size=(800, 500))
    assert img.shape == (500, 800, 3) and img.dtype == np.uint8
    blue = (np.abs(img.astype(int) - [180, 119, 31]).sum(axis=2) < 60).sum()
    assert blue > 500  # the curve is drawn
    assert (img < 100).all(axis=2).sum() > 2000  # axes, ticks, labels


# --------------------------------------------------------------------------- command line




@pytest.fixture
def scene_files(tmp_path):
    """A small scene: gt.csv, tracks.csv (gt + 2 px noise, a few dropped rows), seeds.csv."""
    rng = np.random.default_rng(2)
    gt = random_gt(rng, people=20, frames=30, size=400)
    keep = rng.random(len(gt)) > 0.05
    tr = Tracks(gt.frame[keep], gt.ids[keep], gt.xy[keep] + rng.normal(0, 2, (keep.sum(), 2)),
                np.full((keep.sum(), 2), 12.0), np.ones(keep.sum()))
    write_ground_truth(tmp_path / "gt.csv", gt)
    write_tracks(tmp_path / "tracks.csv", tr)
    g0 = gt.frame == 0
    write_seeds(tmp_path / "seeds.csv", Seeds(gt.ids[g0], gt.xy[g0], np.full((g0.sum(), 2), 12.0)))
    return tmp_path


def test_cli_table(run_cli, scene_files):
    code, out, err = run_cli("eval", "--gt", scene_files / "gt.csv",
                             "--tracks", scene_files / "tracks.csv", "--per-target")
    assert code == 0 and err == ""
    assert "acc@15" in out and "MOTA" in out and "HOTA" in out
    assert out.count(" no") + out.count(" yes") >= 10  # per-target lines


def test_cli_json_and_plot(run_cli, scene_files):
    png = scene_files / "acc.png"
    code, out, err = run_cli("eval", "--gt", scene_files / "gt.csv", "--tracks",
                             scene_files / "tracks.csv", "--seeds", scene_files / "seeds.csv",
                             "--json", "--plot", png, "--per-target", "--threshold", "10")
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert doc["schema"] == "crowdtrack.eval/1" and doc["threshold_px"] == 10.0
    assert list(doc["accuracy"]) == ["acc@5", "acc@10", "acc@15", "acc@20"]
    assert doc["curve"]["threshold_px"] == [float(t) for t in range(1, 31)]
    assert doc["seeded_from"] == "seeds"
    assert set(doc["clear"]) >= {"mota", "motp_px", "idsw", "frag", "mt", "pt", "ml"}
    assert set(doc["identity"]) == {"idf1", "idp", "idr", "idtp", "idfn", "idfp"}
    assert set(doc["hota"]) >= {"HOTA", "DetA", "AssA", "LocA"}
    assert 0.8 < doc["accuracy"]["acc@10"] <= 1.0
    assert len(doc["per_target"]) == doc["counts"]["seeded_targets"]
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 200


def _write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


BAD_INPUT = [
    # (what, gt text, tracks text, words expected in the message)
    ("missing column", "frame,id,x,y\n0,1,0,0\n", "frame,id,x,y,score\n0,1,0,0,1\n",
     ["tracks.csv", "missing columns", "'w'", "'h'"]),
    ("non-numeric", "frame,id,x,y\n0,1,0,zero\n", "frame,id,x,y,w,h,score\n0,1,0,0,9,9,1\n",
     ["gt.csv", "line 2", "not a number"]),
    ("empty file", "", "frame,id,x,y,w,h,score\n0,1,0,0,9,9,1\n", ["gt.csv", "empty"]),
    ("header only", "frame,id,x,y\n0,1,0,0\n", "frame,id,x,y,w,h,score\n",
     ["tracks.csv", "no track rows"]),
    ("frames beyond gt", "frame,id,x,y\n0,1,0,0\n1,1,0,0\n",
     "frame,id,x,y,w,h,score\n0,1,0,0,9,9,1\n5,1,0,0,9,9,1\n",
     ["tracks.csv", "frame 5", "ends at frame 1", "another video"]),
    ("no common id", "frame,id,x,y\n0,1,0,0\n0,2,50,50\n",
     "frame,id,x,y,w,h,score\n0,7,0,0,9,9,1\n0,8,50,50,9,9,1\n",
     ["tracks.csv", "no track id", "another video"]),
    ("far outside", "frame,id,x,y\n0,1,0,0\n0,2,50,50\n1,1,0,0\n",
     "frame,id,x,y,w,h,score\n1,1,0,0,9,9,1\n0,1,4000,4000,9,9,1\n0,2,4050,4050,9,9,1\n",
     ["tracks.csv", "outside the ground truth's extent", "another video"]),
    ("frame 0 far", "frame,id,x,y\n0,1,0,0\n0,2,500,500\n",
     "frame,id,x,y,w,h,score\n0,1,400,300,9,9,1\n0,2,100,200,9,9,1\n",
     ["tracks.csv", "frame 0", "another video"]),
    ("no frame 0", "frame,id,x,y\n3,1,0,0\n", "frame,id,x,y,w,h,score\n3,1,0,0,9,9,1\n",
     ["gt.csv", "frame 0", "--seeds"]),
]


@pytest.mark.parametrize(("what", "gt_text", "tr_text", "words"), BAD_INPUT,
                         ids=[b[0] for b in BAD_INPUT])
def test_cli_bad_input(run_cli, tmp_path, what, gt_text, tr_text, words):
    gt = _write(tmp_path / "gt.csv", gt_text)
    tr = _write(tmp_path / "tracks.csv", tr_text)
    code, out, err = run_cli("eval", "--gt", gt, "--tracks", tr)
    assert code == 2, what
    assert out == ""
    assert err.startswith("crowdtrack eval: error: ") and err.count("\n") == 1
    assert "Traceback" not in err
    for w in words:
        assert w in err, (what, err)


def test_cli_bad_seeds_threshold_and_plot(run_cli, scene_files):
    gt, tr = scene_files / "gt.csv", scene_files / "tracks.csv"
    seeds = _write(scene_files / "other.csv", "id,x,y,w,h\n900,1,1,9,9\n901,5,5,9,9\n")
    code, _, err = run_cli("eval", "--gt", gt, "--tracks", tr, "--seeds", seeds)
    assert code == 2 and "other.csv" in err and "no seed id" in err
    code, _, err = run_cli("eval", "--gt", gt, "--tracks", tr, "--threshold", "-3")
    assert code == 2 and "--threshold" in err
    code, _, err = run_cli("eval", "--gt", gt, "--tracks", tr, "--plot",
                           scene_files / "nowhere" / "a.png")
    assert code == 2 and "--plot" in err and err.count("\n") == 1
    code, _, err = run_cli("eval", "--gt", scene_files / "missing.csv", "--tracks", tr)
    assert code == 2 and "missing.csv" in err and "no such file" in err


def test_cli_refuses_threshold_with_too_many_pairs(run_cli, scene_files, monkeypatch):
    monkeypatch.setattr(checks, "MAX_PAIRS", 1000)  # as if the scene were huge
    code, _, err = run_cli("eval", "--gt", scene_files / "gt.csv",
                           "--tracks", scene_files / "tracks.csv", "--threshold", "200")
    assert code == 2 and "--threshold 200" in err and "too many" in err


def test_cli_registers_eval_subcommand():
    try:
        parser = cli.build_parser()
    except ModuleNotFoundError as exc:
        if "crowdtrack.eval" in str(exc):
            raise
        pytest.skip(f"another subcommand module is missing: {exc}")
    help_text = parser.format_help()
    assert "eval" in help_text


# --------------------------------------------------------------------------- speed


def test_a_dense_scene_scores_as_its_noise_says():
    # 600 people x 100 frames in a 1920x1080 view, tracks with 3 px noise and 5% dropped
    # rows: acc@15 is the share of rows kept. (How fast evaluate is at 2,000 people x 300
    # frames is a benchmark matter: crowdtrack bench tracker times it with the tracker.)
    rng = np.random.default_rng(0)
    n, f = 600, 100
    pos = rng.uniform(0, [1920, 1080], (n, 2))[None] + (
        np.arange(f)[:, None, None] * rng.normal(0, 1.5, (n, 2))[None]
    )
    fr, ids = np.meshgrid(np.arange(f), np.arange(n), indexing="ij")
    gt = GroundTruth(fr.ravel(), ids.ravel(), pos.reshape(-1, 2), np.full((n * f, 2), 12.0))
    keep = rng.random(n * f) > 0.05
    xy = gt.xy[keep] + rng.normal(0, 3, (keep.sum(), 2))
    tr = Tracks(gt.frame[keep], gt.ids[keep], xy, np.full_like(xy, 12.0), np.ones(keep.sum()))
    r = evaluate(gt, tr)
    assert r.accuracy[15.0] == pytest.approx(0.95, abs=0.01)
    assert r.clear.tp + r.clear.fn == n * f
