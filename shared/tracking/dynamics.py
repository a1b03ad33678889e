"""Where every target is and how it moves — the tracker's state without pixels.

:class:`Dynamics` holds, for N targets, positions, box sizes, velocities, recent
history, confidence (consecutive low-response frames), age and the group trees,
and advances them once a frame's positions are decided. The single-process
tracker keeps one; in the distributed pipeline the merger keeps the global one
and ships it to the tile workers each frame (:meth:`Dynamics.state`), so both
compute exactly the same predictions, groups and update decisions.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.spatial import cKDTree

from crowdtrack.tracking.config import TrackerConfig
from crowdtrack.tracking.groups import coherence, group_edges, neighbour_motion

__all__ = ["PER_TARGET", "Dynamics", "index_of"]

#: arrays with targets on axis 0, as they travel in :meth:`Dynamics.state`
PER_TARGET = ("ids", "pos", "wh", "vel", "low", "score", "age", "history", "hits")


def index_of(ids: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index into ``ids`` ``(N,)`` (distinct) of each of ``wanted`` (any shape, e.g.
    ``(K,)`` or edges ``(E, 2)``), and whether it was found (int64 and bool of
    ``wanted``'s shape; the index is meaningless where not)."""
    if not len(ids):
        return np.zeros(len(wanted), np.int64), np.zeros(len(wanted), bool)
    order = ids.argsort(kind="stable")
    ordered = ids[order]
    where = np.minimum(ordered.searchsorted(wanted), len(ids) - 1)
    return order[where], ordered[where] == wanted


class Dynamics:
    """Kinematics, confidence and groups of N targets.

    Args:
        ids: ``(N,)`` int64 target ids.
        pos: ``(N, 2)`` positions (x, y), px.
        wh: ``(N, 2)`` box sizes, px.
        config: the tracker configuration.
        size: the target size in px that scales every distance of the terms (the
            median seed size; one number for the whole stream).

    Attributes:
        vel: ``(N, 2)`` velocity, px/frame (exponential average of the moves).
        low: ``(N,)`` consecutive frames with a response below ``lifecycle.min_score``.
        score: ``(N,)`` appearance response at the last chosen location.
        age: ``(N,)`` frames tracked since the target appeared.
        hits: ``(N,)`` frames a detected target has been seen moving (tentative while
            fewer than ``detector.confirm``; seeds start confirmed).
        history: ``(N, T, 2)`` the last T positions, oldest first, NaN before birth.
        edges: ``(E, 2)`` int64 group-tree edges as target *ids*; ``edge_len`` ``(E,)`` px.
        frame: index of the frame the state describes.
    """

    def __init__(self, ids: np.ndarray, pos: np.ndarray, wh: np.ndarray,
                 config: TrackerConfig, size: float) -> None:
        self.config = config
        self.size = float(size)
        self.ids = np.asarray(ids, np.int64).copy()
        self.pos = np.asarray(pos, np.float64).reshape(-1, 2).copy()
        self.wh = np.asarray(wh, np.float64).reshape(-1, 2).copy()
        n = len(self.ids)
        self.vel = np.zeros((n, 2))
        self.low = np.zeros(n, np.int64)
        self.score = np.ones(n)
        self.age = np.zeros(n, np.int64)
        self.hits = np.full(n, config.detector.confirm, np.int64)
        self.history = np.full((n, config.neighbourhood.history, 2), np.nan)
        self.history[:, -1] = self.pos
        self.edges = np.zeros((0, 2), np.int64)
        self.edge_len = np.zeros(0)
        self.frame = 0

    def __len__(self) -> int:
        return len(self.ids)

    # ------------------------------------------------------------------ queries

    def lost(self) -> np.ndarray:
        """``(N,)`` bool: low confidence for ``lifecycle.lost_after`` frames or more."""
        return self.low >= self.config.lifecycle.lost_after

    def tentative(self) -> np.ndarray:
        """``(N,)`` bool: detected and not confirmed yet (fewer than
        ``detector.confirm`` hits)."""
        return self.hits < self.config.detector.confirm

    def states(self) -> np.ndarray:
        """``(N,)`` str: each target's state, ``tentative``, ``lost`` or ``active``."""
        return np.where(self.tentative(), "tentative", np.where(self.lost(), "lost", "active"))

    def footprints(self, gap: int) -> tuple[np.ndarray, np.ndarray]:
        """Where the confirmed targets' motion shows between the next frame and the one
        ``gap`` frames before it (the detector leaves it out; tentative targets are left
        in, so it can centre them on theirs): ``(2M, 2)`` px, where each is predicted next
        and where it was then (where it was born, if later), and ``(2M,)`` bool: which
        are :meth:`young`."""
        sure = ~self.tentative()
        back = self.history[sure, -min(gap, self.history.shape[1])]
        back = np.where(np.isfinite(back), back, self.oldest()[sure])
        young = self.young()[sure]
        return (np.concatenate([self.predicted()[sure], back]).reshape(-1, 2),
                np.concatenate([young, young]))

    def oldest(self) -> np.ndarray:
        """``(N, 2)`` px: each target's oldest position in the history (where it was
        born, for one younger than the history)."""
        h = self.history
        return h[np.arange(len(h)), np.argmax(np.isfinite(h[:, :, 0]), axis=1)]

    def young(self) -> np.ndarray:
        """``(N,)`` bool: targets born less than twice ``detector.window`` frames ago
        (where a detected one sits on a person is least sure)."""
        return self.age < 2 * self.config.detector.window

    def predicted(self) -> np.ndarray:
        """``(N, 2)`` constant-velocity prediction for the next frame, px."""
        return self.pos + self.vel

    def motion_known(self) -> np.ndarray:
        """``(N,)`` 1.0 where the velocity has been observed (a seed's first move has no
        motion prior: its velocity is unknown, not zero), else 0.0."""
        return (self.age >= 1).astype(np.float64)

    def _coherence(self, only: np.ndarray | None = None):
        nb = self.config.neighbourhood
        radius = max(nb.radius, self.config.group.radius) * self.size
        return coherence(self.pos, self.history, radius, only)

    def neighbour_prediction(self, rows: np.ndarray | None = None) -> np.ndarray:
        """``(N, 2)`` neighbourhood-motion prediction: position plus the weighted mean
        velocity of up to ``max_neighbours`` coherent neighbours (own velocity if none);
        of the targets at ``rows`` only ``(K, 2)``, if given."""
        nb = self.config.neighbourhood
        only = None
        if rows is not None:
            only = np.zeros(len(self.ids), bool)
            only[rows] = True
        pairs, dist, corr = self._coherence(only)
        coherent = (corr >= nb.min_correlation) & (dist <= nb.radius * self.size)
        out = neighbour_motion(self.pos, self.vel, pairs, dist, coherent, nb.max_neighbours,
                               nb.scale * self.size)
        return out if rows is None else out[rows]

    def edge_index(self) -> tuple[np.ndarray, np.ndarray]:
        """Group edges as current target indices ``(E', 2)`` and their lengths ``(E',)``
        (edges with an end that is not among the targets are dropped)."""
        if not self.edges.size or not len(self.ids):
            return np.zeros((0, 2), np.int64), np.zeros(0)
        at, found = index_of(self.ids, self.edges)
        keep = found.all(axis=1)
        return at[keep], self.edge_len[keep]

    def update_mask(self) -> np.ndarray:
        """``(N,)`` bool: targets whose appearance model may learn this frame — a strong
        response and no other target closer than ``appearance.crowded_distance``."""
        a = self.config.appearance
        ok = self.score >= a.min_update_score
        if a.crowded_distance > 0 and len(self.ids) > 1:
            r = a.crowded_distance * self.size  # farther than r: inf, which passes too
            d, _ = cKDTree(self.pos).query(self.pos, k=2, distance_upper_bound=r)
            ok &= d[:, 1] >= r
        return ok

    def ending(self, width: int, height: int) -> np.ndarray:
        """``(N,)`` bool: targets that end now — they left the image, have been low
        confident for ``lifecycle.dead_after`` frames (lost, and not re-acquired), or
        follow the same person as another target (:meth:`merged`)."""
        return (self.leaving(width, height) | (self.low >= self.config.lifecycle.dead_after)
                | self.merged())

    def merged(self) -> np.ndarray:
        """``(N,)`` bool: the second target of each pair that has stayed within
        ``lifecycle.merge_distance`` of their size (the mean box side of the two) of each
        other for the last ``merge_after`` positions of the history: two tracks on one
        person (a track that lost its own and found someone already tracked, or two
        births of one person). Of the two, the one with the lower response now ends; the
        younger on a tie, then the higher id. Real people this close are one in front of
        the other, so one of the two tracks follows the wrong person either way."""
        c = self.config.lifecycle
        n = len(self.ids)
        out = np.zeros(n, bool)
        if c.merge_distance <= 0 or n < 2:
            return out
        size = self.wh.mean(axis=1)  # each pair at its own scale (perspective)
        pairs = cKDTree(self.pos).query_pairs(c.merge_distance * size.max(),
                                              output_type="ndarray")
        if not len(pairs):
            return out
        i, j = pairs[:, 0], pairs[:, 1]
        reach = c.merge_distance * 0.5 * (size[i] + size[j])
        h = self.history[:, -c.merge_after:]
        gap = np.linalg.norm(h[i] - h[j], axis=2)  # (P, k); NaN before a birth
        together = np.all(gap <= reach[:, None], axis=1)  # NaN is False: both old enough
        i, j = i[together], j[together]
        s, age, ids = self.score, self.age, self.ids
        j_wins = ((s[j] > s[i]) | ((s[j] == s[i]) & (
            (age[j] > age[i]) | ((age[j] == age[i]) & (ids[j] < ids[i])))))
        out[np.where(j_wins, i, j)] = True
        return out

    def leaving(self, width: int, height: int) -> np.ndarray:
        """``(N,)`` bool: centre beyond the image border by more than ``exit_margin``."""
        m = self.config.lifecycle.exit_margin
        x, y = self.pos[:, 0], self.pos[:, 1]
        return (x < -m) | (y < -m) | (x >= width + m) | (y >= height + m)

    # ------------------------------------------------------------------ changes

    def advance(self, new: np.ndarray, score: np.ndarray) -> None:
        """Move every target to ``new`` ``(N, 2)`` px with response ``score`` ``(N,)``."""
        a = self.config.motion.smoothing
        low = score < self.config.lifecycle.min_score
        self.age += 1
        # the average of the moves seen so far until there are 1 / smoothing of them (the
        # first move is the velocity, not half of it); a move made without appearance
        # evidence teaches the velocity less (coasting)
        a_seen = np.maximum(a, 1.0 / np.maximum(self.age, 1))
        a = np.where(low, a * self.config.motion.coast, a_seen)[:, None]
        self.vel = a * (new - self.pos) + (1.0 - a) * self.vel
        self.pos = np.asarray(new, np.float64).copy()
        self.score = np.asarray(score, np.float64).copy()
        self.low = np.where(low, self.low + 1, 0)
        self.history = np.roll(self.history, -1, axis=1)
        self.history[:, -1] = self.pos
        self.frame += 1

    def keep(self, index: np.ndarray) -> None:
        """Keep only the targets at ``index`` (in that order)."""
        for name in PER_TARGET:
            setattr(self, name, getattr(self, name)[index])

    def born(self, ids: np.ndarray, pos: np.ndarray, wh: np.ndarray,
             tentative: bool = False) -> None:
        """Append new targets at ``pos`` ``(K, 2)`` px with boxes ``wh`` ``(K, 2)``: no
        velocity yet, age 0, full confidence, no history before now; ``tentative`` for
        detected ones (no hits yet), else confirmed."""
        k = len(ids)
        hits = 0 if tentative else self.config.detector.confirm
        hist = np.full((k, self.history.shape[1], 2), np.nan)
        hist[:, -1] = pos
        self.extend({"ids": np.asarray(ids, np.int64), "pos": np.asarray(pos, float),
                     "wh": np.asarray(wh, float), "vel": np.zeros((k, 2)),
                     "low": np.zeros(k, np.int64), "score": np.ones(k),
                     "age": np.zeros(k, np.int64), "history": hist,
                     "hits": np.full(k, hits, np.int64)})

    def extend(self, state: Mapping[str, np.ndarray]) -> None:
        """Append the targets of ``state`` (per-target arrays as in :meth:`state`)."""
        for name in PER_TARGET:
            mine = getattr(self, name)
            setattr(self, name, np.concatenate([mine, np.asarray(state[name], mine.dtype)]))

    def rebuild_groups(self) -> None:
        """Groups from the strongly coherent pairs, each held by its spanning tree."""
        g = self.config.group
        if not g.enabled or len(self.ids) < 2:
            self.edges, self.edge_len = np.zeros((0, 2), np.int64), np.zeros(0)
            return
        pairs, dist, corr = self._coherence()
        known = np.isfinite(self.history[:, 0, 0])  # a full history: coherence is measured
        coherent = ((corr >= g.min_correlation) & (dist <= g.radius * self.size)
                    & known[pairs[:, 0]] & known[pairs[:, 1]]) if pairs.size else np.zeros(0, bool)
        edges, length = group_edges(len(self.ids), pairs, dist, coherent)
        self.edges, self.edge_len = self.ids[edges].reshape(-1, 2), length

    def rebuild_due(self) -> bool:
        """Whether the groups are rebuilt after this frame (every ``group.rebuild_every``)."""
        return self.frame % self.config.group.rebuild_every == 0

    # ------------------------------------------------------------------ state

    def state(self, index: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Plain arrays (for the wire or a checkpoint): the per-target arrays (all, or
        the targets at ``index``), ``edges``/``edge_len`` (all) and ``frame``."""
        sel = slice(None) if index is None else index
        out = {name: np.ascontiguousarray(getattr(self, name)[sel]) for name in PER_TARGET}
        out.update(edges=self.edges.copy(), edge_len=self.edge_len.copy(),
                   frame=np.asarray(self.frame, np.int64))
        return out

    @classmethod
    def from_state(cls, state: Mapping[str, np.ndarray], config: TrackerConfig,
                   size: float) -> Dynamics:
        """The inverse of :meth:`state`."""
        d = cls(state["ids"], state["pos"], state["wh"], config, size)
        d.load(state)
        return d

    def load(self, state: Mapping[str, np.ndarray]) -> None:
        """Replace everything with ``state`` (from :meth:`state`; a state without
        ``hits``, from before detection, has every target confirmed)."""
        for name in PER_TARGET:
            if name == "hits" and name not in state:
                self.hits = np.full(len(self.ids), self.config.detector.confirm, np.int64)
                continue
            setattr(self, name, np.array(state[name], dtype=getattr(self, name).dtype))
        self.edges = np.array(state["edges"], np.int64).reshape(-1, 2)
        self.edge_len = np.array(state["edge_len"], np.float64).reshape(-1)
        self.frame = int(state["frame"])
