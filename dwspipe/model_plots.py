"""Plots of the fluidity model (figures 2e-f, 3b and 4a-b of the paper).

Every function takes ``ax=None`` (a new figure is made when None) and returns
the axes; none calls ``plt.show()``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "plot_fluidity_profiles",
    "plot_creep",
    "plot_nc_vs_strain",
    "plot_predicted_density",
    "plot_model_overview",
]


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    return ax


def plot_fluidity_profiles(result, *, times=None, ax=None, logy: bool = True):
    """f(r) at several times (figure 4a-b).

    Parameters
    ----------
    result : dwspipe.model.ModelResult
    times : array_like, optional
        Times to draw (the nearest simulated ones); default: up to 6 spread
        logarithmically over the simulated times (t > 0).
    ax : matplotlib.axes.Axes, optional
    logy : bool
        Logarithmic fluidity axis.

    Returns
    -------
    matplotlib.axes.Axes
    """
    ax = _axes(ax)
    t = result.times
    if times is None:
        positive = np.flatnonzero(t > 0)
        if positive.size == 0:
            idx = np.array([0])
        else:
            wanted = np.geomspace(t[positive[0]], t[-1], min(6, positive.size))
            idx = np.unique([positive[np.argmin(np.abs(np.log(t[positive]) - np.log(w)))] for w in wanted])
    else:
        idx = np.unique([int(np.argmin(np.abs(t - w))) for w in np.atleast_1d(times)])
    order = np.argsort(result.radii)
    r = result.radii[order]
    for i in idx:
        f = result.f[i, order]
        ax.plot(r, np.where(np.isfinite(f), f, np.nan), label=f"t = {t[i]:.3g}")
    ax.set_xlabel("r")
    ax.set_ylabel("fluidity f")
    if logy:
        ax.set_yscale("log")
    ax.legend(fontsize="small")
    return ax


def plot_creep(result, *, quantity: str = "mean_strain", ax=None, label: str | None = None, logx: bool = False, **kwargs):
    """N_c(t) or the mean strain against time (figure 2e-f).

    ``quantity`` is ``"Nc"``, ``"mean_strain"`` or ``"alpha"``.
    """
    if quantity not in ("Nc", "mean_strain", "alpha"):
        from .errors import InputError

        raise InputError(f"quantity must be 'Nc', 'mean_strain' or 'alpha', got {quantity!r}")
    ax = _axes(ax)
    y = getattr(result, quantity)
    t = result.times
    keep = t > 0 if logx else np.ones(t.size, bool)
    ax.plot(t[keep], y[keep], label=label, **kwargs)
    ax.set_xlabel("time (dimensionless)")
    ax.set_ylabel({"Nc": "N_c (arb. units)", "mean_strain": "mean strain", "alpha": "vane angle"}[quantity])
    if logx:
        ax.set_xscale("log")
    if label is not None:
        ax.legend(fontsize="small")
    return ax


def plot_nc_vs_strain(result, *, ax=None, label: str | None = None, **kwargs):
    """The cumulated count N_c against the mean strain (figure 3b)."""
    ax = _axes(ax)
    ax.plot(result.mean_strain, result.Nc, label=label, **kwargs)
    ax.set_xlabel("mean strain")
    ax.set_ylabel("N_c (arb. units)")
    if label is not None:
        ax.legend(fontsize="small")
    return ax


def plot_predicted_density(density, *, ax=None, max_windows: int = 8):
    """Density per annulus, one line per time window (table of :func:`predicted_density`)."""
    ax = _axes(ax)
    windows = density[["t_start_s", "t_end_s"]].drop_duplicates().to_numpy()
    if len(windows) > max_windows:
        windows = windows[np.unique(np.linspace(0, len(windows) - 1, max_windows).round().astype(int))]
    for t0, t1 in windows:
        part = density[(density.t_start_s == t0) & (density.t_end_s == t1)]
        centre = 0.5 * (part.r_min_mm.to_numpy() + part.r_max_mm.to_numpy())
        ax.plot(centre, part.density_per_mm2_s.to_numpy(), marker="o", ms=3, label=f"{t0:.4g}-{t1:.4g} s")
    ax.set_xlabel("annulus centre r (mm)")
    ax.set_ylabel("predicted density (arb. units / mm^2 s)")
    ax.set_yscale("log")
    ax.legend(fontsize="x-small")
    return ax


def plot_model_overview(result, *, reference=None, density=None, axes=None):
    """The model's figure: profiles, N_c(t), mean strain(t), N_c vs strain, density,
    and the reference run's profiles.

    Parameters
    ----------
    result : ModelResult
        The run to show (its ``radii`` should span the cell for the profiles).
    reference : ModelResult, optional
        A second run drawn dashed (e.g. the same parameters without modulation).
    density : pandas.DataFrame, optional
        Predicted density table (adds a panel).
    axes : array of 5 or 6 Axes, optional

    Returns
    -------
    numpy.ndarray of matplotlib.axes.Axes
    """
    if axes is None:
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(2, 3, figsize=(14, 8), layout="constrained")
    axes = np.asarray(axes).ravel()
    plot_fluidity_profiles(result, ax=axes[0])
    axes[0].set_title("f(r) at several times")
    main_label = result.params.waveform if result.params.modulated else "no modulation"
    for k, quantity in ((1, "Nc"), (2, "mean_strain")):
        plot_creep(result, quantity=quantity, ax=axes[k], label=main_label)
        if reference is not None:
            plot_creep(reference, quantity=quantity, ax=axes[k], label="no modulation", ls="--")
    axes[1].set_title("cumulated hot spots N_c(t)")
    axes[2].set_title("mean strain")
    plot_nc_vs_strain(result, ax=axes[3], label=main_label)
    if reference is not None:
        plot_nc_vs_strain(reference, ax=axes[3], label="no modulation", ls="--")
    axes[3].set_title("N_c against mean strain")
    if density is not None and axes.size > 4:
        plot_predicted_density(density, ax=axes[4])
        axes[4].set_title("predicted density per annulus and window")
        used = 5
    else:
        used = 4
    if reference is not None and axes.size > used:
        plot_fluidity_profiles(reference, ax=axes[used])
        axes[used].set_title("f(r), no modulation")
        used += 1
    for ax in axes[used:]:
        ax.set_visible(False)
    return axes
