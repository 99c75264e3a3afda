"""Comparison plots: valid images, and the plotted data equal the table's."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dwspipe import compare_plots as cp
from dwspipe.comparison import compare, side_by_side_slopes

from test_compare import density_table, model_table


@pytest.fixture
def result():
    rng = np.random.default_rng(5)
    r_edges, t_edges = np.array([2.0, 4.0, 6.0, 7.0]), np.array([0.0, 100.0, 200.0])
    m = np.array([30.0, 20.0, 15.0, 10.0, 8.0, 6.0])
    d = density_table(rng.poisson(m), np.full(6, 50.0), r_edges=r_edges, t_edges=t_edges)
    res = compare(d, model_table(d, m))
    t = np.linspace(10, 200, 20)
    g = 0.001 * t
    curves = pd.DataFrame(
        {
            "frame": np.arange(20),
            "t_s": t,
            "nc_measured": np.round(300 * g),
            "nc_model": 300 * g,
            "strain_model": g,
            "strain_measured": g,
        }
    )
    return res.with_(curves=curves, slopes=side_by_side_slopes(curves, modulation_start_s=100.0))


def test_plot_window_data(result):
    ax = cp.plot_window(result.table, 100.0)
    w = result.table[result.table.t_start_s == 100.0].sort_values("r_min_mm")
    x, y = ax.lines[0].get_data()
    assert np.allclose(x, 0.5 * (w.r_min_mm + w.r_max_mm))
    assert np.allclose(y, w.model_density_per_mm2_s)
    pts = ax.containers[-1].lines[0]
    assert np.allclose(pts.get_ydata(), w.density_per_mm2_s)
    assert "mm" in ax.get_xlabel() and "s$^{-1}$" in ax.get_ylabel()


def test_plot_residuals_data(result):
    ax = cp.plot_residuals(result.table)
    series = [ln for ln in ax.lines if len(ln.get_xdata()) > 2]
    assert len(series) == 2
    w = result.table[result.table.t_start_s == 0.0].sort_values("r_min_mm")
    assert np.allclose(series[0].get_ydata(), w.residual_se)


def test_plot_nc_strain_data(result):
    ax = cp.plot_nc_strain(result.curves, result.slopes)
    assert np.allclose(ax.lines[0].get_ydata(), result.curves.nc_measured)
    assert np.allclose(ax.lines[1].get_xdata(), result.curves.strain_model)


def test_plot_existing_axes(result):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    assert cp.plot_profiles(result.table, ax=ax) is ax
    assert len(ax.lines) >= 3
    plt.close("all")


@pytest.mark.parametrize("ext", ["png", "svg"])
def test_save_compare_plots(tmp_path, result, ext):
    import matplotlib.image as mpimg

    out = tmp_path / f"compare.{ext}"
    written = cp.save_compare_plots(result, out, dpi=50)
    assert written == [out, tmp_path / f"compare.nc.{ext}"]
    for p in written:
        assert p.stat().st_size > 1000
    if ext == "png":
        img = mpimg.imread(out)
        # 3 windows-or-residual panels in one row: 3 * 4.2 in x 3.3 in at 50 dpi
        assert img.shape[:2] == (165, 630)
    assert not list(tmp_path.glob(".*tmp*"))
