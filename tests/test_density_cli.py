"""`dwspipe density`, `dwspipe curves` and `dwspipe show-map` on hand-built and processed tables."""

from __future__ import annotations

import matplotlib.image
import numpy as np
import pandas as pd
import pytest

from dwspipe.cli import main
from dwspipe.density import radial_density
from dwspipe.io import provenance, read_provenance, write_parquet

from test_density import make_boxes, make_pairs, make_scene, make_spots


def write_run(folder, *, scene=None, spots=None, pairs=None, boxes=None, boxes_file=True):
    scene = scene or make_scene(sigma0_pa=1000.0, modulation_start_s=150.0)
    rng = np.random.default_rng(5)
    boxes = boxes if boxes is not None else make_boxes(np.linspace(0.5, 12.4, 25))
    pairs = pairs if pairs is not None else make_pairs(np.arange(1, 31) * 10.0, excluded=[4])
    spots = spots if spots is not None else make_spots(rng.integers(1, 31, 120), rng.uniform(0, 12.5, 120))
    prov = provenance(command="process", scene=scene.to_dict(), has_scene=scene.has_geometry,
                      frame_shape=[2, 50], box_px=2)
    out = folder / "spots.parquet"
    if boxes_file:
        write_parquet(boxes, folder / "spots.boxes.parquet", prov)
    write_parquet(pairs, folder / "spots.pairs.parquet", prov)
    write_parquet(spots, out, prov)
    return out, spots, pairs, boxes, scene


def one_line_error(capsys, code, match):
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("dwspipe: error:") and match in err, err


def test_density_cli(tmp_path, capsys):
    spots_path, spots, pairs, boxes, scene = write_run(tmp_path)
    code = main(["density", str(spots_path), "--annulus-mm", "4", "--window-s", "100",
                 "--out", str(tmp_path / "d.parquet"), "--plot", str(tmp_path / "d.png")])
    assert code == 0
    got = pd.read_parquet(tmp_path / "d.parquet")
    ref = radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=4, window_s=100)
    pd.testing.assert_frame_equal(got, ref, check_like=False)
    prov = read_provenance(tmp_path / "d.parquet")
    assert prov["command"] == "density" and prov["options"]["annulus_mm"] == 4
    assert matplotlib.image.imread(tmp_path / "d.png").shape[:2] == (480, 640)
    assert "density_per_mm2_s" in capsys.readouterr().out


def test_density_cli_rebuilds_grid_and_uses_scene_defaults(tmp_path, capsys):
    # no boxes file: the grid is rebuilt from the scene and frame shape (2 x 50 px, 2 px boxes:
    # 25 boxes at r = 1, 3, ..., 49 px = mm) -- the scene's [density] gives the defaults
    scene = make_scene(r_outer_mm=50.0, annulus_mm=10.0, window_s=150.0)
    boxes = make_boxes(np.arange(25) * 2 + 1.0, area=4.0)
    boxes["x_px"] = boxes["r_mm"]
    boxes["y_px"] = 1.0
    spots_path, spots, pairs, _, _ = write_run(tmp_path, scene=scene, boxes=boxes, boxes_file=False)
    assert main(["density", str(spots_path), "--out", str(tmp_path / "d.parquet"), "--quiet"]) == 0
    got = pd.read_parquet(tmp_path / "d.parquet")
    ref = radial_density(spots, pairs, scene, boxes=boxes)
    pd.testing.assert_frame_equal(got, ref)
    assert got["window"].nunique() == 2 and got["annulus"].nunique() == 5
    assert capsys.readouterr().out == ""


def test_density_cli_scene_file_must_match_run(tmp_path, capsys):
    spots_path, *_ = write_run(tmp_path)
    toml = tmp_path / "other.toml"
    toml.write_text("[camera]\npixel_size_um = 999.0\n[cell]\ncenter_px = [0, 0]\n")
    one_line_error(capsys, main(["density", str(spots_path), "--scene", str(toml), "--window-s", "100"]),
                   "pixel_size_um")


@pytest.mark.parametrize(
    "args, match",
    [
        (["--annulus-mm", "0"], "--annulus-mm"),
        (["--annulus-mm", "-2"], "--annulus-mm"),
        (["--window-s", "1000"], "longer than the run"),
        (["--window-s", "100", "--plot", "x.gif"], "unknown format"),
    ],
)
def test_density_cli_bad_options(tmp_path, capsys, args, match):
    spots_path, *_ = write_run(tmp_path)
    out = tmp_path / "d.parquet"
    args = [a.replace("x.gif", str(tmp_path / "x.gif")) for a in args]
    one_line_error(capsys, main(["density", str(spots_path), "--out", str(out), *args]), match)
    assert not out.exists()


def test_density_cli_without_scene(tmp_path, capsys):
    from dwspipe.scene import Scene

    nan = make_spots([1, 2], [np.nan, np.nan])
    spots_path, *_ = write_run(tmp_path, scene=Scene().validated(), spots=nan)
    one_line_error(capsys, main(["density", str(spots_path), "--window-s", "100", "--out", str(tmp_path / "d.parquet")]),
                   "no scene geometry")
    assert not (tmp_path / "d.parquet").exists()


def test_density_cli_missing_column(tmp_path, capsys):
    spots = make_spots([1, 2], [1, 2]).drop(columns=["r_mm"])
    spots_path, *_ = write_run(tmp_path, spots=spots)
    one_line_error(capsys, main(["density", str(spots_path), "--window-s", "100"]), "missing column(s) r_mm")


def test_density_cli_missing_files(tmp_path, capsys):
    one_line_error(capsys, main(["density", str(tmp_path / "none.parquet")]), "not found")
    spots_path, *_ = write_run(tmp_path)
    (tmp_path / "spots.pairs.parquet").unlink()
    one_line_error(capsys, main(["density", str(spots_path)]), "pair table")


def test_curves_cli(tmp_path, capsys):
    spots_path, spots, pairs, boxes, scene = write_run(tmp_path)
    log = tmp_path / "log.csv"
    t = np.linspace(0, 300, 61)
    alpha = 1e-3 * t
    log.write_text("time,alpha\n" + "\n".join(f"{a},{b}" for a, b in zip(t, alpha)))
    code = main(["curves", str(spots_path), "--mechanics", str(log), "--time-column", "time",
                 "--angle-column", "alpha", "--plot", str(tmp_path / "c.png"), "--out", str(tmp_path / "c.parquet")])
    assert code == 0
    curve = pd.read_parquet(tmp_path / "c.parquet")
    fits = pd.read_parquet(tmp_path / "c.fits.parquet")
    r0, r1 = scene.cell.r_inner_mm, scene.cell.r_outer_mm
    # r_inner is 0 in this scene: gamma = 0 exactly
    np.testing.assert_allclose(curve["strain"], 1e-3 * curve["t_s"] * r0 / (r1 - r0))
    assert list(fits["regime"]) == ["before", "after"]
    prov = read_provenance(tmp_path / "c.fits.parquet")
    assert prov["fits"][0]["regime"] == "before"
    out = capsys.readouterr().out
    assert "before" in out and "after" in out and "dN_c/dγ" in out
    assert matplotlib.image.imread(tmp_path / "c.png").shape[:2] == (480, 1280)


def test_curves_cli_strain_fits(tmp_path, capsys):
    scene = make_scene(r_inner_mm=12.7, r_outer_mm=50.0, sigma0_pa=1000.0, modulation_start_s=150.0)
    spots_path, spots, pairs, boxes, _ = write_run(tmp_path, scene=scene)
    log = tmp_path / "log.csv"
    t = np.linspace(0, 300, 61)
    log.write_text("t_s,g\n" + "\n".join(f"{a},{a * 1e-4}" for a in t))
    assert main(["curves", str(spots_path), "--mechanics", str(log), "--strain-column", "g",
                 "--out", str(tmp_path / "c.parquet"), "--quiet"]) == 0
    from dwspipe.mechanics import curves, read_mechanics

    _, ref, _ = curves(spots, pairs, scene, log=read_mechanics(log, strain_column="g"), boxes=boxes)
    got = pd.read_parquet(tmp_path / "c.fits.parquet")
    pd.testing.assert_frame_equal(got.astype({"regime": object}), ref)
    assert got["n_points"].sum() == 29  # 30 pairs, one excluded


def test_curves_cli_bad_input(tmp_path, capsys):
    spots_path, *_ = write_run(tmp_path)
    log = tmp_path / "log.csv"
    log.write_text("t_s,g\n0,0\n10,1\n")
    one_line_error(capsys, main(["curves", str(spots_path), "--mechanics", str(log), "--strain-column", "x"]),
                   "no column 'x'")
    one_line_error(capsys, main(["curves", str(spots_path), "--mechanics", str(tmp_path / "no.csv"),
                                 "--strain-column", "g"]), "not found")
    with pytest.raises(SystemExit) as exc:
        main(["curves", str(spots_path), "--strain-column", "g", "--angle-column", "a"])
    assert exc.value.code == 2
    one_line_error(capsys, 2, "not allowed with")


def test_show_map_cli(tmp_path, capsys):
    from conftest import speckle_frames, write_frames

    rng = np.random.default_rng(7)
    hot = {2: [(slice(32, 64), slice(48, 80))]}
    write_frames(tmp_path / "frames", speckle_frames(rng, 4, (128, 160), hot=hot))
    out = tmp_path / "map.png"
    assert main(["show-map", str(tmp_path / "frames"), "--frame", "2", "--plot", str(out), "--box-px", "16"]) == 0
    img = matplotlib.image.imread(out)
    assert img.ndim == 3 and img.shape[1] == 640 and img.std() > 0
    assert "1 hot spots" in capsys.readouterr().err
    one_line_error(capsys, main(["show-map", str(tmp_path / "frames"), "--frame", "9", "--plot", str(out)]), "frame")
    one_line_error(capsys, main(["show-map", str(tmp_path / "nothing"), "--frame", "1", "--plot", str(out)]),
                   "nothing")


def test_process_then_density_end_to_end(tmp_path, capsys):
    from conftest import speckle_frames, write_frames

    rng = np.random.default_rng(8)
    hot = {k: [(slice(16 * (k % 6), 16 * (k % 6) + 16), slice(32, 48))] for k in range(1, 12)}
    write_frames(tmp_path / "frames", speckle_frames(rng, 12, (96, 128), hot=hot))
    (tmp_path / "frames" / "scene.toml").write_text(
        "[camera]\npixel_size_um = 100.0\nframe_interval_s = 10.0\n"
        "[cell]\ncenter_px = [0.0, 0.0]\nr_inner_mm = 0.5\nr_outer_mm = 15.0\n"
        "[analysis]\nbox_px = 16\n[density]\nannulus_mm = 5.0\nwindow_s = 60.0\n"
    )
    spots_path = tmp_path / "spots.parquet"
    assert main(["process", str(tmp_path / "frames"), "--out", str(spots_path), "--quiet"]) == 0
    assert main(["density", str(spots_path), "--out", str(tmp_path / "d.parquet"), "--quiet"]) == 0
    d = pd.read_parquet(tmp_path / "d.parquet")
    spots = pd.read_parquet(spots_path)
    assert d["count"].sum() == len(spots) == 11
    # with the boxes table removed the grid is rebuilt from the provenance: same result
    (tmp_path / "spots.boxes.parquet").unlink()
    assert main(["density", str(spots_path), "--out", str(tmp_path / "d2.parquet"), "--quiet"]) == 0
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "d2.parquet"), d)
    # a 1.6 mm box = 2.56 mm²; 11 pairs of 10 s over two windows
    assert d["observed_time_s"].groupby(d["window"]).first().tolist() == [60.0, 50.0]
    n_boxes = d["observed_area_mm2"] / 2.56
    np.testing.assert_allclose(n_boxes, np.round(n_boxes), atol=1e-9)
