"""The paper's figures, drawn with matplotlib.

Every function takes ``ax=None`` (a new figure when None), draws on it,
returns the axes and never calls ``plt.show()``; axes carry units.
:func:`save_figure` writes a figure atomically, in the format named by the
file's extension (``.png`` by default, ``.svg``, ``.pdf``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError

__all__ = [
    "FORMATS",
    "check_plot_path",
    "save_figure",
    "plot_radial_density",
    "plot_curves",
    "plot_nc_vs_strain",
    "plot_gi_map",
]

#: extension -> matplotlib format
FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}


def _new_axes(ax, figsize=(6.4, 4.8)):
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    # a bare Figure (no pyplot state): nothing global is created or shown
    fig = Figure(figsize=figsize, dpi=100, layout="constrained")
    return fig.add_subplot(1, 1, 1)


def check_plot_path(path: str | Path) -> Path:
    """Validate a plot path before any work: known extension, writable folder."""
    from .io import check_writable

    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise InputError(f"plot {path}: unknown format {path.suffix!r} (expected one of {', '.join(FORMATS)})")
    return check_writable(path, what="plot")


def save_figure(fig, path: str | Path, *, dpi: float | None = None) -> Path:
    """Save ``fig`` atomically to ``path`` (format from the extension: png, svg, pdf)."""
    from .io import atomic_path

    path = check_plot_path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=FORMATS[path.suffix.lower()], dpi=dpi)
    return path


def plot_radial_density(density: pd.DataFrame, *, ax=None, windows=None):
    """Radial density profiles, one curve with error bars per time window (fig. 4c–d).

    Parameters
    ----------
    density : DataFrame
        The table of :func:`dwspipe.density.radial_density`.
    ax : matplotlib Axes, optional
    windows : sequence of int, optional
        Window indices to draw (default all).

    Returns
    -------
    Axes
        Each window is one errorbar container (x = annulus centre in mm, y =
        ``density_per_mm2_s``, yerr = ``stderr``), labelled with its time range;
        annuli not observed (NaN) are gaps.
    """
    need = ("window", "r_min_mm", "r_max_mm", "t_start_s", "t_end_s", "density_per_mm2_s", "stderr")
    missing = [c for c in need if c not in density.columns]
    if missing:
        raise InputError(f"density: missing column(s) {', '.join(missing)}")
    ax = _new_axes(ax)
    sel = sorted(density["window"].unique()) if windows is None else list(windows)
    cmap = _cmap("viridis")
    for n, w in enumerate(sel):
        d = density[density["window"] == w].sort_values("r_min_mm")
        r = 0.5 * (d["r_min_mm"].to_numpy() + d["r_max_mm"].to_numpy())
        t0, t1 = float(d["t_start_s"].iloc[0]), float(d["t_end_s"].iloc[0])
        colour = cmap(n / max(len(sel) - 1, 1))
        ax.errorbar(
            r,
            d["density_per_mm2_s"].to_numpy(),
            yerr=d["stderr"].to_numpy(),
            marker="o",
            ms=4,
            capsize=3,
            color=colour,
            label=f"{t0:g}–{t1:g} s",
        )
    ax.set_xlabel("r (mm)")
    ax.set_ylabel("hot-spot density (mm$^{-2}$ s$^{-1}$)")
    ax.set_ylim(bottom=0)
    if sel:
        ax.legend(title="window", fontsize="small")
    return ax


def _cmap(name):
    import matplotlib

    return matplotlib.colormaps[name]


def plot_curves(curve: pd.DataFrame, *, ax=None, modulation_start_s: float | None = None):
    """N_c(t) (red, left axis) and γ(t) (blue, right axis) on twin axes (fig. 2b–d).

    Parameters
    ----------
    curve : DataFrame
        ``t_s``, ``n_c`` and optionally ``strain`` (from :func:`dwspipe.mechanics.curves`).
    ax : matplotlib Axes, optional
    modulation_start_s : float, optional
        Shade the time from the modulation start on (the paper's grey strip).

    Returns
    -------
    (Axes, Axes or None)
        The N_c axes and the twin strain axes (None without a strain column or
        when the strain is all NaN).
    """
    for c in ("t_s", "n_c"):
        if c not in curve.columns:
            raise InputError(f"curves: missing column {c}")
    ax = _new_axes(ax)
    t = curve["t_s"].to_numpy(np.float64)
    ax.plot(t, curve["n_c"].to_numpy(np.float64), color="tab:red", label="$N_c$")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("$N_c$ (spots)", color="tab:red")
    ax.tick_params(axis="y", colors="tab:red")
    if modulation_start_s is not None and len(t) and modulation_start_s < t.max():
        ax.axvspan(max(modulation_start_s, t.min()), t.max(), color="0.85", zorder=0, label="modulation")
    ax2 = None
    if "strain" in curve.columns and np.isfinite(curve["strain"].to_numpy(np.float64)).any():
        ax2 = ax.twinx()
        ax2.plot(t, curve["strain"].to_numpy(np.float64), color="tab:blue", label="$\\gamma$")
        ax2.set_ylabel("$\\gamma$ (mean strain, dimensionless)", color="tab:blue")
        ax2.tick_params(axis="y", colors="tab:blue")
    return ax, ax2


def plot_nc_vs_strain(curve: pd.DataFrame, fits: pd.DataFrame | None = None, *, ax=None, ylabel=None):
    """Normalised N_c against γ with the fitted lines of each regime (fig. 3a).

    Parameters
    ----------
    curve : DataFrame
        ``strain`` and ``n_c_normalised`` (from :func:`dwspipe.mechanics.curves`),
        ``t_s`` and optionally ``usable``.
    fits : DataFrame, optional
        :func:`dwspipe.mechanics.strain_fits` rows; each drawn as a dashed line
        over its regime's strain range, with slopes in the legend.
    ax : matplotlib Axes, optional
    ylabel : str, optional
        Label of the normalised count (default ``N_c σ0/S``).

    Returns
    -------
    Axes
    """
    for c in ("strain", "n_c_normalised", "t_s"):
        if c not in curve.columns:
            raise InputError(f"curves: missing column {c}")
    ax = _new_axes(ax)
    g = curve["strain"].to_numpy(np.float64)
    y = curve["n_c_normalised"].to_numpy(np.float64)
    usable = curve["usable"].to_numpy(bool) if "usable" in curve.columns else np.ones(len(g), bool)
    t = curve["t_s"].to_numpy(np.float64)
    ok = usable & np.isfinite(g)
    ax.plot(g[ok], y[ok], ".", color="tab:green", ms=3, label="data")
    if fits is not None:
        colours = {"before": "tab:orange", "after": "tab:purple"}
        for _, f in fits.iterrows():
            if not np.isfinite(f["slope"]):
                continue
            s = ok & (t >= f["t_from_s"]) & (t <= f["t_to_s"])
            if not s.any():
                continue
            gg = np.array([g[s].min(), g[s].max()])
            norm = f["slope_normalised"] / f["slope"] if f["slope"] != 0 else 1.0
            yy = norm * (f["intercept"] + f["slope"] * gg)
            err = f["slope_normalised_stderr"]
            ax.plot(
                gg, yy, "--", color=colours.get(f["regime"], "k"),
                label=f"{f['regime']}: slope {f['slope_normalised']:.4g} ± {err:.2g}",
            )
    ax.set_xlabel("$\\gamma$ (mean strain, dimensionless)")
    ax.set_ylabel(ylabel or "$N_c\\,\\sigma_0/S$ (Pa mm$^{-2}$)")
    ax.legend(fontsize="small")
    return ax


def plot_gi_map(
    gI: np.ndarray,
    *,
    labels: np.ndarray | None = None,
    analysed: np.ndarray | None = None,
    box_px: int = 1,
    ax=None,
    vmin: float = 0.0,
    vmax: float = 1.0,
):
    """g_I map of one pair, hot spots outlined, non-analysed region shaded (fig. 2a).

    Parameters
    ----------
    gI : ndarray (ny, nx)
        The g_I map (NaN = undefined / not computed).
    labels : ndarray (ny, nx) of int, optional
        Label image of the kept hot spots (0 = none): outlined in red.
    analysed : ndarray (ny, nx) of bool, optional
        The analysed boxes: the others are shaded (hatched grey).
    box_px : int
        Box side, pixels: axes are in full-frame pixels (x = column, y = row).
    ax : matplotlib Axes, optional
    vmin, vmax : float
        Grey scale range of g_I (black = decorrelated, white = 1).

    Returns
    -------
    Axes
        The first image is the g_I map itself (``ax.images[0].get_array()``).
    """
    gI = np.asarray(gI, dtype=np.float64)
    if gI.ndim != 2:
        raise InputError(f"gI: expected a 2-D map, got shape {gI.shape}")
    ny, nx = gI.shape
    ax = _new_axes(ax, figsize=(6.4, 6.4 * ny / max(nx, 1) if nx else 6.4))
    extent = (0, nx * box_px, ny * box_px, 0)
    im = ax.imshow(gI, cmap="gray", vmin=vmin, vmax=vmax, extent=extent, interpolation="nearest")
    ax.figure.colorbar(im, ax=ax, label="$g_I$ (dimensionless)", shrink=0.8)
    if analysed is not None:
        analysed = np.asarray(analysed, dtype=bool)
        if analysed.shape != gI.shape:
            raise InputError(f"analysed: shape {analysed.shape} does not match the map {gI.shape}")
        shade = np.where(analysed, np.nan, 1.0)
        ax.imshow(shade, cmap="Blues", vmin=0, vmax=2, alpha=0.6, extent=extent, interpolation="nearest")
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != gI.shape:
            raise InputError(f"labels: shape {labels.shape} does not match the map {gI.shape}")
        if (labels > 0).any():
            # contour of each spot on the box grid (upsampled so outlines follow box edges)
            up = np.kron((labels > 0).astype(float), np.ones((4, 4)))
            yy = (np.arange(up.shape[0]) + 0.5) * box_px / 4
            xx = (np.arange(up.shape[1]) + 0.5) * box_px / 4
            ax.contour(xx, yy, up, levels=[0.5], colors="red", linewidths=1.2)
    ax.set_xlim(0, nx * box_px)
    ax.set_ylim(ny * box_px, 0)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")
    return ax
