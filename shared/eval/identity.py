"""Identity metrics (IDF1, IDP, IDR) on points, as TrackEval's ``Identity``.

Each ground-truth id is paired with at most one track id for the whole
sequence so that the number of frames where the pair's points match
(similarity ``>= 0.5``, i.e. ``d <= T``) is largest; those frames are the
identity true positives IDTP. TrackEval solves the same problem as a square
assignment over ``(gt ids + track ids)`` with IDFN + IDFP costs; that cost is
``(all gt points) + (all track points) - 2 IDTP``, so maximising IDTP over a
sparse matching of ids is the same optimum.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from crowdtrack.eval.matching import max_weight_matching

__all__ = ["IdentityResult", "identity_metrics"]


@dataclass(frozen=True)
class IdentityResult:
    """Identity results of one sequence.

    Attributes:
        idf1: ``IDTP / max(1, IDTP + (IDFP + IDFN) / 2)``.
        idp: ``IDTP / max(1, IDTP + IDFP)``.
        idr: ``IDTP / max(1, IDTP + IDFN)``.
        idtp, idfn, idfp: identity true positives, false negatives, false positives.
    """

    idf1: float
    idp: float
    idr: float
    idtp: int
    idfn: int
    idfp: int

    def to_dict(self) -> dict:
        """Plain dict with the field names as keys."""
        return asdict(self)


def identity_metrics(
    n_gt_points: int,
    n_tr_points: int,
    gt_idx: np.ndarray,
    tr_idx: np.ndarray,
    n_tr_ids: int,
    gi: np.ndarray,
    ti: np.ndarray,
    sim: np.ndarray,
) -> IdentityResult:
    """Identity metrics.

    Args:
        n_gt_points, n_tr_points: rows of the ground truth and of the tracks.
        gt_idx: ``(M,)`` int64 ground-truth id of each ground-truth row as 0-based ints.
        tr_idx: ``(N,)`` int64 track id of each track row as ``0..n_tr_ids-1``.
        n_tr_ids: number of track ids.
        gi, ti: ``(E,)`` int64 ground-truth row and track row of each same-frame pair.
        sim: ``(E,)`` float64 similarity of each pair.

    Returns:
        :class:`IdentityResult`.
    """
    ok = sim >= 0.5
    pair = gt_idx[gi[ok]].astype(np.int64) * n_tr_ids + tr_idx[ti[ok]]
    keys, counts = np.unique(pair, return_counts=True)
    idtp = 0
    if keys.size:
        pick = max_weight_matching(keys // n_tr_ids, keys % n_tr_ids, counts.astype(np.float64))
        idtp = int(counts[pick].sum())
    idfn, idfp = n_gt_points - idtp, n_tr_points - idtp
    return IdentityResult(
        idf1=idtp / max(1.0, idtp + 0.5 * idfp + 0.5 * idfn),
        idp=idtp / max(1.0, idtp + idfp),
        idr=idtp / max(1.0, idtp + idfn),
        idtp=idtp,
        idfn=idfn,
        idfp=idfp,
    )
