"""Same-id accuracy ``acc@T`` (SPEC section 4) and the per-target breakdown.

A ground-truth point of a seeded target is a *hit* at threshold ``T`` when the
track row with the same id in the same frame lies within ``T`` px of it
(Euclidean, ``<= T``); a missing track row is a miss. ``acc@T`` is the share of
hits over every ground-truth point of the seeded targets.

A seeded target is *lost for good* (at the evaluation threshold) when the final
run of misses of its presence (its ground-truth rows in frame order) is at least
``max(10 frames, 10% of its presence)`` long, or is its whole presence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "LOST_MIN_FRAMES",
    "LOST_MIN_PERCENT",
    "PerTarget",
    "accuracy_curve",
    "lost_run_length",
    "per_target",
    "same_id_distances",
]

LOST_MIN_FRAMES = 10
"""A final run of misses this many frames long (or longer) loses a target for good..."""
LOST_MIN_PERCENT = 10
"""...provided it is also at least this percentage of the target's presence."""


def same_id_distances(
    gt_frame: np.ndarray,
    gt_ids: np.ndarray,
    gt_xy: np.ndarray,
    tr_frame: np.ndarray,
    tr_ids: np.ndarray,
    tr_xy: np.ndarray,
) -> np.ndarray:
    """Distance from each ground-truth point to the track point of the same id and frame.

    A vectorised join on ``(frame, id)``; (frame, id) must be unique in the tracks.

    Args:
        gt_frame, gt_ids: ``(M,)`` int; gt_xy: ``(M, 2)`` float px.
        tr_frame, tr_ids: ``(N,)`` int; tr_xy: ``(N, 2)`` float px.

    Returns:
        ``(M,)`` float64 distance in px, ``inf`` where the track has no row.
    """
    m = len(gt_frame)
    out = np.full(m, np.inf)
    if m == 0 or len(tr_frame) == 0:
        return out
    labels = np.unique(np.concatenate([gt_ids, tr_ids]))
    n = np.int64(labels.size)
    gkey = np.asarray(gt_frame, np.int64) * n + np.searchsorted(labels, gt_ids)
    tkey = np.asarray(tr_frame, np.int64) * n + np.searchsorted(labels, tr_ids)
    order = np.argsort(tkey, kind="stable")
    sk = tkey[order]
    pos = np.minimum(np.searchsorted(sk, gkey), sk.size - 1)
    found = sk[pos] == gkey
    j = order[pos[found]]
    out[found] = np.hypot(*(np.asarray(gt_xy, np.float64)[found] - tr_xy[j]).T)
    return out


def accuracy_curve(distances: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Share of ``distances`` ``<= T`` for each ``T`` of ``thresholds``.

    Args:
        distances: ``(P,)`` float px (``inf`` = miss), P > 0.
        thresholds: ``(K,)`` float px.

    Returns:
        ``(K,)`` float64 in [0, 1].
    """
    d = np.sort(np.asarray(distances, np.float64))
    t = np.asarray(thresholds, np.float64)
    return np.searchsorted(d, t, side="right") / max(1, d.size)


@dataclass(frozen=True)
class PerTarget:
    """Per seeded target, in increasing id order (``K`` targets with ground-truth rows).

    Attributes:
        ids: ``(K,)`` int64 target ids.
        frames: ``(K,)`` int64 frames the target is present (its ground-truth rows).
        hits: ``(K,)`` int64 of those, frames tracked within the threshold.
        acc: ``(K,)`` float64 ``hits / frames``.
        first_frame: ``(K,)`` int64 first frame present.
        last_frame: ``(K,)`` int64 last frame present.
        first_miss: ``(K,)`` int64 first frame missed, -1 if never missed.
        lost_from: ``(K,)`` int64 first frame of the final run of misses when the
            target is lost for good, else -1.
        lost_for_good: ``(K,)`` bool.
    """

    ids: np.ndarray
    frames: np.ndarray
    hits: np.ndarray
    acc: np.ndarray
    first_frame: np.ndarray
    last_frame: np.ndarray
    first_miss: np.ndarray
    lost_from: np.ndarray
    lost_for_good: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def rows(self) -> list[dict]:
        """One plain dict per target (JSON-ready; -1 sentinels become None)."""
        out = []
        for k in range(len(self)):
            fm, lf = int(self.first_miss[k]), int(self.lost_from[k])
            out.append(
                {
                    "id": int(self.ids[k]),
                    "frames": int(self.frames[k]),
                    "hits": int(self.hits[k]),
                    "acc": float(self.acc[k]),
                    "first_frame": int(self.first_frame[k]),
                    "last_frame": int(self.last_frame[k]),
                    "first_miss": fm if fm >= 0 else None,
                    "lost_from": lf if lf >= 0 else None,
                    "lost_for_good": bool(self.lost_for_good[k]),
                }
            )
        return out


def lost_run_length(frames: np.ndarray) -> np.ndarray:
    """``(K,)`` int64: final run of misses that loses a target of ``frames`` presence for good."""
    frames = np.asarray(frames, np.int64)
    need = np.maximum(LOST_MIN_FRAMES, -((-frames * LOST_MIN_PERCENT) // 100))  # ceil
    return np.minimum(frames, need)


def per_target(gt_frame: np.ndarray, gt_ids: np.ndarray, hit: np.ndarray) -> PerTarget:
    """Per-target breakdown of the hits of the seeded ground-truth points.

    Args:
        gt_frame: ``(P,)`` int frame of each seeded ground-truth point.
        gt_ids: ``(P,)`` int its target id.
        hit: ``(P,)`` bool tracked within the threshold.

    Returns:
        :class:`PerTarget` (empty when ``P == 0``).
    """
    order = np.lexsort((gt_frame, gt_ids))
    ids = np.asarray(gt_ids)[order]
    frame = np.asarray(gt_frame, np.int64)[order]
    h = np.asarray(hit, bool)[order]
    p = ids.size
    if p == 0:
        z = np.zeros(0, np.int64)
        return PerTarget(z, z, z, np.zeros(0), z, z, z, z, np.zeros(0, bool))
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    ends = np.r_[starts[1:], p]
    n = ends - starts
    pos = np.arange(p)
    hits = np.add.reduceat(h.astype(np.int64), starts)
    miss_pos = np.where(h, p, pos)
    first_miss_pos = np.minimum.reduceat(miss_pos, starts)
    first_miss = np.where(first_miss_pos < p, frame[np.minimum(first_miss_pos, p - 1)], -1)
    last_hit = np.maximum.reduceat(np.where(h, pos, -1), starts)
    run_start = np.where(last_hit >= 0, last_hit + 1, starts)
    run = ends - run_start
    lost = (run > 0) & (run >= lost_run_length(n))
    lost_from = np.where(lost, frame[np.minimum(run_start, p - 1)], -1)
    return PerTarget(
        ids=ids[starts].astype(np.int64),
        frames=n.astype(np.int64),
        hits=hits,
        acc=hits / n,
        first_frame=frame[starts],
        last_frame=frame[ends - 1],
        first_miss=first_miss.astype(np.int64),
        lost_from=lost_from.astype(np.int64),
        lost_for_good=lost,
    )
