import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import ndimage

import naive
from dwspipe.errors import InputError
from dwspipe.schema import SPOTS
from dwspipe.spots import _measure, detect_spots, label_hot_boxes, spot_columns


def naive_spots(gI, box, threshold, min_boxes, connectivity):
    """Flood fill by hand: list of (set of boxes) for each region."""
    ny, nx = gI.shape
    hot = np.zeros_like(gI, dtype=bool)
    fin = np.isfinite(gI)
    hot[fin] = gI[fin] < threshold
    seen = np.zeros_like(hot)
    nbrs = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if connectivity == 8:
        nbrs += [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    regions = []
    for i in range(ny):
        for j in range(nx):
            if hot[i, j] and not seen[i, j]:
                stack, reg = [(i, j)], []
                seen[i, j] = True
                while stack:
                    a, b = stack.pop()
                    reg.append((a, b))
                    for da, db in nbrs:
                        c, d = a + da, b + db
                        if 0 <= c < ny and 0 <= d < nx and hot[c, d] and not seen[c, d]:
                            seen[c, d] = True
                            stack.append((c, d))
                if len(reg) >= min_boxes:
                    regions.append(reg)
    rows = []
    for reg in regions:
        ii = np.array([r[0] for r in reg])
        jj = np.array([r[1] for r in reg])
        g = gI[ii, jj]
        rows.append((box * (jj.mean() + 0.5), box * (ii.mean() + 0.5), len(reg), g.min(), g.mean()))
    return sorted(rows)


@settings(max_examples=60, deadline=None)
@given(
    ny=st.integers(1, 12),
    nx=st.integers(1, 12),
    conn=st.sampled_from([4, 8]),
    min_boxes=st.integers(1, 3),
    seed=st.integers(0, 2**31 - 1),
)
def test_detect_matches_naive(ny, nx, conn, min_boxes, seed):
    rng = np.random.default_rng(seed)
    gI = rng.random((ny, nx)) * 1.2 - 0.1
    gI[rng.random((ny, nx)) < 0.1] = np.nan
    det = detect_spots(gI, box_px=16, threshold=0.5, min_boxes=min_boxes, connectivity=conn)
    got = sorted(zip(det.spots.x_px, det.spots.y_px, det.spots.n_boxes, det.spots.gI_min, det.spots.gI_mean))
    want = naive_spots(gI, 16, 0.5, min_boxes, conn)
    assert len(got) == len(want)
    np.testing.assert_allclose(np.array(got, dtype=float).reshape(-1, 5), np.array(want, dtype=float).reshape(-1, 5))
    # labels: kept regions numbered 1..m, each label's boxes are hot
    assert det.labels.max() == len(want)
    assert np.all(gI[det.labels > 0] < 0.5)


def test_labels_agree_with_scipy(rng):
    gI = rng.random((40, 50))
    for conn, structure in ((4, ndimage.generate_binary_structure(2, 1)), (8, np.ones((3, 3)))):
        labels, n = label_hot_boxes(gI, threshold=0.3, connectivity=conn)
        ref, nref = ndimage.label(gI < 0.3, structure=structure)
        assert n == nref
        np.testing.assert_array_equal(labels, ref)


def test_diagonal_connectivity():
    gI = np.ones((4, 4))
    gI[0, 0] = gI[1, 1] = 0.0
    assert len(detect_spots(gI, box_px=8, threshold=0.5, connectivity=8).spots) == 1
    assert len(detect_spots(gI, box_px=8, threshold=0.5, connectivity=4).spots) == 2


def test_mm_columns():
    gI = np.ones((6, 6))
    gI[2:4, 3] = 0.1
    df = detect_spots(gI, box_px=10, threshold=0.5, center_px=(0.0, 0.0), pixel_size_um=100.0).spots
    row = df.iloc[0]
    assert row.x_px == 35.0 and row.y_px == 30.0 and row.n_boxes == 2
    assert row.x_mm == pytest.approx(3.5) and row.y_mm == pytest.approx(3.0)
    assert row.r_mm == pytest.approx(np.hypot(3.5, 3.0)) and row.theta_rad == pytest.approx(np.arctan2(3.0, 3.5))
    assert row.area_mm2 == pytest.approx(2 * 1.0 * 1.0) and row.area_px2 == 200.0
    nos = detect_spots(gI, box_px=10, threshold=0.5).spots
    assert np.isnan(nos.r_mm).all() and np.isnan(nos.area_mm2).all()


def test_empty_has_schema():
    df = detect_spots(np.ones((3, 3)), box_px=4, threshold=0.5).spots
    assert len(df) == 0
    assert {c: str(t) for c, t in df.dtypes.items()} == SPOTS


def test_conform_keeps_row_order_of_a_reindexed_frame():
    import pandas as pd

    from dwspipe.schema import TRUTH, conform

    df = pd.DataFrame({"frame": [3, 1, 2], "x_px": [30.0, 10.0, 20.0], "y_px": 0.0, "radius_px": 1.0, "extra": list("cab")})
    df = df.sort_values("frame")  # index is now 1, 2, 0
    out = conform(df, TRUTH)
    assert out.frame.tolist() == [1, 2, 3] and out.x_px.tolist() == [10.0, 20.0, 30.0]
    assert out.extra.tolist() == ["a", "b", "c"] and list(out.index) == [0, 1, 2]
    assert str(out.frame.dtype) == "int64"


# --------------------------------------------------------------------------- kernel vs the scipy/bincount twin


def assert_matches_naive(gI, threshold=0.5, min_boxes=1, connectivity=8, active=None, **kw):
    """Labels, every spot column and the pair statistics equal the naive twin's, bit for bit."""
    gI = np.asarray(gI, dtype=np.float64)
    labels, n = label_hot_boxes(gI, threshold=threshold, connectivity=connectivity)
    ref, nref = naive.label_hot_boxes(gI, threshold, connectivity)
    assert isinstance(n, int) and n == nref
    assert labels.dtype == np.int32 and labels.shape == gI.shape
    np.testing.assert_array_equal(labels, ref)
    box = kw.pop("box_px", 16)
    args = dict(box_px=box, threshold=threshold, min_boxes=min_boxes, connectivity=connectivity, **kw)
    labels, cols = spot_columns(gI, **args)
    ref, rcols = naive.spot_columns(gI, **args)
    assert labels.dtype == np.int32
    np.testing.assert_array_equal(labels, ref)
    assert (cols is None) == (rcols is None)
    if cols is not None:
        assert list(cols) == list(rcols)
        for c in cols:
            assert cols[c].dtype == rcols[c].dtype, c
            assert cols[c].tobytes() == rcols[c].tobytes(), c  # bit-identical, signed zeros and NaN included
    if active is None:
        active = np.ones(gI.shape, dtype=bool)
    values = np.empty(gI.size)
    m = _measure(gI, threshold, connectivity, min_boxes, values, active)
    n_valid, n_hot, rvalues, undefined = naive.pair_statistics(gI, threshold, active)
    assert (m.n_valid, m.n_hot) == (n_valid, n_hot)
    assert values[:n_valid].tobytes() == rvalues.tobytes()
    assert m.undefined.dtype == np.int64
    np.testing.assert_array_equal(m.undefined, undefined)
    return n


_SPECIAL = [np.nan, 0.5, 0.0, -0.0, 1.0, -1.0, 0.25, 0.75, -np.inf, np.inf, np.nextafter(0.5, 0), np.nextafter(0.5, 1)]


@settings(max_examples=300, deadline=None)
@given(
    gI=hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=14),
        elements=st.one_of(st.sampled_from(_SPECIAL), st.floats(-0.2, 1.2)),
    ),
    conn=st.sampled_from([4, 8]),
    min_boxes=st.integers(1, 4),
    threshold=st.sampled_from([0.5, 0.25, 1.0, -1.0, 0.0]),
    data=st.data(),
)
def test_kernel_matches_scipy_bincount(gI, conn, min_boxes, threshold, data):
    active = data.draw(hnp.arrays(bool, gI.shape))
    assert_matches_naive(gI, threshold, min_boxes, conn, active=active, center_px=(3.0, -2.0), pixel_size_um=7.0)


@pytest.mark.parametrize("shape", [(1, 1), (1, 17), (17, 1), (3, 7), (2, 2), (31, 29), (128, 128)])
@pytest.mark.parametrize("hot", [0.05, 0.3, 0.5, 0.7, 0.95])
@pytest.mark.parametrize("seed", range(4))
def test_kernel_matches_scipy_bincount_random(shape, hot, seed):
    rng = np.random.default_rng([seed, int(hot * 100), *shape])
    gI = np.where(rng.random(shape) < hot, rng.uniform(-0.2, 0.5, shape), rng.uniform(0.5, 1.0, shape))
    gI[rng.random(shape) < 0.08] = np.nan
    active = rng.random(shape) < 0.9
    for conn in (4, 8):
        for min_boxes in (1, 2, 3, 4):
            assert_matches_naive(gI, 0.5, min_boxes, conn, active=active)
            assert_matches_naive(gI, 0.5, min_boxes, conn, box_px=10, frame=7, t_s=3.5, center_px=(100.0, 50.0),
                                 pixel_size_um=25.0)


@pytest.mark.parametrize("conn", [4, 8])
@pytest.mark.parametrize("fill", [np.nan, 0.1, 0.9, 0.5])  # all NaN, all hot, none hot, all at the threshold
@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (9, 1), (3, 7), (128, 128)])
def test_uniform_maps(conn, fill, shape):
    gI = np.full(shape, fill)
    n = assert_matches_naive(gI, 0.5, 1, conn)
    assert n == (1 if fill == 0.1 else 0)
    labels, cols = spot_columns(gI, box_px=4, threshold=0.5, connectivity=conn)
    if fill == 0.1:
        assert (labels == 1).all() and cols["n_boxes"].tolist() == [gI.size]
    else:
        assert (labels == 0).all() and cols is None
    m = _measure(gI, 0.5, conn, 1, np.empty(gI.size), np.ones(shape, bool))
    assert m.n_valid == (0 if np.isnan(fill) else gI.size)
    assert m.undefined.size == (gI.size if np.isnan(fill) else 0)


def test_threshold_equality_is_not_hot():
    gI = np.array([[0.5, 0.4999999999999999, 0.5], [0.5, 0.5, 0.5000000000000001]])
    labels, n = label_hot_boxes(gI, threshold=0.5)
    assert n == 1 and labels.tolist() == [[0, 1, 0], [0, 0, 0]]
    assert _measure(gI, 0.5, 8, 1).n_hot == 1
    assert_matches_naive(gI, 0.5)


def test_nan_holes_split_regions():
    gI = np.full((5, 7), 0.1)
    gI[:, 3] = np.nan  # a NaN column cuts the map in two
    for conn in (4, 8):
        labels, n = label_hot_boxes(gI, threshold=0.5, connectivity=conn)
        assert n == 2
        assert (labels[:, :3] == 1).all() and (labels[:, 4:] == 2).all() and (labels[:, 3] == 0).all()
        assert_matches_naive(gI, 0.5, 1, conn)
    gI[2, 3] = 0.2  # one hot box bridges them
    assert label_hot_boxes(gI, threshold=0.5)[1] == 1
    assert_matches_naive(gI)


def _spiral(n):
    """Hot boxes (0.1) on a square spiral path in an n x n map of cold boxes (0.9)."""
    g = np.full((n, n), 0.9)
    top, left, bottom, right = 0, 0, n - 1, n - 1
    while top <= bottom and left <= right:
        g[top, left : right + 1] = 0.1
        g[top : bottom + 1, right] = 0.1
        if bottom > top + 1:
            g[bottom, left : right + 1] = 0.1
        if right > left + 2:
            g[top + 2 : bottom + 1, left] = 0.1
        top, left, bottom, right = top + 2, left + 2, bottom - 2, right - 2
        if top <= bottom:
            g[top - 1, left] = 0.1
    return g


_U = np.array([
    [0, 1, 1, 1, 0, 1],
    [0, 1, 1, 1, 0, 1],
    [0, 1, 1, 1, 0, 1],
    [0, 0, 0, 0, 0, 1],
], dtype=float)  # 0 = hot: a U whose arms meet only at the bottom
_COMB = np.ones((6, 11))
_COMB[:5, ::2] = 0.0  # six teeth, joined by the bottom row only
_COMB[5, :] = 0.0
_STAIR = np.ones((6, 6))
for _k in range(6):
    _STAIR[_k, 5 - _k] = 0.0  # an anti-diagonal: needs the up-right neighbour under 8-connectivity
_STAIR[0, 0] = _STAIR[5, 5] = 0.0


@pytest.mark.parametrize("name", ["U", "comb", "spiral", "stair", "checker", "rings"])
@pytest.mark.parametrize("conn", [4, 8])
def test_shapes_that_need_merging(name, conn):
    if name == "U":
        gI = _U
    elif name == "comb":
        gI = _COMB
    elif name == "spiral":
        gI = _spiral(15)
    elif name == "stair":
        gI = _STAIR
    elif name == "checker":
        gI = np.indices((9, 8)).sum(axis=0) % 2 * 1.0
    else:  # concentric square rings with NaN gaps
        r = np.abs(np.indices((17, 17)) - 8).max(axis=0)
        gI = np.where(r % 3 == 0, 0.0, np.where(r % 3 == 1, np.nan, 1.0))
    n = assert_matches_naive(gI, 0.5, 1, conn)
    for min_boxes in (2, 3, 4):
        assert_matches_naive(gI, 0.5, min_boxes, conn)
    expected = {
        "U": (1, 1),
        "comb": (1, 1),
        "spiral": (1, 1),
        "stair": (8, 3),
        "checker": (36, 1),
        "rings": (3, 3),
    }[name]
    assert n == expected[0 if conn == 4 else 1]


def test_diagonal_only_adjacency():
    # up-left and up-right neighbours, each alone
    for pts in ([(0, 0), (1, 1)], [(0, 1), (1, 0)], [(0, 2), (1, 1), (0, 0)], [(1, 0), (0, 1), (1, 2)]):
        gI = np.ones((2, 3))
        for p in pts:
            gI[p] = 0.0
        assert label_hot_boxes(gI, threshold=0.5, connectivity=8)[1] == 1
        assert label_hot_boxes(gI, threshold=0.5, connectivity=4)[1] == len(pts)
        for conn in (4, 8):
            assert_matches_naive(gI, 0.5, 1, conn)


def test_labels_numbered_in_raster_order_of_first_box():
    # region B starts earlier in raster order than region A's merge point
    gI = np.array([
        [1, 1, 1, 0],
        [0, 1, 1, 0],
        [0, 1, 0, 0],
        [0, 0, 0, 1],
    ], dtype=float)
    labels, n = label_hot_boxes(gI, threshold=0.5, connectivity=4)
    assert n == 1 and (labels[gI == 0] == 1).all()
    gI[3, 0:3] = 1.0  # now: the left column is region 2 (first box (1, 0)), the right one region 1
    labels, n = label_hot_boxes(gI, threshold=0.5, connectivity=4)
    assert n == 2 and labels[0, 3] == 1 and labels[1, 0] == 2
    assert_matches_naive(gI, 0.5, 1, 4)


def test_signed_zero_minimum_and_infinities():
    gI = np.array([[0.0, -0.0, 0.0, -np.inf, 1.0, 0.0, -0.0, 1.0, -0.0, 0.0, np.inf]])
    assert_matches_naive(gI, 0.5, 1, 8)
    _, cols = spot_columns(gI, box_px=2, threshold=0.5)
    assert cols["gI_min"][0] == -np.inf
    # np.minimum.at keeps the later of two equal zeros
    assert np.signbit(cols["gI_min"][1]) and not np.signbit(cols["gI_min"][2])
    m = _measure(gI, 0.5, 8, 1)
    assert m.n_valid == 9 and m.n_hot == 7  # -inf is hot but not valid; +inf neither


def test_validation():
    with pytest.raises(InputError, match="2-D"):
        label_hot_boxes(np.zeros((2, 2, 2)), threshold=0.5)
    with pytest.raises(InputError, match="connectivity"):
        label_hot_boxes(np.zeros((2, 2)), threshold=0.5, connectivity=6)
    with pytest.raises(InputError, match="active"):
        _measure(np.zeros((2, 2)), 0.5, 8, 1, None, np.ones((2, 3), bool))


def test_non_contiguous_and_integer_maps():
    rng = np.random.default_rng(3)
    gI = rng.random((20, 30))
    assert_matches_naive(gI[::2, ::3], 0.4)
    assert_matches_naive(np.asfortranarray(gI), 0.4)
    ints = (rng.random((9, 9)) < 0.4).astype(np.int64)  # 0 = hot
    labels, n = label_hot_boxes(ints, threshold=0.5)
    ref, nref = naive.label_hot_boxes(ints, 0.5, 8)
    assert n == nref
    np.testing.assert_array_equal(labels, ref)
