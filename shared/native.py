"""The compiled kernels of ``_native.c``, as functions of numpy arrays.

``pip install -e .`` (or any install) builds the extension ``crowdtrack._native`` with
the machine's C compiler against numpy's C API. Its functions check each array's dtype,
layout, writability and length against the others (a wrong array would be memory
corruption, not an exception: they raise TypeError or ValueError naming it), convert the
inputs that may come in another dtype, and release the GIL while the kernel runs, so the
appearance models' threads run them on every core. The wrappers here allocate the
outputs: one call into C per kernel call.

Shapes: N targets, C channels, W window side,
H = W // 2 + 1.
"""

from __future__ import annotations

import ctypes

import numpy as np

__all__ = [
    "auto_power",
    "blend_model",
    "block_graph",
    "cross_power",
    "csr_diagonal",
    "csr_matvec",
    "cut_windowed",
    "gauss_arg",
    "local_search",
    "model_norms",
    "neighbour_motion",
    "pair_moves",
    "pair_rows",
    "select_candidates",
    "window_patches",
]


try:
    from crowdtrack import _native as _c
except ImportError as exc:  # pragma: no cover - an install without its compiled part
    raise ImportError(
        "crowdtrack._native is not built: reinstall the package "
        "(python -m pip install -e .), which compiles shared/_native.c") from exc


def _keep_freed_memory() -> None:
    """Let glibc's malloc keep freed blocks instead of unmapping them: the models' large
    per-chunk temporaries then come back without page faults that zero fresh pages
    (measured 6-10 % of the appearance models' time). Linux with glibc only."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    mallopt = getattr(libc, "mallopt", None)
    if mallopt is not None:
        mallopt(-3, 1 << 30)  # M_MMAP_THRESHOLD: blocks below 1 GiB from the heap
        mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD: keep up to 1 GiB of freed heap


_keep_freed_memory()
_F32, _I64, _F64, _C64 = np.float32, np.int64, np.float64, np.complex64


def cut_windowed(image: np.ndarray, cx: np.ndarray, cy: np.ndarray, hann: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Windowed zero-mean patches ``(N, C, W, W)`` float32 of ``image`` ``(Hi, Wi, C)``
    float32 around the pixels ``(cx, cy)`` ``(N,)`` (patch pixel ``(W // 2, W // 2)``;
    pixels beyond the image repeat its border), each channel less its patch mean and
    times ``hann`` ``(W, W)``; and their squared norms ``(N,)``."""
    hi, wi, nc = image.shape
    w, n = hann.shape[0], len(cx)
    out = np.empty((n, nc, w, w), _F32)
    norms = np.empty(n, _F32)
    if _c.cut_windowed(image, hi, wi, nc, cx, cy, n, w, hann, out, norms):
        raise ValueError(f"cut_windowed: window {w} or {nc} channels beyond the kernel's limits")
    return out, norms


def window_patches(patches: np.ndarray, hann: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cut_windowed` of patches already cut, ``(N, W, W, C)`` float32."""
    n, w, _, nc = np.shape(patches)
    out = np.empty((n, nc, w, w), _F32)
    norms = np.empty(n, _F32)
    if _c.window_patches(patches, n, w, nc, hann, out, norms):
        raise ValueError(f"window_patches: window {w} or {nc} channels beyond the limits")
    return out, norms


def cross_power(zf: np.ndarray, xf: np.ndarray) -> np.ndarray:
    """``sum_c zf[:, c] * xf[:, c]`` ``(N, W, H)`` complex64 of ``(N, C, W, H)`` spectra."""
    n, nc, w, h = zf.shape
    if xf.shape != zf.shape:
        raise ValueError(f"cross_power: shapes {zf.shape} and {xf.shape} differ")
    out = np.empty((n, w, h), _C64)
    _c.cross_power(zf, xf, n, nc, w * h, out)
    return out


def auto_power(zf: np.ndarray) -> np.ndarray:
    """``sum_c |zf[:, c]|^2`` ``(N, W, H)`` complex64 (zero imaginary part)."""
    n, nc, w, h = zf.shape
    out = np.empty((n, w, h), _C64)
    _c.auto_power(zf, n, nc, w * h, out)
    return out


def model_norms(xf: np.ndarray, parseval: np.ndarray) -> np.ndarray:
    """Squared norms ``(N,)`` float32 of half spectra ``(N, C, W, H)`` by Parseval."""
    n, nc, w, h = xf.shape
    out = np.empty(n, _F32)
    if _c.model_norms(xf, n, nc, w, h, parseval, out):
        raise ValueError(f"model_norms: spectra {h} wide beyond the kernel's limit")
    return out


def blend_model(xfc: np.ndarray, alphaf: np.ndarray, xx: np.ndarray, rows: np.ndarray,
                new_xf: np.ndarray, new_alpha: np.ndarray, rates: np.ndarray,
                parseval: np.ndarray) -> None:
    """In place: ``xfc[r] = (1 - a) xfc[r] + a conj(new_xf[k])`` for ``r = rows[k]``,
    ``alphaf`` likewise with ``new_alpha``, ``xx[r]`` the blended model's squared norm
    (ValueError when the lengths disagree, IndexError for a row beyond the model's)."""
    k, nc, w, h = new_xf.shape
    if xfc.shape[1:] != new_xf.shape[1:] or alphaf.shape[1:] != (w, h):
        raise ValueError("blend_model: model and new spectra differ in shape")
    if _c.blend_model(xfc, alphaf, xx, rows, k, nc, w, h, new_xf, new_alpha, rates, parseval,
                      xfc.shape[0]):
        raise ValueError(f"blend_model: spectra {h} wide beyond the kernel's limit")


def gauss_arg(xz: np.ndarray, xx: np.ndarray, zz: np.ndarray, scale: float) -> None:
    """In place on ``xz`` ``(N, ...)`` float32: ``clip(2 scale xz - scale (xx + zz),
    -80, 0)`` with ``xx``, ``zz`` ``(N,)`` (the Gaussian kernel's exponent)."""
    _c.gauss_arg(xz, xx, zz, xz.shape[0], scale)


def pair_rows(pos, starts, sizes, near_ptr, near, edge_ptr, edge_to, edge_len, anchor, *,
              prox: bool, sigma: float, cutoff: float, weight: float, keep_close: float,
              group: bool, g_sigma: float, g_weight: float, keep_min: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR ``(indptr, indices, data)`` of the pair costs (``_native.c``'s ``ct_pair_rows``):
    a counting pass, then the filling pass. ``near`` lists must be symmetric. The index
    arrays are int32 (int64 from 2**31 stored entries on), as scipy stores them."""
    return _c.pair_rows(pos, starts, sizes, near_ptr, near, edge_ptr, edge_to, edge_len,
                        anchor, int(prox), sigma, cutoff, weight, keep_close, int(group),
                        g_sigma, g_weight, keep_min)


def neighbour_motion(i: np.ndarray, j: np.ndarray, w: np.ndarray, k: int, pos: np.ndarray,
                     vel: np.ndarray) -> np.ndarray:
    """``(N, 2)`` positions moved by their neighbours' motion (``_native.c``'s
    ``ct_neighbour_motion``): entries ``(i, j, w)`` ``(M,)`` int64, int64, float64 sorted by
    row ``i`` (then distance), each row's first ``k`` kept and their weights normalised;
    ``pos + sum_j w_ij vel_j`` for a row with entries, ``pos + vel`` otherwise (``pos``,
    ``vel`` ``(N, 2)`` float64)."""
    n = len(pos)
    if np.shape(pos) != (n, 2):
        raise ValueError("neighbour_motion: entries, positions and velocities disagree")
    out = np.empty((n, 2), _F64)
    if _c.neighbour_motion(i, j, w, k, pos, vel, out):
        raise ValueError("neighbour_motion: entries not sorted by row, or an index beyond "
                         f"the {n} targets")
    return out


def select_candidates(response: np.ndarray, rowcost: np.ndarray, colcost: np.ndarray,
                      radius: np.ndarray, extrema: int, step: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The paper's candidates (``_native.c``'s ``ct_select_candidates``) on the cost maps
    ``rowcost[:, :, None] + colcost[:, None, :] - response`` (``(N, W)`` float64 each,
    response ``(N, W, W)`` float32) inside ``|offset| <= radius`` ``(N,)`` int px:
    ``(offset (M, 2) (col, row), cost (M,), score (M,), sizes (N,))``."""
    n, w, _ = response.shape
    cap = max(n * 9 * int(extrema), 1)
    rc = np.empty((cap, 2), _I64)
    cost = np.empty(cap)
    score = np.empty(cap)
    sizes = np.empty(n, _I64)
    m = _c.select_candidates(response, n, w, rowcost, colcost, radius, extrema, step, rc,
                             cost, score, sizes)
    if m == -2:
        raise MemoryError("select_candidates: no memory for a search region")
    if m < 0:
        raise ValueError(f"select_candidates: window {w} or {extrema} extrema beyond the limits")
    return rc[:m], cost[:m], score[:m], sizes


def csr_matvec(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, x: np.ndarray
               ) -> np.ndarray:
    """``A @ x`` ``(n,)`` float64 for the CSR matrix ``A`` of ``n = indptr.size - 1`` rows
    (``data`` float64) and ``x`` ``(m,)`` float64: scipy's product, bit for bit, without
    its dispatch."""
    y = np.empty(max(len(indptr) - 1, 0), _F64)
    if _c.csr_matvec(indptr, indices, data, x, y):
        raise ValueError(f"csr_matvec: the CSR arrays disagree, or a column index is "
                         f"beyond x's {len(x)} entries")
    return y


def csr_diagonal(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray) -> np.ndarray:
    """The diagonal ``(n,)`` float64 of the square CSR matrix of ``n = indptr.size - 1``
    rows: scipy's ``diagonal()``, bit for bit (duplicates summed in storage order),
    without its dispatch."""
    y = np.empty(max(len(indptr) - 1, 0), _F64)
    if _c.csr_diagonal(indptr, indices, data, y):
        raise ValueError("csr_diagonal: the CSR arrays disagree")
    return y


def block_graph(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray,
                block_of: np.ndarray, starts: np.ndarray, sizes: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, int]:
    """The coupling graph of a BQP's blocks from its CSR ``Q``: ``(ptr (B+1,), index)``
    of each block's distinct other blocks with a nonzero coupling, sorted, and the number
    of stored entries of ``Q`` inside one block."""
    nb = len(sizes)
    gptr = np.empty(nb + 1, _I64)
    gidx = np.empty(max(int(indptr[-1]) if len(indptr) else 0, 1), _I64)
    stamp = np.empty(max(nb, 1), _I64)
    within = _c.block_graph(indptr, indices, data, block_of, starts, sizes, nb, gptr, gidx,
                            stamp)
    return gptr, gidx[:gptr[-1]].copy(), within


def local_search(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray,
                 within: tuple[np.ndarray, np.ndarray, np.ndarray] | None, c: np.ndarray,
                 diag: np.ndarray, starts: np.ndarray, sizes: np.ndarray, gptr: np.ndarray,
                 gidx: np.ndarray, edges: np.ndarray, pair_labels: int, max_rounds: int,
                 choice: np.ndarray) -> tuple[np.ndarray, int]:
    """The BQP's local search (``_native.c``'s ``ct_local_search``,
    :func:`crowdtrack.bqp.rounding._improve` bit for bit) on ``Q`` CSR ``(n, n)`` with
    sorted indices, ``within`` (Q's pairs inside one block, CSR arrays, or None), ``c``
    and ``diag`` ``(n,)``, blocks ``starts``/``sizes`` ``(B,)``, the block graph
    ``(gptr (B+1,), gidx)`` and its edges ``(E, 2)``, from ``choice`` ``(B,)`` global
    indices. Returns ``(choice, moves)``."""
    out = np.array(choice, _I64)  # a copy, changed in place
    wdata, widx, wptr = (None, None, None) if within is None else within
    moves = _c.local_search(indptr, indices, data, wptr, widx, wdata, c, diag, starts, sizes,
                            gptr, gidx, edges, pair_labels, max_rounds, out)
    return out, moves


def pair_moves(Q, a: np.ndarray, choice: np.ndarray, top: np.ndarray, edges: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The best joint move of each coupled block pair (``_native.c``'s ``ct_pair_moves``):
    ``Q`` CSR with sorted indices, ``a`` ``(n,)`` single-move scores, ``choice`` ``(B,)``,
    ``top`` ``(B, k)`` labels tried per block, ``edges`` ``(E, 2)`` block pairs. Returns
    ``(labels of the first block (E,), of the second (E,), gain (E,))``."""
    if a.size != Q.shape[0]:
        raise ValueError("pair_moves: blocks, labels and edges disagree")
    ne = np.size(edges) // 2
    best_a = np.empty(ne, _I64)
    best_b = np.empty(ne, _I64)
    gain = np.empty(ne)
    _c.pair_moves(Q.indptr, Q.indices, Q.data, a, choice, top, np.shape(top)[1], edges,
                  best_a, best_b, gain)
    return best_a, best_b, gain
