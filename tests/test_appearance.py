"""Batched appearance models against textbook single-target versions and OpenCV."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from crowdtrack.tracking.appearance import KCF, NCC
from crowdtrack.tracking.patches import extract_patches, features, fft_size

W = 32
SIZE = 12.0


# ---------------------------------------------------------------------- reference KCF


def _ref_prepare(p: np.ndarray, cos: np.ndarray) -> np.ndarray:
    p = p.astype(np.float64)
    return (p - p.mean(axis=(0, 1))) * cos[:, :, None]


def _ref_gauss(xf: np.ndarray, zf: np.ndarray, sigma: float) -> np.ndarray:
    """Henriques et al. 2015, gaussian_correlation(zf, xf) for one target, full FFTs."""
    n = xf.size
    xx = np.real(np.vdot(xf, xf)) / (n / xf.shape[2])
    zz = np.real(np.vdot(zf, zf)) / (n / zf.shape[2])
    xz = np.real(np.fft.ifft2(np.sum(zf * np.conj(xf), axis=2)))
    k = np.exp(-np.maximum(0, xx + zz - 2 * xz) / (sigma**2 * n))
    return np.fft.fft2(k)


def _ref_linear(xf: np.ndarray, zf: np.ndarray) -> np.ndarray:
    """Henriques et al. 2015, linear_correlation(zf, xf)."""
    return np.sum(zf * np.conj(xf), axis=2) / xf.size


class _RefKCF:
    """One target, float64, per-target 2-D FFTs, the paper's formulas."""

    def __init__(self, model: KCF) -> None:
        self.m = model
        w = model.window
        r = np.arange(w) - w // 2
        y = np.exp(-(r[:, None] ** 2 + r[None, :] ** 2) / (2 * model.label_sigma**2))
        self.yf = np.fft.fft2(y)
        self.cos = model.cos_window.astype(np.float64)

    def train(self, patch: np.ndarray):
        x = _ref_prepare(patch, self.cos)
        xf = np.fft.fft2(x, axes=(0, 1))
        return xf, self.yf / (self.kernel(xf, xf) + self.m.lam)

    def kernel(self, xf, zf):
        if self.m.kernel == "linear":
            return _ref_linear(xf, zf)
        return _ref_gauss(xf, zf, self.m.sigma)

    def respond(self, xf, alphaf, patch):
        zf = np.fft.fft2(_ref_prepare(patch, self.cos), axes=(0, 1))
        return np.real(np.fft.ifft2(alphaf * self.kernel(xf, zf)))


def _random_patches(rng, n, c=4, w=W):
    # smooth random texture plus a blob, values about [-0.5, 0.5]
    base = rng.uniform(-0.5, 0.5, (n, w, w, c)).astype(np.float32)
    for i in range(n):
        base[i] = cv2.GaussianBlur(base[i], (5, 5), 1.0).reshape(w, w, c)
    return base


@pytest.mark.parametrize(("kernel", "sigma"), [("gaussian", 0.05), ("gaussian", 0.2),
                                             ("linear", 0.05)])
def test_kcf_batched_equals_single_target_reference(kernel, sigma):
    rng = np.random.default_rng(1)
    n = 6
    init = _random_patches(rng, n)
    search = init + 0.1 * _random_patches(rng, n)
    later = _random_patches(rng, n)
    model = KCF(W, SIZE, kernel=kernel, sigma=sigma)
    model.init(init)
    ref = _RefKCF(model)
    models = [ref.train(p) for p in init]
    for i, (xf, alphaf) in enumerate(models):
        # the half spectrum stored is the left half of the full one
        half = xf.transpose(2, 0, 1)[:, :, : W // 2 + 1]  # stored as (C, W, W // 2 + 1)
        np.testing.assert_allclose(model.xf[i], half, atol=1e-5 * np.abs(xf).max())
        # alpha^ is real (y and k^{xx} are even); y^ / (k^ + lam) amplifies float32
        # rounding where k^ is tiny (lam = 1e-4): it agrees in norm, and the responses
        # below, which is what it is for, agree to 3e-5
        assert np.abs(alphaf.imag).max() < 1e-9 * np.abs(alphaf).max()
        err = np.linalg.norm(model.alphaf[i] - alphaf[:, : W // 2 + 1].real)
        assert err < 1e-2 * np.linalg.norm(alphaf[:, : W // 2 + 1])
    got = model.respond(search)
    assert got.shape == (n, W, W) and got.dtype == np.float32
    for i, (xf, alphaf) in enumerate(models):
        np.testing.assert_allclose(got[i], ref.respond(xf, alphaf, search[i]), atol=3e-5)
    # update some targets at a per-target rate, then respond again
    mask = np.array([True, False, True, True, False, True])
    rate = np.linspace(0.1, 0.6, n)
    model.update(later, mask, rate=rate)
    got = model.respond(search)
    for i, (xf, alphaf) in enumerate(models):
        if mask[i]:
            xf2, alphaf2 = ref.train(later[i])
            xf = (1 - rate[i]) * xf + rate[i] * xf2
            alphaf = (1 - rate[i]) * alphaf + rate[i] * alphaf2
        np.testing.assert_allclose(got[i], ref.respond(xf, alphaf, search[i]), atol=3e-5)


def test_kcf_peak_near_one_at_zero_displacement():
    rng = np.random.default_rng(2)
    p = _random_patches(rng, 5)
    model = KCF(W, SIZE)
    model.init(p)
    r = model.respond(p)
    flat = r.reshape(5, -1).argmax(axis=1)
    assert (flat == (W // 2) * W + W // 2).all()
    assert np.all(np.abs(r[:, W // 2, W // 2] - 1) < 0.05)


def _blob_scene(noise_seed, centres, h=160, w=200, sigma=2.5):
    """A noisy floor with a distinct coloured blob (plus an off-centre detail) at each
    centre; colours fixed, the noise drawn anew for each ``noise_seed``."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    colours = np.random.default_rng(0).uniform(-0.5, 0.5, (len(centres), 3)).astype(np.float32)
    noise = np.random.default_rng(noise_seed).standard_normal((h, w, 3)).astype(np.float32)
    img = 0.03 * noise
    for (x, y), col in zip(centres, colours, strict=True):
        g = np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * sigma**2))
        img += g[:, :, None] * col
        g2 = np.exp(-((xx - x - 3) ** 2 + (yy - y + 2) ** 2) / 2.0)
        img += 0.5 * g2[:, :, None] * col[::-1]
    return img


def test_kcf_peak_at_shift_for_many_targets():
    centres = np.array([[40, 40], [100, 40], [160, 40], [40, 110], [100, 110], [160, 110]],
                       np.float64)
    # up to 3 px: beyond about a third of the target size the Hann window pulls the
    # peak ~1 px towards zero (the tracker centres patches on the prediction)
    shifts = np.array([[3, -2], [-3, 1], [0, 3], [2, 0], [-2, -3], [1, 1]])
    img0 = _blob_scene(1, centres)
    img1 = _blob_scene(2, centres + shifts)
    model = KCF(W, SIZE)
    model.init(extract_patches(img0, centres, W))
    r = model.respond(extract_patches(img1, centres, W))
    rows, cols = np.unravel_index(r.reshape(len(centres), -1).argmax(axis=1), (W, W))
    np.testing.assert_array_equal(cols - W // 2, shifts[:, 0])
    np.testing.assert_array_equal(rows - W // 2, shifts[:, 1])
    # the cosine window dims a target that moved off-centre; still a clear peak
    assert (r.max(axis=(1, 2)) > 0.3).all()


# ---------------------------------------------------------------------- NCC


def test_ncc_equals_opencv_single_channel():
    rng = np.random.default_rng(4)
    n = 5
    init = _random_patches(rng, n, c=1)
    search = _random_patches(rng, n, c=1)
    model = NCC(W, SIZE)
    model.init(init)
    got = model.respond(search)
    s = model.size
    lo = s // 2
    for i in range(n):
        want = cv2.matchTemplate(search[i, :, :, 0], model.templates[i, 0],
                                 cv2.TM_CCOEFF_NORMED)
        m = W - s + 1
        np.testing.assert_allclose(got[i, lo:lo + m, lo:lo + m], want, atol=2e-5)
        outside = np.ones((W, W), bool)
        outside[lo:lo + m, lo:lo + m] = False
        assert np.all(got[i][outside] == -1)
    # the template matches itself exactly, at zero displacement
    r0 = model.respond(init)
    np.testing.assert_allclose(r0[:, W // 2, W // 2], 1.0, atol=1e-5)


def _ncc_loop(patch: np.ndarray, template: np.ndarray) -> np.ndarray:
    """Direct multi-channel TM_CCOEFF_NORMED: per-channel means, sums over all."""
    s = template.shape[0]
    m = patch.shape[0] - s + 1
    t = template.astype(np.float64) - template.mean(axis=(0, 1))
    out = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            win = patch[i:i + s, j:j + s].astype(np.float64)
            win = win - win.mean(axis=(0, 1))
            out[i, j] = np.sum(win * t) / np.sqrt(np.sum(win**2) * np.sum(t**2))
    return out


def test_ncc_multichannel_equals_direct_loop_and_opencv_colour():
    rng = np.random.default_rng(5)
    n = 3
    init = _random_patches(rng, n, c=4)
    search = _random_patches(rng, n, c=4)
    model = NCC(W, 9.0)
    model.init(init)
    got = model.respond(search)
    s, lo = model.size, model.size // 2
    m = W - s + 1
    for i in range(n):
        want = _ncc_loop(search[i], model.templates[i].transpose(1, 2, 0))
        np.testing.assert_allclose(got[i, lo:lo + m, lo:lo + m], want, atol=2e-5)
    # OpenCV's 3-channel definition is the same
    model3 = NCC(W, 9.0)
    model3.init(init[..., :3])
    got3 = model3.respond(search[..., :3])
    for i in range(n):
        want = cv2.matchTemplate(search[i, :, :, :3], model3.templates[i].transpose(1, 2, 0),
                                 cv2.TM_CCOEFF_NORMED)
        np.testing.assert_allclose(got3[i, lo:lo + m, lo:lo + m], want, atol=2e-5)


def test_ncc_update_blends_only_masked_targets():
    rng = np.random.default_rng(6)
    a, b = _random_patches(rng, 4), _random_patches(rng, 4)
    model = NCC(W, SIZE, rate=0.25)
    model.init(a)
    before = model.templates.copy()
    mask = np.array([True, False, False, True])
    model.update(b, mask)
    cut = model._cut(b)
    np.testing.assert_allclose(model.templates[mask], 0.75 * before[mask] + 0.25 * cut[mask],
                               atol=1e-6)
    np.testing.assert_array_equal(model.templates[~mask], before[~mask])
    fresh = NCC(W, SIZE)
    fresh.init(a)
    fresh.templates = model.templates.copy()
    fresh._refresh_all()
    np.testing.assert_allclose(model.respond(b), fresh.respond(b), atol=1e-6)


# ---------------------------------------------------------------------- lifecycle


@pytest.mark.parametrize("cls", [KCF, NCC])
def test_select_extend_state_round_trip(cls):
    # KCF's float32 response carries ~1e-5 of rounding (alpha^ is large where the
    # kernel spectrum is small), which depends on a target's place in the FFT batch
    tol = 3e-5 if cls is KCF else 1e-6
    rng = np.random.default_rng(8)
    p = _random_patches(rng, 5)
    q = _random_patches(rng, 5)
    model = cls(W, SIZE)
    model.init(p)
    full = model.respond(q)
    # state round trip, plain arrays only
    st = model.state()
    assert all(type(v) is np.ndarray for v in st.values())
    again = cls.from_state(st)
    np.testing.assert_array_equal(again.respond(q), full)
    # select reorders in place (and returns the model)
    order = np.array([3, 0, 4])
    assert model.copy().select(order) is not None
    sub = model.copy()
    sub.select(order)
    assert len(sub) == 3
    np.testing.assert_allclose(sub.respond(q[order]), full[order], atol=tol)
    sub.select(np.array([False, True, False]))
    np.testing.assert_allclose(sub.respond(q[[0]]), full[[0]], atol=tol)
    # a target's model moves to another "process" and is appended there
    moved = cls.from_state(model.copy().select([2]).state())
    host = model.copy().select([1, 4])
    host.extend(moved)
    np.testing.assert_allclose(host.respond(q[[1, 4, 2]]), full[[1, 4, 2]], atol=tol)
    # births from patches
    host.extend_from_patches(p[[0, 3]])
    assert len(host) == 5
    np.testing.assert_allclose(host.respond(q[[1, 4, 2, 0, 3]]), full[[1, 4, 2, 0, 3]],
                               atol=tol)
    # an empty model grows from nothing, and an emptied one still responds
    empty = cls(W, SIZE)
    assert len(empty) == 0
    empty.extend_from_patches(p[:2])
    np.testing.assert_allclose(empty.respond(q[:2]), full[:2], atol=tol)
    empty.select(np.zeros(0, np.intp))
    assert empty.respond(q[:0]).shape == (0, W, W)
    restored = cls.from_state(empty.state())
    assert len(restored) == 0
    # mismatches are refused
    with pytest.raises(ValueError):
        model.respond(q[:2])
    with pytest.raises(ValueError):
        model.extend(cls(W + 2, SIZE))


def test_update_with_empty_mask_changes_nothing():
    rng = np.random.default_rng(9)
    p = _random_patches(rng, 3)
    model = KCF(W, SIZE)
    model.init(p)
    xf = model.xf.copy()
    model.update(_random_patches(rng, 3), np.zeros(3, bool))
    np.testing.assert_array_equal(model.xf, xf)


@pytest.mark.parametrize("cls", [KCF, NCC])
def test_update_from_last_equals_update_with_the_searched_patches(cls):
    """Learning from what respond(keep=True) kept is the same as cutting the patches again,
    also after select() (a target ended between the search and the update)."""
    rng = np.random.default_rng(10)
    a, b = cls(W, SIZE), cls(W, SIZE)
    p = _random_patches(rng, 6)
    a.init(p)
    b.init(p)
    q = _random_patches(rng, 6)
    np.testing.assert_array_equal(a.respond(q, keep=True), b.respond(q))
    keep = np.array([0, 2, 3, 5])
    a.select(keep)
    b.select(keep)
    mask = np.array([True, False, True, True])
    a.update_from_last(mask, rate=0.2)
    b.update(q[keep], mask, rate=0.2)
    for name in cls._ARRAYS:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-6, atol=1e-7)
    b.respond(q[keep])  # not kept: nothing to learn from
    with pytest.raises(ValueError, match="update_from_last"):
        b.update_from_last(mask)


# ---------------------------------------------------------------------- patches


def test_extract_patches_matches_slicing_and_replicates_border():
    rng = np.random.default_rng(10)
    img = rng.uniform(size=(50, 70, 3)).astype(np.float32)
    win = 12
    centres = np.array([[30.4, 20.6], [0.0, 0.0], [69.0, 49.0], [-3.0, 25.0], [35.5, 24.5],
                        [500.0, -400.0]])
    got = extract_patches(img, centres, win)
    assert got.shape == (len(centres), win, win, 3) and got.dtype == np.float32
    pad = 500 + win
    padded = np.pad(img, ((pad, pad), (pad, pad), (0, 0)), mode="edge")
    for k, (x, y) in enumerate(centres):
        cx, cy = int(np.floor(x + 0.5)), int(np.floor(y + 0.5))
        r0, c0 = cy - win // 2 + pad, cx - win // 2 + pad
        np.testing.assert_array_equal(got[k], padded[r0:r0 + win, c0:c0 + win])
    # centre convention: the rounded centre pixel sits at (win // 2, win // 2)
    np.testing.assert_array_equal(got[0, win // 2, win // 2], img[21, 30])
    np.testing.assert_array_equal(got[4, win // 2, win // 2], img[25, 36])
    # border replication: the top-left corner patch repeats row 0 / column 0
    np.testing.assert_array_equal(got[1, : win // 2 + 1, 0], np.repeat(img[:1, 0], win // 2 + 1,
                                                                       axis=0))
    # 2-D images give one channel; no centres give no patches
    assert extract_patches(img[..., 0], centres, win).shape == (len(centres), win, win, 1)
    assert extract_patches(img, np.zeros((0, 2)), win).shape == (0, win, win, 3)


def test_fft_size_is_even_fast_and_large_enough():
    for size in (8, 11.3, 12, 16, 16.86, 23, 30):
        for padding in (0.5, 1.0, 1.5, 2.0):
            n = fft_size(size, padding)
            assert n % 2 == 0 and n >= (1 + padding) * size
            m = n
            for prime in (2, 3, 5):
                while m % prime == 0:
                    m //= prime
            assert m == 1
    assert fft_size(16, 1.5) == 40
    assert fft_size(16, 1.0) == 32
    with pytest.raises(ValueError):
        fft_size(0, 1.0)


def test_features_shape_range_and_colour():
    frame = np.zeros((20, 30, 3), np.uint8)
    frame[:, :10] = (40, 40, 200)  # red in BGR
    frame[:, 10:20] = (200, 40, 40)  # blue
    frame[:, 20:] = 128
    f = features(frame)
    assert f.shape == (20, 30, 3) and f.dtype == np.float32 and f.flags.c_contiguous
    assert np.abs(f).max() <= 1.0
    # red and blue differ in chroma (a up for red, b down for blue); grey has none
    assert f[5, 5, 1] > 0.2 and f[5, 15, 2] < -0.2
    assert abs(f[5, 25, 1]) < 0.02 and abs(f[5, 25, 2]) < 0.02
    assert abs(f[5, 25, 0]) < 0.05  # mid grey is mid lightness
    g = features(frame, gradient=True)
    assert g.shape == (20, 30, 4)
    np.testing.assert_array_equal(g[..., :3], f)
    # the gradient channel is high on the colour edges and low on flat areas
    assert g[5, 19, 3] > g[5, 5, 3] + 0.1 and g[5, 20, 3] > g[5, 25, 3] + 0.1
    # float input in [0, 1] gives the same features
    np.testing.assert_allclose(features(frame / 255.0), f, atol=1e-6)


@pytest.mark.parametrize("cls", [KCF, NCC])
def test_chunks_and_threads_give_the_same_result(cls):
    rng = np.random.default_rng(11)
    n = 300  # several chunks of 2 MB at W = 32, C = 4
    p = rng.uniform(-0.5, 0.5, (n, W, W, 4)).astype(np.float32)
    q = np.roll(p, 2, axis=1) + 0.05 * rng.standard_normal(p.shape).astype(np.float32)
    one, two = cls(W, SIZE), cls(W, SIZE, workers=2)
    one.init(p)
    two.init(p)
    mask = rng.uniform(size=n) < 0.7
    one.update(q, mask, rate=0.3)
    two.update(q, mask, rate=0.3)
    np.testing.assert_array_equal(one.respond(q), two.respond(q))
    # and a chunked batch equals the same targets one at a time
    single = one.copy().select([n - 1])
    np.testing.assert_allclose(single.respond(q[-1:]), one.respond(q)[-1:], atol=3e-5)


@pytest.mark.parametrize("cls", [KCF, NCC])
def test_patches_cut_on_demand_give_the_same_models_and_responses(cls):
    from crowdtrack.tracking.patches import Cut

    rng = np.random.default_rng(11)
    image = rng.random((120, 160, 4), dtype=np.float32)
    centres = rng.uniform(-5, 165, (300, 2))  # some windows leave the image
    a, b = cls(W, SIZE), cls(W, SIZE)
    a.init(extract_patches(image, centres, W))
    b.init(Cut(image, centres, W))
    moved = centres + rng.normal(0, 2, centres.shape)
    np.testing.assert_array_equal(a.respond(extract_patches(image, moved, W)),
                                  b.respond(Cut(image, moved, W)))
    mask = rng.random(300) < 0.5
    a.update(extract_patches(image, moved, W), mask, rate=0.3)
    b.update(Cut(image, moved, W), mask, rate=0.3)
    for name in cls._ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_models_share_their_constants_read_only_and_respond_as_before():
    """Every KCF of the same parameters shares one Hann window and label spectrum (made
    once, read-only); a model made afterwards answers exactly as the first."""
    rng = np.random.default_rng(3)
    a, b = KCF(32, 12.0), KCF(32, 12.0)
    assert a.cos_window is b.cos_window and a.yf is b.yf
    assert not a.cos_window.flags.writeable and not a.yf.flags.writeable
    assert KCF(32, 14.0, padding=1.0).cos_window is not a.cos_window
    patches = rng.random((3, 32, 32, 3)).astype(np.float32)
    a.init(patches)
    b.init(patches)
    assert np.array_equal(a.respond(patches), b.respond(patches))
