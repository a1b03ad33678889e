"""How well a tracker picks up people who enter after frame 0 (issue 6's births measure).

Every frame, ground-truth points and track points within ``threshold`` px are
matched one to one (maximum total similarity ``1 - d / threshold``). A *born*
track is one whose id is not a seed; each born track belongs to the person it
is matched with in most of its frames, and is *true* when that is at least half
of its frames, else *false* (a birth on nobody, or a duplicate of someone
another track already follows — the matching gives each person one track a
frame). An *entering* person is a ground-truth id absent from frame 0; it is
*tracked within W frames* when a true born track of its own is matched with it
at some frame no later than ``W`` frames after its first ground-truth frame.
Only people who stay in the image for at least ``W + 1`` frames are counted.
Born tracks that were never ``active`` or ``lost`` (the detector dropped them
tentative) are left out when the tracks carry states; they are counted apart. Only
the frames up to the last one tracked are scored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from crowdtrack.eval.matching import max_weight_matching
from crowdtrack.io.tables import GroundTruth, Tracks

__all__ = ["BirthResult", "birth_metrics"]


@dataclass(frozen=True)
class BirthResult:
    """Births of a tracker's run against the ground truth.

    Attributes:
        frames: frames evaluated.
        entering: people entering after frame 0 who stay at least ``within + 1`` frames.
        tracked: of them, tracked within ``within`` frames of entering.
        share: ``tracked / entering`` (NaN without entering people).
        delay_median: median frames from entering to the first matched frame of the
            tracked ones.
        born: born tracks (confirmed; ids not among the seeds).
        false: born tracks that are false (see the module docstring).
        false_per_1000: ``false`` per 1,000 frames.
        dropped: born tracks that never left ``tentative``.
        within: W, frames.
        threshold: matching distance, px.
    """

    frames: int
    entering: int
    tracked: int
    share: float
    delay_median: float
    born: int
    false: int
    false_per_1000: float
    dropped: int
    within: int
    threshold: float

    def as_dict(self) -> dict:
        """Plain values for JSON."""
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in self.__dict__.items()}


def _matches(gt: GroundTruth, tracks: Tracks, threshold: float, frames: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame one-to-one matches: ``(frame, gt id, track id)`` arrays."""
    out_f, out_g, out_t = [], [], []
    g_order = np.argsort(gt.frame, kind="stable")
    t_order = np.argsort(tracks.frame, kind="stable")
    g_f, t_f = gt.frame[g_order], tracks.frame[t_order]
    for f in frames:
        gs = g_order[np.searchsorted(g_f, f):np.searchsorted(g_f, f, side="right")]
        ts = t_order[np.searchsorted(t_f, f):np.searchsorted(t_f, f, side="right")]
        if not gs.size or not ts.size:
            continue
        near = cKDTree(tracks.xy[ts]).query_ball_point(gt.xy[gs], threshold)
        rows = np.repeat(np.arange(gs.size), [len(n) for n in near])
        if not rows.size:
            continue
        cols = np.concatenate([np.asarray(n, np.int64) for n in near])
        d = np.linalg.norm(gt.xy[gs[rows]] - tracks.xy[ts[cols]], axis=1)
        w = np.maximum(1.0 - d / threshold, 1e-9)
        chosen = max_weight_matching(rows, cols, w)
        out_f.append(np.full(int(chosen.sum()), f, np.int64))
        out_g.append(gt.ids[gs[rows[chosen]]])
        out_t.append(tracks.ids[ts[cols[chosen]]])
    if not out_f:
        z = np.zeros(0, np.int64)
        return z, z, z
    return np.concatenate(out_f), np.concatenate(out_g), np.concatenate(out_t)


def birth_metrics(gt: GroundTruth, tracks: Tracks, seed_ids: np.ndarray, *,
                  threshold: float = 15.0, within: int = 10) -> BirthResult:
    """Births of ``tracks`` against ``gt`` (see the module docstring); ``seed_ids`` are
    the targets given at frame 0."""
    if len(tracks.frame):  # only the frames tracked
        keep = gt.frame <= tracks.frame.max()
        gt = GroundTruth(frame=gt.frame[keep], ids=gt.ids[keep], xy=gt.xy[keep],
                         wh=gt.wh[keep])
    frames = np.unique(gt.frame)
    seeds = set(np.asarray(seed_ids).tolist())
    mf, mg, mt = _matches(gt, tracks, threshold, frames)
    # born tracks, and which of them were ever confirmed
    born_all = sorted(set(tracks.ids.tolist()) - seeds)
    if tracks.state is not None:
        sure = set(tracks.ids[np.isin(np.asarray(tracks.state), ("active", "lost"))].tolist())
    else:
        sure = set(born_all)
    born = [i for i in born_all if i in sure]
    dropped = len(born_all) - len(born)
    # each born track's person: the one it matches most often, if half its frames
    owner: dict[int, int] = {}
    false = 0
    length = dict(zip(*np.unique(tracks.ids, return_counts=True), strict=True))
    for tid in born:
        m = mt == tid
        if m.any():
            people, counts = np.unique(mg[m], return_counts=True)
            k = int(np.argmax(counts))
            if counts[k] >= 0.5 * length[tid]:
                owner[tid] = int(people[k])
                continue
        false += 1
    # entering people and when their own born track first matched them
    first = {}
    last = {}
    order = np.argsort(gt.frame, kind="stable")
    for f, i in zip(gt.frame[order].tolist(), gt.ids[order].tolist(), strict=True):
        first.setdefault(i, f)
        last[i] = f
    f0 = int(frames.min()) if frames.size else 0
    entering = [i for i in first if first[i] > f0 and last[i] - first[i] >= within]
    mine = np.array([owner.get(int(t), -1) == int(g) for g, t in zip(mg, mt, strict=True)],
                    bool)
    seen: dict[int, int] = {}
    for f, g in zip(mf[mine].tolist(), mg[mine].tolist(), strict=True):
        seen[g] = min(seen.get(g, f), f)
    delays = [seen[i] - first[i] for i in entering if i in seen and seen[i] - first[i] <= within]
    n_frames = int(frames.size)
    return BirthResult(
        frames=n_frames, entering=len(entering), tracked=len(delays),
        share=len(delays) / len(entering) if entering else float("nan"),
        delay_median=float(np.median(delays)) if delays else float("nan"),
        born=len(born), false=false,
        false_per_1000=1000.0 * false / max(n_frames, 1), dropped=dropped, within=int(within),
        threshold=float(threshold))
