"""This machine's FFT throughput on batches shaped like the tracker's (``bench speed --fft-floor``).

The KCF appearance model transforms every target's search window each frame with
``scipy.fft.rfft2`` / ``irfft2`` over the last two axes of float32 batches:
``(B, 3, W, W)`` for the three feature channels, ``(B, W, W)`` for the kernel and
the response. :func:`fft_floor` times exactly these calls, for whole frames of
targets (``B = 1000``) and for the cache-sized chunks the model works in
(``B = 64``), with ``workers=1`` and ``workers=2``, and reports

- ``us_per_transform``: microseconds per 2-D transform (the batch's time over
  ``B x channels``), the best of ``repeats`` timings, each of as many calls as fill
  ``min_seconds``;
- ``gflops``: ``2.5 N log2(N)`` real floating-point operations per real N-point
  transform (``N = W x W``; the usual count for a real FFT, half the complex
  ``5 N log2 N``) over that time, 10^9 per second.

It is a floor in the sense of "no FFT-bound stage of the tracker can be cheaper per
target than this" on the same machine; the rows are plain dicts (JSON-ready) so
other benchmarks can reuse them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

__all__ = ["DEFAULT", "QUICK", "TABLE_HEADERS", "fft_floor", "flops_per_transform", "table_rows"]

#: Full measurement: windows (px), batches (targets), scipy.fft workers, seconds per timing.
DEFAULT = {"windows": (24, 32), "batches": (1000, 64), "workers": (1, 2), "min_seconds": 0.2,
           "repeats": 3}
#: Tests: small batches, short timings (the numbers mean little).
QUICK = {"windows": (24, 32), "batches": (16, 4), "workers": (1, 2), "min_seconds": 0.005,
         "repeats": 1}
_SHAPES = {"(B, 3, W, W)": 3, "(B, W, W)": 1}  # label -> channels per target
TABLE_HEADERS = ["transform", "shape", "W", "B", "workers", "us/transform", "GFLOP/s"]


def flops_per_transform(window: int) -> float:
    """Real flops of one real 2-D FFT of ``window x window`` points: ``2.5 N log2 N``."""
    n = window * window
    return 2.5 * n * math.log2(n)


def _best_seconds(call, min_seconds: float, repeats: int) -> float:
    """Best over ``repeats`` of the mean wall seconds per ``call()``, each timing
    repeating the call until ``min_seconds`` have passed (at least once)."""
    best = math.inf
    for _ in range(max(1, repeats)):
        n, t0 = 0, time.perf_counter()
        while True:
            call()
            n += 1
            elapsed = time.perf_counter() - t0
            if elapsed >= min_seconds:
                break
        best = min(best, elapsed / n)
    return best


def _batch(batch: int, channels: int, window: int, rng: np.random.Generator) -> np.ndarray:
    """Random float32 data ``(B, C, W, W)`` (``(B, W, W)`` when ``channels == 1``)."""
    shape = (batch, channels, window, window) if channels > 1 else (batch, window, window)
    return rng.standard_normal(shape, dtype=np.float32)


def _measure(transform: str, data: np.ndarray, window: int, workers: int, min_seconds: float,
             repeats: int) -> float:
    """Seconds per call of ``transform`` ("rfft2" or "irfft2") on ``data`` (real input;
    irfft2 runs on its half spectrum, complex64)."""
    import scipy.fft as sfft

    if transform == "rfft2":
        return _best_seconds(lambda: sfft.rfft2(data, axes=(-2, -1), workers=workers),
                             min_seconds, repeats)
    spec = sfft.rfft2(data, axes=(-2, -1), workers=1)
    return _best_seconds(
        lambda: sfft.irfft2(spec, s=(window, window), axes=(-2, -1), workers=workers),
        min_seconds, repeats)


def fft_floor(windows: Sequence[int] = DEFAULT["windows"],
              batches: Sequence[int] = DEFAULT["batches"],
              workers: Sequence[int] = DEFAULT["workers"],
              min_seconds: float = DEFAULT["min_seconds"],
              repeats: int = DEFAULT["repeats"], seed: int = 0) -> list[dict]:
    """Time rfft2 and irfft2 for every window, batch, shape and worker count.

    Returns one dict per measurement: ``transform``, ``shape`` (label), ``window``
    (px), ``batch`` (targets), ``channels``, ``workers``, ``transforms`` (2-D
    transforms per call), ``seconds_per_call``, ``us_per_transform``, ``gflops``."""
    rng = np.random.default_rng(seed)
    rows = []
    for window in windows:
        for batch in batches:
            for label, channels in _SHAPES.items():
                data = _batch(batch, channels, window, rng)
                count = batch * channels
                for transform in ("rfft2", "irfft2"):
                    for k in workers:
                        s = _measure(transform, data, window, k, min_seconds, repeats)
                        per = s / count
                        rows.append({
                            "transform": transform, "shape": label, "window": window,
                            "batch": batch, "channels": channels, "workers": k,
                            "transforms": count, "seconds_per_call": s,
                            "us_per_transform": 1e6 * per,
                            "gflops": flops_per_transform(window) / per / 1e9,
                        })
    return rows


def table_rows(rows: Sequence[dict]) -> list[list]:
    """The printed table's cells (:data:`TABLE_HEADERS`) of :func:`fft_floor`'s rows."""
    return [[r["transform"], r["shape"], r["window"], r["batch"], r["workers"],
             r["us_per_transform"], r["gflops"]] for r in rows]
