"""``evaluate``: accuracy and MOT metrics of tracks against ground truth.

``acc@T`` (SPEC section 4) is a same-id measure over the *seeded* targets; the
MOT metrics (CLEAR, Identity, HOTA) match points of any id over *all*
ground-truth and track ids with the point similarity ``s = max(0, 1 - d / 2T)``
(:func:`similarity`). See docs/EVAL.md for every definition.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from crowdtrack.eval.accuracy import (
    LOST_MIN_FRAMES,
    LOST_MIN_PERCENT,
    PerTarget,
    accuracy_curve,
    per_target,
    same_id_distances,
)
from crowdtrack.eval.candidates import candidate_pairs
from crowdtrack.eval.clear import ClearResult, clear_metrics
from crowdtrack.eval.hota import HotaResult, hota_metrics
from crowdtrack.eval.identity import IdentityResult, identity_metrics
from crowdtrack.io.tables import GroundTruth, Tracks

__all__ = [
    "ACC_THRESHOLDS",
    "SCHEMA",
    "EvalResult",
    "evaluate",
    "seeded_ids",
    "similarity",
]

ACC_THRESHOLDS = (5.0, 10.0, 15.0, 20.0)
"""Thresholds (px) at which ``acc@T`` is always reported (SPEC section 4)."""

SCHEMA = "crowdtrack.eval/1"
"""Identifies the layout of :meth:`EvalResult.to_dict` (bumped on incompatible change)."""


def similarity(d: np.ndarray, threshold: float) -> np.ndarray:
    """Point similarity ``max(0, 1 - d / 2T)``: 1 at d = 0, 0.5 at d = T, 0 from d = 2T.

    Args:
        d: distances, px (any shape).
        threshold: ``T``, px.

    Returns:
        float64 array of the shape of ``d``, in [0, 1].
    """
    return np.maximum(0.0, 1.0 - np.asarray(d, np.float64) / (2.0 * threshold))


def seeded_ids(gt: GroundTruth, seeds_ids: Iterable[int] | np.ndarray | None = None) -> np.ndarray:
    """``(K,)`` int64 sorted ids of the seeded targets.

    ``seeds_ids`` when given (the ids of a seeds file), else the ids of the
    ground truth's frame 0.
    """
    if seeds_ids is not None:
        ids = seeds_ids if isinstance(seeds_ids, np.ndarray) else list(seeds_ids)
        return np.unique(np.asarray(ids, np.int64))
    return np.unique(gt.ids[gt.frame == 0]).astype(np.int64)


@dataclass(frozen=True)
class EvalResult:
    """Everything ``crowdtrack eval`` reports.

    Attributes:
        threshold: ``T`` of the MOT matching and of "lost for good", px.
        accuracy: ``acc@T`` for each T of :data:`ACC_THRESHOLDS` (px -> share).
        acc_at_threshold: ``acc@threshold``.
        curve_thresholds: ``(K,)`` float64 thresholds of the curve, px.
        curve: ``(K,)`` float64 ``acc@T`` at each of them.
        mean_error_px: mean same-id distance over seeded points that have a track
            point (NaN if none); median_error_px: their median.
        seeded_from: ``"seeds"`` (ids of a seeds file) or ``"gt_frame_0"``.
        seeded_targets: seeded ids that have ground-truth rows.
        seeded_points: ground-truth rows of those targets.
        seeds_without_gt: seeded ids with no ground-truth row (not scored).
        lost_count: seeded targets lost for good; lost_share: their share.
        clear, identity, hota: MOT results over all ids.
        gt_points, gt_ids, track_points, track_ids: sizes of the inputs.
        first_frame, last_frame: frame span of the ground truth.
        targets: per seeded target breakdown.
    """

    threshold: float
    accuracy: dict[float, float]
    acc_at_threshold: float
    curve_thresholds: np.ndarray
    curve: np.ndarray
    mean_error_px: float
    median_error_px: float
    seeded_from: str
    seeded_targets: int
    seeded_points: int
    seeds_without_gt: int
    lost_count: int
    lost_share: float
    clear: ClearResult
    identity: IdentityResult
    hota: HotaResult
    gt_points: int
    gt_ids: int
    track_points: int
    track_ids: int
    first_frame: int
    last_frame: int
    targets: PerTarget = field(repr=False)

    def to_dict(self, *, per_target: bool = False) -> dict:
        """JSON-ready dict with the stable keys documented in docs/EVAL.md.

        Non-finite floats become ``None``. ``per_target`` adds the ``"per_target"`` list.
        """
        out = {
            "schema": SCHEMA,
            "threshold_px": self.threshold,
            "frames": {"first": self.first_frame, "last": self.last_frame},
            "counts": {
                "gt_points": self.gt_points,
                "gt_ids": self.gt_ids,
                "track_points": self.track_points,
                "track_ids": self.track_ids,
                "seeded_targets": self.seeded_targets,
                "seeded_points": self.seeded_points,
                "seeds_without_gt": self.seeds_without_gt,
            },
            "seeded_from": self.seeded_from,
            "accuracy": {f"acc@{t:g}": v for t, v in self.accuracy.items()},
            "acc_at_threshold": self.acc_at_threshold,
            "mean_error_px": self.mean_error_px,
            "median_error_px": self.median_error_px,
            "curve": {
                "threshold_px": [float(t) for t in self.curve_thresholds],
                "accuracy": [float(v) for v in self.curve],
            },
            "lost_for_good": {
                "count": self.lost_count,
                "share": self.lost_share,
                "min_frames": LOST_MIN_FRAMES,
                "min_percent": LOST_MIN_PERCENT,
            },
            "clear": self.clear.to_dict(),
            "identity": self.identity.to_dict(),
            "hota": self.hota.to_dict(),
        }
        if per_target:
            out["per_target"] = self.targets.rows()
        return _finite(out)


def _finite(obj):
    """``obj`` with non-finite floats replaced by None and numpy scalars by Python ones."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _check(gt: GroundTruth, tracks: Tracks, threshold: float) -> None:
    if not (math.isfinite(threshold) and threshold > 0):
        raise ValueError(f"evaluate: threshold must be a positive number of px, not {threshold}")
    for name, t in (("gt", gt), ("tracks", tracks)):
        m = len(t.frame)
        if t.ids.shape != (m,) or t.xy.shape != (m, 2):
            raise ValueError(
                f"evaluate: {name} arrays disagree: frame {t.frame.shape}, ids {t.ids.shape}, "
                f"xy {t.xy.shape}"
            )
    if len(tracks) > 1:
        order = np.lexsort((tracks.ids, tracks.frame))
        f, i = tracks.frame[order], tracks.ids[order]
        if np.any((f[1:] == f[:-1]) & (i[1:] == i[:-1])):
            raise ValueError("evaluate: tracks repeat a (frame, id) pair")


def evaluate(
    gt: GroundTruth,
    tracks: Tracks,
    *,
    seeds_ids: Iterable[int] | np.ndarray | None = None,
    threshold: float = 15.0,
    curve: Iterable[float] = range(1, 31),
) -> EvalResult:
    """Score ``tracks`` against ``gt``.

    Args:
        gt: ground truth (one row per person per frame they are in the image).
        tracks: tracker output; (frame, id) unique.
        seeds_ids: ids of the seeded targets; default the ids of ``gt`` at frame 0.
        threshold: ``T`` in px of the MOT matching (similarity >= 0.5 iff d <= T;
            HOTA's alphas span d <= 2T(1 - alpha)) and of "lost for good".
        curve: thresholds (px) of the accuracy curve.

    Returns:
        :class:`EvalResult`.

    Raises:
        ValueError: inconsistent arrays, a bad threshold, or no seeded target with
            ground-truth rows.
    """
    threshold = float(threshold)
    _check(gt, tracks, threshold)
    seeded = seeded_ids(gt, seeds_ids)
    in_gt = np.isin(seeded, gt.ids)
    if not in_gt.any():
        raise ValueError(
            "evaluate: no seeded target has ground-truth rows"
            + (" (the ground truth has no frame 0)" if seeds_ids is None else "")
        )
    gt_xy = np.asarray(gt.xy, np.float64)
    tr_xy = np.asarray(tracks.xy, np.float64)

    # same-id accuracy over the seeded targets
    dist = same_id_distances(gt.frame, gt.ids, gt_xy, tracks.frame, tracks.ids, tr_xy)
    sel = np.isin(gt.ids, seeded)
    d_seed = dist[sel]
    thresholds = np.asarray(list(curve), np.float64)
    curve_vals = accuracy_curve(d_seed, thresholds)
    fixed = accuracy_curve(d_seed, np.asarray(ACC_THRESHOLDS + (threshold,)))
    found = np.isfinite(d_seed)
    targets = per_target(gt.frame[sel], gt.ids[sel], d_seed <= threshold)
    lost = int(targets.lost_for_good.sum())

    # MOT metrics over all ids
    g_lab, g_idx = np.unique(gt.ids, return_inverse=True)
    t_lab, t_idx = np.unique(tracks.ids, return_inverse=True)
    gi, ti, d = candidate_pairs(gt.frame, gt_xy, tracks.frame, tr_xy, 2.0 * threshold)
    s = similarity(d, threshold)
    m, n = len(gt), len(tracks)
    clear = clear_metrics(gt.frame, g_idx, g_lab.size, tracks.frame, t_idx, gi, ti, s, d)
    ident = identity_metrics(m, n, g_idx, t_idx, t_lab.size, gi, ti, s)
    hota = hota_metrics(m, n, g_idx, g_lab.size, t_idx, t_lab.size, gi, ti, s)

    return EvalResult(
        threshold=threshold,
        accuracy={t: float(v) for t, v in zip(ACC_THRESHOLDS, fixed[:-1], strict=True)},
        acc_at_threshold=float(fixed[-1]),
        curve_thresholds=thresholds,
        curve=curve_vals,
        mean_error_px=float(d_seed[found].mean()) if found.any() else float("nan"),
        median_error_px=float(np.median(d_seed[found])) if found.any() else float("nan"),
        seeded_from="seeds" if seeds_ids is not None else "gt_frame_0",
        seeded_targets=int(in_gt.sum()),
        seeded_points=int(sel.sum()),
        seeds_without_gt=int((~in_gt).sum()),
        lost_count=lost,
        lost_share=lost / max(1, len(targets)),
        clear=clear,
        identity=ident,
        hota=hota,
        gt_points=m,
        gt_ids=int(g_lab.size),
        track_points=n,
        track_ids=int(t_lab.size),
        first_frame=int(gt.frame.min()) if m else 0,
        last_frame=int(gt.frame.max()) if m else -1,
        targets=targets,
    )
