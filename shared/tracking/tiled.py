"""Tracking split over spatial tiles: the tile workers' and the merger's arithmetic.

No transport here: the services (``crowdtrack.tracker``, ``crowdtrack.merger``)
move these objects over zenoh. One frame ``f`` goes:

1. every tile's :class:`TileTracker` holds the targets of its *region* — its tile
   grown by the halo — as they were after frame ``f - 1``: the targets it owns
   (centre inside the tile) and replicas of its neighbours' targets (state only; their
   models are their owners'). :meth:`TileTracker.prepare` searches the owned targets
   on the frame's crop and returns the best candidate of those in another tile's region
   (:class:`GhostSet`); :meth:`TileTracker.finish` solves the BQP of the owned targets'
   candidates with each replica held at its owner's best candidate, and answers for the
   owned ones (:class:`TileAnswer`; with the candidates of those in another region, for
   the merger's border resolution);
2. the :class:`TileMerger` takes each target's answer from its owner, re-solves
   targets of different tiles driven onto one spot jointly, advances the global
   :class:`~crowdtrack.tracking.dynamics.Dynamics` exactly as the single-process
   tracker does (velocities, confidence, ends, groups, who may learn) and returns
   that state, a part for each tile (:func:`iter_tile_parts`);
3. every tile applies its part (:meth:`TileTracker.apply`): positions, then the model
   updates of its owned targets, and names the owned targets that now cross into
   another tile — their models go to that tile (:meth:`TileTracker.handoff`) — and
   :meth:`TileTracker.admit` takes in the targets entering its own tile with the models
   their owners sent.

A target crossing a border therefore keeps its id and its model: ownership changes,
nothing is re-seeded (docs/PIPELINE.md, "One frame").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from crowdtrack.bqp import solve_bqp
from crowdtrack.io.tables import Seeds
from crowdtrack.tiling import Grid
from crowdtrack.tracking.appearance import KCF, NCC
from crowdtrack.tracking.camera import AUTO_ANCHOR, window_anchor
from crowdtrack.tracking.candidates import Candidates, subpixel_shift
from crowdtrack.tracking.config import TrackerConfig
from crowdtrack.tracking.dynamics import PER_TARGET, Dynamics, index_of
from crowdtrack.tracking.entries import MotionPeaks, Peaks, detect, head_climb, user_id_problem
from crowdtrack.tracking.flow import FlowMoves
from crowdtrack.tracking.pairwise import pair_matrix, proximity_pairs
from crowdtrack.tracking.patches import feature_channels, fft_size
from crowdtrack.tracking.tracker import FrameTracks, Search, Tracker, detector_pool, make_model

__all__ = ["GhostSet", "MergeResult", "TileAnswer", "TileMerger", "TileTracker", "crop_margin",
           "halo_width", "iter_tile_parts", "neighbours", "propose_tiles", "stream_size",
           "tile_parts"]


def stream_size(seeds: Seeds) -> float:
    """The target size, px, that scales every term for the whole stream (the seeds'
    median, as the single-process tracker uses)."""
    return float(np.median(seeds.wh)) if len(seeds.ids) else 16.0


def halo_width(config: TrackerConfig, size: float) -> float:
    """Halo, px, around a tile: the reach of one target's terms, so that an owned
    target's coupled partners are all in the tile's problem. SPEC §2 asks at least
    ``search radius + proximity range + longest group edge``; the pair terms reach
    ``2 x search radius + proximity range`` between two targets' centres, and an owned
    target's neighbourhood motion reads its neighbours within ``neighbourhood radius``.
    The largest of the three (a replica's own neighbours need not be here: its owner
    searches it, :class:`GhostSet`)."""
    c = config
    r, prox = c.candidates.radius, c.proximity.cutoff * c.proximity.sigma
    return float(max(r + prox + c.group.radius, 2.0 * r + prox, c.neighbourhood.radius) * size)


def crop_margin(config: TrackerConfig, size: float) -> int:
    """Pixels a tile's crop extends beyond the tile: what the search windows of the
    tile's own targets reach (replicas are searched by their owners) — one target size
    of motion, the search radius and half a filter window (windows cut at up to 3x
    with ``appearance.scale``, and moved down by ``appearance.anchor``) — plus 2 px so
    that the features' 3x3 gradient is the full frame's everywhere a window reaches;
    with ``motion.flow``, at least what measuring a move reads (:meth:`FlowMoves.reach`)."""
    a = config.appearance
    window = fft_size(size, a.padding)
    grow = 3.0 if a.scale else 1.0
    # "auto" is decided from the seeds by each worker: count what it may choose
    anchor = max(AUTO_ANCHOR, abs(a.anchor) if a.anchor != "auto" else 0.0)
    search = int(math.ceil((1.0 + config.candidates.radius) * size
                           + grow * (window / 2 + anchor * size) + 2))
    m = config.motion
    flow = FlowMoves.reach(size) if m.enabled and m.flow != "off" else 0
    return max(search, flow)


def _in_region(grid: Grid, tile: int, halo: float, xy: np.ndarray) -> np.ndarray:
    x0, y0, x1, y1 = grid.rect(tile)
    x, y = xy[:, 0], xy[:, 1]
    return (x >= x0 - halo) & (x < x1 + halo) & (y >= y0 - halo) & (y < y1 + halo)


def neighbours(grid: Grid, tile: int, halo: float) -> list[int]:
    """The other tiles whose regions (tiles grown by ``halo`` px) overlap ``tile``'s: the
    tiles whose targets can be replicas of it, and whose ghosts and hand-offs it needs."""
    mine = grid.rect(tile)
    return [u for u in range(grid.tiles)
            if u != tile and _overlap(mine, grid.rect(u), 2 * halo)]


def _overlap(a, b, gap: float) -> bool:
    """Whether rectangles ``a`` and ``b`` ``(x0, y0, x1, y1)`` come within ``gap`` px."""
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def model_check(config: TrackerConfig, size: float):
    """``check(ids (K,), model state) -> str | None``: why a model received from another
    process (a hand-off, a checkpoint) cannot join this stream's tile trackers — another
    kind, other parameters, shapes or feature channels — or None when it can."""
    template = make_model(config, fft_size(size, config.appearance.padding), size)
    template.channels = len(feature_channels())
    return lambda ids, state: template.join_problem(state, len(ids))


@dataclass(frozen=True)
class TileAnswer:
    """One tile's answer for one frame.

    Attributes:
        tile: the tile.
        frame: the frame answered.
        ids: ``(K,)`` ids of the targets the tile owned.
        pos: ``(K, 2)`` their chosen positions, px; ``score`` ``(K,)`` responses.
        iterations: Frank-Wolfe iterations of the tile's solve.
        border: ``(B,)`` ids of the owned targets inside another tile's region, whose
            candidates follow: ``sizes`` ``(B,)``, ``cand_pos`` ``(M, 2)`` px (sub-pixel
            refined), ``cand_cost`` ``(M,)``, ``cand_score`` ``(M,)``, ``cand_hold``
            ``(B, 2)`` px: where each goes if the merger's re-solve picks a candidate it
            is held at (its prediction; NaN: never held), and ``cand_held`` ``(M,)``
            bool: the candidates it is held at (low-confident with ``motion.hold``,
            static background with ``appearance.static_after``; empty: the low-confident
            ones, as answers from before static background).
        seconds: the tile's time for the frame (propose), s.
        targets: targets in the tile's problem (owned and replicas).
        peaks: the detector's motion peaks in the tile's pixels of the frame.
    """

    tile: int
    frame: int
    ids: np.ndarray
    pos: np.ndarray
    score: np.ndarray
    iterations: int = 0
    border: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sizes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    cand_pos: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cand_cost: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cand_score: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cand_hold: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cand_held: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    seconds: float = 0.0
    targets: int = 0
    peaks: Peaks = field(default_factory=Peaks.empty)


class TileTracker:
    """The targets of one tile's region, tracked on the tile's crops.

    Args:
        tile: this tile's index in ``grid``.
        grid: the tiles of the full image.
        config: the tracker configuration (the same for every tile and the merger).
        seeds: all seeds of the stream (the tile keeps those of its region).
        first_crop: frame 0 cut at ``crop_origin`` (at least the region's crop).
        crop_origin: ``(x, y)`` px of the crop's top-left pixel.
        size: the stream's target size (:func:`stream_size`).
        halo: region = tile grown by this many px (:func:`halo_width`).
    """

    _proposed: np.ndarray | None = None  # the last proposal's positions, for learn_ahead
    _answer: tuple[np.ndarray, np.ndarray] | None = None  # (pos, score), for respond_ahead
    # the owned targets in another tile's region, between prepare and finish (rows)
    _border = np.zeros(0, np.int64)
    _search = None  # the own targets' search between prepare and finish
    _job = None  # the detector's pixel stage on its thread, between prepare and finish
    _peaks = Peaks.empty()
    _frame = 0
    missing_ghosts = 0  # replicas of the last finish that no ghost held (fixed there)
    _near: list[int] | None = None  # the tiles whose regions overlap this one's

    def __init__(self, tile: int, grid: Grid, config: TrackerConfig, seeds: Seeds,
                 first_crop: np.ndarray, crop_origin: tuple[int, int], size: float,
                 halo: float) -> None:
        self.tile, self.grid, self.config, self.halo = int(tile), grid, config, float(halo)
        keep = self.region(seeds.xy)
        local = Seeds(ids=seeds.ids[keep], xy=seeds.xy[keep], wh=seeds.wh[keep])
        # the replicas' models are their owners' to learn: blank here
        self.tracker = Tracker(local, first_crop, config, origin=crop_origin,
                               image_size=(grid.width, grid.height), size=size, detector=False,
                               anchor=window_anchor(config, seeds.xy, seeds.wh, grid.height),
                               learn=self.owns(local.xy))
        self._owned = self.owns(self.tracker.dyn.pos)  # ownership in the frame proposed
        self._detector(size)
        if self.detector is not None:
            self.detector(first_crop, crop_origin)

    def _detector(self, size: float) -> None:
        """The detector's first stage for this tile's pixels (None when switched off)."""
        self.detector = (MotionPeaks(self.config.detector, size,
                                     (self.grid.width, self.grid.height),
                                     area=self.grid.rect(self.tile),
                                     climb=head_climb(self.config.detector, self.tracker.anchor))
                         if self.config.detector.enabled else None)

    @classmethod
    def resume(cls, tile: int, grid: Grid, config: TrackerConfig,
               state: Mapping[str, np.ndarray], crop: np.ndarray, crop_origin: tuple[int, int],
               size: float, halo: float, checkpoint: tuple | None = None,
               anchor: float | None = None) -> TileTracker:
        """Take over ``tile`` mid-stream (its worker died): the region's targets with
        everything from the merger's ``state``, appearance models from the tile's last
        ``checkpoint`` ``(ids, model state[, modelled (K,) bool])`` where it has them
        (``modelled`` False: a replica's blank model, not taken; the model holds either
        every one of ``ids`` or only the modelled ones, in order), the others learnt from
        ``crop`` (the frame about to be tracked) at their state positions. The
        detector has no past frame: it finds no motion in the first ``gap`` frames.

        The targets the checkpoint holds come first, in its order: from a checkpoint the
        last worker took after applying ``state`` (a planned hand-over) the tile is then
        the same problem, target for target, as that worker's, and solves alike.

        ``state`` needs to hold only the region's targets (the tile's part of the merged
        state, :func:`tile_parts`); ``anchor`` is the stream's window anchor
        (:func:`~crowdtrack.tracking.camera.window_anchor` of its seeds, as the tiles
        started with; default: decided from ``state``'s targets)."""
        obj = cls.__new__(cls)
        obj.tile, obj.grid, obj.config, obj.halo = int(tile), grid, config, float(halo)
        at = obj.region(state["pos"]).nonzero()[0]
        if checkpoint is not None and len(at):
            rank = {int(i): k for k, i in enumerate(np.asarray(checkpoint[0]).reshape(-1))}
            ids = np.asarray(state["ids"])[at]
            key = [rank.get(int(i), len(rank) + n) for n, i in enumerate(ids)]
            at = at[np.asarray(key).argsort(kind="stable")]
        sub = _subset(state, at)
        seeds = Seeds(ids=sub["ids"], xy=sub["pos"].reshape(-1, 2), wh=sub["wh"].reshape(-1, 2))
        if anchor is None:  # "auto": from the state's targets (the seeds decided it at
            # the start; over the whole state the two agree but for a handful of targets)
            anchor = window_anchor(config, np.asarray(state["pos"]).reshape(-1, 2),
                                   np.asarray(state["wh"]).reshape(-1, 2), grid.height)
        obj.tracker = Tracker(seeds, crop, config, origin=crop_origin,
                              image_size=(grid.width, grid.height), size=size, detector=False,
                              resumed=True, anchor=anchor, learn=obj.owns(seeds.xy))
        obj.tracker.dyn.load(sub)
        obj._detector(size)
        obj.restored = 0
        if checkpoint is not None and checkpoint[1] is not None and len(at):
            ids, model = np.asarray(checkpoint[0], np.int64).reshape(-1), checkpoint[1]
            cls_ = KCF if config.appearance.model == "kcf" else NCC
            saved = cls_.from_state(model)
            mask = (np.asarray(checkpoint[2], bool).reshape(-1)
                    if len(checkpoint) > 2 and checkpoint[2] is not None else None)
            every = len(saved) == len(ids)  # else the model holds the modelled rows only
            if not every and (mask is None or len(saved) != int(mask.sum())):
                raise ValueError(f"checkpoint: a model of {len(saved)} targets for "
                                 f"{len(ids)} ids, {'no' if mask is None else int(mask.sum())}"
                                 " of them modelled")
            where, found = index_of(ids if every else ids[mask], obj.tracker.dyn.ids)
            if every and mask is not None:  # blank rows: replicas
                found &= mask[where]
            obj.tracker.model.assign(found.nonzero()[0], saved, where[found])
            obj.restored = int(found.sum())
        obj._owned = obj.owns(obj.tracker.dyn.pos)
        return obj

    # ------------------------------------------------------------------ geometry

    def region(self, xy: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: points inside this tile grown by the halo."""
        return _in_region(self.grid, self.tile, self.halo, np.asarray(xy, float).reshape(-1, 2))

    def owns(self, xy: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: points inside this tile."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return self.grid.tile_of(xy) == self.tile if len(xy) else np.zeros(0, bool)

    def _in_other_region(self, xy: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: points (of this tile's region) inside another tile's region."""
        out = np.zeros(len(xy), bool)
        for u in self._neighbours():
            out |= _in_region(self.grid, u, self.halo, xy)
        return out

    def _neighbours(self) -> list[int]:
        """The other tiles whose regions overlap this one's."""
        if self._near is None:
            self._near = neighbours(self.grid, self.tile, self.halo)
        return self._near

    @property
    def ids(self) -> np.ndarray:
        """Ids of every target in the tile's problem (owned and replicas)."""
        return self.tracker.dyn.ids

    # ------------------------------------------------------------------ a frame

    def look(self, crop: np.ndarray, origin: tuple[int, int]) -> None:
        """The next crop's pixel work that needs no targets (:meth:`Tracker.look`), done
        before :meth:`apply` and :meth:`admit` of the previous frame's state: the
        :meth:`prepare` of this same crop takes it."""
        self.tracker.look(crop, origin)

    def prepare(self, crop: np.ndarray, origin: tuple[int, int], frame: int, *,
                feats: np.ndarray | None = None,
                on_ghosts: Callable[[GhostSet], None] | None = None) -> GhostSet:
        """Frame ``frame``'s first half: search this tile's own targets on its crop
        (responses and candidates, :meth:`Tracker.search`) and run the detector's pixel
        stage (on a thread; after the search with ``compute.threads = 1``). Returns the
        best candidate of each owned target that lies in another tile's region: those
        tiles' problems hold them there (their ghosts). ``feats``: the crop's
        :func:`~crowdtrack.tracking.patches.features`, if already computed.
        ``on_ghosts``: called once with the ghosts as soon as they are known — those
        targets are searched first, so the neighbours waiting for them need not wait
        for the rest of the search."""
        d = self.tracker.dyn
        own = self.owns(d.pos)
        self._owned = own
        self._frame = int(frame)
        self._peaks, self._job = Peaks.empty(), None
        fp = d.footprints(self.config.detector.gap) if self.detector is not None else None
        if fp is not None and self.config.compute.thread_count() != 1:
            self._job = detector_pool().submit(self.detector, crop, origin, *fp)
        self._search = None
        rows = own.nonzero()[0]
        early = self._in_other_region(d.pos[rows])  # their candidates are ghosts
        self._border = rows[early]
        sent: GhostSet | None = None

        def send(g: GhostSet) -> None:
            nonlocal sent
            if on_ghosts is not None and sent is None:
                sent = g
                on_ghosts(g)

        try:
            if rows.size:
                if not early.any():
                    send(GhostSet.empty(self.tile, self._frame))
                self._search = self.tracker.search(
                    crop, origin, feats=feats, rows=rows,
                    early=early if on_ghosts is not None else None,
                    on_early=lambda s: send(self._ghosts(s, np.arange(len(s.rows)))))
            else:
                self.tracker.keep_features(crop, origin, feats=feats)
            if fp is not None and self.config.compute.thread_count() == 1:
                self._peaks = self.detector(crop, origin, *fp)
        except BaseException:
            self._peaks = self._detected()
            raise
        if sent is not None:  # the early part's ghosts: the same targets, in order
            return sent
        ghosts = self._ghosts(self._search, early.nonzero()[0])
        send(ghosts)
        return ghosts

    def _detected(self) -> Peaks:
        job, self._job = self._job, None
        return self._peaks if job is None else job.result()

    def _ghosts(self, s: Search | None, k: np.ndarray) -> GhostSet:
        """The targets ``k`` (indices into ``s.rows``) of search ``s`` — owned targets in
        another tile's region — each with its best candidate (the least linear cost): where
        the neighbours' problems hold it (:func:`_replica_candidates`)."""
        d = self.tracker.dyn
        if s is None:
            return GhostSet.empty(self.tile, self._frame)
        best = _best_candidates(s.cand.cost, s.cand.starts, s.cand.sizes, k)
        return GhostSet(tile=self.tile, frame=self._frame, ids=d.ids[s.rows[k]].copy(),
                        origin=s.origin[k].copy(), sizes=np.ones(len(k), np.int64),
                        pos=s.cand.pos[best], cost=s.cand.cost[best])

    def sources(self) -> set[int]:
        """The other tiles whose ghosts this tile's problem needs (those owning its
        replicas), after :meth:`prepare`."""
        d = self.tracker.dyn
        rep = ~self._owned
        if not rep.any() or self._search is None:
            return set()
        return set(int(u) for u in np.unique(self.grid.tile_of(d.pos[rep]))) - {self.tile}

    def finish(self, ghosts: list[GhostSet] | tuple[GhostSet, ...] = ()) -> TileAnswer:
        """Frame's second half: the region's BQP over the owned targets' candidates, with
        each replica fixed at its best candidate from its owner's ``ghosts`` (one
        candidate; a replica none of them holds at its prediction, counted in
        :attr:`missing_ghosts`); the answer for the owned targets."""
        d, s = self.tracker.dyn, self._search
        peaks = self._detected()
        frame = self._frame
        self._proposed, self._search = None, None
        self.missing_ghosts = 0
        if s is None:
            return TileAnswer(tile=self.tile, frame=frame, ids=np.zeros(0, np.int64),
                              pos=np.zeros((0, 2)), score=np.zeros(0), peaks=peaks)
        comp = (~self._owned).nonzero()[0]
        others, others_origin, self.missing_ghosts = _replica_candidates(
            d.ids[comp], d.predicted()[comp], ghosts)
        p = self.tracker.solve(s, others, others_origin)
        self._proposed = p.pos
        self._answer = (p.pos, p.score)
        own = self._owned
        cand = p.candidates
        b = self._border  # own & in another tile's region, as prepare found them
        if b.size:
            sizes = cand.sizes[b]
            rows = _block_rows(cand.starts, cand.sizes, b)
            refined = cand.pos[rows].astype(np.float64)
            if self.config.candidates.subpixel:
                block = b.repeat(sizes)  # the target of each of these candidates
                local = s.rows.searchsorted(block)  # its response
                shift = subpixel_shift(p.response, cand.offset[rows], which=local)
                if p.step is not None:  # windows cut at their targets' own scale
                    shift = shift * p.step[block, None]
                refined = refined + shift
            hold = (np.full((len(b), 2), np.nan) if p.hold is None
                    else np.asarray(p.hold[b], np.float64))
            held = (np.zeros(len(rows), bool) if p.held is None
                    else np.asarray(p.held[rows], bool))
            extra = dict(border=d.ids[b], sizes=sizes, cand_pos=refined,
                         cand_cost=cand.cost[rows], cand_score=cand.score[rows],
                         cand_hold=hold, cand_held=held)
        else:
            extra = {}
        return TileAnswer(tile=self.tile, frame=frame, ids=d.ids[own], pos=p.pos[own],
                          score=p.score[own], iterations=p.iterations,
                          targets=len(d), peaks=peaks, **extra)

    def propose(self, crop: np.ndarray, origin: tuple[int, int], frame: int, *,
                feats: np.ndarray | None = None,
                ghosts: list[GhostSet] | tuple[GhostSet, ...] = ()) -> TileAnswer:
        """:meth:`prepare` then :meth:`finish` with ``ghosts`` (known already: a tile
        without neighbours, or a test). Tiles of one process: :func:`propose_tiles`."""
        self.prepare(crop, origin, frame, feats=feats)
        return self.finish(ghosts)

    def learn_ahead(self) -> None:
        """Compute the model updates at the positions just proposed, for :meth:`apply`
        to blend where the merged state puts a target on the same pixel
        (:meth:`Tracker.learn_ahead`): a worker does it while the merger merges."""
        if self._proposed is not None:
            self.tracker.learn_ahead(self._proposed)
            self._proposed = None

    def respond_ahead(self, crop: np.ndarray, origin: tuple[int, int],
                      stop: Callable[[], bool] | None = None) -> int:
        """While the merged state of the frame just proposed is on its way, the next
        crop's appearance responses of the own targets that stay in this tile, guessing
        that the state keeps this tile's answer (:meth:`Tracker.respond_ahead`): after
        :meth:`finish`, :meth:`learn_ahead` and :meth:`look` of that crop, until
        ``stop()``. The next :meth:`prepare` takes what the state bears out, bit for
        bit. Returns the targets responded."""
        if self._answer is None:
            return 0
        pos, score = self._answer
        rows = (self._owned & self.owns(pos)).nonzero()[0]
        return self.tracker.respond_ahead(crop, origin, pos, score, rows, stop)

    def apply(self, state: Mapping[str, np.ndarray]) -> np.ndarray:
        """Take the merged state after the proposed frame: ended targets go, the others
        get their merged positions and everything else, then every owned target's model
        that may learn (``state["learn"]``) does. Returns the ids of the targets this
        tile owned that now cross into another tile (their models go to their new owner:
        :meth:`handoff`)."""
        t = self.tracker
        owned_before = self._owned
        self._answer = None
        at, found = index_of(state["ids"], t.dyn.ids)
        if not found.all():
            keep = found.nonzero()[0]
            t.select(keep)
            at, owned_before = at[keep], owned_before[keep]
        t.dyn.load(_subset(state, at))
        self._owned = owned_before
        # only the owned targets' models are this tile's to learn (the replicas' live
        # with their owners)
        t.learn(np.asarray(state["learn"], bool)[at] & owned_before)
        if "fresh" in state:  # tentative targets the detector moved: models learnt there
            t.learn_afresh(np.asarray(state["fresh"], bool)[at] & owned_before)
        return t.dyn.ids[owned_before & ~self.owns(t.dyn.pos)]

    def handoff(self, ids: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
        """The appearance models of the targets ``ids``: ``(ids, model state)`` — one
        model holding them in that order (:meth:`KCF.state`), None for none."""
        at, found = index_of(self.tracker.dyn.ids, np.asarray(ids, np.int64))
        at = at[found]
        if not at.size:
            return np.zeros(0, np.int64), None
        return self.tracker.dyn.ids[at].copy(), self.tracker.model.take(at).state()

    def needs(self, state: Mapping[str, np.ndarray]) -> np.ndarray:
        """Ids entering this tile's region with ``state``: their models must come from
        their owners before :meth:`admit`."""
        inside = self.region(state["pos"])
        _, known = index_of(self.tracker.dyn.ids, state["ids"])
        return np.asarray(state["ids"])[inside & ~known]

    def needs_models(self, state: Mapping[str, np.ndarray]) -> np.ndarray:
        """The ids this tile owns with ``state`` and did not own in the frame proposed:
        their models must come from their last owners before :meth:`admit` (those born
        on this frame learn from this tile's crop instead)."""
        ids = np.asarray(state["ids"])
        if not ids.size:
            return ids
        at, known = index_of(self.tracker.dyn.ids, ids)
        had = known & (self._owned[at] if len(self._owned) else False)
        return ids[self.owns(state["pos"]) & ~had & (np.asarray(state["age"]) > 0)]

    def admit(self, state: Mapping[str, np.ndarray],
              handoffs: list[tuple[np.ndarray, Mapping[str, np.ndarray] | None]],
              relearn: bool = False) -> None:
        """Drop the targets that left the region, add those that entered it, and give the
        targets this tile now owns (:meth:`needs_models`) the models their last owners
        sent (:meth:`handoff`, ``(ids, model state)`` pairs); targets born on this frame
        (age 0) learn from this tile's crop of it, and replicas get blank models (their
        owners search them). KeyError when a model is in none of the hand-offs, unless
        ``relearn`` (its owner's worker died): then it is learnt from this tile's crop."""
        t = self.tracker
        wanted = set(int(i) for i in self.needs_models(state))
        stay = self.region(t.dyn.pos)
        if not stay.all():
            t.select(stay.nonzero()[0])
            self._owned = self._owned[stay]
        models = self._offered(handoffs, wanted)
        missing = sorted(wanted - set(models))
        if missing and not relearn:
            raise KeyError(f"tile {self.tile}: no model for entering targets {missing[:5]}")
        # targets held as replicas that this tile now owns: their owners' models
        _, rows = index_of(np.asarray(sorted(wanted), np.int64), t.dyn.ids)
        rows = rows.nonzero()[0]
        if rows.size:
            self._take_models(rows, models)
        new = self.needs(state)
        if not new.size:
            return
        at, _ = index_of(state["ids"], new)
        born = np.asarray(state["age"])[at] == 0  # born on this frame: nobody has a model
        if born.any():
            b = at[born]
            tent = (np.asarray(state["hits"])[b] < self.config.detector.confirm
                    if "hits" in state else np.zeros(b.size, bool))
            # users' births, then the detector's (the merger's order); those born in a
            # neighbour's tile are replicas here: blank models (their owner learns them)
            for mine, tentative in ((~tent, False), (tent, True)):
                if mine.any():
                    xy = np.asarray(state["pos"])[b[mine]]
                    t.birth(np.asarray(state["ids"])[b[mine]], xy,
                            np.asarray(state["wh"])[b[mine]], tentative=tentative,
                            learn=self.owns(xy))
            at = at[~born]
        ids = np.asarray(state["ids"])[at]
        mine = np.isin(ids, list(wanted))
        got = mine & np.isin(ids, list(models))
        if got.any():  # entering this tile straight from outside its region
            for i in ids[got]:
                model, row = models[int(i)]
                t.model.extend(model.take([row]))
            t.add(_subset(state, at[got]))
        lost = mine & ~got
        if lost.any():  # their owner's worker is gone: learn them from this tile's crop
            t.relearn(_subset(state, at[lost]))
        if (~mine).any():
            t.add_unmodelled(_subset(state, at[~mine]))

    def _offered(self, handoffs, wanted: set[int]) -> dict[int, tuple[KCF | NCC, int]]:
        """id -> (model, row) of every wanted target found in ``handoffs`` (each hand-off
        holding one made into a model once)."""
        cls = KCF if self.config.appearance.model == "kcf" else NCC
        out: dict[int, tuple[KCF | NCC, int]] = {}
        for ids, state in handoffs:
            if state is None or not len(ids):
                continue
            rows = [(row, i) for row, i in enumerate(np.asarray(ids).reshape(-1).tolist())
                    if i in wanted and i not in out]
            if rows:
                model = cls.from_state(state)
                out.update((i, (model, row)) for row, i in rows)
        return out

    def _take_models(self, rows: np.ndarray, models: dict[int, tuple[KCF | NCC, int]]) -> None:
        """Give the targets at ``rows`` (replicas until now) their owners' models, or
        (their owners' workers gone) models learnt from the last crop."""
        t = self.tracker
        relearn = np.zeros(len(t.dyn), bool)
        for r in rows.tolist():
            hit = models.get(int(t.dyn.ids[r]))
            if hit is None:
                relearn[r] = True
            else:
                t.model.assign([r], hit[0], [hit[1]])
        t.learn_afresh(relearn)

    def modelled(self) -> np.ndarray:
        """``(N,)`` bool, in :attr:`ids` order: the targets whose models this tile holds
        (those it owns; a replica's model is blank here)."""
        return self.owns(self.tracker.dyn.pos)


@dataclass(frozen=True)
class GhostSet:
    """One tile's targets that lie in other tiles' regions, with their candidates for one
    frame: what those tiles' problems need of them, computed once by their owner
    (docs/PIPELINE.md, "Ghost candidates"). A tile sends each target's best candidate
    only (``sizes`` all 1): its neighbours hold their replicas there.

    Attributes:
        tile, frame: whose and which frame.
        ids: ``(B,)`` the targets.
        origin: ``(B, 2)`` int64 their search windows' centres, px.
        sizes: ``(B,)`` int64 candidates per target, each >= 1.
        pos: ``(M, 2)`` float64 candidate positions, px (not sub-pixel refined).
        cost: ``(M,)`` float64 candidates' linear costs.
    """

    tile: int
    frame: int
    ids: np.ndarray
    origin: np.ndarray
    sizes: np.ndarray
    pos: np.ndarray
    cost: np.ndarray

    @classmethod
    def empty(cls, tile: int, frame: int) -> GhostSet:
        return cls(tile=tile, frame=frame, ids=np.zeros(0, np.int64),
                   origin=np.zeros((0, 2), np.int64), sizes=np.zeros(0, np.int64),
                   pos=np.zeros((0, 2)), cost=np.zeros(0))


def _block_rows(starts: np.ndarray, sizes: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """Candidate indices of the blocks ``blocks``, block after block."""
    k = np.asarray(sizes)[blocks]
    if not k.size:
        return np.zeros(0, np.int64)
    first = (np.asarray(starts)[blocks] - (k.cumsum() - k)).repeat(k)
    return (first + np.arange(int(k.sum()))).astype(np.int64)


def _best_candidates(cost: np.ndarray, starts: np.ndarray, sizes: np.ndarray,
                     blocks: np.ndarray) -> np.ndarray:
    """``(len(blocks),)`` index of the least-``cost`` candidate of each of the blocks
    ``blocks`` (the first of equal ones)."""
    rows = _block_rows(starts, sizes, blocks)
    k = np.asarray(sizes)[blocks]
    if not rows.size or int(k.max()) == 1:
        return rows
    which = np.arange(len(k)).repeat(k)
    order = np.lexsort((np.asarray(cost)[rows], which))  # stable: ties by index
    return rows[order[k.cumsum() - k]]


def _replica_candidates(ids: np.ndarray, predicted: np.ndarray, ghosts
                        ) -> tuple[Candidates, np.ndarray, int]:
    """One candidate for each of the replicas ``ids`` ``(R,)`` (in that order): its
    owner's best from ``ghosts`` (:class:`GhostSet`; a build before session 18 sent
    every candidate, and the least cost is taken), and their windows' centres ``(R, 2)``;
    a replica none holds gets its ``predicted`` position, cost 0. Also how many none
    held."""
    sets = [g for g in ghosts if len(g.ids)]
    n = len(ids)
    out_pos, out_cost = np.rint(np.asarray(predicted, np.float64)).reshape(-1, 2), np.zeros(n)
    win = out_pos.astype(np.int64)
    found = np.zeros(n, bool)
    if sets:
        sizes = np.concatenate([g.sizes for g in sets]).astype(np.int64)
        cost = np.concatenate([g.cost for g in sets])
        best = _best_candidates(cost, sizes.cumsum() - sizes, sizes, np.arange(len(sizes)))
        at, found = index_of(np.concatenate([g.ids for g in sets]), np.asarray(ids, np.int64))
        f = found.nonzero()[0]
        out_pos[f] = np.concatenate([g.pos for g in sets]).reshape(-1, 2)[best[at[f]]]
        out_cost[f] = cost[best[at[f]]]
        win[f] = np.concatenate([g.origin for g in sets]).reshape(-1, 2)[at[f]]
    cand = Candidates(offset=np.zeros((n, 2), np.int64), pos=out_pos, cost=out_cost,
                      score=np.zeros(n), sizes=np.ones(n, np.int64))
    return cand, win, int(n - found.sum())


def propose_tiles(trackers: Mapping[int, TileTracker], crops: Mapping[int, tuple],
                  frame: int) -> dict[int, TileAnswer]:
    """Every tile's answer for ``frame`` in one process, as the workers of a pipeline
    give them: each searches its own targets (``crops[tile]`` = ``(crop, origin)``),
    then solves with every other tile's ghosts."""
    ghosts = [tt.prepare(*crops[t], frame) for t, tt in trackers.items()]
    return {t: tt.finish(ghosts) for t, tt in trackers.items()}


def tile_parts(state: Mapping[str, np.ndarray], grid: Grid, halo: float
               ) -> dict[int, dict[str, np.ndarray]]:
    """Each tile's part of a merged ``state`` (:attr:`MergeResult.state`): the targets
    whose centre is in the tile's region (:meth:`TileTracker.region`, grown by 1 px so
    that rounding cannot leave one out) in the state's order, the group edges with both
    ends among them, and ``ended`` and ``frame`` as they are. A tile's worker needs no
    other target: it applies, hands off and admits only its region's
    (:meth:`TileTracker.apply`, :meth:`TileTracker.admit`), its problem's group terms
    join targets of the region only, and a tile taken over starts from its region
    (:meth:`TileTracker.resume`). Returns tile -> arrays."""
    return dict(iter_tile_parts(state, grid, halo))


def iter_tile_parts(state: Mapping[str, np.ndarray], grid: Grid, halo: float
                    ) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
    """:func:`tile_parts` one tile at a time, ``(tile, arrays)`` in tile order: the merger
    sends each part as soon as it is cut."""
    pos = np.asarray(state["pos"], float).reshape(-1, 2)
    edges = np.asarray(state["edges"], np.int64).reshape(-1, 2)
    edge_len = np.asarray(state["edge_len"], float).reshape(-1)
    per_target = [k for k in state if k not in ("edges", "edge_len", "ended", "frame")]
    # each edge's ends as rows of the state (-1: not a target of it): once for all tiles
    at_end, found = index_of(np.asarray(state["ids"], np.int64), edges.reshape(-1))
    known = found.reshape(-1, 2).all(axis=1)
    ends = np.where(known[:, None], at_end.reshape(-1, 2), 0)
    for t in range(grid.tiles):
        inside = _in_region(grid, t, halo + 1.0, pos)
        at = inside.nonzero()[0]
        part = {k: np.asarray(state[k])[at] for k in per_target}
        both = (known & inside[ends[:, 0]] & inside[ends[:, 1]] if known.any()
                else np.zeros(len(edges), bool))
        part.update(edges=edges[both], edge_len=edge_len[both])
        part.update({k: state[k] for k in ("ended", "frame") if k in state})
        yield t, part


def _subset(state: Mapping[str, np.ndarray], at: np.ndarray) -> dict[str, np.ndarray]:
    out = {k: np.asarray(state[k])[at] for k in PER_TARGET if k in state}
    if "hits" not in out:  # a state from before the detector: everyone confirmed
        out["hits"] = np.full(len(np.asarray(at).reshape(-1)), _CONFIRMED, np.int64)
    out.update(edges=state["edges"], edge_len=state["edge_len"], frame=state["frame"])
    return out


#: the ``hits`` of a confirmed target, for states that carry none: above any
#: ``detector.confirm``
_CONFIRMED = 1 << 30


@dataclass(frozen=True)
class MergeResult:
    """A merged frame.

    Attributes:
        tracks: the global tracks after the frame (the stream's message).
        state: the global state for the tiles (:meth:`Dynamics.state` plus ``learn``
            ``(N,)`` bool: whose model learns, and ``fresh`` ``(N,)`` bool: whose model is
            learnt afresh at its position — tentative targets the detector re-centred).
        missing: targets no owner answered for (they keep coasting).
        conflicts: targets of different tiles driven within ``conflict_distance`` of
            each other and re-solved jointly.
        foreign: answers from a tile that did not own the target (dropped).
        ended: the targets that ended in this frame, at their last positions.
        detected: new tentative targets the detector found in this frame.
        unconfirmed: tentative targets dropped in this frame (never confirmed).
    """

    tracks: FrameTracks
    state: dict[str, np.ndarray]
    missing: int = 0
    conflicts: int = 0
    foreign: int = 0
    ended: FrameTracks | None = None
    detected: int = 0
    unconfirmed: int = 0


def _join(a: FrameTracks, b: FrameTracks) -> FrameTracks:
    """The rows of ``a`` then ``b`` (one frame)."""
    return FrameTracks(frame=a.frame, ids=np.concatenate([a.ids, b.ids]),
                       xy=np.concatenate([a.xy, b.xy]).reshape(-1, 2),
                       wh=np.concatenate([a.wh, b.wh]).reshape(-1, 2),
                       score=np.concatenate([a.score, b.score]),
                       state=np.concatenate([a.state, b.state]),
                       ended=np.concatenate([a.ended, b.ended]))


class _BorderCandidates:
    """The candidates the tiles sent of their border targets (:class:`TileAnswer`'s
    ``border``, ``sizes``, ``cand_*``), looked up by target id for the merger's re-solve
    of conflicts; a target sent by two tiles takes the later tile's."""

    def __init__(self, answers, low: float) -> None:
        answers = [a for a in answers if len(a.border)]

        def cat(parts: list[np.ndarray], empty: np.ndarray) -> np.ndarray:
            return np.concatenate(parts) if parts else empty

        self.ids = cat([np.asarray(a.border, np.int64) for a in answers], np.zeros(0, np.int64))
        self.sizes = cat([np.asarray(a.sizes, np.int64) for a in answers],
                         np.zeros(0, np.int64))
        self.starts = self.sizes.cumsum() - self.sizes
        self.pos = cat([a.cand_pos for a in answers], np.zeros((0, 2)))
        self.cost = cat([a.cand_cost for a in answers], np.zeros(0))
        self.score = cat([a.cand_score for a in answers], np.zeros(0))
        # not given: nothing is held
        self.hold = cat([a.cand_hold if len(a.cand_hold) else np.full((len(a.border), 2), np.nan)
                         for a in answers], np.zeros((0, 2)))
        # not given (an answer from before static background): the low-confident
        self.held = cat([a.cand_held if len(a.cand_held) else a.cand_score < low
                         for a in answers], np.zeros(0, bool))
        # the last entry of each id (the later tile's, as a dict filled in order keeps)
        back = np.unique(self.ids[::-1], return_index=True)[1]
        last = len(self.ids) - 1 - back
        self._sorted, self._row = self.ids[last], last

    def __len__(self) -> int:
        return len(self._sorted)

    def has(self, ids: np.ndarray) -> np.ndarray:
        """``(K,)`` bool: which of ``ids`` have candidates here."""
        return np.isin(ids, self._sorted)

    def of(self, ids: np.ndarray) -> tuple[np.ndarray, ...]:
        """Candidates of ``ids`` ``(K,)`` (all present), block after block: positions
        ``(M, 2)``, costs, scores, ``(M,)`` each; hold positions ``(K, 2)``; held flags
        ``(M,)``; and ``(K,)`` candidates per target."""
        rows = self._row[self._sorted.searchsorted(ids)]
        sizes = self.sizes[rows]
        take = _block_rows(self.starts[rows], sizes, np.arange(len(rows)))
        return (self.pos[take], self.cost[take], self.score[take], self.hold[rows],
                self.held[take], sizes)


class TileMerger:
    """The global state, advanced from the tiles' answers.

    Args:
        seeds: all seeds of the stream.
        config: the tracker configuration.
        grid: the tiles.
        size: the stream's target size (:func:`stream_size`).
        conflict_distance: targets of different tiles this close (in target sizes)
            after the owners' answers are re-solved jointly (default: the proximity
            term's sigma).
    """

    def __init__(self, seeds: Seeds, config: TrackerConfig, grid: Grid, size: float,
                 conflict_distance: float | None = None) -> None:
        self.config, self.grid, self.size = config, grid, float(size)
        self.dyn = Dynamics(seeds.ids, seeds.xy, seeds.wh, config, size)
        if len(self.dyn) >= 2:
            self.dyn.rebuild_groups()
        self.conflict = (config.proximity.sigma if conflict_distance is None
                         else conflict_distance) * self.size
        problem = user_id_problem(config.detector, seeds.ids)
        if problem:
            raise ValueError(f"seeds: {problem}")
        self.ever = set(int(i) for i in self.dyn.ids)  # users' ids of the stream so far
        self.next_id = config.detector.first_id  # the next detected target's id

    def check_births(self, ids: np.ndarray, xy: np.ndarray, wh: np.ndarray
                     ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], dict[str, int]]:
        """The births that may happen: ids never used on this stream (and below the
        detector's range while it is on), inside the image, with positive finite boxes.
        Returns them and the count of each reason for refusal (``reused id``, ``id in the
        detector's range``, ``outside the image``, ``bad box``)."""
        ids = np.asarray(ids, np.int64).reshape(-1)
        xy = np.asarray(xy, float).reshape(-1, 2)
        wh = np.asarray(wh, float).reshape(-1, 2)
        g = self.grid
        det = self.config.detector
        ranged = (ids >= det.first_id) if det.enabled else np.zeros(ids.size, bool)
        reused = np.array([int(i) in self.ever for i in ids], bool) & ~ranged
        if ids.size:  # a repeat within the message: the first one counts
            _, first = np.unique(ids, return_index=True)
            rep = np.ones(ids.size, bool)
            rep[first] = False
            reused |= rep
        inside = (np.isfinite(xy).all(axis=1) & (xy[:, 0] >= 0) & (xy[:, 1] >= 0)
                  & (xy[:, 0] < g.width) & (xy[:, 1] < g.height))
        box = np.isfinite(wh).all(axis=1) & (wh > 0).all(axis=1)
        reused &= ~ranged
        bad_id = reused | ranged
        ok = ~bad_id & inside & box
        refused = {"reused id": int(reused.sum()),
                   "id in the detector's range": int(ranged.sum()),
                   "outside the image": int((~bad_id & ~inside).sum()),
                   "bad box": int((~bad_id & inside & ~box).sum())}
        return (ids[ok], xy[ok], wh[ok]), {k: v for k, v in refused.items() if v}

    @classmethod
    def restored(cls, state: Mapping[str, np.ndarray], config: TrackerConfig, grid: Grid,
                 size: float, ever: np.ndarray, next_id: int | None = None) -> TileMerger:
        """A merger resuming after the frame of ``state`` (:meth:`Dynamics.state` arrays,
        as in a State message), with ``ever`` the users' ids the stream has used and
        ``next_id`` the detector's next id (default: after every id of ``ever`` and
        ``state``, from ``first_id``)."""
        ids, xy, wh = (np.asarray(state[k]) for k in ("ids", "pos", "wh"))
        merger = cls(Seeds(ids=ids[:0], xy=xy.reshape(-1, 2)[:0], wh=wh.reshape(-1, 2)[:0]),
                     config, grid, size)
        merger.dyn.load(state)
        everyone = set(int(i) for i in ever) | set(int(i) for i in ids)
        first = config.detector.first_id
        merger.ever = {i for i in everyone if i < first} if config.detector.enabled else everyone
        merger.next_id = (int(next_id) if next_id is not None
                          else max([first, *(i + 1 for i in everyone)]))
        return merger

    def owners(self) -> np.ndarray:
        """``(N,)`` tile owning each target for the next frame."""
        return self.grid.tile_of(self.dyn.pos) if len(self.dyn) else np.zeros(0, np.int64)

    def merge(self, answers: Mapping[int, TileAnswer], frame: int | None = None,
              births: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> MergeResult:
        """Advance the global state by one frame from the tiles' answers; ``frame`` is
        its index (default: the next; live mode may skip frames). ``births`` ``(ids (K,),
        xy (K, 2), wh (K, 2))``: targets seen in this frame, tracked from the next (see
        :meth:`check_births`)."""
        d = self.dyn
        owner = self.owners()
        pos = d.predicted()  # no answer: coast on the velocity, score 0
        score = np.zeros(len(d))
        answered = np.zeros(len(d), bool)
        foreign = 0
        for tile, a in answers.items():
            at, found = index_of(d.ids, a.ids)
            mine = found & (owner[at] == tile)
            foreign += int((~mine).sum())
            pos[at[mine]], score[at[mine]] = a.pos[mine], a.score[mine]
            answered[at[mine]] = True
        cands = _BorderCandidates(answers.values(), self.config.lifecycle.min_score)
        conflicts = self._resolve(pos, score, owner, cands)
        d.advance(pos, score)
        if frame is not None:
            d.frame = int(frame)
        out = d.ending(self.grid.width, self.grid.height)
        ended = d.ids[out]
        gone = FrameTracks(frame=d.frame, ids=ended, xy=d.pos[out], wh=d.wh[out],
                           score=d.score[out], state=np.full(int(out.sum()), "ended"),
                           ended=ended)
        if out.any():
            d.keep((~out).nonzero()[0])
        learn = d.update_mask()
        if d.rebuild_due():
            d.rebuild_groups()
        if births is not None and len(births[0]):
            d.born(*births)
            learn = np.concatenate([learn, np.zeros(len(births[0]), bool)])
            self.ever.update(int(i) for i in births[0])
        detected = unconfirmed = 0
        if self.config.detector.enabled:
            drop, fresh, new, xy, wh = detect(
                d, Peaks.union([a.peaks for a in answers.values()]), self.config.detector,
                self.grid.width, self.grid.height, self.next_id)
            self.next_id += len(new)
            if drop.any():
                gone = _join(gone, FrameTracks(
                    frame=d.frame, ids=d.ids[drop], xy=d.pos[drop], wh=d.wh[drop],
                    score=d.score[drop], state=np.full(int(drop.sum()), "ended"),
                    ended=d.ids[drop]))
                ended = np.concatenate([ended, d.ids[drop]])
                unconfirmed = int(drop.sum())
                d.keep((~drop).nonzero()[0])
                learn, fresh = learn[~drop], fresh[~drop]
            if len(new):
                d.born(new, xy, wh, tentative=True)
                learn = np.concatenate([learn, np.zeros(len(new), bool)])
                fresh = np.concatenate([fresh, np.zeros(len(new), bool)])
                detected = len(new)
        else:
            fresh = np.zeros(len(d), bool)
        state = d.state()
        state["learn"] = learn
        state["fresh"] = fresh
        tracks = FrameTracks(frame=d.frame, ids=d.ids.copy(), xy=d.pos.copy(), wh=d.wh.copy(),
                             score=d.score.copy(), state=d.states(), ended=ended)
        return MergeResult(tracks=tracks, state=state, missing=int((~answered).sum()),
                           conflicts=conflicts, foreign=foreign, ended=gone,
                           detected=detected, unconfirmed=unconfirmed)

    def _resolve(self, pos, score, owner, cands) -> int:
        """Targets of different owners closer than the conflict distance: re-solve them
        jointly over their candidates (proximity between them, and to every other target
        at its answer as a linear cost). Returns how many targets were re-solved."""
        if len(pos) < 2 or not cands:
            return 0
        from scipy.spatial import cKDTree

        pairs = cKDTree(pos).query_pairs(self.conflict, output_type="ndarray")
        if not pairs.size:
            return 0
        pairs = pairs[owner[pairs[:, 0]] != owner[pairs[:, 1]]]
        ids = self.dyn.ids
        pairs = pairs[cands.has(ids[pairs[:, 0]]) & cands.has(ids[pairs[:, 1]])]
        if not pairs.size:
            return 0
        who = np.unique(pairs.ravel())
        p = self.config.proximity
        sigma = p.sigma * self.size
        points, cost, scores, hold, flags, sizes = cands.of(ids[who])
        cost = cost.astype(np.float64)
        block_of = np.arange(len(who)).repeat(sizes)
        others = np.setdiff1d(np.arange(len(pos)), who)
        if others.size:  # fixed neighbours: their proximity is linear in the choice
            near = cKDTree(pos[others]).query_ball_point(points, p.cutoff * sigma)
            for m, js in enumerate(near):
                if js:
                    d2 = np.sum((pos[others[js]] - points[m]) ** 2, axis=1)
                    cost[m] += p.weight * np.exp(-d2 / (2 * sigma**2)).sum()
        Q = pair_matrix(points.shape[0], [proximity_pairs(points, block_of, sigma, p.cutoff,
                                                          p.weight)])
        r = solve_bqp(Q, cost, sizes, check=False)
        starts = sizes.cumsum() - sizes
        pick = starts + r.choice
        pos[who] = points[pick]
        score[who] = scores[pick]
        # a choice its tile would hold the target at goes where it holds
        held = flags[pick] & np.isfinite(hold).all(axis=1)
        pos[who[held]] = hold[held]
        return int(who.size)
