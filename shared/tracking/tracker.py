"""The BQP crowd tracker (SPEC §3): every frame, every target picks one candidate.

Per frame, for all N targets at once:

1. predict each target by constant velocity; cut its filter window from the
   frame's features and evaluate its appearance model there (``(N, W, W)``);
2. add the motion and neighbourhood-motion costs to get the linear-term map and
   pick candidates (grid or the paper's speed-up);
3. build ``Q = P - G`` over all candidates (proximity between different
   targets, group formation along each group's spanning tree);
4. solve ``min c.x + x'Qx`` with one candidate per target (Frank-Wolfe with SWAP
   steps, :func:`crowdtrack.bqp.solve_bqp`) and move each target there;
5. update velocities, history, confidence and state; update the appearance
   models where the response is strong and no other target crowds them.

A frame is :meth:`Tracker.propose` (steps 1-4: the chosen positions, nothing
changed yet) then :meth:`Tracker.commit` (step 5); the tile workers of the
distributed pipeline run the two halves with the merger in between. Frames may
be crops of the full image (``origin``: where the crop's top-left pixel lies).

Targets whose centre leaves the image end, and so do targets lost (low response) for
``lifecycle.dead_after`` frames; targets whose response stays low for
``lifecycle.lost_after`` frames are marked lost (they are still tracked and are
active again once their response recovers).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from crowdtrack.bqp import solve_bqp
from crowdtrack.cores import size_opencv
from crowdtrack.io.tables import Seeds
from crowdtrack.numeric import clamp
from crowdtrack.tracking.appearance import KCF, NCC
from crowdtrack.tracking.camera import window_anchor
from crowdtrack.tracking.candidates import (
    Candidates,
    candidates,
    peak_to_sidelobe,
    subpixel_shift,
)
from crowdtrack.tracking.config import TrackerConfig
from crowdtrack.tracking.dynamics import Dynamics, index_of
from crowdtrack.tracking.entries import MotionPeaks, Peaks, detect, head_climb, user_id_problem
from crowdtrack.tracking.flow import FlowMoves, grey
from crowdtrack.tracking.occlusion import StaticAge
from crowdtrack.tracking.pairwise import candidate_pairs
from crowdtrack.tracking.patches import Cut, feature_channels, features, fft_size

__all__ = ["MOVING", "FrameTracks", "Proposal", "Search", "Tracker", "make_model"]

MOVING = 0.25
"""Target sizes a target must have moved over its history (``neighbourhood.history``
frames) for static background to be no evidence of it: someone standing still makes
their own pixels static."""

@dataclass(frozen=True)
class FrameTracks:
    """The live targets after a frame.

    Attributes:
        frame: frame index.
        ids: ``(N,)`` int64 target ids.
        xy: ``(N, 2)`` float64 positions, px.
        wh: ``(N, 2)`` float64 box sizes, px.
        score: ``(N,)`` float64 appearance response at the chosen location.
        state: ``(N,)`` str, ``"tentative"``, ``"active"`` or ``"lost"``.
        ended: ``(E,)`` int64 ids that ended in this frame (left the image, lost for too
            long, or detected and not confirmed).
        iterations: Frank-Wolfe iterations of this frame's solve.
    """

    frame: int
    ids: np.ndarray
    xy: np.ndarray
    wh: np.ndarray
    score: np.ndarray
    state: np.ndarray
    ended: np.ndarray
    iterations: int = 0


@dataclass(frozen=True)
class Proposal:
    """A frame's answer for a tracker's targets, before :meth:`Tracker.commit`.

    Attributes:
        pos: ``(N, 2)`` chosen positions, px (sub-pixel refined).
        score: ``(N,)`` appearance response at the chosen candidates.
        candidates: every target's candidates (image positions, linear costs).
        choice: ``(N,)`` index of the chosen candidate within each target's.
        iterations: Frank-Wolfe iterations of the solve.
        objective: the BQP objective at the chosen candidates.
        response: ``(N, W, W)`` appearance responses (for sub-pixel refinement).
        step: ``(N,)`` image px per window px of each target's window
            (:meth:`Tracker.steps`), or None: 1 px.
        hold: ``(N, 2)`` px where each target goes instead if its chosen candidate is
            one it is held at (``held``): its prediction, NaN where it is never held;
            None when neither ``motion.hold`` nor ``appearance.static_after`` is on.
        held: ``(M,)`` bool per candidate: a target that picks it goes to ``hold`` — a
            low-confident candidate (``motion.hold``) or static background for a moving
            target (scored 0, ``appearance.static_after``). The merger applies both after
            re-solving a border.
        searched: ``(K,)`` the rows :meth:`Tracker.search` searched, whose ``response``
            ``(K, W, W)`` this is, when not all (a tile's own targets); None: all.
    """

    pos: np.ndarray
    score: np.ndarray
    candidates: Candidates
    choice: np.ndarray
    iterations: int
    objective: float
    response: np.ndarray
    step: np.ndarray | None = None
    hold: np.ndarray | None = None
    held: np.ndarray | None = None
    searched: np.ndarray | None = None


@dataclass(frozen=True)
class Search:
    """Steps 1-3 of a frame for the targets at ``rows`` (:meth:`Tracker.search`).

    Attributes:
        rows: ``(K,)`` the targets searched (rows of the tracker's state).
        all: whether that is every target.
        cand: their candidates, block k for target ``rows[k]``.
        response: ``(K, W, W)`` their appearance responses.
        origin: ``(K, 2)`` int64 their windows' centres, px (rounded predictions).
        predicted: ``(K, 2)`` their predicted positions, px.
        step: ``(N,)`` image px per window px of every target (:meth:`Tracker.steps`),
            or None: 1 px.
        static: ``(M,)`` bool, candidates on static background (None: test off);
            ``moving`` ``(N,)`` bool, the searched targets that walked (None: test off).
    """

    rows: np.ndarray
    all: bool
    cand: Candidates
    response: np.ndarray
    origin: np.ndarray
    predicted: np.ndarray
    step: np.ndarray | None
    static: np.ndarray | None
    moving: np.ndarray | None


@dataclass(frozen=True)
class _Look:
    """A frame's pixel work done ahead of its search (:meth:`Tracker.look`): the pixels
    (``(H, W, 3)`` uint8, by identity), their top-left pixel's place ``origin`` in the
    image, their features ``(H, W, C)``, grey image ``(H, W)`` and static pixels' count
    (None: not needed)."""

    frame: np.ndarray
    origin: tuple[int, int]
    feats: np.ndarray
    grey: np.ndarray | None
    counted: tuple | None  # the static pixels' count of them (StaticAge.count)


@dataclass(frozen=True)
class _Guess:
    """The next frame's appearance responses of some targets, computed before the merged
    state came (:meth:`Tracker.respond_ahead`) on the guess that it keeps their answers:
    for the targets ``ids`` ``(K,)``, their window centres ``origin`` ``(K, 2)`` int64 px
    and boxes ``wh`` ``(K, 2)``, the models they would have then (``model``, K targets),
    the responses ``(K, W, W)`` on the looked-at ``feats`` (by identity) and the windows'
    spectra and norms kept for learning (``zf``, ``zz``). :meth:`Tracker.learn` then
    notes which of them have their guessed model (:attr:`Tracker._as_guessed`)."""

    feats: np.ndarray
    ids: np.ndarray
    origin: np.ndarray
    wh: np.ndarray
    model: KCF
    response: np.ndarray
    zf: np.ndarray
    zz: np.ndarray
    learnt: np.ndarray  # (K,) bool: whose guessed model learnt (the others are as they were)

    def rows(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index of each of ``ids`` here, and whether it was guessed."""
        return index_of(self.ids, ids)


def _joined(a: Search, b: Search) -> Search:
    """The Search of the targets of ``a`` and ``b`` (disjoint rows), in row order."""
    rows = np.concatenate([a.rows, b.rows])
    order = rows.argsort(kind="stable")  # row j of the join is target order[j] of [a, b]
    sizes = np.concatenate([a.cand.sizes, b.cand.sizes])
    starts = sizes.cumsum() - sizes
    k = sizes[order]
    # candidate q of the join is candidate cand_from[q] of [a's, b's]: each target's
    # block, in the join's order
    cand_from = (starts[order].repeat(k)
                 + np.arange(int(k.sum())) - (k.cumsum() - k).repeat(k)).astype(np.int64)

    def cat(x: np.ndarray, y: np.ndarray, src: np.ndarray) -> np.ndarray:
        return np.concatenate((x, y))[src]

    cand = Candidates(offset=cat(a.cand.offset, b.cand.offset, cand_from).reshape(-1, 2),
                      pos=cat(a.cand.pos, b.cand.pos, cand_from).reshape(-1, 2),
                      cost=cat(a.cand.cost, b.cand.cost, cand_from),
                      score=cat(a.cand.score, b.cand.score, cand_from), sizes=k)
    return Search(rows=rows[order], all=False, cand=cand,
                  response=cat(a.response, b.response, order),
                  origin=cat(a.origin, b.origin, order).reshape(-1, 2),
                  predicted=cat(a.predicted, b.predicted, order).reshape(-1, 2),
                  step=a.step,
                  # both parts hold targets: the static test gave both arrays, or neither
                  static=None if a.static is None else cat(a.static, b.static, cand_from),
                  moving=None if a.moving is None else a.moving | b.moving)


def _assemble(rows: np.ndarray, comp: np.ndarray, local: Candidates, others: Candidates
              ) -> tuple[Candidates, np.ndarray]:
    """The candidates of every target in row order: those of the targets at ``rows``
    from ``local`` (in ``rows`` order), those at ``comp`` (the other rows, ascending)
    from ``others``. Returns them and, for each of ``local``'s candidates, its index
    there."""
    n = rows.size + comp.size
    if others.sizes.size != comp.size:
        raise ValueError(f"solve: candidates of {others.sizes.size} other targets for "
                         f"{comp.size}")
    sizes = np.empty(n, np.int64)
    sizes[rows], sizes[comp] = local.sizes, others.sizes
    src = np.empty(n, np.int64)  # where each target's block starts in [local, others]
    src[rows], src[comp] = local.starts, others.starts + len(local.cost)
    starts = sizes.cumsum() - sizes
    m = int(sizes.sum())
    idx = np.arange(m) - (starts - src).repeat(sizes)
    both = Candidates(offset=np.concatenate([local.offset, others.offset]),
                      pos=np.concatenate([local.pos, others.pos]),
                      cost=np.concatenate([local.cost, others.cost]),
                      score=np.concatenate([local.score, others.score]),
                      sizes=sizes)
    full = Candidates(offset=both.offset[idx], pos=both.pos[idx], cost=both.cost[idx],
                      score=both.score[idx], sizes=sizes)
    where = np.empty(len(idx), np.int64)
    where[idx] = np.arange(len(idx))
    return full, where[:len(local.cost)]

@functools.cache
def detector_pool() -> ThreadPoolExecutor:
    """The thread the detector's pixel stage runs on beside the tracking (one for the
    process; :meth:`Tracker.step`, :meth:`~crowdtrack.tracking.tiled.TileTracker.propose`)."""
    return ThreadPoolExecutor(1, thread_name_prefix="detector")


def make_model(config: TrackerConfig, window: int, size: float) -> KCF | NCC:
    """The appearance model the configuration asks for."""
    a = config.appearance
    threads = config.compute.thread_count()
    if a.model == "kcf":
        return KCF(window, size, sigma=a.sigma, workers=threads)
    return NCC(window, size, workers=threads)


class Tracker:
    """Tracks the seeded targets through the frames given to :meth:`step`.

    Args:
        seeds: targets at the first frame.
        first_frame: ``(H, W, 3)`` uint8 BGR first frame (frame 0 of the seeds), or a
            crop of it whose top-left pixel is at ``origin``.
        config: the tracker configuration.
        on_problem: called after each solve as ``on_problem(Q, c, blocks, choice)``
            (the frame's BQP and its answer; for benchmarks that capture real instances).
        origin: ``(x, y)`` px of ``first_frame``'s top-left pixel in the full image.
        image_size: ``(width, height)`` of the full image (default: ``first_frame``'s
            plus ``origin``); targets leaving it end.
        size: target size, px, that scales the terms (default: the seeds' median; the
            tile workers pass the stream's, so every tile scales alike).
        detector: find people entering the image in :meth:`step` (default:
            ``config.detector.enabled``; the tile workers find them in their own crops).
        resumed: the seeds are targets of a stream under way (a tile taken over from
            the merged state): ids the detector gave are theirs, not a user's mistake.
        anchor: the window anchor, target sizes (default: ``appearance.anchor``, with
            ``"auto"`` decided from these seeds, :func:`~crowdtrack.tracking.camera.window_anchor`;
            the tiles pass the stream's, so every tile cuts alike).
        learn: ``(N,)`` bool, the seeds whose models are learnt from ``first_frame``
            (default all); the others get blank ones (a tile's replicas: their owners'
            tiles learn them).

    Ids: seeds and births carry their users' ids, below ``detector.first_id`` while the
    detector is on (ValueError otherwise); detected targets are numbered from
    ``first_id`` by a counter (:attr:`next_id`). :attr:`ever` holds the users' ids.
    """

    def __init__(
        self,
        seeds: Seeds,
        first_frame: np.ndarray,
        config: TrackerConfig,
        *,
        on_problem: Callable[[sp.csr_matrix, np.ndarray, np.ndarray, np.ndarray], None]
        | None = None,
        origin: tuple[int, int] = (0, 0),
        image_size: tuple[int, int] | None = None,
        size: float | None = None,
        detector: bool | None = None,
        resumed: bool = False,
        anchor: float | None = None,
        learn: np.ndarray | None = None,
    ) -> None:
        self.config = config
        self.on_problem = on_problem
        size_opencv(config.compute.thread_count())  # OpenCV's pool: the process's cores
        h, w = first_frame.shape[:2]
        self.width, self.height = image_size or (w + int(origin[0]), h + int(origin[1]))
        self.size = float(np.median(seeds.wh)) if size is None else float(size)
        self.anchor = (window_anchor(config, seeds.xy, seeds.wh, self.height) if anchor is None
                       else float(anchor))
        self.window = fft_size(self.size, config.appearance.padding)
        self.model = make_model(config, self.window, self.size)
        self.dyn = Dynamics(seeds.ids, seeds.xy, seeds.wh, config, self.size)
        self._origin = np.rint(self.dyn.pos).astype(np.int64)  # last search windows' centres
        self._ahead = None  # (ids, pixels, filters, rows) of learn_ahead, until the next learn
        self._searched = None  # (N,) bool: the targets the last search searched (None: all)
        self._moving: np.ndarray | None = None  # (N,) bool: walking targets, this search
        self._look: _Look | None = None  # the next frame's pixel work, done ahead (look)
        self._guess: _Guess | None = None  # the next frame's responses, done ahead
        self._guessing: _Guess | None = None  # the guess the search under way may take
        # ids whose model is bit for bit the guess's, as learn() left them (None: unknown)
        self._as_guessed: np.ndarray | None = None
        self.guessed = 0  # targets responded ahead (respond_ahead), in all
        self.reused = 0  # of them, responses the searches took
        feats = features(first_frame)
        self._feats = (feats, np.asarray(origin, np.int64))  # the last frame's, and origin
        m = config.motion
        self.flow = (FlowMoves(self.size, m.flow_check)
                     if m.enabled and m.flow != "off" else None)
        a = config.appearance
        self.static = StaticAge(a.static_change) if a.static_after > 0 else None
        self._keep_pixels(first_frame, origin)
        problem = None if resumed else user_id_problem(config.detector, seeds.ids)
        if problem:
            raise ValueError(f"seeds: {problem}")
        first = config.detector.first_id
        # users' ids this tracker has used (a resumed tile's detected ones are not users')
        self.ever = set(int(i) for i in self.dyn.ids if not (resumed and i >= first))
        self.next_id = config.detector.first_id  # the next detected target's id
        if len(self.dyn):
            self._learn_seeds(np.ones(len(self.dyn), bool) if learn is None
                              else np.asarray(learn, bool).reshape(-1))
        if len(self.dyn) >= 2:
            self.dyn.rebuild_groups()
        on = config.detector.enabled if detector is None else detector
        self.detector = (MotionPeaks(config.detector, self.size, (self.width, self.height),
                                     climb=head_climb(config.detector, self.anchor))
                         if on else None)
        if self.detector is not None:
            self.detector(first_frame, origin)

    # ------------------------------------------------------------------ queries

    @property
    def ids(self) -> np.ndarray:
        """``(N,)`` ids of the live targets."""
        return self.dyn.ids

    @property
    def pos(self) -> np.ndarray:
        """``(N, 2)`` positions of the live targets, px."""
        return self.dyn.pos

    @property
    def frame(self) -> int:
        """Index of the last frame tracked."""
        return self.dyn.frame

    def current(self, ended: np.ndarray | None = None, iterations: int = 0) -> FrameTracks:
        """The live targets now."""
        d = self.dyn
        return FrameTracks(
            frame=d.frame, ids=d.ids.copy(), xy=d.pos.copy(), wh=d.wh.copy(),
            score=d.score.copy(), state=d.states(),
            ended=np.zeros(0, np.int64) if ended is None else ended, iterations=iterations,
        )

    # ------------------------------------------------------------------ one frame

    def step(self, frame_bgr: np.ndarray,
             births: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None, *,
             feats: np.ndarray | None = None) -> FrameTracks:
        """Track every target into the next frame, add ``births`` ``(ids (K,), xy (K, 2),
        wh (K, 2))`` seen in it (:meth:`birth`), then the people the detector finds
        entering (:meth:`detect`); returns the live targets. ``feats``: the frame's
        :func:`~crowdtrack.tracking.patches.features`, if already computed.

        The detector's pixel stage runs on a thread beside the tracking (OpenCV releases
        the GIL); its decisions come after, as before."""
        peaks = job = None
        if self.detector is not None:
            fp = self.dyn.footprints(self.detector.config.gap)
            if self.config.compute.thread_count() == 1:  # one thread: the stages in turn
                peaks = self.detector(frame_bgr, (0, 0), *fp)
            else:
                job = detector_pool().submit(self.detector, frame_bgr, (0, 0), *fp)
        try:
            if not len(self.dyn):  # nobody to track; births may still come from this frame
                self.keep_features(frame_bgr, feats=feats)
                self.dyn.frame += 1
                out = self.current()
            else:
                p = self.propose(frame_bgr, feats=feats)
                out = self.commit(p.pos, p.score, p.iterations)
        finally:
            if job is not None:
                peaks = job.result()
        if births is not None and len(births[0]):
            self.birth(*births)
        ended = out.ended
        if peaks is not None:
            ended = np.concatenate([ended, self.detect(peaks)])
        return self.current(ended, out.iterations)

    def detect(self, peaks: Peaks) -> np.ndarray:
        """The detector's decisions on this frame's motion ``peaks``: tentative targets
        seen again count a hit, those never confirmed end, new people become tentative
        targets (:func:`crowdtrack.tracking.entries.detect`). Returns the ended ids."""
        cfg = self.config.detector
        drop, fresh, ids, xy, wh = detect(self.dyn, peaks, cfg, self.width, self.height,
                                          self.next_id)
        self.next_id += len(ids)
        self.learn_afresh(fresh)
        ended = self.dyn.ids[drop]
        if drop.any():
            self.select((~drop).nonzero()[0])
        if len(ids):
            self.birth(ids, xy, wh, tentative=True)
        return ended

    def propose(self, frame_bgr: np.ndarray, origin: tuple[int, int] = (0, 0), *,
                feats: np.ndarray | None = None) -> Proposal:
        """Steps 1-4 for every target on the next frame (or its crop at ``origin``):
        where each would go. Nothing changes but the features kept for :meth:`learn`.
        ``feats``: the frame's features, if already computed."""
        return self.solve(self.search(frame_bgr, origin, feats=feats))

    def search(self, frame_bgr: np.ndarray, origin: tuple[int, int] = (0, 0), *,
               feats: np.ndarray | None = None, rows: np.ndarray | None = None,
               early: np.ndarray | None = None,
               on_early: Callable[[Search], None] | None = None) -> Search:
        """Steps 1-3 on the next frame (or its crop at ``origin``): the appearance
        responses and the candidates, with their linear costs, of the targets at ``rows``
        ``(K,)`` (default: all). A tile searches its own targets and takes its replicas'
        candidates from their owners (:meth:`solve`'s ``others``).

        ``early`` ``(K,)`` bool over ``rows``: search those targets first and give their
        :class:`Search` to ``on_early`` before the others are searched (a tile sends its
        neighbours the candidates they wait for as soon as it has them). Each target's
        search is its own, so the Search returned is the same, bit for bit."""
        try:
            return self._search(frame_bgr, origin, feats, rows, early, on_early)
        finally:
            self._guessing = self._as_guessed = None  # a guess serves one search

    def _search(self, frame_bgr: np.ndarray, origin: tuple[int, int],
                feats: np.ndarray | None, rows: np.ndarray | None, early: np.ndarray | None,
                on_early: Callable[[Search], None] | None) -> Search:
        cfg, d = self.config, self.dyn
        off = np.asarray(origin, np.int64)
        looked = self._looked(frame_bgr, origin)
        if looked is not None:
            feats = looked.feats
        feats = features(frame_bgr) if feats is None else feats
        guess, self._guess = self._guess, None
        self._guessing = guess if guess is not None and guess.feats is feats else None
        self._feats = (feats, off)
        self._ahead = None
        self._moving = None  # which targets walk, for the static-background test
        at = np.arange(len(d)) if rows is None else np.asarray(rows, np.int64).reshape(-1)
        self._searched = None
        if rows is not None:
            self._searched = np.zeros(len(d), bool)
            self._searched[at] = True
        known = d.motion_known()[at]
        predicted = d.predicted()[at]
        if looked is not None:
            g = looked.grey
        else:
            g = self._grey(frame_bgr)
            if self.static is not None:
                self.static.update(g, origin)
        if self.flow is not None:  # the measured move, where it passes the check
            move, ok = self.flow.moves(g, d.pos[at], origin,
                                       known == 0 if cfg.motion.flow == "first" else None)
            predicted = np.where(ok[:, None], d.pos[at] + move, predicted)
            known = np.maximum(known, ok)
        step_all = self.steps(d.wh)  # image px per window px (None: 1)
        # the neighbourhood prediction of every row searched, once for both parts
        nb_pred = (d.neighbour_prediction(None if rows is None else at)
                   if cfg.neighbourhood.enabled else None)
        if early is None or rows is None:
            return self._search_rows(feats, off, at, predicted, known, nb_pred, step_all,
                                     rows is None)
        early = np.asarray(early, bool).reshape(-1)
        if not early.any() or early.all():  # one part: no split (on_early: all or none)
            out = self._search_rows(feats, off, at, predicted, known, nb_pred, step_all, False)
            if on_early is not None and early.any():
                on_early(out)
            return out

        def part(which: np.ndarray) -> np.ndarray | None:
            return None if nb_pred is None else nb_pred[which]

        first = self._search_rows(feats, off, at[early], predicted[early], known[early],
                                  part(early), step_all, False)
        if on_early is not None:
            on_early(first)
        rest = self._search_rows(feats, off, at[~early], predicted[~early], known[~early],
                                 part(~early), step_all, False, more=True)
        return _joined(first, rest)

    def _search_rows(self, feats: np.ndarray, off: np.ndarray, at: np.ndarray,
                     predicted: np.ndarray, known: np.ndarray, nb_pred: np.ndarray | None,
                     step_all: np.ndarray | None, every: bool, more: bool = False) -> Search:
        """The responses and candidates of the targets at ``at`` (``every``: all of them,
        in order), predicted at ``predicted`` with motion ``known`` and by their
        neighbours at ``nb_pred`` ``(K, 2)`` (None: neighbourhood motion off); ``more``:
        the appearance model keeps these windows beside those it kept this frame already."""
        cfg, d = self.config, self.dyn
        origin_px = np.rint(predicted).astype(np.int64)
        step = None if step_all is None else step_all[at]
        response = self._respond(feats, off, at, origin_px, every, more)
        size = d.wh[at].mean(axis=1)
        c = cfg.candidates
        cand = candidates(
            response, origin_px, predicted, nb_pred, c.radius * size,
            motion=((cfg.motion.weight * known, cfg.motion.sigma * size)
                    if cfg.motion.enabled else None),
            neighbourhood=((cfg.neighbourhood.weight * known, cfg.neighbourhood.sigma * size)
                           if cfg.neighbourhood.enabled else None),
            stride=c.stride, speedup=c.speedup, extrema=c.extrema, samples_step=c.samples_step,
            step=step)
        static, moving = self._static(cand, off, at)
        if static is not None:  # no evidence of a walking person: it scores 0
            cand = replace(cand, score=np.where(static, 0.0, cand.score))
        return Search(rows=at, all=every, cand=cand, response=response,
                      origin=origin_px, predicted=predicted, step=step_all, static=static,
                      moving=moving)

    def _respond(self, feats: np.ndarray, off: np.ndarray, at: np.ndarray,
                 origin_px: np.ndarray, every: bool, more: bool) -> np.ndarray:
        """The appearance responses ``(K, W, W)`` of the targets at ``at`` with windows
        centred at ``origin_px``, keeping their spectra for learning: taken from the guess
        made ahead (:meth:`respond_ahead`) for each target whose window centre and box are
        those it guessed and whose model :meth:`learn` left as guessed, computed for the
        others."""
        d, g = self.dyn, self._guessing
        reuse = None
        if g is not None and self._as_guessed is not None and len(at) and len(g.ids):
            j, found = g.rows(d.ids[at])
            reuse = (found & np.isin(d.ids[at], self._as_guessed)
                     & (g.origin[j] == origin_px).all(axis=1) & (g.wh[j] == d.wh[at]).all(axis=1))
        if reuse is None or not reuse.any():
            cut = self._cut(feats, origin_px, d.wh[at], off)
            return self.model.respond(cut, keep=True, rows=None if every else at, more=more)
        out = np.empty((len(at), self.window, self.window), np.float32)
        rest = ~reuse
        if rest.any():
            cut = self._cut(feats, origin_px[rest], d.wh[at][rest], off)
            out[rest] = self.model.respond(cut, keep=True, rows=at[rest], more=more)
        self.model.keep(at[reuse], g.zf[j[reuse]], g.zz[j[reuse]], more=more or rest.any())
        out[reuse] = g.response[j[reuse]]
        self.reused += int(reuse.sum())
        return out

    def respond_ahead(self, frame_bgr: np.ndarray, origin: tuple[int, int], pos: np.ndarray,
                      score: np.ndarray, rows: np.ndarray,
                      stop: Callable[[], bool] | None = None, chunk: int = 96) -> int:
        """Before the merged state of the frame just proposed comes, the appearance
        responses of the targets at ``rows`` on the next frame's pixels (the last
        :meth:`look`, ``frame_bgr`` at ``origin``), guessing that the state keeps every
        target at ``pos`` ``(N, 2)`` px with score ``score`` ``(N,)`` (what was
        proposed): their velocities and windows follow (:meth:`Dynamics.advance`), and
        those that may learn (:meth:`Dynamics.update_mask`) learn with the filters
        :meth:`learn_ahead` prepared, into copies of their models. The next
        :meth:`search` takes a response only where the window and the box turn out as
        guessed and :meth:`learn` left the model as guessed (the same filters blended into
        the same model, which it then copies; or neither learnt), so the tracks do not
        change. In chunks of ``chunk`` targets, until ``stop()`` (the state is in).
        Returns the targets responded; none (0) without a look at these pixels, a
        learning ahead to guess with, a KCF model, or with windows at their targets' own
        scale or the flow's move for every target (``appearance.scale``, ``motion.flow =
        "always"``)."""
        self._guess = self._as_guessed = None
        look, a, d = self._look, self.config.appearance, self.dyn
        rows = np.asarray(rows, np.int64).reshape(-1)
        if (look is None or look.frame is not frame_bgr
                or look.origin != (int(origin[0]), int(origin[1])) or not rows.size
                or not isinstance(self.model, KCF) or a.scale
                or self.config.motion.flow == "always"
                or (a.learning_rate > 0 and self._ahead is None)):
            return 0
        nxt = Dynamics.from_state(d.state(), self.config, d.size)
        nxt.advance(np.asarray(pos, np.float64).reshape(-1, 2), np.asarray(score, np.float64))
        model = self.model.take(rows)
        learnt = np.zeros(rows.size, bool)
        if a.learning_rate > 0:  # as learn() with the filters prepared ahead
            ids, _, filters, src = self._ahead
            prepared = np.zeros(len(d), bool)
            prepared[np.arange(len(d)) if src is None else src] = True
            learnt = (nxt.update_mask() & prepared)[rows]
            learn = learnt.nonzero()[0]
            model.update_prepared(filters, learn, rows[learn], rate=a.learning_rate)
        origin_px = np.rint(nxt.predicted()[rows]).astype(np.int64)
        wh = nxt.wh[rows]
        off = np.asarray(look.origin, np.int64)
        response = np.empty((rows.size, self.window, self.window), np.float32)
        done = 0
        while done < rows.size:
            sl = slice(done, min(done + chunk, rows.size))
            response[sl] = model.respond(self._cut(look.feats, origin_px[sl], wh[sl], off),
                                         keep=True, rows=np.arange(sl.start, sl.stop),
                                         more=done > 0)
            done = sl.stop
            if stop is not None and done < rows.size and stop():
                break
        zf, zz = model.kept()
        self._guess = _Guess(feats=look.feats, ids=d.ids[rows[:done]].copy(),
                             origin=origin_px[:done], wh=wh[:done],
                             model=model.take(np.arange(done)) if done < rows.size else model,
                             response=response[:done], zf=zf[:done], zz=zz[:done],
                             learnt=learnt[:done])
        self.guessed += done
        return done

    def solve(self, s: Search, others: Candidates | None = None,
              others_origin: np.ndarray | None = None) -> Proposal:
        """Step 4: the joint BQP over the candidates :meth:`search` found and, for the
        targets it did not search (in row order), ``others`` with their window centres
        ``others_origin`` ``(N - K, 2)``; where each target would go."""
        cfg, d = self.config, self.dyn
        n = len(d)
        if s.all:
            cand, full_of_local = s.cand, None
            self._origin = s.origin
        else:
            other = np.ones(n, bool)
            other[s.rows] = False
            comp = other.nonzero()[0]  # the rows not searched, ascending
            cand, full_of_local = _assemble(s.rows, comp, s.cand, others)
            self._origin = np.empty((n, 2), np.int64)
            self._origin[s.rows], self._origin[comp] = s.origin, others_origin
        Q = self.pair_matrix(cand, s.step)
        sv = cfg.solver
        result = solve_bqp(Q, cand.cost, cand.sizes, method=sv.method, eps=sv.eps,
                           max_iter=sv.max_iter, convexify=sv.convexify, kicks=sv.kicks,
                           check=False)
        if self.on_problem is not None:  # benchmarks capture real per-frame instances
            self.on_problem(Q, cand.cost, cand.sizes, result.choice)
        pick = cand.starts + result.choice
        new = cand.pos[pick].copy()
        rows = s.rows
        if cfg.candidates.subpixel:
            shift = subpixel_shift(s.response, s.cand.offset[s.cand.starts + result.choice[rows]])
            step = s.step
            new[rows] += shift if step is None else shift * step[rows, None]
        hold = held = None
        may = np.zeros(n, bool)
        local_held = None
        if cfg.motion.enabled and cfg.motion.hold:  # no appearance evidence: coast
            may[rows] = ((d.low[rows] >= cfg.motion.hold_after)
                         & (peak_to_sidelobe(s.response) < cfg.motion.hold_psr))
            local_held = may[rows][s.cand.block_of] & (s.cand.score < cfg.lifecycle.min_score)
        if s.static is not None:  # a moving target on static background coasts
            local_held = s.static if local_held is None else local_held | s.static
            may = may | s.moving
        if local_held is not None:
            if full_of_local is None:
                held = local_held
            else:
                held = np.zeros(len(cand.cost), bool)
                held[full_of_local] = local_held
            predicted = np.zeros((n, 2))
            predicted[rows] = s.predicted
            hold = np.where(may[:, None], predicted, np.nan)
            here = held[pick]
            new[here] = predicted[here]
        return Proposal(pos=new, score=cand.score[pick], candidates=cand,
                        choice=result.choice, iterations=result.iterations,
                        objective=result.objective, response=s.response, step=s.step,
                        hold=hold, held=held, searched=None if s.all else rows)

    def _static(self, cand: Candidates, off: np.ndarray, rows: np.ndarray
                ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Which candidates ``(M,)`` of the targets at ``rows`` (``cand``'s blocks) are
        static background for their target (``appearance.static_after``): the box of the
        target's size there (around its window's centre) is mostly unchanged for longer
        than that, and the target moved at least :data:`MOVING` sizes over its recent
        history (``history``) at less than ``appearance.static_speed`` sizes a frame. Also
        ``(N,)`` which targets are such (they coast there; only ``rows`` are set). (None,
        None) when the test is off."""
        after = self.config.appearance.static_after
        if self.static is None or not len(cand.sizes):
            return None, None
        d = self.dyn
        size = d.wh.mean(axis=1)
        if self._moving is None:  # once a frame, for the targets of both parts
            first = d.history[:, 0]
            known = np.isfinite(first).all(axis=1)
            self._moving = known & (np.linalg.norm(d.pos - np.where(known[:, None], first, 0.0),
                                                   axis=1) >= MOVING * size)
            # a fast target's prediction runs away from it: it is not coasted on
            self._moving &= (np.linalg.norm(d.vel, axis=1)
                             < self.config.appearance.static_speed * size)
        moving = np.zeros(len(d), bool)
        moving[rows] = self._moving[rows]
        block = rows[cand.block_of]
        static = np.zeros(len(block), bool)
        sel = moving[block].nonzero()[0]
        if sel.size:
            t = block[sel]
            centres = self.at(cand.pos[sel], d.wh[t]) - off
            static[sel] = self.static.share(centres, 0.5 * size[t], after) > 0.5
        return static, moving

    def look(self, frame_bgr: np.ndarray, origin: tuple[int, int] = (0, 0)) -> None:
        """The next frame's (or its crop's at ``origin``) pixel work, which needs no
        targets: its features, its grey image and the static pixels' ages counted on it
        (with their integral image), nothing of the tracker changed yet. The next
        :meth:`search` or :meth:`keep_features` of these same pixels (the same array)
        takes it instead of computing it; of other pixels, drops it. A worker looks at a
        crop while the merged state its search needs is on its way: only the order of
        the work changes, not its results."""
        off = (int(origin[0]), int(origin[1]))
        g = self._grey(frame_bgr)
        counted = (self.static.count(g, off, self.config.appearance.static_after)
                   if self.static is not None else None)
        self._look = _Look(frame_bgr, off, features(frame_bgr), g, counted)

    def _looked(self, frame_bgr: np.ndarray, origin: tuple[int, int]) -> _Look | None:
        """The :meth:`look` at these pixels, if that was the last one, with the static
        pixels' count taken (once); None for other pixels (their work is done afresh)."""
        look, self._look = self._look, None
        if look is None or look.frame is not frame_bgr or look.origin != (int(origin[0]),
                                                                          int(origin[1])):
            return None
        if look.counted is not None:
            self.static.take(look.counted)
        return look

    def keep_features(self, frame_bgr: np.ndarray, origin: tuple[int, int] = (0, 0), *,
                      feats: np.ndarray | None = None) -> None:
        """Keep the features of a frame (or its crop at ``origin``) that has no targets to
        track: targets born in it learn from them."""
        looked = self._looked(frame_bgr, origin)
        if looked is not None:
            feats = looked.feats
        self._feats = (features(frame_bgr) if feats is None else feats,
                       np.asarray(origin, np.int64))
        self._ahead = None
        if looked is None:
            self._keep_pixels(frame_bgr, origin)
        elif self.flow is not None:  # the static pixels' ages took the look's count
            self.flow.keep(looked.grey, origin)

    def _keep_pixels(self, frame_bgr: np.ndarray, origin: tuple[int, int]) -> None:
        """Give a frame without targets to track to what counts frame after frame (the
        flow's last frame, the static pixels' ages)."""
        g = self._grey(frame_bgr)
        if self.flow is not None:
            self.flow.keep(g, origin)
        if self.static is not None:
            self.static.update(g, origin)

    def _grey(self, frame_bgr: np.ndarray) -> np.ndarray | None:
        """``(H, W)`` uint8 grey image of a frame for the flow and the static pixels'
        ages; None when neither is on."""
        return (grey(frame_bgr) if self.flow is not None or self.static is not None
                else None)

    def at(self, pos: np.ndarray, wh: np.ndarray) -> np.ndarray:
        """``(N, 2)`` window centres of targets at ``pos`` ``(N, 2)`` px with boxes ``wh``:
        :attr:`anchor` sizes below them, rounded to whole pixels (so a window's pixels,
        and which targets learn from the searched window, are as at anchor 0)."""
        a = self.anchor
        pos = np.asarray(pos)
        if a == 0.0 or not len(pos):
            return pos
        down = np.rint(a * np.asarray(wh, np.float64).reshape(-1, 2).mean(axis=1))
        return pos + np.stack([np.zeros_like(down), down], axis=1)

    def _cut(self, feats: np.ndarray, pos: np.ndarray, wh: np.ndarray,
             off: np.ndarray) -> Cut:
        """The windows of targets at ``pos`` ``(N, 2)`` px with boxes ``wh`` in features
        ``feats`` whose top-left pixel is at ``off``: centred :attr:`anchor` sizes below
        them (:meth:`at`), each at its own scale (:meth:`steps`)."""
        return Cut(feats, self.at(pos, wh) - off, self.window, self.steps(wh))

    def steps(self, wh: np.ndarray) -> np.ndarray | None:
        """``(N,)`` image px per window px of the targets of box sizes ``wh`` ``(N, 2)``:
        each target's window cut at its own size (``appearance.scale``), its size over the
        tracker's in quarter octaves (1 within 9 %), clipped to 1/3..3. None when every
        window is at 1 px (scale off, or every target within 9 % of the size)."""
        if not self.config.appearance.scale or not len(wh):
            return None
        ratio = np.asarray(wh, np.float64).reshape(-1, 2).mean(axis=1) / self.size
        step = clamp(2.0 ** (np.round(4.0 * np.log2(np.maximum(ratio, 1e-3))) / 4.0),
                     1.0 / 3.0, 3.0)
        return None if np.all(step == 1.0) else step

    def pair_matrix(self, cand: Candidates, step: np.ndarray | None = None) -> sp.csr_matrix:
        """``Q = P - G`` over the candidates of this tracker's targets (one compiled pass,
        :func:`~crowdtrack.tracking.pairwise.candidate_pairs`); ``step`` as
        :meth:`steps` gave for the windows searched."""
        cfg, d = self.config, self.dyn
        p, g = cfg.proximity, cfg.group
        prox = None
        if p.enabled and len(d) > 1:
            prox = (p.sigma * self.size, p.cutoff, p.weight, d.pos, p.keep_close)
        group = None
        if g.enabled and d.edges.size:
            edges, length = d.edge_index()
            group = (edges, length, g.sigma * self.size, g.weight)
        # every candidate lies within the search radius (Chebyshev) of its window centre
        half = self.window // 2
        s = np.ones(len(d)) if step is None else step
        r = float((clamp(np.floor(cfg.candidates.radius * d.wh.mean(axis=1) / s), 1, half - 1)
                   * s).max() if len(d) else 1.0)
        reach = 2.0 * r + p.cutoff * p.sigma * self.size
        return candidate_pairs(cand.pos, cand.sizes, self._origin, reach, proximity=prox,
                               group=group)

    def commit(self, pos: np.ndarray, score: np.ndarray, iterations: int = 0) -> FrameTracks:
        """Step 5: move the targets to ``pos`` ``(N, 2)`` with responses ``score``; end
        those that left the image, let the models learn, rebuild the groups when due."""
        d = self.dyn
        d.advance(pos, score)
        out = d.ending(self.width, self.height)
        ended = d.ids[out]
        if out.any():
            self.select((~out).nonzero()[0])
        self.learn(d.update_mask())
        if d.rebuild_due():
            d.rebuild_groups()
        return self.current(ended, iterations)

    def select(self, index: np.ndarray) -> None:
        """Keep only the targets at ``index`` (in that order): state and models."""
        self.dyn.keep(index)
        self._origin = self._origin[index]
        if self._searched is not None:
            self._searched = self._searched[index]
        self.model.select(index)

    def birth(self, ids: np.ndarray, xy: np.ndarray, wh: np.ndarray,
              tentative: bool = False, learn: np.ndarray | None = None) -> None:
        """New targets seen at ``xy`` ``(K, 2)`` px (boxes ``wh``) in the last frame tracked
        (or the first frame): their models learn from that frame's pixels and they join
        the joint problem from the next frame; ``tentative`` for detected ones (ids from
        the detector's counter). ``learn`` ``(K,)`` bool: only those learn, the others get
        blank models (a tile's replicas: their owners learn them). ValueError for a
        user's id in use or used before (ids are never reused) or in the detector's
        range, or a position outside the image."""
        ids = np.asarray(ids, np.int64).reshape(-1)
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        wh = np.asarray(wh, np.float64).reshape(-1, 2)
        if not ids.size:
            return
        again = sorted(set(int(i) for i in ids) & self.ever)
        if again or len(set(ids.tolist())) != ids.size:
            raise ValueError(f"birth: ids {again[:5] or 'repeated'} are or were in use; ids "
                             "are never reused")
        problem = None if tentative else user_id_problem(self.config.detector, ids)
        if problem:
            raise ValueError(f"birth: {problem}")
        out = (xy[:, 0] < 0) | (xy[:, 1] < 0) | (xy[:, 0] >= self.width) | (xy[:, 1] >= self.height)
        if out.any() or not np.isfinite(xy).all():
            raise ValueError(f"birth: id {ids[np.flatnonzero(out)[0]] if out.any() else '?'} "
                             f"is outside the {self.width}x{self.height} image or not finite")
        if learn is None or np.all(learn):
            self._learn_new(xy, wh)
        else:
            self._learn_new_or_blank(xy, wh, np.asarray(learn, bool).reshape(-1))
        self.dyn.born(ids, xy, wh, tentative=tentative)
        self._origin = np.concatenate([self._origin, np.rint(xy).astype(np.int64)])
        self._grow_searched(len(ids))
        self._remember(ids)

    def _learn_seeds(self, learn: np.ndarray) -> None:
        """Models of the targets: learnt from the last frame's pixels where ``learn``,
        blank elsewhere (in the targets' order)."""
        feats, off = self._feats
        d = self.dyn
        if learn.all():
            self.model.init(self._cut(feats, d.pos, d.wh, off))
            return
        rows = learn.nonzero()[0]
        if rows.size:
            self.model.init(self._cut(feats, d.pos[rows], d.wh[rows], off))
        self._extend_blank(len(d) - rows.size)
        # learnt rows first, then the blank ones: put each target's back in its place
        order = np.empty(len(d), np.int64)
        order[rows] = np.arange(rows.size)
        order[(~learn).nonzero()[0]] = rows.size + np.arange(len(d) - rows.size)
        self.model.select(order)

    def _grow_searched(self, k: int) -> None:
        if self._searched is not None:  # appended targets were not searched
            self._searched = np.concatenate([self._searched, np.zeros(k, bool)])

    def _remember(self, ids) -> None:
        """Add users' ids to :attr:`ever` (detector ids come from a counter: unique
        without being remembered, which keeps a days-long stream's memory flat)."""
        first = self.config.detector.first_id if self.config.detector.enabled else None
        self.ever.update(int(i) for i in np.asarray(ids).reshape(-1)
                         if first is None or i < first)

    def learn_afresh(self, which: np.ndarray) -> None:
        """Replace the appearance models of the targets in ``which`` ``(N,)`` bool with
        models learnt from the last frame's pixels at their current positions."""
        if not which.any():
            return
        rows = which.nonzero()[0]
        self.model.assign(rows, self._learnt(self.dyn.pos[which], self.dyn.wh[which]))
        if self._as_guessed is not None:  # not the guess's any more
            self._as_guessed = np.setdiff1d(self._as_guessed, self.dyn.ids[rows])
        self._origin[rows] = np.rint(self.dyn.pos[rows]).astype(np.int64)

    def _learn_new(self, xy: np.ndarray, wh: np.ndarray) -> None:
        """Append models learnt from the last frame's pixels at ``xy`` ``(K, 2)`` px for
        targets of box sizes ``wh`` ``(K, 2)``."""
        new = self._learnt(xy, wh)
        if len(self.model):
            self.model.extend(new)
        else:
            self.model = new

    def _learn_new_or_blank(self, xy: np.ndarray, wh: np.ndarray, learn: np.ndarray) -> None:
        """Append a model for each of ``xy`` ``(K, 2)`` px: learnt from the last frame's
        pixels where ``learn`` ``(K,)``, blank elsewhere."""
        first = len(self.model)
        self._extend_blank(len(learn))
        rows = learn.nonzero()[0]
        if rows.size:
            self.model.assign(first + rows, self._learnt(xy[rows], wh[rows]))

    def _learnt(self, xy: np.ndarray, wh: np.ndarray) -> KCF | NCC:
        """A model of targets at ``xy`` ``(K, 2)`` px with boxes ``wh`` learnt from the
        last frame's pixels."""
        feats, off = self._feats
        new = make_model(self.config, self.window, self.size)
        new.init(self._cut(feats, xy, wh, off))
        return new

    def relearn(self, state) -> None:
        """Append targets (per-target arrays as in :meth:`Dynamics.state`) whose models are
        lost: learnt again from the last frame's pixels at their positions."""
        self._learn_new(np.asarray(state["pos"], np.float64).reshape(-1, 2),
                        np.asarray(state["wh"], np.float64).reshape(-1, 2))
        self.add(state)
        self._remember(state["ids"])

    def add(self, state) -> None:
        """Append targets (per-target arrays as in :meth:`Dynamics.state`) whose models
        were appended to ``self.model`` already, in the same order."""
        self.dyn.extend(state)
        self._origin = np.concatenate([self._origin,
                                       np.rint(np.asarray(state["pos"])).astype(np.int64)])
        self._grow_searched(len(np.asarray(state["ids"]).reshape(-1)))

    def add_unmodelled(self, state) -> None:
        """Append targets (per-target arrays as in :meth:`Dynamics.state`) whose models
        live elsewhere — a tile's replicas, whose owners search them — with blank
        models in their place (zero patches; never searched nor learnt here)."""
        k = len(np.asarray(state["ids"]).reshape(-1))
        if not k:
            return
        self._extend_blank(k)
        self.add(state)

    def _extend_blank(self, k: int) -> None:
        """Append ``k`` blank models (zeros shaped as the model's; with no model yet to
        take the shapes from, one trained on zero patches)."""
        if len(self.model):
            self.model.extend(self.model.blank_like(k))
        elif k:
            self.model = make_model(self.config, self.window, self.size)
            self.model.init(np.zeros((k, self.window, self.window, len(feature_channels())),
                                     np.float32))

    def learn_ahead(self, pos: np.ndarray) -> None:
        """Compute now the model updates :meth:`learn` would make if every target ended at
        ``pos`` ``(N, 2)`` px (those just proposed), before the merged state says where
        they are: :meth:`learn` then only blends for the targets whose position rounds to
        the same pixel, and computes the others as usual — the same bits either way. A
        tile worker calls it while the merger merges; it lasts until the next frame."""
        a = self.config.appearance
        pos = np.asarray(pos, float).reshape(-1, 2)
        if (a.learning_rate <= 0 or not len(self.dyn) or self._feats is None
                or not hasattr(self.model, "prepare_update") or len(pos) != len(self.dyn)):
            return
        feats, off = self._feats
        px = np.floor(pos + 0.5)
        fresh = ~np.all(px == self._origin, axis=1)
        rows = None if self._searched is None else self._searched.nonzero()[0]
        filters = self.model.prepare_update(self._cut(feats, pos, self.dyn.wh, off),
                                            fresh if rows is None else fresh & self._searched,
                                            rows=rows)
        at = slice(None) if rows is None else rows
        self._ahead = (self.dyn.ids[at].copy(), px[at], filters, rows)

    def learn(self, ok: np.ndarray) -> None:
        """Update the appearance models of the targets in ``ok`` ``(N,)`` at their current
        positions, from the last proposed frame's features (after :meth:`respond_ahead`,
        noting which models are then the guess's)."""
        g = self._guess
        written = np.zeros(len(self.dyn), bool)  # models changed here
        copied = np.zeros(len(self.dyn), bool)  # given the guess's learnt model
        try:
            self._learn(ok, g, written, copied)
        finally:
            if g is not None:  # which models are now the guess's, bit for bit
                j, found = g.rows(self.dyn.ids)
                same = found & ((~g.learnt[j] & ~written) | copied)
                self._as_guessed = np.sort(self.dyn.ids[same])

    def _learn(self, ok: np.ndarray, g: _Guess | None, written: np.ndarray,
               copied: np.ndarray) -> None:
        """:meth:`learn`, marking the rows whose models it changes in ``written`` and
        those it gave the learnt model of the guess ``g`` (the same filters blended into
        the same model: a copy, not the blend again) in ``copied``."""
        a = self.config.appearance
        ahead, self._ahead = self._ahead, None
        if a.learning_rate <= 0 or not len(self.dyn) or not ok.any() or self._feats is None:
            return
        if self._searched is not None:  # a tile learns only the targets it searched
            ok = ok & self._searched
        feats, off = self._feats
        pos = self.dyn.pos
        if ahead is not None and len(ahead[0]):  # learnt ahead where the target ended on
            ids, px, filters, src = ahead       # the pixel expected
            at, found = index_of(ids, self.dyn.ids)
            hit = ok & found & np.all(px[at] == np.floor(pos + 0.5), axis=1)
            if g is not None:  # blended with these filters by the guess already
                j, found = g.rows(self.dyn.ids)
                copied[:] = hit & found & g.learnt[j]
                rows = copied.nonzero()[0]
                self.model.assign(rows, g.model, j[rows])
                hit = hit & ~copied
            rows = hit.nonzero()[0]
            self.model.update_prepared(filters, rows, at[rows] if src is None else src[at[rows]],
                                       rate=a.learning_rate)
            written |= hit | copied
            ok = ok & ~hit & ~copied
            if not ok.any():
                return
        written |= ok
        # a target whose rounded position is its search window's centre learns from the
        # features the search already computed; the others from a new cut
        same = np.all(np.floor(pos + 0.5) == self._origin, axis=1)
        if (ok & same).any():
            self.model.update_from_last(ok & same, rate=a.learning_rate)
        fresh = ok & ~same
        if fresh.any():
            self.model.update(self._cut(feats, pos, self.dyn.wh, off), fresh,
                              rate=a.learning_rate)
