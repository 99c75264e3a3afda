"""Validation on synthetic sequences with a known hot-spot rate (the project's generator).

Each sequence is drawn by :func:`dwspipe.synth.synthesize` (an inhomogeneous Poisson process of
hot spots restricted to the analysed region), processed by :func:`dwspipe.process`, and binned by
:func:`dwspipe.density.radial_density` with the box grid rebuilt from the provenance. The result
is compared with the injected rate integrated over the same region
(:func:`dwspipe.synth.expected_count`, a sub-box quadrature independent of the density code).
The generator rejects spots that would touch another spot of the same pair, so the injected rate
of *resolved* spots is ``rate * n_spots / n_thinned``; the spot density per pair is kept at about
2e-3 spots per box so that this correction stays a few per cent.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import dwspipe
from dwspipe.density import radial_density
from dwspipe.io import read_provenance

synth = pytest.importorskip("dwspipe.synth")

BOX = 8
SPOT_BOXES = (1.0, 1.5)
DT = 10.0


def run(tmp_path_factory, name, *, shape, center, r_in, r_out, rate, radial="uniform", n_frames, seed,
        pixel_um=100.0, mask=None):
    out = tmp_path_factory.mktemp(name) / "seq"
    res = synth.synthesize(
        out, n_frames=n_frames, shape=shape, seed=seed, rate=rate, radial_profile=radial, mask=mask,
        pixel_size_um=pixel_um, center_px=center, r_inner_mm=r_in, r_outer_mm=r_out, box_px=BOX,
        frame_interval_s=DT, spot_radius_boxes=SPOT_BOXES,
    )
    spots, pairs = dwspipe.process(res.out_dir)
    return {"res": res, "spots": spots, "pairs": pairs, "shape": shape}


def injected(r: dict, density: pd.DataFrame) -> np.ndarray:
    """Injected density of resolved spots over each (annulus, window)'s observed region."""
    res = r["res"]
    scene = dwspipe.load_scene(res.scene_path)
    mask = None
    if scene.analysis.mask:
        from dwspipe.frames import read_mask

        mask = read_mask(scene.analysis.mask)
    region = synth.AnalysedRegion.from_scene(r["shape"], scene, mask=mask)
    rate = synth.rate_from_provenance(read_provenance(res.truth_path))
    resolved = res.stats["n_spots"] / res.stats["n_thinned"]
    out = []
    for _, row in density.iterrows():
        last = row["r_max_mm"] >= scene.cell.r_outer_mm
        kw = dict(t_start_s=row["t_start_s"], t_end_s=row["t_end_s"], r_min_mm=row["r_min_mm"],
                  r_max_mm=np.inf if last else row["r_max_mm"])
        area_time = synth.expected_count(1.0, region, **kw)
        out.append(resolved * synth.expected_count(rate, region, **kw) / area_time if area_time > 0 else np.nan)
    return np.array(out)


def truth_counts(r: dict, density: pd.DataFrame, pixel_um=100.0) -> np.ndarray:
    """Spots injected in each (annulus, window), by their true centre."""
    scene = dwspipe.load_scene(r["res"].scene_path)
    t = r["res"].truth
    cx, cy = scene.cell.center_px
    rr = np.hypot(t["x_px"] - cx, t["y_px"] - cy) * pixel_um / 1000.0
    # a true centre may lie up to half a box outside the range (anywhere in a box whose centre is
    # inside); radial_density puts such spots in the edge annuli, and so does this count
    rr = np.clip(rr, scene.cell.r_inner_mm, scene.cell.r_outer_mm)
    ts = t["frame"] * DT
    out = []
    for _, row in density.iterrows():
        last = row["r_max_mm"] >= scene.cell.r_outer_mm
        in_r = (rr >= row["r_min_mm"]) & ((rr < row["r_max_mm"]) | last)
        in_t = (ts > row["t_start_s"]) & (ts <= row["t_end_s"])
        out.append(int((in_r & in_t).sum()))
    return np.array(out)


def z_scores(d: pd.DataFrame, expected: np.ndarray) -> np.ndarray:
    # standard error from the expected count, so that a downward fluctuation is not flattered
    at = d["observed_area_mm2"] * d["observed_time_s"]
    return ((d["density_per_mm2_s"] - expected) / np.sqrt(expected / at)).to_numpy()


QUARTER = dict(shape=(256, 256), center=(0.0, 0.0), r_in=5.0, r_out=25.0)  # 25.6 mm field, cell axis at a corner


@pytest.fixture(scope="module")
def uniform(tmp_path_factory):
    # 2e-3 spots per box (0.64 mm²) per pair
    return run(tmp_path_factory, "uniform", **QUARTER, rate=2e-3 / 0.64 / DT, n_frames=301, seed=11)


@pytest.fixture(scope="module")
def half_masked(tmp_path_factory):
    # half of the image masked along its diagonal, so that every annulus loses half of its area
    rows, cols = np.indices(QUARTER["shape"])
    mask = np.where(rows >= cols, 255, 0).astype(np.uint8)
    return run(tmp_path_factory, "half", **QUARTER, rate=2e-3 / 0.64 / DT, n_frames=301, seed=12, mask=mask)


@pytest.fixture(scope="module")
def inverse_square(tmp_path_factory):
    # (r_inner / r)^2 from r_inner = 10 mm: 2.5e-3 spots per box per pair at the vane
    return run(tmp_path_factory, "r2", shape=(256, 256), center=(0.0, 0.0), r_in=10.0, r_out=25.0,
               rate=2.5e-3 / 0.64 / DT, radial="r^-2", n_frames=451, seed=13)


def check_recovered(r, d, *, max_z=3.0):
    exp = injected(r, d)
    z = z_scores(d, exp)
    assert np.all(np.abs(z) < max_z), (z, d[["r_min_mm", "t_start_s", "count", "density_per_mm2_s"]], exp)
    # detection: the counts match what was injected, spot for spot up to a few in all; a spot near
    # an annulus edge may move to its neighbour (the detected centroid is not the true centre)
    truth = truth_counts(r, d)
    assert abs(d["count"].sum() - truth.sum()) <= max(3, 0.02 * truth.sum())
    assert np.all(np.abs(d["count"].to_numpy() - truth) <= np.maximum(5, 0.2 * truth))
    return z


def test_uniform_rate_recovered_in_every_annulus(uniform):
    d = radial_density(uniform["spots"], uniform["pairs"], annulus_mm=5.0, window_s=1500.0)
    assert len(d) == 8 and (d["count"] > 20).all() and not d["window_partial"].any()
    check_recovered(uniform, d)


def test_inverse_square_rate_recovered_with_its_inner_outer_ratio(inverse_square):
    d = radial_density(inverse_square["spots"], inverse_square["pairs"], annulus_mm=5.0, window_s=3000.0)
    assert len(d) == 6 and list(d["window_partial"]) == [False] * 3 + [True] * 3
    check_recovered(inverse_square, d)
    # the inner / outer density ratio over the whole run
    whole = radial_density(inverse_square["spots"], inverse_square["pairs"], annulus_mm=5.0, window_s=4500.0)
    exp = injected(inverse_square, whole)
    inner, outer = whole.iloc[0], whole.iloc[-1]
    ratio = inner["density_per_mm2_s"] / outer["density_per_mm2_s"]
    err = ratio * np.hypot(inner["stderr"] / inner["density_per_mm2_s"], outer["stderr"] / outer["density_per_mm2_s"])
    assert exp[0] / exp[-1] > 2.5  # the profile is far from uniform ...
    assert abs(ratio - exp[0] / exp[-1]) < 2 * err  # ... and its contrast is recovered
    assert (ratio - 1) > 3 * err  # uniform is rejected


def test_half_masked_scene_equals_unmasked(uniform, half_masked):
    da = radial_density(uniform["spots"], uniform["pairs"], annulus_mm=5.0, window_s=3000.0)
    db = radial_density(half_masked["spots"], half_masked["pairs"], annulus_mm=5.0, window_s=3000.0)
    # the mask removes about half of the observed area, not half of the density
    frac = (db["observed_area_mm2"] / da["observed_area_mm2"]).to_numpy()
    assert np.all((frac > 0.4) & (frac < 0.6)), frac
    diff = (db["density_per_mm2_s"] - da["density_per_mm2_s"]) / np.hypot(db["stderr"], da["stderr"])
    assert np.all(np.abs(diff) < 3), diff
    check_recovered(half_masked, db)


def test_quarter_camera_equals_full_camera(tmp_path_factory):
    # the same cell (R0 = 2 mm, R = 12 mm) and rate, seen whole (cell axis at the image centre) or a
    # quarter of it (axis at the image corner, a 128 x 128 frame)
    rate = 2e-3 / 0.64 / DT
    full = run(tmp_path_factory, "full", shape=(256, 256), center=(128.0, 128.0), r_in=2.0, r_out=12.0,
               rate=rate, n_frames=151, seed=21)
    quarter = run(tmp_path_factory, "quarter", shape=(128, 128), center=(0.0, 0.0), r_in=2.0, r_out=12.0,
                  rate=rate, n_frames=401, seed=22)
    df = radial_density(full["spots"], full["pairs"], annulus_mm=2.5, window_s=1500.0)
    dq = radial_density(quarter["spots"], quarter["pairs"], annulus_mm=2.5, window_s=4000.0)
    assert len(df) == len(dq) == 4
    area = (dq["observed_area_mm2"] / df["observed_area_mm2"]).to_numpy()
    np.testing.assert_allclose(area, 0.25, atol=0.05)
    diff = (dq["density_per_mm2_s"] - df["density_per_mm2_s"]) / np.hypot(dq["stderr"], df["stderr"])
    assert np.all(np.abs(diff) < 3), diff
    check_recovered(full, df)
    check_recovered(quarter, dq)
