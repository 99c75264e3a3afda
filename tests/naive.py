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


# --------------------------------------------------------------------------- spots
# The scipy/bincount form of dwspipe.spots before its Numba kernel
# (dwspipe.kernels.spots.label_measure), kept as the reference that the kernel
# path must match bit for bit.


def label_hot_boxes(gI, threshold, connectivity):
    """``scipy.ndimage.label`` of ``gI < threshold`` (NaN is never hot): ``(int32 labels, n)``."""
    from scipy import ndimage

    with np.errstate(invalid="ignore"):
        hot = np.asarray(gI) < threshold  # NaN compares False
    structure = ndimage.generate_binary_structure(2, 1 if connectivity == 4 else 2)
    labels, n = ndimage.label(hot, structure=structure)
    return labels.astype(np.int32), int(n)


def spot_columns(gI, *, box_px, threshold, min_boxes=1, connectivity=8, frame=0, t_s=float("nan"),
                 center_px=None, pixel_size_um=None):
    """``(labels, columns or None)`` of :func:`dwspipe.spots.spot_columns`, by scipy and ``np.bincount``.

    Per-region sums are ``np.bincount`` over the labelled boxes in raster
    order; the minimum is ``np.minimum.at``. Regions smaller than
    ``min_boxes`` are dropped and the kept ones renumbered 1..m.
    """
    from dwspipe.spots import _assemble

    labels, n = label_hot_boxes(gI, threshold, connectivity)
    if n == 0:
        return labels, None
    ii, jj = np.nonzero(labels)
    lab = labels[ii, jj]
    g = gI[ii, jj]
    counts = np.bincount(lab, minlength=n + 1)[1:]
    xs = np.bincount(lab, weights=box_px * (jj + 0.5), minlength=n + 1)[1:] / counts
    ys = np.bincount(lab, weights=box_px * (ii + 0.5), minlength=n + 1)[1:] / counts
    gsum = np.bincount(lab, weights=g, minlength=n + 1)[1:]
    gmin = np.full(n + 1, np.inf)
    np.minimum.at(gmin, lab, g)
    gmin = gmin[1:]
    keep = counts >= min_boxes
    new_id = np.zeros(n + 1, dtype=np.int32)
    new_id[1:][keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    labels = new_id[labels]
    counts, xs, ys, gsum, gmin = counts[keep], xs[keep], ys[keep], gsum[keep], gmin[keep]
    # the columns are assembled from these by the package's own helper (mm conversion, areas)
    return labels, _assemble(xs, ys, counts, gsum, gmin, box_px=box_px, frame=frame, t_s=t_s,
                             center_px=center_px, pixel_size_um=pixel_size_um)


def pair_statistics(gI, threshold, active):
    """``(n_valid, n_hot, valid values in raster order, undefined flat indices)`` of one map."""
    valid = np.isfinite(gI)
    values = gI[valid]
    n_hot = int(np.count_nonzero(values < threshold))
    return int(values.size), n_hot, values, np.flatnonzero(active & ~valid).astype(np.int64)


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
