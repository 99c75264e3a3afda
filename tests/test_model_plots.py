"""Plots of the model: return the axes they drew on."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dwspipe.errors import InputError  # noqa: E402
from dwspipe.model import ModelParams, predicted_density, simulate  # noqa: E402
from dwspipe.model_plots import (  # noqa: E402
    plot_creep,
    plot_fluidity_profiles,
    plot_model_overview,
    plot_nc_vs_strain,
    plot_predicted_density,
)

P = ModelParams(a=1.0, s0=0.8, delta=0.005, f_sigma=0.2, f0=1.0, r_inner=12.7, r_outer=50.0)


@pytest.fixture(scope="module")
def result():
    return simulate(P, times=np.linspace(0, 2000, 21), radii=np.linspace(12.7, 50, 7), n_radial=8)


def test_each_plot_returns_the_given_axes(result):
    fig, axes = plt.subplots(1, 4)
    try:
        assert plot_fluidity_profiles(result, ax=axes[0]) is axes[0]
        assert len(axes[0].lines) == 6
        assert plot_fluidity_profiles(result, times=[100, 2000], ax=axes[0]) is axes[0]
        assert plot_creep(result, quantity="Nc", ax=axes[1]) is axes[1]
        assert np.array_equal(axes[1].lines[0].get_ydata(), result.Nc)
        assert plot_nc_vs_strain(result, ax=axes[2], label="x") is axes[2]
        dens = predicted_density(P, r_edges=[12.7, 20, 30, 50], t_edges=[0, 500, 2000], time_scale_s=1.0)
        assert plot_predicted_density(dens, ax=axes[3]) is axes[3]
        assert len(axes[3].lines) == 2
    finally:
        plt.close(fig)


def test_new_axes_and_overview(result):
    ax = plot_creep(result)
    plt.close(ax.figure)
    axes = plot_model_overview(result, reference=result)
    assert axes.size == 6 and axes[4].get_title() == "f(r), no modulation" and not axes[5].get_visible()
    plt.close(axes[0].figure)
    with pytest.raises(InputError, match="quantity"):
        plot_creep(result, quantity="speed")
