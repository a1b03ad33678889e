"""crowdtrack.wire: codec round trips, message validation, key expressions."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from crowdtrack.errors import InputError
from crowdtrack.wire import (
    MESSAGES,
    SCHEMA_VERSION,
    STATES,
    Frame,
    Seeds,
    Tracks,
    WireError,
    decode,
    encode,
    keys,
    parse,
    state_codes,
)
from crowdtrack.wire.codec import DTYPES

# --------------------------------------------------------------------------- codec


@pytest.mark.parametrize("dtype", sorted(DTYPES))
@pytest.mark.parametrize("shape", [(0,), (5,), (2, 3), (0, 3), (2, 3, 3), ()])
def test_arrays_round_trip_every_dtype_and_shape(dtype, shape):
    rng = np.random.default_rng(0)
    a = np.asarray(rng.random(shape) * 100).astype(np.dtype(dtype))
    b = decode(encode({"a": a}))["a"]
    assert b.dtype == np.dtype(dtype) and b.shape == a.shape
    np.testing.assert_array_equal(a, b)


def test_arrays_are_plain_msgpack_maps_little_endian():
    a = np.arange(3, dtype=">f4")  # big-endian in memory: little-endian on the wire
    m = msgpack.unpackb(encode(a))
    assert m == {"nd": True, "dtype": "<f4", "shape": [3],
                 "data": np.arange(3, dtype="<f4").tobytes()}
    assert m["dtype"] in DTYPES


def test_non_contiguous_and_scalars_encode():
    a = np.arange(12, dtype=np.int64).reshape(3, 4)[:, ::2]
    out = decode(encode({"a": a, "s": np.float32(1.5), "i": np.int64(7), "t": (1, 2)}))
    np.testing.assert_array_equal(out["a"], a)
    assert out["s"] == 1.5 and out["i"] == 7 and out["t"] == [1, 2]


def test_decoded_arrays_are_read_only_views():
    out = decode(encode(np.zeros(4)))
    assert not out.flags.writeable


def test_object_arrays_do_not_encode():
    with pytest.raises(TypeError, match="dtype object"):
        encode(np.array(["a", None], dtype=object))


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (b"", "empty message"),
        (b"\xc1", "not msgpack"),
        (b"\x92\x01", "incomplete"),
        (b"\x01\x02", "trailing bytes"),
        (b"\x81\x01\x02", "not msgpack"),  # int map key
        (b"\x91" * 100_000, "not msgpack"),  # nesting too deep
    ],
)
def test_garbage_is_a_wire_error(data, needle):
    with pytest.raises(WireError, match=needle) as e:
        decode(data)
    assert e.value.category == "undecodable" and isinstance(e.value, ValueError)


def test_truncated_messages_are_wire_errors():
    data = Tracks("s", 0, 0.0, [1, 2], [1, 2], [1, 2], [3, 3], [3, 3], [1, 1], [1, 1]).encode()
    for n in range(len(data)):
        with pytest.raises(WireError):
            parse(data[:n])


@pytest.mark.parametrize(
    ("nd", "needle"),
    [
        ({"dtype": "<c8", "shape": [1], "data": b"\0" * 8}, "dtype '<c8'"),
        ({"dtype": ">f8", "shape": [1], "data": b"\0" * 8}, "dtype '>f8'"),
        ({"dtype": "<f8", "shape": [2], "data": b"\0" * 8}, "needs 16 bytes"),
        ({"dtype": "<f8", "shape": [-1], "data": b""}, "shape"),
        ({"dtype": "<f8", "shape": [1], "data": "text"}, "bin bytes"),
    ],
)
def test_malformed_arrays_are_wire_errors(nd, needle):
    data = msgpack.packb({"x": {"nd": True, **nd}}, use_bin_type=True)
    with pytest.raises(WireError, match=needle):
        decode(data)


# --------------------------------------------------------------------------- messages


def _tracks(n: int = 3, **kw) -> Tracks:
    args = dict(stream="gate-1", frame=12, ts=0.48, ids=np.arange(n) + 10,
                x=np.linspace(0, 100, n), y=np.linspace(5, 50, n), w=np.full(n, 16.0),
                h=np.full(n, 16.0), score=np.linspace(0.2, 0.9, n), state=np.arange(n) % 4,
                published=1000.0)
    args.update(kw)
    return Tracks(**args)


def test_tracks_round_trip_with_wire_dtypes():
    t = _tracks(5)
    m = parse(t.encode())
    assert isinstance(m, Tracks) and m.kind == "tracks"
    for name, dt in [("ids", "<i8"), ("x", "<f8"), ("y", "<f8"), ("w", "<f8"),
                     ("h", "<f8"), ("score", "<f4"), ("state", "|u1")]:
        got, want = getattr(m, name), getattr(t, name)
        assert got.dtype == np.dtype(dt)
        np.testing.assert_array_equal(got, want)
    assert (m.stream, m.frame, m.ts, m.published) == ("gate-1", 12, 0.48, 1000.0)
    assert m.state_names().tolist() == ["tentative", "active", "lost", "ended", "tentative"]


def test_empty_tracks_and_seeds_round_trip():
    m = parse(_tracks(0).encode())
    assert len(m) == 0 and m.ids.dtype == np.int64 and m.score.dtype == np.float32
    s = parse(Seeds("s", 0, [], [], [], [], []).encode())
    assert len(s) == 0 and s.x.dtype == np.float64


def test_seeds_round_trip():
    s = Seeds("s", 0, ids=[3, 1], x=[10.5, 20], y=[1, 2], w=[12, 12], h=[14, 14])
    m = parse(s.encode(), expect=Seeds)
    np.testing.assert_array_equal(m.ids, [3, 1])
    np.testing.assert_array_equal(m.x, [10.5, 20])
    assert m.frame == 0


@pytest.mark.parametrize("encoding", ["raw", "zlib", "png"])
def test_frames_round_trip_lossless(encoding):
    rng = np.random.default_rng(1)
    crop = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    f = Frame.from_image("s", 7, 0.28, crop, width=100, height=80, tile=3, origin=(50, 40),
                         grid=(2, 2), margin=10, encoding=encoding)
    m = parse(f.encode(), expect=Frame)
    np.testing.assert_array_equal(m.pixels(), crop)
    assert (m.tile, m.origin, m.size, m.grid, m.margin) == (3, (50, 40), (40, 30), (2, 2), 10)
    assert m.rect == (50, 40, 90, 70) and m.encoding == encoding


def test_jpeg_frames_are_lossy_but_decode():
    crop = np.full((16, 16, 3), 128, np.uint8)
    m = parse(Frame.from_image("s", 0, 0.0, crop, encoding="jpeg").encode())
    assert m.pixels().shape == (16, 16, 3)
    assert np.abs(m.pixels().astype(int) - 128).max() <= 2


def test_frame_without_numpy_can_be_built_from_plain_msgpack():
    # a client with only msgpack: a zlib frame is bytes, no array map needed
    import zlib

    img = bytes(range(12))  # 2x2 BGR
    wire = {"v": 1, "kind": "frame", "stream": "s", "frame": 0, "ts": 0, "published": 0,
            "width": 2, "height": 2, "tile": -1, "grid": [1, 1], "margin": 0,
            "origin": [0, 0], "size": [2, 2], "encoding": "zlib", "image": zlib.compress(img)}
    m = parse(msgpack.packb(wire, use_bin_type=True))
    assert m.pixels().tobytes() == img


def test_plain_lists_are_accepted_for_arrays():
    wire = {"v": 1, "kind": "tracks", "stream": "s", "frame": 0, "ts": 0.0, "published": 0,
            "ids": [1, 2], "x": [1, 2.5], "y": [0, 0], "w": [4, 4], "h": [4, 4],
            "score": [0.5, 1], "state": [1, 1]}
    m = parse(msgpack.packb(wire, use_bin_type=True))
    assert m.ids.dtype == np.int64 and m.x.tolist() == [1.0, 2.5] and m.state.dtype == np.uint8


def _wire(msg, **changes):
    d = msgpack.unpackb(msg.encode())
    for k, v in changes.items():
        if v is KeyError:
            del d[k]
        else:
            d[k] = v
    return msgpack.packb(d, use_bin_type=True, default=lambda o: o)


def test_unknown_schema_version_is_named():
    with pytest.raises(WireError, match=r"unknown schema version 7 \(this build speaks 1\)") \
            as e:
        parse(_wire(_tracks(), v=7))
    assert e.value.category == "version"
    with pytest.raises(WireError, match="no schema version"):
        parse(_wire(_tracks(), v=KeyError))


def test_unknown_or_unexpected_kind():
    with pytest.raises(WireError, match="unknown message kind 'nope'") as e:
        parse(_wire(_tracks(), kind="nope"))
    assert e.value.category == "kind"
    seeds = Seeds("s", 0, [1], [1], [1], [1], [1]).encode()
    with pytest.raises(WireError, match="expected a tracks message, got seeds"):
        parse(seeds, expect=Tracks)


def test_not_a_map():
    with pytest.raises(WireError, match="not a crowdtrack message"):
        parse(msgpack.packb([1, 2, 3]))


def _nd(a):
    a = np.asarray(a)
    return {"nd": True, "dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"frame": KeyError}, "tracks: missing field 'frame'"),
        ({"frame": -1}, "field 'frame': -1 is outside 0..9007199254740991"),
        ({"frame": True}, "field 'frame': True is not an int"),
        ({"ts": float("nan")}, "field 'ts': nan is not finite"),
        ({"ts": "now"}, "field 'ts': 'now' is not a number"),
        ({"stream": "a/b"}, "stream name 'a/b' contains '/'"),
        ({"x": _nd([1.0, np.nan, 3.0])}, "field 'x': non-finite value nan at index 1"),
        ({"x": _nd([1.0, 2.0])}, r"per-target arrays differ in length \(ids 3, x 2"),
        ({"x": _nd(np.array([1, 2, 3], np.float32))}, "field 'x': array of dtype <f4, "
         "expected <f8"),
        ({"ids": _nd([1, 1, 2])}, "field 'ids': duplicate value 1"),
        ({"w": _nd([1.0, 0.0, 1.0])}, "field 'w': value 0.0 at index 1 is not > 0"),
        ({"state": _nd(np.array([0, 9, 1], np.uint8))}, "field 'state': code 9 at index 1"),
        ({"score": _nd(np.zeros((3, 1), np.float32))}, "field 'score': 2-d array"),
        ({"ids": ["a", "b", "c"]}, "field 'ids': list of <U1 values"),
        ({"ids": [[1], [2, 3]]}, "ragged"),
        ({"ids": "123"}, "field 'ids': str is not an array"),
    ],
)
def test_bad_tracks_fields_are_named(changes, needle):
    with pytest.raises(WireError, match=needle) as e:
        parse(_wire(_tracks(), **changes))
    assert e.value.category == "invalid"


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"encoding": "webp"}, "field 'encoding': 'webp' is not one of raw, zlib, png, jpeg"),
        ({"tile": 4}, r"field 'tile': 4 is outside -1..3"),
        ({"size": [60, 40]}, "leaves the 100x80 image"),
        ({"origin": [1]}, "field 'origin': \\[1\\] is not a list of 2 64-bit ints"),
        ({"image": _nd(np.zeros((30, 41, 3), np.uint8))}, r"field 'image': shape \(30, 41, 3\)"),
        ({"image": _nd(np.zeros((30, 40, 3), np.int16))}, "array of dtype <i2, expected |u1"),
        ({"grid": [0, 2]}, "field 'grid'"),
    ],
)
def test_bad_frame_fields_are_named(changes, needle):
    f = Frame.from_image("s", 0, 0.0, np.zeros((30, 40, 3), np.uint8), width=100, height=80,
                         tile=3, origin=(50, 40), grid=(2, 2))
    with pytest.raises(WireError, match=needle):
        parse(_wire(f, **changes))


def test_corrupt_compressed_images_fail_on_pixels():
    f = Frame.from_image("s", 0, 0.0, np.zeros((4, 4, 3), np.uint8), encoding="zlib")
    m = parse(_wire(f, image=b"not zlib"))
    with pytest.raises(WireError, match="corrupt zlib"):
        m.pixels()
    m = parse(_wire(Frame.from_image("s", 0, 0.0, np.zeros((4, 4, 3), np.uint8),
                                     encoding="png"), image=b"not a png"))
    with pytest.raises(WireError, match="not a decodable png"):
        m.pixels()
    m = parse(_wire(f, size=[2, 2]))
    with pytest.raises(WireError, match="a 2x2 BGR image needs 12"):
        m.pixels()


def test_unknown_fields_are_ignored():
    m = parse(_wire(_tracks(), future_field={"a": 1}))
    assert len(m) == 3


def test_registry_and_states():
    assert {"frame", "seeds", "tracks"} <= set(MESSAGES)
    assert SCHEMA_VERSION == 1 and STATES == ("tentative", "active", "lost", "ended")
    assert state_codes(["lost", "active"]).tolist() == [2, 1]
    with pytest.raises(ValueError, match="unknown track state 'gone'"):
        state_codes(["gone"])


def test_sender_side_coercion_rejects_lossy_ids():
    with pytest.raises(TypeError):
        _tracks(2, ids=np.array([1.5, 2.5]))
    with pytest.raises(ValueError, match="does not fit uint8"):
        _tracks(2, state=[1, 300])


# --------------------------------------------------------------------------- keys


def test_keys():
    assert keys.frames("s") == "crowdtrack/s/frames/all"
    assert keys.frames("s", 3) == "crowdtrack/s/frames/3"
    assert keys.frames_any("s") == "crowdtrack/s/frames/*"
    assert keys.seeds("s") == "crowdtrack/s/seeds"
    assert keys.tracks("s") == "crowdtrack/s/tracks"
    assert keys.proposals("s", 0) == "crowdtrack/s/proposals/0"
    assert keys.status("s", "tracker", "a1") == "crowdtrack/s/status/tracker/a1"
    assert keys.alive("s", "merger", "x") == "crowdtrack/s/alive/merger/x"
    assert keys.alive_any("s", "merger") == "crowdtrack/s/alive/merger/*"
    with pytest.raises(ValueError):
        keys.frames("s", -1)


@pytest.mark.parametrize("name", ["", "a/b", "a*", "$x", "a#", "q?", "two words", "@admin"])
def test_bad_stream_names(name):
    with pytest.raises(InputError, match="stream name") as e:
        keys.tracks(name)
    assert "use letters, digits" in str(e.value)


def test_key_expressions_are_valid_for_zenoh():
    zenoh = pytest.importorskip("zenoh")
    for k in (keys.frames("gate-1.a_b", 2), keys.alive_any("s", "merger"),
              keys.status_any("s")):
        assert str(zenoh.KeyExpr(k)) == k
