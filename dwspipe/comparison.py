"""Compare measured hot-spot densities with the fluidity model's predictions.

The question (Pons et al.): is the hot-spot rate proportional to the local
fluidity, ``rate(r, t) = C · f(r, t / time_scale_s)`` spots per mm² per s,
with one unknown constant ``C`` for the whole run?

The comparison is made in *counts* per (annulus, window) bin, because counts
are what is Poisson distributed:

* measured: ``n_k``, the hot spots counted in bin k (the radial density table);
* modelled: ``mu_k = C · m_k`` with ``m_k`` the model integrated over exactly
  what was observed in that bin: for every analysed box b (centre radius
  ``r_b``, area ``A_b``) in the annulus and every usable pair p (neither
  excluded nor missing, exposure ``(t_{p-1}, t_p]``) in the window,

      m_k = time_scale_s · Σ_p Σ_b A_b [F(r_b, t_p) − F(r_b, t_{p-1})],

  ``F = ∫_0^t f dτ`` in model time, leaving out the boxes whose g_I was
  undefined in pair p. Integrating over the observed boxes (not the geometric
  annulus) is what makes a partly seen or masked cell comparable.

The constant is the closed-form weighted least-squares estimate with the
Poisson variance of the *model*, ``σ_k² = mu_k = C·m_k``. Reweighting with the
new C leaves ``C = Σ(m n/σ²)/Σ(m²/σ²) = Σn / Σm`` unchanged: that fixed point is
also the exact Poisson maximum-likelihood estimate, it is unbiased
(E[Σn] = C Σm) and it is defined when some bins count zero. Weighting with the
*observed* variance (σ² = n) instead is biased low for small counts (a
fluctuation down gets more weight) and undefined for n = 0, so it is not used.
The standard error is ``sqrt(Σn)/Σm`` (inverse Fisher information).

Goodness of fit is Pearson's ``χ² = Σ (n − mu)²/mu`` with ``dof = K − 1 − p``
(K used bins, p fitted model parameters). Each term has expectation exactly 1
for a Poisson count whatever its mean, so ``χ²/dof`` is consistent with 1
(within a few ``sqrt(2/dof)``) when the model is right; the Poisson deviance
(likelihood-ratio statistic) is reported beside it. Residuals are
``(n − mu)/sqrt(mu)``, in standard errors.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from .errors import InputError

__all__ = [
    "CompareResult",
    "ParameterFit",
    "compare",
    "fit_constant",
    "pearson_chi2",
    "poisson_deviance",
    "observed_model_counts",
    "model_density",
    "fit_parameters",
    "regime_slopes",
    "nc_curves",
    "FITTABLE",
    "COMPARE_COLUMNS",
    "parse_fit",
    "run_comparison",
    "side_by_side_slopes",
    "mechanics_strain",
]

#: the columns of the per-(annulus, window) comparison table
COMPARE_COLUMNS: dict[str, str] = {
    "r_min_mm": "float64",
    "r_max_mm": "float64",
    "t_start_s": "float64",
    "t_end_s": "float64",
    "count": "int64",  # measured hot spots
    "observed_area_mm2": "float64",
    "observed_time_s": "float64",
    "density_per_mm2_s": "float64",  # measured
    "stderr": "float64",  # measured density's Poisson standard error (as in the density table)
    "model_unit_count": "float64",  # m: expected count for C = 1
    "expected_count": "float64",  # mu = C m
    "model_density_per_mm2_s": "float64",  # C m / (observed area × observed time)
    "model_stderr": "float64",  # sqrt(mu) / (observed area × observed time)
    "residual_se": "float64",  # (n − mu)/sqrt(mu): residual in standard errors; NaN if unused
    "used": "bool",  # bin entered the fit (observed, and model > 0)
}

_KEYS = ["r_min_mm", "r_max_mm", "t_start_s", "t_end_s"]

#: scene keys that ``fit_parameters`` can fit (all positive), with their section
FITTABLE: dict[str, str] = {
    "a": "model",
    "sigma_d_pa": "model",
    "f0": "model",
    "time_scale_s": "model",
    "sigma0_pa": "protocol",
    "delta_pa": "protocol",
}


# --------------------------------------------------------------------------- the statistics


def fit_constant(counts, unit_counts) -> tuple[float, float]:
    """Closed-form fit of ``C`` in ``counts ~ Poisson(C · unit_counts)``.

    Weighted least squares with the model's Poisson variance, iterated to its
    fixed point, which is the Poisson maximum-likelihood estimate
    ``C = Σn / Σm`` (see the module docstring for why the model's and not the
    observed variance).

    Parameters
    ----------
    counts : array_like
        Observed counts ``n_k >= 0``.
    unit_counts : array_like
        Model expected counts for ``C = 1``, ``m_k > 0``.

    Returns
    -------
    C, stderr : float
        The estimate and its standard error ``sqrt(Σn)/Σm``.

    Examples
    --------
    >>> fit_constant([3, 5, 1], [1.0, 2.0, 1.0])
    (2.25, 0.75)
    """
    n = np.asarray(counts, dtype=np.float64)
    m = np.asarray(unit_counts, dtype=np.float64)
    if n.shape != m.shape or n.ndim != 1 or n.size == 0:
        raise InputError("fit_constant: counts and unit_counts must be 1-D arrays of the same non-zero length")
    if not (np.all(np.isfinite(n)) and np.all(n >= 0)):
        raise InputError("fit_constant: counts must be finite and >= 0")
    if not (np.all(np.isfinite(m)) and np.all(m > 0)):
        raise InputError("fit_constant: unit_counts must be finite and > 0")
    sn, sm = float(n.sum()), float(m.sum())
    return sn / sm, math.sqrt(sn) / sm


def pearson_chi2(counts, expected) -> float:
    """Pearson's ``Σ (n − mu)² / mu`` (each term has expectation 1 for Poisson n)."""
    n = np.asarray(counts, dtype=np.float64)
    mu = np.asarray(expected, dtype=np.float64)
    return float(np.sum((n - mu) ** 2 / mu))


def poisson_deviance(counts, expected) -> float:
    """Poisson deviance ``2 Σ [n ln(n/mu) − (n − mu)]`` (the likelihood-ratio statistic)."""
    n = np.asarray(counts, dtype=np.float64)
    mu = np.asarray(expected, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(n > 0, n * np.log(n / mu), 0.0)
    return float(2.0 * np.sum(t - (n - mu)))


def _deviance_residuals(n: np.ndarray, mu: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(n > 0, n * np.log(n / mu), 0.0)
    d2 = np.maximum(2.0 * (t - (n - mu)), 0.0)
    return np.sign(n - mu) * np.sqrt(d2)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class ParameterFit:
    """Bounded maximum-likelihood fit of model parameters (and ``C``).

    Attributes
    ----------
    names : tuple of str
        ``("C", *scene keys)``.
    values, stderr : ndarray
        Best values and standard errors (from the Fisher information).
    correlation : ndarray (p, p)
        Correlation matrix of the estimates, in the order of ``names``.
    bounds : tuple of (lo, hi)
    success : bool
    message : str
    n_evaluations : int
    """

    names: tuple[str, ...]
    values: np.ndarray
    stderr: np.ndarray
    correlation: np.ndarray
    bounds: tuple[tuple[float, float], ...]
    success: bool
    message: str
    n_evaluations: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "names": list(self.names),
            "values": [float(v) for v in self.values],
            "stderr": [float(v) for v in self.stderr],
            "correlation": [[float(v) for v in row] for row in self.correlation],
            "bounds": [[float(a), float(b)] for a, b in self.bounds],
            "success": bool(self.success),
            "message": self.message,
            "n_evaluations": int(self.n_evaluations),
        }

    def table(self) -> pd.DataFrame:
        """One row per parameter: name, value, stderr, bounds."""
        return pd.DataFrame(
            {
                "name": list(self.names),
                "value": self.values,
                "stderr": self.stderr,
                "lower": [b[0] for b in self.bounds],
                "upper": [b[1] for b in self.bounds],
            }
        )


@dataclass(frozen=True)
class CompareResult:
    """Outcome of :func:`compare`.

    Attributes
    ----------
    table : DataFrame
        One row per (annulus, window), columns :data:`COMPARE_COLUMNS`.
    constant, constant_stderr : float
        Fitted ``C`` (spots per mm² per s per unit dimensionless fluidity) and its standard error.
    chi2, dof, chi2_per_dof, p_value : float
        Pearson χ² over the used bins, degrees of freedom, and the χ² survival probability.
    deviance, deviance_p_value : float
        Poisson deviance and its χ²(dof) survival probability.
    n_bins : int
        Bins used in the fit.
    fit : ParameterFit or None
        Model parameters fitted as well (``fit_parameters``).
    slopes : DataFrame or None
        N_c-against-strain regime slopes, measured and modelled (``regime_slopes``).
    curves : DataFrame or None
        N_c and strain against time, measured and modelled (``nc_curves``).
    """

    table: pd.DataFrame
    constant: float
    constant_stderr: float
    chi2: float
    dof: int
    chi2_per_dof: float
    p_value: float
    deviance: float
    deviance_p_value: float
    n_bins: int
    fit: ParameterFit | None = None
    slopes: pd.DataFrame | None = None
    curves: pd.DataFrame | None = None
    extra: dict = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The scalar results as a JSON-serialisable dict."""
        out: dict[str, Any] = {
            "constant": self.constant,
            "constant_stderr": self.constant_stderr,
            "chi2": self.chi2,
            "dof": self.dof,
            "chi2_per_dof": self.chi2_per_dof,
            "p_value": self.p_value,
            "deviance": self.deviance,
            "deviance_p_value": self.deviance_p_value,
            "n_bins": self.n_bins,
        }
        if self.fit is not None:
            out["fit"] = self.fit.as_dict()
        if self.slopes is not None:
            out["slopes"] = _records(self.slopes)
        out.update(self.extra)
        return out

    def with_(self, **changes) -> CompareResult:
        return dataclasses.replace(self, **changes)


def _records(df: pd.DataFrame) -> list[dict]:
    recs = []
    for row in df.to_dict(orient="records"):
        recs.append({k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()})
    return recs


# --------------------------------------------------------------------------- compare


def _require_columns(df: pd.DataFrame, cols, what: str) -> None:
    if not isinstance(df, pd.DataFrame):
        raise InputError(f"{what}: expected a pandas DataFrame, got {type(df).__name__}")
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise InputError(f"{what}: missing column(s) {', '.join(missing)}")


def _merge_bins(density: pd.DataFrame, model: pd.DataFrame) -> pd.DataFrame:
    """Align the model table on the measured table's bins (same annuli and windows)."""
    d = density.reset_index(drop=True)
    m = model.reset_index(drop=True)
    if len(d) != len(m):
        raise InputError(
            f"model_density: {len(m)} (annulus, window) bins, the measured density has {len(d)}: "
            "they must be computed on the same annuli and windows"
        )
    scale = max(1.0, float(np.nanmax(np.abs(d[_KEYS].to_numpy(dtype=np.float64)))) if len(d) else 1.0)
    key = lambda df: [tuple(np.round(r / scale, 9)) for r in df[_KEYS].to_numpy(dtype=np.float64)]  # noqa: E731
    dk, mk = key(d), key(m)
    index = {k: i for i, k in enumerate(mk)}
    if len(index) != len(mk):
        raise InputError("model_density: repeated (annulus, window) bins")
    order = []
    for k, row in zip(dk, d[_KEYS].itertuples(index=False)):
        if k not in index:
            raise InputError(
                f"model_density: no bin r = {row.r_min_mm:g}..{row.r_max_mm:g} mm, "
                f"t = {row.t_start_s:g}..{row.t_end_s:g} s of the measured density"
            )
        order.append(index[k])
    return m.iloc[order].reset_index(drop=True)


def compare(
    density: pd.DataFrame,
    model_density: pd.DataFrame,
    *,
    n_fitted: int = 0,
    min_expected: float = 0.0,
) -> CompareResult:
    """Fit the fluidity-to-rate constant and test the model against the measured density.

    Parameters
    ----------
    density : DataFrame
        Measured radial density (:func:`dwspipe.radial_density`): columns
        ``r_min_mm, r_max_mm, t_start_s, t_end_s, count, observed_area_mm2,
        observed_time_s, density_per_mm2_s, stderr``.
    model_density : DataFrame
        The model on the same bins. Either ``model_unit_count`` (expected count
        for C = 1, as :func:`model_density` returns, integrated over the
        observed boxes and pairs), or only ``density_per_mm2_s`` (the model's
        density for C = 1), which is then multiplied by the measured
        observed area × time.
    n_fitted : int
        Model parameters already fitted to these data (reduces ``dof``).
    min_expected : float
        Bins whose expected count for the fitted C is below this are left out
        of χ² (default 0: every observed bin counts; Pearson's χ² stays
        unbiased for small means, but its spread grows as ``2 + 1/mu``).

    Returns
    -------
    CompareResult

    Raises
    ------
    InputError
        Missing columns, bins that do not match, no observed bin, no hot spot
        at all, or a bin with hot spots where the model predicts none.

    Examples
    --------
    >>> res = dwspipe.compare(density, model)          # doctest: +SKIP
    >>> res.constant, res.constant_stderr, res.chi2_per_dof   # doctest: +SKIP
    """
    from scipy import stats

    _require_columns(density, [*_KEYS, "count", "observed_area_mm2", "observed_time_s"], "density")
    _require_columns(model_density, _KEYS, "model_density")
    if "model_unit_count" not in model_density.columns and "density_per_mm2_s" not in model_density.columns:
        raise InputError("model_density: needs a model_unit_count or a density_per_mm2_s column")
    if isinstance(n_fitted, bool) or int(n_fitted) != n_fitted or n_fitted < 0:
        raise InputError(f"n_fitted: must be an integer >= 0, got {n_fitted!r}")
    d = density.reset_index(drop=True)
    m = _merge_bins(d, model_density)
    area = d["observed_area_mm2"].to_numpy(dtype=np.float64)
    time = d["observed_time_s"].to_numpy(dtype=np.float64)
    exposure = area * time
    counts_raw = d["count"].to_numpy(dtype=np.float64)
    if "model_unit_count" in m.columns:
        unit = m["model_unit_count"].to_numpy(dtype=np.float64)
    else:
        unit = m["density_per_mm2_s"].to_numpy(dtype=np.float64) * exposure
    observed = np.isfinite(exposure) & (exposure > 0) & np.isfinite(counts_raw)
    bad = observed & ~(np.isfinite(unit) & (unit >= 0))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"model_density: invalid (negative, NaN or infinite) model value in bin "
            f"r = {d.r_min_mm[k]:g}..{d.r_max_mm[k]:g} mm, t = {d.t_start_s[k]:g}..{d.t_end_s[k]:g} s"
        )
    impossible = observed & (unit <= 0) & (counts_raw > 0)
    if impossible.any():
        k = int(np.flatnonzero(impossible)[0])
        raise InputError(
            f"model_density: the model predicts no hot spot in bin r = {d.r_min_mm[k]:g}..{d.r_max_mm[k]:g} mm, "
            f"t = {d.t_start_s[k]:g}..{d.t_end_s[k]:g} s, which has {int(counts_raw[k])}"
        )
    used = observed & (unit > 0)
    if not used.any():
        raise InputError("density: no observed (annulus, window) bin to compare (all have zero observed area or time)")
    n = counts_raw[used]
    if n.sum() == 0:
        raise InputError("density: no hot spot in any observed bin: the constant cannot be fitted")
    C, se = fit_constant(n, unit[used])
    mu_all = C * unit
    if min_expected > 0:
        used = used & (mu_all >= min_expected)
        if not used.any():
            raise InputError(f"min_expected: no bin expects at least {min_expected:g} hot spots")
        n = counts_raw[used]
    mu = mu_all[used]
    chi2 = pearson_chi2(n, mu)
    dof = int(used.sum()) - 1 - int(n_fitted)
    dev = poisson_deviance(n, mu)
    if dof > 0:
        p, p_dev, cpd = float(stats.chi2.sf(chi2, dof)), float(stats.chi2.sf(dev, dof)), chi2 / dof
    else:
        p = p_dev = cpd = float("nan")
    with np.errstate(divide="ignore", invalid="ignore"):
        resid = np.where(used, (counts_raw - mu_all) / np.sqrt(mu_all), np.nan)
        model_dens = np.where(observed, mu_all / exposure, np.nan)
        model_se = np.where(observed, np.sqrt(mu_all) / exposure, np.nan)
    meas = (
        d["density_per_mm2_s"].to_numpy(dtype=np.float64)
        if "density_per_mm2_s" in d
        else np.where(observed, counts_raw / exposure, np.nan)
    )
    meas_se = (
        d["stderr"].to_numpy(dtype=np.float64)
        if "stderr" in d
        else np.where(observed, np.sqrt(counts_raw) / exposure, np.nan)
    )
    table = pd.DataFrame(
        {
            "r_min_mm": d["r_min_mm"].astype("float64"),
            "r_max_mm": d["r_max_mm"].astype("float64"),
            "t_start_s": d["t_start_s"].astype("float64"),
            "t_end_s": d["t_end_s"].astype("float64"),
            "count": np.nan_to_num(counts_raw).astype("int64"),
            "observed_area_mm2": area,
            "observed_time_s": time,
            "density_per_mm2_s": meas,
            "stderr": meas_se,
            "model_unit_count": unit,
            "expected_count": np.where(observed, mu_all, np.nan),
            "model_density_per_mm2_s": model_dens,
            "model_stderr": model_se,
            "residual_se": resid,
            "used": used,
        }
    )
    for k, col in enumerate(("annulus", "window")):
        if col in d.columns:
            table.insert(k, col, d[col].astype("int64").to_numpy())
    for col in ("n_pairs", "annulus_partial", "window_partial"):
        if col in d.columns:
            table[col] = d[col].to_numpy()
    return CompareResult(
        table=table,
        constant=float(C),
        constant_stderr=float(se),
        chi2=chi2,
        dof=dof,
        chi2_per_dof=float(cpd),
        p_value=p,
        deviance=dev,
        deviance_p_value=p_dev,
        n_bins=int(used.sum()),
    )


# --------------------------------------------------------------------------- model over the observed region


def _bin_index(values: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, left_open: bool = False) -> np.ndarray:
    """Index of the bin holding each value; -1 if none.

    Annuli (``left_open=False``) are ``lo <= v < hi`` with the outermost
    also taking ``v == hi``; windows (``left_open=True``) are ``lo < v <= hi``,
    as in :func:`dwspipe.radial_density` (a pair, named by its later frame,
    belongs to the window holding its ``t_s``). Edges match to a relative
    tolerance of 1e-9.
    """
    values = np.asarray(values, dtype=np.float64)
    idx = np.full(values.shape, -1, dtype=np.int64)
    if not len(lo):
        return idx
    eps = 1e-9 * max(1.0, float(np.max(np.abs(np.concatenate([lo, hi])))))
    order = np.argsort(lo)
    last = int(order[-1])
    for k in order:
        if left_open:
            inside = (values > lo[k] + eps) & (values <= hi[k] + eps)
        else:
            inside = (values >= lo[k] - eps) & ((values < hi[k] - eps) | ((k == last) & (values <= hi[k] + eps)))
        idx[inside & (idx < 0)] = k
    return idx


def _bins(density: pd.DataFrame):
    ann = density[["r_min_mm", "r_max_mm"]].drop_duplicates().sort_values("r_min_mm").to_numpy(dtype=np.float64)
    win = density[["t_start_s", "t_end_s"]].drop_duplicates().sort_values("t_start_s").to_numpy(dtype=np.float64)
    return ann, win


def _usable_pairs(pairs: pd.DataFrame) -> pd.DataFrame:
    _require_columns(pairs, ["frame", "t_s", "dt_s", "excluded"], "pairs")
    ok = ~pairs["excluded"].astype(bool)
    if "missing" in pairs.columns:
        ok &= ~pairs["missing"].astype(bool)
    p = pairs[ok]
    p = p[np.isfinite(p["t_s"].to_numpy(dtype=np.float64)) & np.isfinite(p["dt_s"].to_numpy(dtype=np.float64))]
    return p.sort_values("frame").reset_index(drop=True)


def _model_times(pairs: pd.DataFrame, time_scale_s: float):
    """Model times (ascending, unique, from 0) covering every pair's exposure ends."""
    t1 = pairs["t_s"].to_numpy(dtype=np.float64)
    t0 = t1 - pairs["dt_s"].to_numpy(dtype=np.float64)
    times_s = np.unique(np.concatenate([[0.0], t0, t1]))
    return times_s, times_s / time_scale_s, np.searchsorted(times_s, t0), np.searchsorted(times_s, t1)


def _unit_rates(int_f: np.ndarray, i0: np.ndarray, i1: np.ndarray, time_scale_s: float) -> np.ndarray:
    """(n_pairs, n_radii): ``time_scale_s · ∫ f dt`` over each pair's exposure."""
    return time_scale_s * (int_f[i1, :] - int_f[i0, :])


def _observed_unit_counts(int_f, radii_mm, times_s, boxes, pairs, density, time_scale_s):
    """Core of :func:`observed_model_counts`; also returns the per-pair pieces."""
    _require_columns(boxes, ["r_mm", "area_mm2", "flat"], "boxes")
    _require_columns(density, _KEYS, "density")
    usable = _usable_pairs(pairs)
    radii_mm = np.asarray(radii_mm, dtype=np.float64)
    times_s = np.asarray(times_s, dtype=np.float64)
    ann, win = _bins(density)
    r_b = boxes["r_mm"].to_numpy(dtype=np.float64)
    a_b = boxes["area_mm2"].to_numpy(dtype=np.float64)
    if not (np.all(np.isfinite(r_b)) and np.all(np.isfinite(a_b))):
        raise InputError("boxes: r_mm and area_mm2 must be finite (was the run made with a scene?)")
    u_b = _lookup(radii_mm, r_b, "boxes radius")
    a_idx = _bin_index(r_b, ann[:, 0], ann[:, 1])
    t1 = usable["t_s"].to_numpy(dtype=np.float64)
    t0 = t1 - usable["dt_s"].to_numpy(dtype=np.float64)
    i1, i0 = _lookup(times_s, t1, "pair time"), _lookup(times_s, t0, "pair start time")
    w_idx = _bin_index(t1, win[:, 0], win[:, 1], left_open=True)
    D = _unit_rates(np.asarray(int_f, dtype=np.float64), i0, i1, time_scale_s)  # (P, U)
    n_a, n_w = len(ann), len(win)
    # area of each annulus at each unique radius
    W = np.zeros((n_a, len(radii_mm)))
    inb = a_idx >= 0
    np.add.at(W, (a_idx[inb], u_b[inb]), a_b[inb])
    per_pair = D @ W.T  # (P, n_a): expected count per pair and annulus, C = 1
    area_a = W.sum(axis=1)
    dt = t1 - t0
    expo_pair = np.outer(dt, area_a)  # (P, n_a)
    # boxes undefined in a pair were not observed then
    if "undefined_boxes" in usable.columns:
        flat_to_row = pd.Series(np.arange(len(boxes)), index=boxes["flat"].to_numpy(dtype=np.int64))
        for p, und in enumerate(usable["undefined_boxes"]):
            if und is None or len(und) == 0:
                continue
            rows = flat_to_row.reindex(np.asarray(und, dtype=np.int64)).dropna().to_numpy(dtype=np.int64)
            rows = rows[a_idx[rows] >= 0]
            np.subtract.at(per_pair[p], a_idx[rows], a_b[rows] * D[p, u_b[rows]])
            np.subtract.at(expo_pair[p], a_idx[rows], a_b[rows] * dt[p])
    counts = np.zeros((n_a, n_w))
    expo = np.zeros((n_a, n_w))
    inw = w_idx >= 0
    for k in range(n_w):
        sel = inw & (w_idx == k)
        counts[:, k] = per_pair[sel].sum(axis=0)
        expo[:, k] = expo_pair[sel].sum(axis=0)
    a_of = {tuple(np.round(a, 12)): i for i, a in enumerate(ann)}
    w_of = {tuple(np.round(w, 12)): i for i, w in enumerate(win)}
    rows = []
    for r in density[_KEYS].itertuples(index=False):
        ia = a_of[(round(r.r_min_mm, 12), round(r.r_max_mm, 12))]
        iw = w_of[(round(r.t_start_s, 12), round(r.t_end_s, 12))]
        c, e = counts[ia, iw], expo[ia, iw]
        rows.append((r.r_min_mm, r.r_max_mm, r.t_start_s, r.t_end_s, c, e, c / e if e > 0 else np.nan))
    table = pd.DataFrame(rows, columns=[*_KEYS, "model_unit_count", "exposure_mm2_s", "density_per_mm2_s"]).astype(
        "float64"
    )
    return table, usable, per_pair, ann, i1


def observed_model_counts(
    int_f: np.ndarray,
    *,
    radii_mm: np.ndarray,
    times_s: np.ndarray,
    boxes: pd.DataFrame,
    pairs: pd.DataFrame,
    density: pd.DataFrame,
    time_scale_s: float,
) -> pd.DataFrame:
    """Integrate a fluidity over the observed boxes and usable pairs of each bin.

    A box belongs to the annulus ``r_min_mm <= r_b < r_max_mm`` of its centre
    (the outermost annulus also takes ``r_b == r_max_mm``); a pair to the window
    ``t_start_s < t_p <= t_end_s`` of its time (the later frame's), with the
    hot spots it contributes: the same assignment as :func:`dwspipe.radial_density`.

    Parameters
    ----------
    int_f : ndarray (len(times_s), len(radii_mm))
        ``F(r, t) = ∫_0^t f dτ`` in model time units, at ``times_s / time_scale_s``.
    radii_mm : ndarray
        Radii of the columns of ``int_f``; every analysed box radius must be one of them.
    times_s : ndarray
        Times of the rows of ``int_f``, seconds; must contain every usable
        pair's ``t_s`` and ``t_s - dt_s``.
    boxes : DataFrame
        Analysed boxes (``r_mm``, ``area_mm2``, ``flat``).
    pairs : DataFrame
        Pair table (``frame``, ``t_s``, ``dt_s``, ``excluded``, ``missing``,
        ``undefined_boxes``); excluded and missing pairs are left out, and so
        is each pair's undefined boxes' contribution.
    density : DataFrame
        Measured density table: provides the annuli and windows.
    time_scale_s : float
        Seconds per model time unit.

    Returns
    -------
    DataFrame
        The density table's bins (same order) with ``model_unit_count``
        (expected count for C = 1: ``time_scale_s Σ_p Σ_b A_b ΔF``),
        ``exposure_mm2_s`` (Σ over usable pairs of dt × observed box area) and
        ``density_per_mm2_s`` (their ratio: the exposure-weighted mean of ``f``).
    """
    table, *_ = _observed_unit_counts(int_f, radii_mm, times_s, boxes, pairs, density, time_scale_s)
    return table


def _lookup(grid: np.ndarray, values: np.ndarray, what: str) -> np.ndarray:
    """Index of each value in the sorted ``grid`` (tolerance 1e-9 relative)."""
    order = np.argsort(grid)
    g = grid[order]
    pos = np.clip(np.searchsorted(g, values), 0, len(g) - 1)
    lo = np.clip(pos - 1, 0, len(g) - 1)
    best = np.where(np.abs(g[lo] - values) < np.abs(g[pos] - values), lo, pos)
    tol = 1e-9 * np.maximum(1.0, np.abs(values))
    if len(values) and not np.all(np.abs(g[best] - values) <= tol):
        raise InputError(f"observed_model_counts: a {what} is not on the model's grid")
    return order[best]


def _scene_model(scene, *, overrides: dict | None = None):
    """ModelParams and time scale of a scene (InputError naming missing keys)."""
    if overrides:
        scene = scene.with_overrides(**overrides)
    missing = []
    if scene.protocol.sigma0_pa is None:
        missing.append("[protocol] sigma0_pa")
    if scene.model.sigma_d_pa is None:
        missing.append("[model] sigma_d_pa")
    if scene.model.time_scale_s is None:
        missing.append("[model] time_scale_s")
    if not scene.has_radii:
        for key, val in (
            ("[camera] pixel_size_um", scene.camera.pixel_size_um),
            ("[cell] center_px", scene.cell.center_px),
            ("[cell] r_inner_mm", scene.cell.r_inner_mm),
            ("[cell] r_outer_mm", scene.cell.r_outer_mm),
        ):
            if val is None:
                missing.append(key)
    if missing:
        where = scene.source or "scene"
        raise InputError(f"{where}: the comparison needs {', '.join(missing)}")
    from .model import params_from_scene

    return params_from_scene(scene), float(scene.model.time_scale_s)


def _simulate_observed(scene, boxes: pd.DataFrame, pairs: pd.DataFrame, *, rtol: float, overrides=None):
    """simulate() at the analysed boxes' radii and all pair exposure ends."""
    from .model import simulate

    params, tau = _scene_model(scene, overrides=overrides)
    _require_columns(boxes, ["r_mm", "area_mm2", "flat"], "boxes")
    r_b = boxes["r_mm"].to_numpy(dtype=np.float64)
    if len(r_b) == 0:
        raise InputError("boxes: no analysed box: nothing was observed")
    if not np.all(np.isfinite(r_b)):
        raise InputError("boxes: radii are NaN: the spots were detected without a scene giving the cell geometry")
    radii = np.unique(r_b)
    usable = _usable_pairs(pairs)
    if len(usable) == 0:
        raise InputError("pairs: no usable pair (all excluded or missing)")
    times_s, times_m, _, _ = _model_times(usable, tau)
    if times_s[0] < 0:
        raise InputError(f"pairs: frame times start at {times_s[0]:g} s, before the model's t = 0")
    res = simulate(params, times=times_m, radii=radii, rtol=rtol)
    t_blow = np.asarray(res.t_blowup, dtype=np.float64) * tau
    if np.any(np.isfinite(t_blow) & (t_blow <= times_s[-1])):
        k = int(np.nanargmin(np.where(np.isfinite(t_blow), t_blow, np.inf)))
        raise InputError(
            f"model: the fluidity diverges at r = {radii[k]:.4g} mm at t = {t_blow[k]:.6g} s, inside the "
            f"observed time range (0..{times_s[-1]:g} s): windows outside the model's time range"
        )
    int_f = np.asarray(res.int_f, dtype=np.float64)
    if not np.all(np.isfinite(int_f)):
        raise InputError("model: non-finite fluidity integral inside the observed time range")
    return params, tau, res, radii, times_s, int_f


def model_density(
    scene,
    boxes: pd.DataFrame,
    pairs: pd.DataFrame,
    density: pd.DataFrame,
    *,
    rtol: float = 1e-8,
    overrides: dict | None = None,
) -> pd.DataFrame:
    """The model's predicted density (for C = 1) on the measured bins, over the observed boxes.

    Runs :func:`dwspipe.model.simulate` at the analysed boxes' radii and at
    every frame time, then :func:`observed_model_counts`.

    Parameters
    ----------
    scene : Scene
        Must have ``[protocol]`` ``sigma0_pa`` and ``[model]`` ``sigma_d_pa``,
        ``time_scale_s``, and the cell geometry.
    boxes, pairs : DataFrame
        The ``*.boxes.parquet`` and ``*.pairs.parquet`` tables of the run.
    density : DataFrame
        The measured density table (its bins are used).
    rtol : float
        Model solver tolerance.
    overrides : dict, optional
        Scene keys to replace (``{"a": 2.0}``), as in parameter fits.

    Returns
    -------
    DataFrame
        See :func:`observed_model_counts`.
    """
    params, tau, res, radii, times_s, int_f = _simulate_observed(scene, boxes, pairs, rtol=rtol, overrides=overrides)
    return observed_model_counts(
        int_f, radii_mm=radii, times_s=times_s, boxes=boxes, pairs=pairs, density=density, time_scale_s=tau
    )


# --------------------------------------------------------------------------- parameter fits


def parse_fit(spec: str | list | tuple | None) -> dict[str, tuple[float, float]]:
    """``"a,time_scale_s=50:200"`` -> ``{"a": (0, inf), "time_scale_s": (50, 200)}``."""
    if spec is None:
        return {}
    items = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else [str(s).strip() for s in spec]
    out: dict[str, tuple[float, float]] = {}
    for item in items:
        if not item:
            continue
        name, _, rng = item.partition("=")
        name = name.strip()
        if name not in FITTABLE:
            raise InputError(f"--fit: unknown parameter {name!r} (fittable: {', '.join(FITTABLE)})")
        lo, hi = 0.0, math.inf
        if rng:
            try:
                a, b = rng.split(":")
                lo, hi = float(a), float(b)
            except ValueError:
                raise InputError(f"--fit: bounds of {name} must be LO:HI, got {rng!r}") from None
            if not (0 <= lo < hi):
                raise InputError(f"--fit: bounds of {name} must satisfy 0 <= LO < HI, got {rng!r}")
        if name in out:
            raise InputError(f"--fit: {name} given twice")
        out[name] = (lo, hi)
    if not out:
        raise InputError("--fit: no parameter named")
    return out


def fit_parameters(
    evaluate,
    counts,
    x0,
    *,
    names,
    bounds,
    max_nfev: int = 200,
) -> ParameterFit:
    """Bounded Poisson maximum-likelihood fit of ``C`` and model parameters.

    Minimises the Poisson deviance ``Σ d_k²`` over ``(C, θ)`` with
    :func:`scipy.optimize.least_squares` (trust-region reflective, bounds),
    working in ``log`` of every parameter (all are positive). Uncertainties
    and correlations come from the Fisher information
    ``I_ij = Σ_k (∂mu_k/∂θ_i)(∂mu_k/∂θ_j) / mu_k`` at the optimum.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(theta) -> m`` with ``m`` the unit-C expected counts of the
        bins (all > 0), for a parameter vector ``theta`` (len(names)).
    counts : array_like
        Observed counts of the same bins.
    x0 : array_like
        Starting values of ``theta`` (> 0).
    names : sequence of str
    bounds : sequence of (lo, hi)
        Bounds of each parameter (``0 <= lo < hi``, ``hi`` may be inf).

    Returns
    -------
    ParameterFit
        ``names`` is ``("C", *names)``.
    """
    from scipy import optimize

    n = np.asarray(counts, dtype=np.float64)
    x0 = np.asarray(x0, dtype=np.float64)
    names = tuple(names)
    if len(names) != len(x0) or len(bounds) != len(x0):
        raise InputError("fit_parameters: names, x0 and bounds must have the same length")
    if not np.all(x0 > 0):
        raise InputError(f"fit_parameters: starting values must be > 0, got {dict(zip(names, x0))}")
    lo = np.array([b[0] for b in bounds], dtype=np.float64)
    hi = np.array([b[1] for b in bounds], dtype=np.float64)
    if np.any(x0 < lo) or np.any(x0 > hi):
        bad = [nm for nm, v, a, b in zip(names, x0, lo, hi) if not a <= v <= b]
        raise InputError(f"--fit: the scene's value of {', '.join(bad)} lies outside its bounds")
    m0 = np.asarray(evaluate(x0), dtype=np.float64)
    C0, _ = fit_constant(n, m0)
    if C0 <= 0:
        raise InputError("fit_parameters: no counts: nothing to fit")
    nfev = [0]
    cache: dict[bytes, np.ndarray] = {}

    def mu_of(z):
        key = z.tobytes()
        if key not in cache:
            theta = np.exp(z[1:])
            nfev[0] += 1
            m = np.asarray(evaluate(theta), dtype=np.float64)
            cache[key] = math.exp(z[0]) * m
        return cache[key]

    def resid(z):
        mu = mu_of(z)
        if not np.all(np.isfinite(mu)) or np.any(mu <= 0):
            return np.full(n.shape, 1e6)
        return _deviance_residuals(n, mu)

    with np.errstate(divide="ignore"):
        zlo = np.concatenate([[-np.inf], np.log(np.maximum(lo, 0.0))])
        zhi = np.concatenate([[np.inf], np.log(hi)])
    z0 = np.concatenate([[math.log(C0)], np.log(x0)])
    # keep strictly inside the bounds (trf requires it)
    span = np.where(np.isfinite(zhi - zlo), zhi - zlo, 1.0)
    z0 = np.clip(z0, zlo + 1e-9 * span, zhi - 1e-9 * span)
    sol = optimize.least_squares(
        resid, z0, bounds=(zlo, zhi), method="trf", x_scale=1.0, diff_step=1e-5, max_nfev=max_nfev
    )
    z = sol.x
    # C is profiled exactly at the optimum of theta
    m_best = mu_of(z) / math.exp(z[0])
    C, _ = fit_constant(n, m_best)
    z = z.copy()
    z[0] = math.log(C)
    values = np.exp(z)
    # Fisher information in the linear parameters, by central differences of mu
    p = len(z)
    J = np.empty((len(n), p))
    for i in range(p):
        h = 1e-4
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        J[:, i] = (mu_of(zp) - mu_of(zm)) / (2 * h) / values[i]  # d mu / d value_i
    mu = mu_of(z)
    F = (J / mu[:, None]).T @ J
    try:
        cov = np.linalg.inv(F)
        stderr = np.sqrt(np.maximum(np.diag(cov), 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            corr = cov / np.outer(stderr, stderr)
    except np.linalg.LinAlgError:
        stderr = np.full(p, np.nan)
        corr = np.full((p, p), np.nan)
    return ParameterFit(
        names=("C", *names),
        values=values,
        stderr=stderr,
        correlation=corr,
        bounds=((0.0, math.inf), *((float(a), float(b)) for a, b in zip(lo, hi))),
        success=bool(sol.success),
        message=str(sol.message),
        n_evaluations=nfev[0],
    )


# --------------------------------------------------------------------------- N_c against strain


def regime_slopes(t_s, nc, strain, *, modulation_start_s: float | None) -> pd.DataFrame:
    """Slopes of N_c against strain before and after the modulation start.

    In each regime the slope is ``ΔN_c / Δγ`` between the regime's first and
    last points: for a Poisson process whose rate is proportional to the
    strain rate this is the maximum-likelihood slope, with standard error
    ``sqrt(ΔN_c) / Δγ`` (a least-squares line through a cumulative count
    would treat its correlated points as independent and underestimate the
    error). Model curves have no counting noise (stderr 0).

    Parameters
    ----------
    t_s, nc, strain : array_like
        Times (ascending), cumulative counts and strain at those times.
    modulation_start_s : float or None
        Boundary between the regimes: "before" is ``t < modulation_start_s``,
        "after" ``t >= modulation_start_s`` (as in
        :func:`dwspipe.mechanics.strain_fits`); None (no modulation) puts every
        point "before" and leaves "after" NaN.

    Returns
    -------
    DataFrame
        Columns ``regime`` ("before", "after"), ``t_start_s``, ``t_end_s``,
        ``delta_nc``, ``delta_strain``, ``slope``, ``stderr``. NaN where a
        regime has fewer than two points or no strain change.
    """
    t = np.asarray(t_s, dtype=np.float64)
    nc = np.asarray(nc, dtype=np.float64)
    g = np.asarray(strain, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(nc) & np.isfinite(g)
    t, nc, g = t[ok], nc[ok], g[ok]
    rows = []
    if modulation_start_s is None:
        regimes = [("before", -np.inf, np.inf), ("after", np.inf, np.inf)]
    else:
        regimes = [("before", -np.inf, modulation_start_s), ("after", modulation_start_s, np.inf)]
    for name, a, b in regimes:
        sel = (t >= a) & (t < b) if name == "before" else (t >= a)
        if sel.sum() < 2:
            rows.append((name, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan))
            continue
        i0, i1 = np.flatnonzero(sel)[[0, -1]]
        dn, dg = nc[i1] - nc[i0], g[i1] - g[i0]
        slope = dn / dg if dg != 0 else np.nan
        se = math.sqrt(max(dn, 0.0)) / abs(dg) if dg != 0 else np.nan
        rows.append((name, t[i0], t[i1], dn, dg, slope, se))
    return pd.DataFrame(rows, columns=["regime", "t_start_s", "t_end_s", "delta_nc", "delta_strain", "slope", "stderr"])


def nc_curves(
    spots: pd.DataFrame,
    pairs: pd.DataFrame,
    per_pair_unit: np.ndarray,
    constant: float,
    *,
    model_strain: np.ndarray,
    measured_strain: np.ndarray | None = None,
) -> pd.DataFrame:
    """Cumulative hot-spot count against time, measured and modelled (over the observed region).

    Parameters
    ----------
    spots : DataFrame
        Hot spots counted (those inside the analysed annuli).
    pairs : DataFrame
        Usable pairs, sorted by frame (as from ``_usable_pairs``).
    per_pair_unit : ndarray (len(pairs),)
        Expected count of each pair for C = 1.
    constant : float
        Fitted C.
    model_strain, measured_strain : ndarray (len(pairs),)
        Strain at each pair's time (model's mean strain; the measured one or None).
    """
    frames = pairs["frame"].to_numpy(dtype=np.int64)
    per_pair = spots["frame"].value_counts().reindex(frames, fill_value=0).to_numpy(dtype=np.float64)
    return pd.DataFrame(
        {
            "frame": frames,
            "t_s": pairs["t_s"].to_numpy(dtype=np.float64),
            "nc_measured": np.cumsum(per_pair).astype(np.float64),
            "nc_model": constant * np.cumsum(per_pair_unit),
            "strain_model": np.asarray(model_strain, dtype=np.float64),
            "strain_measured": np.full(len(frames), np.nan)
            if measured_strain is None
            else np.asarray(measured_strain, dtype=np.float64),
        }
    )


# --------------------------------------------------------------------------- the whole comparison


def side_by_side_slopes(curves: pd.DataFrame, *, modulation_start_s: float | None) -> pd.DataFrame:
    """Regime slopes of N_c against strain, measured and modelled, in one table.

    Two estimates per regime: ``slope_*`` = ΔN_c/Δγ over the regime (see
    :func:`regime_slopes`; Poisson standard error) and ``ols_slope_*``, the
    straight-line fit of :func:`dwspipe.mechanics.strain_fits` that
    ``dwspipe curves`` reports (its Poisson standard error is in that table).

    Columns: ``regime``, ``t_start_s``, ``t_end_s``, ``slope_measured``,
    ``stderr_measured`` (NaN without a measured strain), ``slope_model``,
    ``ratio`` (measured / model) and ``ratio_stderr``, ``ols_slope_measured``,
    ``ols_slope_model``.
    """
    from .mechanics import strain_fits

    meas = regime_slopes(
        curves["t_s"], curves["nc_measured"], curves["strain_measured"], modulation_start_s=modulation_start_s
    )
    mod = regime_slopes(
        curves["t_s"], curves["nc_model"], curves["strain_model"], modulation_start_s=modulation_start_s
    )
    split = math.inf if modulation_start_s is None else float(modulation_start_s)
    ols_meas = strain_fits(curves["t_s"], curves["strain_measured"], curves["nc_measured"], modulation_start_s=split)
    ols_mod = strain_fits(curves["t_s"], curves["strain_model"], curves["nc_model"], modulation_start_s=split)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = meas["slope"].to_numpy() / mod["slope"].to_numpy()
        ratio_se = meas["stderr"].to_numpy() / np.abs(mod["slope"].to_numpy())
    return pd.DataFrame(
        {
            "regime": mod["regime"],
            "t_start_s": mod["t_start_s"],
            "t_end_s": mod["t_end_s"],
            "slope_measured": meas["slope"],
            "stderr_measured": meas["stderr"],
            "slope_model": mod["slope"],
            "ratio": ratio,
            "ratio_stderr": ratio_se,
            "ols_slope_measured": ols_meas["slope"].to_numpy(),
            "ols_slope_model": ols_mod["slope"].to_numpy(),
        }
    )


def mechanics_strain(scene):
    """``strain(t_s)`` from the scene's mechanical log (``[mechanics]``), NaN outside it."""
    from .mechanics import align_strain, read_mechanics

    log = read_mechanics(scene=scene)
    return lambda t_s: align_strain(log, t_s)


def run_comparison(
    spots: pd.DataFrame,
    pairs: pd.DataFrame,
    boxes: pd.DataFrame,
    scene,
    *,
    annulus_mm: float | None = None,
    window_s: float | None = None,
    start_s: float | None = None,
    fit: str | dict | None = None,
    measured_strain=None,
    rtol: float = 1e-8,
) -> CompareResult:
    """The full comparison of one run, as ``dwspipe compare`` does it.

    Measured radial density (:func:`dwspipe.radial_density`) → model
    integrated over the observed boxes and pairs (:func:`model_density`) →
    optional bounded fit of model parameters (:func:`fit_parameters`) →
    :func:`compare` → N_c against strain, measured and modelled, and their
    regime slopes.

    Parameters
    ----------
    spots, pairs, boxes : DataFrame
        The three tables written by ``dwspipe process``.
    scene : Scene
        With ``[protocol]``, ``[model]`` and the cell geometry.
    annulus_mm, window_s, start_s : float, optional
        Binning (default: the scene's ``[density]`` section).
    fit : str or dict, optional
        Model parameters to fit as well, ``"a,time_scale_s"`` or with bounds
        ``"a=0.5:2"`` (see :data:`FITTABLE`).
    measured_strain : callable or None
        ``measured_strain(t_s) -> strain`` from the mechanics log, or None.
    rtol : float
        Model solver tolerance.

    Returns
    -------
    CompareResult
        With ``fit``, ``slopes`` and ``curves`` filled in; ``extra`` holds the
        fitted scene values (``"scene_fitted"``) and the binning.
    """
    from .density import radial_density

    _scene_model(scene)  # missing keys first, before any work
    dens_opts = scene.density
    annulus_mm = dens_opts.annulus_mm if annulus_mm is None else annulus_mm
    window_s = dens_opts.window_s if window_s is None else window_s
    start_s = dens_opts.start_s if start_s is None else start_s
    density = radial_density(
        spots, pairs, scene, boxes=boxes, annulus_mm=annulus_mm, window_s=window_s, start_s=start_s
    )
    if not len(density):
        raise InputError("density: no (annulus, window) bin: nothing to compare")
    bounds = parse_fit(fit) if isinstance(fit, str) or isinstance(fit, (list, tuple)) else dict(fit or {})
    overrides: dict[str, float] = {}
    pfit = None
    if bounds:
        names = list(bounds)
        x0 = np.array([_scene_value(scene, nm) for nm in names], dtype=np.float64)
        first = model_density(scene, boxes, pairs, density, rtol=rtol)
        counts = density["count"].to_numpy(dtype=np.float64)
        expo = (density["observed_area_mm2"] * density["observed_time_s"]).to_numpy(dtype=np.float64)
        use = np.isfinite(expo) & (expo > 0) & (first["model_unit_count"].to_numpy() > 0) & np.isfinite(counts)

        def evaluate(theta):
            try:
                md = model_density(scene, boxes, pairs, density, rtol=rtol, overrides=dict(zip(names, theta)))
            except InputError:  # e.g. a trial value that makes the model blow up inside the run
                return np.full(int(use.sum()), np.nan)
            return md["model_unit_count"].to_numpy(dtype=np.float64)[use]

        pfit = fit_parameters(evaluate, counts[use], x0, names=names, bounds=[bounds[n] for n in names])
        overrides = {nm: float(v) for nm, v in zip(names, pfit.values[1:])}
    params, tau, res, radii, times_s, int_f = _simulate_observed(scene, boxes, pairs, rtol=rtol, overrides=overrides)
    mtable, usable, per_pair, ann, i1 = _observed_unit_counts(int_f, radii, times_s, boxes, pairs, density, tau)
    result = compare(density, mtable, n_fitted=len(overrides))
    # N_c against strain over the observed region (spots inside the annuli, usable pairs)
    model_strain = np.asarray(res.mean_strain, dtype=np.float64)[i1]
    meas = None if measured_strain is None else np.asarray(measured_strain(usable["t_s"].to_numpy(dtype=np.float64)))
    curves = nc_curves(
        spots, usable, per_pair.sum(axis=1), result.constant, model_strain=model_strain, measured_strain=meas
    )
    mstart = (
        scene.protocol.modulation_start_s if scene.protocol.waveform != "none" and scene.protocol.delta_pa > 0 else None
    )
    slopes = side_by_side_slopes(curves, modulation_start_s=mstart)
    extra = {
        "annulus_mm": float(annulus_mm),
        "window_s": float(window_s),
        "start_s": float(start_s),
        "scene_fitted": overrides,
        "model_params": {k: (v if isinstance(v, str) else float(v)) for k, v in dataclasses.asdict(params).items()},
    }
    return result.with_(fit=pfit, slopes=slopes, curves=curves, extra=extra)


def _scene_value(scene, name: str) -> float:
    sec = FITTABLE[name]
    v = getattr(getattr(scene, sec), name)
    if v is None:
        raise InputError(f"--fit: the scene has no [{sec}] {name} to start from")
    if not v > 0:
        raise InputError(f"--fit: [{sec}] {name} must be > 0 to be fitted, got {v!r}")
    return float(v)
