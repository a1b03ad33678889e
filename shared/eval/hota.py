"""HOTA (DetA, AssA, LocA, ...) on points, as TrackEval's ``HOTA``.

Similarity ``s = max(0, 1 - d / 2T)``; localisation thresholds
``alpha = 0.05, 0.10, ..., 0.95`` (a pair counts at ``alpha`` when
``s >= alpha``, i.e. ``d <= 2T (1 - alpha)``) and every score is the mean over
the 19 alphas. The global alignment of a (gt id, track id) pair is
``A = P / (|gt id| + |track id| - P)`` with ``P`` the sum over frames of
``s / (row sum + column sum - s)`` of the frame's similarity matrix; per frame
the matching maximises ``sum of A * s``. The alignment counts are kept sparse
(only pairs that ever come within ``2T``) and all frames are matched in one
sparse assignment, since frames are independent once ``A`` is known.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crowdtrack.eval.matching import max_weight_matching

__all__ = ["ALPHAS", "HotaResult", "hota_metrics"]

ALPHAS = np.arange(0.05, 0.99, 0.05)
"""``(19,)`` localisation thresholds on the similarity (the same floats as TrackEval's)."""

_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class HotaResult:
    """HOTA results of one sequence: means over :data:`ALPHAS` and the per-alpha arrays.

    Attributes:
        hota, deta, assa, loca, detre, detpr, assre, asspr: means over the alphas.
        hota_alpha, deta_alpha, assa_alpha, loca_alpha: ``(19,)`` per-alpha values.
        tp, fn, fp: ``(19,)`` int64 per-alpha detection counts.
    """

    hota: float
    deta: float
    assa: float
    loca: float
    detre: float
    detpr: float
    assre: float
    asspr: float
    hota_alpha: np.ndarray
    deta_alpha: np.ndarray
    assa_alpha: np.ndarray
    loca_alpha: np.ndarray
    tp: np.ndarray
    fn: np.ndarray
    fp: np.ndarray

    def to_dict(self) -> dict:
        """JSON-ready dict: the means under ``HOTA, DetA, ...`` and per-alpha lists."""
        return {
            "HOTA": self.hota,
            "DetA": self.deta,
            "AssA": self.assa,
            "LocA": self.loca,
            "DetRe": self.detre,
            "DetPr": self.detpr,
            "AssRe": self.assre,
            "AssPr": self.asspr,
            "alpha": [round(float(a), 2) for a in ALPHAS],
            "HOTA_alpha": self.hota_alpha.tolist(),
            "DetA_alpha": self.deta_alpha.tolist(),
            "AssA_alpha": self.assa_alpha.tolist(),
            "LocA_alpha": self.loca_alpha.tolist(),
        }


def hota_metrics(
    n_gt_points: int,
    n_tr_points: int,
    gt_idx: np.ndarray,
    n_gt_ids: int,
    tr_idx: np.ndarray,
    n_tr_ids: int,
    gi: np.ndarray,
    ti: np.ndarray,
    sim: np.ndarray,
) -> HotaResult:
    """HOTA metrics.

    Args:
        n_gt_points, n_tr_points: rows of the ground truth and of the tracks.
        gt_idx: ``(M,)`` int64 ground-truth id of each row as ``0..n_gt_ids-1``.
        tr_idx: ``(N,)`` int64 track id of each row as ``0..n_tr_ids-1``.
        gi, ti: ``(E,)`` int64 ground-truth row and track row of each same-frame pair.
        sim: ``(E,)`` float64 similarity of each pair.

    Returns:
        :class:`HotaResult`.
    """
    keep = sim > 0
    gi, ti, sim = gi[keep], ti[keep], sim[keep]
    na = ALPHAS.size
    gt_count = np.bincount(gt_idx, minlength=n_gt_ids).astype(np.float64)
    tr_count = np.bincount(tr_idx, minlength=n_tr_ids).astype(np.float64)

    # global alignment of every (gt id, track id) pair that is ever a candidate
    row_sum = np.bincount(gi, sim, minlength=n_gt_points)
    col_sum = np.bincount(ti, sim, minlength=n_tr_points)
    denom = row_sum[gi] + col_sum[ti] - sim
    jac = np.where(denom > _EPS, sim / np.where(denom > _EPS, denom, 1.0), 0.0)
    g, t = gt_idx[gi], tr_idx[ti]
    keys, pair = np.unique(g.astype(np.int64) * n_tr_ids + t, return_inverse=True)
    potential = np.bincount(pair, jac, minlength=keys.size)
    pg, pt = keys // n_tr_ids, keys % n_tr_ids
    align = potential / (gt_count[pg] + tr_count[pt] - potential)

    # one matching for all frames (gt and track rows belong to one frame each)
    score = align[pair] * sim
    use = np.flatnonzero(score > 0)
    chosen = use[max_weight_matching(gi[use], ti[use], score[use])]
    s_m, pair_m = sim[chosen], pair[chosen]

    ok = s_m[None, :] >= ALPHAS[:, None] - _EPS  # (19, matched)
    tp = ok.sum(axis=1).astype(np.int64)
    fn = n_gt_points - tp
    fp = n_tr_points - tp
    loc_sum = (ok * s_m[None, :]).sum(axis=1)
    assa = np.zeros(na)
    assre = np.zeros(na)
    asspr = np.zeros(na)
    gc, tc = gt_count[pg], tr_count[pt]
    for a in range(na):
        mc = np.bincount(pair_m[ok[a]], minlength=keys.size).astype(np.float64)
        den = max(1.0, float(tp[a]))
        assa[a] = np.sum(mc * (mc / np.maximum(1.0, gc + tc - mc))) / den
        assre[a] = np.sum(mc * (mc / np.maximum(1.0, gc))) / den
        asspr[a] = np.sum(mc * (mc / np.maximum(1.0, tc))) / den
    loca = np.maximum(1e-10, loc_sum) / np.maximum(1e-10, tp)
    detre = tp / np.maximum(1, tp + fn)
    detpr = tp / np.maximum(1, tp + fp)
    deta = tp / np.maximum(1, tp + fn + fp)
    hota = np.sqrt(deta * assa)
    return HotaResult(
        hota=float(hota.mean()),
        deta=float(deta.mean()),
        assa=float(assa.mean()),
        loca=float(loca.mean()),
        detre=float(detre.mean()),
        detpr=float(detpr.mean()),
        assre=float(assre.mean()),
        asspr=float(asspr.mean()),
        hota_alpha=hota,
        deta_alpha=deta,
        assa_alpha=assa,
        loca_alpha=loca,
        tp=tp,
        fn=fn,
        fp=fp,
    )
