"""Line plots for the benchmarks, drawn with OpenCV (no plotting library needed).

:func:`draw_line_plot` draws several named :class:`Series` on linear or
logarithmic axes with a title, axis labels and a legend; :func:`save_png`
writes the image; :func:`side_by_side` joins panels into one image.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from crowdtrack.drawing import COLOURS, FONT, GRID, INK, SS, save_png, text, vertical_text

__all__ = ["Series", "draw_line_plot", "save_png", "side_by_side"]

_MINOR = (242, 242, 242)
_LEGEND_CORNERS = ("upper right", "upper left", "lower right", "lower left")
_LEGEND_PLACES = ("best", *_LEGEND_CORNERS, "none")


@dataclass(frozen=True)
class Series:
    """One named curve.

    Attributes:
        label: legend text.
        x, y: equal-length sequences; NaN points, and points <= 0 on a log
            axis, are left out (the line breaks there).
        colour: index into the palette (default: the series' position).
        dashed: draw a dashed line.
        markers: draw a dot at every point (points only, no line, when ``line``
            is False).
        line: join the points.
    """

    label: str
    x: Sequence[float]
    y: Sequence[float]
    colour: int | None = None
    dashed: bool = False
    markers: bool = False
    line: bool = True


def _dashed_polyline(img, pts, colour, thick, dash):
    """A dashed polyline through ``pts`` (``(k, 2)`` float), the pattern running on."""
    phase = 0.0  # length already drawn in the current on/off period
    for p0, p1 in zip(pts[:-1], pts[1:], strict=True):
        seg = p1 - p0
        length = float(np.hypot(*seg))
        pos = 0.0
        while pos < length:
            step = min(length - pos, dash - (phase % dash))
            on = (phase // dash) % 2 == 0
            if on:
                a = p0 + seg * (pos / length)
                b = p0 + seg * ((pos + step) / length)
                cv2.line(img, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)),
                         colour, thick, cv2.LINE_AA)
            pos += step
            phase = (phase + step) % (2 * dash)


def _nice_step(span: float, target: int = 6) -> float:
    raw = span / max(target, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if raw <= m * mag:
            return m * mag
    return 10.0 * mag


def _label(v: float, log: bool) -> str:
    if v == 0:
        return "0"
    if log and not (1e-3 <= abs(v) < 1e5):
        return f"1e{round(math.log10(abs(v)))}"
    if abs(v) >= 1e5 or abs(v) < 1e-3:
        return f"{v:.0e}"
    return f"{v:g}"


class _Axis:
    """Data-to-pixel mapping of one axis, with its ticks."""

    def __init__(self, lo: float, hi: float, log: bool, p0: int, p1: int) -> None:
        self.log = log
        if log:
            lo, hi = math.log10(lo), math.log10(hi)
        if hi <= lo:
            lo, hi = lo - 0.5, hi + 0.5
        self.lo, self.hi, self.p0, self.p1 = lo, hi, p0, p1

    def to_px(self, v: np.ndarray) -> np.ndarray:
        t = np.log10(v) if self.log else np.asarray(v, float)
        return self.p0 + (self.p1 - self.p0) * (t - self.lo) / (self.hi - self.lo)

    def ticks(self) -> tuple[list[float], list[float]]:
        """``(major, minor)`` tick values inside the axis, data units."""
        if self.log:
            d0, d1 = math.floor(self.lo + 1e-9), math.ceil(self.hi - 1e-9)
            every = max(1, math.ceil((d1 - d0) / 8))
            major = [10.0**d for d in range(d0, d1 + 1) if d % every == 0]
            minor = [m * 10.0**d for d in range(d0 - 1, d1 + 1) for m in range(2, 10)]
            inside = [v for v in major if self.lo - 1e-9 <= math.log10(v) <= self.hi + 1e-9]
            if len(inside) < 3:  # under two decades shown: label 2 and 5 too
                more = [m * 10.0**d for d in range(d0 - 1, d1 + 1) for m in (2, 5)]
                inside += [v for v in more if self.lo - 1e-9 <= math.log10(v) <= self.hi + 1e-9]
            return sorted(inside), [v for v in minor
                                    if self.lo <= math.log10(v) <= self.hi and v not in inside]
        step = _nice_step(self.hi - self.lo)
        first = math.ceil(self.lo / step - 1e-9)
        major = [k * step for k in range(first, int(math.floor(self.hi / step + 1e-9)) + 1)]
        return major, []


def _limits(values: list[np.ndarray], log: bool, lim) -> tuple[float, float]:
    if lim is not None:
        return float(lim[0]), float(lim[1])
    v = np.concatenate(values) if values else np.zeros(0)
    v = v[np.isfinite(v) & ((v > 0) if log else True)]
    if not v.size:
        return (1.0, 10.0) if log else (0.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    if log:  # 4% of the span (at least a tenth of a decade) of room on both sides
        a, b = math.log10(lo), math.log10(hi)
        pad = max(0.04 * (b - a), 0.1) if b > a else 0.5
        return 10.0 ** (a - pad), 10.0 ** (b + pad)
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.5
    return lo - pad, hi + pad


def draw_line_plot(
    series: Sequence[Series],
    *,
    title: str,
    xlabel: str,
    ylabel: str,
    xlog: bool = False,
    ylog: bool = False,
    xlim: tuple[float, float] | None = None,
    ylim: tuple[float, float] | None = None,
    legend: str = "best",
    size: tuple[int, int] = (960, 640),
) -> np.ndarray:
    """Draw ``series`` as lines (and/or dots) on one pair of axes.

    Args:
        series: the curves, drawn in order; the legend lists them in that order.
        title: drawn above the plot.
        xlabel, ylabel: axis labels.
        xlog, ylog: logarithmic axes (decades labelled, minor grid at 2..9).
        xlim, ylim: axis ranges in data units (default: the data's plus a margin).
        legend: ``"best"`` (the corner covering the fewest drawn pixels),
            ``"upper right"``, ``"upper left"``, ``"lower right"``, ``"lower left"``
            or ``"none"``.
        size: ``(width, height)`` of the image, pixels.

    Returns:
        ``(height, width, 3)`` uint8 BGR image.

    Raises:
        ValueError: a series has x and y of different lengths, or ``legend`` is unknown.
    """
    if legend not in _LEGEND_PLACES:
        raise ValueError(f"legend: {legend!r} is not one of {', '.join(_LEGEND_PLACES)}")
    data = []
    for s in series:
        x, y = np.asarray(s.x, float).ravel(), np.asarray(s.y, float).ravel()
        if x.shape != y.shape:
            raise ValueError(f"series {s.label!r}: x has {x.size} points, y has {y.size}")
        ok = np.isfinite(x) & np.isfinite(y)
        if xlog:
            ok &= x > 0
        if ylog:
            ok &= y > 0
        data.append((x, y, ok))
    width, height = size
    W, H = width * SS, height * SS
    img = np.full((H, W, 3), 255, np.uint8)
    left, right, top, bottom = 95 * SS, 30 * SS, 62 * SS, 78 * SS
    x0, x1, y0, y1 = left, W - right, top, H - bottom  # plot area, y0 at the top
    ax = _Axis(*_limits([x[ok] for x, _, ok in data], xlog, xlim), xlog, x0, x1)
    ay = _Axis(*_limits([y[ok] for _, y, ok in data], ylog, ylim), ylog, y1, y0)

    major, minor = ax.ticks()
    for v in minor:
        p = int(round(float(ax.to_px(v))))
        cv2.line(img, (p, y0), (p, y1), _MINOR, SS, cv2.LINE_AA)
    for v in major:
        p = int(round(float(ax.to_px(v))))
        cv2.line(img, (p, y0), (p, y1), GRID, SS, cv2.LINE_AA)
        cv2.line(img, (p, y1), (p, y1 + 8 * SS), INK, SS, cv2.LINE_AA)
        text(img, _label(v, xlog), (p, y1 + 30 * SS), 0.5, anchor="centre")
    major, minor = ay.ticks()
    for v in minor:
        p = int(round(float(ay.to_px(v))))
        cv2.line(img, (x0, p), (x1, p), _MINOR, SS, cv2.LINE_AA)
    for v in major:
        p = int(round(float(ay.to_px(v))))
        cv2.line(img, (x0, p), (x1, p), GRID, SS, cv2.LINE_AA)
        cv2.line(img, (x0 - 8 * SS, p), (x0, p), INK, SS, cv2.LINE_AA)
        text(img, _label(v, ylog), (x0 - 13 * SS, p + 6 * SS), 0.5, anchor="right")

    plot = np.full_like(img, 255)  # curves on their own layer, clipped to the plot area
    mask = np.zeros(img.shape[:2], bool)
    legend_rows = []
    for k, (s, (x, y, ok)) in enumerate(zip(series, data, strict=True)):
        colour = COLOURS[(k if s.colour is None else s.colour) % len(COLOURS)]
        px = np.stack([ax.to_px(np.where(ok, x, 1.0)), ay.to_px(np.where(ok, y, 1.0))], axis=1)
        # runs of consecutive valid points
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            pts = px[a:b]
            if s.line and len(pts) > 1:
                if s.dashed:
                    _dashed_polyline(plot, pts, colour, 2 * SS, 9 * SS)
                else:
                    cv2.polylines(plot, [np.round(pts).astype(np.int32)], False, colour, 2 * SS,
                                  cv2.LINE_AA)
            if s.markers or len(pts) == 1:
                for p in np.round(pts).astype(int):
                    cv2.circle(plot, (int(p[0]), int(p[1])), 4 * SS, colour, -1, cv2.LINE_AA)
        legend_rows.append((s.label, colour, s))
    mask[y0:y1, x0:x1] = True
    drawn = mask & np.any(plot != 255, axis=2)
    img[drawn] = plot[drawn]
    cv2.rectangle(img, (x0, y0), (x1, y1), INK, SS, cv2.LINE_AA)

    if legend != "none" and legend_rows:
        pad, line_h = 12 * SS, 24 * SS
        widths = [cv2.getTextSize(t, FONT, 0.48 * SS, SS)[0][0] for t, _, _ in legend_rows]
        box_w = max(widths) + 3 * pad + 30 * SS
        box_h = line_h * len(legend_rows) + pad

        def corner(place):
            right_side, upper = place.endswith("right"), place.startswith("upper")
            bx0 = x1 - 14 * SS - box_w if right_side else x0 + 14 * SS
            by0 = y0 + 14 * SS if upper else y1 - 14 * SS - box_h
            return bx0, by0

        if legend == "best":  # fewest curve pixels under the box; ties go to the first
            legend = min(_LEGEND_CORNERS, key=lambda pl: int(np.count_nonzero(
                drawn[corner(pl)[1]:corner(pl)[1] + box_h, corner(pl)[0]:corner(pl)[0] + box_w])))
        bx0, by0 = corner(legend)
        bx1, by1 = bx0 + box_w, by0 + box_h
        cv2.rectangle(img, (bx0, by0), (bx1, by1), (255, 255, 255), -1)
        cv2.rectangle(img, (bx0, by0), (bx1, by1), (190, 190, 190), SS, cv2.LINE_AA)
        for k, (t, colour, s) in enumerate(legend_rows):
            yy = by0 + pad + line_h * k + line_h // 2 - 4 * SS
            a = np.array([[bx0 + pad, yy], [bx0 + pad + 30 * SS, yy]], float)
            if s.line and s.dashed:
                _dashed_polyline(img, a, colour, 2 * SS, 6 * SS)
            elif s.line:
                cv2.line(img, (bx0 + pad, yy), (bx0 + pad + 30 * SS, yy), colour, 2 * SS,
                         cv2.LINE_AA)
            if s.markers or not s.line:
                cv2.circle(img, (bx0 + pad + 15 * SS, yy), 4 * SS, colour, -1, cv2.LINE_AA)
            text(img, t, (bx0 + 2 * pad + 30 * SS, yy + 6 * SS), 0.48)

    text(img, title, ((x0 + x1) // 2, 38 * SS), 0.7, thick=2, anchor="centre")
    text(img, xlabel, ((x0 + x1) // 2, H - 22 * SS), 0.55, anchor="centre")
    vertical_text(img, ylabel, (26 * SS, (y0 + y1) // 2), 0.55)
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)


def side_by_side(images: Sequence[np.ndarray]) -> np.ndarray:
    """Join images of equal height left to right (``(H, sum W, 3)`` uint8)."""
    return np.concatenate(list(images), axis=1)
