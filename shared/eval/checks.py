"""Checks that a ground truth, a tracks file and a seeds file belong to one video.

Each check raises :class:`crowdtrack.errors.InputError` with one line naming
the file, the problem and the way out. They catch the usual mix-ups (a tracks
or seeds file of another video or scene, or in other units) before any metric
is computed; the CSV readers have already checked columns, numbers and
duplicate rows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from crowdtrack.errors import InputError
from crowdtrack.eval.candidates import estimate_pairs
from crowdtrack.io.tables import GroundTruth, Seeds, Tracks

__all__ = ["FAR_SHARE", "MAX_PAIRS", "check_inputs", "check_threshold", "extent_margin"]

FAR_SHARE = 0.5
"""More than this share of points far off the ground truth means another video."""

MAX_PAIRS = 10_000_000
"""Refuse a threshold expected to make more candidate pairs (within 2T) than this
(evaluation holds about 200 bytes a pair at its peak)."""


def extent_margin(gt: GroundTruth) -> tuple[float, float, float, float, float]:
    """``(x0, x1, y0, y1, margin)``: the ground truth's bounding box, px, and the slack
    allowed around it (``max(50 px, 25% of the box's larger side)``)."""
    x0, y0 = gt.xy.min(axis=0)
    x1, y1 = gt.xy.max(axis=0)
    margin = max(50.0, 0.25 * float(max(x1 - x0, y1 - y0)))
    return float(x0), float(x1), float(y0), float(y1), margin


def _far_from_frame0(gt: GroundTruth, ids: np.ndarray, xy: np.ndarray, far: float):
    """``(common, n_far)``: ids shared with the ground truth's frame 0, and how many of
    them lie more than ``far`` px from their ground-truth point there."""
    g0 = gt.frame == 0
    gid, gxy = gt.ids[g0], gt.xy[g0]
    order = np.argsort(gid)
    gid, gxy = gid[order], gxy[order]
    if gid.size == 0 or ids.size == 0:
        return 0, 0
    pos = np.minimum(np.searchsorted(gid, ids), gid.size - 1)
    common = gid[pos] == ids
    d = np.hypot(*(xy[common] - gxy[pos[common]]).T)
    return int(common.sum()), int(np.sum(d > far))


def check_threshold(threshold: float) -> None:
    """Raise :class:`InputError` unless ``threshold`` is a positive finite distance."""
    if not (np.isfinite(threshold) and threshold > 0):
        raise InputError(
            f"--threshold {threshold:g}: must be a positive distance in pixels (e.g. 15)"
        )


def _check_pair_count(gt: GroundTruth, tracks: Tracks, threshold: float) -> None:
    """Refuse a threshold so large that the candidate pairs (within 2T) would not fit."""
    expected = estimate_pairs(gt.frame, gt.xy, tracks.frame, tracks.xy, 2.0 * threshold)
    if expected > MAX_PAIRS:
        fit = threshold * np.sqrt(MAX_PAIRS / expected)
        raise InputError(
            f"--threshold {threshold:g}: about {expected:.2g} candidate pairs within 2T in "
            f"this scene, too many to evaluate in memory; use a threshold below about "
            f"{fit:.0f} px"
        )


def check_inputs(
    gt: GroundTruth,
    tracks: Tracks,
    *,
    gt_path: str | Path,
    tracks_path: str | Path,
    threshold: float,
    seeds: Seeds | None = None,
    seeds_path: str | Path | None = None,
) -> None:
    """Raise :class:`InputError` unless the inputs plausibly describe one video.

    Checks, in order: the threshold is a positive number; the tracks have rows;
    no track frame lies beyond the ground truth's last frame; the tracks share
    at least one id with the ground truth; at most :data:`FAR_SHARE` of the track
    points lie outside the ground truth's extent (plus :func:`extent_margin`);
    the threshold does not make more than about :data:`MAX_PAIRS` candidate pairs;
    at frame 0, at most that share of the track points (and of the seeds) of ids
    the ground truth also has at frame 0 lie more than ``4 * threshold`` from it;
    a seeds file shares at least one id with the ground truth; without a seeds
    file the ground truth has rows at frame 0 (the seeded targets).
    """
    check_threshold(threshold)
    if len(tracks) == 0:
        raise InputError(
            f"{tracks_path}: no track rows (the file has only a header); a tracks file has "
            "a row per live target per frame, frame 0 included"
        )
    gt_last = int(gt.frame.max())
    tr_last = int(tracks.frame.max())
    if tr_last > gt_last:
        beyond = int(np.sum(tracks.frame > gt_last))
        raise InputError(
            f"{tracks_path}: tracks run to frame {tr_last} but the ground truth {gt_path} ends "
            f"at frame {gt_last} ({beyond} track rows beyond it): is this a tracks file of "
            "another video? Evaluate tracks of the same video, or drop the extra rows"
        )
    if not np.isin(tracks.ids, gt.ids).any():
        raise InputError(
            f"{tracks_path}: no track id is a ground-truth id of {gt_path} (track ids "
            f"{int(tracks.ids.min())}..{int(tracks.ids.max())}, ground truth "
            f"{int(gt.ids.min())}..{int(gt.ids.max())}): is this a tracks file of another "
            "video? The tracker keeps the seed ids, so they must appear in both"
        )
    x0, x1, y0, y1, margin = extent_margin(gt)
    x, y = tracks.xy[:, 0], tracks.xy[:, 1]
    outside = (x < x0 - margin) | (x > x1 + margin) | (y < y0 - margin) | (y > y1 + margin)
    if outside.mean() > FAR_SHARE:
        raise InputError(
            f"{tracks_path}: {100 * outside.mean():.0f}% of the track points lie outside the "
            f"ground truth's extent (x {x0:.0f}..{x1:.0f}, y {y0:.0f}..{y1:.0f} px, "
            f"+{margin:.0f} px) of {gt_path}: is this a tracks file of another video, or in "
            "other units?"
        )
    _check_pair_count(gt, tracks, threshold)
    far = 4.0 * threshold
    t0 = tracks.frame == 0
    common, n_far = _far_from_frame0(gt, tracks.ids[t0], tracks.xy[t0], far)
    if common and n_far > FAR_SHARE * common:
        raise InputError(
            f"{tracks_path}: at frame 0, {n_far} of the {common} track points of ids the "
            f"ground truth {gt_path} also has lie more than {far:g} px from it (tracks start "
            "at the seeds): is this a tracks file of another video?"
        )
    if seeds is not None:
        if not np.isin(seeds.ids, gt.ids).any():
            raise InputError(
                f"{seeds_path}: no seed id is a ground-truth id of {gt_path} (seed ids "
                f"{int(seeds.ids.min())}..{int(seeds.ids.max())}): is this a seeds file of "
                "another video?"
            )
        common, n_far = _far_from_frame0(gt, seeds.ids, seeds.xy, far)
        if common and n_far > FAR_SHARE * common:
            raise InputError(
                f"{seeds_path}: {n_far} of the {common} seeds the ground truth {gt_path} "
                f"also has at frame 0 lie more than {far:g} px from it: is this a seeds file "
                "of another video?"
            )
    elif not np.any(gt.frame == 0):
        raise InputError(
            f"{gt_path}: no rows at frame 0, so no target counts as seeded (ground truth "
            f"starts at frame {int(gt.frame.min())}); pass --seeds SEEDS.csv"
        )
