"""Readers and writers of crowdtrack's file formats (SPEC section 4).

The names below are loaded on first use (they need numpy), so that importing
:mod:`crowdtrack.io.video` does not load the tables.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from crowdtrack.io.tables import (
        GroundTruth,
        Seeds,
        Tracks,
        read_ground_truth,
        read_seeds,
        read_tracks,
        write_ground_truth,
        write_seeds,
        write_tracks,
    )

__all__ = [
    "GroundTruth",
    "Seeds",
    "Tracks",
    "read_ground_truth",
    "read_seeds",
    "read_tracks",
    "write_ground_truth",
    "write_seeds",
    "write_tracks",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        value = getattr(importlib.import_module("crowdtrack.io.tables"), name)
    elif name == "tables":  # the package imported it eagerly before
        value = importlib.import_module("crowdtrack.io.tables")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__, "tables"})
