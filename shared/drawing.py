"""Drawing primitives shared by the plots (OpenCV only, no plotting library)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from crowdtrack.errors import InputError

__all__ = ["COLOURS", "FONT", "GRID", "INK", "SS", "save_png", "text", "vertical_text"]

COLOURS = (  # BGR, the usual categorical palette
    (180, 119, 31),
    (14, 127, 255),
    (44, 160, 44),
    (40, 39, 214),
    (189, 103, 148),
    (75, 86, 140),
    (194, 119, 227),
    (127, 127, 127),
)
FONT = cv2.FONT_HERSHEY_SIMPLEX
INK = (40, 40, 40)
GRID = (225, 225, 225)
SS = 2  # drawn at twice the size, then shrunk: smoother lines and text


def text(img, label, org, scale, colour=INK, thick=1, anchor="left"):
    """Put ``label`` with its baseline at ``org``; ``anchor`` left/centre/right."""
    scale, thick = scale * SS, max(1, thick * SS)
    (w, _h), _ = cv2.getTextSize(label, FONT, scale, thick)
    x, y = org
    if anchor == "centre":
        x -= w // 2
    elif anchor == "right":
        x -= w
    cv2.putText(img, label, (int(x), int(y)), FONT, scale, colour, thick, cv2.LINE_AA)
    return w


def vertical_text(img, label, centre, scale):
    """Put ``label`` rotated 90 degrees counter-clockwise, centred at ``centre``."""
    s, thick = scale * SS, SS
    (w, h), base = cv2.getTextSize(label, FONT, s, thick)
    tile = np.full((h + base + 4, w + 4, 3), 255, np.uint8)
    cv2.putText(tile, label, (2, h + 2), FONT, s, INK, thick, cv2.LINE_AA)
    tile = cv2.rotate(tile, cv2.ROTATE_90_COUNTERCLOCKWISE)
    th, tw = tile.shape[:2]
    x0, y0 = max(0, int(centre[0] - tw / 2)), max(0, int(centre[1] - th / 2))
    region = img[y0 : y0 + th, x0 : x0 + tw]
    np.minimum(region, tile[: region.shape[0], : region.shape[1]], out=region)


def save_png(path: str | Path, img: np.ndarray, what: str = "--plot") -> Path:
    """Write ``img`` as a PNG (or any OpenCV image format, by extension).

    Raises:
        InputError: the file cannot be written (``what`` names the argument).
    """
    path = Path(path)
    if path.parent and not path.parent.is_dir():
        raise InputError(f"{what} {path}: folder {path.parent} does not exist")
    params = [cv2.IMWRITE_PNG_COMPRESSION, 9] if path.suffix.lower() == ".png" else []
    try:
        ok = cv2.imwrite(str(path), img, params)
    except cv2.error as exc:
        raise InputError(f"{what} {path}: cannot write the image ({exc.msg})") from None
    if not ok:
        raise InputError(
            f"{what} {path}: cannot write the image (unwritable, or an unknown file "
            "extension: use .png)"
        )
    return path
