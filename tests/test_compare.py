"""The comparison's statistics and bookkeeping, on hand-built tables."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import optimize, stats

import dwspipe
from dwspipe.comparison import (
    _bin_index,
    compare,
    fit_constant,
    fit_parameters,
    observed_model_counts,
    parse_fit,
    pearson_chi2,
    poisson_deviance,
    regime_slopes,
)
from dwspipe.errors import InputError


def density_table(counts, exposure, *, r_edges=None, t_edges=None):
    """A density table on an (annulus × window) grid, windows varying fastest per annulus."""
    counts = np.asarray(counts)
    n = counts.size
    r_edges = np.arange(n + 1.0) if r_edges is None else np.asarray(r_edges, dtype=float)
    t_edges = np.array([0.0, 100.0]) if t_edges is None else np.asarray(t_edges, dtype=float)
    na, nw = len(r_edges) - 1, len(t_edges) - 1
    assert na * nw == n
    a, w = np.divmod(np.arange(n), nw)
    exposure = np.asarray(exposure, dtype=float)
    time = t_edges[1:][w] - t_edges[:-1][w]
    with np.errstate(divide="ignore", invalid="ignore"):
        dens = np.where(exposure > 0, counts / exposure, np.nan)
        se = np.where(exposure > 0, np.sqrt(counts) / exposure, np.nan)
    return pd.DataFrame(
        {
            "annulus": a,
            "window": w,
            "r_min_mm": r_edges[:-1][a],
            "r_max_mm": r_edges[1:][a],
            "t_start_s": t_edges[:-1][w],
            "t_end_s": t_edges[1:][w],
            "count": counts.astype(np.int64),
            "observed_area_mm2": exposure / time,
            "observed_time_s": time,
            "density_per_mm2_s": dens,
            "stderr": se,
        }
    )


def model_table(density, unit):
    return pd.DataFrame(
        {
            **{k: density[k] for k in ("r_min_mm", "r_max_mm", "t_start_s", "t_end_s")},
            "model_unit_count": np.asarray(unit, dtype=float),
        }
    )


# ----------------------------------------------------------------------------- fit_constant


def test_fit_constant_by_hand():
    C, se = fit_constant([4, 9], [2.0, 3.0])
    assert C == pytest.approx(13 / 5)
    assert se == pytest.approx(math.sqrt(13) / 5)
    assert pearson_chi2([4, 9], [5.2, 7.8]) == pytest.approx(1.2**2 / 5.2 + 1.2**2 / 7.8)


@pytest.mark.parametrize("seed", range(5))
def test_fit_constant_is_the_poisson_mle_and_fixed_point_of_model_weighted_wls(seed):
    rng = np.random.default_rng(seed)
    m = rng.uniform(0.1, 5.0, size=20)
    n = rng.poisson(3.0 * m)
    C, se = fit_constant(n, m)
    nll = lambda c: -np.sum(stats.poisson.logpmf(n, c * m))  # noqa: E731
    best = optimize.minimize_scalar(nll, bounds=(1e-3, 20), method="bounded", options={"xatol": 1e-10})
    assert C == pytest.approx(best.x, rel=1e-6)
    # WLS with sigma^2 = C m is a fixed point
    w = 1.0 / (C * m)
    assert np.sum(w * m * n) / np.sum(w * m * m) == pytest.approx(C, rel=1e-12)
    # standard error = inverse Fisher information sqrt(C / sum m)
    assert se == pytest.approx(math.sqrt(C / m.sum()), rel=1e-12)


def test_fit_constant_rejects_bad_input():
    with pytest.raises(InputError, match="same non-zero length"):
        fit_constant([1, 2], [1.0])
    with pytest.raises(InputError, match="counts must be"):
        fit_constant([-1, 2], [1.0, 1.0])
    with pytest.raises(InputError, match="unit_counts must be"):
        fit_constant([1, 2], [0.0, 1.0])


def test_deviance_matches_likelihood_ratio():
    n = np.array([0, 3, 7, 1])
    mu = np.array([0.5, 2.0, 8.0, 1.5])
    ll_sat = np.sum(stats.poisson.logpmf(n, np.maximum(n, 1e-300)))
    ll = np.sum(stats.poisson.logpmf(n, mu))
    assert poisson_deviance(n, mu) == pytest.approx(2 * (ll_sat - ll), rel=1e-12)


# ----------------------------------------------------------------------------- compare


def test_compare_by_hand():
    d = density_table([4, 9], [10.0, 20.0])
    res = compare(d, model_table(d, [2.0, 3.0]))
    assert res.constant == pytest.approx(2.6)
    assert res.dof == 1
    assert res.chi2 == pytest.approx(1.2**2 / 5.2 + 1.2**2 / 7.8)
    assert res.p_value == pytest.approx(stats.chi2.sf(res.chi2, 1))
    t = res.table
    assert list(t["expected_count"]) == pytest.approx([5.2, 7.8])
    assert list(t["residual_se"]) == pytest.approx([-1.2 / math.sqrt(5.2), 1.2 / math.sqrt(7.8)])
    assert list(t["model_density_per_mm2_s"]) == pytest.approx([5.2 / 10, 7.8 / 20])
    assert list(t["model_stderr"]) == pytest.approx([math.sqrt(5.2) / 10, math.sqrt(7.8) / 20])
    assert t["used"].all()
    assert list(t["annulus"]) == [0, 1]


def test_compare_from_model_density_only():
    """Without model_unit_count the model density is multiplied by the measured exposure."""
    d = density_table([4, 9], [10.0, 20.0])
    md = model_table(d, [2.0, 3.0]).drop(columns="model_unit_count")
    md["density_per_mm2_s"] = [0.2, 0.15]
    res = compare(d, md)
    assert res.constant == pytest.approx(2.6)


def test_compare_accepts_bins_in_any_order():
    d = density_table([4, 9, 2, 5], [10.0, 20.0, 5.0, 8.0], t_edges=[0.0, 50.0, 100.0], r_edges=[0, 1, 2])
    md = model_table(d, [2.0, 3.0, 1.0, 2.5]).iloc[::-1]
    res = compare(d, md)
    assert list(res.table["model_unit_count"]) == [2.0, 3.0, 1.0, 2.5]


def test_unobserved_bins_are_left_out():
    d = density_table([4, 0, 9], [10.0, 0.0, 20.0])
    res = compare(d, model_table(d, [2.0, 0.0, 3.0]))
    assert res.n_bins == 2 and res.dof == 1
    assert list(res.table["used"]) == [True, False, True]
    assert np.isnan(res.table["residual_se"][1])
    assert np.isnan(res.table["model_density_per_mm2_s"][1])


@pytest.mark.parametrize(
    "counts, unit, match",
    [
        ([0, 0], [1.0, 1.0], "no hot spot"),
        ([1, 3], [0.0, 1.0], "predicts no hot spot"),
        ([1, 3], [np.nan, 1.0], "invalid"),
        ([1, 3], [-1.0, 1.0], "invalid"),
    ],
)
def test_compare_bad_input(counts, unit, match):
    d = density_table(counts, [10.0, 10.0])
    with pytest.raises(InputError, match=match):
        compare(d, model_table(d, unit))


def test_compare_bins_must_match():
    d = density_table([1, 3], [10.0, 10.0])
    md = model_table(d, [1.0, 1.0])
    with pytest.raises(InputError, match="bins"):
        compare(d, md.iloc[:1])
    md.loc[1, "t_end_s"] = 99.0
    with pytest.raises(InputError, match="no bin r = 1..2 mm"):
        compare(d, md)
    with pytest.raises(InputError, match="missing column"):
        compare(d.drop(columns="count"), model_table(d, [1.0, 1.0]))
    with pytest.raises(InputError, match="model_unit_count or a density"):
        compare(d, md.drop(columns="model_unit_count"))
    with pytest.raises(InputError, match="all have zero observed"):
        d0 = density_table([0, 0], [0.0, 0.0])
        compare(d0, model_table(d0, [1.0, 1.0]))


def test_public_name_is_the_function():
    assert dwspipe.compare is compare
    d = density_table([4, 9], [10.0, 20.0])
    assert dwspipe.compare(d, model_table(d, [2.0, 3.0])).constant == pytest.approx(2.6)


def test_public_name_after_submodule_import(tmp_path):
    """``import dwspipe.comparison`` first must not shadow ``dwspipe.compare``."""
    import subprocess
    import sys

    code = "import dwspipe.comparison, dwspipe.cli.compare; import dwspipe; print(callable(dwspipe.compare))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


def test_calibration_of_constant_and_chi2():
    """Over many Poisson data sets: C within 2 se ~95 % of the time, mean chi2/dof ~ 1,
    also with small expected counts (the model variance keeps Pearson's chi2 unbiased)."""
    rng = np.random.default_rng(7)
    K, C_true = 30, 2.0
    m = rng.uniform(0.5, 4.0, size=K)  # expected counts 1..8
    d = density_table(np.zeros(K, dtype=int), np.full(K, 10.0))
    md = model_table(d, m)
    z, cpd = [], []
    for _ in range(400):
        d["count"] = rng.poisson(C_true * m)
        res = compare(d, md)
        z.append((res.constant - C_true) / res.constant_stderr)
        cpd.append(res.chi2_per_dof)
    z = np.array(z)
    assert 0.92 < np.mean(np.abs(z) < 2) < 0.98
    assert abs(np.mean(z)) < 0.15
    assert np.mean(cpd) == pytest.approx(1.0, abs=0.05)


def test_wrong_model_is_rejected_and_right_one_not():
    rng = np.random.default_rng(3)
    r = np.linspace(1, 4, 8)
    m_true = 20.0 / r**2
    d = density_table(rng.poisson(m_true), np.full(8, 10.0))
    right = compare(d, model_table(d, m_true))
    wrong = compare(d, model_table(d, np.ones(8)))
    assert right.p_value > 0.01
    assert wrong.p_value < 0.01


# ----------------------------------------------------------------------------- the observed region


def _brute_force_counts(g, boxes, pairs, r_edges, t_edges, tau):
    """Loop over bins, pairs and boxes: expected count for a time-independent f = g(r)."""
    out = np.zeros((len(r_edges) - 1, len(t_edges) - 1))
    for _, p in pairs.iterrows():
        if p.excluded or p.missing:
            continue
        w = [k for k in range(len(t_edges) - 1) if t_edges[k] < p.t_s <= t_edges[k + 1]]
        if not w:
            continue
        for _, b in boxes.iterrows():
            if b.flat in set(p.undefined_boxes):
                continue
            a = [
                k
                for k in range(len(r_edges) - 1)
                if r_edges[k] <= b.r_mm < r_edges[k + 1] or (k == len(r_edges) - 2 and b.r_mm == r_edges[-1])
            ]
            if a:
                out[a[0], w[0]] += tau * b.area_mm2 * g(b.r_mm) * p.dt_s / tau
    return out


def test_observed_model_counts_against_brute_force(rng):
    tau = 50.0
    nb = 40
    r_b = np.round(rng.uniform(2.0, 10.0, size=nb), 3)
    r_b[:5] = r_b[5:10]  # repeated radii
    boxes = pd.DataFrame({"r_mm": r_b, "area_mm2": rng.uniform(0.5, 1.5, size=nb), "flat": np.arange(nb) * 3})
    t = np.cumsum(rng.uniform(5.0, 15.0, size=25))
    t = np.round(t, 6)
    dt = np.diff(np.concatenate([[0.0], t]))
    pairs = pd.DataFrame(
        {
            "frame": np.arange(1, 26),
            "t_s": t,
            "dt_s": dt,
            "excluded": rng.random(25) < 0.15,
            "missing": rng.random(25) < 0.1,
            "undefined_boxes": [
                np.array(rng.choice(boxes.flat, size=rng.integers(0, 4), replace=False)) for _ in range(25)
            ],
        }
    )
    r_edges = np.array([2.0, 4.0, 7.0, 10.0])
    t_edges = np.array([0.0, 100.0, 200.0, t[-1]])
    counts = np.zeros((3, 3), dtype=int)
    dens = density_table(counts.ravel(), np.ones(9), r_edges=r_edges, t_edges=t_edges)
    g = lambda r: 1.0 / r**2  # noqa: E731
    radii = np.unique(r_b)
    times = np.unique(np.concatenate([[0.0], t, t - dt]))
    int_f = (times / tau)[:, None] * g(radii)[None, :]
    got = observed_model_counts(
        int_f, radii_mm=radii, times_s=times, boxes=boxes, pairs=pairs, density=dens, time_scale_s=tau
    )
    want = _brute_force_counts(g, boxes, pairs, r_edges, t_edges, tau)
    assert got["model_unit_count"].to_numpy() == pytest.approx(want.ravel(), rel=1e-12)
    # exposure: same loops with g = 1
    want_e = _brute_force_counts(lambda r: 1.0, boxes, pairs, r_edges, t_edges, tau)
    assert got["exposure_mm2_s"].to_numpy() == pytest.approx(want_e.ravel(), rel=1e-12)


def test_observed_model_counts_need_the_grid():
    boxes = pd.DataFrame({"r_mm": [1.0, 2.0], "area_mm2": [1.0, 1.0], "flat": [0, 1]})
    pairs = pd.DataFrame(
        {
            "frame": [1],
            "t_s": [10.0],
            "dt_s": [10.0],
            "excluded": [False],
            "missing": [False],
            "undefined_boxes": [np.array([], dtype=np.int64)],
        }
    )
    dens = density_table([0, 0], [1.0, 1.0], r_edges=[0.5, 1.5, 2.5], t_edges=[0.0, 10.0])
    with pytest.raises(InputError, match="not on the model's grid"):
        observed_model_counts(
            np.zeros((2, 1)),
            radii_mm=[1.0],
            times_s=[0.0, 10.0],
            boxes=boxes,
            pairs=pairs,
            density=dens,
            time_scale_s=1.0,
        )


def test_bin_index_conventions():
    lo, hi = np.array([0.0, 1.0]), np.array([1.0, 2.0])
    assert list(_bin_index([0.0, 0.5, 1.0, 2.0, 2.5, -0.1], lo, hi)) == [0, 0, 1, 1, -1, -1]
    assert list(_bin_index([0.0, 0.5, 1.0, 2.0, 2.5], lo, hi, left_open=True)) == [-1, 0, 0, 1, -1]


# ----------------------------------------------------------------------------- parameter fits


def test_fit_parameters_recovers_a_decay_time():
    rng = np.random.default_rng(11)
    t = np.linspace(0, 10, 25)
    shape = lambda theta: 50.0 * np.exp(-t / theta[0]) + 1.0  # noqa: E731
    C_true, tau_true = 1.5, 3.0
    zs, sds = [], []
    for _ in range(30):
        n = rng.poisson(C_true * shape([tau_true]))
        f = fit_parameters(shape, n, [1.0], names=["tau"], bounds=[(0.1, 50.0)])
        assert f.success and f.names == ("C", "tau")
        zs.append((f.values[1] - tau_true) / f.stderr[1])
        sds.append(f.stderr[1])
        assert f.correlation.shape == (2, 2)
        assert f.correlation[0, 1] == pytest.approx(f.correlation[1, 0])
        assert abs(f.correlation[0, 1]) <= 1.0
    zs = np.array(zs)
    assert np.mean(np.abs(zs) < 3) == 1.0
    assert 0.6 < np.std(zs) < 1.5  # the Fisher errors are the right size


def test_fit_parameters_respects_bounds():
    t = np.linspace(0, 10, 25)
    shape = lambda theta: 50.0 * np.exp(-t / theta[0]) + 1.0  # noqa: E731
    n = np.random.default_rng(1).poisson(shape([3.0]))
    f = fit_parameters(shape, n, [5.0], names=["tau"], bounds=[(4.0, 10.0)])
    assert 4.0 <= f.values[1] <= 4.0 + 1e-6
    with pytest.raises(InputError, match="outside its bounds"):
        fit_parameters(shape, n, [1.0], names=["tau"], bounds=[(4.0, 10.0)])


def test_parse_fit():
    assert parse_fit("a,time_scale_s=50:200") == {"a": (0.0, math.inf), "time_scale_s": (50.0, 200.0)}
    for bad, match in (
        ("b", "unknown parameter"),
        ("a=1", "LO:HI"),
        ("a=2:1", "LO < HI"),
        ("a,a", "twice"),
        (",", "no parameter"),
    ):
        with pytest.raises(InputError, match=match):
            parse_fit(bad)


# ----------------------------------------------------------------------------- N_c against strain


def test_regime_slopes_on_exact_lines():
    t = np.arange(0.0, 100.0, 1.0)
    g = np.where(t < 50, 0.01 * t, 0.5 + 0.002 * (t - 50))
    nc = np.where(t < 50, 400 * g, 200 + 100 * (g - 0.5))
    s = regime_slopes(t, nc, g, modulation_start_s=50.0)
    assert list(s["regime"]) == ["before", "after"]
    assert s["slope"].to_numpy() == pytest.approx([400.0, 100.0])
    assert s["stderr"][0] == pytest.approx(math.sqrt(nc[49] - nc[0]) / (g[49] - g[0]))
    one = regime_slopes(t, nc, g, modulation_start_s=None)
    assert np.isnan(one["slope"][1])
    assert np.isnan(regime_slopes(t, nc, np.full_like(t, np.nan), modulation_start_s=50.0)["slope"]).all()
