"""Plots of the measurement–model comparison.

Every function takes ``ax=None`` (a new figure is made when None), returns
the axes, and never calls ``plt.show()``. Densities are in spots per mm² per
s, radii in mm, residuals in standard errors.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError

__all__ = [
    "plot_window",
    "plot_profiles",
    "plot_residuals",
    "plot_nc_strain",
    "compare_figure",
    "nc_figure",
    "save_compare_plots",
    "nc_plot_path",
]


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(6, 4))
    return ax


def _windows(table: pd.DataFrame) -> pd.DataFrame:
    return table[["t_start_s", "t_end_s"]].drop_duplicates().sort_values("t_start_s").reset_index(drop=True)


def _centre(t: pd.DataFrame) -> np.ndarray:
    return 0.5 * (t["r_min_mm"].to_numpy(dtype=np.float64) + t["r_max_mm"].to_numpy(dtype=np.float64))


def _window_rows(table: pd.DataFrame, t_start_s: float) -> pd.DataFrame:
    sel = np.isclose(table["t_start_s"].to_numpy(dtype=np.float64), t_start_s, rtol=1e-12, atol=1e-9)
    if not sel.any():
        raise InputError(f"plot: no window starting at t = {t_start_s:g} s")
    return table[sel].sort_values("r_min_mm")


def plot_window(table: pd.DataFrame, t_start_s: float, *, ax=None, color=None, label: str | None = None):
    """Measured density (error bars) and the model (line, ±1 model standard error band) against r
    for the window starting at ``t_start_s``.

    Parameters
    ----------
    table : DataFrame
        ``CompareResult.table``.
    t_start_s : float
        Start of the window to draw.
    ax : matplotlib Axes, optional
    color : optional
        Colour of both the measured points and the model line.
    label : str, optional
        Legend label of the measured points (default: the window's time range).

    Returns
    -------
    matplotlib Axes
        Its first line (``ax.lines[0]``) is the model curve; the error bars are
        ``ax.containers[-1]``.
    """
    ax = _axes(ax)
    w = _window_rows(table, t_start_s)
    obs = w[w["observed_area_mm2"].to_numpy(dtype=np.float64) > 0]
    r = _centre(obs)
    t0, t1 = float(w["t_start_s"].iloc[0]), float(w["t_end_s"].iloc[0])
    label = label or f"{t0:g}–{t1:g} s"
    (line,) = ax.plot(r, obs["model_density_per_mm2_s"], "-", color=color, label=f"model {label}")
    color = line.get_color()
    lo = obs["model_density_per_mm2_s"] - obs["model_stderr"]
    hi = obs["model_density_per_mm2_s"] + obs["model_stderr"]
    ax.fill_between(r, lo, hi, color=color, alpha=0.15, linewidth=0)
    ax.errorbar(
        r,
        obs["density_per_mm2_s"],
        yerr=obs["stderr"],
        xerr=0.5 * (obs["r_max_mm"] - obs["r_min_mm"]),
        fmt="o",
        color=color,
        ms=4,
        capsize=2,
        label=f"measured {label}",
    )
    ax.set_xlabel("r (mm)")
    ax.set_ylabel("hot-spot density (mm$^{-2}$ s$^{-1}$)")
    return ax


def plot_profiles(table: pd.DataFrame, *, ax=None):
    """Every window on one axes: measured (error bars) and model (lines) against r."""
    import matplotlib

    ax = _axes(ax)
    wins = _windows(table)
    cmap = matplotlib.colormaps["viridis"]
    for k, row in wins.iterrows():
        plot_window(table, row.t_start_s, ax=ax, color=cmap(k / max(len(wins) - 1, 1)))
    ax.legend(fontsize="x-small", ncol=2)
    return ax


def plot_residuals(table: pd.DataFrame, *, ax=None):
    """Residuals ``(n − mu)/sqrt(mu)`` of the used bins against r, one series per window.

    The ±2 standard-error band is shaded. The series appear in ``ax.lines``
    in window order.
    """
    import matplotlib

    ax = _axes(ax)
    wins = _windows(table)
    cmap = matplotlib.colormaps["viridis"]
    ax.axhspan(-2, 2, color="0.9", zorder=0)
    ax.axhline(0, color="0.5", lw=0.8, zorder=0)
    for k, row in wins.iterrows():
        w = _window_rows(table, row.t_start_s)
        w = w[w["used"].astype(bool)]
        ax.plot(
            _centre(w),
            w["residual_se"],
            "o-",
            ms=4,
            color=cmap(k / max(len(wins) - 1, 1)),
            label=f"{row.t_start_s:g}–{row.t_end_s:g} s",
        )
    ax.set_xlabel("r (mm)")
    ax.set_ylabel("residual (standard errors)")
    if len(wins) > 1:
        ax.legend(fontsize="xx-small", ncol=2)
    return ax


def plot_nc_strain(curves: pd.DataFrame, slopes: pd.DataFrame | None = None, *, ax=None):
    """Cumulative hot-spot count against strain, measured and modelled (figure 3 of the paper).

    The measured count is drawn against the measured strain when the
    mechanics log gave one, otherwise against the model's strain (the label
    says which). ``ax.lines[0]`` is the measured curve, ``ax.lines[1]`` the model.
    """
    ax = _axes(ax)
    sm = curves["strain_measured"].to_numpy(dtype=np.float64)
    has_meas = bool(np.isfinite(sm).any())
    x_meas = sm if has_meas else curves["strain_model"].to_numpy(dtype=np.float64)
    ax.plot(
        x_meas, curves["nc_measured"], ".", ms=3, label="measured" + ("" if has_meas else " (against model strain)")
    )
    ax.plot(curves["strain_model"], curves["nc_model"], "-", label="model (fitted C)")
    if slopes is not None and len(slopes):
        text = []
        for r in slopes.itertuples(index=False):
            if math.isfinite(getattr(r, "slope_measured", np.nan)) or math.isfinite(getattr(r, "slope_model", np.nan)):
                meas = (
                    f"{r.slope_measured:.4g} ± {r.stderr_measured:.2g}"
                    if math.isfinite(r.slope_measured)
                    else "n/a (no strain log)"
                )
                text.append(f"dN$_c$/dγ̄ {r.regime}: measured {meas}, model {r.slope_model:.4g}")
        if text:
            ax.text(0.02, 0.98, "\n".join(text), transform=ax.transAxes, va="top", fontsize="x-small")
    ax.set_xlabel("mean strain γ̄")
    ax.set_ylabel("cumulative hot spots N$_c$")
    ax.legend(fontsize="small", loc="lower right")
    return ax


def compare_figure(result, *, max_panels: int = 12):
    """One panel per window (measured and model against r) and a residual panel.

    Returns the matplotlib Figure.
    """
    import matplotlib.pyplot as plt

    table = result.table
    wins = _windows(table)
    if len(wins) > max_panels:  # keep a readable grid: evenly spaced windows
        wins = wins.iloc[np.unique(np.linspace(0, len(wins) - 1, max_panels).round().astype(int))]
    n = len(wins) + 1
    ncol = min(3, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow), squeeze=False)
    flat = axes.ravel()
    for ax, row in zip(flat, wins.itertuples(index=False)):
        plot_window(table, row.t_start_s, ax=ax)
        ax.set_title(f"t = {row.t_start_s:g}–{row.t_end_s:g} s", fontsize="small")
    plot_residuals(table, ax=flat[len(wins)])
    flat[len(wins)].set_title(
        f"χ²/dof = {result.chi2:.1f}/{result.dof} (p = {result.p_value:.2g}), C = "
        f"{result.constant:.4g} ± {result.constant_stderr:.2g}",
        fontsize="small",
    )
    for ax in flat[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    return fig


def nc_figure(result):
    """N_c against strain, measured and modelled; returns the Figure (None without curves)."""
    import matplotlib.pyplot as plt

    if result.curves is None:
        return None
    fig, ax = plt.subplots(figsize=(6, 4.5))
    plot_nc_strain(result.curves, result.slopes, ax=ax)
    fig.tight_layout()
    return fig


def nc_plot_path(path: str | Path) -> Path:
    """``compare.png`` -> ``compare.nc.png`` (the N_c-against-strain figure)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.nc{path.suffix}")


def save_compare_plots(result, path: str | Path, *, dpi: int = 110) -> list[Path]:
    """Write the comparison figure to ``path`` and N_c against strain to :func:`nc_plot_path`.

    Both are written atomically; the format follows the extension (PNG, SVG, PDF).
    """
    import matplotlib.pyplot as plt

    from .io import atomic_path

    written = []
    for fig, p in ((compare_figure(result), Path(path)), (nc_figure(result), nc_plot_path(path))):
        if fig is None:
            continue
        try:
            with atomic_path(p) as tmp:
                fig.savefig(tmp, dpi=dpi)
        finally:
            plt.close(fig)
        written.append(p)
    return written
