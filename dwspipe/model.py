"""The local fluidity model of the paper, solved at each radius of the cell.

Dimensionless model (Pons et al., "Rheological model" and "Spatial
response"), independently at each radius ``r`` in ``[R0, R]``::

    sigma(r, t) = s(t) (R0/r)**2
    s(t) = s0                          for t < t_m (the modulation start)
    s(t) = s0 + delta * w(t - t_m)     for t >= t_m
    dgamma/dt = dsigma/dt + f sigma
    df/dt = -a (f**2 - (dgamma/dt)**2),   f(r, 0) = f0

with ``w(u) = (2/pi) arcsin(sin(2 pi f_sigma u))`` (triangular: zero at the
start, rising first, ramp rate ``R_sigma = 4 delta f_sigma``) or
``w(u) = sin(2 pi f_sigma u)`` (sinusoidal). The strain is counted from
``t = 0`` (``gamma(r, 0) = 0``; the elastic step of the initial loading is not
included), so ``gamma = sigma(t) - sigma(0) + int_0^t f sigma dt``.

Derived quantities: the vane angle ``alpha(t) = int gamma(r, t)/r dr`` over
``[R0, R]``, the mean strain ``alpha R0/(R - R0)`` and the cumulated hot-spot
count ``N_c(t) = int int f(r, tau) r dr dtau`` (up to a multiplicative
constant). Radii are in the length unit of ``r_inner``/``r_outer`` (mm when the
parameters come from a scene); times are dimensionless.

The solver is :func:`dwspipe.kernels.model.solve_radii` (see its module for the
method). This module validates, converts, calls it once, and integrates over
radius on Gauss-Legendre nodes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = [
    "WAVEFORMS",
    "ModelParams",
    "ModelResult",
    "params_from_scene",
    "simulate",
    "predicted_density",
    "constant_stress_solution",
    "averaged_solution",
    "f_star",
    "stress",
    "radial_nodes",
    "DENSITY_COLUMNS",
]

#: accepted values of ``ModelParams.waveform``
WAVEFORMS = ("triangular", "sinusoidal", "none")
_WAVE_CODE = {"none": 0, "triangular": 1, "sinusoidal": 2}

#: columns of the predicted density table (same as the measured radial density)
DENSITY_COLUMNS = (
    "r_min_mm",
    "r_max_mm",
    "t_start_s",
    "t_end_s",
    "count",
    "observed_area_mm2",
    "observed_time_s",
    "density_per_mm2_s",
    "stderr",
)


def _number(value, name: str, *, minimum: float | None = None, strict: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"model parameter {name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise InputError(f"model parameter {name} must be finite, got {value!r}")
    if minimum is not None and (v < minimum or (strict and v == minimum)):
        op = ">" if strict else ">="
        raise InputError(f"model parameter {name} must be {op} {minimum}, got {value!r}")
    return v


@dataclass(frozen=True)
class ModelParams:
    """Dimensionless parameters of the fluidity model.

    Parameters
    ----------
    a : float
        Ageing parameter (> 0).
    s0 : float
        Mean stress at the vane, in units of sigma_D (>= 0).
    delta : float
        Modulation amplitude at the vane, in units of sigma_D (>= 0).
    f_sigma : float
        Modulation frequency, per dimensionless time unit (>= 0; > 0 when the
        stress is modulated).
    f0 : float
        Initial fluidity, uniform in r (> 0).
    r_inner, r_outer : float
        Vane radius R0 and cell radius R, any length unit (0 < R0 < R).
    waveform : {"triangular", "sinusoidal", "none"}
        Shape of the modulation.
    modulation_start : float
        Dimensionless time t_m at which the modulation starts (>= 0).
    """

    a: float
    s0: float
    delta: float
    f_sigma: float
    f0: float
    r_inner: float
    r_outer: float
    waveform: str = "triangular"
    modulation_start: float = 0.0

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "a", _number(self.a, "a", minimum=0.0, strict=True))
        set_(self, "s0", _number(self.s0, "s0", minimum=0.0))
        set_(self, "delta", _number(self.delta, "delta", minimum=0.0))
        set_(self, "f_sigma", _number(self.f_sigma, "f_sigma", minimum=0.0))
        set_(self, "f0", _number(self.f0, "f0", minimum=0.0, strict=True))
        set_(self, "r_inner", _number(self.r_inner, "r_inner", minimum=0.0, strict=True))
        set_(self, "r_outer", _number(self.r_outer, "r_outer", minimum=0.0, strict=True))
        set_(self, "modulation_start", _number(self.modulation_start, "modulation_start", minimum=0.0))
        if self.waveform not in WAVEFORMS:
            raise InputError(
                f"model parameter waveform must be one of {', '.join(WAVEFORMS)}, got {self.waveform!r}"
            )
        if not self.r_inner < self.r_outer:
            raise InputError(
                f"model parameters: r_inner ({self.r_inner}) must be smaller than r_outer ({self.r_outer})"
            )
        if self.waveform != "none" and self.delta > 0 and self.f_sigma == 0:
            raise InputError("model parameter f_sigma must be > 0 when the stress is modulated (delta > 0)")

    @property
    def modulated(self) -> bool:
        """True when the stress oscillates (waveform not 'none', delta > 0)."""
        return self.waveform != "none" and self.delta > 0 and self.f_sigma > 0

    @property
    def r_sigma(self) -> float:
        """Ramp rate at the vane: 4 delta f_sigma (triangular), 2 pi f_sigma delta peak (sinusoidal)."""
        if not self.modulated:
            return 0.0
        if self.waveform == "triangular":
            return 4.0 * self.delta * self.f_sigma
        return 2.0 * math.pi * self.f_sigma * self.delta

    @property
    def r_critical(self) -> float | None:
        """Radius R0 sqrt(s0) where the mean stress equals sigma_D (None when s0 <= 1)."""
        return self.r_inner * math.sqrt(self.s0) if self.s0 > 1 else None

    def replace(self, **changes) -> ModelParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def params_from_scene(scene) -> ModelParams:
    """Dimensionless model parameters from a scene's physical values.

    ``s0 = sigma0_pa / sigma_d_pa`` (stress at the vane), ``delta = delta_pa /
    sigma_d_pa``, ``f_sigma = f_sigma_hz * time_scale_s``, ``modulation_start =
    modulation_start_s / time_scale_s``; ``a``, ``f0`` and ``waveform`` are taken
    as they are; ``r_inner``/``r_outer`` are ``[cell] r_inner_mm``/``r_outer_mm``.

    Raises
    ------
    InputError
        Naming every missing key (``[protocol] sigma0_pa``, ``[model]
        sigma_d_pa``, ``[model] time_scale_s``, ``[cell] r_inner_mm``, ``[cell]
        r_outer_mm``) in one message, or an invalid value.
    """
    p, m, c = scene.protocol, scene.model, scene.cell
    required = {
        "[protocol] sigma0_pa": p.sigma0_pa,
        "[model] sigma_d_pa": m.sigma_d_pa,
        "[model] time_scale_s": m.time_scale_s,
        "[cell] r_inner_mm": c.r_inner_mm,
        "[cell] r_outer_mm": c.r_outer_mm,
    }
    missing = [k for k, v in required.items() if v is None]
    where = f"scene file {scene.source}" if scene.source else "scene"
    if missing:
        raise InputError(f"{where}: the model needs {', '.join(missing)} (missing)")
    if not c.r_inner_mm > 0:
        raise InputError(f"{where}: [cell] r_inner_mm must be > 0 for the model, got {c.r_inner_mm}")
    try:
        return ModelParams(
            a=m.a,
            s0=p.sigma0_pa / m.sigma_d_pa,
            delta=p.delta_pa / m.sigma_d_pa,
            f_sigma=p.f_sigma_hz * m.time_scale_s,
            f0=m.f0,
            r_inner=c.r_inner_mm,
            r_outer=c.r_outer_mm,
            waveform=p.waveform,
            modulation_start=p.modulation_start_s / m.time_scale_s,
        )
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None


# ---------------------------------------------------------------- closed forms


def constant_stress_solution(a: float, sigma, f0: float, t):
    """Exact solution at constant stress: ``(f, int_0^t f, t_blowup)``.

    ``f = f0 / (1 + a f0 (1 - sigma**2) t)``, ``int f = ln(1 + a f0 (1 -
    sigma**2) t) / (a (1 - sigma**2))`` (``f0 t`` at sigma = 1), blow-up at
    ``t* = 1/(a f0 (sigma**2 - 1))`` for sigma > 1 (inf otherwise); past ``t*``
    f and the integral are inf. The strain is ``sigma * int f``. Arrays
    broadcast.
    """
    sigma = np.asarray(sigma, dtype=float)
    t = np.asarray(t, dtype=float)
    c = a * (1.0 - sigma**2)
    u = c * f0 * t
    with np.errstate(divide="ignore", invalid="ignore"):
        f = f0 / (1.0 + u)
        integral = np.where(c == 0, f0 * t, np.log1p(u) / np.where(c == 0, 1.0, c))
        t_blow = np.where(c < 0, 1.0 / (-c * f0), np.inf)
    blown = t >= t_blow
    f = np.where(blown, np.inf, f)
    integral = np.where(blown, np.inf, integral)
    return f, integral, t_blow


def f_star(params: ModelParams, r=None):
    """The averaged theory's periodic fluidity at radius r (default: the vane).

    Triangular wave: ``R_sigma q / sqrt(1 - s0**2 q**2)`` with ``q = (R0/r)**2``;
    sinusoid: ``omega delta q / sqrt(2 (1 - s0**2 q**2))``. NaN where the local
    mean stress is >= 1, 0 without modulation.
    """
    r = params.r_inner if r is None else np.asarray(r, dtype=float)
    q = (params.r_inner / r) ** 2
    if not params.modulated:
        return np.zeros_like(q) if np.ndim(q) else 0.0
    one = 1.0 - (params.s0 * q) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        if params.waveform == "triangular":
            fs = params.r_sigma * q / np.sqrt(one)
        else:
            fs = params.r_sigma * q / np.sqrt(2.0 * one)
    return np.where(one > 0, fs, np.nan) if np.ndim(fs) else (float(fs) if one > 0 else math.nan)


def averaged_solution(params: ModelParams, t, *, r=None):
    """Period-averaged (rectified-regime) solution at radius r: ``(f, int_0^t f)``.

    ``df/dt = -A (f**2 - f*^2)`` with ``A = a (1 - s0_r**2)``, ``s0_r = s0
    (R0/r)**2`` and ``f*`` from :func:`f_star`, started from ``f0`` at the
    modulation start ``t_m`` (``t`` is measured from 0; before ``t_m`` the
    constant-stress solution is used)::

        f = f* (f0 + f* tanh(A f* t)) / (f* + f0 tanh(A f* t))
        int f = ln(cosh(A f* t) + (f0/f*) sinh(A f* t)) / A

    Accurate to O(delta**2) on the attractor (the instantaneous f oscillates
    around it by ~4 s0 delta relative). Requires s0_r < 1.
    """
    r = params.r_inner if r is None else r
    q = (params.r_inner / np.asarray(r, dtype=float)) ** 2
    s0r = params.s0 * q
    t = np.asarray(t, dtype=float)
    if np.any(s0r >= 1):
        raise InputError("averaged_solution needs a local mean stress s0 (R0/r)^2 < 1")
    tm = params.modulation_start
    f_m, i_m, _ = constant_stress_solution(params.a, s0r, params.f0, np.minimum(t, tm))
    if not params.modulated:
        return constant_stress_solution(params.a, s0r, params.f0, t)[:2]
    A = params.a * (1.0 - s0r**2)
    fs = f_star(params, r)
    tau = np.maximum(t - tm, 0.0)
    x = A * fs * tau
    th = np.tanh(x)
    f = fs * (f_m + fs * th) / (fs + f_m * th)
    # ln(cosh x + k sinh x) = x + ln((1 + e^{-2x})/2 + k (1 - e^{-2x})/2), stable for large x
    e = np.exp(-2.0 * x)
    k = f_m / fs
    integral = i_m + (x + np.log(0.5 * (1.0 + e) + 0.5 * k * (1.0 - e))) / A
    return f, integral


def stress(params: ModelParams, t, r=None):
    """The imposed local stress sigma(r, t) (broadcasting t against r)."""
    t = np.asarray(t, dtype=float)
    r = params.r_inner if r is None else np.asarray(r, dtype=float)
    q = (params.r_inner / r) ** 2
    s = np.full(t.shape, params.s0)
    if params.modulated:
        u = t - params.modulation_start
        if params.waveform == "triangular":
            # (2/pi) arcsin(sin(2 pi f u)), written piecewise-linearly (exact at the kinks)
            w = 1.0 - 4.0 * np.abs(np.mod(params.f_sigma * u + 0.25, 1.0) - 0.5)
        else:
            w = np.sin(2.0 * np.pi * params.f_sigma * u)
        s = np.where(u >= 0, params.s0 + params.delta * w, params.s0)
    return np.multiply.outer(s, q) if np.ndim(q) else s * q


# ------------------------------------------------------------------ simulate


def radial_nodes(params: ModelParams, n: int = 32):
    """Gauss-Legendre nodes and weights on [R0, R], split at R0 sqrt(s0) when s0 > 1.

    Returns ``(radii, weights)``; ``sum(weights * g(radii))`` approximates
    ``int_R0^R g(r) dr``.
    """
    n = int(n)
    if n < 1:
        raise InputError(f"n_radial must be >= 1, got {n}")
    cuts = [params.r_inner]
    rc = params.r_critical
    if rc is not None and rc < params.r_outer:
        cuts.append(rc)
    cuts.append(params.r_outer)
    x, w = np.polynomial.legendre.leggauss(n)
    rs, ws = [], []
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        rs.append(lo + (hi - lo) * (x + 1.0) / 2.0)
        ws.append(w * (hi - lo) / 2.0)
    return np.concatenate(rs), np.concatenate(ws)


@dataclass(frozen=True, eq=False)
class ModelResult:
    """Result of :func:`simulate` (plain ndarrays).

    Attributes
    ----------
    params : ModelParams
    times : ndarray (nt,)
        Dimensionless times.
    radii : ndarray (nr,)
        The requested radii (the quadrature nodes when none were requested).
    f, int_f, gamma : ndarray (nt, nr)
        Fluidity, its time integral from 0, and the strain (from 0) at each
        time and radius. ``inf`` from a radius' blow-up on, ``NaN`` after a
        step failure (see ``status``).
    alpha, mean_strain, Nc : ndarray (nt,)
        Vane angle ``int gamma/r dr``, mean strain ``alpha R0/(R - R0)`` and
        cumulated count ``int int f r dr dt``, always on the quadrature nodes.
    status : ndarray (nr,) of str
        ``"ok"``, ``"fluidised"`` (f blew up at ``t_blowup``) or ``"step failure"``.
    t_blowup : ndarray (nr,)
        Blow-up time within the simulated span, NaN where none.
    quad_radii, quad_weights : ndarray
        The Gauss-Legendre nodes and weights used for ``alpha`` and ``Nc``.
    quad_status : ndarray of str
        Status at the quadrature nodes.
    t_fast : ndarray (nr,)
        Time from which the one-period-map fast path was used (NaN: never).
    n_steps : ndarray (nr,)
        Runge-Kutta steps taken per radius (accepted and rejected).
    rtol : float
    """

    params: ModelParams
    times: np.ndarray
    radii: np.ndarray
    f: np.ndarray
    int_f: np.ndarray
    gamma: np.ndarray
    alpha: np.ndarray
    mean_strain: np.ndarray
    Nc: np.ndarray
    status: np.ndarray
    t_blowup: np.ndarray
    quad_radii: np.ndarray
    quad_weights: np.ndarray
    quad_status: np.ndarray
    t_fast: np.ndarray
    n_steps: np.ndarray
    rtol: float

    def messages(self) -> list[str]:
        """One line per radius that did not finish normally."""
        out = []
        for r, st, tb in zip(self.radii, self.status, self.t_blowup):
            if st == "fluidised":
                out.append(f"r = {r:.6g}: fluidised at t* = {tb:.10g}")
            elif st != "ok":
                out.append(f"r = {r:.6g}: {st}")
        return out

    def series_frame(self):
        """Tidy table, one row per time: time, Nc, alpha, mean_strain."""
        import pandas as pd

        return pd.DataFrame(
            {"time": self.times, "Nc": self.Nc, "alpha": self.alpha, "mean_strain": self.mean_strain}
        )

    def profiles_frame(self):
        """Tidy table, one row per (time, radius): time, r, f, int_f, gamma, status."""
        import pandas as pd

        nt, nr = self.f.shape
        return pd.DataFrame(
            {
                "time": np.repeat(self.times, nr),
                "r": np.tile(self.radii, nt),
                "f": self.f.ravel(),
                "int_f": self.int_f.ravel(),
                "gamma": self.gamma.ravel(),
                "status": np.tile(self.status, nt),
            }
        )


_STATUS_NAMES = np.array(["ok", "fluidised", "step failure"])


def _as_times(times) -> np.ndarray:
    try:
        t = np.asarray(times, dtype=float)
    except (TypeError, ValueError):
        raise InputError("times must be a 1-D array of numbers") from None
    if t.ndim == 0:
        t = t.reshape(1)
    if t.ndim != 1 or t.size == 0:
        raise InputError(f"times must be a non-empty 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InputError("times must be finite")
    if t[0] < 0:
        raise InputError(f"times must be >= 0, got {t[0]}")
    if np.any(np.diff(t) < 0):
        raise InputError("times must be non-decreasing")
    return np.ascontiguousarray(t)


#: up to this many radii the serial kernel is used (no thread-pool start)
_SERIAL_MAX_RADII = 8


def _solve(params: ModelParams, radii: np.ndarray, times: np.ndarray, rtol: float, fast: bool):
    from .kernels import model as km

    qs = np.ascontiguousarray((params.r_inner / radii) ** 2)
    nr, nt = qs.size, times.size
    f = np.empty((nr, nt))
    i_f = np.empty((nr, nt))
    j_f = np.empty((nr, nt))
    status = np.empty(nr, dtype=np.int64)
    t_blow = np.empty(nr)
    n_steps = np.empty(nr, dtype=np.int64)
    t_fast = np.empty(nr)
    xg, wg = np.polynomial.legendre.leggauss(km.N_TIME_NODES)
    xg = np.ascontiguousarray((xg + 1.0) / 2.0)
    wg = np.ascontiguousarray(wg / 2.0)
    kernel = km.solve_radii if nr > _SERIAL_MAX_RADII else km.solve_radii_serial
    kernel(
        float(params.a),
        qs,
        float(params.s0),
        float(params.delta),
        float(params.f_sigma),
        float(params.f0),
        int(_WAVE_CODE[params.waveform]) if params.modulated else 0,
        float(params.modulation_start),
        times,
        float(rtol),
        bool(fast),
        xg,
        wg,
        f,
        i_f,
        j_f,
        status,
        t_blow,
        n_steps,
        t_fast,
    )
    # gamma = sigma(t) - sigma(0) + int sigma f
    sig = stress(params, times, radii)  # (nt, nr)
    sig0 = params.s0 * qs
    with np.errstate(invalid="ignore"):
        gamma = sig - sig0[None, :] + j_f.T
    return f.T, i_f.T, gamma, status, t_blow, n_steps, t_fast


def simulate(
    params: ModelParams,
    *,
    times,
    radii=None,
    rtol: float = 1e-8,
    n_radial: int = 32,
    fast: bool = True,
) -> ModelResult:
    """Solve the fluidity model at every radius and integrate over the cell.

    Parameters
    ----------
    params : ModelParams
        Dimensionless parameters.
    times : array_like (nt,)
        Non-decreasing dimensionless times >= 0 at which to report.
    radii : array_like (nr,), optional
        Radii in [r_inner, r_outer] (any order, repeats allowed) at which to
        report ``f``, ``int_f`` and ``gamma``. Default: the quadrature nodes.
        Thousands of radii are fine: they are solved in parallel and repeated
        values only once.
    rtol : float
        Relative tolerance of the Runge-Kutta local error (1e-14 ... 1e-2).
    n_radial : int
        Gauss-Legendre nodes per radial interval for ``Nc`` and ``alpha``
        (the interval is split at R0 sqrt(s0) when s0 > 1).
    fast : bool
        Use the one-period-map fast path (results equal the direct path to
        about the tolerance; disable only to check that).

    Returns
    -------
    ModelResult

    Examples
    --------
    >>> p = ModelParams(a=1, s0=0.8, delta=0.005, f_sigma=0.2, f0=1, r_inner=12.7, r_outer=50)
    >>> res = simulate(p, times=[0, 100, 1000], radii=[12.7, 25.0])
    >>> res.f.shape, res.Nc.shape
    ((3, 2), (3,))
    """
    if not isinstance(params, ModelParams):
        raise InputError(f"params must be a ModelParams, got {type(params).__name__}")
    t = _as_times(times)
    rtol = float(rtol)
    if not (1e-14 <= rtol <= 1e-2):
        raise InputError(f"rtol must lie in [1e-14, 1e-2], got {rtol}")
    nodes, weights = radial_nodes(params, n_radial)
    if radii is None:
        req = nodes
        all_r = nodes
        inverse = None
    else:
        try:
            req = np.asarray(radii, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise InputError("radii must be a 1-D array of numbers") from None
        if req.size == 0:
            raise InputError("radii must not be empty (use radii=None for the quadrature nodes)")
        span = params.r_outer - params.r_inner
        if not np.all(np.isfinite(req)) or np.any(req < params.r_inner - 1e-12 * span) or np.any(
            req > params.r_outer + 1e-12 * span
        ):
            raise InputError(
                f"radii must lie in [r_inner, r_outer] = [{params.r_inner}, {params.r_outer}]"
            )
        req = np.clip(req, params.r_inner, params.r_outer)
        uniq, inverse = np.unique(req, return_inverse=True)
        all_r = np.concatenate([uniq, nodes])
    f, i_f, gamma, status, t_blow, n_steps, t_fast = _solve(params, all_r, t, rtol, fast)
    nq = nodes.size
    fq, iq, gq = f[:, -nq:], i_f[:, -nq:], gamma[:, -nq:]
    with np.errstate(invalid="ignore"):
        Nc = iq @ (weights * nodes)
        alpha = gq @ (weights / nodes)
    mean_strain = alpha * params.r_inner / (params.r_outer - params.r_inner)
    names = _STATUS_NAMES[status]
    if inverse is None:
        sel = slice(None)
        out_f, out_i, out_g = fq, iq, gq
        out_status, out_tb, out_tf, out_ns = names[-nq:], t_blow[-nq:], t_fast[-nq:], n_steps[-nq:]
    else:
        sel = inverse
        out_f, out_i, out_g = f[:, sel], i_f[:, sel], gamma[:, sel]
        out_status, out_tb, out_tf, out_ns = names[sel], t_blow[sel], t_fast[sel], n_steps[sel]
    return ModelResult(
        params=params,
        times=t,
        radii=req.copy(),
        f=np.ascontiguousarray(out_f),
        int_f=np.ascontiguousarray(out_i),
        gamma=np.ascontiguousarray(out_g),
        alpha=alpha,
        mean_strain=mean_strain,
        Nc=Nc,
        status=out_status,
        t_blowup=out_tb,
        quad_radii=nodes,
        quad_weights=weights,
        quad_status=names[-nq:],
        t_fast=out_tf,
        n_steps=out_ns,
        rtol=rtol,
    )


def predicted_density(
    params: ModelParams,
    *,
    r_edges,
    t_edges,
    time_scale_s: float = 1.0,
    r_weights=None,
    n_nodes: int = 8,
    rtol: float = 1e-8,
):
    """The model's hot-spot density per annulus and time window (arbitrary units).

    For the annulus ``[r_min, r_max]`` (clipped to ``[r_inner, r_outer]``) and
    the window ``[t_start_s, t_end_s]``::

        count = 2 pi int_{r_min}^{r_max} int_{window} f(r, tau) dtau r dr
        density_per_mm2_s = count / (observed_area_mm2 * observed_time_s)

    with ``tau = t_s / time_scale_s`` the dimensionless time,
    ``observed_area_mm2 = pi (r_max**2 - r_min**2)`` of the clipped annulus
    (weighted by ``r_weights`` if given) and
    ``observed_time_s`` the window length, i.e. the area- and window-mean of f
    divided by ``time_scale_s``. The predicted count of hot spots is ``C *
    count`` with an unknown constant C: only ratios between annuli and windows
    are meaningful. ``stderr`` is NaN (the model has no counting noise).
    Annuli entirely outside the cell get NaN density and zero area. Radii are
    in the unit of ``r_inner``/``r_outer`` (mm from a scene).

    Parameters
    ----------
    params : ModelParams
    r_edges : array_like
        Increasing annulus edges (at least 2).
    t_edges : array_like
        Increasing window edges in seconds, >= 0 (at least 2).
    time_scale_s : float
        Seconds per dimensionless time unit.
    r_weights : (array_like, array_like), optional
        ``(r, w)``: the observed fraction w in [0, 1] of the circle of radius r
        (e.g. the part of each annulus inside the image and the mask),
        interpolated linearly (constant beyond the ends). The integrals and
        the area then carry the weight: ``count = 2 pi int int f w r dr dt``,
        ``observed_area_mm2 = 2 pi int w r dr``. Default: w = 1.
    n_nodes : int
        Gauss-Legendre nodes per annulus (and per side of R0 sqrt(s0) if it
        falls inside).
    rtol : float
        Passed to :func:`simulate`.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`DENSITY_COLUMNS`, one row per (window, annulus), windows
        outer, annuli inner.
    """
    import pandas as pd

    r_edges = np.asarray(r_edges, dtype=float).reshape(-1)
    t_edges = np.asarray(t_edges, dtype=float).reshape(-1)
    if r_edges.size < 2 or np.any(np.diff(r_edges) <= 0) or not np.all(np.isfinite(r_edges)):
        raise InputError("r_edges must be at least 2 finite, increasing values")
    if t_edges.size < 2 or np.any(np.diff(t_edges) <= 0) or not np.all(np.isfinite(t_edges)):
        raise InputError("t_edges must be at least 2 finite, increasing values")
    if t_edges[0] < 0:
        raise InputError(f"t_edges must be >= 0, got {t_edges[0]}")
    time_scale_s = _number(time_scale_s, "time_scale_s", minimum=0.0, strict=True)
    if r_weights is not None:
        try:
            wr, ww = (np.asarray(v, dtype=float).reshape(-1) for v in r_weights)
        except (TypeError, ValueError):
            raise InputError("r_weights must be a pair of arrays (r, w)") from None
        if wr.size == 0 or wr.size != ww.size or np.any(np.diff(wr) <= 0):
            raise InputError("r_weights: r must be increasing and as long as w (at least 1 value)")
        if not (np.all(np.isfinite(ww)) and np.all(ww >= 0) and np.all(ww <= 1)):
            raise InputError("r_weights: w must lie in [0, 1]")
    x, w = np.polynomial.legendre.leggauss(int(n_nodes))
    rc = params.r_critical
    radii, weights, owner = [], [], []
    lo_c = np.clip(r_edges[:-1], params.r_inner, params.r_outer)
    hi_c = np.clip(r_edges[1:], params.r_inner, params.r_outer)
    for k, (lo, hi) in enumerate(zip(lo_c, hi_c)):
        if hi <= lo:
            continue
        cuts = [lo, rc, hi] if (rc is not None and lo < rc < hi) else [lo, hi]
        for a_, b_ in zip(cuts[:-1], cuts[1:]):
            radii.append(a_ + (b_ - a_) * (x + 1) / 2)
            weights.append(w * (b_ - a_) / 2)
            owner.append(np.full(x.size, k))
    n_ann = r_edges.size - 1
    n_win = t_edges.size - 1
    counts = np.full((n_win, n_ann), np.nan)
    area = np.zeros(n_ann)
    if radii:
        radii = np.concatenate(radii)
        weights = np.concatenate(weights)
        owner = np.concatenate(owner)
        if r_weights is not None:
            weights = weights * np.interp(radii, wr, ww)
        res = simulate(params, times=t_edges / time_scale_s, radii=radii, rtol=rtol)
        with np.errstate(invalid="ignore"):
            dI = np.diff(res.int_f, axis=0)  # (n_win, n_nodes_total)
            contrib = dI * (weights * radii)[None, :] * 2.0 * np.pi
        for k in np.unique(owner):
            counts[:, k] = contrib[:, owner == k].sum(axis=1)
            area[k] = 2.0 * np.pi * np.sum((weights * radii)[owner == k])
    if r_weights is None:
        area = np.pi * (hi_c**2 - lo_c**2)  # exact (the quadrature of r dr is exact too)
    dt = np.diff(t_edges)
    with np.errstate(invalid="ignore", divide="ignore"):
        dens = counts / (area[None, :] * dt[:, None])
    dens = np.where(area[None, :] > 0, dens, np.nan)
    return pd.DataFrame(
        {
            "r_min_mm": np.tile(r_edges[:-1], n_win),
            "r_max_mm": np.tile(r_edges[1:], n_win),
            "t_start_s": np.repeat(t_edges[:-1], n_ann),
            "t_end_s": np.repeat(t_edges[1:], n_ann),
            "count": counts.ravel(),
            "observed_area_mm2": np.tile(area, n_win),
            "observed_time_s": np.repeat(dt, n_ann),
            "density_per_mm2_s": dens.ravel(),
            "stderr": np.full(n_win * n_ann, np.nan),
        },
        columns=list(DENSITY_COLUMNS),
    )
