"""Readers and writers of crowdtrack's file formats (SPEC section 4)."""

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
