"""Small numeric helpers shared by the tracking library and the solver."""

from __future__ import annotations

import numpy as np

__all__ = ["clamp"]


def clamp(a, lo, hi) -> np.ndarray:
    """``np.clip(a, lo, hi)``, element for element (``min(max(a, lo), hi)``; NaN stays NaN;
    ``lo`` and ``hi`` broadcast), in two ufunc calls: np.clip's own Python-level checks
    cost more than the work on the search's small arrays."""
    return np.minimum(np.maximum(a, lo), hi)
