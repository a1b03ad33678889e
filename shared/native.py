"""The compiled kernels of ``_native.c``, as functions of numpy arrays.

``pip install -e .`` (or any install) builds ``crowdtrack._native`` with the
machine's C compiler; this module loads it with :mod:`ctypes`, whose calls release the
GIL, so the appearance models' threads run them on every core. Each wrapper checks
dtypes and contiguity of what it passes (a wrong array would be memory corruption, not
an exception) and allocates its outputs.

Shapes: N targets, C channels, W window side,
H = W // 2 + 1.
"""

from __future__ import annotations

import ctypes
import importlib.util

import numpy as np

__all__ = [
    "auto_power",
    "blend_model",
    "block_graph",
    "cross_power",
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


def _load() -> ctypes.CDLL:
    spec = importlib.util.find_spec("crowdtrack._native")
    if spec is None or spec.origin is None:
        raise ImportError(
            "crowdtrack._native is not built: reinstall the package "
            "(python -m pip install -e .), which compiles shared/_native.c")
    return ctypes.CDLL(spec.origin)


_lib = _load()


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
_P = ctypes.c_void_p
_I = ctypes.c_int64
_D = ctypes.c_double
_F = ctypes.c_float


def _sig(name: str, restype, *argtypes):
    fn = getattr(_lib, name)
    fn.restype = restype
    fn.argtypes = list(argtypes)
    return fn


_cut = _sig("ct_cut_windowed", ctypes.c_int, _P, _I, _I, _I, _P, _P, _I, _I, _P, _P, _P)
_window = _sig("ct_window_patches", ctypes.c_int, _P, _I, _I, _I, _P, _P, _P)
_cross = _sig("ct_cross_power", None, _P, _P, _I, _I, _I, _P)
_auto = _sig("ct_auto_power", None, _P, _I, _I, _I, _P)
_norms = _sig("ct_model_norms", ctypes.c_int, _P, _I, _I, _I, _I, _P, _P)
_blend = _sig("ct_blend_model", ctypes.c_int, _P, _P, _P, _P, _I, _I, _I, _I, _P, _P, _P, _P)
_gauss = _sig("ct_gauss_arg", None, _P, _P, _P, _I, _I, _F)
_pairs = _sig("ct_pair_rows", None, _P, _P, _P, _I, _P, _P, _P, _P, _P, _P, ctypes.c_int, _D,
              _D, _D, _D, ctypes.c_int, _D, _D, _D, _P, _P, _P, _P, _P)


_graph = _sig("ct_block_graph", _I, _P, _P, _P, _P, _P, _P, _I, _P, _P, _P)
_moves = _sig("ct_pair_moves", None, _P, _P, _P, _P, _P, _P, _I, _P, _I, _P, _P, _P)
_matvec = _sig("ct_csr_matvec", ctypes.c_int, _P, _P, _P, _P, _I, _I, _I, _P)
_motion = _sig("ct_neighbour_motion", ctypes.c_int, _P, _P, _P, _I, _I, _I, _P, _P, _P, _P)
_local = _sig("ct_local_search", _I, _P, _P, _P, _P, _P, _P, _P, _P, _I, _P, _P, _I, _P, _P, _P,
              _I, _I, _I, _P)
_select = _sig("ct_select_candidates", _I, _P, _I, _I, _P, _P, _P, _I, _I, _P, _P, _P, _P)


def _ptr(a: np.ndarray, dtype, what: str) -> int:
    if a.dtype != dtype or not a.flags.c_contiguous:
        raise TypeError(f"{what}: expected a C-contiguous {np.dtype(dtype)} array, got "
                        f"{a.dtype} {'C' if a.flags.c_contiguous else 'strided'}")
    return _addr(a)


def _addr(a: np.ndarray) -> int:
    """The address of ``a``'s first element: ``a.ctypes.data`` without the Python object
    that attribute builds (a tile's frame hands some 150 arrays to the kernels)."""
    return a.__array_interface__["data"][0]


def _f32(a) -> np.ndarray:
    return np.ascontiguousarray(a, np.float32)


def cut_windowed(image: np.ndarray, cx: np.ndarray, cy: np.ndarray, hann: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Windowed zero-mean patches ``(N, C, W, W)`` float32 of ``image`` ``(Hi, Wi, C)``
    float32 around the pixels ``(cx, cy)`` ``(N,)`` (patch pixel ``(W // 2, W // 2)``;
    pixels beyond the image repeat its border), each channel less its patch mean and
    times ``hann`` ``(W, W)``; and their squared norms ``(N,)``."""
    cx = np.ascontiguousarray(cx, np.int64)
    cy = np.ascontiguousarray(cy, np.int64)
    hi, wi, nc = image.shape
    w = hann.shape[0]
    out = np.empty((cx.size, nc, w, w), np.float32)
    norms = np.empty(cx.size, np.float32)
    if _cut(_ptr(image, np.float32, "image"), hi, wi, nc, _ptr(cx, np.int64, "cx"),
            _ptr(cy, np.int64, "cy"), cx.size, w, _ptr(hann, np.float32, "hann"),
            _addr(out), _addr(norms)):
        raise ValueError(f"cut_windowed: window {w} or {nc} channels beyond the kernel's limits")
    return out, norms


def window_patches(patches: np.ndarray, hann: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cut_windowed` of patches already cut, ``(N, W, W, C)`` float32."""
    p = _f32(patches)
    n, w, _, nc = p.shape
    out = np.empty((n, nc, w, w), np.float32)
    norms = np.empty(n, np.float32)
    if _window(_addr(p), n, w, nc, _ptr(hann, np.float32, "hann"), _addr(out),
               _addr(norms)):
        raise ValueError(f"window_patches: window {w} or {nc} channels beyond the limits")
    return out, norms


def cross_power(zf: np.ndarray, xf: np.ndarray) -> np.ndarray:
    """``sum_c zf[:, c] * xf[:, c]`` ``(N, W, H)`` complex64 of ``(N, C, W, H)`` spectra."""
    n, nc, w, h = zf.shape
    if xf.shape != zf.shape:
        raise ValueError(f"cross_power: shapes {zf.shape} and {xf.shape} differ")
    out = np.empty((n, w, h), np.complex64)
    _cross(_ptr(zf, np.complex64, "zf"), _ptr(xf, np.complex64, "xf"), n, nc, w * h,
           _addr(out))
    return out


def auto_power(zf: np.ndarray) -> np.ndarray:
    """``sum_c |zf[:, c]|^2`` ``(N, W, H)`` complex64 (zero imaginary part)."""
    n, nc, w, h = zf.shape
    out = np.empty((n, w, h), np.complex64)
    _auto(_ptr(zf, np.complex64, "zf"), n, nc, w * h, _addr(out))
    return out


def model_norms(xf: np.ndarray, parseval: np.ndarray) -> np.ndarray:
    """Squared norms ``(N,)`` float32 of half spectra ``(N, C, W, H)`` by Parseval."""
    n, nc, w, h = xf.shape
    out = np.empty(n, np.float32)
    if _norms(_ptr(xf, np.complex64, "xf"), n, nc, w, h, _ptr(parseval, np.float32, "parseval"),
              _addr(out)):
        raise ValueError(f"model_norms: spectra {h} wide beyond the kernel's limit")
    return out


def blend_model(xfc: np.ndarray, alphaf: np.ndarray, xx: np.ndarray, rows: np.ndarray,
                new_xf: np.ndarray, new_alpha: np.ndarray, rates: np.ndarray,
                parseval: np.ndarray) -> None:
    """In place: ``xfc[r] = (1 - a) xfc[r] + a conj(new_xf[k])`` for ``r = rows[k]``,
    ``alphaf`` likewise with ``new_alpha``, ``xx[r]`` the blended model's squared norm."""
    rows = np.ascontiguousarray(rows, np.int64)
    rates = _f32(rates)
    k, nc, w, h = new_xf.shape
    if rows.size != k or rates.size != k or new_alpha.shape != (k, w, h):
        raise ValueError("blend_model: rows, rates and new models disagree in length")
    if rows.size and (rows.min() < 0 or rows.max() >= xfc.shape[0]):
        raise IndexError("blend_model: row out of range")
    if xfc.shape[1:] != new_xf.shape[1:] or alphaf.shape[1:] != (w, h):
        raise ValueError("blend_model: model and new spectra differ in shape")
    _blend(_ptr(xfc, np.complex64, "xfc"), _ptr(alphaf, np.float32, "alphaf"),
           _ptr(xx, np.float32, "xx"), _addr(rows), k, nc, w, h,
           _ptr(new_xf, np.complex64, "new_xf"), _ptr(new_alpha, np.float32, "new_alpha"),
           _addr(rates), _ptr(parseval, np.float32, "parseval"))


def gauss_arg(xz: np.ndarray, xx: np.ndarray, zz: np.ndarray, scale: float) -> None:
    """In place on ``xz`` ``(N, ...)`` float32: ``clip(2 scale xz - scale (xx + zz),
    -80, 0)`` with ``xx``, ``zz`` ``(N,)`` (the Gaussian kernel's exponent)."""
    n = xz.shape[0]
    xx, zz = _f32(xx), _f32(zz)
    if xx.size != n or zz.size != n:
        raise ValueError("gauss_arg: norms and correlations differ in length")
    _gauss(_ptr(xz, np.float32, "xz"), _addr(xx), _addr(zz), n, xz.size // max(n, 1),
           float(scale))


def pair_rows(pos, starts, sizes, near_ptr, near, edge_ptr, edge_to, edge_len, anchor, *,
              prox: bool, sigma: float, cutoff: float, weight: float, keep_close: float,
              group: bool, g_sigma: float, g_weight: float, keep_min: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR ``(indptr, indices, data)`` of the pair costs (``_native.c``'s ``ct_pair_rows``):
    a counting pass, then the filling pass. ``near`` lists must be symmetric."""
    pos = np.ascontiguousarray(pos, np.float64)
    arrays_i = [np.ascontiguousarray(a, np.int64) for a in
                (starts, sizes, near_ptr, near, edge_ptr, edge_to)]
    starts, sizes, near_ptr, near, edge_ptr, edge_to = arrays_i
    edge_len = np.ascontiguousarray(edge_len, np.float64)
    anchor = np.ascontiguousarray(anchor, np.float64)
    n, m = sizes.size, pos.shape[0]
    if starts.size != n or near_ptr.size != n + 1 or edge_ptr.size != n + 1 \
            or anchor.shape != (n, 2) or int(sizes.sum()) != m:
        raise ValueError("pair_rows: targets, candidates and neighbour lists disagree")
    if n == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0)
    cursor = np.empty(m, np.int64)
    box = np.empty(4 * n)
    indptr = np.zeros(m + 1, np.int64)
    args = (_addr(pos), _addr(starts), _addr(sizes), n, _addr(near_ptr),
            _addr(near), _addr(edge_ptr), _addr(edge_to), _addr(edge_len),
            _addr(anchor), int(prox), sigma, cutoff, weight, keep_close, int(group),
            g_sigma, g_weight, keep_min, _addr(indptr))
    _pairs(*args, None, None, _addr(cursor), _addr(box))
    np.cumsum(indptr, out=indptr)
    indices = np.empty(int(indptr[-1]), np.int64)
    data = np.empty(int(indptr[-1]), np.float64)
    _pairs(*args, _addr(indices), _addr(data), _addr(cursor), _addr(box))
    return indptr, indices, data


def neighbour_motion(i: np.ndarray, j: np.ndarray, w: np.ndarray, k: int, pos: np.ndarray,
                     vel: np.ndarray) -> np.ndarray:
    """``(N, 2)`` positions moved by their neighbours' motion (``_native.c``'s
    ``ct_neighbour_motion``): entries ``(i, j, w)`` ``(M,)`` int64, int64, float64 sorted by
    row ``i`` (then distance), each row's first ``k`` kept and their weights normalised;
    ``pos + sum_j w_ij vel_j`` for a row with entries, ``pos + vel`` otherwise (``pos``,
    ``vel`` ``(N, 2)`` float64)."""
    pos = np.ascontiguousarray(pos, np.float64)
    vel = np.ascontiguousarray(vel, np.float64)
    m, n = i.size, pos.shape[0]
    if j.size != m or w.size != m or vel.shape != pos.shape or pos.shape != (n, 2):
        raise ValueError("neighbour_motion: entries, positions and velocities disagree")
    out = np.empty((n, 2), np.float64)
    order = np.empty(max(min(int(k), m), 1), np.int64)
    if _motion(_ptr(i, np.int64, "i"), _ptr(j, np.int64, "j"), _ptr(w, np.float64, "w"), m,
               int(k), n, _addr(pos), _addr(vel), _addr(out), _addr(order)):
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
    resp = np.ascontiguousarray(response, np.float32)
    n, w, _ = resp.shape
    rowcost = np.ascontiguousarray(rowcost, np.float64)
    colcost = np.ascontiguousarray(colcost, np.float64)
    radius = np.ascontiguousarray(radius, np.int64)
    if rowcost.shape != (n, w) or colcost.shape != (n, w) or radius.shape != (n,):
        raise ValueError("select_candidates: cost parts and radii disagree with the responses")
    if n and (radius.min() < 1 or radius.max() > w // 2 - 1):
        raise ValueError(f"select_candidates: radius outside 1..{w // 2 - 1}")
    cap = max(n * 9 * int(extrema), 1)
    rc = np.empty((cap, 2), np.int64)
    cost = np.empty(cap)
    score = np.empty(cap)
    sizes = np.empty(n, np.int64)
    m = _select(_addr(resp), n, w, _addr(rowcost), _addr(colcost),
                _addr(radius), int(extrema), int(step), _addr(rc), _addr(cost),
                _addr(score), _addr(sizes))
    if m == -2:
        raise MemoryError("select_candidates: no memory for a search region")
    if m < 0:
        raise ValueError(f"select_candidates: window {w} or {extrema} extrema beyond the limits")
    return rc[:m], cost[:m], score[:m], sizes


def _csr32(indptr: np.ndarray, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR index arrays as int32 (scipy's own dtype below 2**31 stored entries)."""
    if indptr.size and indptr[-1] >= 2**31:
        raise ValueError("a CSR matrix of 2**31 or more stored entries is beyond the kernels")
    return (np.ascontiguousarray(indptr, np.int32), np.ascontiguousarray(indices, np.int32))


def csr_matvec(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, x: np.ndarray
               ) -> np.ndarray:
    """``A @ x`` ``(n,)`` float64 for the CSR matrix ``A`` of ``n = indptr.size - 1`` rows
    (``data`` float64) and ``x`` ``(m,)`` float64: scipy's product, bit for bit, without
    its dispatch."""
    indptr, indices = _csr32(indptr, indices)
    data = np.ascontiguousarray(data, np.float64)
    x = np.ascontiguousarray(x, np.float64)
    n = indptr.size - 1
    if n < 0:
        raise ValueError("csr_matvec: indptr is empty")
    y = np.empty(n, np.float64)
    if _matvec(_addr(indptr), _addr(indices), _addr(data), _addr(x), n, x.size,
               min(indices.size, data.size), _addr(y)):
        raise ValueError(f"csr_matvec: the CSR arrays disagree, or a column index is "
                         f"beyond x's {x.size} entries")
    return y


def block_graph(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray,
                block_of: np.ndarray, starts: np.ndarray, sizes: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, int]:
    """The coupling graph of a BQP's blocks from its CSR ``Q``: ``(ptr (B+1,), index)``
    of each block's distinct other blocks with a nonzero coupling, sorted, and the number
    of stored entries of ``Q`` inside one block."""
    indptr, indices = _csr32(indptr, indices)
    data = np.ascontiguousarray(data, np.float64)
    block_of = np.ascontiguousarray(block_of, np.int64)
    starts = np.ascontiguousarray(starts, np.int64)
    sizes = np.ascontiguousarray(sizes, np.int64)
    nb = sizes.size
    if indptr.size != block_of.size + 1 or indices.size < indptr[-1] or data.size < indptr[-1]:
        raise ValueError("block_graph: CSR arrays disagree")
    gptr = np.empty(nb + 1, np.int64)
    gidx = np.empty(max(int(indptr[-1]), 1), np.int64)
    stamp = np.empty(max(nb, 1), np.int64)
    within = _graph(_addr(indptr), _addr(indices), _addr(data),
                    _addr(block_of), _addr(starts), _addr(sizes), nb,
                    _addr(gptr), _addr(gidx), _addr(stamp))
    return gptr, gidx[:gptr[-1]].copy(), int(within)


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
    indptr, indices = _csr32(indptr, indices)
    data = np.ascontiguousarray(data, np.float64)
    n, nb = indptr.size - 1, sizes.size
    c = np.ascontiguousarray(c, np.float64)
    diag = np.ascontiguousarray(diag, np.float64)
    out = np.array(choice, np.int64)  # a copy, changed in place
    if c.size != n or diag.size != n or out.size != nb or starts.size != nb \
            or gptr.size != nb + 1 or (nb and (out.min() < starts.min() or out.max() >= n)):
        raise ValueError("local_search: Q, c, blocks and choice disagree")
    if within is None:
        wptr = widx = wdata = None
    else:
        wptr, widx = _csr32(within[2], within[1])
        wdata = np.ascontiguousarray(within[0], np.float64)
    edges = np.ascontiguousarray(edges, np.int64).reshape(-1, 2)
    moves = _local(_addr(indptr), _addr(indices), _addr(data),
                   None if wptr is None else _addr(wptr), None if widx is None else _addr(widx),
                   None if wdata is None else _addr(wdata), _addr(c), _addr(diag), n,
                   _ptr(starts, np.int64, "starts"), _ptr(sizes, np.int64, "sizes"), nb,
                   _ptr(gptr, np.int64, "gptr"), _ptr(gidx, np.int64, "gidx"), _addr(edges),
                   edges.shape[0], int(pair_labels), int(max_rounds), _addr(out))
    if moves == -2:
        raise MemoryError("local_search: no memory for the search's arrays")
    return out, int(moves)


def pair_moves(Q, a: np.ndarray, choice: np.ndarray, top: np.ndarray, edges: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The best joint move of each coupled block pair (``_native.c``'s ``ct_pair_moves``):
    ``Q`` CSR with sorted indices, ``a`` ``(n,)`` single-move scores, ``choice`` ``(B,)``,
    ``top`` ``(B, k)`` labels tried per block, ``edges`` ``(E, 2)`` block pairs. Returns
    ``(labels of the first block (E,), of the second (E,), gain (E,))``."""
    indptr, indices = _csr32(Q.indptr, Q.indices)
    data = np.ascontiguousarray(Q.data, np.float64)
    a = np.ascontiguousarray(a, np.float64)
    choice = np.ascontiguousarray(choice, np.int64)
    top = np.ascontiguousarray(top, np.int64)
    edges = np.ascontiguousarray(edges, np.int64).reshape(-1, 2)
    if top.shape[0] != choice.size or a.size != Q.shape[0] or \
            (edges.size and (edges.min() < 0 or edges.max() >= choice.size)):
        raise ValueError("pair_moves: blocks, labels and edges disagree")
    if top.size and (top.min() < 0 or top.max() >= a.size):
        raise IndexError("pair_moves: label out of range")
    ne, k = edges.shape[0], top.shape[1]
    best_a = np.empty(ne, np.int64)
    best_b = np.empty(ne, np.int64)
    gain = np.empty(ne)
    _moves(_addr(indptr), _addr(indices), _addr(data), _addr(a),
           _addr(choice), _addr(top), k, _addr(edges), ne, _addr(best_a),
           _addr(best_b), _addr(gain))
    return best_a, best_b, gain
