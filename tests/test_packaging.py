"""A non-editable wheel install works from a fresh virtual environment."""

import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import speckle_frames, write_frames

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
        check=True,
        capture_output=True,
    )
    (whl,) = out.glob("dwspipe-*.whl")
    return whl


def test_wheel_ships_kernels_inside_dwspipe(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    assert "dwspipe/kernels/__init__.py" in names
    assert "dwspipe/kernels/_jit.py" in names
    assert not any(n.startswith("kernels/") for n in names), "a top-level 'kernels' module must not be installed"
    top = {n.split("/")[0] for n in names}
    assert top <= {"dwspipe", f"{wheel.name.split('-')[0]}-{wheel.name.split('-')[1]}.dist-info"}, top


def test_wheel_installs_and_runs_in_fresh_venv(wheel, tmp_path, rng):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    # the wheel itself, non-editable, without its dependencies ...
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)], check=True, capture_output=True)
    # ... which are taken from this interpreter's site-packages (appended after the venv's own)
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()
    deps = {p for p in sys.path if p.rstrip("/").endswith(("site-packages", "dist-packages"))}
    Path(site, "_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    exe = env_dir / "bin" / "dwspipe"
    r = subprocess.run([str(exe), "--version"], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("dwspipe ")
    where = subprocess.run(
        [str(py), "-c", "import dwspipe, dwspipe.kernels; print(dwspipe.__file__); print(dwspipe.kernels.__file__)"],
        capture_output=True, text=True, cwd=tmp_path, env=env, check=True,
    ).stdout.split()
    assert all(Path(w).is_relative_to(env_dir) for w in where), where
    frames = speckle_frames(rng, 3, (64, 64), hot={1: [(slice(16, 48), slice(16, 48))]})
    write_frames(tmp_path / "frames", frames)
    r = subprocess.run(
        [str(exe), "process", "frames", "--out", "spots.parquet", "--quiet", "--center-px", "0", "0",
         "--pixel-size-um", "50"],
        capture_output=True, text=True, cwd=tmp_path, env=env,
    )
    assert r.returncode == 0, r.stderr
    import pandas as pd

    spots = pd.read_parquet(tmp_path / "spots.parquet")
    assert len(spots) == 1 and np.isfinite(spots.r_mm).all()
