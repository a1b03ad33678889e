"""msgpack encoding of crowdtrack messages, with numpy arrays as plain maps.

A numpy array travels as the msgpack map::

    {"nd": true, "dtype": "<f8", "shape": [n, ...], "data": <bin: the C-order bytes>}

``dtype`` is numpy's little-endian type string (``"<f8"``, ``"<f4"``, ``"<i8"``,
``"|u1"``, ``"|b1"``; one-byte types carry ``"|"``). Plain maps rather than msgpack
extension types, so a client with only ``msgpack`` can decode every message
(docs/PROTOCOL.md has one). Everything else is ordinary msgpack: str keys, str
text (``use_bin_type``), bin bytes, ints, floats, lists, maps, nil, bools.
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

__all__ = ["DTYPES", "WireError", "decode", "encode", "wire_dtype"]

#: The array element types allowed on the wire (numpy's little-endian type strings).
DTYPES = frozenset({
    "|b1", "|i1", "|u1", "<i2", "<u2", "<i4", "<u4", "<i8", "<u8", "<f2", "<f4", "<f8",
})
_DT = {name: np.dtype(name) for name in DTYPES}  # made once, looked up per array


def wire_dtype(name: str) -> np.dtype:
    """numpy's dtype of a type string, made once for the wire's (:data:`DTYPES`)."""
    dt = _DT.get(name)
    return np.dtype(name) if dt is None else dt
_ND_KEYS = frozenset({"nd", "dtype", "shape", "data"})
_MAX_DIMS = 8
#: msgpack containers larger than these are refused while decoding: a plain list costs
#: ~8x its bytes as Python objects (numpy arrays travel as bin data, not lists)
_MAX_LIST = 1 << 22
_MAX_MAP = 1 << 16


class WireError(ValueError):
    """A message that cannot be used: not msgpack, wrong schema version, bad field.

    Attributes:
        category: what kind of problem, for counting dropped messages:
            ``"undecodable"`` (not msgpack, or a malformed array), ``"version"``
            (another schema version), ``"kind"`` (unknown or unexpected message
            kind), ``"invalid"`` (a missing, mistyped or inconsistent field).
    """

    def __init__(self, reason: str, category: str = "invalid") -> None:
        super().__init__(reason)
        self.category = category


def _pack_array(a: np.ndarray) -> dict[str, Any]:
    dt = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
    if dt.str not in DTYPES:
        raise TypeError(f"cannot encode a numpy array of dtype {a.dtype} (allowed: "
                        f"{', '.join(sorted(DTYPES))})")
    if a.dtype != dt or not a.flags.c_contiguous:  # (most arrays are already: no call)
        a = np.require(a, dtype=dt, requirements="C")  # keeps 0-d arrays 0-d
    data = memoryview(a.reshape(-1)).cast("B") if a.size else b""
    return {"nd": True, "dtype": dt.str, "shape": list(a.shape), "data": data}


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return _pack_array(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode an object of type {type(obj).__name__}")


def encode(obj: Any) -> bytes:
    """``obj`` (maps with str keys, lists, scalars, bytes, numpy arrays) as msgpack bytes.

    Raises TypeError for an object msgpack cannot carry (e.g. an object array).
    """
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def _elements(shape: Any) -> int | None:
    """The element count of an array ``shape`` from the wire: a list of at most
    :data:`_MAX_DIMS` ints (not bools), each >= 0; None for anything else."""
    if not isinstance(shape, list) or len(shape) > _MAX_DIMS:
        return None
    count = 1
    for n in shape:
        if type(n) is not int or n < 0:
            return None
        count *= n
    return count


def _unpack_array(m: dict[str, Any]) -> np.ndarray:
    dtype, shape, data = m["dtype"], m["shape"], m["data"]
    if not isinstance(dtype, str) or dtype not in DTYPES:
        raise WireError(f"array dtype {dtype!r} is not one of {', '.join(sorted(DTYPES))}",
                        "undecodable")
    count = _elements(shape)
    if count is None:
        raise WireError(f"array shape {shape!r} is not a list of at most {_MAX_DIMS} "
                        "non-negative ints", "undecodable")
    if not isinstance(data, bytes):
        raise WireError(f"array data is {type(data).__name__}, expected bin bytes",
                        "undecodable")
    dt = _DT[dtype]
    if count * dt.itemsize != len(data):
        raise WireError(f"array of shape {tuple(shape)} and dtype {dtype} needs "
                        f"{count * dt.itemsize} bytes, the message has {len(data)}",
                        "undecodable")
    return np.frombuffer(data, dtype=dt).reshape(shape)


def _hook(m: dict[str, Any]) -> Any:
    if m.get("nd") is True and m.keys() == _ND_KEYS:
        return _unpack_array(m)
    return m


def decode(data: bytes | bytearray | memoryview) -> Any:
    """The object in msgpack ``data``; array maps become read-only numpy arrays.

    The arrays are views of ``data`` (no copy): ``np.array(a)`` for a writable one.
    Raises :class:`WireError` (category ``"undecodable"``) with a short reason for
    anything that is not one complete msgpack object.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError(f"expected bytes, got {type(data).__name__}", "undecodable")
    if len(data) == 0:
        raise WireError("empty message", "undecodable")
    try:
        return msgpack.unpackb(bytes(data), raw=False, object_hook=_hook,
                               strict_map_key=True, max_array_len=_MAX_LIST,
                               max_map_len=_MAX_MAP)
    except WireError:
        raise
    except msgpack.ExtraData:
        raise WireError("not one msgpack object (trailing bytes)", "undecodable") from None
    except (ValueError, TypeError, msgpack.UnpackException, RecursionError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise WireError(f"not msgpack ({reason})", "undecodable") from None
