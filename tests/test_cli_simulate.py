"""``dwspipe simulate`` end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import dwspipe.cli as cli
from dwspipe.io import read_provenance
from dwspipe.model import DENSITY_COLUMNS

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "paper_model.toml"


@pytest.fixture
def main(monkeypatch):
    # only this command: the test does not depend on other commands being present
    monkeypatch.setattr(cli, "COMMANDS", ("simulate",))
    return cli.main


def test_simulate_scene_writes_everything(main, tmp_path, capsys):
    out, prof, dens, png = (tmp_path / n for n in ("m.parquet", "p.parquet", "d.parquet", "f.png"))
    code = main([
        "simulate", "--scene", str(SAMPLE), "--t-end", "20000", "--n-times", "41", "--n-radii", "9",
        "--out", str(out), "--profiles", str(prof), "--density", str(dens), "--plot", str(png),
    ])
    assert code == 0
    series = pd.read_parquet(out)
    assert list(series.columns) == ["time", "time_s", "Nc", "alpha", "mean_strain"] and len(series) == 41
    assert np.allclose(series.time_s, series.time * 2.0)
    assert np.all(np.diff(series.Nc) > 0) and np.all(np.diff(series.mean_strain) > 0)
    profiles = pd.read_parquet(prof)
    assert len(profiles) == 41 * 9 and set(profiles.status) == {"ok"}
    density = pd.read_parquet(dens)
    assert list(density.columns) == list(DENSITY_COLUMNS)
    assert density.t_end_s.max() == 40000.0 and density.r_min_mm.min() == 12.7
    assert png.stat().st_size > 10_000
    assert read_provenance(out)["command"] == "simulate"
    assert read_provenance(out)["params"]["s0"] == pytest.approx(0.8)
    text = capsys.readouterr().out
    assert "mean_strain" in text and len(text.splitlines()) == 12


def test_simulate_dimensionless_and_blowup_message(main, tmp_path, capsys):
    out = tmp_path / "m.parquet"
    code = main([
        "simulate", "--s0", "1.05", "--r-inner", "1", "--r-outer", "3", "--waveform", "none",
        "--t-end", "30", "--n-times", "7", "--n-radii", "5", "--out", str(out),
    ])
    assert code == 0
    text = capsys.readouterr().out
    assert "fluidised at t* = 9.756097561" in text
    series = pd.read_parquet(out)
    assert np.isinf(series.Nc.iloc[-1]) and series.time_s.isna().all()


@pytest.mark.parametrize(
    "argv, word",
    [
        (["--r-inner", "1", "--r-outer", "2"], "--s0"),
        (["--s0", "0.5", "--r-inner", "3", "--r-outer", "2"], "r_inner"),
        (["--s0", "0.5", "--r-inner", "1", "--r-outer", "2", "--t-end-s", "5"], "time scale"),
        (["--scene", "nonexistent.toml"], "not found"),
        (["--sigma0-pa", "100"], "sigma_d_pa"),
        (["--s0", "0.5", "--r-inner", "1", "--r-outer", "2", "--n-times", "1"], "--n-times"),
        (["--s0", "0.5", "--r-inner", "1", "--r-outer", "2", "--rtol", "0.5"], "rtol"),
    ],
)
def test_simulate_bad_input_one_line(main, tmp_path, capsys, argv, word):
    out = tmp_path / "m.parquet"
    code = main(["simulate", *argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("dwspipe: error:") and word in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_simulate_unwritable_output_fails_before_work(main, tmp_path, capsys):
    code = main(["simulate", "--scene", str(SAMPLE), "--out", str(tmp_path / "missing" / "m.parquet")])
    assert code == 2 and "does not exist" in capsys.readouterr().err
