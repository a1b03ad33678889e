"""The accuracy-vs-threshold plot, drawn with OpenCV (no plotting library needed)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from crowdtrack.drawing import COLOURS, FONT, GRID, INK, SS, save_png, text, vertical_text

__all__ = ["draw_accuracy_plot", "save_accuracy_plot"]



def _dashed(img, p0, p1, colour, thick, dash=10):
    """A dashed straight line from ``p0`` to ``p1``."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    length = float(np.hypot(*(p1 - p0)))
    n = max(1, int(length // (2 * dash)))
    for k in range(n + 1):
        a = p0 + (p1 - p0) * min(1.0, 2 * k * dash / max(length, 1e-9))
        b = p0 + (p1 - p0) * min(1.0, (2 * k + 1) * dash / max(length, 1e-9))
        cv2.line(img, tuple(a.astype(int)), tuple(b.astype(int)), colour, thick, cv2.LINE_AA)


def draw_accuracy_plot(
    curves: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    *,
    title: str = "Tracking accuracy vs. distance threshold",
    threshold: float | None = None,
    x_max: float = 30.0,
    size: tuple[int, int] = (960, 640),
) -> np.ndarray:
    """Draw accuracy curves: x = threshold T in px (0..``x_max``), y = acc@T (0..1).

    Args:
        curves: legend label -> ``(thresholds_px, accuracy)`` sequences of equal length.
        title: drawn above the plot.
        threshold: if given, a dashed vertical line marks this T and the legend
            gives each curve's value there.
        x_max: right end of the x axis, px.
        size: ``(width, height)`` of the image in pixels.

    Returns:
        ``(height, width, 3)`` uint8 BGR image.
    """
    width, height = size
    W, H = width * SS, height * SS
    img = np.full((H, W, 3), 255, np.uint8)
    left, right, top, bottom = 95 * SS, 30 * SS, 62 * SS, 78 * SS
    x0, x1, y0, y1 = left, W - right, top, H - bottom  # plot area, y0 at the top

    def px(t, a):
        return (
            int(round(x0 + (x1 - x0) * float(t) / x_max)),
            int(round(y1 - (y1 - y0) * float(a))),
        )

    # grid, ticks and tick labels
    x_step = 5 if x_max > 10 else 1
    for t in np.arange(0, x_max + 1e-9, 1.0):
        major = abs(t / x_step - round(t / x_step)) < 1e-9
        col = GRID if major else (242, 242, 242)
        cv2.line(img, px(t, 0), px(t, 1), col, SS, cv2.LINE_AA)
        if major:
            cv2.line(img, px(t, 0), (px(t, 0)[0], y1 + 8 * SS), INK, SS, cv2.LINE_AA)
            text(img, f"{t:g}", (px(t, 0)[0], y1 + 30 * SS), 0.5, anchor="centre")
    for a in np.linspace(0, 1, 11):
        cv2.line(img, px(0, a), px(x_max, a), GRID, SS, cv2.LINE_AA)
        cv2.line(img, (x0 - 8 * SS, px(0, a)[1]), px(0, a), INK, SS, cv2.LINE_AA)
        text(img, f"{a:.1f}", (x0 - 13 * SS, px(0, a)[1] + 6 * SS), 0.5, anchor="right")
    cv2.rectangle(img, (x0, y0), (x1, y1), INK, SS, cv2.LINE_AA)

    # threshold marker
    if threshold is not None and 0 < threshold <= x_max:
        _dashed(img, px(threshold, 0), px(threshold, 1), (120, 120, 120), SS, 6 * SS)
        text(
            img, f"T = {threshold:g} px", (px(threshold, 0)[0] + 6 * SS, y1 - 8 * SS), 0.45,
            (110, 110, 110),
        )

    # curves
    legend = []
    for k, (label, (ts, acc)) in enumerate(curves.items()):
        colour = COLOURS[k % len(COLOURS)]
        ts, acc = np.asarray(ts, float), np.clip(np.asarray(acc, float), 0, 1)
        inside = (ts >= 0) & (ts <= x_max)
        pts = np.array([px(t, a) for t, a in zip(ts[inside], acc[inside], strict=True)], np.int32)
        if pts.size:
            cv2.polylines(img, [pts], False, colour, 2 * SS, cv2.LINE_AA)
            for p in pts:
                cv2.circle(img, tuple(int(v) for v in p), 4 * SS, colour, -1, cv2.LINE_AA)
                cv2.circle(img, tuple(int(v) for v in p), 2 * SS, (255, 255, 255), -1, cv2.LINE_AA)
        entry = label
        if threshold is not None and ts.size:
            at = np.interp(threshold, ts, acc)
            entry = f"{label}  (acc@{threshold:g} = {at:.3f})"
        legend.append((entry, colour))

    # legend, lower right inside the plot area (curves rise to the upper left)
    if legend:
        pad, line_h = 12 * SS, 26 * SS
        widths = [cv2.getTextSize(t, FONT, 0.5 * SS, SS)[0][0] for t, _ in legend]
        box_w = max(widths) + 3 * pad + 30 * SS
        box_h = line_h * len(legend) + pad
        bx1, by1 = x1 - 14 * SS, y1 - 14 * SS
        bx0, by0 = bx1 - box_w, by1 - box_h
        cv2.rectangle(img, (bx0, by0), (bx1, by1), (255, 255, 255), -1)
        cv2.rectangle(img, (bx0, by0), (bx1, by1), (190, 190, 190), SS, cv2.LINE_AA)
        for k, (t, colour) in enumerate(legend):
            yy = by0 + pad + line_h * k + line_h // 2 - 4 * SS
            cv2.line(img, (bx0 + pad, yy), (bx0 + pad + 30 * SS, yy), colour, 2 * SS, cv2.LINE_AA)
            cv2.circle(img, (bx0 + pad + 15 * SS, yy), 4 * SS, colour, -1, cv2.LINE_AA)
            text(img, t, (bx0 + 2 * pad + 30 * SS, yy + 6 * SS), 0.5)

    # title and axis labels
    text(img, title, ((x0 + x1) // 2, 38 * SS), 0.75, thick=2, anchor="centre")
    text(img, "distance threshold T (px)", ((x0 + x1) // 2, H - 22 * SS), 0.55, anchor="centre")
    vertical_text(img, "acc@T (share of seeded ground-truth points)", (26 * SS, (y0 + y1) // 2),
                   0.55)
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)


def save_accuracy_plot(path: str | Path, curves, **kwargs) -> Path:
    """Draw with :func:`draw_accuracy_plot` and write a PNG (or any OpenCV image format).

    Raises:
        InputError: the file cannot be written.
    """
    return save_png(path, draw_accuracy_plot(curves, **kwargs))
