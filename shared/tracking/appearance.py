"""Batched appearance models: a kernelised correlation filter and an NCC template.

Both models hold N targets that share one square window of side ``W`` (even) and
C feature channels. They take patches ``(N, W, W, C)`` float32 as cut by
:func:`crowdtrack.tracking.patches.extract_patches` and process every target at
once (batched FFTs and array operations over the target axis, no loop over
targets). Common interface:

- ``init(patches)``: train on patches centred on the targets (replaces all targets);
- ``respond(patches) -> (N, W, W)`` float32: score of each displacement, higher is
  better; index ``(W // 2, W // 2)`` is zero displacement, index ``(r, c)`` means
  the target moved by ``(dx, dy) = (c - W // 2, r - W // 2)`` pixels;
- ``update(patches, mask, rate=None)``: blend the model with patches centred at the
  targets' new positions, where ``mask`` is True;
- ``respond(patches, keep=True)`` then ``update_from_last(mask, rate=None)``: the same
  update for targets whose new window is the one they were just searched in (the
  rounded position did not change: two thirds of the targets of a dense crowd), from
  the features already computed by ``respond`` — no second cut and, for KCF, three
  FFTs fewer per target;
- ``select(index)``: keep / reorder targets, in place (deaths, hand-overs);
- ``extend(other)`` / ``extend_from_patches(patches)``: add targets (births);
- ``state()`` / ``from_state(state)``: plain-numpy checkpoints, also for moving a
  target's model to another process (``model.copy().select([i]).state()``);
- ``copy()``, ``len(model)``.

KCF (Henriques et al., "High-speed tracking with kernelized correlation filters",
PAMI 2015) with a Gaussian kernel over multi-channel features: with ``x`` the
model's windowed features, ``^`` the 2-D DFT, ``*`` the conjugate and ``n = W*W*C``,

    k^{xz}   = F(exp(-max(0, |x|^2 + |z|^2 - 2 F^-1(sum_c x^*_c z^_c)) / (sigma^2 n)))
    training   alpha^ = y^ / (k^{xx} + lam)
    response   r = F^-1(alpha^ k^{xz})
    update     x^ <- (1 - rate) x^ + rate x^_new,  alpha^ likewise.

Features are made zero-mean per patch and channel and multiplied by a Hann
window. The regression target ``y`` is a Gaussian of ``label_sigma`` pixels
centred at ``(W // 2, W // 2)``, so the response needs no shift. Both ``y`` and
``k^{xx}`` are even signals, so ``y^`` and ``alpha^`` are real: ``alpha^`` is stored
as float32. Real FFTs (``scipy.fft.rfft2``) keep half spectra ``W x (W // 2 + 1)``;
internally the channel axis comes before the image axes.

NCC: a template of the target's size per target, compared with the search window
by the normalised correlation coefficient (OpenCV's ``TM_CCOEFF_NORMED``); over
several channels the template and the window are each made zero-mean per
channel and compared as one vector (sums over pixels *and* channels, which is
also what OpenCV does for colour images). Numerator by batched FFT correlation,
denominator by batched box sums (one ``cv2.boxFilter`` over all patches);
positions where the template would leave the window score -1.

Patches may also be given as a :class:`~crowdtrack.tracking.patches.Cut` (image and
centres), which the models cut chunk by chunk.

Chunks: the targets are processed in contiguous batches of about 2 MB of
features (e.g. 170 targets at W = 32, C = 3), so that the intermediates stay in
cache; with ``workers=k > 1`` the batches run on k threads, as many batches as a
multiple of k. Between the FFTs (``scipy.fft``, one thread each: its own threading
does not pay at these sizes) the work is compiled (:mod:`crowdtrack.native`: the
windowed cut, the channel sums of spectral products, the Gaussian kernel's exponent,
the blend with the models' norms); FFTs, the kernels and numpy's ``exp`` release the
GIL, so the threads use every core.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import scipy.fft as sfft

from crowdtrack.native import (
    auto_power,
    blend_model,
    cross_power,
    cut_windowed,
    gauss_arg,
    model_norms,
    window_patches,
)
from crowdtrack.tracking.patches import Cut, whole_centres

__all__ = ["KCF", "NCC"]

_INVALID = -1.0  # NCC score of positions whose template would leave the window
_MAX_CHANNELS = 8  # feature channels the compiled kernels take (MAXC in shared/_native.c)
_CHUNK_BYTES = 2 << 20  # features per chunk of targets: big batches, cache-sized
_POOLS: dict[int, ThreadPoolExecutor] = {}


try:  # scipy.fft's compiled kernel, called as scipy.fft calls it, below its dispatch
    from scipy.fft._pocketfft import pypocketfft as _pocketfft
except ImportError:  # another scipy layout: its public functions only
    _pocketfft = None
_REAL = (np.dtype(np.float32), np.dtype(np.float64))
_COMPLEX = (np.dtype(np.complex64), np.dtype(np.complex128))


def _direct(a: np.ndarray, kinds: tuple[np.dtype, ...]) -> bool:
    return (_FAST_FFT and a.dtype in kinds and a.dtype.isnative and a.flags.aligned
            and a.ndim >= 2)


def _rfft2(a: np.ndarray) -> np.ndarray:
    """``scipy.fft.rfft2(a, axes=(-2, -1), workers=1)``, bit for bit: the kernel scipy
    calls, without the 25-odd Python calls of its dispatch and checks (a tile's frame
    makes some 30 transforms of small chunks)."""
    if _direct(a, _REAL):
        return _pocketfft.r2c(a, (a.ndim - 2, a.ndim - 1), True, 0, None, 1)
    return sfft.rfft2(a, axes=(-2, -1), workers=1)


def _irfft2(a: np.ndarray, w: int) -> np.ndarray:
    """``scipy.fft.irfft2(a, s=(w, w), axes=(-2, -1), workers=1)``, bit for bit (as
    :func:`_rfft2`): ``(..., w, w // 2 + 1)`` spectra to ``(..., w, w)``."""
    if _direct(a, _COMPLEX) and a.shape[-2:] == (w, w // 2 + 1):
        return _pocketfft.c2r(a, (a.ndim - 2, a.ndim - 1), w, False, 2, None, 1)
    return sfft.irfft2(a, s=(w, w), axes=(-2, -1), workers=1)


def _check_direct_fft() -> bool:
    """Whether the direct calls give scipy.fft's results exactly (else they are not used)."""
    if _pocketfft is None:
        return False
    x = np.random.default_rng(0).random((2, 3, 8, 8)).astype(np.float32)
    try:
        f = _pocketfft.r2c(x, (2, 3), True, 0, None, 1)
        y = _pocketfft.c2r(f, (2, 3), 8, False, 2, None, 1)
    except (TypeError, ValueError, RuntimeError):
        return False
    want = sfft.rfft2(x, axes=(-2, -1), workers=1)
    return (f.dtype == want.dtype and np.array_equal(f, want)
            and np.array_equal(y, sfft.irfft2(want, s=(8, 8), axes=(-2, -1), workers=1)))


_FAST_FFT = _check_direct_fft()


def _pool(workers: int) -> ThreadPoolExecutor:
    pool = _POOLS.get(workers)
    if pool is None:
        pool = _POOLS[workers] = ThreadPoolExecutor(workers, thread_name_prefix="appearance")
    return pool


def _workers(workers: int | None) -> int:
    if workers is None:
        return 1
    w = int(workers)
    if w < 0:
        w = max(1, (os.cpu_count() or 1) + 1 + w)
    if w < 1:
        raise ValueError(f"workers must be >= 1 or negative (count from the cores), got {workers}")
    return w


def _check_window(window: int) -> int:
    w = int(window)
    if w != window or w < 4 or w % 2:
        raise ValueError(f"window must be an even integer >= 4, got {window}")
    return w


def _as_patches(patches, window: int, channels: int | None, what: str):
    if isinstance(patches, Cut):  # cut chunk by chunk where it is used
        if patches.window != window:
            raise ValueError(f"{what}: patches of window {patches.window}, expected {window}")
        if channels is not None and patches.shape[3] != channels:
            raise ValueError(f"{what}: patches have {patches.shape[3]} channels, the model "
                             f"{channels}")
        return patches
    p = np.asarray(patches, dtype=np.float32)
    if p.ndim == 3:
        p = p[..., None]
    if p.ndim != 4 or p.shape[1:3] != (window, window):
        raise ValueError(f"{what}: patches should be (N, {window}, {window}, C), got {p.shape}")
    if channels is not None and p.shape[3] != channels:
        raise ValueError(f"{what}: patches have {p.shape[3]} channels, the model {channels}")
    return p


def _as_index(index, n: int) -> np.ndarray:
    idx = np.asarray(index)
    if idx.dtype == bool:
        if idx.shape != (n,):
            raise ValueError(f"select: boolean mask of shape {idx.shape}, expected ({n},)")
        return idx.nonzero()[0]
    if idx.size and not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"select: index must be integers or a boolean mask, got {idx.dtype}")
    idx = idx.astype(np.intp).reshape(-1)
    if idx.size and (idx.min() < -n or idx.max() >= n):
        raise IndexError(f"select: index out of range for {n} targets")
    return idx


def _cut_all(patches) -> np.ndarray:
    """The patches as an array (a :class:`Cut` cut whole)."""
    return patches[np.arange(len(patches))] if isinstance(patches, Cut) else patches


def _check_rows(rows, n: int, what: str) -> np.ndarray | None:
    """``rows`` as distinct int64 target indices below ``n`` (None stays None)."""
    if rows is None:
        return None
    r = np.asarray(rows, np.int64).reshape(-1)
    if not r.size:
        return r
    ascending = (r[1:] > r[:-1]).all()  # the usual case: distinct, r[0] the least
    lo, hi = (r[0], r[-1]) if ascending else (r.min(), r.max())
    if lo < 0 or hi >= n or (not ascending and np.unique(r).size != r.size):
        raise ValueError(f"{what}: rows must be distinct target indices in 0..{n - 1}")
    return r


def _rates(mask: np.ndarray, rate, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Targets to update ``(k,)`` and their rates ``(k,)`` float32."""
    m = np.asarray(mask, dtype=bool).reshape(-1)
    if m.shape != (n,):
        raise ValueError(f"update: mask has shape {m.shape}, expected ({n},)")
    r = np.broadcast_to(np.asarray(rate, np.float32), (n,))
    if not np.isfinite(r).all() or (r < 0).any() or (r > 1).any():
        raise ValueError("update: rate must lie in [0, 1]")
    idx = m.nonzero()[0]
    return idx, np.ascontiguousarray(r[idx])


def _channels_first(p: np.ndarray) -> np.ndarray:
    """``(N, W, W, C)`` -> zero-mean per patch and channel ``(N, C, W, W)`` float32."""
    n, w, _, c = p.shape
    x = np.ascontiguousarray(p.transpose(0, 3, 1, 2))
    mean = x.reshape(n, c, w * w) @ np.full(w * w, 1.0 / (w * w), np.float32)
    x -= mean[:, :, None, None]
    return x


def _channel_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``sum_c a[:, c] * b[:, c]`` of ``(N, C, ...)`` arrays, a loop over the few channels."""
    out = a[:, 0] * b[:, 0]
    tmp = np.empty_like(out)
    for c in range(1, a.shape[1]):
        np.multiply(a[:, c], b[:, c], out=tmp)
        out += tmp
    return out


def _blend(arr: np.ndarray, idx: np.ndarray | slice, new: np.ndarray,
           rate: np.ndarray) -> np.ndarray:
    """``arr[idx] = (1 - rate) arr[idx] + rate new`` with rate ``(k,)`` over axis 0;
    returns the blended rows."""
    r = rate.reshape((-1,) + (1,) * (new.ndim - 1))
    new *= r
    if isinstance(idx, slice):
        view = arr[idx]
        view *= 1 - r
        view += new
        return view
    old = arr[idx]
    old *= 1 - r
    old += new
    arr[idx] = old
    return old


class _Batched:
    """What the two models share: every array in ``_ARRAYS`` has targets on axis 0."""

    _ARRAYS: tuple[str, ...] = ()
    _PARAMS: tuple[str, ...] = ()
    kind = ""

    window: int
    channels: int | None
    workers: int | None

    def _check(self, patches, what: str, rows: np.ndarray | None = None) -> np.ndarray:
        """``patches`` validated against this model's window, channels and targets (or
        the ``rows`` of them)."""
        p = _as_patches(patches, self.window, self.channels, what)
        n = len(self) if rows is None else rows.size
        if p.shape[0] != n:
            raise ValueError(f"{what}: {p.shape[0]} patches for {n} targets")
        return p

    def __len__(self) -> int:
        first = getattr(self, self._ARRAYS[0])
        return 0 if first is None else int(first.shape[0])

    @property
    def n_targets(self) -> int:
        """Number of targets N."""
        return len(self)

    def _fft(self, a: np.ndarray) -> np.ndarray:
        return _rfft2(a)

    def _ifft(self, a: np.ndarray) -> np.ndarray:
        return _irfft2(a, self.window)

    def _parallel(self, job: Callable[[slice], None], n: int, per_target: int) -> None:
        """Run ``job`` on contiguous slices covering ``range(n)``: chunks of about
        ``_CHUNK_BYTES`` of ``per_target`` bytes each (intermediates stay in cache),
        spread over ``workers`` threads."""
        if n == 0:
            return
        size = min(max(_CHUNK_BYTES // max(per_target, 1), 16), 1024)
        k = _workers(self.workers)
        if k == 1 and n <= size:  # one chunk on this thread (a tile's usual call)
            job(slice(0, n))
            return
        if k > 1:  # a multiple of the threads, about equal: none waits for the last one
            count = -(-n // size)
            count = -(-count // k) * k
            size = max(8, -(-n // count))
        bounds = list(range(0, n, size)) + [n]
        chunks = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        k = min(k, len(chunks))
        if k <= 1:
            for sl in chunks:
                job(sl)
            return
        for f in [_pool(k).submit(job, sl) for sl in chunks]:
            f.result()

    def _bytes(self) -> int:
        """Bytes of one target's float32 features patch (the chunk size unit)."""
        return 4 * self.window**2 * (self.channels or 1)

    def _params(self) -> dict:
        return {k: getattr(self, k) for k in self._PARAMS}

    _last: dict[str, np.ndarray] | None = None  # what respond(keep=True) kept, per target

    def _keep_last(self, **arrays: np.ndarray) -> None:
        self._last = arrays

    def _take_last(self, what: str) -> dict[str, np.ndarray]:
        if self._last is None:
            raise ValueError(f"{what}: no respond(..., keep=True) since the targets changed")
        return self._last

    def select(self, index) -> _Batched:
        """Keep the targets at ``index`` (ints, in that order, repeats allowed; or an
        ``(N,)`` bool mask), in place; returns ``self``. What ``respond(keep=True)``
        kept is selected alike."""
        n = len(self)
        idx = _as_index(index, n)
        if n:
            for name in self._ARRAYS:
                setattr(self, name, np.ascontiguousarray(getattr(self, name)[idx]))
            if self._last is not None and "rows" in self._last:  # kept for some rows
                where = np.full(n, -1, np.int64)
                where[self._last["rows"]] = np.arange(self._last["rows"].size)
                src = where[idx]
                kept = src >= 0
                self._last = {"patches": np.asarray(self._last["patches"][src[kept]]),
                              "rows": kept.nonzero()[0]}
            elif self._last is not None:
                self._last = {k: v[idx] for k, v in self._last.items()}
        return self

    def take(self, index) -> _Batched:
        """A new model of the targets at ``index`` only (as :meth:`select`, without copying
        the others)."""
        idx = _as_index(index, len(self))
        new = type(self).from_state(self.state(empty=True))
        new.workers = self.workers
        if len(self):
            for name in self._ARRAYS:
                setattr(new, name, np.ascontiguousarray(getattr(self, name)[idx]))
        return new

    def extend(self, other: _Batched) -> None:
        """Append the targets of ``other`` (same kind and parameters) in place."""
        if type(other) is not type(self) or other._params() != self._params():
            raise ValueError(f"extend: models differ ({other._params()} vs {self._params()})")
        if not len(other):
            return
        had = len(self)
        if had and other.channels != self.channels:
            raise ValueError(f"extend: {other.channels} channels vs {self.channels}")
        for name in self._ARRAYS:
            mine, theirs = getattr(self, name), getattr(other, name)
            setattr(self, name, np.concatenate([mine, theirs]) if had else theirs.copy())
        self.channels = other.channels
        self._last = None

    def assign(self, rows, other: _Batched, src=None) -> None:
        """Set the targets at ``rows`` to ``other``'s (its targets at ``src``, default
        all, in that order): the same kind and parameters, in place."""
        rows = np.asarray(rows, np.int64).reshape(-1)
        src = np.arange(rows.size) if src is None else np.asarray(src, np.int64).reshape(-1)
        for name in self._ARRAYS:
            getattr(self, name)[rows] = getattr(other, name)[src]

    def blank_like(self, k: int) -> _Batched:
        """A model of ``k`` targets of zeros, shaped as this one's (which holds at least
        one): rows for targets whose models live elsewhere, never searched nor learnt."""
        if not len(self):
            raise ValueError("blank_like: the model holds no target to take shapes from")
        new = type(self).from_state(self.state(empty=True))
        new.workers = self.workers
        for name in self._ARRAYS:
            a = getattr(self, name)
            setattr(new, name, np.zeros((int(k), *a.shape[1:]), a.dtype))
        new.channels = self.channels
        return new

    def extend_from_patches(self, patches: np.ndarray) -> None:
        """Train new targets on ``(K, W, W, C)`` patches and append them in place."""
        new = type(self).from_state(self.state(empty=True))
        new.workers = self.workers
        new.init(patches)
        self.extend(new)

    def copy(self) -> _Batched:
        """An independent copy."""
        new = type(self).from_state(self.state())
        new.workers = self.workers
        return new

    def _state_head(self) -> dict[str, np.ndarray]:
        out = {"kind": np.asarray(self.kind)}
        for k, v in self._params().items():
            out[k] = np.asarray(np.nan if v is None else v)  # None (KCF padding) -> NaN
        out["channels"] = np.asarray(0 if self.channels is None else self.channels)
        return out

    @classmethod
    def _check_state(cls, state: Mapping[str, np.ndarray]) -> None:
        kind = str(np.asarray(state.get("kind", "")))
        if kind != cls.kind:
            raise ValueError(f"from_state: state of a {kind!r} model, expected {cls.kind!r}")

    def join_problem(self, state: Mapping[str, np.ndarray], n: int) -> str | None:
        """Why ``state`` (:meth:`state` of a model of ``n`` targets, from another process:
        a hand-off or checkpoint) cannot join this model, or None: another kind, other
        parameters, other array shapes or feature channels. Nothing else is trusted."""
        kind = str(np.asarray(state.get("kind", "")))
        if kind != self.kind:
            return f"a {kind!r} model, this tracker's is {self.kind!r}"
        for k, mine in {**self._params(), "channels": self.channels}.items():
            if k not in state:
                return f"parameter {k!r} is missing"
            theirs = np.asarray(state[k])
            if theirs.ndim != 0:
                return f"parameter {k!r} is not a single value"
            if k == "channels" and mine is None:  # an empty model takes any channels
                if theirs.dtype.kind not in "iu" or not 1 <= int(theirs) <= _MAX_CHANNELS:
                    return f"{theirs} feature channels (1..{_MAX_CHANNELS})"
                continue
            mine = np.asarray(np.nan if mine is None else mine)
            same = (str(theirs) == str(mine) if mine.dtype.kind == "U"
                    else theirs.dtype.kind in "iuf" and bool(
                        theirs == mine or (np.isnan(mine) and np.isnan(theirs))))
            if not same:
                return f"parameter {k!r} is {theirs}, this tracker's is {mine}"
        c = int(np.asarray(state["channels"]))
        for name, shape in self._wire_shapes(c).items():
            a = state.get(name)
            if a is None:
                return f"array {name!r} is missing" if n else None
            a = np.asarray(a)
            if a.shape != (n, *shape) or a.dtype.kind not in "fc":
                return (f"array {name!r} of shape {a.shape} and dtype {a.dtype}, expected "
                        f"{(n, *shape)} numbers")
            if not np.isfinite(a).all():
                return f"array {name!r} has non-finite values"
        return None

    def _wire_shapes(self, channels: int) -> dict[str, tuple[int, ...]]:  # pragma: no cover
        """The arrays of :meth:`state` and their shapes after the target axis."""
        raise NotImplementedError

    @classmethod
    def from_state(cls, state: Mapping[str, np.ndarray]) -> _Batched:  # pragma: no cover
        raise NotImplementedError

    def state(self, empty: bool = False) -> dict[str, np.ndarray]:  # pragma: no cover
        raise NotImplementedError


@functools.lru_cache(maxsize=64)
def _kcf_constants(w: int, padding: float | None, target_size: float, label_sigma: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A KCF's Hann window ``(W, W)``, label spectrum ``(W, W // 2 + 1)`` and Parseval
    weights ``(W // 2 + 1,)``, all float32 and read-only: made once for every model of
    these parameters (a tile makes models every frame: hand-offs, births, blanks)."""
    if padding is None:
        h = np.hanning(w)
    else:
        span = int(min(w, max(3, round((1.0 + padding) * target_size))))
        h = np.zeros(w)
        start = w // 2 - span // 2
        h[start:start + span] = np.hanning(span)
    cos_window = np.outer(h, h).astype(np.float32)
    r = np.arange(w, dtype=np.float64) - w // 2
    y = np.exp(-(r[:, None] ** 2 + r[None, :] ** 2) / (2.0 * label_sigma**2))
    yf = np.ascontiguousarray(sfft.rfft2(y).real, dtype=np.float32)
    weight = np.full(w // 2 + 1, 2.0 / (w * w), np.float32)
    weight[0] = weight[-1] = 1.0 / (w * w)  # W even: the Nyquist column appears once
    for a in (cos_window, yf, weight):
        a.flags.writeable = False
    return cos_window, yf, weight


class KCF(_Batched):
    """Kernelised correlation filters (Gaussian kernel) for N targets, batched.

    Args:
        window: window side W in pixels, even (see
            :func:`crowdtrack.tracking.patches.fft_size`).
        target_size: target size in pixels (sets the label width by default).
        padding: if given, the Hann window spans ``(1 + padding) * target_size``
            pixels (at most W) around the centre and is zero outside; by default it
            spans the whole window.
        sigma: Gaussian kernel width, in units of the features' root-mean-square
            difference per element. Henriques et al. use 0.2 for grey pixels; on
            the Lab features of :func:`~crowdtrack.tracking.patches.features`, 0.05
            measured best on generated look-alike crowds: a neighbour outscores
            the target in 1.0 / 0.7 / 0.8 % of pairs against 2.8 / 2.5 / 2.7 % at
            0.2, with the same localisation and peak height; 0.025 loses both.
            End to end the tracker is within noise of it at 0.1 and 0.2 (acc@15
            on crossing / marathon: 0.997 / 0.995 at 0.05, 0.996 / 0.996 at 0.1,
            0.993 / 0.997 at 0.2).
        lam: ridge regularisation lambda.
        label_sigma: width of the Gaussian regression target, pixels; default
            ``0.1 * target_size`` (at least 1 px).
        rate: default learning rate of :meth:`update`, in [0, 1].
        kernel: ``"gaussian"`` (the paper's) or ``"linear"`` (a multi-channel linear
            correlation filter, DCF: k^{xz} = sum_c x^*_c z^_c / n; two FFTs and the
            exp fewer per respond and per training: about a fifth cheaper, but a
            neighbour outscores the target three to four times as often: 3.3 /
            2.8 % of look-alike pairs against 1.0 / 0.7 %).
        workers: threads (target chunks); None or 1: the calling thread only;
            negative: counted back from the number of cores (-1 = all).

    Attributes:
        xf: ``(N, C, W, W // 2 + 1)`` complex64 model spectrum x^ (zero-mean,
            windowed features).
        alphaf: ``(N, W, W // 2 + 1)`` float32 dual coefficients alpha^ (real).
        cos_window: ``(W, W)`` float32 Hann window.
        yf: ``(W, W // 2 + 1)`` float32 spectrum of the regression target (real).

    Peak response of a target on the patch it was trained on is about 1 (0.99 +-
    0.01); a response below ~0.3 means the model does not see its target.
    """

    _ARRAYS = ("_xfc", "alphaf", "_xx")
    _PARAMS = ("window", "target_size", "padding", "sigma", "lam", "label_sigma", "rate",
               "kernel")
    kind = "kcf"

    def __init__(self, window: int, target_size: float, *, padding: float | None = None,
                 sigma: float = 0.05, lam: float = 1e-4, label_sigma: float | None = None,
                 rate: float = 0.075, kernel: str = "gaussian",
                 workers: int | None = None) -> None:
        self.window = _check_window(window)
        self.target_size = float(target_size)
        if not self.target_size > 0:
            raise ValueError(f"KCF: target_size must be > 0, got {target_size}")
        if kernel not in ("gaussian", "linear"):
            raise ValueError(f"KCF: kernel must be 'gaussian' or 'linear', got {kernel!r}")
        self.kernel = kernel
        self.padding = None if padding is None else float(padding)
        self.sigma = float(sigma)
        self.lam = float(lam)
        self.label_sigma = float(max(1.0, 0.1 * self.target_size) if label_sigma is None
                                 else label_sigma)
        self.rate = float(rate)
        if not (self.sigma > 0 and self.lam > 0 and self.label_sigma > 0 and 0 <= rate <= 1):
            raise ValueError("KCF: sigma, lam and label_sigma must be > 0, rate in [0, 1]")
        self.workers = workers
        _workers(workers)
        self.channels: int | None = None
        self._xfc: np.ndarray | None = None  # (N, C, W, W//2+1) complex64, conj(x^)
        self.alphaf: np.ndarray | None = None  # (N, W, W//2+1) float32
        self._xx: np.ndarray | None = None  # (N,) float32 |x|^2 of the model
        self.cos_window, self.yf, self._parseval = _kcf_constants(
            self.window, self.padding, self.target_size, self.label_sigma)

    @property
    def xf(self) -> np.ndarray | None:
        """``(N, C, W, W // 2 + 1)`` complex64 model spectrum x^."""
        return None if self._xfc is None else self._xfc.conj()

    # ------------------------------------------------------------------ internals

    @property
    def _scale(self) -> float:
        """``1 / (sigma^2 W^2 C)``: the Gaussian kernel's distance scale."""
        return 1.0 / (self.sigma**2 * self.window**2 * self.channels)

    def _prepare(self, patches, sl: slice | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Windowed zero-mean features ``(n, C, W, W)`` float32 and their |.|^2 ``(n,)`` of
        the patches at ``sl`` (a :class:`Cut`: cut straight from its image, compiled)."""
        w = self.window
        if isinstance(patches, Cut) and patches.step is None:
            c = patches.centres[sl]
            img = patches.image
            cx, cy = (v.astype(np.int64)
                      for v in whole_centres(c, w, img.shape[1], img.shape[0]))
            return cut_windowed(img, cx, cy, self.cos_window)
        return window_patches(patches[sl], self.cos_window)

    def _respond_spectra(self, zf: np.ndarray, zz: np.ndarray, sl) -> np.ndarray:
        """Responses ``(n, W, W)`` of the models at ``sl`` on spectra ``zf`` (norms ``zz``)."""
        cross = cross_power(zf, self._xfc[sl])
        if self.kernel == "linear":
            cross *= np.float32(1.0 / (self.window**2 * self.channels))
            kzf = cross
        else:
            xz = self._ifft(cross)
            gauss_arg(xz, self._xx[sl], zz, self._scale)
            kzf = self._fft(np.exp(xz, out=xz))
        kzf *= self.alphaf[sl]
        return self._ifft(kzf)

    def _train_spectra(self, zf: np.ndarray, zz: np.ndarray) -> np.ndarray:
        """alpha^ ``(n, W, W//2+1)`` float32 of new patches with spectra ``zf``
        ``(n, C, W, W//2+1)`` and squared norms ``zz`` ``(n,)``."""
        power = auto_power(zf)
        if self.kernel == "linear":
            kf = power.real * np.float32(1.0 / (self.window**2 * self.channels))
        else:
            kzz = self._ifft(power)
            gauss_arg(kzz, zz, zz, self._scale)
            kf = np.ascontiguousarray(self._fft(np.exp(kzz, out=kzz)).real)
        kf += np.float32(self.lam)
        return np.divide(self.yf, kf, out=kf)

    def _norms(self, xfc: np.ndarray) -> np.ndarray:
        """|x|^2 ``(n,)`` float32 of the model, from its half spectrum by Parseval."""
        return model_norms(np.ascontiguousarray(xfc, np.complex64), self._parseval)

    def _blend_in(self, rows: np.ndarray, zf: np.ndarray, zz: np.ndarray,
                  rates: np.ndarray) -> None:
        """Blend models trained on spectra ``zf`` into the targets at ``rows`` ``(k,)``."""
        alphaf = self._train_spectra(zf, zz)
        blend_model(self._xfc, self.alphaf, self._xx, rows, zf, alphaf, rates, self._parseval)

    # ------------------------------------------------------------------ interface

    def init(self, patches: np.ndarray) -> None:
        """Train one filter per target on ``(N, W, W, C)`` patches centred on them."""
        p = _as_patches(patches, self.window, None, "KCF.init")
        n, w = p.shape[0], self.window
        self.channels = int(p.shape[3])
        self._last = None
        self._xfc = np.zeros((n, self.channels, w, w // 2 + 1), np.complex64)
        self.alphaf = np.zeros((n, w, w // 2 + 1), np.float32)
        self._xx = np.zeros(n, np.float32)

        def job(sl: slice) -> None:
            z, zz = self._prepare(p, sl)
            rows = np.arange(sl.start, sl.stop)
            self._blend_in(rows, self._fft(z), zz, np.ones(rows.size, np.float32))

        self._parallel(job, n, self._bytes())

    def respond(self, patches: np.ndarray, keep: bool = False,
                rows: np.ndarray | None = None, more: bool = False) -> np.ndarray:
        """Response maps ``(N, W, W)`` float32 on search patches ``(N, W, W, C)``;
        index ``(W // 2, W // 2)`` is zero displacement. ``keep``: keep the patches'
        spectra for :meth:`update_from_last`. ``rows`` ``(K,)``: only those targets
        answer, on ``(K, W, W, C)`` patches, and the result is ``(K, W, W)`` (what is
        kept then serves only those rows; ``more``: those and the other rows the last
        ``respond(keep=True)`` kept, a frame searched in two parts)."""
        rows = _check_rows(rows, len(self), "KCF.respond")
        p = self._check(patches, "KCF.respond", rows)
        n, w = p.shape[0], self.window
        out = np.empty((n, w, w), np.float32)
        if keep and more and rows is not None and self._last is not None:
            zfs, zzs = self._last["zf"], self._last["zz"]
        else:
            zfs = np.empty_like(self._xfc) if keep else None
            zzs = np.zeros(len(self), np.float32) if keep else None

        def job(sl: slice) -> None:
            z, zz = self._prepare(p, sl)
            zf = self._fft(z)
            at = sl if rows is None else rows[sl]
            if keep:
                zfs[at], zzs[at] = zf, zz
            out[sl] = self._respond_spectra(zf, zz, at)

        self._parallel(job, n, self._bytes())
        self._last = {"zf": zfs, "zz": zzs} if keep else None
        return out

    def kept(self) -> tuple[np.ndarray, np.ndarray]:
        """The spectra ``(N, C, W, W//2+1)`` complex64 and norms ``(N,)`` float32 the last
        ``respond(..., keep=True)`` kept (rows it did not respond on are undefined)."""
        last = self._take_last("KCF.kept")
        return last["zf"], last["zz"]

    def keep(self, rows: np.ndarray, zf: np.ndarray, zz: np.ndarray, more: bool) -> None:
        """Keep spectra ``zf`` ``(K, C, W, W//2+1)`` and norms ``zz`` ``(K,)`` of windows
        responded on elsewhere (:meth:`Tracker.respond_ahead`) for the targets at ``rows``,
        as :meth:`respond` with ``keep=True`` would; ``more``: beside what the last one
        kept this frame."""
        rows = _check_rows(rows, len(self), "KCF.keep")
        if not (more and self._last is not None):
            self._last = {"zf": np.empty_like(self._xfc),
                          "zz": np.zeros(len(self), np.float32)}
        self._last["zf"][rows], self._last["zz"][rows] = zf, zz

    def update_from_last(self, mask: np.ndarray, rate=None) -> None:
        """:meth:`update` with the patches of the last ``respond(..., keep=True)``, for the
        targets in ``mask`` (``(N,)`` bool) — those whose new window is the one searched."""
        last = self._take_last("KCF.update_from_last")
        idx, r = _rates(mask, self.rate if rate is None else rate, len(self))
        if not idx.size:
            return

        def job(sl: slice) -> None:
            rows = idx[sl]
            self._blend_in(rows, last["zf"][rows], last["zz"][rows], r[sl])

        self._parallel(job, idx.size, self._bytes())

    def update(self, patches: np.ndarray, mask: np.ndarray, rate=None) -> None:
        """Blend in patches ``(N, W, W, C)`` centred at the new positions.

        Args:
            patches: one patch per target (rows where ``mask`` is False are ignored).
            mask: ``(N,)`` bool, the targets to update.
            rate: learning rate in [0, 1], a scalar or ``(N,)``; default ``self.rate``.
        """
        p = self._check(patches, "KCF.update")
        idx, r = _rates(mask, self.rate if rate is None else rate, len(self))
        if not idx.size:
            return

        def job(sl: slice) -> None:
            rows = idx[sl]
            z, zz = self._prepare(p, rows)
            self._blend_in(rows, self._fft(z), zz, r[sl])

        self._parallel(job, idx.size, self._bytes())

    def prepare_update(self, patches, fresh: np.ndarray,
                       rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The new filters :meth:`update` would blend in for every target, computed now and
        blended later by :meth:`update_prepared` (a worker learns at the positions it
        proposed while the merger merges them): from ``patches`` (a :class:`Cut` at the
        new positions) for the targets in ``fresh`` ``(N,)`` bool, from the last
        ``respond(..., keep=True)``'s spectra for the others (their new window is the one
        searched). Bit for bit what :meth:`update` / :meth:`update_from_last` blend.

        Returns ``zf_last`` (the kept spectra, not copied), ``zf_fresh`` ``(k, C, W, W//2+1)``
        complex64 of the ``k`` fresh targets, ``at_fresh`` ``(N,)`` each target's row there
        (-1: not fresh) and ``alphaf`` ``(N, W, W//2+1)`` float32. ``rows``: only those
        targets (the others' filters are left undefined: do not blend them)."""
        last = self._take_last("KCF.prepare_update")
        fresh = np.asarray(fresh, bool).reshape(-1)
        n, w = len(self), self.window
        if fresh.shape != (n,):
            raise ValueError(f"KCF.prepare_update: fresh has {fresh.size} entries, not {n}")
        use = np.ones(n, bool)
        if rows is not None:
            use[:] = False
            use[_check_rows(rows, n, "KCF.prepare_update")] = True
        idx = (fresh & use).nonzero()[0]
        at_fresh = np.full(n, -1, np.int64)
        at_fresh[idx] = np.arange(idx.size)
        zf_fresh = np.empty((idx.size, *self._xfc.shape[1:]), np.complex64)
        alphaf = np.empty((n, w, w // 2 + 1), np.float32)
        if idx.size:
            p = self._check(patches, "KCF.prepare_update")

            def job_fresh(sl: slice) -> None:
                z, zz = self._prepare(p, idx[sl])
                zf_fresh[sl] = zf = self._fft(z)
                alphaf[idx[sl]] = self._train_spectra(zf, zz)

            self._parallel(job_fresh, idx.size, self._bytes())
        kept = (~fresh & use).nonzero()[0]

        def job_kept(sl: slice) -> None:
            rows = kept[sl]
            alphaf[rows] = self._train_spectra(last["zf"][rows], last["zz"][rows])

        self._parallel(job_kept, kept.size, self._bytes())
        return {"zf_last": last["zf"], "zf_fresh": zf_fresh, "at_fresh": at_fresh,
                "alphaf": alphaf}

    def update_prepared(self, prepared: Mapping[str, np.ndarray], rows: np.ndarray,
                        src: np.ndarray, rate=None) -> None:
        """Blend into the targets at ``rows`` ``(k,)`` the filters :meth:`prepare_update`
        made for its targets ``src`` ``(k,)`` (indices in its order: targets may have
        been selected or added since)."""
        rows = np.asarray(rows, np.int64).reshape(-1)
        src = np.asarray(src, np.int64).reshape(-1)
        if rows.size != src.size:
            raise ValueError("KCF.update_prepared: rows and src differ in length")
        if not rows.size:
            return
        r = np.broadcast_to(np.asarray(self.rate if rate is None else rate, np.float32),
                            (len(self),))[rows]
        at = prepared["at_fresh"][src]

        def job(sl: slice) -> None:
            fr = at[sl] >= 0
            zf = np.empty((sl.stop - sl.start, *self._xfc.shape[1:]), np.complex64)
            zf[fr] = prepared["zf_fresh"][at[sl][fr]]
            zf[~fr] = prepared["zf_last"][src[sl][~fr]]
            blend_model(self._xfc, self.alphaf, self._xx, rows[sl], zf,
                        prepared["alphaf"][src[sl]], r[sl], self._parseval)

        self._parallel(job, rows.size, self._bytes())

    def state(self, empty: bool = False) -> dict[str, np.ndarray]:
        """The model as plain numpy arrays: parameters (0-d arrays; padding None as NaN),
        ``xf`` ``(N, C, W, W // 2 + 1)`` complex64 and ``alphaf`` ``(N, W, W // 2 + 1)``
        float32 (absent for an empty model, or with ``empty=True``)."""
        out = self._state_head()
        if len(self) and not empty:
            out["xf"] = self.xf
            out["alphaf"] = self.alphaf.copy()
        return out

    def _wire_shapes(self, channels: int) -> dict[str, tuple[int, ...]]:
        w = self.window
        return {"xf": (channels, w, w // 2 + 1), "alphaf": (w, w // 2 + 1)}

    @classmethod
    def from_state(cls, state: Mapping[str, np.ndarray]) -> KCF:
        """A model from :meth:`state`."""
        cls._check_state(state)
        padding = float(state["padding"])
        model = cls(int(state["window"]), float(state["target_size"]),
                    padding=None if np.isnan(padding) else padding,
                    sigma=float(state["sigma"]), lam=float(state["lam"]),
                    label_sigma=float(state["label_sigma"]), rate=float(state["rate"]),
                    kernel=str(state["kernel"]) if "kernel" in state else "gaussian")
        model.channels = int(state["channels"]) or None
        if "xf" in state:
            model._xfc = np.ascontiguousarray(np.conj(state["xf"]), dtype=np.complex64)
            model.alphaf = np.ascontiguousarray(state["alphaf"], dtype=np.float32)
            model._xx = model._norms(model._xfc)
        return model


class NCC(_Batched):
    """Normalised-cross-correlation templates for N targets, batched.

    Args:
        window: window side W in pixels, even.
        target_size: target size in pixels; the template is ``s x s`` with
            ``s = round(target_size)`` (1 <= s <= W), centred like the patches: template
            pixel ``(s // 2, s // 2)`` sits on the target's centre pixel.
        rate: default learning rate of :meth:`update` (blend of raw templates).
        eps: windows (or templates) whose zero-mean energy per pixel, summed over
            channels, is below this score 0 (flat image).
        workers: threads (target chunks), as for :class:`KCF`.

    Attributes:
        templates: ``(N, C, s, s)`` float32 raw templates (the model).

    ``respond`` gives, at index ``(r, c)``, the correlation coefficient of the
    template placed with its centre pixel at ``(r, c)`` of the search patch: exactly
    ``cv2.matchTemplate(patch, template, cv2.TM_CCOEFF_NORMED)[r - s//2, c - s//2]``
    where the template fits, and -1 where it would leave the window.
    """

    _ARRAYS = ("templates", "_tf", "_tnorm")
    _PARAMS = ("window", "target_size", "rate", "eps")
    kind = "ncc"

    def __init__(self, window: int, target_size: float, *, rate: float = 0.075,
                 eps: float = 1e-6, workers: int | None = None) -> None:
        self.window = _check_window(window)
        self.target_size = float(target_size)
        if not self.target_size > 0:
            raise ValueError(f"NCC: target_size must be > 0, got {target_size}")
        self.size = int(min(self.window, max(1, round(self.target_size))))
        self.rate = float(rate)
        if not 0 <= self.rate <= 1:
            raise ValueError(f"NCC: rate must lie in [0, 1], got {rate}")
        self.eps = float(eps)
        self.workers = workers
        _workers(workers)
        self.channels: int | None = None
        self.templates: np.ndarray | None = None
        self._tf: np.ndarray | None = None  # (N, C, W, W//2+1) conj spectrum, shifted
        self._tnorm: np.ndarray | None = None  # (N,) float32 |T'|^2
        u = np.arange(self.window)[:, None] + np.arange(self.window // 2 + 1)[None, :]
        # (-1)^(u+v) on a spectrum rolls its signal by W/2: zero shift lands on W/2
        self._shift = np.where(u % 2 == 0, 1.0, -1.0).astype(np.float32)

    # ------------------------------------------------------------------ internals

    def _cut(self, patches: np.ndarray) -> np.ndarray:
        """Templates ``(n, C, s, s)`` from patches ``(n, W, W, C)``."""
        lo = self.window // 2 - self.size // 2
        t = patches[:, lo:lo + self.size, lo:lo + self.size]
        return np.ascontiguousarray(t.transpose(0, 3, 1, 2), dtype=np.float32)

    def _derive(self, templates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shifted conjugate spectra of the zero-mean templates and their energies."""
        n, c, s, _ = templates.shape
        w = self.window
        t = templates - templates.reshape(n, c, s * s).mean(axis=2)[:, :, None, None]
        placed = np.zeros((n, c, w, w), np.float32)
        lo = w // 2 - s // 2
        placed[:, :, lo:lo + s, lo:lo + s] = t
        tf = self._fft(placed)
        np.conjugate(tf, out=tf)
        tf *= self._shift
        flat = t.reshape(n, -1)
        return tf, np.einsum("nk,nk->n", flat, flat)

    def _refresh_all(self) -> None:
        self._tf = np.empty((len(self.templates), self.channels, self.window,
                             self.window // 2 + 1), np.complex64)
        self._tnorm = np.empty(len(self.templates), np.float32)

        def job(sl: slice) -> None:
            self._tf[sl], self._tnorm[sl] = self._derive(self.templates[sl])

        self._parallel(job, len(self.templates), self._bytes())

    # ------------------------------------------------------------------ interface

    def init(self, patches: np.ndarray) -> None:
        """Cut one template per target from ``(N, W, W, C)`` patches centred on them."""
        p = _as_patches(patches, self.window, None, "NCC.init")
        if isinstance(p, Cut):
            p = p[slice(None)]
        self.channels = int(p.shape[3])
        self._last = None
        self.templates = self._cut(p)
        self._refresh_all()

    def respond(self, patches: np.ndarray, keep: bool = False,
                rows: np.ndarray | None = None, more: bool = False) -> np.ndarray:
        """Correlation coefficients ``(N, W, W)`` float32 in [-1, 1] on search patches
        ``(N, W, W, C)``; 1 where the window equals the template up to gain and offset.
        ``keep``: keep the patches for :meth:`update_from_last`. ``rows`` ``(K,)``: only
        those targets answer, on ``(K, W, W, C)`` patches (as :meth:`KCF.respond`, also
        ``more``)."""
        rows = _check_rows(rows, len(self), "NCC.respond")
        p = self._check(patches, "NCC.respond", rows)
        last, self._last = self._last, None
        if keep:
            self._last = {"patches": p} if rows is None else {"patches": p, "rows": rows}
            if more and rows is not None and last is not None and "rows" in last:
                self._last = {"patches": np.concatenate([_cut_all(last["patches"]), _cut_all(p)]),
                              "rows": np.concatenate([last["rows"], rows])}
        n, w, s = p.shape[0], self.window, self.size
        m, lo = w - s + 1, s // 2
        out = np.full((n, w, w), _INVALID, np.float32)
        floor = np.float32(self.eps * s * s)

        def job(sl: slice) -> None:
            x = _channels_first(p[sl])  # zero-mean: NCC is unchanged, the sums lose less
            at = sl if rows is None else rows[sl]
            num = self._ifft(_channel_dot(self._fft(x), self._tf[at]))
            box1 = _box_sums(x, s)  # (k, C, m, m)
            energy = _box_sums(_channel_dot(x, x)[:, None], s)[:, 0]
            energy -= _channel_dot(box1, box1) * np.float32(1.0 / (s * s))
            tnorm = self._tnorm[at][:, None, None]
            ok = (energy > floor) & (tnorm > floor)
            denom = np.sqrt(np.where(ok, energy * tnorm, 1.0))
            score = num[:, lo:lo + m, lo:lo + m] / denom
            out[sl, lo:lo + m, lo:lo + m] = np.clip(np.where(ok, score, 0.0), -1.0, 1.0)

        self._parallel(job, n, self._bytes())
        return out

    def update(self, patches: np.ndarray, mask: np.ndarray, rate=None) -> None:
        """Blend templates cut from patches centred at the new positions, where ``mask``
        is True; ``rate`` scalar or ``(N,)``, default ``self.rate``."""
        p = self._check(patches, "NCC.update")
        idx, r = _rates(mask, self.rate if rate is None else rate, len(self))
        if not idx.size:
            return
        self._blend_templates(idx, r, lambda rows: p[rows])

    def _blend_templates(self, idx: np.ndarray, r: np.ndarray, patches_of) -> None:
        """Blend into the targets at ``idx`` (rates ``r``) templates cut from
        ``patches_of(rows)``, the patches of those rows, chunk by chunk."""
        every = idx.size == len(self)

        def job(sl: slice) -> None:
            rows = sl if every else idx[sl]
            _blend(self.templates, rows, self._cut(patches_of(rows)), r[sl])
            self._tf[rows], self._tnorm[rows] = self._derive(self.templates[rows])

        self._parallel(job, idx.size, self._bytes())

    def update_from_last(self, mask: np.ndarray, rate=None) -> None:
        """:meth:`update` with the patches of the last ``respond(..., keep=True)`` (of
        the rows it answered for, if it was given ``rows``: ``mask`` within them)."""
        last = self._take_last("NCC.update_from_last")
        rows = last.get("rows")
        if rows is None:
            self.update(last["patches"], mask, rate)
            return
        idx, r = _rates(mask, self.rate if rate is None else rate, len(self))
        if not idx.size:
            return
        where = np.full(len(self), -1, np.int64)
        where[rows] = np.arange(rows.size)
        if (where[idx] < 0).any():
            raise ValueError("NCC.update_from_last: a target the last respond did not answer")
        p = last["patches"]
        self._blend_templates(idx, r, lambda at: p[where[at]])

    def state(self, empty: bool = False) -> dict[str, np.ndarray]:
        """The model as plain numpy arrays: parameters (0-d arrays) and ``templates``
        ``(N, C, s, s)`` float32 (absent for an empty model, or with ``empty=True``)."""
        out = self._state_head()
        if len(self) and not empty:
            out["templates"] = self.templates.copy()
        return out

    def _wire_shapes(self, channels: int) -> dict[str, tuple[int, ...]]:
        return {"templates": (channels, self.size, self.size)}

    @classmethod
    def from_state(cls, state: Mapping[str, np.ndarray]) -> NCC:
        """A model from :meth:`state`."""
        cls._check_state(state)
        model = cls(int(state["window"]), float(state["target_size"]),
                    rate=float(state["rate"]), eps=float(state["eps"]))
        model.channels = int(state["channels"]) or None
        if "templates" in state:
            model.templates = np.ascontiguousarray(state["templates"], dtype=np.float32)
            model._refresh_all()
        return model


def _box_sums(a: np.ndarray, s: int) -> np.ndarray:
    """Sums over every ``s x s`` window of ``(n, C, W, W)``: ``(n, C, W-s+1, W-s+1)``, the
    window with top-left ``(i, j)`` at index ``(i, j)``.

    All patches stacked into one tall image go through one ``cv2.boxFilter``
    (running sums with double accumulators: 4-5x faster than numpy integral images
    and ten times more accurate in float32); windows that would straddle two
    patches are among the rows dropped.
    """
    n, c, w, _ = a.shape
    m = w - s + 1
    tall = np.ascontiguousarray(a, dtype=np.float32).reshape(n * c * w, w)
    sums = cv2.boxFilter(tall, -1, (s, s), anchor=(0, 0), normalize=False,
                         borderType=cv2.BORDER_CONSTANT)
    return sums.reshape(n, c, w, w)[:, :, :m, :m]
