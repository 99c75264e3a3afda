"""Naive NumPy twins of the kernels, written for obviousness, not speed."""

from __future__ import annotations

import numpy as np

# --------------------------------------------------------------------------- correlation


def correlation_map(a, b, box, mask=None):
    """Two-pass float64 Pearson coefficient per box, one box at a time.

    NaN where a box is not entirely inside ``mask``, holds a NaN pixel, or is
    constant (all pixels equal) in either frame.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ny, nx = a.shape[0] // box, a.shape[1] // box
    g = np.full((ny, nx), np.nan)
    for i in range(ny):
        for j in range(nx):
            sl = np.s_[i * box : (i + 1) * box, j * box : (j + 1) * box]
            if mask is not None and not np.all(np.asarray(mask)[sl] != 0):
                continue
            x = a[sl].ravel()
            y = b[sl].ravel()
            if np.isnan(x).any() or np.isnan(y).any():
                continue
            if x.min() == x.max() or y.min() == y.max():
                continue
            dx = x - x.mean()
            dy = y - y.mean()
            g[i, j] = np.sum(dx * dy) / np.sqrt(np.sum(dx * dx) * np.sum(dy * dy))
    return g


# ---------------------------------------------------------------- model
# The fluidity model integrated with scipy.integrate.solve_ivp, one call per
# smooth piece of the imposed stress (the kinks of the triangular wave are
# known, so no solver ever steps over one), on the original (f, int f,
# int sigma f) form. Used as the oracle of dwspipe.model.simulate.


def _pieces(params, t_end):
    """(start, end, s_at_start, slope, kind) of the smooth stress pieces covering [0, t_end]."""
    out = []
    tm = params.modulation_start
    if not params.modulated:
        return [(0.0, t_end, params.s0, 0.0, "const")]
    if tm > 0:
        out.append((0.0, min(tm, t_end), params.s0, 0.0, "const"))
    T = 1.0 / params.f_sigma
    start = tm
    end = tm + T / 4
    k = -1
    while start < t_end:
        out.append((start, min(end, t_end), k, 0.0, params.waveform))
        k += 1
        start = tm + T / 4 + k * T / 2
        end = start + T / 2
    return out


def _stress_and_rate(params, t, piece):
    start, end, k, _, kind = piece
    if kind == "const":
        return params.s0, 0.0
    u = t - params.modulation_start
    w = 2 * np.pi * params.f_sigma
    if kind == "triangular":
        s = params.s0 + params.delta * (2 / np.pi) * np.arcsin(np.clip(np.sin(w * u), -1, 1))
        rate = 4 * params.delta * params.f_sigma
        slope = rate if (k < 0 or k % 2 == 1) else -rate
        return s, slope
    return params.s0 + params.delta * np.sin(w * u), params.delta * w * np.cos(w * u)


def model_scipy(params, times, r, *, rtol=1e-12, atol=1e-30, method="DOP853"):
    """f, int f and gamma at radius r and the given times (one solve_ivp per piece).

    Returns (f, int_f, gamma, n_calls). Stops (with NaN) if a piece fails.
    """
    from scipy.integrate import solve_ivp

    times = np.asarray(times, dtype=float)
    q = (params.r_inner / r) ** 2
    a = params.a
    f_out = np.full(times.shape, np.nan)
    i_out = np.full(times.shape, np.nan)
    j_out = np.full(times.shape, np.nan)
    state = np.array([params.f0, 0.0, 0.0])
    f_out[times == 0] = params.f0
    i_out[times == 0] = 0.0
    j_out[times == 0] = 0.0
    calls = 0
    for piece in _pieces(params, times[-1]):
        start, end = piece[0], piece[1]
        if end <= start:
            continue

        def rhs(t, z, piece=piece):
            s, sd = _stress_and_rate(params, t, piece)
            sig, sigd = q * s, q * sd
            f = z[0]
            gd = sigd + f * sig
            return [-a * (f * f - gd * gd), f, sig * f]

        inside = np.flatnonzero((times > start) & (times <= end))
        stops = [times[i] for i in inside] + [end]
        t0 = start
        for n, stop in enumerate(stops):
            if stop > t0:
                sol = solve_ivp(rhs, (t0, stop), state, method=method, rtol=rtol, atol=atol)
                calls += 1
                if not sol.success:
                    return f_out, i_out, np.full(times.shape, np.nan), calls
                state = sol.y[:, -1]
                t0 = stop
            if n < inside.size:
                f_out[inside[n]], i_out[inside[n]], j_out[inside[n]] = state
    s_t = np.array([_stress_at(params, t) for t in times]) * q
    gamma = s_t - params.s0 * q + j_out
    return f_out, i_out, gamma, calls


def _stress_at(params, t):
    if not params.modulated or t < params.modulation_start:
        return params.s0
    u = t - params.modulation_start
    w = 2 * np.pi * params.f_sigma
    if params.waveform == "triangular":
        return params.s0 + params.delta * (2 / np.pi) * np.arcsin(np.clip(np.sin(w * u), -1, 1))
    return params.s0 + params.delta * np.sin(w * u)


def blowup_scipy(params, r, t_max, *, rtol=1e-12):
    """Blow-up time of f at radius r from the linear (x, y) form with an event y = 0 (NaN if none)."""
    from scipy.integrate import solve_ivp

    q = (params.r_inner / r) ** 2
    a = params.a
    state = np.array([params.f0, 1.0])
    for piece in _pieces(params, t_max):
        start, end = piece[0], piece[1]
        if end <= start:
            continue

        def rhs(t, z, piece=piece):
            s, sd = _stress_and_rate(params, t, piece)
            sig, sigd = q * s, q * sd
            return [a * (2 * sig * sigd * z[0] + sigd * sigd * z[1]), a * (1 - sig * sig) * z[0]]

        def cross(t, z):
            return z[1]

        cross.terminal = True
        cross.direction = -1
        sol = solve_ivp(rhs, (start, end), state, method="DOP853", rtol=rtol, atol=1e-300, events=cross)
        if sol.t_events[0].size:
            return float(sol.t_events[0][0])
        state = sol.y[:, -1] / np.abs(sol.y[:, -1]).max()
    return np.nan


def constant_stress_naive(a, sigma, f0, t):
    """f and int f at constant stress by the obvious formulas (no blow-up handling)."""
    c = a * (1 - sigma * sigma)
    f = f0 / (1 + a * f0 * (1 - sigma * sigma) * t)
    integral = np.log1p(a * f0 * (1 - sigma * sigma) * t) / c if c != 0 else f0 * t
    return f, integral
