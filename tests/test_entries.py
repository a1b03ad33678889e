"""The detector of people entering (crowdtrack.tracking.entries): who is born, who is
confirmed, who is never created; tiles + merger find the same people as one process."""

from __future__ import annotations

import numpy as np
import pytest
from drawn import people_frame

from crowdtrack.io.tables import Seeds
from crowdtrack.tiling import Grid
from crowdtrack.tracking.config import DetectorConfig, TrackerConfig
from crowdtrack.tracking.entries import MotionPeaks, entry_rects, head_climb
from crowdtrack.tracking.tiled import (
    TileMerger,
    TileTracker,
    crop_margin,
    halo_width,
    propose_tiles,
)
from crowdtrack.tracking.tracker import Tracker
from crowdtrack.wire.pipeline import pack_model, unpack_model

SIZE = 12.0
W, H = 320, 200
FIRST = DetectorConfig().first_id


def _run(truth, seeded, config=None, clutter=()):
    """Track ``truth`` ``(F, N, 2)`` (drawn whole, people outside the image unseen) from the
    first ``seeded`` people; every frame's tracks and the ids ended."""
    config = config or TrackerConfig()
    seeds = Seeds(ids=np.arange(seeded), xy=truth[0, :seeded].copy(),
                  wh=np.full((seeded, 2), SIZE))
    tracker = Tracker(seeds, people_frame(truth[0], (H, W), size=SIZE, clutter=clutter),
                      config)
    rows, ended = [tracker.current()], []
    for f in range(1, len(truth)):
        rows.append(tracker.step(people_frame(truth[f], (H, W), size=SIZE, seed=f,
                                              clutter=clutter)))
        ended.extend(rows[-1].ended.tolist())
    return rows, ended


def _walk(start, vel, frames):
    return np.asarray(start, float)[None] + np.arange(frames)[:, None] * np.asarray(vel, float)


def test_a_person_walking_in_is_tentative_then_active_and_followed():
    frames = 40
    people = [_walk((120, 100), (0.5, 0.3), frames), _walk((200, 60), (-0.4, 0.5), frames),
              _walk((-10, 120), (1.5, -0.2), frames)]  # the third walks in from the left
    truth = np.stack(people, axis=1)
    rows, ended = _run(truth, seeded=2)
    born = sorted({int(i) for r in rows for i in r.ids} - {0, 1})
    assert born and min(born) >= FIRST  # detector ids
    # one new person confirmed (a tentative seen on the part already inside may have been
    # dropped before it)
    sure = sorted({int(i) for r in rows for i, s in zip(r.ids, r.state, strict=True)
                   if i >= FIRST and s != "tentative"})
    assert len(sure) == 1
    tid = sure[0]
    entered = int(np.argmax(truth[:, 2, 0] >= 0))  # its centre inside the image
    first = next(f for f, r in enumerate(rows) if tid in r.ids)
    assert first - entered <= 10
    states = [r.state[list(r.ids).index(tid)] for r in rows[first:]]
    assert states[0] == "tentative" and states[-1] == "active"
    last = rows[-1]
    assert np.linalg.norm(last.xy[list(last.ids).index(tid)] - truth[-1, 2]) < 3.0
    assert set(ended) == set(born) - {tid}  # only dropped tentatives ended


def test_tracked_people_in_the_band_and_static_clutter_make_no_births():
    frames = 40
    # seeded people walking along the left and top border bands, one leaving at the bottom
    people = [_walk((8, 30), (0.0, 1.5), frames), _walk((60, 8), (1.5, 0.0), frames),
              _walk((160, 170), (0.0, 1.2), frames), _walk((150, 90), (0.6, 0.2), frames)]
    clutter = [(W - 8, 40), (W - 9, 120), (100, H - 8)]  # static look-alikes in the band
    rows, ended = _run(np.stack(people, axis=1), seeded=4, clutter=clutter)
    sure = {int(i) for r in rows for i, s in zip(r.ids, r.state, strict=True)
            if s != "tentative"}
    assert sure == {0, 1, 2, 3}  # nobody re-created, no clutter confirmed
    # the part of the leaving person still inside may look new for a moment: tentative,
    # never confirmed (it walks out), ended
    assert ended[0] == 2 and set(ended[1:]) == {int(i) for r in rows for i in r.ids} - sure
    assert set(rows[-1].ids.tolist()) <= {0, 1, 3} | set(
        int(i) for i in rows[-1].ids[rows[-1].state == "tentative"])


def test_detection_switched_off_finds_nobody():
    frames = 25
    truth = np.stack([_walk((150, 100), (0.5, 0.0), frames),
                      _walk((-8, 60), (1.5, 0.0), frames)], axis=1)
    config = TrackerConfig().model_copy(
        update={"detector": DetectorConfig(enabled=False)})
    rows, _ = _run(truth, seeded=1, config=config)
    assert {int(i) for r in rows for i in r.ids} == {0}


def test_a_flicker_at_the_border_is_tentative_and_then_dropped():
    """Something moves in the band for two frames and is gone: a tentative target that is
    never confirmed ends within the window."""
    frames = 20
    cfg = TrackerConfig()
    seeds = Seeds(ids=np.array([0]), xy=np.array([[160.0, 100.0]]), wh=np.full((1, 2), SIZE))
    img = [people_frame([(160, 100)], (H, W), size=SIZE, seed=f) for f in range(frames)]
    for f in (5, 6):  # a bright patch appears and goes at once
        img[f][90:104, 6:18] = 250
    tracker = Tracker(seeds, img[0], cfg)
    seen, ended = set(), []
    for f in range(1, frames):
        r = tracker.step(img[f])
        seen |= {int(i) for i, s in zip(r.ids, r.state, strict=True) if s == "tentative"}
        assert "active" not in set(r.state[r.ids >= FIRST])
        ended += [int(i) for i in r.ended]
    assert seen and set(ended) == seen and set(tracker.ids.tolist()) == {0}


def test_entry_zones_cover_the_band_and_configured_rectangles():
    cfg = DetectorConfig(inset=0.5, border=1.0, zones=[(100.0, 50.0, 130.0, 80.0)])
    rects = entry_rects(cfg, 10.0, 200, 100)
    mask = np.zeros((100, 200), bool)
    for x0, y0, x1, y1 in rects:
        mask[y0:y1, x0:x1] = True
    assert mask[5, 100] and mask[50, 7] and mask[90, 100] and mask[50, 194]  # the band
    assert not mask[2, 100] and not mask[97, 100]  # the edge itself
    assert not mask[50, 50] and mask[60, 110]  # inside, the zone
    peaks = MotionPeaks(cfg, 10.0, (200, 100))
    assert len(peaks(np.zeros((100, 200, 3), np.uint8))) == 0  # no past frame: none


@pytest.mark.parametrize("heads", [False, True])
def test_tiles_find_the_same_people_as_one_process(heads):
    """People walk in from the left and the bottom of a 2x2 grid (some across tile
    borders): the tiles' motion peaks and the merger's decisions give the same births,
    ids and positions as the single-process tracker (also with the climb to the head,
    whose columns cross tile borders)."""
    frames = 30
    rng = np.random.default_rng(4)
    inside = [_walk((x, y), rng.uniform(-0.5, 0.5, 2), frames)
              for x in (60, 115, 205, 260) for y in (60, 140)]
    coming = [_walk((-9, y), (1.4, 0.1), frames) for y in (40, 99, 101 + 2 * SIZE)]
    coming += [_walk((x, H + 9), (0.1, -1.3), frames) for x in (100, W // 2 + 1)]
    truth = np.stack(inside + coming, axis=1)
    n = len(inside)
    config = TrackerConfig(detector={"heads": heads})
    grid = Grid(W, H, 2, 2)
    seeds = Seeds(ids=np.arange(n), xy=truth[0, :n].copy(), wh=np.full((n, 2), SIZE))
    halo = halo_width(config, SIZE)
    margin = crop_margin(config, SIZE)

    def crop(img, t):
        x0, y0, x1, y1 = grid.crop(t, margin)
        return img[y0:y1, x0:x1], (x0, y0)

    draw = [people_frame(truth[f], (H, W), size=SIZE, seed=f) for f in range(frames)]
    tiles = [TileTracker(t, grid, config, seeds, *crop(draw[0], t), SIZE, halo)
             for t in range(grid.tiles)]
    merger = TileMerger(seeds, config, grid, SIZE)
    single = Tracker(seeds, draw[0], config)
    detected = 0
    for f in range(1, frames):
        # answers in the reverse order of the tiles: the order they arrive in is not fixed
        answers = propose_tiles({tt.tile: tt for tt in reversed(tiles)},
                                {tt.tile: crop(draw[f], tt.tile) for tt in tiles}, f)
        m = merger.merge(answers)
        offers = []
        for tt in tiles:
            ids, model = tt.handoff(tt.apply(m.state))
            offers.append((ids, unpack_model(pack_model(model)) if model is not None else None))
        for tt in tiles:
            tt.admit(m.state, offers)
        r = single.step(draw[f])
        detected += m.detected
        np.testing.assert_array_equal(m.tracks.ids, r.ids)
        np.testing.assert_allclose(m.tracks.xy, r.xy, atol=1e-6)
        np.testing.assert_array_equal(m.tracks.state, r.state)
        np.testing.assert_array_equal(np.sort(m.tracks.ended), np.sort(r.ended))
    assert detected >= len(coming) - 1
    assert (merger.dyn.ids >= FIRST).sum() >= len(coming) - 1


def test_a_configured_entry_zone_finds_people_coming_out_of_a_door():
    """Someone steps out of a door in the middle of the image: found inside a configured
    zone, not without one (the border band is far away)."""
    frames = 30
    walker = _walk((150, 100), (1.5, 0.2), frames)
    seeded = _walk((60, 150), (0.5, 0.0), frames)
    door = 8  # the person appears at this frame

    def run(zones):
        cfg = TrackerConfig().model_copy(update={"detector": DetectorConfig(zones=zones)})
        seeds = Seeds(ids=np.array([0]), xy=seeded[:1].copy(), wh=np.full((1, 2), SIZE))
        tracker = Tracker(seeds, people_frame([seeded[0]], (H, W), size=SIZE), cfg)
        out = []
        for f in range(1, frames):
            pts = [seeded[f]] + ([walker[f]] if f >= door else [])
            out.append(tracker.step(people_frame(pts, (H, W), size=SIZE, seed=f)))
        return out

    rows = run([(130.0, 80.0, 190.0, 120.0)])
    last = rows[-1]
    new = [i for i, s in zip(last.ids, last.state, strict=True) if i >= FIRST and s == "active"]
    assert len(new) == 1
    assert np.linalg.norm(last.xy[list(last.ids).index(new[0])] - walker[-1]) < 3.0
    assert {int(i) for r in run([]) for i in r.ids} == {0}


def test_detector_ids_come_from_a_counter_and_users_ids_stay_below_it(tmp_path, capsys):
    """Detected ids are numbered from first_id (nothing remembered per id); a seed or a
    birth in that range is refused in one line, or accepted with the detector off."""
    from crowdtrack.cli import main

    frames = 24
    truth = np.stack([_walk((150, 100), (0.5, 0.0), frames),
                      _walk((-8, 60), (1.5, 0.0), frames)], axis=1)
    rows, _ = _run(truth, seeded=1)
    born = sorted({int(i) for r in rows for i in r.ids} - {0})
    assert born and born[0] == FIRST and born == list(range(FIRST, FIRST + len(born)))
    tracker = Tracker(Seeds(ids=np.array([0]), xy=truth[0, :1], wh=np.full((1, 2), SIZE)),
                      people_frame(truth[0, :1], (H, W), size=SIZE), TrackerConfig())
    assert tracker.ever == {0} and tracker.next_id == FIRST
    folder = tmp_path / "frames"
    folder.mkdir()
    import cv2

    for f in range(3):
        cv2.imwrite(str(folder / f"{f:04d}.png"), people_frame(truth[f], (H, W), size=SIZE))
    seeds = tmp_path / "seeds.csv"
    seeds.write_text(f"id,x,y,w,h\n{FIRST + 5},150,100,{SIZE},{SIZE}\n")
    out = tmp_path / "t.csv"
    assert main(["track", str(folder), "--seeds", str(seeds), "--out", str(out),
                 "--quiet"]) == 2
    assert "in the detector's range" in capsys.readouterr().err
    assert main(["track", str(folder), "--seeds", str(seeds), "--out", str(out), "--quiet",
                 "--no-detect"]) == 0


def _body_frames(x0: float, x1: float, head_y: int, height: int) -> tuple[np.ndarray, ...]:
    """Two frames of an upright person seen at a slant walking in at the left border: a
    textured SIZE-wide body ``height`` px tall (its contrast growing down to the legs)
    hanging below a dark head centred at ``head_y``."""
    rng = np.random.default_rng(3)
    w = int(SIZE)
    body = rng.uniform(-1, 1, (height, w, 1)) * np.linspace(20, 90, height)[:, None, None]
    body = np.clip(body + (60, 80, 170), 0, 255)
    body[:w] = 30  # the head
    out = []
    for x in (x0, x1):
        img = np.full((H, W, 3), 120, np.uint8)
        top = head_y - w // 2
        img[top:top + height, int(x):int(x) + w] = body
        out.append(img)
    return tuple(out)


def test_at_a_slant_a_birth_sits_on_the_head_above_its_moving_body():
    """Seen at a slant, the motion of someone walking in is their body, 3 sizes below
    the head that is tracked: the climb puts the peak on the head (within a quarter
    size), where without it the peak lies on the body; the moving body of someone
    already tracked (by the head) climbs to them and makes no peak."""
    cfg = DetectorConfig(gap=1)
    head = (14.0, 80)
    frames = _body_frames(4, 8, head[1], int(4 * SIZE))
    flat = MotionPeaks(cfg, SIZE, (W, H))
    climb = MotionPeaks(cfg, SIZE, (W, H), climb=head_climb(cfg, anchor=0.3))
    assert head_climb(cfg, anchor=0.0) == 0.0 and head_climb(cfg, 0.3) == cfg.body
    found = {}
    for name, det in (("flat", flat), ("climb", climb)):
        det(frames[0])
        peaks = det(frames[1])
        found[name] = peaks.xy[np.argmax(peaks.strength)]  # births take the strongest
    assert abs(found["climb"][1] - head[1]) <= 0.25 * SIZE
    assert found["flat"][1] - head[1] > 1.0 * SIZE  # the body's middle
    # the same person already tracked by their head (now and before): their body makes
    # a peak without the climb, none with it
    tracked = np.array([[head[0] + 4, head[1]], [head[0], head[1]]])
    for det, n in ((MotionPeaks(cfg, SIZE, (W, H)), 1),
                   (MotionPeaks(cfg, SIZE, (W, H), climb=cfg.body), 0)):
        det(frames[0])
        peaks = det(frames[1], targets=tracked)
        assert (len(peaks) >= 1) if n else (len(peaks) == 0)


def test_a_tentative_target_still_on_someone_s_motion_waits_for_them():
    """A birth placed ahead of someone walking in slowly sits still on their motion: it
    is not making its way in, but while it is re-centred on a motion peak it is kept
    past ``window`` frames (before, it was dropped and born again, and nobody was
    tracked within 10 frames); without motion it is dropped, and at 3x window anyway."""
    from crowdtrack.tracking.dynamics import Dynamics
    from crowdtrack.tracking.entries import confirm

    config = TrackerConfig()
    w = config.detector.window
    dyn = Dynamics(np.array([FIRST]), np.array([[15.0, 100.0]]), np.full((1, 2), SIZE),
                   config, SIZE)
    dyn.hits[:] = 0  # tentative, born where it is now (its history: that point only)
    dyn.history[:] = np.nan
    dyn.history[0, -1] = dyn.pos[0]
    for age, moving, dropped in ((w, True, False), (w, False, True), (3 * w, True, True)):
        dyn.age[:] = age
        got = confirm(dyn, config.detector, W, H, moving=np.array([moving]))
        assert got.tolist() == [dropped], (age, moving)


def test_the_motion_around_a_pixel_is_the_largest_of_the_eight_points_one_shift_away():
    """MotionPeaks._around (one dilation by eight points) equals the maximum of the eight
    copies of the energy shifted by a box (axes and diagonals), zero beyond the image."""
    rng = np.random.default_rng(7)
    for size in (5.0, 12.0, 23.0):
        mp = MotionPeaks(DetectorConfig(), size, (300, 200))
        k = mp.shift
        d = int(round(k / np.sqrt(2.0)))
        for shape in ((1, 1), (7, 300), (90, 60)):
            energy = (rng.standard_normal(shape) * 50).astype(np.float32)
            pad = np.zeros((shape[0] + 2 * k, shape[1] + 2 * k), np.float32)
            pad[k:k + shape[0], k:k + shape[1]] = energy
            want = np.full(shape, -np.inf, np.float32)
            for dx, dy in ((k, 0), (-k, 0), (0, k), (0, -k), (d, d), (d, -d), (-d, d),
                           (-d, -d)):
                want = np.maximum(want, pad[k + dy:k + dy + shape[0], k + dx:k + dx + shape[1]])
            assert np.array_equal(mp._around(energy), want)
