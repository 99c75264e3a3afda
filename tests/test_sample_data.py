"""The shipped sample sequence (sample_data/frames) is what make_sample.py describes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import tifffile

from dwspipe.geometry import analysed_boxes
from dwspipe.io import read_parquet, read_provenance
from dwspipe.scene import find_scene, load_scene
from dwspipe.synth import (
    AnalysedRegion,
    SpeckleParams,
    rate_from_provenance,
    sample_spots,
    seed_streams,
    speckle_frames,
)

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
FRAMES = SAMPLE / "frames"


@pytest.fixture(scope="module")
def maker():
    spec = importlib.util.spec_from_file_location("make_sample", SAMPLE / "make_sample.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_size_and_layout():
    total = sum(p.stat().st_size for p in SAMPLE.rglob("*") if p.is_file())
    assert total <= 20 * 1024 * 1024
    names = sorted(p.name for p in FRAMES.iterdir())
    assert names == sorted([f"frame_{k:05d}.tif" for k in range(80)] + ["mask.png", "scene.toml", "truth.parquet"])
    assert find_scene(FRAMES) == FRAMES / "scene.toml"


def test_scene_covers_annuli_and_windows(maker):
    sc = load_scene(FRAMES / "scene.toml")
    assert (sc.cell.r_inner_mm, sc.cell.r_outer_mm) == (12.7, 50.0)
    assert sc.camera.pixel_size_um == 100.0 and sc.camera.frame_interval_s == 10.0
    mask = cv2.imread(sc.analysis.mask, cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(mask, maker.strip_mask())
    active = analysed_boxes((512, 512), 16, mask=mask, scene=sc)
    region = AnalysedRegion.from_scene((512, 512), sc, mask=mask)
    x, y = region.sample_points(1)
    r = region.r_mm(x, y)
    n_annuli = int(np.ceil((sc.cell.r_outer_mm - sc.cell.r_inner_mm) / sc.density.annulus_mm))
    counts = np.histogram(r, bins=sc.cell.r_inner_mm + sc.density.annulus_mm * np.arange(n_annuli + 1))[0]
    assert n_annuli >= 6 and (counts > 10).all()  # every 5 mm annulus is observed
    duration = 79 * sc.camera.frame_interval_s
    assert duration / sc.density.window_s >= 2
    assert 0.05 < 1 - active.sum() / analysed_boxes((512, 512), 16, scene=sc).sum() < 0.2  # the strip


def test_truth_is_reproducible_and_rich(maker):
    truth = read_parquet(FRAMES / "truth.parquet")
    assert 200 <= len(truth) <= 1000
    prov = read_provenance(FRAMES / "truth.parquet")
    s = maker.SETTINGS
    assert prov["seed"] == s["seed"] and prov["n_frames"] == s["n_frames"]
    sc = load_scene(FRAMES / "scene.toml")
    mask = cv2.imread(sc.analysis.mask, cv2.IMREAD_UNCHANGED)
    region = AnalysedRegion.from_scene((512, 512), sc, mask=mask)
    rate = rate_from_provenance(prov)
    again, _ = sample_spots(region, rate, n_frames=s["n_frames"], frame_interval_s=10.0,
                            seed=seed_streams(s["seed"])[1], spot_radius_boxes=s["spot_radius_boxes"],
                            overlap=s["overlap"])
    pd.testing.assert_frame_equal(truth, again)
    # spots in several annuli and in every density window
    # centres lie in analysed boxes, whose centres lie in the annulus: at most
    # half a box diagonal (1.13 mm) outside it
    assert truth["r_mm"].between(12.7 - 1.14, 50.0 + 1.14).all()
    assert np.histogram(truth["r_mm"], bins=np.arange(12.7, 53, 5.0))[0][:6].min() >= 10
    assert np.histogram(truth["t_s"], bins=np.arange(0, 801, 200.0))[0].min() >= 20


def test_first_frames_regenerate(maker):
    s = maker.SETTINGS
    truth = read_parquet(FRAMES / "truth.parquet")
    p = SpeckleParams(bit_depth=s["bit_depth"])
    frames = list(speckle_frames((512, 512), 3, truth, seed=seed_streams(s["seed"])[0], params=p))
    for k, f in enumerate(frames):
        stored = tifffile.imread(FRAMES / f"frame_{k:05d}.tif")
        assert stored.dtype == np.uint8
        diff = np.abs(stored.astype(int) - f.astype(int))
        # identical on the machine that made them; FFT rounding elsewhere may flip a rare DN
        assert diff.max() <= 1 and (diff > 0).mean() < 1e-3
