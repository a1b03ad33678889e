"""crowdtrack.eval's MOT metrics agree with TrackEval (the reference implementation).

TrackEval is only the test oracle: it is fed the same point similarity
``s = max(0, 1 - d / 2T)`` as dense per-frame matrices, in its own per-sequence
``data`` layout, and must give the same HOTA, DetA, AssA, LocA, MOTA, MOTP,
IDF1, IDSW, Frag and MT/PT/ML as :func:`crowdtrack.eval.evaluate` to 1e-6.
"""

from __future__ import annotations

import numpy as np
import pytest

from crowdtrack.eval import evaluate, similarity
from crowdtrack.io.tables import GroundTruth, Tracks

trackeval = pytest.importorskip(
    "trackeval",
    reason="TrackEval is the reference for MOTA/IDF1/HOTA: pip install --no-deps trackeval==1.3.0",
)

TOL = 1e-6


def trackeval_data(gt: GroundTruth, tracks: Tracks, threshold: float) -> dict:
    """TrackEval's per-sequence ``data`` dict: 0-based contiguous ids, dense similarities."""
    frames = int(max(gt.frame.max(initial=0), tracks.frame.max(initial=0))) + 1
    g_lab, g_idx = np.unique(gt.ids, return_inverse=True)
    t_lab, t_idx = np.unique(tracks.ids, return_inverse=True)
    data = {
        "gt_ids": [],
        "tracker_ids": [],
        "similarity_scores": [],
        "num_timesteps": frames,
        "num_gt_dets": len(gt),
        "num_tracker_dets": len(tracks),
        "num_gt_ids": int(g_lab.size),
        "num_tracker_ids": int(t_lab.size),
    }
    for t in range(frames):
        g, k = gt.frame == t, tracks.frame == t
        data["gt_ids"].append(g_idx[g])
        data["tracker_ids"].append(t_idx[k])
        d = np.linalg.norm(gt.xy[g][:, None, :] - tracks.xy[k][None, :, :], axis=2)
        data["similarity_scores"].append(similarity(d, threshold))
    return data


def reference(gt: GroundTruth, tracks: Tracks, threshold: float):
    data = trackeval_data(gt, tracks, threshold)
    config = {"THRESHOLD": 0.5, "PRINT_CONFIG": False}
    hota = trackeval.metrics.HOTA().eval_sequence(data)
    clear = trackeval.metrics.CLEAR(config).eval_sequence(data)
    ident = trackeval.metrics.Identity(config).eval_sequence(data)
    return hota, clear, ident


def assert_agrees(gt: GroundTruth, tracks: Tracks, threshold: float = 15.0) -> None:
    r = evaluate(gt, tracks, seeds_ids=np.unique(gt.ids), threshold=threshold)
    hota, clear, ident = reference(gt, tracks, threshold)
    ours = {
        "HOTA": r.hota.hota, "DetA": r.hota.deta, "AssA": r.hota.assa, "LocA": r.hota.loca,
        "DetRe": r.hota.detre, "DetPr": r.hota.detpr, "AssRe": r.hota.assre,
        "AssPr": r.hota.asspr,
        "MOTA": r.clear.mota, "MODA": r.clear.moda, "MOTP": r.clear.motp,
        "CLR_TP": r.clear.tp, "CLR_FN": r.clear.fn, "CLR_FP": r.clear.fp,
        "IDSW": r.clear.idsw, "Frag": r.clear.frag,
        "MT": r.clear.mt, "PT": r.clear.pt, "ML": r.clear.ml,
        "IDF1": r.identity.idf1, "IDP": r.identity.idp, "IDR": r.identity.idr,
        "IDTP": r.identity.idtp,
    }
    theirs = {k: float(np.mean(hota[k])) for k in list(ours)[:8]}
    theirs.update({k: float(clear[k]) for k in list(ours)[8:19]})
    theirs.update({k: float(ident[k]) for k in list(ours)[19:]})
    bad = {k: (ours[k], theirs[k]) for k in ours if abs(ours[k] - theirs[k]) > TOL}
    assert not bad, f"crowdtrack vs TrackEval: {bad}"
    np.testing.assert_allclose(r.hota.hota_alpha, hota["HOTA"], atol=TOL)
    np.testing.assert_allclose(r.hota.assa_alpha, hota["AssA"], atol=TOL)
    # MOTP in px is the same matches' mean distance: 2T (1 - mean similarity)
    if r.clear.tp:
        assert r.clear.motp_px == pytest.approx(2 * threshold * (1 - clear["MOTP"]), abs=TOL)


def perturbed_scene(seed: int, *, people=30, frames=40, size=200.0, noise=4.0, drop=0.15,
                    swaps=4, false=30, blank=2):
    """Random walkers (entering and leaving) and a tracker's imperfect output of them.

    Tracks get Gaussian ``noise`` px, ``drop`` share of rows removed, ``swaps`` id
    swaps from a random frame on, ``false`` false points of 3 spurious ids, and
    ``blank`` frames with no track at all (TrackEval's "previous timestep" skips them).
    """
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, size, (people, 2))[None] + np.cumsum(
        rng.normal(0, 2.0, (frames, people, 2)), axis=0
    )
    fr, col = np.meshgrid(np.arange(frames), np.arange(people), indexing="ij")
    enter = rng.integers(0, frames // 2, people)
    leave = rng.integers(frames // 2, frames + 1, people)
    enter[: people // 2] = 0
    live = (fr >= enter[None]) & (fr < leave[None])
    gid = col[live] + 10
    gt = GroundTruth(fr[live], gid, pos[live], np.full((live.sum(), 2), 12.0))

    keep = rng.random(len(gt)) > drop
    keep &= ~np.isin(gt.frame, rng.choice(frames, blank, replace=False))
    tf, tid = gt.frame[keep], gt.ids[keep].copy()
    txy = gt.xy[keep] + rng.normal(0, noise, (keep.sum(), 2))
    for _ in range(swaps):
        a, b = rng.choice(np.unique(gid), 2, replace=False)
        after = tf >= rng.integers(0, frames)
        ia, ib = after & (tid == a), after & (tid == b)
        tid[ia], tid[ib] = b, a
    ff = rng.integers(0, frames, false)
    fid = 900 + rng.integers(0, 3, false)
    tf, tid = np.r_[tf, ff], np.r_[tid, fid]
    txy = np.r_[txy, rng.uniform(0, size, (false, 2))]
    _, first = np.unique(tf * 100_000 + tid, return_index=True)  # one row per (frame, id)
    tracks = Tracks(tf[first], tid[first], txy[first], np.full((first.size, 2), 12.0),
                    np.ones(first.size))
    return gt, tracks


@pytest.mark.parametrize("seed", range(12))
def test_agrees_with_trackeval_on_perturbed_scenes(seed):
    rng = np.random.default_rng(100 + seed)
    gt, tracks = perturbed_scene(
        seed,
        people=int(rng.integers(5, 45)),
        size=float(rng.choice([120.0, 250.0, 500.0])),  # dense to sparse
        noise=float(rng.uniform(1, 14)),
        drop=float(rng.uniform(0, 0.4)),
        swaps=int(rng.integers(0, 10)),
    )
    assert_agrees(gt, tracks, threshold=15.0)


@pytest.mark.parametrize("threshold", [4.0, 10.0, 30.0])
def test_agrees_with_trackeval_at_other_thresholds(threshold):
    gt, tracks = perturbed_scene(77, people=35, size=150.0, noise=6.0)
    assert_agrees(gt, tracks, threshold=threshold)


def test_agrees_with_trackeval_on_ground_truth_itself():
    gt, _ = perturbed_scene(5, people=40, size=120.0)
    assert_agrees(gt, Tracks(gt.frame, gt.ids, gt.xy, gt.wh, np.ones(len(gt))))


def test_agrees_with_trackeval_with_no_tracks_in_most_frames():
    gt, tracks = perturbed_scene(9, people=20, frames=30, blank=20, false=5)
    assert_agrees(gt, tracks)
