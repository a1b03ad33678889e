"""Well-formed but hostile or wrong messages, checked where they are parsed and where they
are used (issue 12): the parser checks every dimension of every array, ints that fit
int64, frame numbers, version types and the shape of hand-off models; a worker checks
tiles against its grid and models against its own; a tile taken over may hold people
the detector found. The same defects through real processes: tests/test_faults.py."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from crowdtrack.io.tables import Seeds
from crowdtrack.tiling import Grid
from crowdtrack.tracking.appearance import KCF
from crowdtrack.tracking.config import TrackerConfig
from crowdtrack.tracking.patches import fft_size
from crowdtrack.tracking.tiled import (
    TileMerger,
    TileTracker,
    halo_width,
    model_check,
    stream_size,
)
from crowdtrack.tracking.tracker import make_model
from crowdtrack.wire import WireError, parse
from crowdtrack.wire.codec import encode
from crowdtrack.wire.messages import MAX_FRAME
from crowdtrack.wire.messages import Seeds as SeedsMsg
from crowdtrack.wire.pipeline import Handoff, Proposals, State, pack_model, unpack_model

W, H, SIZE = 320, 200, 12.0


def _proposals(**kw) -> Proposals:
    base = dict(stream="s", frame=3, tile=1, ts=0.1, frame_published=1.0, width=W, height=H,
                grid=(1, 2), worker="w", ids=np.array([5, 6]),
                pos=np.array([[1.0, 2.0], [3.0, 4.0]]), score=np.array([0.5, 0.6]))
    return Proposals(**{**base, **kw})


def _state_arrays(n: int = 2) -> dict:
    hist = np.full((n, 10, 2), np.nan)
    return {"ids": np.arange(n) + 5, "pos": np.zeros((n, 2)), "wh": np.ones((n, 2)),
            "vel": np.zeros((n, 2)), "low": np.zeros(n, np.int64), "score": np.ones(n),
            "age": np.ones(n, np.int64), "history": hist, "learn": np.ones(n, bool),
            "edges": np.zeros((0, 2), np.int64), "edge_len": np.zeros(0),
            "ended": np.zeros(0, np.int64)}


def _rewire(msg, **changes) -> bytes:
    wire = msg.to_wire()
    wire.update(changes)
    return encode(wire)


@pytest.mark.parametrize("name,bad", [
    ("pos", np.zeros((2, 3))), ("cand_pos", np.zeros((0, 1))), ("peak_xy", np.zeros((0, 3)))])
def test_proposals_with_points_of_the_wrong_width_are_refused(name, bad):
    with pytest.raises(WireError, match=rf"'{name}'.*expected \(N, 2\)"):
        parse(_rewire(_proposals(), **{name: bad}))


def test_proposals_for_a_tile_outside_their_grid_are_refused():
    with pytest.raises(WireError, match="'tile'.*outside 0..1"):
        parse(_proposals(tile=2).encode())


@pytest.mark.parametrize("name,bad", [
    ("pos", np.zeros((2, 7))), ("wh", np.zeros((2, 1))), ("history", np.zeros((2, 10, 3))),
    ("edges", np.zeros((1, 3), np.int64))])
def test_states_with_arrays_of_the_wrong_shape_are_refused(name, bad):
    st = State(stream="s", frame=3, ts=0.1, arrays=_state_arrays())
    with pytest.raises(WireError, match=f"'{name}'.*expected"):
        parse(_rewire(st, **{name: bad}))


def test_a_float_version_and_frames_past_the_limit_are_refused():
    seeds = SeedsMsg("s", 0, [1], [1.0], [1.0], [1.0], [1.0])
    with pytest.raises(WireError, match="unknown schema version 1.0") as e:
        parse(_rewire(seeds, v=1.0))
    assert e.value.category == "version"
    assert parse(_rewire(seeds, frame=MAX_FRAME)).frame == MAX_FRAME
    for frame in (MAX_FRAME + 1, 2**64 - 1):
        with pytest.raises(WireError, match="'frame'"):
            parse(_rewire(seeds, frame=frame))
    with pytest.raises(WireError, match="64-bit"):
        parse(_rewire(_proposals(), iterations=2**64 - 1))


def _kcf(n: int = 2, window: int | None = None) -> KCF:
    """A model like a tile tracker's of the default configuration at SIZE (``window``:
    another window)."""
    cfg = TrackerConfig()
    m = make_model(cfg, window or fft_size(SIZE, cfg.appearance.padding), SIZE)
    w = m.window
    m.init(np.random.default_rng(0).random((n, w, w, 3), dtype=np.float32))
    return m


def test_handoff_models_must_have_one_row_per_target_and_finite_numbers():
    model = pack_model(_kcf().state())
    h = Handoff(stream="s", frame=3, tile=0, ids=np.array([7, 8]), model=model)
    assert parse(h.encode()).ids.tolist() == [7, 8]
    with pytest.raises(WireError, match="one per target"):
        parse(_rewire(h, ids=np.array([7, 8, 9])))
    bad = dict(model, **{"alphaf": np.full((2, 32, 17), np.inf, np.float32)})
    with pytest.raises(WireError, match="non-finite"):
        parse(_rewire(h, model=bad))
    with pytest.raises(WireError, match="expected a number, text or an array"):
        parse(_rewire(h, model=dict(model, window=[32])))
    with pytest.raises(WireError, match="'ids': duplicate value 7"):
        parse(_rewire(h, ids=np.array([7, 7])))


def test_a_worker_checks_a_handed_model_against_its_own():
    """The models a worker takes in must be its own kind, parameters and shapes: the
    ``{"kind": "kcf"}`` hand-off that crashed every worker is named, not a KeyError."""
    check = model_check(TrackerConfig(), SIZE)
    ids = np.array([7, 8])
    assert check(ids, unpack_model(pack_model(_kcf().state()))) is None
    assert "parameter 'window' is missing" in check(ids, {"kind": np.asarray("kcf")})
    assert "'ncc' model" in check(ids, {"kind": np.asarray("ncc")})
    other = check(ids, unpack_model(pack_model(_kcf(window=40).state())))
    assert "parameter 'window' is 40" in other
    assert "shape" in check(np.array([7, 8, 9]), unpack_model(pack_model(_kcf().state())))


def test_a_tile_taken_over_may_hold_people_the_detector_found():
    """Failover with the detector on: the merged state holds a detected person (id from
    ``first_id`` up); the tile is rebuilt from it, not refused as a user's id."""
    config = TrackerConfig()
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    seeds = Seeds(ids=np.array([1, 2]), xy=np.array([[60.0, 60.0], [250.0, 120.0]]),
                  wh=np.full((2, 2), SIZE))
    grid = Grid(W, H, 1, 2)
    size = stream_size(seeds)
    merger = TileMerger(seeds, config, grid, size)
    state = merger.merge({}, frame=1).state
    first = config.detector.first_id
    state = {k: np.asarray(v) for k, v in state.items()}
    state["ids"] = np.where(state["ids"] == 2, first + 5, state["ids"])
    tt = TileTracker.resume(1, grid, config, state, img, (0, 0), size,
                            halo_width(config, size))
    assert first + 5 in tt.ids.tolist()


def test_plain_msgpack_seeds_with_a_float_frame_are_refused():
    raw = msgpack.packb({"v": 1, "kind": "seeds", "stream": "s", "frame": 0.0, "ids": [1],
                         "x": [1.0], "y": [1.0], "w": [1.0], "h": [1.0]})
    with pytest.raises(WireError, match="'frame'.*not an int"):
        parse(raw)


def test_a_spare_joining_a_long_stream_takes_its_states_and_crops():
    """A spare (no frame tracked yet) joining at frame 5,000 takes the states of any frame
    and crops near the newest state (its windows start there, not at frame -1); a worker
    that tracked frame 5,000 refuses crops more than crops_ahead past it."""
    from crowdtrack.tracker.service import _Inbox
    from crowdtrack.wire.messages import Frame

    inbox = _Inbox("s", lambda _: None, (1, 2))
    st = State(stream="s", frame=5000, ts=0.1, arrays=_state_arrays())
    assert inbox.foreign(st) is None
    inbox._take("crowdtrack/s/state", (st, None, None), 0)

    def crop(f):
        return Frame.from_image("s", f, 0.0, np.zeros((H, 200, 3), np.uint8), width=W,
                                height=H, tile=0, grid=(1, 2), margin=40)

    assert inbox.foreign(crop(5001)) is None and inbox.foreign(crop(5032)) is None
    assert inbox.foreign(crop(5033))[0] == "too far ahead"
    inbox.forget(5000)  # tracked frame 5000
    assert inbox.foreign(crop(5000))[0] == "late"
    assert inbox.foreign(crop(5010)) is None


def test_crops_of_a_tile_let_go_are_dropped_not_filed():
    """A worker that let a tile go still had its crops queued: filed, they told a later
    move of the tile back here that its crops were held from then on (the merger fixed the
    hand-over at a frame whose crop never came, and the stream froze). They are dropped
    and counted; crops of a tile listened to again are filed from then on."""
    from crowdtrack.tracker.service import _Inbox
    from crowdtrack.wire.messages import Frame

    inbox = _Inbox("s", lambda _: None, (1, 2))

    def file(f):
        fr = Frame.from_image("s", f, 0.0, np.zeros((H, 200, 3), np.uint8), width=W, height=H,
                              tile=1, origin=(W - 200, 0), grid=(1, 2), margin=40)
        inbox._take("crowdtrack/s/frames/1", (fr, fr.pixels(), None), 0)

    inbox.listening.add(1)
    file(3)
    assert (1, 3) in inbox.frames and inbox.first_crop[1] == 3
    inbox.listening.discard(1)  # let go (what _Links.unlisten does)
    del inbox.frames[(1, 3)], inbox.pixels[(1, 3)]
    inbox.first_crop.pop(1)
    file(4)
    assert (1, 4) not in inbox.frames and 1 not in inbox.first_crop
    assert inbox.drops.counts["tile not listened to"] == 1
    inbox.listening.add(1)  # moved back here
    file(9)
    assert inbox.first_crop[1] == 9
