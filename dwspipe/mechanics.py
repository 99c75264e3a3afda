"""The mechanical log: strain γ(t) aligned to frame times, and N_c against γ.

The log is a CSV with a time column (s) and either a strain column
(dimensionless γ) or a vane-angle column (α, rad); the mean strain is then
``γ = α R0 / (R − R0)`` with R0 = ``r_inner_mm`` and R = ``r_outer_mm`` of
the scene (the paper's definition). Column names come from the arguments or
the scene's ``[mechanics]`` section. The strain is aligned to frame times by
linear interpolation; outside the log's time range it is NaN (never
extrapolated).

:func:`strain_fits` fits straight lines ``N_c = intercept + slope·γ`` by
ordinary least squares separately before (``t_s < modulation_start_s``) and
after (``t_s ≥ modulation_start_s``) the modulation start. Their standard
errors are Poisson errors of a cumulative count (:func:`cumulative_fit`), not
the residual scatter of an ordinary fit, which is far too small for points
that each hold all the counts before them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError
from .scene import Scene

__all__ = ["MECHANICS", "FITS", "read_mechanics", "align_strain", "strain_fits", "cumulative_fit", "linear_fit",
           "curves"]

#: the mechanical log as read
MECHANICS: dict[str, str] = {"t_s": "float64", "strain": "float64"}

#: one row per regime of :func:`strain_fits`
FITS: dict[str, str] = {
    "regime": "object",  # "before" or "after" the modulation start
    "t_from_s": "float64",  # time range of the fitted points
    "t_to_s": "float64",
    "n_points": "int64",
    "slope": "float64",  # dN_c/dγ
    "slope_stderr": "float64",
    "intercept": "float64",
    "intercept_stderr": "float64",
    "slope_normalised": "float64",  # slope * norm (see curves): d(N_c σ0/S)/dγ
    "slope_normalised_stderr": "float64",
}


def read_mechanics(
    path: str | Path | None = None,
    *,
    scene: Scene | None = None,
    time_column: str | None = None,
    strain_column: str | None = None,
    angle_column: str | None = None,
) -> pd.DataFrame:
    """Read a mechanical log CSV into a table ``t_s, strain`` sorted by time.

    Parameters
    ----------
    path : str or Path, optional
        The CSV; default the scene's ``[mechanics] file``.
    scene : Scene, optional
        Supplies the defaults of every other argument (``[mechanics]``) and
        R0, R (``[cell] r_inner_mm, r_outer_mm``) for an angle column.
    time_column : str, optional
        Time column, s (default ``[mechanics] time_column``, i.e. ``t_s``).
    strain_column, angle_column : str, optional
        Exactly one of them: the strain γ, or the vane angle α in rad
        (γ = α R0/(R − R0)). Given as an argument, one replaces the scene's
        choice of the other.

    Raises
    ------
    InputError
        Missing file or column, both or neither of strain and angle, an angle
        without R0 and R, non-numeric values, or times that are not strictly
        increasing.
    """
    m = scene.mechanics if scene is not None else None
    if path is None:
        path = m.file if m is not None else None
    if path is None:
        raise InputError("mechanics: no mechanical log given (--mechanics or [mechanics] file)")
    path = Path(path)
    if not path.is_file():
        raise InputError(f"mechanics {path}: not found")
    if strain_column is None and angle_column is None and m is not None:
        strain_column, angle_column = m.strain_column, m.angle_column
    if time_column is None:
        time_column = m.time_column if m is not None else "t_s"
    if (strain_column is None) == (angle_column is None):
        raise InputError(
            f"mechanics {path}: give exactly one of a strain column and a vane-angle column "
            f"(got strain={strain_column!r}, angle={angle_column!r})"
        )
    try:
        df = pd.read_csv(path, comment="#", skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError) as exc:
        raise InputError(f"mechanics {path}: not a readable CSV ({' '.join(str(exc).split())})") from None
    column = strain_column if strain_column is not None else angle_column
    for c in (time_column, column):
        if c not in df.columns:
            raise InputError(f"mechanics {path}: no column {c!r} (columns: {', '.join(map(str, df.columns))})")
    t = pd.to_numeric(df[time_column], errors="coerce").to_numpy(np.float64)
    v = pd.to_numeric(df[column], errors="coerce").to_numpy(np.float64)
    bad = np.isnan(t) & df[time_column].notna().to_numpy()
    bad |= np.isnan(v) & df[column].notna().to_numpy()
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"mechanics {path}: non-numeric value in row {row + 2} (columns {time_column!r}, {column!r})")
    keep = np.isfinite(t) & np.isfinite(v)
    t, v = t[keep], v[keep]
    if len(t) < 2:
        raise InputError(f"mechanics {path}: fewer than two rows with a time and a value")
    if np.any(np.diff(t) <= 0):
        row = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise InputError(f"mechanics {path}: column {time_column!r} must be strictly increasing (row {row + 2})")
    if angle_column is not None:
        r0 = scene.cell.r_inner_mm if scene is not None else None
        r1 = scene.cell.r_outer_mm if scene is not None else None
        if r0 is None or r1 is None:
            raise InputError(
                f"mechanics {path}: a vane-angle column needs r_inner_mm and r_outer_mm in the scene "
                "(γ = α R0/(R − R0))"
            )
        v = v * r0 / (r1 - r0)
    out = pd.DataFrame({"t_s": t, "strain": v})
    out.attrs["dwspipe"] = {"mechanics": str(path), "time_column": time_column, "strain_column": strain_column,
                            "angle_column": angle_column}
    return out


def align_strain(log: pd.DataFrame, times_s) -> np.ndarray:
    """Strain at ``times_s`` by linear interpolation of ``log`` (``t_s``, ``strain``);
    NaN outside the log's time range (no extrapolation)."""
    t = log["t_s"].to_numpy(np.float64)
    g = log["strain"].to_numpy(np.float64)
    return np.interp(np.asarray(times_s, dtype=np.float64), t, g, left=np.nan, right=np.nan)


def linear_fit(x, y) -> tuple[float, float, float, float]:
    """OLS ``y = intercept + slope·x``: ``(slope, slope_stderr, intercept, intercept_stderr)``.

    NaN where undefined: fewer than 2 points (or all x equal) for the
    coefficients, fewer than 3 for the standard errors.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = len(x)
    nan = (math.nan,) * 4
    if n < 2:
        return nan
    xm, ym = x.mean(), y.mean()
    sxx = float(np.sum((x - xm) ** 2))
    if not sxx > 0:
        return nan
    slope = float(np.sum((x - xm) * (y - ym)) / sxx)
    intercept = float(ym - slope * xm)
    if n < 3:
        return slope, math.nan, intercept, math.nan
    s2 = float(np.sum((y - intercept - slope * x) ** 2)) / (n - 2)
    se_slope = math.sqrt(s2 / sxx)
    se_int = math.sqrt(s2 * (1.0 / n + xm * xm / sxx))
    return slope, se_slope, intercept, se_int


def cumulative_fit(x, n) -> tuple[float, float, float, float]:
    """Least-squares line through a cumulative count, with Poisson standard errors.

    The coefficients are those of :func:`linear_fit` (``n = intercept +
    slope·x`` by ordinary least squares). The standard errors are not
    :func:`linear_fit`'s: the points of a cumulative count are not independent
    (each one holds all the counts of the points before it), so the scatter
    about the line says little about how well the slope is known: on 2000
    simulated Poisson sequences of 120 points the residual-based errors gave
    z-scores spread 15 times too wide (these give 1.00). Here the counts between consecutive points, ``Δn_k``, are taken as
    independent Poisson variables (variance ``Δn_k``, whatever the rate's
    history) and the first point's count ``n_0`` as one more (variance
    ``n_0``). The least-squares slope is linear in the points,
    ``Σ_i w_i n_i`` with ``w_i = (x_i - x̄) / Σ (x_j - x̄)²``, so it is
    ``Σ_k c_k Δn_k`` with ``c_k = Σ_{i≥k} w_i`` (the ``w_i`` sum to 0, so
    ``n_0`` drops out) and its variance is exactly ``Σ_k c_k² Δn_k``;
    likewise for the intercept with the weights ``1/m - x̄ w_i`` (which sum
    to 1, so ``n_0`` stays in).

    Parameters
    ----------
    x : array_like
        The abscissae (e.g. strain), in the order the counts accumulated.
    n : array_like
        The cumulative counts at those points.

    Returns
    -------
    slope, slope_stderr, intercept, intercept_stderr : float
        NaN where undefined (fewer than 2 points, or all ``x`` equal).
    """
    x = np.asarray(x, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    m = len(x)
    if m < 2:
        return (math.nan,) * 4
    xc = x - x.mean()
    sxx = float(np.sum(xc * xc))
    if not sxx > 0:
        return (math.nan,) * 4
    w = xc / sxx  # slope = w . n
    v = 1.0 / m - x.mean() * w  # intercept = v . n
    slope, intercept = float(w @ n), float(v @ n)
    # c_k = sum_{i >= k} w_i for the increments k = 1..m-1 (n_i - n_{i-1})
    c = np.cumsum(w[::-1])[::-1][1:]
    d = np.cumsum(v[::-1])[::-1][1:]
    dn = np.clip(np.diff(n), 0.0, None)  # counts never decrease; a negative step has no variance
    n0 = max(float(n[0]), 0.0)
    se_slope = math.sqrt(float(np.sum(c * c * dn)))
    se_int = math.sqrt(n0 + float(np.sum(d * d * dn)))
    return slope, se_slope, intercept, se_int


def strain_fits(
    times_s, strain, n_c, *, modulation_start_s: float, usable=None, norm: float = 1.0
) -> pd.DataFrame:
    """Straight-line fits of N_c against γ before and after the modulation start.

    Parameters
    ----------
    times_s, strain, n_c : array_like
        One value per pair: its time, the aligned strain (NaN = not in the log)
        and the cumulative count.
    modulation_start_s : float
        Points with ``t < modulation_start_s`` form the "before" fit, the others
        the "after" fit.
    usable : array_like of bool, optional
        Points to use (default all); NaN strains are always left out.
    norm : float
        Factor giving ``slope_normalised = norm · slope`` (``σ0/S`` in :func:`curves`).

    Returns
    -------
    DataFrame
        Two rows (``regime`` "before", "after"), columns :data:`FITS`; NaN
        slopes where a regime has fewer than two points.
    """
    from .schema import conform

    t = np.asarray(times_s, dtype=np.float64)
    g = np.asarray(strain, dtype=np.float64)
    n = np.asarray(n_c, dtype=np.float64)
    ok = np.isfinite(g) & np.isfinite(n)
    if usable is not None:
        ok &= np.asarray(usable, dtype=bool)
    rows = []
    for regime, sel in (("before", t < modulation_start_s), ("after", t >= modulation_start_s)):
        s = ok & sel
        slope, se, icpt, se_i = cumulative_fit(g[s], n[s])
        rows.append(
            {
                "regime": regime,
                "t_from_s": float(t[s].min()) if s.any() else math.nan,
                "t_to_s": float(t[s].max()) if s.any() else math.nan,
                "n_points": int(s.sum()),
                "slope": slope,
                "slope_stderr": se,
                "intercept": icpt,
                "intercept_stderr": se_i,
                "slope_normalised": slope * norm,
                "slope_normalised_stderr": se * norm,
            }
        )
    return conform(pd.DataFrame(rows), FITS)


def curves(
    spots: pd.DataFrame,
    pairs: pd.DataFrame,
    scene: Scene | None = None,
    *,
    log: pd.DataFrame | None = None,
    boxes: pd.DataFrame | None = None,
    modulation_start_s: float | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """N_c(t), γ(t) and the fits of N_c against γ (figures 2b–d and 3a).

    Parameters
    ----------
    spots, pairs, boxes, scene
        As for :func:`dwspipe.density.cumulative_counts` (the scene defaults to
        the tables' provenance).
    log : DataFrame, optional
        The mechanical log (:func:`read_mechanics`); without it the strain is
        NaN and the fits are NaN.
    modulation_start_s : float, optional
        Default the scene's ``[protocol] modulation_start_s``.

    Returns
    -------
    curve : DataFrame
        :data:`dwspipe.density.CUMULATIVE` plus ``strain`` (aligned to each
        pair's t_s, NaN outside the log) and ``n_c_normalised = n_c · norm``.
    fits : DataFrame
        :func:`strain_fits` of ``n_c`` against ``strain`` over usable pairs.
    info : dict
        ``norm`` = σ0/S (σ0 = ``[protocol] sigma0_pa``, S = the exposure-weighted
        mean observed area of the usable pairs, mm²; a missing factor is 1),
        ``area_mm2`` (S), ``sigma0_pa``, ``modulation_start_s`` and ``ylabel``,
        the axis label of ``n_c_normalised``.
    """
    from .density import cumulative_counts, scene_of

    scene = scene_of(scene, spots, pairs)
    curve = cumulative_counts(spots, pairs, scene, boxes=boxes)
    t = curve["t_s"].to_numpy(np.float64)
    curve["strain"] = align_strain(log, t) if log is not None else np.full(len(t), np.nan)
    usable = curve["usable"].to_numpy(bool)
    area = curve["observed_area_mm2"].to_numpy(np.float64)
    dt = curve["dt_s"].to_numpy(np.float64)
    S = math.nan
    if usable.any() and np.all(np.isfinite(area[usable])):
        S = float(np.sum(dt[usable] * area[usable]) / np.sum(dt[usable]))
    sigma0 = scene.protocol.sigma0_pa if scene is not None else None
    norm = 1.0
    if sigma0 is not None and math.isfinite(S) and S > 0:
        norm, ylabel = sigma0 / S, "$N_c\\,\\sigma_0/S$ (Pa mm$^{-2}$)"
    elif math.isfinite(S) and S > 0:
        norm, ylabel = 1.0 / S, "$N_c/S$ (mm$^{-2}$)"
    elif sigma0 is not None:
        norm, ylabel = sigma0, "$N_c\\,\\sigma_0$ (Pa)"
    else:
        ylabel = "$N_c$ (spots)"
    curve["n_c_normalised"] = curve["n_c"].to_numpy(np.float64) * norm
    if modulation_start_s is None:
        modulation_start_s = scene.protocol.modulation_start_s if scene is not None else 0.0
    fits = strain_fits(
        t, curve["strain"], curve["n_c"], modulation_start_s=modulation_start_s, usable=usable, norm=norm
    )
    info = {
        "norm": norm,
        "area_mm2": S,
        "sigma0_pa": sigma0,
        "modulation_start_s": float(modulation_start_s),
        "ylabel": ylabel,
    }
    return curve, fits, info
