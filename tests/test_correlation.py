"""g_I correlation maps: kernels against the naive two-pass reference."""

from __future__ import annotations

import threading

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import naive
from dwspipe import InputError
from dwspipe.correlate import BoxStats, correlation_map, frame_box_stats, pair_correlation
from dwspipe.kernels import correlation as kernels

TOL = 1e-12
DTYPES = [np.uint8, np.uint16, np.float32, np.float64]


def assert_matches(g, ref, tol=TOL):
    assert g.dtype == np.float64
    assert g.shape == ref.shape
    np.testing.assert_array_equal(np.isnan(g), np.isnan(ref))
    ok = ~np.isnan(ref)
    if ok.any():
        assert np.max(np.abs(g[ok] - ref[ok])) <= tol


def pair_of(rng, shape, dtype, *, offset=0.0, spread=None):
    """Two partly correlated frames of ``dtype``."""
    if np.issubdtype(dtype, np.integer):
        top = np.iinfo(dtype).max
        spread = spread or top // 3
        base = rng.integers(0, spread, shape)
        a = base + rng.integers(0, spread // 2 + 1, shape)
        b = base + rng.integers(0, spread // 2 + 1, shape)
        return np.clip(a + offset, 0, top).astype(dtype), np.clip(b + offset, 0, top).astype(dtype)
    spread = spread or 1000.0
    base = rng.normal(0, spread, shape)
    a = offset + base + rng.normal(0, spread, shape)
    b = offset + base + rng.normal(0, spread, shape)
    return a.astype(dtype), b.astype(dtype)


# --------------------------------------------------------------------------- against the reference


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("shape,box", [((64, 64), 16), ((37, 53), 5), ((131, 157), 16), ((50, 41), 2), ((70, 99), 7),
                                       ((128, 200), 64), ((17, 17), 17), ((40, 90), 3)])
def test_matches_naive(rng, dtype, shape, box):
    a, b = pair_of(rng, shape, dtype)
    assert_matches(correlation_map(a, b, box=box), naive.correlation_map(a, b, box))


@pytest.mark.parametrize("box", [2, 3, 4, 8, 13, 16, 31, 32, 64])
def test_box_sizes_uint16_full_range(rng, box):
    a, b = pair_of(rng, (2 * box + 3, 3 * box + 1), np.uint16)
    assert_matches(correlation_map(a, b, box=box), naive.correlation_map(a, b, box))


def test_large_box_uint16_extremes(rng):
    """box = 128: sums of 65535^2 over 16384 pixels, exact in int64."""
    box = 128
    a = rng.choice(np.array([0, 65535], dtype=np.uint16), size=(box, 2 * box))
    b = np.where(rng.random(a.shape) < 0.8, a, 65535 - a).astype(np.uint16)
    b[:, box:] = 65535 - rng.integers(0, 2, size=(box, box))  # near saturation, variance ~ n/4
    assert_matches(correlation_map(a, b, box=box), naive.correlation_map(a, b, box))


def test_whole_frame_box(rng):
    a, b = pair_of(rng, (48, 48), np.uint16)
    assert_matches(correlation_map(a, b, box=48), naive.correlation_map(a, b, 48))


# --------------------------------------------------------------------------- adversarial cases


def test_large_offset_tiny_variance_uint16(rng):
    """Values near 60000 varying by +-1: no cancellation."""
    shape = (96, 80)
    a = (60000 + rng.integers(-1, 2, shape)).astype(np.uint16)
    b = np.where(rng.random(shape) < 0.7, a, 60000 + rng.integers(-1, 2, shape)).astype(np.uint16)
    g = correlation_map(a, b, box=16)
    assert_matches(g, naive.correlation_map(a, b, 16))
    assert np.all(np.isfinite(g))


def test_single_pixel_differs(rng):
    """Smallest possible integer variance: one pixel off by one, mean just below an integer."""
    box = 16
    a = np.full((box, 2 * box), 60001, dtype=np.uint16)
    a[3, 5] = 60000
    a[7, box + 2] = 60000
    b = a.copy()
    b[3, 5] = 60001
    b[2, 4] = 60000
    g = correlation_map(a, b, box=box)
    assert_matches(g, naive.correlation_map(a, b, box))
    assert g[0, 1] == pytest.approx(1.0, abs=TOL)


def test_saturated_and_constant_boxes(rng):
    a, b = pair_of(rng, (64, 64), np.uint16)
    a[:16, :16] = 65535  # saturated in a
    b[16:32, 16:32] = 7  # constant in b
    a[32:48, 32:48] = 0
    b[32:48, 32:48] = 0  # constant zero in both
    g = correlation_map(a, b, box=16)
    assert np.isnan(g[0, 0]) and np.isnan(g[1, 1]) and np.isnan(g[2, 2])
    assert_matches(g, naive.correlation_map(a, b, 16))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_constant_float_boxes(dtype, rng):
    a, b = pair_of(rng, (48, 48), dtype)
    a[:16, :16] = dtype(0.1)  # a value whose running sum is not exact
    b[16:32, :16] = dtype(60000.3)
    g = correlation_map(a, b, box=16)
    assert np.isnan(g[0, 0]) and np.isnan(g[1, 0])
    assert_matches(g, naive.correlation_map(a, b, 16))


def test_float32_large_mean(rng):
    """float32 near 60000 with fluctuations of 1/64: representable but cancellation-prone."""
    shape = (64, 96)
    base = rng.integers(-64, 65, shape) / 64.0
    a = (60000.0 + base).astype(np.float32)
    b = (60000.0 + np.where(rng.random(shape) < 0.6, base, rng.integers(-64, 65, shape) / 64.0)).astype(np.float32)
    assert_matches(correlation_map(a, b, box=16), naive.correlation_map(a, b, 16))


def test_float64_huge_mean(rng):
    a, b = pair_of(rng, (64, 64), np.float64, offset=1e9, spread=1.0)
    assert_matches(correlation_map(a, b, box=8), naive.correlation_map(a, b, 8))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_nan_pixels(dtype, rng):
    a, b = pair_of(rng, (48, 64), dtype)
    a[5, 5] = np.nan  # box (0, 0)
    b[20, 40] = np.nan  # box (1, 2)
    a[47, 63] = np.nan  # box (2, 3), last pixel
    g = correlation_map(a, b, box=16)
    assert np.isnan(g[0, 0]) and np.isnan(g[1, 2]) and np.isnan(g[2, 3])
    assert np.isfinite(g).sum() == g.size - 3
    assert_matches(g, naive.correlation_map(a, b, 16))


def test_inf_pixel_gives_nan(rng):
    a, b = pair_of(rng, (32, 32), np.float64)
    a[0, 0] = np.inf
    g = correlation_map(a, b, box=16)
    assert np.isnan(g[0, 0]) and np.isfinite(g[1, 1])


# --------------------------------------------------------------------------- masks and active boxes


@pytest.mark.parametrize("dtype", DTYPES)
def test_masks(rng, dtype):
    shape = (67, 83)
    a, b = pair_of(rng, shape, dtype)
    mask = (rng.random(shape) > 0.002).astype(np.uint8)
    mask[:, :20] = 0
    g = correlation_map(a, b, box=8, mask=mask)
    ref = naive.correlation_map(a, b, 8, mask)
    assert_matches(g, ref)
    assert np.isnan(g[:, :2]).all()
    assert np.isfinite(g).any()


def test_inactive_boxes_are_not_computed(rng):
    a, b = pair_of(rng, (64, 96), np.uint16)
    active = np.zeros((4, 6), dtype=bool)
    active[1, 2:5] = True
    active[3, 0] = True
    active[3, 5] = True
    sa = frame_box_stats(a, box=16, active=active)
    sb = frame_box_stats(b, box=16, active=active)
    assert np.isfinite(sa.m2[active]).all()
    g = pair_correlation(a, b, sa, sb, box=16, active=active)
    full = naive.correlation_map(a, b, 16)
    assert np.isnan(g[~active]).all()
    assert np.max(np.abs(g[active] - full[active])) <= TOL


def test_nothing_active(rng):
    a, b = pair_of(rng, (32, 32), np.uint16)
    active = np.zeros((2, 2), dtype=bool)
    g = pair_correlation(a, b, frame_box_stats(a, box=16, active=active), frame_box_stats(b, box=16, active=active),
                         box=16, active=active)
    assert np.isnan(g).all()


def test_stats_reused_across_two_pairs(rng):
    f0, f1 = pair_of(rng, (80, 64), np.uint16)
    f2 = pair_of(rng, (80, 64), np.uint16)[0]
    active = np.ones((5, 4), dtype=bool)
    s0, s1, s2 = (frame_box_stats(f, box=16, active=active) for f in (f0, f1, f2))
    g01 = pair_correlation(f0, f1, s0, s1, box=16, active=active)
    g12 = pair_correlation(f1, f2, s1, s2, box=16, active=active)
    np.testing.assert_array_equal(g01, correlation_map(f0, f1, box=16))
    np.testing.assert_array_equal(g12, correlation_map(f1, f2, box=16))


def test_active_subset_of_stats(rng):
    a, b = pair_of(rng, (64, 64), np.float32)
    sa = frame_box_stats(a, box=16, active=np.ones((4, 4), bool))
    sb = frame_box_stats(b, box=16, active=np.ones((4, 4), bool))
    sub = np.eye(4, dtype=bool)
    g = pair_correlation(a, b, sa, sb, box=16, active=sub)
    ref = naive.correlation_map(a, b, 16)
    assert np.isnan(g[~sub]).all() and np.max(np.abs(g[sub] - ref[sub])) <= TOL


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("box", [2, 3, 5, 8, 16])
def test_lazy_fused_equals_eager(rng, dtype, box):
    """Pending statistics fused into the pair give bit-identical statistics and maps."""
    f = [pair_of(rng, (7 * box + 1, 9 * box + 2), dtype)[k % 2] for k in range(3)]
    grid = (f[0].shape[0] // box, f[0].shape[1] // box)
    active = rng.random(grid) < 0.7
    eager = [frame_box_stats(x, box=box, active=active, lazy=False) for x in f]
    lazy = [frame_box_stats(x, box=box, active=active) for x in f]
    assert all(st.pending for st in lazy) and not any(st.pending for st in eager)
    for k in (1, 2):
        ge = pair_correlation(f[k - 1], f[k], eager[k - 1], eager[k], box=box, active=active)
        gl = pair_correlation(f[k - 1], f[k], lazy[k - 1], lazy[k], box=box, active=active)
        assert not lazy[k].pending  # computed by the fused pass
        np.testing.assert_array_equal(ge, gl)
        assert_matches(gl, np.where(active, naive.correlation_map(f[k - 1], f[k], box), np.nan))
    for e, la in zip(eager, lazy):
        for name in ("shift", "resid", "m2", "inv_sd"):
            np.testing.assert_array_equal(getattr(e, name)[active], getattr(la, name)[active])


def test_lazy_fallbacks(rng):
    """No fusion when b is another buffer or the pair's active boxes differ: still correct."""
    a, b = pair_of(rng, (64, 64), np.uint16)
    c = pair_of(rng, (64, 64), np.uint16)[0]
    full = np.ones((4, 4), bool)
    sub = np.zeros((4, 4), bool)
    sub[1:3, :] = True
    ref_ab, ref_bc = naive.correlation_map(a, b, 16), naive.correlation_map(b, c, 16)
    sa, sb, sc = (frame_box_stats(x, box=16, active=full) for x in (a, b, c))
    g = pair_correlation(a, b, sa, sb, box=16, active=sub)  # subset: b's stats must cover all boxes
    assert_matches(g, np.where(sub, ref_ab, np.nan))
    assert_matches(pair_correlation(b, c.copy(), sb, sc, box=16, active=full), ref_bc)  # b is a copy
    assert not sc.pending
    assert "computed" in repr(sc)


def test_pending_stats_materialise_on_access(rng):
    a = pair_of(rng, (32, 48), np.uint16)[0]
    st = frame_box_stats(a, box=16, active=np.ones((2, 3), bool))
    assert st.pending and "pending" in repr(st)
    m2 = st.m2
    assert not st.pending and np.isfinite(m2).all()
    ref = ((a.astype(float).reshape(2, 16, 3, 16) - a.astype(float).reshape(2, 16, 3, 16).mean(axis=(1, 3), keepdims=True)) ** 2).sum(axis=(1, 3))
    np.testing.assert_allclose(m2, ref, rtol=1e-15)


# --------------------------------------------------------------------------- invariants


@pytest.mark.parametrize("dtype", DTYPES)
def test_identity_and_symmetry(rng, dtype):
    a, b = pair_of(rng, (48, 80), dtype)
    g_aa = correlation_map(a, a, box=16)
    assert np.max(np.abs(g_aa - 1.0)) <= TOL
    np.testing.assert_allclose(correlation_map(a, b, box=16), correlation_map(b, a, box=16), rtol=0, atol=TOL)


@pytest.mark.parametrize("p,q", [(3.0, 17.0), (0.25, 1e4), (250.0, -3.0)])
def test_affine_invariance(rng, p, q):
    a, b = pair_of(rng, (64, 48), np.float64)
    g = correlation_map(a, b, box=8)
    np.testing.assert_allclose(correlation_map(p * a + q, b, box=8), g, rtol=0, atol=1e-11)


def test_affine_invariance_integers(rng):
    a8, b8 = pair_of(rng, (64, 48), np.uint8)
    a16 = (a8.astype(np.uint16) * 257 + 11).astype(np.uint16)  # still within uint16
    np.testing.assert_allclose(correlation_map(a16, b8.astype(np.uint16), box=8),
                               correlation_map(a8, b8, box=8), rtol=0, atol=TOL)


def test_anticorrelation():
    a = np.arange(256, dtype=np.uint16).reshape(16, 16)
    assert correlation_map(a, (300 - a).astype(np.uint16), box=16)[0, 0] == pytest.approx(-1.0, abs=TOL)


def test_thread_count_does_not_change_results(rng):
    a, b = pair_of(rng, (160, 96), np.uint16)
    c, d = pair_of(rng, (160, 96), np.float32)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        g1, h1 = correlation_map(a, b, box=8), correlation_map(c, d, box=8)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(g1, correlation_map(a, b, box=8))
    np.testing.assert_array_equal(h1, correlation_map(c, d, box=8))


def test_kernels_release_the_gil():
    for k in (kernels.frame_stats_int, kernels.pair_int, kernels.pair_int_fused, kernels.frame_stats_float,
              kernels.pair_float, kernels.sum_two_frames):
        assert k.targetoptions["nogil"] and k.targetoptions["parallel"]


def test_kernels_run_beside_a_reader_thread(rng):
    """A reader thread doing NumPy work while kernels compute (smoke test: results unchanged)."""
    a, b = pair_of(rng, (256, 256), np.uint16)
    ref = naive.correlation_map(a, b, 16)
    big = rng.random((512, 512))
    stop = threading.Event()
    done = []

    def reader():
        while not stop.is_set():
            done.append(float(np.copy(big).sum()))

    t = threading.Thread(target=reader)
    t.start()
    try:
        maps = [correlation_map(a, b, box=16) for _ in range(5)]
    finally:
        stop.set()
        t.join()
    for g in maps:
        assert_matches(g, ref)
    assert done


# --------------------------------------------------------------------------- dtype rule and layout


@pytest.mark.parametrize("dtype", [np.int8, np.int16, np.int32, np.uint32, np.int64])
def test_other_integers_take_the_float_path(rng, dtype):
    a = rng.integers(0, 100, (32, 48)).astype(dtype)
    b = (a // 2 + rng.integers(0, 50, a.shape)).astype(dtype)
    assert_matches(correlation_map(a, b, box=8), naive.correlation_map(a, b, 8))
    assert frame_box_stats(a, box=8, active=np.ones((4, 6), bool)).dtype == np.float64


def test_float16_becomes_float32(rng):
    a, b = pair_of(rng, (32, 32), np.float16)
    assert frame_box_stats(a, box=8, active=np.ones((4, 4), bool)).dtype == np.float32
    assert_matches(correlation_map(a, b, box=8), naive.correlation_map(a, b, 8))


def test_non_contiguous_and_big_endian(rng):
    a, b = pair_of(rng, (64, 128), np.uint16)
    ref = naive.correlation_map(a[:, ::2], b[:, ::2], 8)
    assert_matches(correlation_map(a[:, ::2], b[:, ::2], box=8), ref)
    assert_matches(correlation_map(a[:, ::2].astype(">u2"), b[:, ::2].astype(">u2"), box=8), ref)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "a,b,kw,match",
    [
        (np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4, 3), np.uint8), {"box": 2}, "2-D"),
        (np.zeros((8, 8), np.uint8), np.zeros((8, 9), np.uint8), {"box": 2}, "shape"),
        (np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint16), {"box": 2}, "dtype"),
        (np.zeros((8, 8), bool), np.zeros((8, 8), bool), {"box": 2}, "dtype"),
        (np.zeros((8, 8), complex), np.zeros((8, 8), complex), {"box": 2}, "dtype"),
        (np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8), {"box": 1}, "at least 2"),
        (np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8), {"box": 9}, "larger than the frame"),
        (np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8), {"box": 2.5}, "integer"),
        (np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8), {"box": True}, "integer"),
        (np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8), {"box": 2, "mask": np.ones((8, 7))}, "mask"),
        (np.zeros((0, 8), np.uint8), np.zeros((0, 8), np.uint8), {"box": 2}, "empty"),
    ],
)
def test_bad_input(a, b, kw, match):
    with pytest.raises(InputError, match=match):
        correlation_map(a, b, **kw)


def test_bad_streaming_input(rng):
    a, b = pair_of(rng, (32, 32), np.uint16)
    act = np.ones((2, 2), bool)
    with pytest.raises(InputError, match="active"):
        frame_box_stats(a, box=16, active=np.ones((2, 3), bool))
    with pytest.raises(InputError, match="active"):
        frame_box_stats(a, box=16, active=np.ones((2, 2), np.uint8))
    sa, sb = frame_box_stats(a, box=16, active=act), frame_box_stats(b, box=16, active=act)
    with pytest.raises(InputError, match="stats_a"):
        pair_correlation(a, b, sa.m2, sb, box=16, active=act)
    with pytest.raises(InputError, match="stats_b"):
        pair_correlation(a, b, sa, frame_box_stats(b, box=8, active=np.ones((4, 4), bool)), box=16, active=act)
    with pytest.raises(InputError, match="stats_a"):
        pair_correlation(a.astype(np.float32), b.astype(np.float32), sa, sb, box=16, active=act)
    partial = frame_box_stats(a, box=16, active=np.eye(2, dtype=bool))
    with pytest.raises(InputError, match="every active box"):
        pair_correlation(a, b, partial, sb, box=16, active=act)
    assert isinstance(sa, BoxStats)


# --------------------------------------------------------------------------- property tests


@st.composite
def cases(draw):
    box = draw(st.integers(2, 9))
    h = draw(st.integers(box, 4 * box + 3))
    w = draw(st.integers(box, 4 * box + 3))
    dtype = draw(st.sampled_from(DTYPES))
    # small value ranges make constant boxes and ties frequent
    top = draw(st.sampled_from([1, 2, 3, 255, 65535]))
    if dtype == np.uint8:
        top = min(top, 255)
    offset = draw(st.sampled_from([0.0, 60000.0])) if dtype != np.uint8 else 0.0
    if dtype == np.uint16:
        offset = min(offset, 65535 - top)
    seed = draw(st.integers(0, 2**32 - 1))
    with_mask = draw(st.booleans())
    return box, (h, w), dtype, top, offset, seed, with_mask


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cases())
def test_property_matches_naive(case):
    box, shape, dtype, top, offset, seed, with_mask = case
    rng = np.random.default_rng(seed)
    a = (rng.integers(0, top + 1, shape) + offset).astype(dtype)
    b = np.where(rng.random(shape) < 0.5, a, (rng.integers(0, top + 1, shape) + offset).astype(dtype))
    mask = (rng.random(shape) > 0.05) if with_mask else None
    g = correlation_map(a, b, box=box, mask=mask)
    assert_matches(g, naive.correlation_map(a, b, box, mask))
    assert np.all(np.isnan(g) | (np.abs(g) <= 1.0 + TOL))


def test_roofline_pass_sums_both_frames(rng):
    a, b = pair_of(rng, (37, 53), np.uint16)
    for nthreads in (1, 2, 5):
        out = np.zeros(nthreads, dtype=np.uint64)
        kernels.sum_two_frames(a, b, nthreads, out)
        assert int(out.sum()) == int(a.sum(dtype=np.int64) + b.sum(dtype=np.int64))
