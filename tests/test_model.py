"""The fluidity model: closed forms, scipy oracle, extremes, invariants, API."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dwspipe.errors import InputError
from dwspipe.kernels import model as km
from dwspipe.model import (
    DENSITY_COLUMNS,
    ModelParams,
    averaged_solution,
    constant_stress_solution,
    f_star,
    params_from_scene,
    predicted_density,
    radial_nodes,
    simulate,
    stress,
)
from dwspipe.scene import Scene
from naive import blowup_scipy, constant_stress_naive, model_scipy

SAMPLE_DATA = Path(__file__).resolve().parents[1] / "sample_data"
PAPER = ModelParams(a=1.0, s0=0.8, delta=0.005, f_sigma=0.2, f0=1.0, r_inner=12.7, r_outer=50.0)


def rel(a, b):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b) / np.abs(b)))


def period_starts(p: ModelParams, n):
    """Times of the tops of the triangular wave (period boundaries of the solver)."""
    return p.modulation_start + (0.25 + np.asarray(n, dtype=float)) / p.f_sigma


# ------------------------------------------------------------ closed forms


@pytest.mark.parametrize("f0", [1.0, 1e6])
@pytest.mark.parametrize("sigma", [0.0, 0.8, 0.99])
def test_constant_stress_closed_form(f0, sigma):
    p = ModelParams(a=1.0, s0=sigma, delta=0.0, f_sigma=0.0, f0=f0, r_inner=1.0, r_outer=2.0, waveform="none")
    times = np.array([0.0, 1e-7, 1e-3, 1.0, 10.0, 1e3, 1e6])
    radii = np.array([1.0, 1.5])
    res = simulate(p, times=times, radii=radii)
    for k, r in enumerate(radii):
        s = sigma * (1.0 / r) ** 2
        f, integral = constant_stress_naive(1.0, s, f0, times[1:])
        assert rel(res.f[1:, k], f) <= 1e-10
        assert rel(res.int_f[1:, k], integral) <= 1e-10
        if s > 0:
            assert rel(res.gamma[1:, k], s * integral) <= 1e-10
        else:
            assert np.all(res.gamma[:, k] == 0)
    assert np.all(res.status == "ok") and np.all(np.isnan(res.t_blowup))
    assert np.all(res.f[0] == f0) and np.all(res.int_f[0] == 0)


@pytest.mark.parametrize("f0", [1.0, 1e6])
@pytest.mark.parametrize("sigma", [0.0, 0.8, 0.99])
def test_runge_kutta_on_constant_stress(f0, sigma):
    """The DOP853 stepper itself (a segment of zero slope) against the closed form."""
    seg = np.array([km.KIND_LINEAR, sigma, 0.0, 0.0, 0.0, 1.0, 1.0, sigma])
    z = np.array([f0, 1.0, 0.0, 0.0]) / max(f0, 1.0)
    z[2:] = 0.0
    targets = np.array([1e-6, 1e-3, 1.0, 10.0, 1e3])
    out = np.empty((targets.size, 4))
    scratch = np.empty((13, 4)), np.empty(4), np.empty(4)
    h, status, _, _, done = km.integrate_segment(seg, z, 1e3, -1.0, 1e-12, targets, out, 0, *scratch)
    assert status == km.STATUS_OK and done == targets.size
    f, integral = constant_stress_naive(1.0, sigma, f0, targets)
    assert rel(out[:, 0] / out[:, 1], f) <= 1e-10
    assert rel(out[:, 2], integral) <= 1e-10
    if sigma > 0:
        assert rel(out[:, 3], sigma * integral) <= 1e-10


@pytest.mark.parametrize("f0", [1.0, 1e6])
def test_blowup_time_constant_stress(f0):
    sigma = 1.05
    t_star = 1.0 / (f0 * (sigma**2 - 1))
    p = ModelParams(a=1.0, s0=sigma, delta=0.0, f_sigma=0.0, f0=f0, r_inner=1.0, r_outer=2.0, waveform="none")
    times = np.array([0.0, 0.5 * t_star, 2 * t_star])
    res = simulate(p, times=times, radii=[1.0, 1.5])
    assert res.status[0] == "fluidised" and res.status[1] == "ok"
    assert rel(res.t_blowup[0], t_star) <= 1e-9
    assert np.isfinite(res.f[1, 0]) and np.isinf(res.f[2, 0]) and np.isinf(res.int_f[2, 0])
    assert np.isinf(res.Nc[2]) and np.isfinite(res.Nc[1])
    assert "fluidised at t*" in res.messages()[0]
    # the stepper finds the same pole (zero crossing of y)
    seg = np.array([km.KIND_LINEAR, sigma, 0.0, 0.0, 0.0, 1.0, 1.0, sigma])
    z = np.array([f0, 1.0, 0.0, 0.0]) / max(f0, 1.0)
    z[2:] = 0.0
    scratch = np.empty((13, 4)), np.empty(4), np.empty(4)
    _, status, u_blow, _, _ = km.integrate_segment(seg, z, 3 * t_star, -1.0, 1e-10, np.empty(0), np.empty((0, 4)), 0, *scratch)
    assert status == km.STATUS_BLOWUP
    assert rel(u_blow, t_star) <= 1e-9
    # the closed form used as oracle agrees
    assert rel(constant_stress_solution(1.0, sigma, f0, 0.0)[2], t_star) <= 1e-15


def test_no_blowup_reported_beyond_the_simulated_span():
    p = PAPER.replace(s0=1.05, modulation_start=100.0)
    res = simulate(p, times=[0.0, 1.0], radii=[p.r_inner])
    assert res.status[0] == "ok" and np.isnan(res.t_blowup[0]) and np.isfinite(res.f[1, 0])
    res = simulate(p, times=[0.0, 1.0, 50.0], radii=[p.r_inner])
    assert res.status[0] == "fluidised" and rel(res.t_blowup[0], 1 / (1.05**2 - 1)) <= 1e-12


def test_blowup_under_modulation_matches_scipy_event():
    p = PAPER.replace(s0=1.05)
    res = simulate(p, times=[0.0, 20.0], radii=[p.r_inner, 30.0], rtol=1e-10)
    assert res.status[0] == "fluidised" and res.status[1] == "ok"
    assert rel(res.t_blowup[0], blowup_scipy(p, p.r_inner, 20.0)) <= 1e-9
    assert np.isinf(res.f[1, 0]) and np.isfinite(res.f[1, 1])
    # radial quadrature is split at r_c = R0 sqrt(s0)
    nodes, _ = radial_nodes(p, 8)
    rc = p.r_inner * np.sqrt(p.s0)
    assert np.sum(nodes < rc) == 8 and np.sum(nodes > rc) == 8


# ------------------------------------------------------ averaged solution


@pytest.mark.parametrize("delta", [1e-3, 5e-3, 2e-2])
@pytest.mark.parametrize("r_factor", [1.0, 2.0])
def test_period_mean_on_attractor_matches_averaged_theory(delta, r_factor):
    p = PAPER.replace(delta=delta)
    r = p.r_inner * r_factor
    q = 1.0 / r_factor**2
    fs = f_star(p, r)
    n0 = int(40.0 / (2 * p.a * (1 - (p.s0 * q) ** 2) * fs) * p.f_sigma) + 200  # ~e^-40 from the attractor
    t = period_starts(p, [n0, n0 + 1])
    res = simulate(p, times=t, radii=[r])
    mean_f = (res.int_f[1, 0] - res.int_f[0, 0]) * p.f_sigma
    delta_r = delta * q
    assert abs(mean_f / fs - 1) <= 5 * delta_r**2
    assert np.isfinite(res.t_fast[0])  # the fast path did the long stretch
    # the closed-form averaged solution reaches the same f*
    fa, _ = averaged_solution(p, t, r=r)
    assert rel(fa, fs) <= 1e-12


def test_averaged_solution_is_consistent():
    p = PAPER.replace(modulation_start=50.0)
    from scipy.integrate import quad

    t = np.linspace(0.0, 5000.0, 50001)
    f, integral = averaged_solution(p, t)
    # int f is the integral of f (quadrature over a few pieces, across t_m)
    edges = [0.0, 20.0, 50.0, 80.0, 700.0, 5000.0]
    for lo, hi in zip(edges[:-1], edges[1:]):
        ref = quad(lambda u: float(averaged_solution(p, u)[0]), lo, hi, epsabs=0, epsrel=1e-13, limit=200)[0]
        got = np.diff(averaged_solution(p, np.array([lo, hi]))[1])[0]
        assert abs(got / ref - 1) <= 1e-10
    f_c, i_c, _ = constant_stress_solution(p.a, p.s0, p.f0, t[t <= 50.0])
    assert rel(f[t <= 50.0], f_c) <= 1e-14 and rel(integral[1:][t[1:] <= 50.0], i_c[1:]) <= 1e-14
    # the full model follows the averaged one through the transient (to O(delta))
    res = simulate(p, times=t[::5000][1:], radii=[p.r_inner])
    assert rel(res.int_f[:, 0], integral[::5000][1:]) <= 5e-3


# ------------------------------------------------------------- scipy oracle

EXTREMES = {
    "paper": {},
    "f0=1e6": {"f0": 1e6},
    "s0=0.99": {"s0": 0.99},
    "s0=0.999": {"s0": 0.999},
    "delta=1e-6": {"delta": 1e-6},
    "a=100": {"a": 100.0},
    "sinusoidal": {"waveform": "sinusoidal"},
    "late start": {"modulation_start": 3.3},
    "delta=0.3": {"delta": 0.3},
}


@pytest.mark.parametrize("case", list(EXTREMES))
def test_against_scipy_one_call_per_ramp(case):
    p = PAPER.replace(**EXTREMES[case])
    times = np.array([0.0, 0.3, 1.0, 2.5, 7.3, 20.0])
    radii = [p.r_inner, 31.0]
    res = simulate(p, times=times, radii=radii, rtol=1e-11)
    assert np.all(res.status == "ok")
    for k, r in enumerate(radii):
        f, integral, gamma, _ = model_scipy(p, times, r)
        assert rel(res.f[1:, k], f[1:]) <= 1e-9, case
        assert rel(res.int_f[1:, k], integral[1:]) <= 1e-9, case
        assert rel(res.gamma[1:, k], gamma[1:]) <= 1e-9, case


def test_nc_and_alpha_against_scipy():
    p = PAPER
    times = np.array([0.0, 5.0, 20.0])
    res = simulate(p, times=times, n_radial=6, rtol=1e-11)
    nodes, weights = res.quad_radii, res.quad_weights
    nc = np.zeros(times.size)
    alpha = np.zeros(times.size)
    for r, w in zip(nodes, weights):
        _, integral, gamma, _ = model_scipy(p, times, r)
        nc += w * r * integral
        alpha += w * gamma / r
    assert rel(res.Nc[1:], nc[1:]) <= 1e-9
    assert rel(res.alpha[1:], alpha[1:]) <= 1e-9
    assert rel(res.mean_strain[1:], res.alpha[1:] * p.r_inner / (p.r_outer - p.r_inner)) <= 1e-15


def test_radial_quadrature_converges():
    times = [1e3]
    ref = simulate(PAPER, times=times, n_radial=64).Nc[0]
    assert abs(simulate(PAPER, times=times, n_radial=32).Nc[0] / ref - 1) <= 1e-10
    assert abs(simulate(PAPER, times=times, n_radial=16).Nc[0] / ref - 1) <= 1e-5


# ------------------------------------------------------ fast path, invariants


def test_fast_path_equals_direct_path_to_1e6():
    times = np.array([10.0, 1e3, 1e5, 1e6])
    radii = [PAPER.r_inner, 25.0, PAPER.r_outer]
    fast = simulate(PAPER, times=times, radii=radii, n_radial=2)
    direct = simulate(PAPER, times=times, radii=radii, n_radial=2, fast=False)
    assert np.all(np.isfinite(fast.t_fast)) and np.all(np.isnan(direct.t_fast))
    assert rel(fast.f, direct.f) <= 1e-8
    assert rel(fast.int_f, direct.int_f) <= 1e-8
    assert rel(fast.gamma, direct.gamma) <= 1e-8
    assert np.sum(fast.n_steps) * 20 < np.sum(direct.n_steps)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    s0=st.floats(0.0, 0.95),
    delta=st.floats(1e-4, 0.05),
    f_sigma=st.floats(0.05, 2.0),
    a=st.floats(0.1, 10.0),
    f0=st.floats(0.01, 100.0),
    wave=st.sampled_from(["triangular", "sinusoidal"]),
    tm=st.floats(0.0, 3.0),
)
def test_fast_path_equals_direct_path_random(s0, delta, f_sigma, a, f0, wave, tm):
    p = ModelParams(a=a, s0=s0, delta=delta, f_sigma=f_sigma, f0=f0, r_inner=1.0, r_outer=2.0,
                    waveform=wave, modulation_start=tm)
    times = tm + np.array([0.37, 13.1, 60.0, 200.0]) / f_sigma
    # rtol is a local tolerance: on a sinusoid the direct path's global error grows
    # like (number of steps) x rtol (~1e-5 at rtol 1e-8 over 200 periods), hence 1e-12
    fast = simulate(p, times=times, radii=[1.0, 1.7], n_radial=2, rtol=1e-12)
    direct = simulate(p, times=times, radii=[1.0, 1.7], n_radial=2, fast=False, rtol=1e-12)
    assert rel(fast.f, direct.f) <= 1e-8
    assert rel(fast.int_f, direct.int_f) <= 1e-8


def test_periodic_fluidity_scales_with_f_sigma():
    radii = [PAPER.r_inner, 25.0]
    values = []
    for f_sigma in (0.1, 0.2, 0.4):
        p = PAPER.replace(f_sigma=f_sigma)
        n = 30000
        t = period_starts(p, [n, n + 0.5, n + 1])  # top, bottom, top of the wave
        res = simulate(p, times=t, radii=radii, n_radial=2)
        values.append(np.concatenate([res.f.ravel(), [(res.int_f[2, 0] - res.int_f[0, 0]) * f_sigma]]) / f_sigma)
    assert rel(values[0], values[1]) <= 1e-8
    assert rel(values[2], values[1]) <= 1e-8


def test_times_and_radii_any_layout():
    times = np.array([0.0, 0.0, 3.0, 3.0, 1e4])
    radii = np.array([30.0, 12.7, 30.0, 50.0])
    res = simulate(PAPER, times=times, radii=radii)
    assert res.f.shape == res.int_f.shape == res.gamma.shape == (5, 4)
    assert np.array_equal(res.f[:, 0], res.f[:, 2]) and np.array_equal(res.f[1], res.f[0])
    single = simulate(PAPER, times=[3.0, 1e4], radii=[50.0])
    assert rel(res.int_f[3:, 3], single.int_f[:, 0]) <= 1e-12
    assert res.Nc.shape == (5,) and res.Nc[0] == 0
    # default radii are the quadrature nodes
    nodes = simulate(PAPER, times=[1.0], n_radial=5)
    assert np.array_equal(nodes.radii, nodes.quad_radii) and nodes.f.shape == (1, 5)


def test_stress_waveform():
    t = np.linspace(0, 23, 2301)
    tri = PAPER.s0 + PAPER.delta * (2 / np.pi) * np.arcsin(np.sin(2 * np.pi * PAPER.f_sigma * t))
    assert np.max(np.abs(stress(PAPER, t) - tri)) <= 1e-12
    late = PAPER.replace(modulation_start=2.0)
    assert np.all(stress(late, t[t < 2.0]) == PAPER.s0)
    sig = stress(PAPER, t, np.array([12.7, 25.4]))
    assert sig.shape == (t.size, 2) and np.allclose(sig[:, 1], sig[:, 0] / 4)


# ----------------------------------------------------------------- the paper


def test_paper_parameter_set():
    from dwspipe.scene import load_scene

    scene = load_scene(SAMPLE_DATA / "paper_model.toml")
    p = params_from_scene(scene)
    for name in ("a", "s0", "delta", "f_sigma", "f0"):
        assert getattr(p, name) == pytest.approx(getattr(PAPER, name), rel=1e-12), name
    assert p.waveform == "triangular"
    times = np.array([0.0, 1e2, 1e3, 1e4, 2e4, 5e4, 1e5, 1.5e5, 2e5])
    mod = simulate(p, times=times)
    relax = simulate(p.replace(waveform="none"), times=times)
    g_mod, g_rel = mod.mean_strain, relax.mean_strain
    # logarithmic creep without modulation: equal increments per decade ...
    per_decade = np.diff(g_rel[1:4 + 0])
    assert rel(per_decade[1], per_decade[0]) <= 0.05
    decade_4 = g_rel[6] - g_rel[3]
    assert rel(decade_4, per_decade[1]) <= 0.05
    # ... linear creep with it: constant rate once the transient is over
    rate_1 = (g_mod[7] - g_mod[6]) / 5e4
    rate_2 = (g_mod[8] - g_mod[7]) / 5e4
    assert rel(rate_1, rate_2) <= 0.01
    assert (g_mod[6] - g_mod[3]) > 5 * (g_mod[3] - g_mod[2])  # far from logarithmic
    # N_c against mean strain: linear in both regimes, smaller slope when rectified
    slope_relax = np.diff(relax.Nc[5:]) / np.diff(g_rel[5:])
    slope_mod = np.diff(mod.Nc[6:]) / np.diff(g_mod[6:])
    assert rel(slope_relax, slope_relax[-1]) <= 0.05
    assert rel(slope_mod, slope_mod[-1]) <= 0.01
    assert slope_mod[-1] < 0.7 * slope_relax[-1]
    # f(r): nearly uniform without modulation (bounded by 1/(1 - s0^2)), falling as 1/r^2 with it
    radii = np.array([p.r_inner, 20.0, 30.0, p.r_outer])
    late = np.array([1e5, 1e5 + 1 / p.f_sigma])  # one full period
    late = period_starts(p, np.round(late * p.f_sigma))
    fm = simulate(p, times=late, radii=radii)
    fr = simulate(p.replace(waveform="none"), times=late, radii=radii)
    ratio_relax = fr.f[0, 0] / fr.f[0, -1]
    assert 1 < ratio_relax <= 1 / (1 - p.s0**2) + 1e-9
    mean_f = np.diff(fm.int_f, axis=0)[0] * p.f_sigma
    fs = p.r_sigma * (p.r_inner / radii) ** 2 / np.sqrt(1 - p.s0**2 * (p.r_inner / radii) ** 4)
    delta_r = p.delta * (p.r_inner / radii) ** 2
    assert np.all(np.abs(mean_f / fs - 1) <= 5 * delta_r**2)
    assert mean_f[0] / mean_f[-1] > 10
    assert rel(mean_f[2] / mean_f[3], fs[2] / fs[3]) <= 1e-3
    assert rel(mean_f[2] / mean_f[3], (p.r_outer / 30.0) ** 2) <= 0.02  # ~ r^-2


# -------------------------------------------------------- predicted density


def test_predicted_density_uniform_fluidity():
    # s0 = 0: f = f0/(1 + a f0 t) everywhere, so the density is the window mean of f / time scale
    p = ModelParams(a=2.0, s0=0.0, delta=0.0, f_sigma=0.0, f0=3.0, r_inner=10.0, r_outer=40.0, waveform="none")
    r_edges = np.array([5.0, 10.0, 15.0, 27.5, 40.0, 45.0])
    t_edges = np.array([0.0, 500.0, 5000.0])
    df = predicted_density(p, r_edges=r_edges, t_edges=t_edges, time_scale_s=10.0)
    assert list(df.columns) == list(DENSITY_COLUMNS) and len(df) == 10
    tau = t_edges / 10.0
    integral = np.log1p(p.a * p.f0 * tau) / p.a
    expect = np.diff(integral) / np.diff(t_edges)
    inside = df[(df.r_min_mm >= 10) & (df.r_max_mm <= 40)]
    for k, e in enumerate(expect):
        d = inside[inside.t_start_s == t_edges[k]].density_per_mm2_s
        assert rel(d, np.full(len(d), e)) <= 1e-10
    outside = df[(df.r_max_mm <= 10) | (df.r_min_mm >= 40)]
    assert outside.density_per_mm2_s.isna().all() and (outside.observed_area_mm2 == 0).all()
    assert df.stderr.isna().all()
    assert rel(df.observed_area_mm2[(df.r_min_mm == 10)], np.pi * (15.0**2 - 10.0**2)) <= 1e-14


def test_predicted_density_sums_to_nc():
    p = PAPER
    t_edges = np.array([0.0, 2000.0, 20000.0])
    r_edges = np.linspace(p.r_inner, p.r_outer, 8)
    df = predicted_density(p, r_edges=r_edges, t_edges=t_edges, time_scale_s=2.0)
    res = simulate(p, times=t_edges / 2.0)
    for k in range(2):
        total = df[df.t_start_s == t_edges[k]]["count"].sum()
        assert rel(total, 2 * np.pi * (res.Nc[k + 1] - res.Nc[k])) <= 1e-7
    # the modulated density falls away from the vane in the late window
    late = df[df.t_start_s == 2000.0].density_per_mm2_s.to_numpy()
    assert np.all(np.diff(late) < 0)


def test_predicted_density_observed_fraction():
    p = PAPER
    r_edges = [12.7, 20.0, 35.0, 50.0]
    t_edges = [0.0, 1000.0, 4000.0]
    full = predicted_density(p, r_edges=r_edges, t_edges=t_edges)
    half = predicted_density(p, r_edges=r_edges, t_edges=t_edges, r_weights=([0.0], [0.5]))
    assert rel(half.observed_area_mm2, 0.5 * full.observed_area_mm2) <= 1e-12
    assert rel(half["count"], 0.5 * full["count"]) <= 1e-12
    assert rel(half.density_per_mm2_s, full.density_per_mm2_s) <= 1e-12
    # only the outer half of the middle annulus observed: its density is that of [27.5, 35]
    w = ([27.4999, 27.5001], [0.0, 1.0])
    part = predicted_density(p, r_edges=r_edges, t_edges=t_edges, r_weights=w, n_nodes=64)
    outer = predicted_density(p, r_edges=[27.5, 35.0], t_edges=t_edges, n_nodes=64)
    got = part[part.r_min_mm == 20.0].density_per_mm2_s.to_numpy()
    assert rel(got, outer.density_per_mm2_s.to_numpy()) <= 1e-3
    with pytest.raises(InputError, match="r_weights"):
        predicted_density(p, r_edges=r_edges, t_edges=t_edges, r_weights=([1.0, 2.0], [0.5, 1.5]))


def test_predicted_density_rejects_bad_edges():
    with pytest.raises(InputError, match="r_edges"):
        predicted_density(PAPER, r_edges=[20.0], t_edges=[0.0, 1.0])
    with pytest.raises(InputError, match="t_edges"):
        predicted_density(PAPER, r_edges=[20.0, 30.0], t_edges=[1.0, 0.5])
    with pytest.raises(InputError, match="t_edges"):
        predicted_density(PAPER, r_edges=[20.0, 30.0], t_edges=[-1.0, 0.5])
    with pytest.raises(InputError, match="time_scale_s"):
        predicted_density(PAPER, r_edges=[20.0, 30.0], t_edges=[0.0, 0.5], time_scale_s=0)


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "change, word",
    [
        ({"a": 0.0}, "a"),
        ({"s0": -0.1}, "s0"),
        ({"delta": float("nan")}, "delta"),
        ({"f0": 0.0}, "f0"),
        ({"r_inner": 60.0}, "r_inner"),
        ({"waveform": "square"}, "waveform"),
        ({"f_sigma": 0.0}, "f_sigma"),
        ({"modulation_start": -1.0}, "modulation_start"),
        ({"a": "x"}, "a"),
    ],
)
def test_params_rejected(change, word):
    with pytest.raises(InputError, match=word):
        dataclasses.replace(PAPER, **change)


def test_params_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER.a = 2.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"times": [1.0, 0.5]}, "non-decreasing"),
        ({"times": [-1.0, 0.5]}, ">= 0"),
        ({"times": [0.0, np.inf]}, "finite"),
        ({"times": []}, "non-empty"),
        ({"times": [1.0], "radii": [5.0]}, "radii"),
        ({"times": [1.0], "radii": []}, "radii"),
        ({"times": [1.0], "rtol": 1e-16}, "rtol"),
        ({"times": [1.0], "n_radial": 0}, "n_radial"),
    ],
)
def test_simulate_rejects_bad_input(kwargs, word):
    with pytest.raises(InputError, match=word):
        simulate(PAPER, **kwargs)
    with pytest.raises(InputError, match="ModelParams"):
        simulate({"a": 1}, times=[1.0])


def test_params_from_scene_names_every_missing_key():
    with pytest.raises(InputError) as exc:
        params_from_scene(Scene().validated())
    msg = str(exc.value)
    for key in ("sigma0_pa", "sigma_d_pa", "time_scale_s", "r_inner_mm", "r_outer_mm"):
        assert key in msg
    assert "\n" not in msg
    partial = Scene().with_overrides(sigma0_pa=100.0, r_inner_mm=1.0, r_outer_mm=2.0)
    with pytest.raises(InputError) as exc:
        params_from_scene(partial)
    assert "sigma_d_pa" in str(exc.value) and "sigma0_pa" not in str(exc.value)


def test_params_from_scene_mapping():
    scene = Scene().with_overrides(
        sigma0_pa=1100.0, delta_pa=7.5, f_sigma_hz=0.05, waveform="sinusoidal", modulation_start_s=30.0,
        a=2.0, sigma_d_pa=1375.0, f0=3.0, time_scale_s=4.0, r_inner_mm=12.7, r_outer_mm=50.0,
    )
    p = params_from_scene(scene)
    assert p == ModelParams(a=2.0, s0=0.8, delta=7.5 / 1375, f_sigma=0.2, f0=3.0, r_inner=12.7, r_outer=50.0,
                            waveform="sinusoidal", modulation_start=7.5)
    bad = scene.with_overrides(f_sigma_hz=0.0)
    with pytest.raises(InputError, match="f_sigma"):
        params_from_scene(bad)
