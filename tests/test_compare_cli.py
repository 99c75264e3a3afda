"""``dwspipe compare``: bad input exits 2 with one line naming the problem; nothing half-written."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dwspipe.cli import main
from dwspipe.io import provenance, write_parquet
from dwspipe.schema import BOXES, PAIRS, SPOTS, conform

SCENE = """
[camera]
pixel_size_um = 100.0
frame_interval_s = 10.0
[cell]
center_px = [-4.0, 192.0]
r_inner_mm = 10.0
r_outer_mm = 38.0
[analysis]
box_px = 8
[density]
annulus_mm = 7.0
window_s = 200.0
{protocol}
{model}
"""
PROTOCOL = '[protocol]\nsigma0_pa = 1000.0\nwaveform = "none"'
MODEL = "[model]\na = 1.0\nsigma_d_pa = 1250.0\nf0 = 0.2\ntime_scale_s = 100.0"


def write_run(folder, *, n_pairs=59, t0=0.0, with_geometry=True, seed=0):
    """A small hand-built run: boxes on a line of radii 10..38 mm, spots drawn uniformly."""
    rng = np.random.default_rng(seed)
    nb = 60
    r_b = np.linspace(10.0, 38.0, nb)
    boxes = conform(
        {
            "i": np.zeros(nb, int),
            "j": np.arange(nb),
            "x_px": 8 * (np.arange(nb) + 0.5),
            "y_px": np.full(nb, 4.0),
            "x_mm": r_b,
            "y_mm": np.zeros(nb),
            "r_mm": r_b if with_geometry else np.full(nb, np.nan),
            "area_mm2": np.full(nb, 0.64 if with_geometry else np.nan),
            "flat": np.arange(nb),
        },
        BOXES,
    )
    t = t0 + 10.0 * np.arange(1, n_pairs + 1)
    pairs = conform(
        {
            "frame": np.arange(1, n_pairs + 1),
            "t_s": t,
            "dt_s": np.full(n_pairs, 10.0),
            "n_valid_boxes": np.full(n_pairs, nb),
            "gI_median": np.full(n_pairs, 0.99),
            "hot_fraction": np.zeros(n_pairs),
            "n_spots": np.zeros(n_pairs, int),
            "excluded": np.zeros(n_pairs, bool),
            "missing": np.zeros(n_pairs, bool),
            "undefined_boxes": [np.zeros(0, np.int64)] * n_pairs,
        },
        PAIRS,
    )
    n = 80
    fr = rng.integers(1, n_pairs + 1, n)
    r = rng.uniform(10.0, 38.0, n)
    spots = conform(
        {
            "frame": fr,
            "t_s": t[fr - 1],
            "x_px": np.zeros(n),
            "y_px": np.zeros(n),
            "x_mm": r,
            "y_mm": np.zeros(n),
            "r_mm": r if with_geometry else np.full(n, np.nan),
            "theta_rad": np.zeros(n),
            "n_boxes": np.ones(n, int),
            "area_px2": np.full(n, 64.0),
            "area_mm2": np.full(n, 0.64),
            "gI_min": np.zeros(n),
            "gI_mean": np.zeros(n),
        },
        SPOTS,
    )
    prov = provenance(command="process", frame_shape=[8, 480], box_px=8)
    write_parquet(boxes, folder / "spots.boxes.parquet", prov)
    write_parquet(pairs, folder / "spots.pairs.parquet", prov)
    write_parquet(spots, folder / "spots.parquet", prov)
    return folder / "spots.parquet"


def write_scene(folder, *, protocol=PROTOCOL, model=MODEL, name="scene.toml"):
    p = folder / name
    p.write_text(SCENE.format(protocol=protocol, model=model))
    return p


def run_cli(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err
    return code, err


def test_good_run(tmp_path, capsys):
    spots = write_run(tmp_path)
    scene = write_scene(tmp_path)
    code = main(
        [
            "compare",
            str(spots),
            "--scene",
            str(scene),
            "--out",
            str(tmp_path / "c.parquet"),
            "--plot",
            str(tmp_path / "c.svg"),
            "--quiet",
        ]
    )
    assert code == 0
    assert (tmp_path / "c.parquet").is_file() and (tmp_path / "c.svg").is_file() and (tmp_path / "c.nc.svg").is_file()
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize(
    "protocol, model, names",
    [
        ("", MODEL, ["[protocol] sigma0_pa"]),
        (PROTOCOL, "", ["[model] sigma_d_pa", "[model] time_scale_s"]),
        ("", "[model]\na = 1.0", ["[protocol] sigma0_pa", "[model] sigma_d_pa", "[model] time_scale_s"]),
    ],
)
def test_scene_lacking_protocol_or_model(tmp_path, capsys, protocol, model, names):
    spots = write_run(tmp_path)
    scene = write_scene(tmp_path, protocol=protocol, model=model)
    out = tmp_path / "c.parquet"
    code, err = run_cli(capsys, ["compare", str(spots), "--scene", str(scene), "--out", str(out)])
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("dwspipe: error: ")
    for n in names:
        assert n in err
    assert "Traceback" not in err and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "scene.toml",
        "spots.boxes.parquet",
        "spots.pairs.parquet",
        "spots.parquet",
    ]


def test_model_diverging_inside_the_run(tmp_path, capsys):
    """sigma0 above sigma_D: the fluidity blows up at the vane at t* = 1/(a f0 (s^2 - 1)) tau = 227 s."""
    spots = write_run(tmp_path)
    scene = write_scene(
        tmp_path, protocol="[protocol]\nsigma0_pa = 1500.0", model=MODEL.replace("f0 = 0.2", "f0 = 1.0")
    )
    code, err = run_cli(capsys, ["compare", str(spots), "--scene", str(scene), "--out", str(tmp_path / "c.parquet")])
    assert code == 2 and err.count("\n") == 1
    assert "diverges" in err and "outside the model's time range" in err and "227" in err


def test_windows_before_the_model_start(tmp_path, capsys):
    spots = write_run(tmp_path, t0=-100.0)
    scene = write_scene(tmp_path)
    code, err = run_cli(capsys, ["compare", str(spots), "--scene", str(scene), "--out", str(tmp_path / "c.parquet")])
    assert code == 2 and err.count("\n") == 1
    assert "before the model's t = 0" in err


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--fit", "b"], "unknown parameter 'b'"),
        (["--fit", "a=3:1"], "bounds of a"),
        (["--window-s", "5000"], "window_s"),
        (["--annulus-mm", "-1"], "annulus_mm"),
        (["--rtol", "2"], "--rtol"),
        (["--mechanics", "nope.csv"], "nope.csv"),
    ],
)
def test_bad_options(tmp_path, capsys, extra, match):
    spots = write_run(tmp_path)
    scene = write_scene(tmp_path)
    out = tmp_path / "c.parquet"
    code, err = run_cli(capsys, ["compare", str(spots), "--scene", str(scene), "--out", str(out), *extra])
    assert code == 2 and err.count("\n") == 1 and match in err
    assert not out.exists()


def test_missing_tables_and_geometry(tmp_path, capsys):
    scene = write_scene(tmp_path)
    code, err = run_cli(
        capsys, ["compare", str(tmp_path / "none.parquet"), "--scene", str(scene), "--out", str(tmp_path / "c.parquet")]
    )
    assert code == 2 and "none.parquet" in err
    spots = write_run(tmp_path)
    (tmp_path / "spots.boxes.parquet").unlink()
    code, err = run_cli(capsys, ["compare", str(spots), "--scene", str(scene), "--out", str(tmp_path / "c.parquet")])
    assert code == 2 and "spots.boxes.parquet" in err
    spots = write_run(tmp_path, with_geometry=False)
    code, err = run_cli(capsys, ["compare", str(spots), "--scene", str(scene), "--out", str(tmp_path / "c.parquet")])
    assert code == 2 and err.count("\n") == 1 and ("NaN" in err or "geometry" in err)


def test_output_folder_must_exist(tmp_path, capsys):
    spots = write_run(tmp_path)
    scene = write_scene(tmp_path)
    code, err = run_cli(
        capsys, ["compare", str(spots), "--scene", str(scene), "--out", str(tmp_path / "no" / "c.parquet")]
    )
    assert code == 2 and "does not exist" in err


def test_scene_from_provenance_when_not_given(tmp_path, capsys):
    spots = write_run(tmp_path)
    code, err = run_cli(capsys, ["compare", str(spots), "--out", str(tmp_path / "c.parquet")])
    assert code == 2 and "records no scene" in err


SMALL_SCENE = """
[camera]
pixel_size_um = 100.0
frame_interval_s = 10.0
[cell]
center_px = [-4.0, 64.0]
r_inner_mm = 3.0
r_outer_mm = 12.0
[analysis]
box_px = 8
{protocol}
{model}
"""


def test_synth_model_rate_cli(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text(SMALL_SCENE.format(protocol=PROTOCOL, model=MODEL))
    out = tmp_path / "seq"
    code = main(
        [
            "synth",
            str(out),
            "--frames",
            "12",
            "--shape",
            "128",
            "128",
            "--seed",
            "3",
            "--scene",
            str(scene),
            "--model-rate",
            "0.02",
            "--spot-radius-boxes",
            "1.0",
            "1.3",
        ]
    )
    assert code == 0
    msg = capsys.readouterr().out
    assert "deferred" in msg
    log = pd.read_csv(out / "mechanics.csv")
    assert list(log.columns) == ["t_s", "strain"] and len(log) == 12
    assert log["strain"].iloc[0] == 0 and np.all(np.diff(log["strain"]) > 0)
    from dwspipe.io import read_parquet, read_provenance
    from dwspipe.scene import load_scene

    truth = read_parquet(out / "truth.parquet")
    prov = read_provenance(out / "truth.parquet")
    assert prov["rate"]["kind"] == "model" and prov["rate"]["constant"] == 0.02
    assert len(truth) == prov["sampler"]["n_spots"] > 0
    sc = load_scene(out / "scene.toml")
    assert sc.model.time_scale_s == 100.0 and sc.protocol.sigma0_pa == 1000.0


@pytest.mark.parametrize(
    "extra, model, match",
    [
        (["--model-rate", "0.02"], "", "[model] sigma_d_pa"),
        (["--model-rate", "0.02", "--rate-per-mm2-s", "1e-3"], MODEL, "--model-rate replaces"),
        (["--model-rate", "-1"], MODEL, "positive"),
        (["--model-rate", "0.02", "--radial-profile", "r^-2"], MODEL, "profiles"),
    ],
)
def test_synth_model_rate_bad_input(tmp_path, capsys, extra, model, match):
    scene = tmp_path / "scene.toml"
    scene.write_text(SMALL_SCENE.format(protocol=PROTOCOL, model=model))
    out = tmp_path / "seq"
    code, err = run_cli(
        capsys,
        ["synth", str(out), "--frames", "4", "--shape", "64", "64", "--seed", "3", "--scene", str(scene), *extra],
    )
    assert code == 2 and err.count("\n") == 1 and match in err
    assert not out.exists()
