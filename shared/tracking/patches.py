"""Per-frame colour features and batched square patches around many targets.

The tracker computes :func:`features` once per frame for the whole image, then
cuts one ``window x window`` patch per target with :func:`extract_patches` — a
vectorised gather over all targets, no loop. :func:`fft_size` picks a
window that the FFTs of :mod:`crowdtrack.tracking.appearance` transform fast.

Conventions: centres are ``(x, y)`` pixels, x right and y down, pixel ``(r, c)``
has its centre at ``x = c, y = r``. Patch pixel ``(window // 2, window // 2)`` is
the image pixel nearest the centre (halves round up). Pixels outside the image
replicate the nearest border pixel.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.lib.stride_tricks import as_strided

from crowdtrack.numeric import clamp

__all__ = [
    "CHROMA_GAIN",
    "as_uint8",
    "Cut",
    "GRAD_GAIN",
    "extract_patches",
    "feature_channels",
    "features",
    "fft_size",
    "scaled_patches",
    "whole_centres",
]

#: Chroma gain: the chroma channels are ``(a - 128) / 255 * CHROMA_GAIN`` and the same
#: for b, in 8-bit OpenCV Lab units. Clothes span only about a third of the chroma
#: range, so at gain 1 colour weighs far less than lightness in the kernel
#: distance; gain 3 keeps values within about [-0.5, 0.5].
CHROMA_GAIN = 3.0

#: Gradient gain: the grey gradient magnitude, in grey levels (0..1) per pixel, is
#: multiplied by this and centred at the frame's mean.
GRAD_GAIN = 0.5

# 8-bit Lab value -> feature, per channel: (1, 256, 3) float32 table for cv2.LUT
_LAB_LUT = np.stack([
    np.arange(256) / 255.0 - 0.5,
    (np.arange(256) - 128.0) * (CHROMA_GAIN / 255.0),
    (np.arange(256) - 128.0) * (CHROMA_GAIN / 255.0),
], axis=-1).astype(np.float32)[None]


def feature_channels(gradient: bool = False) -> tuple[str, ...]:
    """Names of the channels :func:`features` returns, in order."""
    return ("L", "a", "b") + (("grad",) if gradient else ())


def as_uint8(frame: np.ndarray) -> np.ndarray:
    """``frame`` as uint8: itself if it is, else float in [0, 1] scaled, rounded, clipped."""
    if frame.dtype == np.uint8:
        return frame
    return np.clip(np.rint(frame.astype(np.float32) * 255.0), 0, 255).astype(np.uint8)


def features(frame_bgr: np.ndarray, *, gradient: bool = False) -> np.ndarray:
    """Multi-channel colour features of a whole frame, computed once per frame.

    Channels (:func:`feature_channels`), each about [-0.5, 0.5] on typical content:
    Lab lightness ``L/255 - 0.5`` and chroma ``(a - 128) / 255 * CHROMA_GAIN``,
    likewise b (8-bit OpenCV Lab, one ``cvtColor`` and one table look-up: about
    6 ms for a 1080p frame on two free cores, 13 ms on one); with ``gradient``, a
    fourth channel, the grey Scharr gradient magnitude times :data:`GRAD_GAIN` minus
    its frame mean (about 30 ms more per 1080p frame).

    Measured on generated look-alike crowds (a target's KCF model applied at its 3
    nearest neighbours one and four frames later; concourse / stadium /
    grand-central): a neighbour outscores the target in 2.2 / 1.3 / 2.1 % of pairs
    with grey, 1.0 / 0.7 / 1.0 % with BGR, 2.8 / 1.8 / 2.0 % with Lab at gain 1,
    1.0 / 0.7 / 0.8 % with Lab at gain 3 (and up to 0.7 pt more peaks within 1 px
    than BGR). The gradient channel adds about 0.4 pt of peaks within 1 px for a
    third more FFT work. End to end (the tracker's defaults; acc@15 on ``crossing``
    200 frames, 508 targets / ``marathon`` 150 frames, 381 targets): grey 0.984 /
    0.982, BGR 0.991 / 0.990, Lab gain 1 0.989 / 0.989, Lab gain 3 0.997 / 0.995,
    Lab gain 3 + gradient 0.990 / -. Hence Lab, gain 3, no gradient by default.

    Args:
        frame_bgr: ``(H, W, 3)`` uint8 BGR frame as decoded by OpenCV, or float
            in [0, 1].
        gradient: add the gradient-magnitude channel (C = 4 instead of 3).

    Returns:
        ``(H, W, C)`` float32 C-contiguous features, C = 3 (4 with ``gradient``).
    """
    frame = np.asarray(frame_bgr)
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"features: expected an (H, W, 3) BGR frame, got shape {frame.shape}")
    frame = as_uint8(frame)
    colour = cv2.LUT(cv2.cvtColor(frame, cv2.COLOR_BGR2LAB), _LAB_LUT)  # (H, W, 3) float32
    if not gradient:
        return colour
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.float32)
    gx = cv2.Scharr(grey, cv2.CV_32F, 1, 0, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Scharr(grey, cv2.CV_32F, 0, 1, borderType=cv2.BORDER_REPLICATE)
    # Scharr weights sum to 16 over a 2-px difference: /8 gives levels per pixel
    mag = cv2.magnitude(gx, gy) * np.float32(GRAD_GAIN / 8.0 / 255.0)
    mag -= mag.mean()
    return cv2.merge([colour, mag])


def whole_centres(c: np.ndarray, window: int, width: int, height: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The whole pixels ``(x, y)`` nearest to the centres ``c`` ``(N, 2)`` px, as float64
    ``(N,)`` each, first kept within ``window`` px of the ``width`` x ``height`` image (a
    window farther out would read only its border, and its indices cannot overflow)."""
    cx = np.floor(clamp(c[:, 0], -window, width + window) + 0.5)
    cy = np.floor(clamp(c[:, 1], -window, height + window) + 0.5)
    return cx, cy


def extract_patches(image: np.ndarray, centres: np.ndarray, window: int) -> np.ndarray:
    """Square patches around many centres, gathered at once (no loop over centres).

    Args:
        image: ``(H, W, C)`` or ``(H, W)`` array (features, float32 expected).
        centres: ``(N, 2)`` centres ``(x, y)`` in pixels (float; rounded to the nearest
            pixel, halves up).
        window: patch side ``W`` in pixels, >= 1.

    Returns:
        ``(N, W, W, C)`` float32 patches (``C = 1`` for a 2-D image); patch pixel
        ``(W // 2, W // 2)`` is the image pixel at the rounded centre; pixels beyond
        the image repeat the border.

    Patches whose columns lie inside the image (nearly all) are gathered as whole
    patch rows from a strided view of the image, three to four times faster than
    a per-pixel gather; the others, per pixel with clipped indices.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3:
        raise ValueError(f"extract_patches: image should be (H, W) or (H, W, C), got {img.shape}")
    img = np.ascontiguousarray(img, dtype=np.float32)
    window = int(window)
    if window < 1:
        raise ValueError(f"extract_patches: window must be >= 1, got {window}")
    c = np.asarray(centres, np.float64).reshape(-1, 2)
    if not np.isfinite(c).all():
        raise ValueError("extract_patches: centres contain NaN or infinity")
    h, w, ch = img.shape
    n = c.shape[0]
    cx, cy = (v.astype(np.intp) for v in whole_centres(c, window, w, h))
    half = window // 2
    rows = clamp(cy[:, None] + (np.arange(window, dtype=np.intp) - half), 0, h - 1)  # (N, W)
    left = cx - half
    inside = (left >= 0) & (left + window <= w)
    out = np.empty((n, window, window, ch), np.float32)
    if inside.any():
        # view (H, w - W + 1, W * C): element [r, c0] is image row r, columns c0..c0+W-1
        segs = as_strided(img, shape=(h, w - window + 1, window * ch),
                          strides=(img.strides[0], img.strides[1], img.strides[2]),
                          writeable=False)
        k = inside.nonzero()[0] if not inside.all() else slice(None)
        got = segs[rows[k], left[k, None]]  # (n_in, W, W*C)
        out[k] = got.reshape(-1, window, window, ch)
    if not inside.all():
        k = (~inside).nonzero()[0]
        cols = clamp(cx[k, None] + (np.arange(window, dtype=np.intp) - half), 0, w - 1)
        flat = (rows[k, :, None] * w + cols[:, None, :]).reshape(-1)
        out[k] = img.reshape(h * w, ch).take(flat, axis=0).reshape(-1, window, window, ch)
    return out


class Cut:
    """Patches cut on demand: ``Cut(image, centres, window)[rows]`` is
    ``extract_patches(image, centres[rows], window)``. The appearance models take it
    wherever they take a ``(N, W, W, C)`` patch array and cut chunk by chunk, so the
    patches of thousands of targets (64 MB at 2,500 targets of W = 40, C = 4) never
    exist at once and each chunk is still in cache when its FFTs run.

    ``step`` ``(N,)``: each target's window at its own scale, ``step`` image px per
    window px (:func:`scaled_patches`); None (default): every window at 1 px.
    """

    def __init__(self, image: np.ndarray, centres: np.ndarray, window: int,
                 step: np.ndarray | None = None) -> None:
        img = np.asarray(image)
        self.image = np.ascontiguousarray(img[:, :, None] if img.ndim == 2 else img,
                                          dtype=np.float32)
        self.centres = np.asarray(centres, np.float64).reshape(-1, 2)
        if not np.isfinite(self.centres).all():
            raise ValueError("Cut: centres contain NaN or infinity")
        self.window = int(window)
        self.step = None if step is None else np.asarray(step, np.float64).reshape(-1)
        if self.step is not None and self.step.shape != (len(self.centres),):
            raise ValueError(f"Cut: step has shape {self.step.shape}, expected "
                             f"({len(self.centres)},)")
        self._half: np.ndarray | None = None  # the image at half resolution, when needed

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """``(N, W, W, C)`` of the patches it stands for."""
        return (len(self.centres), self.window, self.window, self.image.shape[2])

    def __len__(self) -> int:
        return len(self.centres)

    def __getitem__(self, rows) -> np.ndarray:
        if self.step is None:
            return extract_patches(self.image, self.centres[rows], self.window)
        step = self.step[rows]
        if self._half is None and (step >= 2.0).any():
            self._half = _pyr_down(self.image)
        return scaled_patches(self.image, self.centres[rows], self.window, step,
                              half=self._half)


def _pyr_down(image: np.ndarray) -> np.ndarray:
    """``(H/2, W/2, C)`` float32: ``image`` blurred and halved (one Gaussian pyramid level)."""
    out = cv2.pyrDown(image) if image.shape[2] <= 4 else np.stack(
        [cv2.pyrDown(image[:, :, k]) for k in range(image.shape[2])], axis=-1)
    return np.ascontiguousarray(out.reshape(out.shape[0], out.shape[1], image.shape[2]))


def scaled_patches(image: np.ndarray, centres: np.ndarray, window: int, step: np.ndarray,
                   *, half: np.ndarray | None = None) -> np.ndarray:
    """Square patches around many centres, each at its own scale (one ``cv2.remap``).

    Patch pixel ``(r, c)`` of target i is the image, bilinearly interpolated, at the
    rounded centre (as :func:`extract_patches` rounds it) plus ``(c - W // 2, r - W // 2)
    x step[i]`` px; at ``step`` 1 that is the image pixel itself, bit for bit what
    :func:`extract_patches` cuts. Windows with ``step >= 2`` are sampled from ``half``
    (the image one pyramid level down, :func:`cv2.pyrDown`), so shrinking does not alias.
    Pixels beyond the image repeat the border.

    Args:
        image: ``(H, W, C)`` float32 features, C <= 4 per remap (more are split).
        centres: ``(N, 2)`` centres ``(x, y)``, px.
        window: patch side W, px.
        step: ``(N,)`` image px per patch px, > 0.
        half: the half-resolution image (computed here when needed and not given).

    Returns:
        ``(N, W, W, C)`` float32.
    """
    img = image if image.ndim == 3 else image[:, :, None]
    c = np.asarray(centres, np.float64).reshape(-1, 2)
    step = np.asarray(step, np.float64).reshape(-1)
    n, ch, h, w = len(c), img.shape[2], img.shape[0], img.shape[1]
    cx, cy = whole_centres(c, window, w, h)
    grid = np.arange(window, dtype=np.float64) - window // 2
    # Each sample's offset from its (whole-pixel) centre on a grid of 1/512 px: the
    # coordinates are then exact in float32 wherever remap accepts an image (< 32767 px),
    # so a crop of the image, whose coordinates differ by a whole (even) number of px,
    # is sampled at the very same fractions, bit for bit (OpenCV 5 interpolates with the
    # float fractions themselves, OpenCV 4 with 1/32 steps of them).
    offsets = np.round(step[:, None] * grid[None, :] * _FRACTIONS) / _FRACTIONS  # (N, W)
    out = np.empty((n, window, window, ch), np.float32)
    low = step >= 2.0
    for pick, src, k in ((~low, img, 1.0), (low, half, 0.5)):
        if not pick.any():
            continue
        if src is None:
            src = _pyr_down(img)
        # remap wants fewer than SHRT_MAX rows of coordinates: a block of windows at a time
        picked, block = pick.nonzero()[0], _remap_windows(window)
        for b in range(0, len(picked), block):
            i = picked[b:b + block]
            # pyrDown's pixel j is the full image's 2j: a point x is at x / 2 there
            sx = (cx[i, None] + offsets[i]) * k  # (n, W) column coordinates
            sy = (cy[i, None] + offsets[i]) * k  # (n, W) row coordinates
            mx = np.broadcast_to(sx[:, None, :], (len(i), window, window)).reshape(-1, window)
            my = np.broadcast_to(sy[:, :, None], (len(i), window, window)).reshape(-1, window)
            mx, my = mx.astype(np.float32), my.astype(np.float32)
            for c0 in range(0, ch, 4):
                part = np.ascontiguousarray(src[:, :, c0:c0 + 4])
                got = cv2.remap(part, mx, my, cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
                out[i, :, :, c0:c0 + 4] = got.reshape(len(i), window, window, -1)
    return out


_FRACTIONS = 512.0  # sample offsets are multiples of 1 / _FRACTIONS px


def _remap_windows(window: int) -> int:
    """How many windows of ``window`` rows one ``cv2.remap`` call takes (< SHRT_MAX rows)."""
    return max(1, 32766 // window)


def _is_fast(n: int) -> bool:
    for p in (2, 3, 5):
        while n % p == 0:
            n //= p
    return n == 1


def fft_size(target_size: float, padding: float) -> int:
    """An even FFT-friendly window side for a target and its context.

    Args:
        target_size: target size in pixels, > 0.
        padding: context around the target, in target sizes, >= 0.

    Returns:
        The smallest even integer ``>= (1 + padding) * target_size`` whose only prime
        factors are 2, 3 and 5 (e.g. 16 px with padding 1.5 -> 40).
    """
    if not (math.isfinite(target_size) and target_size > 0):
        raise ValueError(f"fft_size: target_size must be a positive number, got {target_size}")
    if not (math.isfinite(padding) and padding >= 0):
        raise ValueError(f"fft_size: padding must be >= 0, got {padding}")
    n = max(2, math.ceil((1.0 + padding) * target_size - 1e-9))
    n += n % 2
    while not _is_fast(n):
        n += 2
    return n
