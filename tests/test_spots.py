import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from dwspipe.schema import SPOTS
from dwspipe.spots import detect_spots, label_hot_boxes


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
