"""Mechanical log: reading, strain from the vane angle, alignment, and N_c-γ fits."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from dwspipe.errors import InputError
from dwspipe.mechanics import FITS, align_strain, cumulative_fit, curves, linear_fit, read_mechanics, strain_fits
from dwspipe.scene import Scene

from test_density import make_boxes, make_pairs, make_scene, make_spots


def write_csv(path, text):
    path.write_text(text)
    return path


def test_read_strain_column(tmp_path):
    p = write_csv(tmp_path / "log.csv", "t_s,gamma,torque\n0,0.0,1\n10,0.001,1\n20,0.003,1\n")
    log = read_mechanics(p, strain_column="gamma")
    assert list(log.columns) == ["t_s", "strain"]
    np.testing.assert_array_equal(log["strain"], [0.0, 0.001, 0.003])


def test_angle_to_strain_uses_r0_over_r_minus_r0(tmp_path):
    p = write_csv(tmp_path / "log.csv", "time,alpha\n0,0.0\n5,0.2\n")
    scene = Scene().with_overrides(r_inner_mm=12.7, r_outer_mm=50.0)
    log = read_mechanics(p, scene=scene, time_column="time", angle_column="alpha")
    assert log["strain"].iloc[1] == pytest.approx(0.2 * 12.7 / (50.0 - 12.7), rel=1e-15)


def test_columns_from_scene(tmp_path):
    p = write_csv(tmp_path / "log.csv", "t,g\n0,0\n1,1\n")
    scene = Scene().with_overrides(mechanics=str(p), time_column="t", strain_column="g")
    log = read_mechanics(scene=scene)
    np.testing.assert_array_equal(log["t_s"], [0, 1])
    # a flag for the angle replaces the scene's strain column
    with pytest.raises(InputError, match="r_inner_mm"):
        read_mechanics(scene=scene, angle_column="g")


@pytest.mark.parametrize(
    "text, kwargs, match",
    [
        ("t_s,g\n0,0\n1,1\n", {"strain_column": "x"}, "no column 'x'"),
        ("t_s,g\n0,0\n1,1\n", {}, "exactly one"),
        ("t_s,g\n0,0\n1,1\n", {"strain_column": "g", "angle_column": "g"}, "exactly one"),
        ("t_s,g\n0,0\n1,abc\n", {"strain_column": "g"}, "non-numeric"),
        ("t_s,g\n0,0\n0,1\n", {"strain_column": "g"}, "strictly increasing"),
        ("t_s,g\n0,0\n", {"strain_column": "g"}, "fewer than two"),
        ("t_s,a\n0,0\n1,1\n", {"angle_column": "a"}, "r_inner_mm and r_outer_mm"),
    ],
)
def test_bad_logs(tmp_path, text, kwargs, match):
    p = write_csv(tmp_path / "log.csv", text)
    with pytest.raises(InputError, match=match):
        read_mechanics(p, **kwargs)


def test_missing_log(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_mechanics(tmp_path / "nope.csv", strain_column="g")
    with pytest.raises(InputError, match="no mechanical log"):
        read_mechanics(strain_column="g")


def test_align_interpolates_and_never_extrapolates(tmp_path):
    p = write_csv(tmp_path / "log.csv", "t_s,g\n10,1\n20,3\n40,4\n")
    log = read_mechanics(p, strain_column="g")
    got = align_strain(log, [0, 10, 15, 30, 40, 41])
    np.testing.assert_array_equal(got[1:5], [1, 2, 3.5, 4])
    assert math.isnan(got[0]) and math.isnan(got[5])


def test_linear_fit_against_scipy():
    rng = np.random.default_rng(3)
    x = np.linspace(0, 0.02, 40)
    y = 5 + 3000 * x + rng.normal(0, 2, 40)
    slope, se, icpt, se_i = linear_fit(x, y)
    ref = scipy.stats.linregress(x, y)
    assert slope == pytest.approx(ref.slope, rel=1e-10)
    assert se == pytest.approx(ref.stderr, rel=1e-10)
    assert icpt == pytest.approx(ref.intercept, rel=1e-10)
    assert se_i == pytest.approx(ref.intercept_stderr, rel=1e-10)


def test_linear_fit_degenerate():
    assert all(math.isnan(v) for v in linear_fit([1.0], [2.0]))
    assert all(math.isnan(v) for v in linear_fit([1.0, 1.0, 1.0], [2.0, 3.0, 4.0]))
    s, se, i, se_i = linear_fit([0.0, 1.0], [1.0, 3.0])
    assert (s, i) == (2.0, 1.0) and math.isnan(se) and math.isnan(se_i)


def test_strain_fits_split_at_modulation_start():
    t = np.arange(0.0, 100.0, 1.0)
    g = t * 1e-3
    n = np.where(t < 50, 1000 * g, 1000 * 0.05 + 300 * (g - 0.05))
    fits = strain_fits(t, g, n, modulation_start_s=50.0, norm=2.0)
    assert list(fits.columns) == list(FITS)
    before, after = fits.iloc[0], fits.iloc[1]
    assert before["regime"] == "before" and before["n_points"] == 50 and before["t_to_s"] == 49
    assert before["slope"] == pytest.approx(1000)
    # Poisson errors of the cumulative count, not the (zero) residual scatter of an exact line
    assert before["slope_stderr"] == pytest.approx(_naive_cumulative_fit(g[:50], n[:50])[1], rel=1e-9)
    assert before["slope_stderr"] > 0
    assert after["regime"] == "after" and after["t_from_s"] == 50 and after["slope"] == pytest.approx(300)
    assert after["slope_normalised"] == pytest.approx(600)


def test_strain_fits_skip_nan_and_unusable():
    t = np.arange(10.0)
    g = np.where(t < 2, np.nan, t)
    n = 2 * t
    usable = t != 5
    fits = strain_fits(t, g, n, modulation_start_s=100.0, usable=usable)
    assert fits.iloc[0]["n_points"] == 7
    assert fits.iloc[1]["n_points"] == 0 and math.isnan(fits.iloc[1]["slope"])


def test_curves_normalisation(tmp_path):
    scene = make_scene(sigma0_pa=1000.0, modulation_start_s=30.0)
    boxes = make_boxes([1, 2, 6, 7], area=2.5)  # S = 10 mm²
    pairs = make_pairs([10, 20, 30, 40, 50])
    spots = make_spots([1, 2, 2, 3, 4, 5, 5, 5], np.ones(8))
    p = write_csv(tmp_path / "log.csv", "t_s,g\n0,0\n60,0.06\n")
    curve, fits, info = curves(spots, pairs, scene, log=read_mechanics(p, strain_column="g"), boxes=boxes)
    assert info["area_mm2"] == pytest.approx(10.0) and info["norm"] == pytest.approx(100.0)
    np.testing.assert_allclose(curve["strain"], [0.01, 0.02, 0.03, 0.04, 0.05])
    np.testing.assert_array_equal(curve["n_c"], [1, 3, 4, 5, 8])
    np.testing.assert_allclose(curve["n_c_normalised"], 100.0 * np.array([1, 3, 4, 5, 8]))
    assert list(fits["n_points"]) == [2, 3]
    assert fits.iloc[0]["slope"] == pytest.approx(200.0)
    assert fits.iloc[1]["slope"] == pytest.approx(linear_fit([0.03, 0.04, 0.05], [4, 5, 8])[0])


def _naive_cumulative_fit(x, n):
    """Least squares as a linear map from the counts, variances propagated through it."""
    x = np.asarray(x, float)
    n = np.asarray(n, float)
    m = len(x)
    design = np.column_stack([np.ones(m), x])
    coef_map = np.linalg.pinv(design)  # (2, m): [intercept, slope] = coef_map @ n
    # n = n0 * 1 + L @ dn with L[i, k] = 1 for k <= i (k = 1..m-1)
    L = np.tril(np.ones((m, m)))[:, 1:]
    dn = np.diff(n)
    icpt, slope = coef_map @ n
    var_slope = (coef_map[1] @ np.ones(m)) ** 2 * n[0] + np.sum((coef_map[1] @ L) ** 2 * dn)
    var_icpt = (coef_map[0] @ np.ones(m)) ** 2 * n[0] + np.sum((coef_map[0] @ L) ** 2 * dn)
    return slope, np.sqrt(var_slope), icpt, np.sqrt(var_icpt)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("m", [2, 3, 17, 200])
def test_cumulative_fit_against_naive(seed, m):
    rng = np.random.default_rng(seed)
    x = 0.2 + np.cumsum(rng.uniform(0.0, 0.01, m))
    n = 30 + np.cumsum(rng.poisson(3.0, m))
    np.testing.assert_allclose(cumulative_fit(x, n), _naive_cumulative_fit(x, n), rtol=1e-9, atol=1e-9)
    assert cumulative_fit(x, n)[::2] == pytest.approx(linear_fit(x, n)[::2], rel=1e-12, abs=1e-9)


def test_cumulative_fit_degenerate():
    assert all(math.isnan(v) for v in cumulative_fit([1.0], [2.0]))
    assert all(math.isnan(v) for v in cumulative_fit([1.0, 1.0], [2.0, 3.0]))
    s, se, i, se_i = cumulative_fit([0.0, 1.0], [4.0, 13.0])  # two points: slope = dn / dx, se = sqrt(dn) / dx
    assert (s, se) == pytest.approx((9.0, 3.0)) and i == pytest.approx(4.0) and se_i == pytest.approx(2.0)


def test_cumulative_fit_errors_are_calibrated_on_poisson_counts():
    """z-scores of the slope and intercept have unit spread; the residual-based ones do not."""
    rng = np.random.default_rng(7)
    rate = 400.0  # events per unit strain, uniform since strain 0
    m, reps = 120, 2000
    z_slope, z_icpt, z_ols = [], [], []
    for _ in range(reps):
        x = 0.3 + np.cumsum(rng.uniform(0.0, 4e-3, m))  # irregular strain steps
        n0 = rng.poisson(rate * x[0])
        n = n0 + np.concatenate([[0], np.cumsum(rng.poisson(rate * np.diff(x)))])
        s, se, i, se_i = cumulative_fit(x, n)
        z_slope.append((s - rate) / se)
        z_icpt.append(i / se_i)  # the true line passes through the origin
        z_ols.append((s - rate) / linear_fit(x, n)[1])
    for z in (z_slope, z_icpt):
        assert abs(np.mean(z)) < 0.1
        assert 0.92 < np.std(z) < 1.08
    assert np.std(z_ols) > 2.0  # what the ordinary fit's errors would have claimed
