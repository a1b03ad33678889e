/* Compiled kernels of the tracker's hot loops, and the module crowdtrack._native that
 * hands numpy arrays to them (crowdtrack/native.py wraps it).
 *
 * The kernels (ct_*) are plain C99 on raw C-contiguous buffers. Built by setuptools with
 * -O3 -ffp-contract=off (no FMA contraction, no fast-math: every process on a machine
 * computes the same bits, so the tile workers reproduce the single process exactly). Hot
 * functions are compiled for AVX-512, AVX2 and the baseline (target_clones); the loader
 * picks one per machine.
 *
 * The module's functions (at the end) take the kernels' arguments with numpy arrays in
 * place of pointers, check each array's dtype, layout and writability (an input of the
 * wrong dtype is converted where the wrapper says so, else refused naming the argument),
 * and release the GIL while the kernel runs, so the appearance models' threads run them
 * on every core. One call of the C API per kernel call: a tile's frame makes some 35 of
 * them, each of which cost 20-50 Python calls through ctypes (docs/PIPELINE.md).
 *
 * Conventions: N targets, C channels, W window side (even), H = W / 2 + 1,
 * complex numbers as interleaved float pairs (numpy complex64).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define HOT __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define HOT
#endif

typedef int64_t i64;

#define MAXW 512  /* largest window side (targets up to ~250 px at padding 1) */
#define MAXC 8

/* ------------------------------------------------------------------ patches */

static inline void cut_one(const float *image, i64 hi, i64 wi, const i64 nc, i64 cx, i64 cy,
                           i64 w, const float *hann, float *out, float *norm) {
    const i64 half = w / 2, x0 = cx - half;
    const int inside = x0 >= 0 && x0 + w <= wi;
    float buf[MAXW * MAXC];
    double rs[MAXC][MAXW];  /* column sums per channel: vectorised, exact enough */
    double sq[MAXW];
    for (i64 c = 0; c < nc; c++)
        for (i64 v = 0; v < w; v++) rs[c][v] = 0.0f;
    for (i64 u = 0; u < w; u++) {
        i64 r = cy + u - half;
        r = r < 0 ? 0 : (r >= hi ? hi - 1 : r);
        const float *row = image + r * wi * nc;
        const float *src;
        if (inside) {
            src = row + x0 * nc;
        } else {
            for (i64 v = 0; v < w; v++) {
                i64 q = x0 + v;
                q = q < 0 ? 0 : (q >= wi ? wi - 1 : q);
                for (i64 c = 0; c < nc; c++) buf[v * nc + c] = row[q * nc + c];
            }
            src = buf;
        }
        for (i64 c = 0; c < nc; c++) {
            float *restrict dst = out + (c * w + u) * w;
            double *restrict acc = rs[c];
            for (i64 v = 0; v < w; v++) {
                float x = src[v * nc + c];
                dst[v] = x;
                acc[v] += x;
            }
        }
    }
    for (i64 v = 0; v < w; v++) sq[v] = 0.0;
    for (i64 c = 0; c < nc; c++) {
        double total_c = 0.0;
        for (i64 v = 0; v < w; v++) total_c += rs[c][v];
        const float m = (float)(total_c / (double)(w * w));
        for (i64 u = 0; u < w; u++) {
            float *restrict dst = out + (c * w + u) * w;
            const float *restrict h = hann + u * w;
            for (i64 v = 0; v < w; v++) {
                float x = (dst[v] - m) * h[v];
                dst[v] = x;
                sq[v] += (double)x * x;
            }
        }
    }
    double total = 0.0;
    for (i64 v = 0; v < w; v++) total += sq[v];
    *norm = (float)total;
}

/* Windowed zero-mean patches (N, C, W, W) of image (Hi, Wi, C) around pixels (cx, cy):
 * border pixels repeat; each channel loses its patch mean, then times hann (W, W);
 * norms (N,) their squared norms. Returns 0, or -1 for unsupported sizes. */
HOT int ct_cut_windowed(const float *image, i64 hi, i64 wi, i64 nc, const i64 *cx,
                        const i64 *cy, i64 n, i64 w, const float *hann, float *out,
                        float *norms) {
    if (w > MAXW || nc > MAXC || w < 2) return -1;
    for (i64 t = 0; t < n; t++) {
        if (nc == 3)
            cut_one(image, hi, wi, 3, cx[t], cy[t], w, hann, out + t * 3 * w * w, norms + t);
        else
            cut_one(image, hi, wi, nc, cx[t], cy[t], w, hann, out + t * nc * w * w, norms + t);
    }
    return 0;
}

/* The same from patches already cut, (N, W, W, C). */
HOT int ct_window_patches(const float *patches, i64 n, i64 w, i64 nc, const float *hann,
                          float *out, float *norms) {
    if (w > MAXW || nc > MAXC || w < 2) return -1;
    for (i64 t = 0; t < n; t++)
        cut_one(patches + t * w * w * nc, w, w, nc, w / 2, w / 2, w, hann,
                out + t * nc * w * w, norms + t);
    return 0;
}

/* ------------------------------------------------------------------ spectra */

/* out[t] = sum_c zf[t, c] * xf[t, c]: spectra (N, C, M) complex, out (N, M) complex. */
HOT void ct_cross_power(const float *zf, const float *xf, i64 n, i64 nc, i64 m, float *out) {
    for (i64 t = 0; t < n; t++) {
        float *restrict o = out + t * 2 * m;
        const float *a = zf + t * nc * 2 * m, *b = xf + t * nc * 2 * m;
        for (i64 q = 0; q < m; q++) {
            float ar = a[2 * q], ai = a[2 * q + 1], br = b[2 * q], bi = b[2 * q + 1];
            o[2 * q] = ar * br - ai * bi;
            o[2 * q + 1] = ar * bi + ai * br;
        }
        for (i64 c = 1; c < nc; c++) {
            const float *restrict ac = a + c * 2 * m, *restrict bc = b + c * 2 * m;
            for (i64 q = 0; q < m; q++) {
                float ar = ac[2 * q], ai = ac[2 * q + 1], br = bc[2 * q], bi = bc[2 * q + 1];
                o[2 * q] += ar * br - ai * bi;
                o[2 * q + 1] += ar * bi + ai * br;
            }
        }
    }
}

/* out[t] = sum_c |zf[t, c]|^2 as complex with zero imaginary part. */
HOT void ct_auto_power(const float *zf, i64 n, i64 nc, i64 m, float *out) {
    for (i64 t = 0; t < n; t++) {
        float *restrict o = out + t * 2 * m;
        const float *a = zf + t * nc * 2 * m;
        for (i64 q = 0; q < m; q++) {
            float re = a[2 * q], im = a[2 * q + 1];
            o[2 * q] = re * re + im * im;
            o[2 * q + 1] = 0.0f;
        }
        for (i64 c = 1; c < nc; c++) {
            const float *restrict ac = a + c * 2 * m;
            for (i64 q = 0; q < m; q++) {
                float re = ac[2 * q], im = ac[2 * q + 1];
                o[2 * q] += re * re + im * im;
            }
        }
    }
}

/* Squared norms (N,) of half spectra xf (N, C, W, H) by Parseval (column weights (H,)). */
HOT int ct_model_norms(const float *xf, i64 n, i64 nc, i64 w, i64 h, const float *parseval,
                       float *out) {
    if (h > MAXW) return -1;
    float acc[MAXW];
    for (i64 t = 0; t < n; t++) {
        for (i64 v = 0; v < h; v++) acc[v] = 0.0f;
        const float *a = xf + t * nc * w * 2 * h;
        for (i64 r = 0; r < nc * w; r++) {
            const float *restrict row = a + r * 2 * h;
            for (i64 v = 0; v < h; v++)
                acc[v] += row[2 * v] * row[2 * v] + row[2 * v + 1] * row[2 * v + 1];
        }
        float total = 0.0f;
        for (i64 v = 0; v < h; v++) total += acc[v] * parseval[v];
        out[t] = total;
    }
    return 0;
}

/* Blend new models into rows of the model: xfc[r] = (1 - a) xfc[r] + a conj(new_xf[k]),
 * alphaf[r] likewise with new_alpha (K, W, H) float, xx[r] = |xfc[r]|^2 (Parseval). */
HOT int ct_blend_model(float *xfc, float *alphaf, float *xx, const i64 *rows, i64 k, i64 nc,
                       i64 w, i64 h, const float *new_xf, const float *new_alpha,
                       const float *rates, const float *parseval) {
    if (h > MAXW) return -1;
    float acc[MAXW];
    const i64 per = nc * w * 2 * h;
    for (i64 i = 0; i < k; i++) {
        const i64 r = rows[i];
        const float a = rates[i], b = 1.0f - a;
        float *restrict x = xfc + r * per;
        const float *restrict y = new_xf + i * per;
        for (i64 v = 0; v < h; v++) acc[v] = 0.0f;
        for (i64 q = 0; q < nc * w; q++) {
            float *restrict xr = x + q * 2 * h;
            const float *restrict yr = y + q * 2 * h;
            for (i64 v = 0; v < h; v++) {
                float re = b * xr[2 * v] + a * yr[2 * v];
                float im = b * xr[2 * v + 1] - a * yr[2 * v + 1];
                xr[2 * v] = re;
                xr[2 * v + 1] = im;
                acc[v] += re * re + im * im;
            }
        }
        float total = 0.0f;
        for (i64 v = 0; v < h; v++) total += acc[v] * parseval[v];
        xx[r] = total;
        float *restrict al = alphaf + r * w * h;
        const float *restrict nl = new_alpha + i * w * h;
        for (i64 q = 0; q < w * h; q++) al[q] = b * al[q] + a * nl[q];
    }
    return 0;
}

/* In place on xz (N, P): exp(clip(2 s xz - s (xx + zz), -80, 0)) -- the argument only;
 * the exponential is left to numpy's vectorised exp. */
HOT void ct_gauss_arg(float *xz, const float *xx, const float *zz, i64 n, i64 p, float s) {
    const float two = 2.0f * s;
    for (i64 t = 0; t < n; t++) {
        const float base = (xx[t] + zz[t]) * s;
        float *restrict d = xz + t * p;
        for (i64 q = 0; q < p; q++) {
            float e = d[q] * two - base;
            e = e > 0.0f ? 0.0f : e;
            d[q] = e < -80.0f ? -80.0f : e;
        }
    }
}

/* ------------------------------------------------------------------ pairs */

/* Rows of Q (CSR) over candidates pos (M, 2), target after target (starts, sizes (N,)).
 * Targets a and b pair when b is in a's near list (near_ptr/near, sorted, symmetric) or
 * among a's group edges (edge_ptr/edge_to/edge_len, both directions, sorted by edge_to).
 * Proximity: candidates within cutoff * s, s = min(sigma, max(|anchor_a - anchor_b| /
 * keep_close, 0.5)) (s = sigma when keep_close <= 0), cost weight exp(-d^2 / 2 s^2);
 * group: -g_weight exp(-(d - len)^2 / 2 g_sigma^2) where above keep_min; each pair's
 * cost split over both triangles. Every unordered target pair is visited once (a < b)
 * and writes both (i, j) and (j, i): visiting a in order keeps every row sorted.
 * With indices == NULL only counts row lengths into indptr[1..M]; else fills (indptr
 * holds the prefix sums; cursor (M,) is scratch). */
HOT void ct_pair_rows(const double *pos, const i64 *starts, const i64 *sizes, i64 n,
                      const i64 *near_ptr, const i64 *near, const i64 *edge_ptr,
                      const i64 *edge_to, const double *edge_len, const double *anchor,
                      int prox, double sigma, double cutoff, double weight, double keep_close,
                      int group, double g_sigma, double g_weight, double keep_min,
                      i64 *indptr, i64 *indices, double *data, i64 *cursor, double *box) {
    const i64 m = starts[n - 1] + sizes[n - 1];
    for (i64 b = 0; b < n; b++) {  /* each target's candidates' bounding box */
        double x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY;
        for (i64 j = starts[b]; j < starts[b] + sizes[b]; j++) {
            double x = pos[2 * j], y = pos[2 * j + 1];
            x0 = x < x0 ? x : x0;
            x1 = x > x1 ? x : x1;
            y0 = y < y0 ? y : y0;
            y1 = y > y1 ? y : y1;
        }
        box[4 * b] = x0;
        box[4 * b + 1] = x1;
        box[4 * b + 2] = y0;
        box[4 * b + 3] = y1;
    }
    if (indices)
        for (i64 i = 0; i < m; i++) cursor[i] = indptr[i];
    const double two_g2 = 2.0 * g_sigma * g_sigma;
    for (i64 a = 0; a < n; a++) {
        i64 p = near_ptr[a], q = edge_ptr[a];
        const i64 pe = near_ptr[a + 1], qe = edge_ptr[a + 1];
        while (p < pe || q < qe) {
            i64 b, lo = 0, hi = 0;
            if (q >= qe || (p < pe && near[p] < edge_to[q])) {
                b = near[p++];
            } else {
                b = edge_to[q];
                lo = q;
                while (q < qe && edge_to[q] == b) q++;
                hi = q;
                if (p < pe && near[p] == b) p++;
            }
            if (b <= a) continue;
            if (!group) hi = lo;
            double s = sigma;
            if (keep_close > 0) {
                double dx = anchor[2 * a] - anchor[2 * b], dy = anchor[2 * a + 1] - anchor[2 * b + 1];
                double d = sqrt(dx * dx + dy * dy) / keep_close;
                d = d > 0.5 ? d : 0.5;
                s = sigma < d ? sigma : d;
            }
            const double lim = prox ? (cutoff * s) * (cutoff * s) : -1.0, s2 = 2.0 * s * s;
            const int grouped = hi > lo;
            for (i64 i = starts[a]; i < starts[a] + sizes[a]; i++) {
                const double xi = pos[2 * i], yi = pos[2 * i + 1];
                if (!grouped) {  /* is b's nearest candidate within reach? */
                    double gx = box[4 * b] - xi, gy = box[4 * b + 2] - yi;
                    double hx = xi - box[4 * b + 1], hy = yi - box[4 * b + 3];
                    gx = gx > hx ? gx : hx;
                    gy = gy > hy ? gy : hy;
                    gx = gx > 0 ? gx : 0;
                    gy = gy > 0 ? gy : 0;
                    if (gx * gx + gy * gy > lim) continue;
                }
                for (i64 j = starts[b]; j < starts[b] + sizes[b]; j++) {
                    const double dx = xi - pos[2 * j], dy = yi - pos[2 * j + 1];
                    const double d2 = dx * dx + dy * dy;
                    double v = 0.0;
                    int hit = 0;
                    if (d2 <= lim) {
                        if (indices) v += 0.5 * (weight * exp(-d2 / s2));
                        hit = 1;
                    }
                    for (i64 e = lo; e < hi; e++) {
                        double dd = sqrt(d2) - edge_len[e];
                        double g = exp(-(dd * dd) / two_g2);
                        if (g > keep_min) {
                            v += 0.5 * (-g_weight * g);
                            hit = 1;
                        }
                    }
                    if (!hit) continue;
                    if (indices) {
                        indices[cursor[i]] = j;
                        data[cursor[i]++] = v;
                        indices[cursor[j]] = i;
                        data[cursor[j]++] = v;
                    } else {
                        indptr[i + 1]++;
                        indptr[j + 1]++;
                    }
                }
            }
        }
    }
}

/* ------------------------------------------------------------------ candidates */

/* The paper's candidate speed-up for N targets. Per target t, over its window's cost
 * map rowcost[t, u] + colcost[t, v] - response[t, u, v] (u the row, v the column) inside
 * its search region |u - W/2|, |v - W/2| <= r[t]: the `extrema` lowest local minima (a
 * cell no greater than any of its 3x3 neighbours in the region; ties by raster order;
 * the region's lowest cell fills in for missing ones) and a 3x3 grid of `step` px
 * around each, clipped into the region; each target's distinct cells in raster order.
 * Writes out_rc (M, 2) (col, row), out_cost (M,), out_score (M,) (the response),
 * sizes (N,); returns M, or -1 for unsupported sizes. Capacity: N * 9 * extrema. */
HOT i64 ct_select_candidates(const float *response, i64 n, i64 w, const double *rowcost,
                             const double *colcost, const i64 *r, i64 extrema, i64 step,
                             i64 *out_rc, double *out_cost, double *out_score, i64 *sizes) {
    if (w > MAXW || extrema > 16 || extrema < 1) return -1;
    const i64 half = w / 2;
    double *cost = malloc(sizeof(double) * w * w);  /* one target's search region */
    if (!cost) return -2;
    i64 keys[16 * 9];
    i64 total = 0;
    for (i64 t = 0; t < n; t++) {
        const i64 rt = r[t], lo = half - rt, side = 2 * rt + 1;
        const float *resp = response + t * w * w;
        for (i64 u = 0; u < side; u++) {
            const double rc = rowcost[t * w + lo + u];
            for (i64 v = 0; v < side; v++)
                cost[u * side + v] = rc + colcost[t * w + lo + v] - (double)resp[(lo + u) * w + lo + v];
        }
        /* the `extrema` lowest local minima, ties by raster order */
        i64 best_idx[16];
        double best_val[16];
        i64 found = 0, arg = 0;
        for (i64 u = 0; u < side; u++) {
            for (i64 v = 0; v < side; v++) {
                const double c = cost[u * side + v];
                if (c < cost[arg]) arg = u * side + v;
                int local = 1;
                for (i64 du = -1; du <= 1 && local; du++) {
                    const i64 uu = u + du;
                    if (uu < 0 || uu >= side) continue;
                    for (i64 dv = -1; dv <= 1; dv++) {
                        const i64 vv = v + dv;
                        if (vv < 0 || vv >= side) continue;
                        if (cost[uu * side + vv] < c) { local = 0; break; }
                    }
                }
                if (!local || !(c < INFINITY)) continue;
                i64 k = found < extrema ? found++ : extrema;
                if (k == extrema) {
                    if (!(c < best_val[extrema - 1])) continue;
                    k = extrema - 1;
                }
                while (k > 0 && best_val[k - 1] > c) {  /* insertion: equal values keep order */
                    best_val[k] = best_val[k - 1];
                    best_idx[k] = best_idx[k - 1];
                    k--;
                }
                best_val[k] = c;
                best_idx[k] = u * side + v;
            }
        }
        for (i64 k = found; k < extrema; k++) best_idx[k] = arg;
        /* 3x3 samples around each, clipped into the region, as window keys row * w + col */
        i64 nk = 0;
        for (i64 k = 0; k < extrema; k++) {
            const i64 u0 = best_idx[k] / side, v0 = best_idx[k] % side;
            for (i64 du = -1; du <= 1; du++) {
                for (i64 dv = -1; dv <= 1; dv++) {
                    i64 u = u0 + du * step, v = v0 + dv * step;
                    u = u < 0 ? 0 : (u >= side ? side - 1 : u);
                    v = v < 0 ? 0 : (v >= side ? side - 1 : v);
                    i64 key = (lo + u) * w + lo + v, q = nk++;
                    while (q > 0 && keys[q - 1] > key) { keys[q] = keys[q - 1]; q--; }
                    keys[q] = key;
                }
            }
        }
        i64 count = 0;
        for (i64 q = 0; q < nk; q++) {
            if (q > 0 && keys[q] == keys[q - 1]) continue;
            const i64 row = keys[q] / w, col = keys[q] % w;
            out_rc[2 * total] = col;
            out_rc[2 * total + 1] = row;
            out_cost[total] = cost[(row - lo) * side + (col - lo)];
            out_score[total] = (double)resp[row * w + col];
            total++;
            count++;
        }
        sizes[t] = count;
    }
    free(cost);
    return total;
}

/* ------------------------------------------------------------------ solver */

/* The coupling graph of a BQP's blocks from Q (CSR with int32 indices, n x n): for each block a, the
 * distinct other blocks b with a nonzero Q_ij, i in a, j in b, sorted, into
 * gptr (B + 1) / gidx (capacity nnz); stamp (B,) scratch. Returns the number of stored
 * entries of Q inside one block (any value). */
HOT i64 ct_block_graph(const int32_t *indptr, const int32_t *indices, const double *data,
                       const i64 *block_of, const i64 *starts, const i64 *sizes, i64 nb,
                       i64 *gptr, i64 *gidx, i64 *stamp) {
    i64 within = 0, k = 0;
    for (i64 b = 0; b < nb; b++) stamp[b] = -1;
    gptr[0] = 0;
    for (i64 a = 0; a < nb; a++) {
        const i64 first = k;
        for (i64 i = starts[a]; i < starts[a] + sizes[a]; i++) {
            for (i64 e = indptr[i]; e < indptr[i + 1]; e++) {
                const i64 b = block_of[indices[e]];
                if (b == a) {
                    within++;
                    continue;
                }
                if (data[e] == 0.0 || stamp[b] == a) continue;
                stamp[b] = a;
                i64 q = k++;
                while (q > first && gidx[q - 1] > b) {  /* rows are mostly sorted already */
                    gidx[q] = gidx[q - 1];
                    q--;
                }
                gidx[q] = b;
            }
        }
        gptr[a + 1] = k;
    }
    return within;
}

/* y = A x for CSR A (n rows), each row summed in stored order from 0.0 */
static void csr_mul(const int32_t *indptr, const int32_t *indices, const double *data,
                    const double *x, i64 n, double *y) {
    for (i64 i = 0; i < n; i++) {
        double sum = 0.0;
        for (i64 e = indptr[i]; e < indptr[i + 1]; e++) sum += data[e] * x[indices[e]];
        y[i] = sum;
    }
}

/* y = A x for a CSR matrix A of n rows (int32 indices, nnz entries stored) and x of m
   entries: each row's products summed in stored order from 0.0, as scipy's csr_matvec
   does (the same bits; no contraction). 1 when the arrays disagree (nothing read
   beyond them). */
int ct_csr_matvec(const int32_t *indptr, const int32_t *indices, const double *data,
                  const double *x, i64 n, i64 m, i64 nnz, double *y) {
    if (n > 0 && (indptr[0] < 0 || indptr[n] > nnz)) return 1;
    for (i64 i = 0; i < n; i++)
        if (indptr[i + 1] < indptr[i]) return 1;
    if (n > 0)  /* a column beyond x: refused, not read */
        for (i64 e = indptr[0]; e < indptr[n]; e++)
            if (indices[e] < 0 || indices[e] >= m) return 1;
    csr_mul(indptr, indices, data, x, n, y);
    return 0;
}

/* Q[r, c] of a CSR matrix with sorted int32 column indices (0 where not stored). */
static inline double csr_at(const int32_t *indptr, const int32_t *indices, const double *data,
                            i64 r, i64 c) {
    i64 lo = indptr[r], hi = indptr[r + 1];
    while (lo < hi) {
        const i64 mid = (lo + hi) / 2;
        if (indices[mid] < c) lo = mid + 1;
        else hi = mid;
    }
    return lo < indptr[r + 1] && indices[lo] == c ? data[lo] : 0.0;
}

/* Joint moves of coupled block pairs (the local search's pair round). For each edge
 * (ea, eb) of `edges` (E, 2) and every pair of labels ja = top[ea, p], jb = top[eb, q]
 * (top (B, k) global indices, p-major order), the change of f when both move from their
 * chosen ka, kb: (a[ja] - a[ka]) + (a[jb] - a[kb]) + 2 ((Q[ja,jb] - Q[ja,kb]) - Q[ka,jb]
 * + Q[ka,kb]); writes the first best pair's labels and minus its change (the gain). */
HOT void ct_pair_moves(const int32_t *indptr, const int32_t *indices, const double *data,
                       const double *a, const i64 *choice, const i64 *top, i64 k,
                       const i64 *edges, i64 ne, i64 *best_a, i64 *best_b, double *gain) {
    for (i64 e = 0; e < ne; e++) {
        const i64 ea = edges[2 * e], eb = edges[2 * e + 1];
        const i64 ka = choice[ea], kb = choice[eb];
        const double qkk = csr_at(indptr, indices, data, ka, kb);
        double best = INFINITY;
        i64 pa = ka, pb = kb;
        for (i64 p = 0; p < k; p++) {
            const i64 ja = top[ea * k + p];
            const double qjk = csr_at(indptr, indices, data, ja, kb);
            for (i64 q = 0; q < k; q++) {
                const i64 jb = top[eb * k + q];
                const double cross = ((csr_at(indptr, indices, data, ja, jb) - qjk)
                                      - csr_at(indptr, indices, data, ka, jb)) + qkk;
                const double d = ((a[ja] - a[ka]) + (a[jb] - a[kb])) + 2.0 * cross;
                if (d < best) {
                    best = d;
                    pa = ja;
                    pb = jb;
                }
            }
        }
        best_a[e] = pa;
        best_b[e] = pb;
        gain[e] = -best;
    }
}

/* Neighbourhood motion (Dynamics.neighbour_prediction): entries (i[e], j[e], w[e]) of
 * the coherent neighbour pairs, both ways, sorted by row i then distance (m entries);
 * each row keeps its first k, normalises their weights by their sum (summed in that
 * order from 0.0, as numpy's bincount), and takes the weighted sum of its neighbours'
 * velocities vel (n, 2) in ascending j (as scipy's csr_matvecs of the CSR these make:
 * each product added to 0.0 in turn). out (n, 2) = pos + that sum for a row with
 * neighbours, pos + its own velocity otherwise. `order` is scratch for k entries.
 * 1 when the entries are not sorted by row or an index is beyond n. */
int ct_neighbour_motion(const i64 *i, const i64 *j, const double *w, i64 m, i64 k, i64 n,
                        const double *pos, const double *vel, double *out, i64 *order) {
    for (i64 r = 0; r < n; r++) {
        out[2 * r] = pos[2 * r] + vel[2 * r];
        out[2 * r + 1] = pos[2 * r + 1] + vel[2 * r + 1];
    }
    i64 e = 0;
    while (e < m) {
        const i64 r = i[e];
        if (r < 0 || r >= n) return 1;
        i64 end = e;
        while (end < m && i[end] == r) end++;
        const i64 take = end - e < k ? end - e : k;
        if (take <= 0) { e = end; continue; }
        double sum = 0.0;
        for (i64 q = 0; q < take; q++) {
            const i64 c = j[e + q];
            if (c < 0 || c >= n) return 1;
            sum += w[e + q];
            /* insertion by column: the row's entries in ascending j */
            i64 p = q;
            while (p > 0 && j[order[p - 1]] > c) {
                order[p] = order[p - 1];
                p--;
            }
            order[p] = e + q;
        }
        double y0 = 0.0, y1 = 0.0;
        for (i64 q = 0; q < take; q++) {
            const i64 f = order[q];
            const double a = w[f] / sum;
            y0 += a * vel[2 * j[f]];
            y1 += a * vel[2 * j[f] + 1];
        }
        out[2 * r] = pos[2 * r] + y0;
        out[2 * r + 1] = pos[2 * r + 1] + y1;
        e = end;
    }
    for (i64 q = 1; q < m; q++)
        if (i[q] < i[q - 1]) return 1;
    return 0;
}

/* y (n,) = the diagonal of the CSR matrix (n rows, columns at least n): each row's
 * stored entries in column i summed in storage order (scipy's csr_diagonal). Returns 0,
 * or 1 when the CSR arrays disagree. */
int ct_csr_diagonal(const int32_t *indptr, const int32_t *indices, const double *data, i64 n,
                    i64 nnz, double *y) {
    if (n > 0 && (indptr[0] < 0 || indptr[n] > nnz)) return 1;
    for (i64 i = 0; i < n; i++) {
        if (indptr[i + 1] < indptr[i]) return 1;
        double d = 0.0;
        for (i64 q = indptr[i]; q < indptr[i + 1]; q++)
            if (indices[q] == i) d += data[q];
        y[i] = d;
    }
    return 0;
}

/* ------------------------------------------------------------------ local search */

typedef struct {
    double gain;
    i64 index;
} ranked;

static int by_gain(const void *pa, const void *pb) {
    const ranked *a = (const ranked *)pa, *b = (const ranked *)pb;
    if (a->gain < b->gain) return -1;
    if (a->gain > b->gain) return 1;
    return (a->index > b->index) - (a->index < b->index);
}

/* rank[q] of each of the m moves (gain[q], q) by gain, then index (lexsort's order) */
static void rank_moves(const double *gain, i64 m, ranked *buf, i64 *rank) {
    for (i64 q = 0; q < m; q++) {
        buf[q].gain = gain[q];
        buf[q].index = q;
    }
    qsort(buf, (size_t)m, sizeof(ranked), by_gain);
    for (i64 q = 0; q < m; q++) rank[buf[q].index] = q;
}

/* near[b]: the largest of top[] over block b and the blocks coupled to it */
static void closed_max(const i64 *top, const i64 *gptr, const i64 *gidx, i64 nb, i64 *near) {
    for (i64 b = 0; b < nb; b++) {
        i64 m = top[b];
        for (i64 e = gptr[b]; e < gptr[b + 1]; e++)
            if (top[gidx[e]] > m) m = top[gidx[e]];
        near[b] = m;
    }
}

/* The BQP's local search (crowdtrack.bqp.rounding._improve), bit for bit: rounds of the
 * best single-block moves whose gain ranks above every coupled block's, with
 * a = (c + 2 Q x) + diag [- 2 Qw x]; when none helps, joint moves of coupled block pairs
 * among each block's k best labels (ct_pair_moves), with the same rule; at most
 * max_rounds rounds. Q: CSR with sorted int32 indices (n x n); Qw: CSR or NULL (no pair
 * inside a block); graph (gptr, gidx): each block's coupled blocks; edges (ne, 2): its
 * pairs a < b in row-major order. choice (nb,) global indices, changed in place.
 * Returns the moves made, or -2 without memory. */
i64 ct_local_search(const int32_t *indptr, const int32_t *indices, const double *data,
                    const int32_t *wptr, const int32_t *widx, const double *wdata,
                    const double *c, const double *diag, i64 n,
                    const i64 *starts, const i64 *sizes, i64 nb,
                    const i64 *gptr, const i64 *gidx, const i64 *edges, i64 ne,
                    i64 k, i64 max_rounds, i64 *choice) {
    const i64 kk = k < 1 ? 1 : k;
    const i64 most = nb > ne ? nb : ne;
    double *x = calloc((size_t)(n ? n : 1), sizeof(double));
    double *a = malloc(sizeof(double) * (size_t)(n ? n : 1));
    double *w = malloc(sizeof(double) * (size_t)(n ? n : 1));
    i64 *best = malloc(sizeof(i64) * (size_t)(nb ? nb : 1));
    i64 *top = malloc(sizeof(i64) * (size_t)(nb ? nb : 1));
    i64 *near = malloc(sizeof(i64) * (size_t)(nb ? nb : 1));
    i64 *labels = malloc(sizeof(i64) * (size_t)(nb ? nb : 1) * (size_t)kk);
    i64 *move = malloc(sizeof(i64) * (size_t)(most ? most : 1));
    double *gain = malloc(sizeof(double) * (size_t)(most ? most : 1));
    i64 *rank = malloc(sizeof(i64) * (size_t)(most ? most : 1));
    ranked *buf = malloc(sizeof(ranked) * (size_t)(most ? most : 1));
    i64 *pa = malloc(sizeof(i64) * (size_t)(ne ? ne : 1));
    i64 *pb = malloc(sizeof(i64) * (size_t)(ne ? ne : 1));
    double *pg = malloc(sizeof(double) * (size_t)(ne ? ne : 1));
    i64 moves = -2;
    if (!x || !a || !w || !best || !top || !near || !labels || !move || !gain || !rank
        || !buf || !pa || !pb || !pg)
        goto done;
    moves = 0;
    for (i64 round = 0; round < max_rounds; round++) {
        for (i64 b = 0; b < nb; b++) x[choice[b]] = 1.0;
        csr_mul(indptr, indices, data, x, n, a);
        for (i64 i = 0; i < n; i++) a[i] = (c[i] + 2.0 * a[i]) + diag[i];
        if (wptr != NULL) {
            csr_mul(wptr, widx, wdata, x, n, w);
            for (i64 i = 0; i < n; i++) a[i] = a[i] - 2.0 * w[i];
        }
        for (i64 b = 0; b < nb; b++) x[choice[b]] = 0.0;
        /* single moves: each block to its first least a */
        i64 m = 0;
        for (i64 b = 0; b < nb; b++) {
            i64 j = starts[b];
            for (i64 i = starts[b] + 1; i < starts[b] + sizes[b]; i++)
                if (a[i] < a[j]) j = i;
            best[b] = j;
            const double ac = a[choice[b]], ab = a[j];
            const double g = ac - ab;
            if (g > 1e-12 * ((fabs(ac) + fabs(ab)) + 1.0)) {
                move[m] = b;
                gain[m] = g;
                m++;
            }
        }
        if (m) {
            rank_moves(gain, m, buf, rank);
            for (i64 b = 0; b < nb; b++) top[b] = -1;
            for (i64 q = 0; q < m; q++) top[move[q]] = rank[q];
            closed_max(top, gptr, gidx, nb, near);
            for (i64 q = 0; q < m; q++)
                if (rank[q] >= near[move[q]]) {
                    choice[move[q]] = best[move[q]];
                    moves++;
                }
            continue;
        }
        if (k < 2 || ne == 0) break;
        /* joint moves of coupled pairs among each block's k best labels (a, then index) */
        for (i64 b = 0; b < nb; b++) {
            i64 *lab = labels + b * k;
            i64 have = 0;
            for (i64 i = starts[b]; i < starts[b] + sizes[b]; i++) {
                /* insert i among the best `have` by (a, index), keeping at most k */
                i64 p = have < k ? have : k;
                if (p == k && !(a[i] < a[lab[k - 1]])) continue;
                while (p > 0 && a[i] < a[lab[p - 1]]) {
                    if (p < k) lab[p] = lab[p - 1];
                    p--;
                }
                lab[p] = i;
                if (have < k) have++;
            }
            for (i64 q = have; q < k; q++) lab[q] = choice[b];
        }
        ct_pair_moves(indptr, indices, data, a, choice, labels, k, edges, ne, pa, pb, pg);
        m = 0;
        for (i64 e = 0; e < ne; e++) {
            const double sa = fabs(a[choice[edges[2 * e]]]);
            const double sb = fabs(a[choice[edges[2 * e + 1]]]);
            if (pg[e] > 1e-12 * ((sa + sb) + 1.0)) {
                move[m] = e;
                gain[m] = pg[e];
                m++;
            }
        }
        if (!m) break;
        rank_moves(gain, m, buf, rank);
        for (i64 b = 0; b < nb; b++) top[b] = -1;
        for (i64 q = 0; q < m; q++) {
            const i64 ea = edges[2 * move[q]], eb = edges[2 * move[q] + 1];
            if (rank[q] > top[ea]) top[ea] = rank[q];
            if (rank[q] > top[eb]) top[eb] = rank[q];
        }
        closed_max(top, gptr, gidx, nb, near);
        i64 made = 0;
        for (i64 q = 0; q < m; q++) {
            const i64 e = move[q], ea = edges[2 * e], eb = edges[2 * e + 1];
            const i64 bound = near[ea] > near[eb] ? near[ea] : near[eb];
            if (rank[q] >= bound) {
                choice[ea] = pa[e];
                choice[eb] = pb[e];
                made++;
            }
        }
        if (!made) break;
        moves += made;
    }
done:
    free(x); free(a); free(w); free(best); free(top); free(near); free(labels);
    free(move); free(gain); free(rank); free(buf); free(pa); free(pb); free(pg);
    return moves;
}

/* ------------------------------------------------------------------ the module */

/* One argument: an array's data, an integer or a float. */
typedef union {
    void *p;
    i64 n;
    double x;
} slot;

/* What a call parsed: its arguments, each array's element count, and the converted
 * copies it made (released after the kernel). */
typedef struct {
    slot v[32];
    i64 len[32];
    PyObject *held[32];
    int n_held;
} call;

static void release(call *k) {
    for (int i = 0; i < k->n_held; i++) Py_DECREF(k->held[i]);
    k->n_held = 0;
}

static const char *type_name(int t) {
    switch (t) {
    case NPY_BOOL: return "bool";
    case NPY_FLOAT32: return "float32";
    case NPY_FLOAT64: return "float64";
    case NPY_COMPLEX64: return "complex64";
    case NPY_COMPLEX128: return "complex128";
    case NPY_INT64: return "int64";
    case NPY_INT32: return "int32";
    case NPY_UINT8: return "uint8";
    default: return "another dtype";
    }
}

/* The name of argument i of names ("a,b,c") into buf. */
static const char *arg_name(const char *names, int i, char *buf, size_t size) {
    const char *p = names;
    for (int k = 0; k < i && p; k++) {
        p = strchr(p, ',');
        if (p) p++;
    }
    if (!p) return "?";
    size_t len = strcspn(p, ",");
    if (len >= size) len = size - 1;
    memcpy(buf, p, len);
    buf[len] = 0;
    return buf;
}

/* Parse args by fmt, one character an argument:
 *   f c k e  float32 / complex64 / int64 / float64 array read, as it is (else a TypeError
 *            naming the argument: a copy there would be a caller's mistake)
 *   g d q i  float32 / float64 / int64 / int32 array read, converted when need be (as
 *            numpy.ascontiguousarray(a, dtype) does; to int32 only from values that fit)
 *   F C D Q  float32 / complex64 / float64 / int64 array written: as it is, and writable
 *   n x      an integer (int64) / a float (double)
 * an array code followed by '?' may be None (a NULL pointer, length 0). Returns 0, or -1
 * with the exception set and nothing held. */
static int parse(const char *fn, const char *fmt, const char *names, PyObject *const *args,
                 Py_ssize_t nargs, call *k) {
    Py_ssize_t want = 0;
    for (const char *c = fmt; *c; c++)
        if (*c != '?') want++;
    k->n_held = 0;
    if (nargs != want || want > 32) {
        PyErr_Format(PyExc_TypeError, "%s: %zd arguments, expected %zd", fn, nargs, want);
        return -1;
    }
    char buf[64];
    int i = 0;
    for (const char *c = fmt; *c; c++) {
        if (*c == '?') continue;
        PyObject *o = args[i];
        int t = -1, writes = 0, converts = 0;
        switch (*c) {
        case 'n': {
            long long v = PyLong_AsLongLong(o);
            if (v == -1 && PyErr_Occurred()) goto fail;
            k->v[i++].n = (i64)v;
            continue;
        }
        case 'x': {
            double v = PyFloat_AsDouble(o);
            if (v == -1.0 && PyErr_Occurred()) goto fail;
            k->v[i++].x = v;
            continue;
        }
        case 'f': t = NPY_FLOAT32; break;
        case 'c': t = NPY_COMPLEX64; break;
        case 'k': t = NPY_INT64; break;
        case 'e': t = NPY_FLOAT64; break;
        case 'g': t = NPY_FLOAT32; converts = 1; break;
        case 'd': t = NPY_FLOAT64; converts = 1; break;
        case 'q': t = NPY_INT64; converts = 1; break;
        case 'i': t = NPY_INT32; converts = 1; break;
        case 'F': t = NPY_FLOAT32; writes = 1; break;
        case 'C': t = NPY_COMPLEX64; writes = 1; break;
        case 'D': t = NPY_FLOAT64; writes = 1; break;
        case 'Q': t = NPY_INT64; writes = 1; break;
        default:
            PyErr_Format(PyExc_SystemError, "%s: bad format %s", fn, fmt);
            goto fail;
        }
        if (c[1] == '?' && o == Py_None) {
            k->v[i].p = NULL;
            k->len[i++] = 0;
            continue;
        }
        if (PyArray_Check(o)) {
            PyArrayObject *a = (PyArrayObject *)o;
            const int fits = PyArray_EquivTypenums(PyArray_TYPE(a), t)
                             && PyArray_IS_C_CONTIGUOUS(a) && PyArray_ISALIGNED(a)
                             && PyArray_ISNOTSWAPPED(a);
            if (fits && (!writes || PyArray_ISWRITEABLE(a))) {
                k->v[i].p = PyArray_DATA(a);
                k->len[i++] = (i64)PyArray_SIZE(a);
                continue;
            }
            if (!converts) {
                PyErr_Format(PyExc_TypeError,
                             "%s: %s: expected a C-contiguous%s %s array, got %s%s%s", fn,
                             arg_name(names, i, buf, sizeof buf), writes ? " writable" : "",
                             type_name(t), type_name(PyArray_TYPE(a)),
                             PyArray_IS_C_CONTIGUOUS(a) ? "" : " strided",
                             PyArray_ISWRITEABLE(a) ? "" : " read-only");
                goto fail;
            }
            if (t == NPY_INT32 && PyArray_ISINTEGER(a) && PyArray_ITEMSIZE(a) > 4) {
                /* int64 CSR indices to int32: only values that fit (2**31 or more stored
                 * entries are beyond the kernels) */
                PyObject *lo = PyArray_Min(a, NPY_RAVEL_AXIS, NULL);
                PyObject *hi = lo ? PyArray_Max(a, NPY_RAVEL_AXIS, NULL) : NULL;
                long long l = lo && PyArray_SIZE(a) ? PyLong_AsLongLong(lo) : 0;
                long long u = hi && PyArray_SIZE(a) ? PyLong_AsLongLong(hi) : 0;
                Py_XDECREF(lo);
                Py_XDECREF(hi);
                if (PyErr_Occurred()) goto fail;
                if (l < INT32_MIN || u > INT32_MAX) {
                    PyErr_Format(PyExc_ValueError,
                                 "%s: %s: values beyond int32 (a CSR matrix of 2**31 or more "
                                 "stored entries is beyond the kernels)", fn,
                                 arg_name(names, i, buf, sizeof buf));
                    goto fail;
                }
            }
        } else if (!converts) {
            PyErr_Format(PyExc_TypeError, "%s: %s: expected a %s array, got %s", fn,
                         arg_name(names, i, buf, sizeof buf), type_name(t),
                         Py_TYPE(o)->tp_name);
            goto fail;
        }
        PyObject *a = PyArray_FROM_OTF(o, t, NPY_ARRAY_IN_ARRAY | NPY_ARRAY_FORCECAST);
        if (!a) goto fail;
        k->held[k->n_held++] = a;
        k->v[i].p = PyArray_DATA((PyArrayObject *)a);
        k->len[i++] = (i64)PyArray_SIZE((PyArrayObject *)a);
    }
    return 0;
fail:
    release(k);
    return -1;
}

/* The kernel's result as an int, after running it without the GIL. */
#define RUN(expr)                                                           \
    do {                                                                    \
        i64 rc_;                                                            \
        Py_BEGIN_ALLOW_THREADS rc_ = (i64)(expr);                           \
        Py_END_ALLOW_THREADS release(&k);                                   \
        return PyLong_FromLongLong((long long)rc_);                         \
    } while (0)

#define RUN_VOID(stmt)                                                      \
    do {                                                                    \
        Py_BEGIN_ALLOW_THREADS stmt;                                        \
        Py_END_ALLOW_THREADS release(&k);                                   \
        return PyLong_FromLong(0);                                          \
    } while (0)

#define FUNC(name) \
    static PyObject *py_##name(PyObject *self, PyObject *const *args, Py_ssize_t nargs)

#define PARSE(name, fmt, names) \
    call k;                     \
    if (parse(#name, fmt, names, args, nargs, &k)) return NULL

#define A(i, type) ((type *)k.v[i].p)
#define N(i) (k.v[i].n)
#define X(i) (k.v[i].x)
#define LEN(i) (k.len[i])

/* a ValueError after the arguments are released */
static PyObject *refuse(call *k, const char *text) {
    release(k);
    PyErr_SetString(PyExc_ValueError, text);
    return NULL;
}

FUNC(cut_windowed) {
    PARSE(cut_windowed, "fnnnqqnnfFF", "image,hi,wi,nc,cx,cy,n,w,hann,out,norms");
    const i64 n = N(6), w = N(7), nc = N(3);
    if (LEN(0) != N(1) * N(2) * nc || LEN(4) != n || LEN(5) != n || LEN(8) != w * w
        || LEN(9) != n * nc * w * w || LEN(10) != n)
        return refuse(&k, "cut_windowed: the image, centres, window and outputs disagree");
    RUN(ct_cut_windowed(A(0, float), N(1), N(2), nc, A(4, i64), A(5, i64), n, w,
                        A(8, float), A(9, float), A(10, float)));
}

FUNC(window_patches) {
    PARSE(window_patches, "gnnnfFF", "patches,n,w,nc,hann,out,norms");
    const i64 n = N(1), w = N(2), nc = N(3);
    if (LEN(0) != n * w * w * nc || LEN(4) != w * w || LEN(5) != n * nc * w * w
        || LEN(6) != n)
        return refuse(&k, "window_patches: the patches, window and outputs disagree");
    RUN(ct_window_patches(A(0, float), n, w, nc, A(4, float), A(5, float), A(6, float)));
}

FUNC(cross_power) {
    PARSE(cross_power, "ccnnnC", "zf,xf,n,nc,m,out");
    const i64 n = N(2), nc = N(3), m = N(4);
    if (LEN(0) != n * nc * m || LEN(1) != n * nc * m || LEN(5) != n * m)
        return refuse(&k, "cross_power: the spectra and the output disagree");
    RUN_VOID(ct_cross_power(A(0, float), A(1, float), n, nc, m, A(5, float)));
}

FUNC(auto_power) {
    PARSE(auto_power, "cnnnC", "zf,n,nc,m,out");
    const i64 n = N(1), nc = N(2), m = N(3);
    if (LEN(0) != n * nc * m || LEN(4) != n * m)
        return refuse(&k, "auto_power: the spectra and the output disagree");
    RUN_VOID(ct_auto_power(A(0, float), n, nc, m, A(4, float)));
}

FUNC(model_norms) {
    PARSE(model_norms, "cnnnnfF", "xf,n,nc,w,h,parseval,out");
    const i64 n = N(1), nc = N(2), w = N(3), h = N(4);
    if (LEN(0) != n * nc * w * h || LEN(5) < h || LEN(6) != n)
        return refuse(&k, "model_norms: the spectra, weights and output disagree");
    RUN(ct_model_norms(A(0, float), n, nc, w, h, A(5, float), A(6, float)));
}

FUNC(blend_model) {
    PARSE(blend_model, "CFFqnnnncfgfn",
          "xfc,alphaf,xx,rows,k,nc,w,h,new_xf,new_alpha,rates,parseval,targets");
    const i64 kk = N(4), nc = N(5), w = N(6), h = N(7), rows = N(12);
    if (LEN(3) != kk || LEN(10) != kk || LEN(8) != kk * nc * w * h || LEN(9) != kk * w * h
        || LEN(0) != rows * nc * w * h || LEN(1) != rows * w * h || LEN(2) != rows
        || LEN(11) < h)
        return refuse(&k, "blend_model: rows, rates and new models disagree in length");
    const i64 *r = A(3, i64);
    for (i64 q = 0; q < kk; q++)
        if (r[q] < 0 || r[q] >= rows) {
            release(&k);
            PyErr_SetString(PyExc_IndexError, "blend_model: row out of range");
            return NULL;
        }
    RUN(ct_blend_model(A(0, float), A(1, float), A(2, float), r, kk, nc, w, h, A(8, float),
                       A(9, float), A(10, float), A(11, float)));
}

FUNC(gauss_arg) {
    PARSE(gauss_arg, "Fggnx", "xz,xx,zz,n,scale");
    const i64 n = N(3);
    if (LEN(1) != n || LEN(2) != n || (n ? LEN(0) % n : LEN(0)) != 0)
        return refuse(&k, "gauss_arg: norms and correlations differ in length");
    RUN_VOID(ct_gauss_arg(A(0, float), A(1, float), A(2, float), n, n ? LEN(0) / n : 0,
                          (float)X(4)));
}

FUNC(pair_rows) {
    PARSE(pair_rows, "dqqqqqqddnxxxxnxxx",
          "pos,starts,sizes,near_ptr,near,edge_ptr,edge_to,edge_len,anchor,prox,sigma,"
          "cutoff,weight,keep_close,group,g_sigma,g_weight,keep_min");
    const i64 n = LEN(2), m = LEN(0) / 2;
    i64 total = 0;
    const i64 *sizes = A(2, i64);
    for (i64 q = 0; q < n; q++) total += sizes[q];
    if (LEN(0) % 2 || LEN(1) != n || LEN(3) != n + 1 || LEN(5) != n + 1 || LEN(8) != 2 * n
        || total != m)
        return refuse(&k, "pair_rows: targets, candidates and neighbour lists disagree");
    npy_intp dm = m + 1;
    PyArrayObject *indptr = (PyArrayObject *)PyArray_ZEROS(1, &dm, NPY_INT64, 0);
    i64 *cursor = malloc(sizeof(i64) * (size_t)(m > 0 ? m : 1));
    double *box = malloc(sizeof(double) * (size_t)(4 * (n > 0 ? n : 1)));
    PyArrayObject *indices = NULL, *data = NULL;
    if (!indptr || !cursor || !box) goto nomem;
    i64 *ip = (i64 *)PyArray_DATA(indptr);
    if (n) {
        Py_BEGIN_ALLOW_THREADS
        ct_pair_rows(A(0, double), A(1, i64), sizes, n, A(3, i64), A(4, i64), A(5, i64),
                     A(6, i64), A(7, double), A(8, double), (int)N(9), X(10), X(11), X(12),
                     X(13), (int)N(14), X(15), X(16), X(17), ip, NULL, NULL, cursor, box);
        for (i64 q = 0; q < m; q++) ip[q + 1] += ip[q];
        Py_END_ALLOW_THREADS
    }
    npy_intp nnz = ip[m];
    indices = (PyArrayObject *)PyArray_EMPTY(1, &nnz, NPY_INT64, 0);
    data = (PyArrayObject *)PyArray_EMPTY(1, &nnz, NPY_FLOAT64, 0);
    if (!indices || !data) goto nomem;
    if (n) {
        Py_BEGIN_ALLOW_THREADS
        ct_pair_rows(A(0, double), A(1, i64), sizes, n, A(3, i64), A(4, i64), A(5, i64),
                     A(6, i64), A(7, double), A(8, double), (int)N(9), X(10), X(11), X(12),
                     X(13), (int)N(14), X(15), X(16), X(17), ip,
                     (i64 *)PyArray_DATA(indices), (double *)PyArray_DATA(data), cursor, box);
        Py_END_ALLOW_THREADS
    }
    free(cursor);
    free(box);
    release(&k);
    if (m < INT32_MAX && nnz <= INT32_MAX) {
        /* int32 indices, as scipy's csr_matrix would store them (its constructor then
         * takes them as they are: half the calls of checking and casting int64 ones) */
        npy_intp dp = m + 1;
        PyArrayObject *p32 = (PyArrayObject *)PyArray_EMPTY(1, &dp, NPY_INT32, 0);
        PyArrayObject *i32 = (PyArrayObject *)PyArray_EMPTY(1, &nnz, NPY_INT32, 0);
        if (!p32 || !i32) {
            Py_XDECREF(p32);
            Py_XDECREF(i32);
            Py_DECREF(indptr);
            Py_DECREF(indices);
            Py_DECREF(data);
            return PyErr_NoMemory();
        }
        const i64 *src = (const i64 *)PyArray_DATA(indices);
        int32_t *dst = (int32_t *)PyArray_DATA(i32), *pd = (int32_t *)PyArray_DATA(p32);
        for (npy_intp q = 0; q < nnz; q++) dst[q] = (int32_t)src[q];
        for (npy_intp q = 0; q <= m; q++) pd[q] = (int32_t)ip[q];
        Py_DECREF(indptr);
        Py_DECREF(indices);
        return Py_BuildValue("(NNN)", p32, i32, data);
    }
    return Py_BuildValue("(NNN)", indptr, indices, data);
nomem:
    free(cursor);
    free(box);
    Py_XDECREF(indptr);
    Py_XDECREF(indices);
    Py_XDECREF(data);
    release(&k);
    return PyErr_NoMemory();
}

FUNC(select_candidates) {
    PARSE(select_candidates, "gnnddqnnQDDQ",
          "response,n,w,rowcost,colcost,radius,extrema,step,rc,cost,score,sizes");
    const i64 n = N(1), w = N(2), cap = n * 9 * N(6);
    if (LEN(0) != n * w * w || LEN(3) != n * w || LEN(4) != n * w || LEN(5) != n
        || LEN(8) < 2 * cap || LEN(9) < cap || LEN(10) < cap || LEN(11) != n)
        return refuse(&k, "select_candidates: cost parts and radii disagree with the "
                          "responses");
    const i64 *r = A(5, i64);
    for (i64 q = 0; q < n; q++)
        if (r[q] < 1 || r[q] > w / 2 - 1) {
            char text[96];
            snprintf(text, sizeof text, "select_candidates: radius outside 1..%lld",
                     (long long)(w / 2 - 1));
            return refuse(&k, text);
        }
    RUN(ct_select_candidates(A(0, float), n, w, A(3, double), A(4, double), r, N(6), N(7),
                             A(8, i64), A(9, double), A(10, double), A(11, i64)));
}

FUNC(block_graph) {
    PARSE(block_graph, "iidqqqnQQQ",
          "indptr,indices,data,block_of,starts,sizes,nb,gptr,gidx,stamp");
    const i64 nb = N(6), rows = LEN(0) - 1;
    const int32_t *ip = A(0, int32_t);
    if (rows < 0 || LEN(3) != rows || LEN(4) != nb || LEN(5) != nb || LEN(7) != nb + 1
        || LEN(9) < nb || (rows >= 0 && (ip[rows] > LEN(1) || ip[rows] > LEN(2)
                                         || LEN(8) < ip[rows])))
        return refuse(&k, "block_graph: CSR arrays disagree");
    RUN(ct_block_graph(ip, A(1, int32_t), A(2, double), A(3, i64), A(4, i64), A(5, i64), nb,
                       A(7, i64), A(8, i64), A(9, i64)));
}

/* The rows n and stored entries nnz of a call's CSR arrays (arguments 0-2: indptr,
 * indices, data), whose output (argument iy) has one entry a row; -1 when refused. */
static int csr_shape(call *k, const char *fn, int iy, i64 *n, i64 *nnz) {
    *n = k->len[0] - 1;
    *nnz = k->len[1] < k->len[2] ? k->len[1] : k->len[2];
    if (*n >= 0 && k->len[iy] == *n) return 0;
    release(k);
    PyErr_Format(PyExc_ValueError, "%s: %s", fn,
                 *n < 0 ? "indptr is empty" : "y is not one entry a row");
    return -1;
}

FUNC(csr_matvec) {
    PARSE(csr_matvec, "iiddD", "indptr,indices,data,x,y");
    i64 n, nnz;
    if (csr_shape(&k, "csr_matvec", 4, &n, &nnz)) return NULL;
    RUN(ct_csr_matvec(A(0, int32_t), A(1, int32_t), A(2, double), A(3, double), n, LEN(3), nnz,
                      A(4, double)));
}

FUNC(csr_diagonal) {
    PARSE(csr_diagonal, "iidD", "indptr,indices,data,y");
    i64 n, nnz;
    if (csr_shape(&k, "csr_diagonal", 3, &n, &nnz)) return NULL;
    RUN(ct_csr_diagonal(A(0, int32_t), A(1, int32_t), A(2, double), n, nnz, A(3, double)));
}

FUNC(pair_moves) {
    PARSE(pair_moves, "iiddqqnqQQD", "indptr,indices,data,a,choice,top,k,edges,best_a,best_b,"
                                     "gain");
    const i64 kk = N(6), nb = LEN(4), ne = LEN(7) / 2, n = LEN(3);
    if (LEN(0) != n + 1 || LEN(5) != nb * kk || LEN(7) % 2 || LEN(8) != ne || LEN(9) != ne
        || LEN(10) != ne)
        return refuse(&k, "pair_moves: blocks, labels and edges disagree");
    const i64 *e = A(7, i64), *top = A(5, i64);
    for (i64 q = 0; q < 2 * ne; q++)
        if (e[q] < 0 || e[q] >= nb) return refuse(&k, "pair_moves: blocks, labels and edges "
                                                       "disagree");
    for (i64 q = 0; q < nb * kk; q++)
        if (top[q] < 0 || top[q] >= n) {
            release(&k);
            PyErr_SetString(PyExc_IndexError, "pair_moves: label out of range");
            return NULL;
        }
    RUN_VOID(ct_pair_moves(A(0, int32_t), A(1, int32_t), A(2, double), A(3, double),
                           A(4, i64), top, kk, e, ne, A(8, i64), A(9, i64), A(10, double)));
}

FUNC(neighbour_motion) {
    PARSE(neighbour_motion, "kkenddD", "i,j,w,k,pos,vel,out");
    const i64 m = LEN(0), n = LEN(4) / 2;
    if (LEN(1) != m || LEN(2) != m || LEN(4) % 2 || LEN(5) != LEN(4) || LEN(6) != LEN(4))
        return refuse(&k, "neighbour_motion: entries, positions and velocities disagree");
    const i64 take = N(3) < m ? N(3) : m;
    i64 *order = malloc(sizeof(i64) * (size_t)(take > 0 ? take : 1));
    if (!order) {
        release(&k);
        return PyErr_NoMemory();
    }
    i64 rc;
    Py_BEGIN_ALLOW_THREADS
    rc = ct_neighbour_motion(A(0, i64), A(1, i64), A(2, double), m, N(3), n, A(4, double),
                             A(5, double), A(6, double), order);
    Py_END_ALLOW_THREADS
    free(order);
    release(&k);
    return PyLong_FromLongLong((long long)rc);
}

FUNC(local_search) {
    PARSE(local_search, "iidi?i?d?ddkkkkqnnQ",
          "indptr,indices,data,wptr,widx,wdata,c,diag,starts,sizes,gptr,gidx,edges,k,"
          "max_rounds,choice");
    const i64 n = LEN(0) - 1, nb = LEN(9);
    const i64 *ch = A(15, i64), *st = A(8, i64);
    int bad = n < 0 || LEN(6) != n || LEN(7) != n || LEN(15) != nb || LEN(8) != nb
              || LEN(10) != nb + 1 || LEN(12) % 2 || (A(3, void) == NULL) != (A(4, void) == NULL)
              || (A(3, void) == NULL) != (A(5, void) == NULL);
    if (!bad && nb) {
        i64 lo = st[0];
        for (i64 b = 1; b < nb; b++) lo = st[b] < lo ? st[b] : lo;
        for (i64 b = 0; b < nb && !bad; b++) bad = ch[b] < lo || ch[b] >= n;
    }
    if (bad) return refuse(&k, "local_search: Q, c, blocks and choice disagree");
    i64 moves;
    Py_BEGIN_ALLOW_THREADS
    moves = ct_local_search(A(0, int32_t), A(1, int32_t), A(2, double), A(3, int32_t),
                            A(4, int32_t), A(5, double), A(6, double), A(7, double), n, st,
                            A(9, i64), nb, A(10, i64), A(11, i64), A(12, i64), LEN(12) / 2,
                            N(13), N(14), A(15, i64));
    Py_END_ALLOW_THREADS
    release(&k);
    if (moves == -2) return PyErr_NoMemory();
    return PyLong_FromLongLong((long long)moves);
}

#define METHOD(name, doc) {#name, (PyCFunction)(void (*)(void))py_##name, METH_FASTCALL, doc}

static PyMethodDef methods[] = {
    METHOD(cut_windowed, "ct_cut_windowed on arrays (crowdtrack.native.cut_windowed)"),
    METHOD(window_patches, "ct_window_patches on arrays"),
    METHOD(cross_power, "ct_cross_power on arrays"),
    METHOD(auto_power, "ct_auto_power on arrays"),
    METHOD(model_norms, "ct_model_norms on arrays"),
    METHOD(blend_model, "ct_blend_model on arrays, rows checked against the targets"),
    METHOD(gauss_arg, "ct_gauss_arg on arrays"),
    METHOD(pair_rows, "ct_pair_rows' two passes: (indptr, indices, data)"),
    METHOD(select_candidates, "ct_select_candidates on arrays: the candidates found"),
    METHOD(block_graph, "ct_block_graph on arrays: the entries inside one block"),
    METHOD(csr_matvec, "ct_csr_matvec on arrays"),
    METHOD(csr_diagonal, "ct_csr_diagonal on arrays"),
    METHOD(pair_moves, "ct_pair_moves on arrays"),
    METHOD(neighbour_motion, "ct_neighbour_motion on arrays (its scratch made here)"),
    METHOD(local_search, "ct_local_search on arrays: the moves made"),
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "crowdtrack._native",
    "The tracker's compiled kernels on numpy arrays (wrapped by crowdtrack.native).", -1,
    methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__native(void) {
    import_array();
    return PyModule_Create(&module);
}
