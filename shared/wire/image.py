"""Pixel encodings of a :class:`~crowdtrack.wire.messages.Frame`'s image.

=========  ========  ===========================================================
encoding   lossless  ``image`` on the wire
=========  ========  ===========================================================
``raw``    yes       the ``(h, w, 3)`` uint8 BGR array (an array map, codec.py)
``zlib``   yes       bin: ``zlib.compress`` of those C-order bytes
``png``    yes       bin: a PNG file (``cv2.imencode``), 3-channel BGR
``jpeg``   no        bin: a JPEG file (``cv2.imencode``); lossy, for viewers only
=========  ========  ===========================================================

The tracker must see exactly the pixels ``crowdtrack track`` decodes, so the
services use lossless encodings only; docs/PROTOCOL.md has the measurements that
chose the default.
"""

from __future__ import annotations

import zlib

import numpy as np

from crowdtrack.encodings import ENCODINGS
from crowdtrack.wire.codec import WireError

__all__ = ["ENCODINGS", "LOSSLESS", "decode_image", "default_level", "encode_image"]

LOSSLESS = frozenset({"raw", "zlib", "png"})
_LEVELS = {"zlib": (1, 0, 9), "png": (1, 0, 9), "jpeg": (95, 0, 100)}  # default, min, max


def default_level(encoding: str) -> int | None:
    """The level used when none is given: zlib/PNG compression level, JPEG quality."""
    return _LEVELS[encoding][0] if encoding in _LEVELS else None


def _check_level(encoding: str, level: int | None) -> int | None:
    if encoding not in _LEVELS:
        return None
    default, lo, hi = _LEVELS[encoding]
    if level is None:
        return default
    if not lo <= level <= hi:
        raise ValueError(f"{encoding} level {level} is outside {lo}..{hi}")
    return level


def encode_image(image: np.ndarray, encoding: str = "raw",
                 level: int | None = None) -> np.ndarray | bytes:
    """``image`` (``(h, w, 3)`` uint8 BGR) in ``encoding``: the array itself for ``raw``,
    else the compressed bytes. ``level``: zlib/PNG compression level 0..9, JPEG
    quality 0..100 (None: :func:`default_level`)."""
    if encoding not in ENCODINGS:
        raise ValueError(f"unknown image encoding {encoding!r}; choose from "
                         f"{', '.join(ENCODINGS)}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (h, w, 3) uint8 image, got {image.shape} {image.dtype}")
    level = _check_level(encoding, level)
    image = np.ascontiguousarray(image)
    if encoding == "raw":
        return image
    if encoding == "zlib":
        return zlib.compress(image, level)
    import cv2

    if encoding == "png":
        ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, level])
    else:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, level])
    if not ok:
        raise ValueError(f"OpenCV could not encode a {image.shape} image as {encoding}")
    return buf.tobytes()


def decode_image(payload: np.ndarray | bytes, encoding: str, size: tuple[int, int]) -> np.ndarray:
    """The ``(h, w, 3)`` uint8 BGR pixels of ``payload``; ``size`` = ``(w, h)`` expected.

    Raises :class:`WireError` when the payload does not decode to that size.
    """
    w, h = size
    if encoding == "raw":
        img = payload
    elif encoding == "zlib":
        try:
            raw = zlib.decompress(payload)
        except zlib.error as exc:
            raise WireError(f"frame image: corrupt zlib data ({exc})") from None
        if len(raw) != w * h * 3:
            raise WireError(f"frame image: zlib data holds {len(raw)} bytes, a {w}x{h} BGR "
                            f"image needs {w * h * 3}")
        img = np.frombuffer(raw, np.uint8).reshape(h, w, 3)
    elif encoding in ("png", "jpeg"):
        import cv2

        img = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise WireError(f"frame image: not a decodable {encoding} image")
    else:
        raise WireError(f"frame image: unknown encoding {encoding!r} (known: "
                        f"{', '.join(ENCODINGS)})")
    if not isinstance(img, np.ndarray) or img.shape != (h, w, 3) or img.dtype != np.uint8:
        shape = getattr(img, "shape", None)
        raise WireError(f"frame image: decodes to {shape}, the message says {w}x{h} BGR")
    return img
