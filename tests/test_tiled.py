"""The tiled arithmetic without transport: tiles + merger = the single-process tracker;
border conflicts; the pipeline's messages."""

from __future__ import annotations

import numpy as np
import pytest
from drawn import people_frame

from crowdtrack.io.tables import Seeds
from crowdtrack.tiling import Grid
from crowdtrack.tracking.camera import window_anchor
from crowdtrack.tracking.config import TrackerConfig
from crowdtrack.tracking.tiled import (
    GhostSet,
    TileAnswer,
    TileMerger,
    TileTracker,
    _block_rows,
    crop_margin,
    halo_width,
    propose_tiles,
    stream_size,
    tile_parts,
)
from crowdtrack.tracking.tracker import Tracker
from crowdtrack.wire.codec import WireError
from crowdtrack.wire.messages import parse
from crowdtrack.wire.pipeline import (
    Ghosts,
    Handoff,
    Proposals,
    State,
    pack_model,
    unpack_model,
)

SIZE = 12.0
W, H = 360, 240


def _frame(points, seed):
    return people_frame(points, (H, W), size=SIZE, seed=seed)


def _crowd(frames=14, n=40, seed=0):
    """Targets on a jittered grid drifting right and down at 1-2 px/frame: many cross the
    borders of a 2x2 grid."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.linspace(40, W - 60, 8), np.linspace(40, H - 50, 5))
    start = np.stack([gx.ravel(), gy.ravel()], axis=1)[:n] + rng.uniform(-4, 4, (n, 2))
    vel = rng.uniform(0.8, 2.0, (n, 2))
    return start[None] + np.arange(frames)[:, None, None] * vel[None]


def _tiled_run(truth, grid, config, births=None, seeded=None, moves=None, ahead=True,
               wh=None, draw=None, parts=True, on_ghosts=None, look=False, guess=False,
               counts=None):
    """``truth`` ``(F, N, 2)``; the first ``seeded`` targets are seeds, the others are born
    at the frames ``births`` gives (target index -> frame). ``moves`` (tile -> frame F):
    that tile is handed over before frame F — rebuilt with :meth:`TileTracker.resume`
    from the merged state of F - 1 and a checkpoint of its region after F - 1, as a
    worker taking it over does. ``ahead``: every tile learns ahead at its proposals
    while the merger merges, as a worker does. ``wh``: the seeds' boxes (default SIZE).
    ``parts``: each tile gets its part of the merged state (:func:`tile_parts`), as a
    worker does; else the whole state. ``on_ghosts(tile, ghosts, searched)``: the tiles
    send their ghosts early, as a worker does (``searched``: whether the tile's search had
    ended by then). ``look``: every tile looks at its next crop before the merged state is
    applied (:meth:`TileTracker.look`), as a worker with one thread does while it waits;
    ``guess``: then also responds ahead (:meth:`TileTracker.respond_ahead`). ``counts``:
    a dict given the tiles' targets ``guessed`` and ``reused`` in all.
    ``draw(points, frame)``: the frames (default :func:`_frame`)."""
    draw = draw or _frame
    n = truth.shape[1] if seeded is None else seeded
    births = births or {}
    seeds = Seeds(ids=np.arange(n) + 100, xy=truth[0, :n].copy(),
                  wh=np.full((n, 2), SIZE) if wh is None else wh)
    size = stream_size(seeds)
    halo = halo_width(config, size)
    margin = crop_margin(config, size)

    cut = {}

    def crop(img, t):  # the same array for the same crop, as a worker's inbox holds it
        if (id(img), t) not in cut:
            x0, y0, x1, y1 = grid.crop(t, margin)
            cut[id(img), t] = img[y0:y1, x0:x1], (x0, y0)
        return cut[id(img), t]

    first = draw(truth[0], 0)
    tiles = [TileTracker(t, grid, config, seeds, *crop(first, t), size, halo)
             for t in range(grid.tiles)]
    merger = TileMerger(seeds, config, grid, size)
    out, handed = [], 0
    images = {}
    for f in range(1, truth.shape[0]):
        img = images.pop(f, None)
        img = draw(_visible(truth, f, n, births), f) if img is None else img
        cut = {k: v for k, v in cut.items() if k[0] == id(img)}
        for t in [t for t, g in (moves or {}).items() if g == f]:
            # the hand-over checkpoint, as a worker sends it: every target of the region,
            # the models of the modelled ones (the replicas' are blank)
            modelled = tiles[t].modelled()
            _, model = tiles[t].handoff(tiles[t].ids[modelled])
            ck = (tiles[t].ids.copy(), unpack_model(pack_model(model)), modelled)
            state = tile_parts(out[-1].state, grid, halo)[t] if parts else out[-1].state
            full = tiles[t].handoff(tiles[t].ids)  # every row: what builds before sent
            old = TileTracker.resume(t, grid, config, state, *crop(img, t), size, halo,
                                     (*full, modelled),
                                     anchor=window_anchor(config, seeds.xy, seeds.wh, H))
            tiles[t] = TileTracker.resume(t, grid, config, state, *crop(img, t), size, halo, ck,
                                          anchor=window_anchor(config, seeds.xy, seeds.wh, H))
            assert tiles[t].restored == old.restored == int(modelled.sum())
            np.testing.assert_array_equal(tiles[t].ids, old.ids)
            np.testing.assert_array_equal(tiles[t].tracker.model.xf, old.tracker.model.xf)
        if on_ghosts is None:
            answers = propose_tiles({tt.tile: tt for tt in tiles},
                                    {tt.tile: crop(img, tt.tile) for tt in tiles}, f)
        else:
            sets = []  # what the tiles sent: the only ghosts a worker's neighbours see

            def send(tt, g, sets=sets):
                sets.append(g)
                on_ghosts(tt.tile, g, tt._search is not None)

            for tt in tiles:
                tt.prepare(*crop(img, tt.tile), f, on_ghosts=lambda g, tt=tt: send(tt, g))
            answers = {tt.tile: tt.finish(sets) for tt in tiles}
        if ahead:
            for tt in tiles:
                tt.learn_ahead()
        new = [i for i, b in births.items() if b == f]
        born = (np.array(new, np.int64) + 100, truth[f, new], np.full((len(new), 2), SIZE))
        m = merger.merge(answers, births=born)
        states = (tile_parts(m.state, grid, halo) if parts
                  else {tt.tile: m.state for tt in tiles})
        if look and f + 1 < truth.shape[0]:
            images[f + 1] = draw(_visible(truth, f + 1, n, births), f + 1)
            for tt in tiles:
                tt.look(*crop(images[f + 1], tt.tile))
                if guess:
                    tt.respond_ahead(*crop(images[f + 1], tt.tile))
        offers = []
        for tt in tiles:
            ids, model = tt.handoff(tt.apply(states[tt.tile]))
            handed += len(ids)
            offers.append((ids, unpack_model(pack_model(model)) if model is not None else None))
        for tt in tiles:
            tt.admit(states[tt.tile], offers)
        out.append(m)
    if counts is not None:
        counts["guessed"] = sum(tt.tracker.guessed for tt in tiles)
        counts["reused"] = sum(tt.tracker.reused for tt in tiles)
    return seeds, out, handed


def _two_by_two(frames: int, n: int, seed: int):
    """A drifting crowd (:func:`_crowd`) on 2x2 tiles with the default configuration:
    ``(truth, config, grid, seeds, size, halo, margin)``."""
    truth = _crowd(frames=frames, n=n, seed=seed)
    config = TrackerConfig()
    seeds = Seeds(ids=np.arange(n) + 100, xy=truth[0].copy(), wh=np.full((n, 2), SIZE))
    size = stream_size(seeds)
    return (truth, config, Grid(W, H, 2, 2), seeds, size, halo_width(config, size),
            crop_margin(config, size))


def _visible(truth, f, seeded, births):
    """Positions drawn in frame ``f``: the seeds, and the born once their frame has come."""
    keep = [i for i in range(truth.shape[1]) if i < seeded or births.get(i, 10**9) <= f]
    return truth[f, keep]


def test_births_in_tiles_match_births_in_one_process():
    """Six people appear at frame 5 (some inside tiles, some in halos): born from a seeds
    message in the pipeline, from Tracker.birth in one process — same tracks."""
    truth = _crowd(frames=12, n=40, seed=3)
    births = {i: 5 for i in range(34, 40)}
    config = TrackerConfig()
    seeds, merged, _ = _tiled_run(truth, Grid(W, H, 2, 2), config, births=births, seeded=34)
    single = Tracker(seeds, _frame(truth[0, :34], 0), config)
    for f, m in enumerate(merged, start=1):
        r = single.step(_frame(_visible(truth, f, 34, births), f))
        new = [i for i, b in births.items() if b == f]
        if new:
            single.birth(np.array(new) + 100, truth[f, new], np.full((len(new), 2), SIZE))
            r = single.current()
        np.testing.assert_array_equal(np.sort(m.tracks.ids), np.sort(r.ids))
        order_m, order_r = np.argsort(m.tracks.ids), np.argsort(r.ids)
        np.testing.assert_allclose(m.tracks.xy[order_m], r.xy[order_r], atol=1e-6)
    assert set(range(134, 140)) <= set(merged[-1].tracks.ids.tolist())
    with pytest.raises(ValueError, match="never reused"):
        single.birth(np.array([134]), np.array([[50.0, 50.0]]), np.full((1, 2), SIZE))


def test_a_target_born_in_a_neighbour_s_tile_is_a_replica_with_a_blank_model():
    """Born at frame 1, one person inside tile 0 and one in tile 1 within tile 0's halo:
    tile 0 learns the first's model and gives the second, a replica whose owner (tile 1)
    learns it, a blank one."""
    truth, config, grid, seeds, size, halo, margin = _two_by_two(frames=2, n=34, seed=3)
    x1 = grid.rect(0)[2]
    born_xy = np.array([[x1 - 40.0, 30.0], [x1 + 0.5 * halo, 30.0]])
    assert grid.tile_of(born_xy).tolist() == [0, 1]

    def crop(img, t):
        x0, y0, xe, ye = grid.crop(t, margin)
        return img[y0:ye, x0:xe], (x0, y0)

    first, img = _frame(truth[0], 0), _frame(np.concatenate([truth[1], born_xy]), 1)
    tiles = [TileTracker(t, grid, config, seeds, *crop(first, t), size, halo)
             for t in range(grid.tiles)]
    answers = propose_tiles({tt.tile: tt for tt in tiles},
                            {tt.tile: crop(img, tt.tile) for tt in tiles}, 1)
    m = TileMerger(seeds, config, grid, size).merge(
        answers, births=(np.array([200, 201]), born_xy, np.full((2, 2), SIZE)))
    states = tile_parts(m.state, grid, halo)
    offers = [tt.handoff(tt.apply(states[tt.tile])) for tt in tiles]
    for tt in tiles:
        tt.admit(states[tt.tile], offers)
    xf = {t: (tiles[t].tracker.model.xf, tiles[t].ids.tolist()) for t in (0, 1)}
    assert np.abs(xf[0][0][xf[0][1].index(200)]).max() > 0  # tile 0 owns 200: learnt
    assert np.abs(xf[0][0][xf[0][1].index(201)]).max() == 0  # a replica in tile 0: blank
    assert np.abs(xf[1][0][xf[1][1].index(201)]).max() > 0  # its owner learnt it
    assert tiles[0].modelled()[xf[0][1].index(201)] == False  # noqa: E712


@pytest.mark.parametrize("changes", [
    {}, {"appearance": {"anchor": 0.3}}, {"appearance": {"scale": True, "anchor": 0.0}},
    {"motion": {"hold": True, "hold_psr": 1000.0}}, {"appearance": {"static_after": 2}},
    {"appearance": {"model": "ncc"}}])
def test_tiles_and_merger_reproduce_the_single_process_tracker(changes):
    """Also with the windows moved down from the tracked point, with windows cut at
    each target's size (boxes of 1x and 1.5x the size; the crops reach as far as those
    windows do, border candidates are refined in image px), with low-confident
    targets held at their predictions, and with candidates on static background (the
    floor between people, static after 2 frames) scored 0 and held at."""
    truth = _crowd()
    config = TrackerConfig.model_validate(changes)
    n = truth.shape[1]
    wh = np.repeat(np.where(np.arange(n) % 2, 1.5 * SIZE, SIZE)[:, None], 2, axis=1)
    seeds, merged, handed = _tiled_run(truth, Grid(W, H, 2, 2), config,
                                       wh=wh if config.appearance.scale else None)
    single = Tracker(seeds, _frame(truth[0], 0), config)
    for f, m in enumerate(merged, start=1):
        r = single.step(_frame(truth[f], f))
        np.testing.assert_array_equal(m.tracks.ids, r.ids)
        np.testing.assert_allclose(m.tracks.xy, r.xy, atol=1e-6)
        assert m.missing == 0 and m.foreign == 0
    assert handed > 0  # targets did move between regions, with their models


def test_tiles_coast_behind_a_pillar_on_their_border_as_one_process():
    """A pillar stands on the border of 1x2 tiles and people walk behind it, across the
    border: the spots on it are static background, and the targets that pick them coast
    (the merger re-solving border conflicts holds them as their tiles would). Tiles and
    merger give the single process's tracks, and targets were held."""
    import cv2

    def draw(points, f):
        img = _frame(points, f)
        cv2.rectangle(img, (170, 0), (192, H - 1), (90, 110, 100), -1)
        return img

    rng = np.random.default_rng(5)
    f, n = 40, 16
    t = np.arange(f)[:, None, None]
    start = np.stack([rng.uniform(120, 150, n), np.linspace(30, H - 30, n)], axis=1)
    truth = start[None] + t * np.stack([rng.uniform(1.0, 1.6, n), rng.uniform(-0.2, 0.2, n)],
                                       axis=1)[None]
    config = TrackerConfig.model_validate({"appearance": {"static_after": 10},
                                           "detector": {"enabled": False}})
    seeds, merged, _ = _tiled_run(truth, Grid(W, H, 1, 2), config, draw=draw)
    single = Tracker(seeds, draw(truth[0], 0), config)
    held = 0
    for k, m in enumerate(merged, start=1):
        p = single.propose(draw(truth[k], k))
        held += int(p.held[p.candidates.starts + p.choice].sum())
        r = single.commit(p.pos, p.score)
        np.testing.assert_array_equal(m.tracks.ids, r.ids)
        np.testing.assert_allclose(m.tracks.xy, r.xy, atol=1e-6)
    assert held >= n  # each of them coasted behind the pillar for a while


def test_learning_ahead_of_the_merged_state_changes_no_bit():
    """A worker learns at its proposals while the merger merges, and blends where the
    merged position is on the same pixel: the models and tracks are those of learning
    after the merge, bit for bit (targets crossing tiles included)."""
    truth = _crowd(frames=12, n=40, seed=7)
    config = TrackerConfig()
    _, after, _ = _tiled_run(truth, Grid(W, H, 2, 2), config, ahead=False)
    _, ahead, _ = _tiled_run(truth, Grid(W, H, 2, 2), config, ahead=True)
    for a, b in zip(after, ahead, strict=True):
        np.testing.assert_array_equal(a.tracks.ids, b.tracks.ids)
        np.testing.assert_array_equal(a.tracks.xy, b.tracks.xy)
        np.testing.assert_array_equal(a.tracks.score, b.tracks.score)


def test_learn_ahead_blends_the_same_filters_as_learn():
    """Tracker.learn_ahead then learn = learn alone, model arrays bit for bit, also when
    some targets end on another pixel than proposed, some do not learn, and one is
    dropped in between."""
    truth = _crowd(frames=3, n=30, seed=2)
    config = TrackerConfig()
    seeds = Seeds(ids=np.arange(30) + 100, xy=truth[0].copy(), wh=np.full((30, 2), SIZE))
    models = []
    for ahead in (False, True):
        t = Tracker(seeds, _frame(truth[0], 0), config, detector=False)
        p = t.propose(_frame(truth[1], 1))
        if ahead:
            t.learn_ahead(p.pos)
        t.select(np.arange(1, 30))  # target 100 ends
        t.dyn.pos[:] = p.pos[1:]
        t.dyn.pos[:5] += 3.0  # five land elsewhere than proposed
        ok = np.ones(29, bool)
        ok[10:13] = False  # three occluded: no learning
        t.learn(ok)
        models.append(t.model.state())
    for k in models[0]:
        np.testing.assert_array_equal(models[0][k], models[1][k], err_msg=k)


def test_a_tile_handed_over_from_state_and_a_fresh_checkpoint_changes_nothing():
    """Rebalancing: tiles rebuilt mid-run from the merged state and a checkpoint taken at
    the hand-over frame give bit for bit the tracks of the uninterrupted tiles."""
    truth = _crowd(frames=12, n=40, seed=5)
    config = TrackerConfig()
    _, plain, _ = _tiled_run(truth, Grid(W, H, 2, 2), config)
    _, moved, _ = _tiled_run(truth, Grid(W, H, 2, 2), config, moves={1: 4, 2: 7, 3: 7})
    for a, b in zip(plain, moved, strict=True):
        np.testing.assert_array_equal(a.tracks.ids, b.tracks.ids)
        np.testing.assert_array_equal(a.tracks.xy, b.tracks.xy)
        np.testing.assert_array_equal(a.state["vel"], b.state["vel"])


def test_ghosts_sent_before_the_rest_of_the_search_change_no_bit():
    """A tile searches the targets its neighbours need first and sends their ghosts
    before searching the others: what it sends is what it returns, and the tracks are
    those of tiles that search everything first, bit for bit (also with NCC models, with
    windows cut at each target's size, and with the static-background test)."""
    truth = _crowd(frames=10, n=40, seed=4)
    n = truth.shape[1]
    sizes = np.repeat(np.where(np.arange(n) % 2, 1.5 * SIZE, SIZE)[:, None], 2, axis=1)
    for changes in ({}, {"appearance": {"model": "ncc"}},
                    {"appearance": {"scale": True, "anchor": 0.0, "static_after": 2}}):
        config = TrackerConfig.model_validate(changes)
        wh = sizes if config.appearance.scale else None
        sent = []
        _, plain, _ = _tiled_run(truth, Grid(W, H, 2, 2), config, wh=wh)
        _, early, _ = _tiled_run(truth, Grid(W, H, 2, 2), config, wh=wh,
                                 on_ghosts=lambda t, g, done, sent=sent: sent.append((t, g, done)))
        for a, b in zip(plain, early, strict=True):
            np.testing.assert_array_equal(a.tracks.ids, b.tracks.ids)
            np.testing.assert_array_equal(a.tracks.xy, b.tracks.xy)
            np.testing.assert_array_equal(a.tracks.score, b.tracks.score)
        assert len(sent) == 4 * 9  # once per tile and frame
        assert any(len(g.ids) for _, g, _ in sent)
        assert not any(done for *_, done in sent)  # each before its tile's search returned


def test_looking_at_the_next_crop_before_the_state_changes_no_bit(monkeypatch):
    """A worker with one thread computes its next crop's pixel work (features, grey, the
    static pixels' ages) while the merged state is on its way (TileTracker.look): the
    tracks are those of tiles that do it in their search, bit for bit — with the
    static-background test, windows at each target's size, births and hand-overs from a
    checkpoint."""
    taken = []
    looked = Tracker._looked
    monkeypatch.setattr(Tracker, "_looked",
                        lambda self, *a: taken.append(looked(self, *a)) or taken[-1])
    truth = _crowd(frames=10, n=40, seed=6)
    n = truth.shape[1]
    sizes = np.repeat(np.where(np.arange(n) % 2, 1.5 * SIZE, SIZE)[:, None], 2, axis=1)
    births = {i: 5 for i in range(34, 40)}
    for changes in ({}, {"appearance": {"scale": True, "anchor": 0.0, "static_after": 2}}):
        config = TrackerConfig.model_validate(changes)
        wh = sizes[:34] if config.appearance.scale else None
        runs = [_tiled_run(truth, Grid(W, H, 2, 2), config, wh=wh, births=births, seeded=34,
                           moves={1: 4}, look=look)[1] for look in (False, True)]
        # every tile's search but the first's and the one taken over takes its look
        assert sum(t is not None for t in taken) == 4 * 8 - 1, len(taken)
        taken.clear()
        for a, b in zip(*runs, strict=True):
            np.testing.assert_array_equal(a.tracks.ids, b.tracks.ids)
            np.testing.assert_array_equal(a.tracks.xy, b.tracks.xy)
            np.testing.assert_array_equal(a.tracks.score, b.tracks.score)


@pytest.mark.parametrize("changes", [
    {}, {"appearance": {"static_after": 2}}, {"appearance": {"anchor": 0.3}},
    {"motion": {"hold": True, "hold_psr": 1000.0}}, {"appearance": {"learning_rate": 0.0}}])
def test_responses_guessed_ahead_of_the_state_change_no_bit(changes):
    """Each tile responds on its next crop before the merged state is applied, guessing
    the state keeps its answers; with births and hand-overs the merged tracks are those
    without the guess, bit for bit, and most guesses are taken."""
    truth = _crowd(frames=14, n=40, seed=1)
    births = {i: 6 for i in range(36, 40)}
    config = TrackerConfig(**changes)
    grid = Grid(W, H, 2, 2)
    _, plain, _ = _tiled_run(truth, grid, config, births=births, seeded=36, moves={1: 9})
    counts = {}
    _, guessed, _ = _tiled_run(truth, grid, config, births=births, seeded=36, moves={1: 9},
                               look=True, guess=True, counts=counts)
    for a, b in zip(plain, guessed, strict=True):
        np.testing.assert_array_equal(a.tracks.ids, b.tracks.ids)
        np.testing.assert_array_equal(a.tracks.xy, b.tracks.xy)
        for k in a.state:
            np.testing.assert_array_equal(a.state[k], b.state[k])
    assert counts["guessed"] > 0.8 * 36 * 12, counts
    assert counts["reused"] > 0.7 * counts["guessed"], counts


def test_a_frame_without_targets_takes_its_look_too():
    """keep_features (a tile that owns nobody) takes the look at its pixels: the same
    features, static ages and flow frame as computing them there."""
    truth = _crowd(frames=4, n=10, seed=8)
    config = TrackerConfig.model_validate({"appearance": {"static_after": 2}})
    seeds = Seeds(ids=np.arange(10), xy=truth[0].copy(), wh=np.full((10, 2), SIZE))
    frames = [_frame(truth[f], f) for f in range(4)]
    plain, looked = (Tracker(seeds, frames[0], config) for _ in range(2))
    for img in frames[1:]:
        plain.keep_features(img)
        looked.look(img)
        looked.keep_features(img)
        np.testing.assert_array_equal(plain._feats[0], looked._feats[0])
        np.testing.assert_array_equal(plain.static.age, looked.static.age)
    a, b = (tr.search(frames[3]) for tr in (plain, looked))
    np.testing.assert_array_equal(a.cand.pos, b.cand.pos)


def test_a_look_at_other_pixels_is_not_taken():
    """A search of pixels other than those looked at computes its own pixel work: the
    look is dropped, not used for the wrong frame."""
    truth = _crowd(frames=3, n=10, seed=7)
    config = TrackerConfig.model_validate({"appearance": {"static_after": 2}})
    seeds = Seeds(ids=np.arange(10), xy=truth[0].copy(), wh=np.full((10, 2), SIZE))
    frames = [_frame(truth[f], f) for f in range(3)]
    plain, looked = (Tracker(seeds, frames[0], config) for _ in range(2))
    looked.look(frames[2].copy())  # another array than the one searched next
    a, b = (tr.search(frames[1]) for tr in (plain, looked))
    np.testing.assert_array_equal(a.cand.pos, b.cand.pos)
    np.testing.assert_array_equal(a.cand.cost, b.cand.cost)
    assert looked._look is None


def test_a_tile_s_part_keeps_the_group_edges_with_both_ends_in_its_region():
    grid = Grid(100, 100, 1, 2)  # cut at x = 50; regions grown by 10 (+1) px
    state = {"ids": np.array([1, 2, 3]), "pos": np.array([[10.0, 10], [45, 10], [90, 10]]),
             "score": np.ones(3), "edges": np.array([[1, 2], [2, 3], [1, 3], [2, 99]]),
             "edge_len": np.array([1.0, 2, 3, 4]), "frame": np.asarray(7)}
    parts = tile_parts(state, grid, 10.0)
    assert parts[0]["ids"].tolist() == [1, 2] and parts[1]["ids"].tolist() == [2, 3]
    assert parts[0]["edges"].tolist() == [[1, 2]] and parts[0]["edge_len"].tolist() == [1.0]
    assert parts[1]["edges"].tolist() == [[2, 3]] and parts[1]["edge_len"].tolist() == [2.0]
    assert int(parts[1]["frame"]) == 7
    # every target ended, the groups not rebuilt yet: edges of ids no longer there
    empty = {**state, "ids": np.zeros(0, np.int64), "pos": np.zeros((0, 2)),
             "score": np.zeros(0)}
    assert all(len(p["edges"]) == 0 and len(p["ids"]) == 0
               for p in tile_parts(empty, grid, 10.0).values())


def test_each_tile_on_its_part_of_the_state_tracks_as_on_the_whole_state():
    """Workers get only their tiles' parts of the merged state (tile_parts: the region's
    targets and the group edges between them): the tracks, velocities and every tile's
    targets are those of tiles given the whole state, bit for bit — hand-overs from a
    checkpoint (and the stream's anchor) and births included."""
    truth = _crowd(frames=12, n=40, seed=5)
    births = {i: 6 for i in range(34, 40)}
    config = TrackerConfig.model_validate({"appearance": {"anchor": "auto"}})
    runs = [_tiled_run(truth, Grid(W, H, 2, 2), config, births=births, seeded=34,
                       moves={1: 4, 2: 7}, parts=parts)[1] for parts in (False, True)]
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a.tracks.ids, b.tracks.ids)
        np.testing.assert_array_equal(a.tracks.xy, b.tracks.xy)
        np.testing.assert_array_equal(a.state["vel"], b.state["vel"])
    last = runs[1][-1].state
    parts = tile_parts(last, Grid(W, H, 2, 2), halo_width(config, SIZE))
    for t, part in parts.items():  # each part: its region's targets, in the state's order
        inside = np.flatnonzero(_region(Grid(W, H, 2, 2), t, halo_width(config, SIZE) + 1,
                                        last["pos"]))
        np.testing.assert_array_equal(part["ids"], last["ids"][inside])
        both = np.isin(last["edges"], part["ids"]).all(axis=1)
        np.testing.assert_array_equal(part["edges"], last["edges"][both])


def _region(grid, t, halo, xy):
    x0, y0, x1, y1 = grid.rect(t)
    return (xy[:, 0] >= x0 - halo) & (xy[:, 0] < x1 + halo) & (xy[:, 1] >= y0 - halo) & (
        xy[:, 1] < y1 + halo)


def _two_tiles_one_spot():
    """A merger of 1x2 tiles whose targets 1 and 2, one each side of the border, are
    both proposed at (180, 100); ``answer(tile, id, own_side, score, hold)`` gives a
    tile's answer with the candidates (180, 100) and (own_side, 100)."""
    config = TrackerConfig()
    seeds = Seeds(ids=np.array([1, 2]), xy=np.array([[176.0, 100.0], [184.0, 100.0]]),
                  wh=np.full((2, 2), SIZE))
    merger = TileMerger(seeds, config, Grid(W, H, 1, 2), SIZE)

    def answer(tile, tid, own_side, score=1.0, hold=(np.nan, np.nan), held=()):
        cand = np.array([[180.0, 100.0], [own_side, 100.0]])
        return TileAnswer(tile=tile, frame=1, ids=np.array([tid]), pos=cand[:1],
                          score=np.full(1, score), border=np.array([tid]), sizes=np.array([2]),
                          cand_pos=cand, cand_cost=np.array([-1.0, -0.9]),
                          cand_score=np.array([score, 0.9 * score]),
                          cand_hold=np.array([hold], np.float64),
                          cand_held=np.asarray(held, bool))

    return config, merger, answer


def test_merger_resolves_two_targets_of_two_tiles_driven_onto_one_spot():
    """Tiles 0 and 1 each propose their own target at the same point; the candidates
    they sent let the merger put the two apart."""
    _, merger, answer = _two_tiles_one_spot()
    m = merger.merge({0: answer(0, 1, 172.0), 1: answer(1, 2, 188.0)})
    assert m.conflicts == 2
    xy = dict(zip(m.tracks.ids.tolist(), m.tracks.xy, strict=True))
    assert np.linalg.norm(xy[1] - xy[2]) >= 8.0  # apart: one kept the spot or both moved
    assert m.tracks.ids.tolist() == [1, 2]


def test_merger_holds_a_re_solved_target_where_its_tile_would():
    """With ``motion.hold``, a tile sends where each border target goes if its chosen
    candidate is low-confident (its prediction; NaN: not held). The merger's re-solve of
    a border conflict applies it as the single process would: the target whose
    candidates all respond weakly goes to its hold position, the other to a candidate."""
    config, merger, answer = _two_tiles_one_spot()
    weak = 0.5 * config.lifecycle.min_score
    m = merger.merge({0: answer(0, 1, 172.0, weak, (170.0, 101.0)), 1: answer(1, 2, 188.0)})
    assert m.conflicts == 2
    xy = dict(zip(m.tracks.ids.tolist(), m.tracks.xy, strict=True))
    np.testing.assert_array_equal(xy[1], [170.0, 101.0])
    assert any(np.array_equal(xy[2], c) for c in ([180.0, 100.0], [188.0, 100.0]))


def test_merger_holds_where_its_tile_flags_the_candidates_held():
    """A tile that flags candidates as held (static background for a moving target)
    decides for the merger: the re-solved target goes to its hold position whatever the
    score of the candidate picked; without flags the low-confident ones are held."""
    config, merger, answer = _two_tiles_one_spot()
    m = merger.merge({0: answer(0, 1, 172.0, 1.0, (170.0, 101.0), held=(True, True)),
                      1: answer(1, 2, 188.0, 1.0, (190.0, 99.0), held=(False, False))})
    assert m.conflicts == 2
    xy = dict(zip(m.tracks.ids.tolist(), m.tracks.xy, strict=True))
    np.testing.assert_array_equal(xy[1], [170.0, 101.0])
    assert any(np.array_equal(xy[2], c) for c in ([180.0, 100.0], [188.0, 100.0]))


def test_proposals_carry_hold_positions_with_nan_for_not_held():
    base = dict(stream="s", frame=3, tile=1, ts=0.12, frame_published=1.0, width=W,
                height=H, grid=(1, 2), worker="w", ids=np.array([5, 6]),
                pos=np.array([[1.0, 2.0], [3.0, 4.0]]), score=np.array([0.5, 0.6]),
                border=np.array([5, 6]), sizes=np.array([1, 1]), cand_pos=np.zeros((2, 2)),
                cand_cost=np.zeros(2), cand_score=np.zeros(2))
    hold = np.array([[7.0, 8.0], [np.nan, np.nan]])
    q = parse(Proposals(**base, cand_hold=hold).encode())
    np.testing.assert_array_equal(q.cand_hold, hold)
    old = parse(Proposals(**base).encode())  # a sender that does not hold: all NaN
    assert old.cand_hold.shape == (2, 2) and np.isnan(old.cand_hold).all()
    from crowdtrack.wire.codec import encode

    wire = Proposals(**base).to_wire()
    del wire["cand_hold"]  # a build from before hold
    assert np.isnan(parse(encode(wire)).cand_hold).all()
    wire["cand_hold"] = np.array([[np.inf, 0.0], [0.0, 0.0]])
    with pytest.raises(WireError, match="'cand_hold'.*infinite"):
        parse(encode(wire))
    # the candidates held at: optional (absent: empty, the merger decides by the score)
    flags = np.array([True, False])
    np.testing.assert_array_equal(parse(Proposals(**base, cand_held=flags).encode()).cand_held,
                                  flags)
    assert parse(Proposals(**base).encode()).cand_held.shape == (0,)
    wire = Proposals(**base, cand_held=flags).to_wire()
    wire["cand_held"] = np.array([True])  # one flag for two candidates
    with pytest.raises(WireError, match="cand_held"):
        parse(encode(wire))
    wire["cand_hold"] = np.zeros((1, 2))
    with pytest.raises(WireError, match="cand_hold"):
        parse(encode(wire))


def test_pipeline_messages_round_trip_and_reject_bad_ones():
    p = Proposals(stream="s", frame=3, tile=1, ts=0.12, frame_published=1.0, width=W,
                  height=H, grid=(1, 2), worker="w", ids=np.array([5, 6]),
                  pos=np.array([[1.0, 2.0], [3.0, 4.0]]), score=np.array([0.5, 0.6]),
                  border=np.array([6]), sizes=np.array([2]), cand_pos=np.zeros((2, 2)),
                  cand_cost=np.zeros(2), cand_score=np.zeros(2))
    q = parse(p.encode())
    assert isinstance(q, Proposals) and q.tile == 1 and q.grid == (1, 2)
    np.testing.assert_array_equal(q.pos, p.pos)
    wire = p.to_wire()
    wire["sizes"] = np.array([3])
    from crowdtrack.wire.codec import encode

    with pytest.raises(WireError, match="candidate sizes"):
        parse(encode(wire))
    hist = np.full((2, 10, 2), np.nan)
    hist[:, -1] = [[1, 2], [3, 4]]
    st = State(stream="s", frame=3, ts=0.1, arrays={
        "ids": np.array([5, 6]), "pos": np.zeros((2, 2)), "wh": np.ones((2, 2)),
        "vel": np.zeros((2, 2)), "low": np.zeros(2, np.int64), "score": np.ones(2),
        "age": np.ones(2, np.int64), "history": hist, "learn": np.array([True, False]),
        "edges": np.array([[5, 6]]), "edge_len": np.array([3.0]), "ended": np.zeros(0)})
    back = parse(st.encode())
    assert isinstance(back, State)
    np.testing.assert_array_equal(back.arrays["history"], hist)  # NaN allowed there
    np.testing.assert_array_equal(back.arrays["learn"], [True, False])
    wire = st.to_wire()
    wire["pos"] = np.full((2, 2), np.nan)
    with pytest.raises(WireError, match="pos"):
        parse(encode(wire))
    from crowdtrack.tracking.appearance import KCF

    model = KCF(30, SIZE)
    model.init(np.random.default_rng(0).random((3, 30, 30, 4), dtype=np.float32))
    h = Handoff(stream="s", frame=3, tile=0, ids=np.array([7, 8, 9]),
                model=pack_model(model.state()))
    got = parse(h.encode())
    again = KCF.from_state(unpack_model(got.model))
    np.testing.assert_array_equal(again.xf, model.xf)
    np.testing.assert_array_equal(again.alphaf, model.alphaf)
    wire = h.to_wire()
    wire["model"] = None
    with pytest.raises(WireError, match="model"):
        parse(encode(wire))
    assert got.modelled is None  # absent: every row modelled
    ck = parse(Handoff(stream="s", frame=3, tile=0, ids=np.array([7, 8, 9]),
                       model=pack_model(model.state()),
                       modelled=np.array([True, False, True])).encode())
    np.testing.assert_array_equal(ck.modelled, [True, False, True])
    np.testing.assert_array_equal(ck.model_ids(), [7, 8, 9])
    wire = ck.to_wire()
    wire["modelled"] = np.array([True])
    with pytest.raises(WireError, match="modelled"):
        parse(encode(wire))
    # a checkpoint since session 17: the model holds the modelled rows only
    two = model.take(np.array([0, 2]))
    slim = parse(Handoff(stream="s", frame=3, tile=0, ids=np.array([7, 8, 9]),
                         model=pack_model(two.state()),
                         modelled=np.array([True, False, True])).encode())
    np.testing.assert_array_equal(slim.model_ids(), [7, 9])
    np.testing.assert_array_equal(KCF.from_state(unpack_model(slim.model)).xf, two.xf)
    for modelled in ([True, True, True], [True, False, False]):  # 2 rows fit neither
        wire = slim.to_wire()
        wire["modelled"] = np.array(modelled)
        with pytest.raises(WireError, match="rows"):
            parse(encode(wire))
    none = parse(Handoff(stream="s", frame=3, tile=0, ids=np.array([7, 8]),
                         modelled=np.array([False, False])).encode())
    assert none.model is None and none.model_ids().size == 0  # only replicas: no model


def test_ghosts_round_trip_and_reject_bad_ones():
    g = GhostSet(tile=2, frame=7, ids=np.array([4, 9]), origin=np.array([[10, 20], [30, 40]]),
                 sizes=np.array([2, 1]), pos=np.array([[10.0, 20.0], [11.0, 20.0], [30.0, 41.5]]),
                 cost=np.array([0.1, 0.2, 0.3]))
    back = parse(Ghosts.of("s", g).encode(), expect=Ghosts)
    assert (back.tile, back.frame) == (2, 7)
    for name in ("ids", "origin", "sizes", "pos", "cost"):
        np.testing.assert_array_equal(getattr(back, name), getattr(g, name))
    empty = parse(Ghosts.of("s", GhostSet.empty(1, 7)).encode(), expect=Ghosts)
    assert empty.ids.size == 0 and empty.pos.shape == (0, 2)
    from crowdtrack.wire.codec import encode

    for field_, value, needle in (("sizes", np.array([2, 2]), "candidate sizes"),
                                  ("sizes", np.array([3, 0]), "no candidates"),
                                  ("ids", np.array([4, 4]), "ids"),
                                  ("cost", np.array([0.1, np.inf, 0.3]), "cost"),
                                  ("origin", np.array([[1, 2]]), "origin")):
        wire = Ghosts.of("s", g).to_wire()
        wire[field_] = value
        with pytest.raises(WireError, match=needle):
            parse(encode(wire))


def test_a_replica_is_held_at_its_owner_s_best_candidate():
    """Each ghost is its target's least-cost candidate, and a tile holds its replicas
    there (one candidate each): ghosts with every candidate (a build before session 18
    sent them) give the tile the same answer, bit for bit."""
    truth, config, grid, seeds, size, halo, margin = _two_by_two(frames=3, n=40, seed=5)
    img, nxt = _frame(truth[0], 0), _frame(truth[1], 1)
    tiles = {}
    for t in range(grid.tiles):
        x0, y0, x1, y1 = grid.crop(t, margin)
        tiles[t] = TileTracker(t, grid, config, seeds, img[y0:y1, x0:x1], (x0, y0), size, halo)
    ghosts, full = [], []
    for t, tt in tiles.items():
        x0, y0, x1, y1 = grid.crop(t, margin)
        ghosts.append(tt.prepare(nxt[y0:y1, x0:x1], (x0, y0), 1))
        s = tt._search  # every candidate of the same targets, as an older build sent them
        k = np.flatnonzero(np.isin(tt.ids[s.rows], ghosts[-1].ids))
        rows = _block_rows(s.cand.starts, s.cand.sizes, k)
        full.append(GhostSet(tile=t, frame=1, ids=tt.ids[s.rows[k]], origin=s.origin[k],
                             sizes=s.cand.sizes[k], pos=s.cand.pos[rows], cost=s.cand.cost[rows]))
        g = ghosts[-1]
        np.testing.assert_array_equal(g.sizes, np.ones(len(g.ids)))
        for i, block in enumerate(np.split(np.arange(len(full[-1].cost)),
                                           np.cumsum(full[-1].sizes)[:-1])):
            best = block[np.argmin(full[-1].cost[block])]
            np.testing.assert_array_equal(g.pos[i], full[-1].pos[best])
            assert g.cost[i] == full[-1].cost[best]
    assert sum(len(g.ids) for g in ghosts) > 0
    assert any(int(f.sizes.max(initial=1)) > 1 for f in full)
    t = max(tiles, key=lambda u: int((~tiles[u].modelled()).sum()))
    tt = tiles[t]
    s, owned = tt._search, tt._owned
    a = tt.finish(ghosts)
    tt._search, tt._owned, tt._frame = s, owned, 1
    b = tt.finish(full)
    np.testing.assert_array_equal(a.ids, b.ids)
    np.testing.assert_array_equal(a.pos, b.pos)
    assert tt.missing_ghosts == 0


def test_a_replica_without_its_owners_ghosts_is_fixed_at_its_prediction():
    """A tile solved without a neighbour's ghosts (a lost message): its replicas take one
    candidate each, at their predicted positions, and the owned targets still answer."""
    truth, config, grid, seeds, size, halo, margin = _two_by_two(frames=3, n=40, seed=5)
    img = _frame(truth[0], 0)
    x0, y0, x1, y1 = grid.crop(0, margin)
    tt = TileTracker(0, grid, config, seeds, img[y0:y1, x0:x1], (x0, y0), size, halo)
    nxt = _frame(truth[1], 1)
    tt.prepare(nxt[y0:y1, x0:x1], (x0, y0), 1)
    replicas = int((~tt.modelled()).sum())
    assert replicas > 0 and tt.sources()
    a = tt.finish([])
    assert tt.missing_ghosts == replicas
    assert len(a.ids) == int(tt.modelled().sum()) and np.isfinite(a.pos).all()


def test_merger_refuses_reused_ids_and_births_outside_the_image():
    config = TrackerConfig()
    seeds = Seeds(ids=np.array([1, 2]), xy=np.array([[50.0, 50.0], [90.0, 60.0]]),
                  wh=np.full((2, 2), SIZE))
    merger = TileMerger(seeds, config, Grid(W, H, 1, 2), SIZE)
    ok, refused = merger.check_births(np.array([2, 7, 8, 8, 9]),
                                      np.array([[10.0, 10], [20, 20], [30, 30], [31, 31],
                                                [W + 5.0, 10]]),
                                      np.full((5, 2), SIZE))
    assert ok[0].tolist() == [7, 8]
    assert refused == {"reused id": 2, "outside the image": 1}
    merger.merge({}, births=ok)
    assert merger.check_births(np.array([7]), np.array([[5.0, 5]]), np.ones((1, 2)))[1] == \
        {"reused id": 1}
    first = config.detector.first_id  # the detector's ids are not the users' to give
    assert merger.check_births(np.array([first + 3]), np.array([[5.0, 5]]),
                               np.ones((1, 2)))[1] == {"id in the detector's range": 1}
