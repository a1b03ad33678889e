"""What the seeds say about the camera: whether it looks down on the crowd or at a slant.

Seen from above, people are about one size everywhere. Seen at a slant, nearer people,
lower in the image, are larger: their sizes grow down the image. There the tracked head
has the person's own shoulders below it and the people behind above it, so the filter
window is better centred a little below the head (``appearance.anchor``; docs/TRACKER.md,
"Session 7"). Measured on the seeds of every scene family and of PETS 2009, the size
gradient (:func:`size_gradient`) is 0.72 to 1.67 at a slant and within +-0.03 from above.
"""

from __future__ import annotations

import numpy as np

from crowdtrack.tracking.config import TrackerConfig

__all__ = ["AUTO_ANCHOR", "OBLIQUE_GRADIENT", "TALL_BOXES", "size_gradient", "window_anchor"]

#: The anchor ``"auto"`` chooses at a slant, in target sizes (slant-concourse: 0.2 and 0.3
#: gave acc@15 0.915, 0.4 gave 0.907).
AUTO_ANCHOR = 0.3

#: A size gradient above this means a camera at a slant.
OBLIQUE_GRADIENT = 0.3

#: Boxes whose median height over width is above this are bodies, whose centre is the
#: person's middle: no anchor for them (PETS body boxes: 2.4).
TALL_BOXES = 1.5


def size_gradient(xy: np.ndarray, wh: np.ndarray, height: float) -> float:
    """How much targets' sizes grow from the image's top row to its bottom row, over the
    median size: the least-squares slope of size (the box's mean side) against y, times
    ``height``, over the median size. 0 for fewer than two targets or one row.

    Args:
        xy: ``(N, 2)`` positions, px.
        wh: ``(N, 2)`` box sizes, px.
        height: the image height, px.
    """
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    size = np.asarray(wh, np.float64).reshape(-1, 2).mean(axis=1)
    y = xy[:, 1]
    if len(y) < 2 or np.ptp(y) <= 0 or not np.median(size) > 0:
        return 0.0
    slope = np.polyfit(y, size, 1)[0]
    return float(slope * height / np.median(size))


def window_anchor(config: TrackerConfig, xy: np.ndarray, wh: np.ndarray,
                  height: float) -> float:
    """``appearance.anchor`` as a number of target sizes: the configured one, or for
    ``"auto"`` :data:`AUTO_ANCHOR` when the targets at ``xy`` ``(N, 2)`` with boxes ``wh``
    ``(N, 2)`` in an image ``height`` px high look seen at a slant (size gradient above
    :data:`OBLIQUE_GRADIENT`, boxes not tall), else 0."""
    a = config.appearance.anchor
    if a != "auto":
        return float(a)
    wh = np.asarray(wh, np.float64).reshape(-1, 2)
    tall = len(wh) and np.median(wh[:, 1] / np.maximum(wh[:, 0], 1e-9)) > TALL_BOXES
    oblique = size_gradient(xy, wh, height) > OBLIQUE_GRADIENT
    return AUTO_ANCHOR if oblique and not tall else 0.0
