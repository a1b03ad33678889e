"""The names of a frame's pixel encodings on the wire, importable without numpy.

:mod:`crowdtrack.wire.image` implements them (and re-exports :data:`ENCODINGS`);
command-line parsers import the names from here, since importing anything in
``crowdtrack.wire`` loads msgpack and numpy.
"""

from __future__ import annotations

__all__ = ["ENCODINGS"]

#: Every encoding, lossless first (docs/PROTOCOL.md).
ENCODINGS = ("raw", "zlib", "png", "jpeg")
