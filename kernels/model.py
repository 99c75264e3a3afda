"""Numba solver of the local fluidity model (arrays in, arrays out).

At one radius, with ``q = (R0/r)**2`` and the stress ``sigma(t) = q*s(t)``,
the model ``df/dt = -a (f**2 - (dsigma/dt + f sigma)**2)`` is solved in its
Riccati-linearised form ``f = x/y``::

    (x, y)' = a [[2 sigma sigma', sigma'**2], [1 - sigma**2, 0]] (x, y)

together with the quadratures ``I' = f`` (``I = int f dt``) and ``J' = sigma f``
(so that the strain is ``gamma = sigma(t) - sigma(0) + J``). The linear form
has bounded coefficients whatever ``f`` is, so ``f0 = 1e6`` is harmless, and a
blow-up of ``f`` is a zero crossing of ``y``.

Time is split into pieces on which the stress is smooth:

* before the modulation starts (or without modulation) the stress is constant
  and the solution is closed-form (``y`` grows linearly, ``x`` is constant);
* the modulated part is cut at the kinks of the triangular wave (the tops and
  bottoms of the wave, at ``t_m + T/4 + k T/2``, computed from ``k``); a
  sinusoid is cut at the same phases. Each piece ("segment") is integrated
  with the 8th-order embedded Runge-Kutta pair DOP853 (Hairer's coefficients),
  starting from local time ``u = 0`` with its own starting stress and slope,
  re-evaluating the first stage, renormalising ``(x, y)`` and carrying the
  step size over from the previous segment.
* fast path: the one-period map of ``(x, y)`` is a fixed 2x2 matrix ``P``
  (a Moebius map of ``f``). Once the direct integration of one period agrees
  with it, later periods are advanced by ``P`` alone, with ``int f`` over the
  period obtained by Gauss-Legendre quadrature of ``f`` at nodes where the
  fundamental matrix is stored. In the eigenbasis of ``P`` the state is
  ``v_fix + rho v_rep`` and one period maps ``rho`` to ``mu rho`` exactly
  (``v_fix`` is the periodic fluidity, ``mu < 1``); at every node ``f`` is
  ``a0 + a1 rho / (1 + d rho)``. Once ``|rho d|`` is small the integral over
  any number of later periods is a sum of geometric series (16 terms), so
  long times cost nothing more. Requested times inside a period are reached
  by a direct integration from the start of that period.

Status codes per radius: 0 ok, 1 blew up (``f -> inf`` at ``t_blowup``;
``f``, ``I``, ``J`` are ``inf`` from then on), 2 step-size failure (``NaN``
from then on).
"""

from __future__ import annotations

import numpy as np

from numba import prange

from ._jit import jit

__all__ = ["solve_radii", "solve_radii_serial", "integrate_segment", "STATUS_OK", "STATUS_BLOWUP", "STATUS_FAILED"]

STATUS_OK = 0
STATUS_BLOWUP = 1
STATUS_FAILED = 2

WAVE_NONE = 0
WAVE_TRIANGULAR = 1
WAVE_SINUSOIDAL = 2

KIND_LINEAR = 0
KIND_COSINE = 1

# Gauss-Legendre nodes per segment for the fast path's time quadrature
N_TIME_NODES = 16

# ---- DOP853 coefficients (Hairer & Wanner; the values scipy also uses) ----
_C = np.array([
    0.0,
    0.05260015195876773,
    0.0789002279381516,
    0.1183503419072274,
    0.2816496580927726,
    0.3333333333333333,
    0.25,
    0.3076923076923077,
    0.6512820512820513,
    0.6,
    0.8571428571428571,
    1.0,
])
_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.05260015195876773, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0197250569845379, 0.0591751709536137, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.02958758547680685, 0.0, 0.08876275643042054, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.2413651341592667, 0.0, -0.8845494793282861, 0.924834003261792, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.037037037037037035, 0.0, 0.0, 0.17082860872947386, 0.12546768756682242, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.037109375, 0.0, 0.0, 0.17025221101954405, 0.06021653898045596, -0.017578125, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.03709200011850479, 0.0, 0.0, 0.17038392571223998, 0.10726203044637328, -0.015319437748624402, 0.008273789163814023, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.6241109587160757, 0.0, 0.0, -3.3608926294469414, -0.868219346841726, 27.59209969944671, 20.154067550477894, -43.48988418106996, 0.0, 0.0, 0.0, 0.0],
    [0.47766253643826434, 0.0, 0.0, -2.4881146199716677, -0.590290826836843, 21.230051448181193, 15.279233632882423, -33.28821096898486, -0.020331201708508627, 0.0, 0.0, 0.0],
    [-0.9371424300859873, 0.0, 0.0, 5.186372428844064, 1.0914373489967295, -8.149787010746927, -18.52006565999696, 22.739487099350505, 2.4936055526796523, -3.0467644718982196, 0.0, 0.0],
    [2.273310147516538, 0.0, 0.0, -10.53449546673725, -2.0008720582248625, -17.9589318631188, 27.94888452941996, -2.8589982771350235, -8.87285693353063, 12.360567175794303, 0.6433927460157636, 0.0],
])
_B = np.array([
    0.054293734116568765,
    0.0,
    0.0,
    0.0,
    0.0,
    4.450312892752409,
    1.8915178993145003,
    -5.801203960010585,
    0.3111643669578199,
    -0.1521609496625161,
    0.20136540080403034,
    0.04471061572777259,
])
_E3 = np.array([
    -0.18980075407240762,
    0.0,
    0.0,
    0.0,
    0.0,
    4.450312892752409,
    1.8915178993145003,
    -5.801203960010585,
    -0.4226823213237919,
    -0.1521609496625161,
    0.20136540080403034,
    0.02265179219836082,
    0.0,
])
_E5 = np.array([
    0.01312004499419488,
    0.0,
    0.0,
    0.0,
    0.0,
    -1.2251564463762044,
    -0.4957589496572502,
    1.6643771824549864,
    -0.35032884874997366,
    0.3341791187130175,
    0.08192320648511571,
    -0.022355307863886294,
    0.0,
])

_SAFETY = 0.9
_MIN_FACTOR = 0.2
_MAX_FACTOR = 10.0
_ERR_EXP = -1.0 / 8.0
_TINY = 1e-300
_MAX_STEPS = 50_000_000

# seg (float64[8]) describes the stress on one segment, in local time u:
#   seg[0] kind (0 linear: s = c0 + c1 u; 1 cosine: s = c0 + c1 cos(om u + ph))
#   seg[1] c0, seg[2] c1, seg[3] om, seg[4] ph, seg[5] q = (R0/r)^2, seg[6] a,
#   seg[7] max |sigma| on the segment (scale of J's error).


@jit
def _stress(seg, u):
    """(sigma, dsigma/dt) at local time u of a segment."""
    if seg[0] == KIND_LINEAR:
        s = seg[1] + seg[2] * u
        sd = seg[2]
    else:
        th = seg[3] * u + seg[4]
        s = seg[1] + seg[2] * np.cos(th)
        sd = -seg[2] * seg[3] * np.sin(th)
    return seg[5] * s, seg[5] * sd


@jit
def _rhs(seg, u, z, out, mode):
    """Right-hand side. mode 0: (x, y, I, J); mode 1: two (x, y) columns."""
    sig, sgd = _stress(seg, u)
    a = seg[6]
    m11 = 2.0 * a * sig * sgd
    m12 = a * sgd * sgd
    m21 = a * (1.0 - sig * sig)
    if mode == 0:
        x = z[0]
        y = z[1]
        out[0] = m11 * x + m12 * y
        out[1] = m21 * x
        fl = x / y
        out[2] = fl
        out[3] = sig * fl
    else:
        out[0] = m11 * z[0] + m12 * z[1]
        out[1] = m21 * z[0]
        out[2] = m11 * z[2] + m12 * z[3]
        out[3] = m21 * z[2]


@jit
def _step(seg, u, z, h, K, znew, ztmp, mode):
    """One DOP853 step from (u, z) with K[0] = rhs(u, z); fills K[1..12], znew.

    Returns True when some stage (mode 0) had y <= 0 (the quadrature stages
    are then meaningless).
    """
    bad = False
    for s in range(1, 12):
        for i in range(4):
            acc = 0.0
            for r in range(s):
                acc += _A[s, r] * K[r, i]
            ztmp[i] = z[i] + h * acc
        if mode == 0 and not ztmp[1] > 0.0:
            bad = True
        _rhs(seg, u + _C[s] * h, ztmp, K[s], mode)
    for i in range(4):
        acc = 0.0
        for r in range(12):
            acc += _B[r] * K[r, i]
        znew[i] = z[i] + h * acc
    if mode == 0 and not znew[1] > 0.0:
        bad = True
    _rhs(seg, u + h, znew, K[12], mode)
    return bad


@jit
def _err_norm(seg, K, z, znew, h, rtol, mode, ncomp):
    """Hairer's DOP853 error norm (the 5th/3rd-order combination)."""
    e5 = 0.0
    e3 = 0.0
    for i in range(ncomp):
        if mode == 0 and i == 1 and ncomp == 2:
            # blow-up check: y relative to its change over the step, so that the
            # crossing time is accurate to about rtol * h
            sc = rtol * max(abs(z[1]), abs(znew[1] - z[1])) + _TINY
        elif mode == 0 and i == 3:
            sc = rtol * (max(abs(z[3]), abs(znew[3])) + seg[7] * max(abs(z[2]), abs(znew[2]))) + _TINY
        else:
            sc = rtol * max(abs(z[i]), abs(znew[i])) + _TINY
        a5 = 0.0
        a3 = 0.0
        for r in range(13):
            a5 += _E5[r] * K[r, i]
            a3 += _E3[r] * K[r, i]
        a5 /= sc
        a3 /= sc
        e5 += a5 * a5
        e3 += a3 * a3
    if e5 == 0.0 and e3 == 0.0:
        return 0.0
    return abs(h) * e5 / np.sqrt((e5 + 0.01 * e3) * ncomp)


@jit
def _first_step(seg, z, length, rtol, mode):
    """A cautious first step: a small fraction of the fastest relative rate."""
    sig, sgd = _stress(seg, 0.0)
    a = seg[6]
    if mode == 0:
        fl = z[0] / z[1]
        rate = a * fl * abs(1.0 - sig * sig) + 2.0 * a * abs(sig * sgd) + a * sgd * sgd / max(fl, _TINY)
    else:
        rate = a * (abs(1.0 - sig * sig) + 2.0 * abs(sig * sgd) + sgd * sgd) + 1.0
    h = 0.05 * rtol ** 0.125 / max(rate, _TINY)
    return min(h, length)


@jit
def _bisect_crossing(seg, u, z, h, K, znew, ztmp):
    """Step length in (0, h] at which the RK step's y crosses zero (K[0] = rhs(u, z))."""
    lo = 0.0
    hi = h
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        _step(seg, u, z, mid, K, znew, ztmp, 0)
        if znew[1] > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@jit
def integrate_segment(seg, z, length, h, rtol, targets, out_z, mode, K, znew, ztmp):
    """Integrate one smooth segment from u = 0 to u = length (in place on z).

    Parameters
    ----------
    seg : float64[8]
        Segment description (see the module source).
    z : float64[4]
        State at u = 0; overwritten with the state at the end (or at blow-up).
    length : float
        Length of the segment.
    h : float
        Proposed first step (<= 0: choose one).
    rtol : float
        Relative tolerance of the local error.
    targets : float64[n]
        Sorted local times in [0, length] at which to store the state.
    out_z : float64[n, 4]
        Receives the state at each target.
    mode : int
        0: (x, y, I, J); 1: two (x, y) columns (fundamental matrix).
    K, znew, ztmp : scratch arrays (13 x 4, 4, 4).

    Returns
    -------
    (h_next, status, u_blowup, n_steps, n_done)
        ``n_done`` targets were stored (all of them unless the status is not 0).
    """
    n_t = targets.size
    jt = 0
    u = 0.0
    while jt < n_t and targets[jt] <= 0.0:
        for i in range(4):
            out_z[jt, i] = z[i]
        jt += 1
    if length <= 0.0:
        return h, STATUS_OK, np.nan, 0, jt
    if not h > 0.0:
        h = _first_step(seg, z, length, rtol, mode)
    _rhs(seg, 0.0, z, K[0], mode)
    nsteps = 0
    rejected = False
    tau_tried = np.inf
    while u < length:
        stop = length
        if jt < n_t and targets[jt] < stop:
            stop = targets[jt]
        hh = h
        trunc = False
        if u + hh >= stop:
            hh = stop - u
            trunc = True
        min_step = 10.0 * (np.nextafter(u + length, np.inf) - (u + length))
        if hh < min_step and not trunc:
            return h, STATUS_FAILED, np.nan, nsteps, jt
        nsteps += 1
        if nsteps > _MAX_STEPS:
            return h, STATUS_FAILED, np.nan, nsteps, jt
        if mode == 0 and K[0, 1] < 0.0:
            # y is decreasing: at frozen stress it would reach zero after tau.
            # Near a pole the quadratures only let the steps shrink
            # geometrically, so (each time tau has halved) try to step across
            # the crossing with the (x, y) part alone.
            tau = -z[1] / K[0, 1]
            if tau < stop - u and tau < 0.5 * tau_tried:
                tau_tried = tau
                hc = min(1.5 * tau, stop - u)
                _step(seg, u, z, hc, K, znew, ztmp, mode)
                if not znew[1] > 0.0 and znew[0] == znew[0] and znew[1] == znew[1]:
                    if _err_norm(seg, K, z, znew, hc, rtol, mode, 2) < 1.0:
                        return h, STATUS_BLOWUP, u + _bisect_crossing(seg, u, z, hc, K, znew, ztmp), nsteps, jt
        bad = _step(seg, u, z, hh, K, znew, ztmp, mode)
        if mode == 0 and not znew[1] > 0.0 and znew[0] == znew[0] and znew[1] == znew[1]:
            # y crosses zero within this step: f blows up. Check the accuracy
            # of the (x, y) part only, then locate the crossing by bisection.
            err = _err_norm(seg, K, z, znew, hh, rtol, mode, 2)
            if err < 1.0:
                return h, STATUS_BLOWUP, u + _bisect_crossing(seg, u, z, hh, K, znew, ztmp), nsteps, jt
            h = hh * 0.25
            rejected = True
            continue
        if bad:
            h = hh * 0.5
            rejected = True
            continue
        err = _err_norm(seg, K, z, znew, hh, rtol, mode, 4)
        if err < 1.0:
            if err == 0.0:
                factor = _MAX_FACTOR
            else:
                factor = min(_MAX_FACTOR, _SAFETY * err ** _ERR_EXP)
            if rejected:
                factor = min(1.0, factor)
            rejected = False
            u = stop if trunc else u + hh
            for i in range(4):
                z[i] = znew[i]
                K[0, i] = K[12, i]
            hnew = hh * factor
            if trunc and h > hnew:
                hnew = h  # a step shortened to land on a target keeps the proposal
            h = hnew
            while jt < n_t and targets[jt] <= u:
                for i in range(4):
                    out_z[jt, i] = z[i]
                jt += 1
        else:
            h = hh * max(_MIN_FACTOR, _SAFETY * err ** _ERR_EXP)
            rejected = True
    while jt < n_t:  # targets at (rounded) length
        for i in range(4):
            out_z[jt, i] = z[i]
        jt += 1
    return h, STATUS_OK, np.nan, nsteps, jt


@jit
def _segment(seg, wave, k, s0, delta, fsig, q, a):
    """Fill seg for modulated segment k (k = -1: the first quarter period).

    Returns (start offset from the modulation start, length).
    """
    period = 1.0 / fsig
    half = 0.5 * period
    quarter = 0.25 * period
    seg[5] = q
    seg[6] = a
    seg[7] = q * max(abs(s0 + delta), abs(s0 - delta))
    if wave == WAVE_TRIANGULAR:
        seg[0] = KIND_LINEAR
        seg[3] = 0.0
        seg[4] = 0.0
        rate = 4.0 * delta * fsig
        if k < 0:
            seg[1] = s0
            seg[2] = rate
        elif k % 2 == 0:
            seg[1] = s0 + delta
            seg[2] = -rate
        else:
            seg[1] = s0 - delta
            seg[2] = rate
    else:
        seg[0] = KIND_COSINE
        seg[1] = s0
        seg[3] = 2.0 * np.pi * fsig
        if k < 0:
            seg[2] = delta
            seg[4] = -0.5 * np.pi
        else:
            seg[2] = delta if k % 2 == 0 else -delta
            seg[4] = 0.0
    if k < 0:
        return 0.0, quarter
    return quarter + k * half, half


@jit
def _normalise(z):
    m = max(abs(z[0]), abs(z[1]))
    if m > 0.0 and m == m and m < np.inf:
        z[0] /= m
        z[1] /= m


@jit
def _fill_after(f_row, i_row, j_row, j0, value):
    for j in range(j0, f_row.size):
        f_row[j] = value
        i_row[j] = value
        j_row[j] = value


@jit
def _run_segment(seg, z, start, length, h, rtol, times, j, tu, outz, K, znew, ztmp, f_row, i_row, j_row):
    """Integrate one segment directly, recording requested times in (start, start+length].

    Returns (h, status, t_blowup, n_steps, j_next).
    """
    nt = times.size
    end = start + length
    n = 0
    while j + n < nt and times[j + n] <= end:
        tu[n] = min(max(times[j + n] - start, 0.0), length)
        n += 1
    h, st, ub, ns, done = integrate_segment(seg, z, length, h, rtol, tu[:n], outz, 0, K, znew, ztmp)
    for m in range(done):
        f_row[j + m] = outz[m, 0] / outz[m, 1]
        i_row[j + m] = outz[m, 2]
        j_row[j + m] = outz[m, 3]
    tb = np.nan
    if st == STATUS_BLOWUP:
        tb = start + ub
    return h, st, tb, ns, j + done


_TAIL_TERMS = 16
_TAIL_RHO = 0.05  # |rho| max|d_k| below which the tail series is used (0.05**16 ~ 1e-21)


@jit
def _tail_setup(pm, phi, w_nodes, sig_nodes, c_i, c_j):
    """Spectral data of the one-period map for the closed-form tail.

    With the fixed points f_fix (attracting) and f_rep of the Moebius map of
    P, a state z ~ v_fix + rho v_rep (v = (f, 1)) maps to rho mu, mu =
    lambda_rep / lambda_fix. At node k, f_k(rho) = a0_k + a1_k rho / (1 + d_k rho),
    so the period integral is I0 + sum_m c_m rho^m and sums over periods are
    geometric series. Returns (ok, f_fix, f_rep, mu, I0, J0, max|d_k|) and
    fills c_i, c_j (the coefficients c_m for int f and int sigma f).
    """
    p11 = pm[0]
    p21 = pm[1]
    p12 = pm[2]
    p22 = pm[3]
    dd = p11 - p22
    disc2 = dd * dd + 4.0 * p12 * p21
    if not (disc2 > 0.0 and p21 != 0.0 and p12 != 0.0):
        return False, np.nan, np.nan, 1.0, 0.0, 0.0, 0.0
    disc = np.sqrt(disc2)
    if dd >= 0.0:
        f_fix = (dd + disc) / (2.0 * p21)
    else:
        f_fix = 2.0 * p12 / (disc - dd)
    f_rep = -p12 / (p21 * f_fix)  # product of the roots
    lam_fix = p21 * f_fix + p22
    lam_rep = p21 * f_rep + p22
    if not (f_fix > 0.0 and lam_fix > 0.0 and lam_rep > 0.0 and lam_rep < lam_fix):
        return False, np.nan, np.nan, 1.0, 0.0, 0.0, 0.0
    mu = lam_rep / lam_fix
    img = (p11 * f_fix + p12) / lam_fix
    if abs(img - f_fix) > 1e-12 * f_fix:
        return False, np.nan, np.nan, 1.0, 0.0, 0.0, 0.0
    i0 = 0.0
    j0 = 0.0
    dmax = 0.0
    for m in range(c_i.size):
        c_i[m] = 0.0
        c_j[m] = 0.0
    for k in range(w_nodes.size):
        u1x = phi[k, 0] * f_fix + phi[k, 2]
        u1y = phi[k, 1] * f_fix + phi[k, 3]
        u2x = phi[k, 0] * f_rep + phi[k, 2]
        u2y = phi[k, 1] * f_rep + phi[k, 3]
        if not u1y > 0.0:
            return False, np.nan, np.nan, 1.0, 0.0, 0.0, 0.0
        a0 = u1x / u1y
        d = u2y / u1y
        a1 = (u2x - a0 * u2y) / u1y
        dmax = max(dmax, abs(d))
        i0 += w_nodes[k] * a0
        j0 += w_nodes[k] * sig_nodes[k] * a0
        term = a1
        for m in range(c_i.size):
            c_i[m] += w_nodes[k] * term
            c_j[m] += w_nodes[k] * sig_nodes[k] * term
            term *= -d
    return True, f_fix, f_rep, mu, i0, j0, max(dmax, 1e-300)


@jit
def _tail_sum(rho0, nper, mu, i0, j0, c_i, c_j):
    """Sums of int f and int sigma f over nper periods from rho0; and rho after them."""
    lm = np.log(mu)
    si = nper * i0
    sj = nper * j0
    pw = 1.0
    for m in range(1, c_i.size + 1):
        pw *= rho0
        g = np.expm1(m * nper * lm) / np.expm1(m * lm)  # sum_{n<nper} mu^(m n)
        si += c_i[m - 1] * pw * g
        sj += c_j[m - 1] * pw * g
    return si, sj, rho0 * np.exp(nper * lm)


@jit
def _solve_radius(a, q, s0, delta, fsig, f0, wave, tm, times, rtol, fast, xg, wg, f_row, i_row, j_row):
    """Solve at one radius; fill the rows; return (status, t_blowup, n_steps, t_fast)."""
    nt = times.size
    K = np.empty((13, 4))
    znew = np.empty(4)
    ztmp = np.empty(4)
    z = np.empty(4)
    zs = np.empty(4)
    zc = np.empty(4)
    seg = np.empty(8)
    tu = np.empty(nt)
    tn = np.empty(xg.size)
    outz = np.empty((max(nt, 2 * xg.size), 4))
    nsteps = 0
    t_fast = np.nan

    # ---- constant stress: closed form ----
    x = f0
    y = 1.0
    m = max(x, y)
    x /= m
    y /= m
    big_i = 0.0
    big_j = 0.0
    modulated = wave != WAVE_NONE and delta > 0.0 and fsig > 0.0
    t_const_end = tm if modulated else np.inf
    sig = q * s0
    c = a * (1.0 - sig * sig)
    t = 0.0
    j = 0
    while j < nt:
        # the next requested time, or the modulation start if that comes first
        t_next = times[j] if times[j] <= t_const_end else t_const_end
        dt = t_next - t
        if dt > 0.0:
            fl = x / y
            g = 1.0 + c * fl * dt
            if not g > 0.0:
                _fill_after(f_row, i_row, j_row, j, np.inf)
                return STATUS_BLOWUP, t + 1.0 / (-c * fl), nsteps, t_fast
            if c != 0.0:
                di = np.log1p(c * fl * dt) / c
            else:
                di = fl * dt
            big_i += di
            big_j += sig * di
            y *= g
            m = max(x, y)
            x /= m
            y /= m
            t = t_next
        if times[j] <= t:
            f_row[j] = x / y
            i_row[j] = big_i
            j_row[j] = big_j
            j += 1
        elif t >= t_const_end:
            break
    if j >= nt:
        return STATUS_OK, np.nan, nsteps, t_fast

    # ---- modulated: segments between kinks ----
    z[0] = x
    z[1] = y
    z[2] = big_i
    z[3] = big_j
    start, length = _segment(seg, wave, -1, s0, delta, fsig, q, a)
    h, st, tb, ns, j = _run_segment(
        seg, z, tm + start, length, -1.0, rtol, times, j, tu, outz, K, znew, ztmp, f_row, i_row, j_row
    )
    nsteps += ns
    if st != STATUS_OK:
        _fill_after(f_row, i_row, j_row, j, np.inf if st == STATUS_BLOWUP else np.nan)
        return st, tb, nsteps, t_fast

    period = 1.0 / fsig
    half = 0.5 * period
    t_per0 = tm + 0.25 * period  # start of period 0 (a top of the wave)
    nn = xg.size
    phi = np.empty((2 * nn, 4))
    sig_nodes = np.empty(2 * nn)
    w_nodes = np.empty(2 * nn)
    pm = np.empty(4)
    phi_ready = False
    fast_allowed = fast
    use_fast = False
    tail_ok = False
    mu = 1.0
    f_fix = np.nan
    f_rep = np.nan
    i_per0 = 0.0
    j_per0 = 0.0
    dmax = 0.0
    c_i = np.zeros(_TAIL_TERMS)
    c_j = np.zeros(_TAIL_TERMS)
    ci = 0.0  # Neumaier compensations of I and J in the fast path
    cj = 0.0
    smin = q * (s0 - delta)
    smax = q * (s0 + delta)
    c_max = max(abs(1.0 - smin * smin), abs(1.0 - smax * smax))
    n = 0
    while j < nt:
        t_end = t_per0 + (n + 1) * period
        if not use_fast:
            _normalise(z)
            for i in range(4):
                zs[i] = z[i]
            for kk in range(2):
                s_off, length = _segment(seg, wave, 2 * n + kk, s0, delta, fsig, q, a)
                h, st, tb, ns, j = _run_segment(
                    seg, z, tm + s_off, length, h, rtol, times, j, tu, outz, K, znew, ztmp, f_row, i_row, j_row
                )
                nsteps += ns
                if st != STATUS_OK:
                    _fill_after(f_row, i_row, j_row, j, np.inf if st == STATUS_BLOWUP else np.nan)
                    return st, tb, nsteps, t_fast
                if kk == 0:
                    _normalise(z)
            n += 1
            if not fast_allowed or j >= nt:
                continue
            f_start = zs[0] / zs[1]
            if a * f_start * c_max * half > 1.0 or times[nt - 1] - t_end < 4.0 * period:
                continue
            if not phi_ready:
                # fundamental matrix over one period, stored at the time nodes
                zc[0] = 1.0
                zc[1] = 0.0
                zc[2] = 0.0
                zc[3] = 1.0
                hm = -1.0
                for kk in range(2):
                    s_off, length = _segment(seg, wave, kk, s0, delta, fsig, q, a)
                    for i in range(nn):
                        tn[i] = xg[i] * length
                    hm, st, tb, ns, done = integrate_segment(
                        seg, zc, length, hm, rtol, tn, outz, 1, K, znew, ztmp
                    )
                    nsteps += ns
                    if st != STATUS_OK:
                        break
                    for i in range(nn):
                        for cc in range(4):
                            phi[kk * nn + i, cc] = outz[i, cc]
                        sg, _ = _stress(seg, tn[i])
                        sig_nodes[kk * nn + i] = sg
                        w_nodes[kk * nn + i] = wg[i] * length
                if st != STATUS_OK:
                    fast_allowed = False
                    continue
                for cc in range(4):
                    pm[cc] = zc[cc]
                phi_ready = True
                tail_ok, f_fix, f_rep, mu, i_per0, j_per0, dmax = _tail_setup(pm, phi, w_nodes, sig_nodes, c_i, c_j)
            # validate the quadrature on the period just integrated directly
            ok = True
            qi = 0.0
            for i in range(2 * nn):
                xx = phi[i, 0] * zs[0] + phi[i, 2] * zs[1]
                yy = phi[i, 1] * zs[0] + phi[i, 3] * zs[1]
                if not (yy > 0.0 and xx >= 0.0):
                    ok = False
                qi += w_nodes[i] * xx / yy
            xe = pm[0] * zs[0] + pm[2] * zs[1]
            ye = pm[1] * zs[0] + pm[3] * zs[1]
            di_direct = z[2] - zs[2]
            tol = max(10.0 * rtol, 1e-12)
            if ok and ye > 0.0:
                fe = xe / ye
                fz = z[0] / z[1]
                if abs(qi - di_direct) <= tol * abs(z[2]) and abs(fe - fz) <= tol * abs(fz):
                    use_fast = True
                    t_fast = t_end
                    big_i = z[2]
                    big_j = z[3]
                    ci = 0.0
                    cj = 0.0
            continue

        # ---- fast path: one period by the map ----
        if times[j] <= t_end:
            # requested times in this period: integrate directly from its start
            zc[0] = z[0]
            zc[1] = z[1]
            zc[2] = big_i + ci
            zc[3] = big_j + cj
            for kk in range(2):
                s_off, length = _segment(seg, wave, 2 * n + kk, s0, delta, fsig, q, a)
                h, st, tb, ns, j = _run_segment(
                    seg, zc, tm + s_off, length, h, rtol, times, j, tu, outz, K, znew, ztmp, f_row, i_row, j_row
                )
                nsteps += ns
                if st != STATUS_OK:
                    _fill_after(f_row, i_row, j_row, j, np.inf if st == STATUS_BLOWUP else np.nan)
                    return st, tb, nsteps, t_fast
                if j >= nt or times[j] > t_end:
                    break
                _normalise(zc)
        if j >= nt:
            break
        if tail_ok:
            fz = z[0] / z[1]
            rho0 = (f_fix - fz) / (fz - f_rep)
            if abs(rho0) * dmax <= _TAIL_RHO:
                # close to the periodic orbit: every later period in closed form
                n_target = int(np.ceil((times[j] - t_per0) / period)) - 1
                nskip = n_target - n
                if nskip >= 1:
                    si, sj, rho_n = _tail_sum(rho0, nskip, mu, i_per0, j_per0, c_i, c_j)
                    tsum = big_i + si
                    if abs(big_i) >= abs(si):
                        ci += (big_i - tsum) + si
                    else:
                        ci += (si - tsum) + big_i
                    big_i = tsum
                    tsum = big_j + sj
                    if abs(big_j) >= abs(sj):
                        cj += (big_j - tsum) + sj
                    else:
                        cj += (sj - tsum) + big_j
                    big_j = tsum
                    z[0] = (f_fix + rho_n * f_rep) / (1.0 + rho_n)
                    z[1] = 1.0
                    _normalise(z)
                    n = n_target
                    continue
        qi = 0.0
        qj = 0.0
        ok = True
        for i in range(2 * nn):
            xx = phi[i, 0] * z[0] + phi[i, 2] * z[1]
            yy = phi[i, 1] * z[0] + phi[i, 3] * z[1]
            if not (yy > 0.0 and xx >= 0.0):
                ok = False
            fl = xx / yy
            qi += w_nodes[i] * fl
            qj += w_nodes[i] * sig_nodes[i] * fl
        xe = pm[0] * z[0] + pm[2] * z[1]
        ye = pm[1] * z[0] + pm[3] * z[1]
        if not (ok and ye > 0.0 and xe >= 0.0):
            # leave the fast path for good at this radius
            use_fast = False
            fast_allowed = False
            z[2] = big_i + ci
            z[3] = big_j + cj
            continue
        # Neumaier sums
        tsum = big_i + qi
        if abs(big_i) >= abs(qi):
            ci += (big_i - tsum) + qi
        else:
            ci += (qi - tsum) + big_i
        big_i = tsum
        tsum = big_j + qj
        if abs(big_j) >= abs(qj):
            cj += (big_j - tsum) + qj
        else:
            cj += (qj - tsum) + big_j
        big_j = tsum
        z[0] = xe
        z[1] = ye
        _normalise(z)
        n += 1
    return STATUS_OK, np.nan, nsteps, t_fast


@jit(parallel=True)
def solve_radii(a, qs, s0, delta, fsig, f0, wave, tm, times, rtol, fast, xg, wg, f_out, i_out, j_out, status, t_blowup, n_steps, t_fast):
    """Solve the model at every radius (``qs = (R0/r)**2``), in parallel.

    ``times`` is sorted and >= 0. Rows of ``f_out``, ``i_out`` (int f dt) and
    ``j_out`` (int sigma f dt), shape (len(qs), len(times)), are filled, with
    ``status``, ``t_blowup`` (NaN if none), ``n_steps`` (accepted and rejected
    Runge-Kutta steps) and ``t_fast`` (time from which the fast path was used,
    NaN if never) per radius. ``xg``, ``wg`` are Gauss-Legendre nodes and
    weights on [0, 1] for the fast path's time quadrature; ``fast`` enables it.
    """
    for r in prange(qs.size):
        st, tb, ns, tf = _solve_radius(
            a, qs[r], s0, delta, fsig, f0, wave, tm, times, rtol, fast, xg, wg, f_out[r], i_out[r], j_out[r]
        )
        status[r] = st
        t_blowup[r] = tb
        n_steps[r] = ns
        t_fast[r] = tf


@jit
def solve_radii_serial(a, qs, s0, delta, fsig, f0, wave, tm, times, rtol, fast, xg, wg, f_out, i_out, j_out, status, t_blowup, n_steps, t_fast):
    """:func:`solve_radii` on the calling thread (for a handful of radii, where
    starting the thread pool costs more than the work)."""
    for r in range(qs.size):
        st, tb, ns, tf = _solve_radius(
            a, qs[r], s0, delta, fsig, f0, wave, tm, times, rtol, fast, xg, wg, f_out[r], i_out[r], j_out[r]
        )
        status[r] = st
        t_blowup[r] = tb
        n_steps[r] = ns
        t_fast[r] = tf
