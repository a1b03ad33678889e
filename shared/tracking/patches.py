"""Per-frame colour features and batched square patches around many targets.

The tracker computes :func:`features` once per frame for the whole image, then
cuts one ``window x window`` patch per target with :func:`extract_patches` — a
single fancy-index gather over all targets, no loop. :func:`fft_size` picks a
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

__all__ = ["CHANNELS", "CHROMA_GAIN", "GRAD_GAIN", "extract_patches", "features", "fft_size"]

#: Channels of :func:`features`: CIE Lab lightness and the two chroma axes (weighted
#: up by :data:`CHROMA_GAIN`), plus the grey gradient magnitude if asked for.
CHANNELS = ("L", "a", "b", "grad")

#: Chroma gain: a and b are ``(v - 128) / 255 * CHROMA_GAIN`` in 8-bit OpenCV Lab
#: units. Clothes span only about a third of the a/b range, so without a gain colour
#: weighs far less than lightness in the kernel distance; measured on generated
#: look-alike crowds, gain 3 halves the confusions with neighbours of gain 1 (at
#: the KCF default kernel width) while keeping the values within about [-0.5, 0.5].
CHROMA_GAIN = 3.0

#: Gradient gain: the grey gradient magnitude, in grey levels (0..1) per pixel, is
#: multiplied by this and centred at the frame's mean.
GRAD_GAIN = 0.5


def features(frame_bgr: np.ndarray, *, gradient: bool = False) -> np.ndarray:
    """Multi-channel colour features of a whole frame, computed once per frame.

    Channels (see :data:`CHANNELS`), each about [-0.5, 0.5] on typical content:
    Lab lightness ``L/255 - 0.5``; chroma ``(a - 128) / 255 * CHROMA_GAIN`` and the
    same for b (8-bit OpenCV Lab); with ``gradient``, the grey Scharr gradient
    magnitude times :data:`GRAD_GAIN` minus its frame mean.

    Measured on generated look-alike crowds (model of a target applied at its 3
    nearest neighbours, KCF sigma 0.05): a wrong neighbour outscores the target in
    2.2% / 1.3% / 2.1% of pairs with grey, 1.0% / 0.7% / 0.8% with this Lab
    (concourse / stadium / grand-central); the gradient channel adds about 0.4 pt
    of peaks within 1 px for a third more FFT work, so it is off by default.

    Args:
        frame_bgr: ``(H, W, 3)`` uint8 BGR frame as decoded by OpenCV, or float
            in [0, 1].
        gradient: add the gradient-magnitude channel (C = 4 instead of 3).

    Returns:
        ``(H, W, C)`` float32 C-contiguous features, C = 3 (or 4 with ``gradient``).
    """
    frame = np.asarray(frame_bgr)
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"features: expected an (H, W, 3) BGR frame, got shape {frame.shape}")
    if frame.dtype != np.uint8:
        frame = np.clip(np.rint(frame.astype(np.float32) * 255.0), 0, 255).astype(np.uint8)
    lab = cv2.cvtColor(frame, cv2.COLOR_BGR2LAB)
    h, w = frame.shape[:2]
    out = np.empty((h, w, 4 if gradient else 3), np.float32)
    g = CHROMA_GAIN / 255.0
    scale = np.array([1.0 / 255.0, g, g], np.float32)
    offset = np.array([0.5, 128.0 * g, 128.0 * g], np.float32)
    np.multiply(lab, scale, out=out[..., :3])
    out[..., :3] -= offset
    if gradient:
        grey = lab[..., 0].astype(np.float32) * np.float32(1.0 / 255.0)
        gx = cv2.Scharr(grey, cv2.CV_32F, 1, 0, borderType=cv2.BORDER_REPLICATE)
        gy = cv2.Scharr(grey, cv2.CV_32F, 0, 1, borderType=cv2.BORDER_REPLICATE)
        # Scharr weights sum to 16 over a 2-px difference: /8 gives grey levels per pixel
        mag = cv2.magnitude(gx, gy) * np.float32(GRAD_GAIN / 8.0)
        out[..., 3] = mag - mag.mean()
    return out


def extract_patches(image: np.ndarray, centres: np.ndarray, window: int) -> np.ndarray:
    """Square patches around many centres in one gather.

    Args:
        image: ``(H, W, C)`` or ``(H, W)`` array (features, any dtype; float32 expected).
        centres: ``(N, 2)`` centres ``(x, y)`` in pixels (float; rounded to the nearest
            pixel, halves up).
        window: patch side ``W`` in pixels, >= 1.

    Returns:
        ``(N, W, W, C)`` float32 patches (``C = 1`` for a 2-D image); patch pixel
        ``(W // 2, W // 2)`` is the image pixel at the rounded centre; pixels beyond
        the image repeat the border.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3:
        raise ValueError(f"extract_patches: image should be (H, W) or (H, W, C), got {img.shape}")
    window = int(window)
    if window < 1:
        raise ValueError(f"extract_patches: window must be >= 1, got {window}")
    c = np.asarray(centres, np.float64).reshape(-1, 2)
    if not np.isfinite(c).all():
        raise ValueError("extract_patches: centres contain NaN or infinity")
    h, w = img.shape[:2]
    # clip far-away centres first so the int64 indices cannot overflow
    cx = np.floor(np.clip(c[:, 0], -window, w + window) + 0.5).astype(np.intp)
    cy = np.floor(np.clip(c[:, 1], -window, h + window) + 0.5).astype(np.intp)
    off = np.arange(window, dtype=np.intp) - window // 2
    rows = np.clip(cy[:, None] + off, 0, h - 1)  # (N, W)
    cols = np.clip(cx[:, None] + off, 0, w - 1)  # (N, W)
    flat = (rows[:, :, None] * w + cols[:, None, :]).reshape(-1)  # (N*W*W,)
    pixels = img.reshape(h * w, img.shape[2])
    out = pixels.take(flat, axis=0)
    return out.reshape(c.shape[0], window, window, img.shape[2]).astype(np.float32, copy=False)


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
