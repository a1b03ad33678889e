"""CLEAR MOT metrics (MOTA, MOTP, id switches, fragmentations, MT/PT/ML) on points.

Follows TrackEval's ``CLEAR.eval_sequence`` exactly, on the sparse candidate
graph instead of dense per-frame matrices. A ground-truth and a track point may
match when their similarity ``s = max(0, 1 - d / 2T)`` is ``>= 0.5`` (that is
``d <= T``). In each frame the matching maximises ``1000 * (pairs continuing the
previous frame's match of that ground-truth id) + sum of s``. "Previous frame"
is the previous frame that has both ground-truth and track points, as in
TrackEval. An id switch is a ground-truth id matched to a track id other than
the one it was last matched to (any number of frames before).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from crowdtrack.eval.matching import max_weight_matching

__all__ = ["CONTINUATION_BONUS", "ClearResult", "clear_metrics"]

CONTINUATION_BONUS = 1000.0
"""Weight that makes keeping last frame's (ground truth, track) pair win over any similarity."""


@dataclass(frozen=True)
class ClearResult:
    """CLEAR MOT results of one sequence.

    Attributes:
        mota: ``(TP - FP - IDSW) / max(1, TP + FN)``.
        moda: ``(TP - FP) / max(1, TP + FN)``.
        motp: mean similarity of the matched pairs (TrackEval's MOTP), in [0.5, 1].
        motp_px: mean distance of the matched pairs, px (``2T (1 - motp)``).
        tp, fn, fp: matched ground-truth points, unmatched ground-truth points,
            unmatched track points.
        idsw: id switches.
        frag: fragmentations (times a ground-truth id's matched run restarts).
        mt, pt, ml: ground-truth ids matched in > 80%, 20..80%, < 20% of their frames.
        recall: ``TP / max(1, TP + FN)``; precision: ``TP / max(1, TP + FP)``.
    """

    mota: float
    moda: float
    motp: float
    motp_px: float
    tp: int
    fn: int
    fp: int
    idsw: int
    frag: int
    mt: int
    pt: int
    ml: int
    recall: float
    precision: float

    def to_dict(self) -> dict:
        """Plain dict with the field names as keys."""
        return asdict(self)


def _previous_rows(frame: np.ndarray, idx: np.ndarray, n_ids: int, processed: np.ndarray):
    """``(M,)`` int64 row of the same id in the previous processed frame, or -1."""
    m = frame.shape[0]
    out = np.full(m, -1, np.int64)
    if processed.size == 0:
        return out
    k = np.searchsorted(processed, frame)
    inside = (k < processed.size) & (processed[np.minimum(k, processed.size - 1)] == frame)
    rows = np.flatnonzero(inside)
    if rows.size == 0:
        return out
    key = k[rows].astype(np.int64) * n_ids + idx[rows]
    order = np.argsort(key)
    sk = key[order]
    want = key - n_ids  # same id, processed frame k - 1
    pos = np.minimum(np.searchsorted(sk, want), sk.size - 1)
    found = sk[pos] == want
    out[rows[found]] = rows[order[pos[found]]]
    return out


def clear_metrics(
    gt_frame: np.ndarray,
    gt_idx: np.ndarray,
    n_gt_ids: int,
    tr_frame: np.ndarray,
    tr_idx: np.ndarray,
    gi: np.ndarray,
    ti: np.ndarray,
    sim: np.ndarray,
    dist: np.ndarray,
) -> ClearResult:
    """CLEAR MOT metrics.

    Args:
        gt_frame: ``(M,)`` int frame of each ground-truth row.
        gt_idx: ``(M,)`` int64 ground-truth id as ``0..n_gt_ids-1``.
        n_gt_ids: number of ground-truth ids.
        tr_frame: ``(N,)`` int frame of each track row.
        tr_idx: ``(N,)`` int64 track id as ``0..n_track_ids-1``.
        gi, ti: ``(E,)`` int64 ground-truth row and track row of each candidate pair
            of the same frame.
        sim: ``(E,)`` float64 similarity of each pair.
        dist: ``(E,)`` float64 distance of each pair, px.

    Returns:
        :class:`ClearResult`.
    """
    m, n = int(gt_frame.shape[0]), int(tr_frame.shape[0])
    ok = sim >= 0.5 - np.finfo(float).eps
    gi, ti, sim, dist = gi[ok], ti[ok], sim[ok], dist[ok]
    processed = np.intersect1d(gt_frame, tr_frame)
    prev_row = _previous_rows(np.asarray(gt_frame), np.asarray(gt_idx), n_gt_ids, processed)

    chosen = np.zeros(gi.shape[0], bool)
    match_tr = np.full(m, -1, np.int64)  # track row matched to each ground-truth row
    if gi.size:
        alone = (np.bincount(gi, minlength=m)[gi] == 1) & (np.bincount(ti, minlength=n)[ti] == 1)
        chosen[alone] = True
        match_tr[gi[alone]] = ti[alone]
        rest = np.flatnonzero(~alone)
        if rest.size:
            fr = gt_frame[gi[rest]]
            order = np.argsort(fr, kind="stable")
            rest, fr = rest[order], fr[order]
            cuts = np.flatnonzero(np.r_[True, fr[1:] != fr[:-1], True])
            for a, b in zip(cuts[:-1], cuts[1:], strict=True):
                e = rest[a:b]
                g = gi[e]
                prev = prev_row[g]
                prev_t = np.where(prev >= 0, match_tr[np.maximum(prev, 0)], -1)
                prev_id = np.where(prev_t >= 0, tr_idx[np.maximum(prev_t, 0)], -1)
                cont = (prev_id >= 0) & (tr_idx[ti[e]] == prev_id)
                pick = max_weight_matching(g, ti[e], CONTINUATION_BONUS * cont + sim[e])
                chosen[e[pick]] = True
                match_tr[g[pick]] = ti[e[pick]]

    tp = int(chosen.sum())
    fn, fp = m - tp, n - tp
    matched = np.flatnonzero(match_tr >= 0)
    # id switches: consecutive matches of one ground-truth id with different track ids
    order = np.lexsort((gt_frame[matched], gt_idx[matched]))
    mg = gt_idx[matched][order]
    mt_id = tr_idx[match_tr[matched][order]]
    idsw = int(np.sum((mg[1:] == mg[:-1]) & (mt_id[1:] != mt_id[:-1])))
    # fragmentations: matched runs (over processed frames) beyond the first of each id
    prev = prev_row[matched]
    continued = (prev >= 0) & (match_tr[np.maximum(prev, 0)] >= 0)
    runs = int(np.sum(~continued))
    frag = runs - int(np.unique(gt_idx[matched]).size)
    # mostly tracked / partially tracked / mostly lost
    present = np.bincount(gt_idx, minlength=n_gt_ids)
    hit = np.bincount(gt_idx[matched], minlength=n_gt_ids)
    has = present > 0
    ratio = hit[has] / present[has]
    mt = int(np.sum(ratio > 0.8))
    pt = int(np.sum(ratio >= 0.2)) - mt
    ml = n_gt_ids - mt - pt
    motp_sum = float(np.sum(sim[chosen]))
    denom = max(1.0, tp + fn)
    return ClearResult(
        mota=(tp - fp - idsw) / denom,
        moda=(tp - fp) / denom,
        motp=motp_sum / max(1.0, tp),
        motp_px=float(np.mean(dist[chosen])) if tp else float("nan"),
        tp=tp,
        fn=fn,
        fp=fp,
        idsw=idsw,
        frag=frag,
        mt=mt,
        pt=pt,
        ml=ml,
        recall=tp / denom,
        precision=tp / max(1.0, tp + fp),
    )
