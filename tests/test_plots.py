"""Plots render to valid PNG/SVG/PDF of the expected size and draw the tables' data."""

from __future__ import annotations

import matplotlib.image
import numpy as np
import pytest
from matplotlib.figure import Figure

from dwspipe.density import radial_density
from dwspipe.errors import InputError
from dwspipe.mechanics import curves
from dwspipe.plots import plot_curves, plot_gi_map, plot_nc_vs_strain, plot_radial_density, save_figure

from test_density import make_boxes, make_pairs, make_scene, make_spots


@pytest.fixture
def density():
    rng = np.random.default_rng(0)
    boxes = make_boxes(np.linspace(0.5, 12.4, 30))
    pairs = make_pairs(np.arange(1, 31) * 10.0)
    spots = make_spots(rng.integers(1, 31, 200), rng.uniform(0, 12.5, 200))
    return radial_density(spots, pairs, make_scene(), boxes=boxes, annulus_mm=5, window_s=100)


def check_png(path, size):
    img = matplotlib.image.imread(path)
    assert img.shape[:2] == size
    assert img.std() > 0  # not blank


def test_radial_density_plot(tmp_path, density):
    ax = plot_radial_density(density)
    assert len(ax.containers) == density["window"].nunique()
    for w, cont in zip(sorted(density["window"].unique()), ax.containers):
        d = density[density["window"] == w].sort_values("r_min_mm")
        x, y = cont.lines[0].get_data()
        np.testing.assert_allclose(x, (d["r_min_mm"] + d["r_max_mm"]) / 2)
        np.testing.assert_array_equal(y, d["density_per_mm2_s"])
        # error bar segments span density ± stderr
        seg = cont.lines[2][0].get_segments()
        np.testing.assert_allclose([s[1, 1] - s[0, 1] for s in seg], 2 * d["stderr"].to_numpy())
    assert "mm" in ax.get_xlabel() and "mm$^{-2}$ s$^{-1}$" in ax.get_ylabel()
    out = save_figure(ax.figure, tmp_path / "density.png")
    check_png(out, (480, 640))


def test_plot_on_given_axes(density):
    fig = Figure(figsize=(4, 3), dpi=50)
    ax = fig.add_subplot()
    assert plot_radial_density(density, ax=ax, windows=[1]) is ax
    assert len(ax.containers) == 1


@pytest.mark.parametrize("ext, magic", [(".svg", b"<?xml"), (".pdf", b"%PDF")])
def test_formats_by_extension(tmp_path, density, ext, magic):
    out = save_figure(plot_radial_density(density).figure, tmp_path / f"d{ext}")
    assert out.read_bytes()[:5].startswith(magic[:4])


def test_bad_plot_path(tmp_path, density):
    fig = plot_radial_density(density).figure
    with pytest.raises(InputError, match="unknown format"):
        save_figure(fig, tmp_path / "d.jpg")
    with pytest.raises(InputError, match="does not exist"):
        save_figure(fig, tmp_path / "nope" / "d.png")
    assert list(tmp_path.iterdir()) == []


def test_curves_plots(tmp_path):
    scene = make_scene(sigma0_pa=1000.0, modulation_start_s=150.0)
    boxes = make_boxes(np.linspace(1, 12, 10))
    pairs = make_pairs(np.arange(1, 31) * 10.0, excluded=[7])
    rng = np.random.default_rng(1)
    spots = make_spots(rng.integers(1, 31, 90), np.ones(90))
    log_t = np.linspace(0, 290, 30)
    (tmp_path / "log.csv").write_text("t_s,g\n" + "\n".join(f"{a},{a * 1e-4}" for a in log_t))
    from dwspipe.mechanics import read_mechanics

    curve, fits, info = curves(spots, pairs, scene, log=read_mechanics(tmp_path / "log.csv", strain_column="g"),
                               boxes=boxes)
    ax, ax2 = plot_curves(curve, modulation_start_s=150.0)
    x, y = ax.lines[0].get_data()
    np.testing.assert_array_equal(x, curve["t_s"])
    np.testing.assert_array_equal(y, curve["n_c"])
    x2, y2 = ax2.lines[0].get_data()
    np.testing.assert_array_equal(y2, curve["strain"])  # NaN beyond the log's last time kept as gaps
    assert ax.get_xlabel() == "t (s)" and "strain" in ax2.get_ylabel()
    check_png(save_figure(ax.figure, tmp_path / "c.png"), (480, 640))

    ax = plot_nc_vs_strain(curve, fits, ylabel=info["ylabel"])
    gx, gy = ax.lines[0].get_data()
    ok = curve["usable"] & curve["strain"].notna()
    np.testing.assert_array_equal(gx, curve["strain"][ok])
    np.testing.assert_array_equal(gy, curve["n_c_normalised"][ok])
    assert len(ax.lines) == 3  # data + two fits
    for line, (_, f) in zip(ax.lines[1:], fits.iterrows()):
        lx, ly = line.get_data()
        np.testing.assert_allclose(np.diff(ly) / np.diff(lx), f["slope_normalised"])
    assert "Pa mm" in ax.get_ylabel()
    check_png(save_figure(ax.figure, tmp_path / "n.png"), (480, 640))


def test_curves_plot_without_strain():
    pairs = make_pairs([10, 20, 30])
    c = curves(make_spots([1, 2], [1, 1]), pairs, make_scene())[0]
    ax, ax2 = plot_curves(c)
    assert ax2 is None and len(ax.lines) == 1


def test_gi_map(tmp_path):
    rng = np.random.default_rng(2)
    gI = rng.uniform(0.95, 1.0, (20, 30))
    gI[5:8, 10:12] = 0.1
    labels = np.zeros((20, 30), np.int32)
    labels[5:8, 10:12] = 1
    analysed = np.ones((20, 30), bool)
    analysed[:, :6] = False
    gI[~analysed] = np.nan
    ax = plot_gi_map(gI, labels=labels, analysed=analysed, box_px=16)
    np.testing.assert_array_equal(np.asarray(ax.images[0].get_array().filled(np.nan)), gI)
    shade = ax.images[1].get_array()
    np.testing.assert_array_equal(~np.ma.getmaskarray(shade) & ~np.isnan(shade.filled(np.nan)), ~analysed)
    assert ax.get_xlim() == (0, 480) and ax.get_ylim() == (320, 0)
    # the hot-spot outline encloses exactly the labelled boxes (in pixels)
    paths = [p for c in ax.collections if hasattr(c, "get_paths") for p in c.get_paths() if len(p.vertices)]
    assert paths
    v = np.concatenate([p.vertices for p in paths])
    assert v[:, 0].min() >= 10 * 16 - 4 and v[:, 0].max() <= 12 * 16 + 4
    assert v[:, 1].min() >= 5 * 16 - 4 and v[:, 1].max() <= 8 * 16 + 4
    assert "px" in ax.get_xlabel() and "px" in ax.get_ylabel()
    out = save_figure(ax.figure, tmp_path / "map.png")
    img = matplotlib.image.imread(out)
    assert img.ndim == 3 and img.shape[1] == 640


def test_gi_map_bad_shapes():
    with pytest.raises(InputError, match="labels"):
        plot_gi_map(np.ones((3, 3)), labels=np.zeros((2, 2)))
    with pytest.raises(InputError, match="2-D"):
        plot_gi_map(np.ones(3))
