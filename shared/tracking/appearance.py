"""Batched appearance models: a kernelised correlation filter and an NCC template.

Both models hold N targets that share one square window of side ``W`` (even) and
C feature channels, and work on patches ``(N, W, W, C)`` float32 cut by
:func:`crowdtrack.tracking.patches.extract_patches`, every target at once (batched
FFTs over axes 1 and 2, no loop over targets). Common interface:

- ``init(patches)``: train on patches centred on the targets (replaces all targets);
- ``respond(patches) -> (N, W, W)`` float32: score of each displacement, higher is
  better; index ``(W // 2, W // 2)`` is zero displacement, index ``(r, c)`` means
  the target moved by ``(dx, dy) = (c - W // 2, r - W // 2)`` pixels;
- ``update(patches, mask, rate=None)``: blend the model with patches centred at the
  targets' new positions, where ``mask`` is True;
- ``select(index)``: keep / reorder targets in place (deaths, hand-overs);
- ``extend(other)`` / ``extend_from_patches(patches)``: add targets (births);
- ``state()`` / ``from_state(state)``: plain-numpy checkpoints, also for moving a
  target's model to another process (``model.copy().select([i]).state()``).

KCF (Henriques et al., "High-speed tracking with kernelized correlation filters",
PAMI 2015) with a Gaussian kernel over multi-channel features: with ``x`` the
model's windowed features, ``^`` the 2-D DFT and ``*`` the conjugate,

    k^{xz} = exp(-max(0, |x|^2 + |z|^2 - 2 F^-1(sum_c x^*_c z^_c)) / (sigma^2 W^2 C))
    training   alpha^ = y^ / (k^{xx}^ + lam)
    response   r = F^-1(alpha^ k^{xz}^)
    update     x^ <- (1 - rate) x^ + rate x^_new,  alpha^ likewise.

Features are made zero-mean per patch and channel, then multiplied by a Hann
window. The regression target ``y`` is a Gaussian of ``label_sigma`` pixels
centred at ``(W // 2, W // 2)`` so that the response needs no shift. Real FFTs
(``scipy.fft.rfft2``) store the half spectrum ``(N, W, W // 2 + 1, C)``.

NCC: a template of the target's size per target, compared with the search window
by the normalised correlation coefficient (OpenCV's ``TM_CCOEFF_NORMED``); over
several channels the template and window are each made zero-mean per channel
and compared as one vector (sums over pixels *and* channels, as OpenCV does for
colour images). Numerator by batched FFT correlation, denominators by integral
images; positions where the template would leave the window score -1.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import scipy.fft as sfft

__all__ = ["KCF", "NCC"]

_INVALID = -1.0  # NCC score of positions whose template would leave the window


def _check_window(window: int) -> int:
    w = int(window)
    if w != window or w < 4 or w % 2:
        raise ValueError(f"window must be an even integer >= 4, got {window}")
    return w


def _as_patches(patches: np.ndarray, window: int, channels: int | None, what: str):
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
        return np.flatnonzero(idx)
    idx = idx.astype(np.intp).reshape(-1)
    if idx.size and (idx.min() < -n or idx.max() >= n):
        raise IndexError(f"select: index out of range for {n} targets")
    return idx


def _rates(mask: np.ndarray, rate, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Targets to update and their rates ``(k,)`` float32."""
    m = np.asarray(mask, dtype=bool).reshape(-1)
    if m.shape != (n,):
        raise ValueError(f"update: mask has shape {m.shape}, expected ({n},)")
    r = np.broadcast_to(np.asarray(rate, np.float32), (n,))
    if not np.isfinite(r).all() or (r < 0).any() or (r > 1).any():
        raise ValueError("update: rate must lie in [0, 1]")
    idx = np.flatnonzero(m)
    return idx, np.ascontiguousarray(r[idx])


def _shift_half(window: int) -> np.ndarray:
    """``(W, W // 2 + 1)`` float32 (-1)^(u+v): multiplying a spectrum by it rolls the
    signal by ``W // 2`` along both axes."""
    u = np.arange(window)[:, None]
    v = np.arange(window // 2 + 1)[None, :]
    return np.where((u + v) % 2 == 0, 1.0, -1.0).astype(np.float32)


class _Batched:
    """What the two models share: targets along axis 0 of every array in ``_ARRAYS``."""

    _ARRAYS: tuple[str, ...] = ()
    _PARAMS: tuple[str, ...] = ()
    kind = ""

    window: int
    channels: int | None
    workers: int | None

    def __len__(self) -> int:
        first = getattr(self, self._ARRAYS[0])
        return 0 if first is None else int(first.shape[0])

    @property
    def n_targets(self) -> int:
        """Number of targets N."""
        return len(self)

    def _fft(self, a: np.ndarray) -> np.ndarray:
        return sfft.rfft2(a, axes=(1, 2), workers=self.workers)

    def _ifft(self, a: np.ndarray) -> np.ndarray:
        return sfft.irfft2(a, s=(self.window, self.window), axes=(1, 2), workers=self.workers)

    def _params(self) -> dict:
        return {k: getattr(self, k) for k in self._PARAMS}

    def _same_kind(self, other: _Batched) -> None:
        if type(other) is not type(self) or other._params() != self._params():
            raise ValueError(f"extend: models differ ({other._params()} vs {self._params()})")
        if None not in (self.channels, other.channels) and other.channels != self.channels:
            raise ValueError(f"extend: {other.channels} channels vs {self.channels}")

    def select(self, index) -> _Batched:
        """Keep the targets at ``index`` (ints, in that order, or an ``(N,)`` bool mask),
        in place; returns ``self``."""
        if not len(self):
            _as_index(index, 0)
            return self
        idx = _as_index(index, len(self))
        for name in self._ARRAYS:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[idx]))
        return self

    def extend(self, other: _Batched) -> None:
        """Append the targets of ``other`` (same kind and parameters) in place."""
        self._same_kind(other)
        if not len(other):
            return
        if not len(self):
            for name in self._ARRAYS:
                setattr(self, name, getattr(other, name).copy())
        else:
            for name in self._ARRAYS:
                setattr(self, name, np.concatenate([getattr(self, name), getattr(other, name)]))
        self.channels = other.channels

    def extend_from_patches(self, patches: np.ndarray) -> None:
        """Train new targets on ``(K, W, W, C)`` patches and append them in place."""
        new = self.copy()
        new.init(patches)
        self.extend(new)

    def copy(self) -> _Batched:
        """An independent copy."""
        return type(self).from_state(self.state())

    def state(self) -> dict[str, np.ndarray]:
        """The model as a dict of plain numpy arrays (parameters as 0-d arrays)."""
        out = {"kind": np.asarray(self.kind)}
        for k, v in self._params().items():
            out[k] = np.asarray(np.nan if v is None else v)  # None (KCF padding) -> NaN
        out["channels"] = np.asarray(0 if self.channels is None else self.channels)
        if len(self):
            for name in self._ARRAYS:
                out[name] = getattr(self, name).copy()
        return out

    @classmethod
    def _check_state(cls, state: Mapping[str, np.ndarray]) -> None:
        kind = str(np.asarray(state.get("kind", "")))
        if kind != cls.kind:
            raise ValueError(f"from_state: state of a {kind!r} model, expected {cls.kind!r}")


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
            the Lab features of :func:`~crowdtrack.tracking.patches.features` 0.05
            measured best: it halves the confusions with look-alike neighbours of
            0.2 at the same localisation and peak height; 0.025 loses both.
        lam: ridge regularisation lambda.
        label_sigma: width of the Gaussian regression target, pixels; default
            ``0.1 * target_size`` (at least 1 px).
        rate: default learning rate of :meth:`update`, in [0, 1].
        workers: threads for ``scipy.fft`` (None: scipy's default, one unless set by
            ``scipy.fft.set_workers``).

    Attributes:
        xf: ``(N, W, W // 2 + 1, C)`` complex64 model spectrum x^ (windowed features).
        alphaf: ``(N, W, W // 2 + 1)`` complex64 dual coefficients alpha^.
    """

    _ARRAYS = ("xf", "alphaf")
    _PARAMS = ("window", "target_size", "padding", "sigma", "lam", "label_sigma", "rate")
    kind = "kcf"

    def __init__(self, window: int, target_size: float, *, padding: float | None = None,
                 sigma: float = 0.05, lam: float = 1e-4, label_sigma: float | None = None,
                 rate: float = 0.075, workers: int | None = None) -> None:
        self.window = _check_window(window)
        self.target_size = float(target_size)
        if not self.target_size > 0:
            raise ValueError(f"KCF: target_size must be > 0, got {target_size}")
        self.padding = None if padding is None else float(padding)
        self.sigma = float(sigma)
        self.lam = float(lam)
        if label_sigma is None:
            label_sigma = max(1.0, 0.1 * self.target_size)
        self.label_sigma = float(label_sigma)
        self.rate = float(rate)
        if not (self.sigma > 0 and self.lam > 0 and self.label_sigma > 0 and 0 <= rate <= 1):
            raise ValueError("KCF: sigma, lam and label_sigma must be > 0, rate in [0, 1]")
        self.workers = workers
        self.channels: int | None = None
        self.xf: np.ndarray | None = None
        self.alphaf: np.ndarray | None = None
        self._xx: np.ndarray | None = None  # (N,) float32 |x|^2 of the model
        w = self.window
        self.cos_window = self._hann(w, self.padding)  # (W, W) float32
        r = np.arange(w, dtype=np.float64) - w // 2
        y = np.exp(-(r[:, None] ** 2 + r[None, :] ** 2) / (2.0 * self.label_sigma**2))
        self.yf = sfft.rfft2(y.astype(np.float32))  # (W, W // 2 + 1) complex64

    def _hann(self, w: int, padding: float | None) -> np.ndarray:
        if padding is None:
            h = np.hanning(w)
        else:
            span = int(min(w, max(3, round((1.0 + padding) * self.target_size))))
            h = np.zeros(w)
            start = w // 2 - span // 2
            h[start:start + span] = np.hanning(span)
        return np.outer(h, h).astype(np.float32)

    # ------------------------------------------------------------------ internals

    def _prepare(self, patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Windowed zero-mean features ``(N, W, W, C)`` float32 and their |.|^2 ``(N,)``."""
        x = patches - patches.mean(axis=(1, 2), keepdims=True, dtype=np.float32)
        x *= self.cos_window[None, :, :, None]
        return x, np.einsum("nijc,nijc->n", x, x, dtype=np.float32)

    def _kernel(self, xf: np.ndarray, xx: np.ndarray, zf: np.ndarray,
                zz: np.ndarray) -> np.ndarray:
        """Spectrum ``(N, W, W // 2 + 1)`` of the Gaussian kernel correlation k^{xz}."""
        cross = np.einsum("nuvc,nuvc->nuv", zf, xf.conj())
        xz = self._ifft(cross)  # (N, W, W) float32
        d = xx[:, None, None] + zz[:, None, None] - 2.0 * xz
        np.maximum(d, 0.0, out=d)
        d *= np.float32(-1.0 / (self.sigma**2 * self.window**2 * self.channels))
        np.exp(d, out=d)
        return self._fft(d)

    def _train(self, patches: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, xx = self._prepare(patches)
        xf = self._fft(x)
        kf = self._kernel(xf, xx, xf, xx)
        alphaf = (self.yf[None] / (kf + np.float32(self.lam))).astype(np.complex64)
        return xf.astype(np.complex64, copy=False), alphaf, xx

    def _norms(self, xf: np.ndarray) -> np.ndarray:
        """|x|^2 ``(N,)`` from a half spectrum by Parseval."""
        w = self.window
        weight = np.full(w // 2 + 1, 2.0, np.float32)
        weight[0] = 1.0
        weight[-1] = 1.0  # W even: the Nyquist column appears once
        power = xf.real**2 + xf.imag**2
        return (np.einsum("nuvc,v->n", power, weight, dtype=np.float32)
                / np.float32(w * w)).astype(np.float32)

    # ------------------------------------------------------------------ interface

    def init(self, patches: np.ndarray) -> None:
        """Train one filter per target on ``(N, W, W, C)`` patches centred on them."""
        p = _as_patches(patches, self.window, None, "KCF.init")
        self.channels = int(p.shape[3])
        self.xf, self.alphaf, _ = self._train(p)
        self._xx = self._norms(self.xf)  # as from_state computes it: exact round trips

    def respond(self, patches: np.ndarray) -> np.ndarray:
        """Response maps ``(N, W, W)`` float32 on search patches ``(N, W, W, C)``.

        About 1 at the target's displacement for a well-matched target; index
        ``(W // 2, W // 2)`` is zero displacement.
        """
        p = _as_patches(patches, self.window, self.channels, "KCF.respond")
        if p.shape[0] != len(self):
            raise ValueError(f"KCF.respond: {p.shape[0]} patches for {len(self)} targets")
        if not len(self):
            return np.zeros((0, self.window, self.window), np.float32)
        z, zz = self._prepare(p)
        zf = self._fft(z)
        kzf = self._kernel(self.xf, self._xx, zf, zz)
        kzf *= self.alphaf
        return self._ifft(kzf).astype(np.float32, copy=False)

    def update(self, patches: np.ndarray, mask: np.ndarray, rate=None) -> None:
        """Blend in patches ``(N, W, W, C)`` centred at the new positions.

        Args:
            patches: one patch per target (rows where ``mask`` is False are ignored).
            mask: ``(N,)`` bool, the targets to update.
            rate: learning rate in [0, 1], a scalar or ``(N,)``; default ``self.rate``.
        """
        p = _as_patches(patches, self.window, self.channels, "KCF.update")
        if p.shape[0] != len(self):
            raise ValueError(f"KCF.update: {p.shape[0]} patches for {len(self)} targets")
        idx, r = _rates(mask, self.rate if rate is None else rate, len(self))
        if not idx.size:
            return
        xf, alphaf, _ = self._train(p[idx])
        r4 = r[:, None, None, None]
        self.xf[idx] = (1 - r4) * self.xf[idx] + r4 * xf
        self.alphaf[idx] = (1 - r4[..., 0]) * self.alphaf[idx] + r4[..., 0] * alphaf
        self._xx[idx] = self._norms(self.xf[idx])

    def select(self, index) -> KCF:
        if len(self):
            idx = _as_index(index, len(self))
            self._xx = self._xx[idx]
        return super().select(index)

    def extend(self, other: KCF) -> None:
        had = len(self)
        xx = self._xx
        super().extend(other)
        if len(other):
            self._xx = other._xx.copy() if not had else np.concatenate([xx, other._xx])

    @classmethod
    def from_state(cls, state: Mapping[str, np.ndarray]) -> KCF:
        """A model from :meth:`state`."""
        cls._check_state(state)
        padding = float(state["padding"])
        padding = None if np.isnan(padding) else padding
        model = cls(int(state["window"]), float(state["target_size"]), padding=padding,
                    sigma=float(state["sigma"]), lam=float(state["lam"]),
                    label_sigma=float(state["label_sigma"]), rate=float(state["rate"]))
        c = int(state["channels"])
        model.channels = c or None
        if "xf" in state:
            model.xf = np.ascontiguousarray(state["xf"], dtype=np.complex64)
            model.alphaf = np.ascontiguousarray(state["alphaf"], dtype=np.complex64)
            model._xx = model._norms(model.xf)
        return model


class NCC(_Batched):
    """Normalised-cross-correlation templates for N targets, batched.

    Args:
        window: window side W in pixels, even.
        target_size: target size in pixels; the template is ``s x s`` with
            ``s = round(target_size)`` (1 <= s <= W), centred like the patches: template
            pixel ``(s // 2, s // 2)`` sits on the target's centre pixel.
        rate: default learning rate of :meth:`update` (blend of raw templates).
        eps: windows whose zero-mean energy is below this score 0 (flat image).
        workers: threads for ``scipy.fft``.

    Attributes:
        templates: ``(N, s, s, C)`` float32 raw templates (the model).

    ``respond`` gives, at index ``(r, c)``, the correlation coefficient of the
    template placed with its centre pixel at ``(r, c)`` of the search patch: exactly
    ``cv2.matchTemplate(patch, template, cv2.TM_CCOEFF_NORMED)[r - s//2, c - s//2]``
    where the template fits, and -1 where it would leave the window.
    """

    _ARRAYS = ("templates",)
    _PARAMS = ("window", "target_size", "rate")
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
        self.channels: int | None = None
        self.templates: np.ndarray | None = None
        self._tf: np.ndarray | None = None  # (N, W, W//2+1, C) conj spectrum, shifted
        self._tnorm: np.ndarray | None = None  # (N,) |T'|^2
        self._shift = _shift_half(self.window)

    # ------------------------------------------------------------------ internals

    def _cut(self, patches: np.ndarray) -> np.ndarray:
        lo = self.window // 2 - self.size // 2
        return np.ascontiguousarray(patches[:, lo:lo + self.size, lo:lo + self.size])

    def _derive(self, templates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shifted conjugate spectra of the zero-mean templates and their energies."""
        t = templates - templates.mean(axis=(1, 2), keepdims=True, dtype=np.float32)
        n, s, w = t.shape[0], self.size, self.window
        placed = np.zeros((n, w, w, t.shape[3]), np.float32)
        lo = w // 2 - s // 2
        placed[:, lo:lo + s, lo:lo + s] = t
        tf = self._fft(placed).conj()
        tf *= self._shift[None, :, :, None]
        return tf.astype(np.complex64, copy=False), np.einsum("nijc,nijc->n", t, t)

    def _refresh(self, idx: np.ndarray | None = None) -> None:
        if idx is None:
            self._tf, self._tnorm = self._derive(self.templates)
        else:
            self._tf[idx], self._tnorm[idx] = self._derive(self.templates[idx])

    # ------------------------------------------------------------------ interface

    def init(self, patches: np.ndarray) -> None:
        """Cut one template per target from ``(N, W, W, C)`` patches centred on them."""
        p = _as_patches(patches, self.window, None, "NCC.init")
        self.channels = int(p.shape[3])
        self.templates = self._cut(p)
        self._refresh()

    def respond(self, patches: np.ndarray) -> np.ndarray:
        """Correlation coefficients ``(N, W, W)`` float32 in [-1, 1] on search patches;
        exactly 1 where the window equals the template (up to gain and offset)."""
        p = _as_patches(patches, self.window, self.channels, "NCC.respond")
        n, w, s = p.shape[0], self.window, self.size
        if n != len(self):
            raise ValueError(f"NCC.respond: {n} patches for {len(self)} targets")
        out = np.full((n, w, w), _INVALID, np.float32)
        if not n:
            return out
        # zero-mean per patch and channel: NCC is unchanged and the sums lose less
        p = p - p.mean(axis=(1, 2), keepdims=True, dtype=np.float32)
        num = self._ifft(np.einsum("nuvc,nuvc->nuv", self._fft(p), self._tf))
        # box sums over the s x s template footprint of each channel and of the energy
        q = np.einsum("nijc,nijc->nij", p, p)
        box1 = _box_sums(p, s)  # (N, W-s+1, W-s+1, C)
        box2 = _box_sums(q[..., None], s)[..., 0]
        energy = box2 - np.einsum("nijc,nijc->nij", box1, box1) / np.float32(s * s)
        denom = energy * self._tnorm[:, None, None]
        lo = s // 2
        valid = num[:, lo:lo + w - s + 1, lo:lo + w - s + 1]
        ok = denom > np.float32(self.eps) * self._tnorm[:, None, None]
        score = np.where(ok, valid / np.sqrt(np.where(ok, denom, 1.0)), 0.0)
        out[:, lo:lo + w - s + 1, lo:lo + w - s + 1] = np.clip(score, -1.0, 1.0)
        return out

    def update(self, patches: np.ndarray, mask: np.ndarray, rate=None) -> None:
        """Blend templates cut from patches centred at the new positions, where ``mask``
        is True; ``rate`` scalar or ``(N,)``, default ``self.rate``."""
        p = _as_patches(patches, self.window, self.channels, "NCC.update")
        if p.shape[0] != len(self):
            raise ValueError(f"NCC.update: {p.shape[0]} patches for {len(self)} targets")
        idx, r = _rates(mask, self.rate if rate is None else rate, len(self))
        if not idx.size:
            return
        r4 = r[:, None, None, None]
        self.templates[idx] = (1 - r4) * self.templates[idx] + r4 * self._cut(p[idx])
        self._refresh(idx)

    def select(self, index) -> NCC:
        super().select(index)
        if len(self):
            self._refresh()
        else:
            self._tf = self._tnorm = None
        return self

    def extend(self, other: NCC) -> None:
        super().extend(other)
        if len(self):
            self._refresh()

    @classmethod
    def from_state(cls, state: Mapping[str, np.ndarray]) -> NCC:
        """A model from :meth:`state`."""
        cls._check_state(state)
        model = cls(int(state["window"]), float(state["target_size"]),
                    rate=float(state["rate"]))
        c = int(state["channels"])
        model.channels = c or None
        if "templates" in state:
            model.templates = np.ascontiguousarray(state["templates"], dtype=np.float32)
            model._refresh()
        return model


def _box_sums(a: np.ndarray, s: int) -> np.ndarray:
    """Sums over every ``s x s`` window of ``(N, W, W, C)``: ``(N, W-s+1, W-s+1, C)``,
    window with top-left ``(i, j)`` at index ``(i, j)`` (integral images)."""
    n, w, _, c = a.shape
    ii = np.zeros((n, w + 1, w + 1, c), np.float64)
    np.cumsum(a, axis=1, dtype=np.float64, out=ii[:, 1:, 1:])
    np.cumsum(ii[:, 1:, 1:], axis=2, out=ii[:, 1:, 1:])
    return (ii[:, s:, s:] - ii[:, :-s, s:] - ii[:, s:, :-s] + ii[:, :-s, :-s]).astype(np.float32)
