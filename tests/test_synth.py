"""Synthetic speckle and hot-spot ground truth (dwspipe.synth, ``dwspipe synth``)."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pandas as pd
import pytest
import tifffile
from hypothesis import given, settings
from hypothesis import strategies as st

from dwspipe.correlate import correlation_map
from dwspipe.errors import InputError
from dwspipe.io import read_parquet, read_provenance
from dwspipe.scene import Scene, load_scene
from dwspipe.schema import TRUTH
from dwspipe.synth import (
    AnalysedRegion,
    RateProfile,
    SpeckleParams,
    TabulatedRate,
    expected_count,
    rate_from_provenance,
    sample_spots,
    speckle_frames,
    synthesize,
)

# the paper's cell seen as one quadrant: axis just outside the top-left corner
QUADRANT = dict(pixel_size_um=100.0, center_px=(-6.0, -6.0), r_inner_mm=12.7, r_outer_mm=50.0)
NOISELESS = SpeckleParams(bit_depth=32, photons=1e9, read_noise_e=0.0)


def _quadrant_scene(**extra) -> Scene:
    return Scene().validated().with_overrides(**{**QUADRANT, **extra})


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# ---------------------------------------------------------------------------
# determinism
# ---------------------------------------------------------------------------


def test_same_seed_gives_byte_identical_output(tmp_path):
    kw = dict(n_frames=4, shape=(96, 80), seed=11, rate=2e-4, bit_depth=12)
    a = synthesize(tmp_path / "a", **kw)
    b = synthesize(tmp_path / "b", **kw)
    assert [f.name for f in a.frames] == [f.name for f in b.frames] == [f"frame_{k:05d}.tif" for k in range(4)]
    assert [_digest(f) for f in a.frames] == [_digest(f) for f in b.frames]
    pd.testing.assert_frame_equal(a.truth, b.truth)
    assert len(a.truth) > 0
    c = synthesize(tmp_path / "c", **{**kw, "seed": 12})
    assert _digest(c.frames[1]) != _digest(a.frames[1])


def test_bit_depth_does_not_change_the_spots_or_the_speckle(tmp_path):
    a = synthesize(tmp_path / "a", n_frames=3, shape=(64, 64), seed=5, rate=5e-4, bit_depth=8)
    b = synthesize(tmp_path / "b", n_frames=3, shape=(64, 64), seed=5, rate=5e-4, bit_depth=32)
    pd.testing.assert_frame_equal(a.truth, b.truth)
    fa = tifffile.imread(a.frames[2]).astype(float)
    fb = tifffile.imread(b.frames[2]).astype(float)
    assert np.corrcoef(fa.ravel(), fb.ravel())[0, 1] > 0.99


# ---------------------------------------------------------------------------
# speckle statistics
# ---------------------------------------------------------------------------


def _autocov_fwhm(frame: np.ndarray) -> tuple[float, float]:
    """FWHM of the normalised intensity autocovariance along x and y, pixels."""
    i = frame.astype(np.float64) - frame.mean()
    ac = np.fft.ifft2(np.abs(np.fft.fft2(i)) ** 2).real
    ac /= ac[0, 0]
    out = []
    for line in (ac[0, :16], ac[:16, 0]):
        k = int(np.argmax(line < 0.5))
        # linear interpolation between k-1 and k
        half = (k - 1) + (line[k - 1] - 0.5) / (line[k - 1] - line[k])
        out.append(2 * half)
    return out[0], out[1]


@pytest.mark.parametrize("grain", [2.2, 3.0, 4.0])
def test_speckle_grain_matches_the_pupil(grain):
    frame = next(speckle_frames((256, 256), 1, seed=3, params=SpeckleParams(speckle_px=grain, bit_depth=32,
                                                                               photons=1e9, read_noise_e=0)))
    fx, fy = _autocov_fwhm(frame)
    assert fx == pytest.approx(grain, rel=0.12)
    assert fy == pytest.approx(grain, rel=0.12)


def test_default_grain_is_between_2_and_4_px():
    frame = next(speckle_frames((256, 256), 1, seed=4, params=NOISELESS))
    assert all(2.0 <= f <= 4.0 for f in _autocov_fwhm(frame))


def test_fully_developed_speckle_statistics():
    frame = next(speckle_frames((512, 512), 1, seed=6, params=NOISELESS)).astype(np.float64)
    i = frame / frame.mean()
    # exponential intensity: contrast 1, P(I > x <I>) = exp(-x)
    assert i.std() == pytest.approx(1.0, abs=0.03)
    for x in (0.5, 1.0, 2.0, 3.0):
        assert (i > x).mean() == pytest.approx(math.exp(-x), rel=0.05)
    # the mean sits at mean_level of the full scale (1.0 for float32)
    assert frame.mean() == pytest.approx(NOISELESS.mean_level, rel=0.03)


def test_camera_noise_is_shot_plus_read_noise():
    # a uniform field is not speckle; test the noise model on two independent
    # renderings of the same frame instead: their difference is pure noise
    p = SpeckleParams(bit_depth=32, photons=400.0, read_noise_e=10.0, background_gI=0.999999)
    f0, f1 = list(speckle_frames((256, 256), 2, seed=8, params=p))
    scale = p.mean_level / p.photons  # float32 value per electron
    e0, e1 = f0 / scale, f1 / scale
    lam = 0.5 * (e0 + e1)
    d = e1 - e0
    bright = lam > 800
    # var(d) = 2 (lambda + read^2) for the nearly unchanged speckle
    ratio = d[bright].var() / (2 * (lam[bright].mean() + p.read_noise_e**2))
    assert ratio == pytest.approx(1.0, rel=0.1)
    dark = lam < 20
    ratio_dark = d[dark].var() / (2 * (lam[dark].mean() + p.read_noise_e**2))
    assert ratio_dark == pytest.approx(1.0, rel=0.15)


# ---------------------------------------------------------------------------
# g_I of the background and inside hot spots
# ---------------------------------------------------------------------------


def _box_centres(shape, box=16):
    ny, nx = shape[0] // box, shape[1] // box
    return np.meshgrid(box * (np.arange(nx) + 0.5), box * (np.arange(ny) + 0.5))


def test_background_gI_in_range_everywhere():
    frames = list(speckle_frames((512, 512), 8, seed=21, params=SpeckleParams()))
    g = np.concatenate([correlation_map(a, b, box=16).ravel() for a, b in zip(frames[:-1], frames[1:])])
    assert g.size == 7 * 32 * 32
    assert 0.99 <= np.median(g) <= 0.998
    assert g.min() > 0.95


@pytest.mark.parametrize("bit_depth", [8, 16])
def test_hot_spot_decorrelates_its_pair_only(bit_depth):
    shape = (512, 512)
    # non-overlapping disks of 1.5 .. 3 boxes at fixed places, in pairs 2 and 3
    spots = pd.DataFrame({
        "frame": [2, 2, 2, 2, 3, 3, 3],
        "x_px": [60.0, 250.3, 420.0, 130.0, 300.0, 100.0, 430.0],
        "y_px": [70.0, 90.0, 300.7, 400.0, 300.0, 180.0, 100.0],
        "radius_px": [24.0, 36.0, 48.0, 30.0, 40.0, 24.0, 28.0],
    })
    frames = list(speckle_frames(shape, 5, spots, seed=31, params=SpeckleParams(bit_depth=bit_depth)))
    bx, by = _box_centres(shape)
    inside_g, far_g = [], []
    for k in range(1, 5):
        g = correlation_map(frames[k - 1], frames[k], box=16)
        near = np.zeros(g.shape, dtype=bool)
        for s in spots.itertuples():
            d = np.hypot(bx - s.x_px, by - s.y_px)
            # boxes entirely inside the disk, with a margin of one speckle PSF
            covered = d <= s.radius_px - 8 * math.sqrt(2) - 2
            if s.frame == k:
                inside_g.append(g[covered])
            near |= d <= s.radius_px + 8 * math.sqrt(2) + 4
        # the boxes not touched by a spot of THIS pair are background, including
        # the places of the previous pair's spots (the change is permanent)
        this = np.zeros(g.shape, dtype=bool)
        for s in spots[spots.frame == k].itertuples():
            this |= np.hypot(bx - s.x_px, by - s.y_px) <= s.radius_px + 8 * math.sqrt(2) + 4
        far_g.append(g[~this])
        assert near.any()
    inside = np.concatenate(inside_g)
    far = np.concatenate(far_g)
    assert inside.size >= 30
    assert np.median(np.abs(inside)) < 0.1
    assert np.quantile(inside, 0.95) < 0.3
    assert inside.max() < 0.5  # every covered box is detected at threshold 0.5
    assert far.min() > 0.95
    assert 0.99 <= np.median(far) <= 0.998


# ---------------------------------------------------------------------------
# the spatial-temporal sampler
# ---------------------------------------------------------------------------


def _chi2_ok(counts, expected):
    counts, expected = np.asarray(counts, float), np.asarray(expected, float)
    z = (counts - expected) / np.sqrt(expected)
    return np.all(np.abs(z) < 3.5), z


@pytest.mark.parametrize(("radial", "base"), [("uniform", 2e-3), ("r^-2", 6e-3), ("power:1", 1e-3)])
def test_sampler_follows_radial_profile(radial, base):
    scene = _quadrant_scene()
    region = AnalysedRegion.from_scene((512, 512), scene)
    rate = RateProfile.parse(base, radial, "constant", r0_mm=12.7)
    truth, stats = sample_spots(region, rate, n_frames=401, frame_interval_s=10.0, seed=1, overlap="allow")
    assert stats["n_spots"] == len(truth) == stats["n_thinned"]
    edges = np.arange(12.7, 50.0 + 5.0, 5.0)
    edges[-1] = 50.0 + 1e-9
    counts = np.histogram(truth["r_mm"], bins=edges)[0]
    exp = [expected_count(rate, region, t_start_s=0, t_end_s=4000, r_min_mm=a, r_max_mm=b)
           for a, b in zip(edges[:-1], edges[1:])]
    assert sum(exp) > 5000
    ok, z = _chi2_ok(counts, exp)
    assert ok, z
    chi2 = float((z**2).sum())
    assert chi2 < len(z) + 4 * math.sqrt(2 * len(z)), (chi2, z)
    total = expected_count(rate, region, t_start_s=0, t_end_s=4000)
    assert abs(len(truth) - total) < 3.5 * math.sqrt(total)


@pytest.mark.parametrize("temporal", ["constant", "exp:1500", "log-creep:300"])
def test_sampler_follows_temporal_profile(temporal):
    region = AnalysedRegion.from_scene((256, 256), _quadrant_scene(r_outer_mm=30.0))
    rate = RateProfile.parse(1e-2, "uniform", temporal)
    truth, _ = sample_spots(region, rate, n_frames=401, frame_interval_s=10.0, seed=2, overlap="allow")
    edges = np.linspace(0, 4000, 9)
    counts = np.histogram(truth["t_event_s"], bins=edges)[0]
    exp = [expected_count(rate, region, t_start_s=a, t_end_s=b) for a, b in zip(edges[:-1], edges[1:])]
    assert min(exp) > 100
    ok, z = _chi2_ok(counts, exp)
    assert ok, z
    # pair bookkeeping: the spot belongs to the pair whose interval holds its time
    assert (truth["t_s"] == truth["frame"] * 10.0).all()
    assert ((truth["t_event_s"] > truth["t_s"] - 10.0) & (truth["t_event_s"] <= truth["t_s"])).all()


def test_sampler_respects_the_mask_and_the_density_normalisation():
    mask = np.ones((512, 512), np.uint8)
    mask[:, 256:] = 0
    full = AnalysedRegion.from_scene((512, 512), _quadrant_scene())
    half = AnalysedRegion.from_scene((512, 512), _quadrant_scene(), mask=mask)
    assert 0.3 < half.area / full.area < 0.7
    rate = RateProfile.parse(2e-3, "uniform", "constant")
    densities = []
    for region in (full, half):
        truth, st_ = sample_spots(region, rate, n_frames=301, frame_interval_s=10.0, seed=3, overlap="allow")
        assert region.contains(truth["x_px"], truth["y_px"]).all()
        assert st_["region_area"] == pytest.approx(region.area)
        n = len(truth)
        densities.append((n / (region.area * 3000.0), math.sqrt(n) / (region.area * 3000.0)))
    for d, s in densities:
        assert abs(d - 2e-3) < 3.5 * s
    assert (truth["x_px"] < 256).all()


def test_callable_rate_gives_the_same_process_as_the_builtin():
    region = AnalysedRegion.from_scene((512, 512), _quadrant_scene())
    builtin = RateProfile.parse(3e-3, "r^-2", "exp:2000", r0_mm=12.7)

    def fn(r_mm, t_s):
        return 3e-3 * (12.7 / r_mm) ** 2 * np.exp(-t_s / 2000.0)

    np.testing.assert_allclose(fn(np.array([13.0, 40.0]), np.array([0.0, 700.0])),
                               builtin(np.array([13.0, 40.0]), np.array([0.0, 700.0])))
    truth, stats = sample_spots(region, fn, n_frames=301, frame_interval_s=10.0, seed=4, overlap="allow")
    total = expected_count(builtin, region, t_start_s=0, t_end_s=3000)
    assert abs(len(truth) - total) < 3.5 * math.sqrt(total)
    inner = (truth["r_mm"] < 20).sum()
    exp_inner = expected_count(builtin, region, t_start_s=0, t_end_s=3000, r_max_mm=20)
    assert abs(inner - exp_inner) < 3.5 * math.sqrt(exp_inner)
    assert stats["rate_max"] >= 3e-3


def test_overlap_rejection_keeps_spots_of_one_pair_apart():
    region = AnalysedRegion.from_scene((512, 512), _quadrant_scene())
    rate = RateProfile.parse(3e-3, "r^-2", "constant", r0_mm=12.7)
    truth, stats = sample_spots(region, rate, n_frames=31, frame_interval_s=10.0, seed=5)
    assert stats["n_rejected_overlap"] > 0
    assert stats["n_spots"] + stats["n_rejected_overlap"] == stats["n_thinned"]
    gap = 2 * 16
    for _, grp in truth.groupby("frame"):
        x, y, r = grp["x_px"].to_numpy(), grp["y_px"].to_numpy(), grp["radius_px"].to_numpy()
        d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
        need = r[:, None] + r[None, :] + gap
        np.fill_diagonal(d, np.inf)
        assert (d >= need).all()
    assert truth["radius_px"].between(1.5 * 16, 3.0 * 16).all()


def test_deferral_keeps_every_spot_and_the_radial_profile():
    region = AnalysedRegion.from_scene((512, 512), _quadrant_scene())
    rate = RateProfile.parse(1e-3, "r^-2", "constant", r0_mm=12.7)
    kw = dict(n_frames=401, frame_interval_s=10.0, seed=6)
    allowed, _ = sample_spots(region, rate, overlap="allow", **kw)
    rejected, st_r = sample_spots(region, rate, overlap="reject", **kw)
    deferred, st_d = sample_spots(region, rate, overlap="defer", **kw)
    assert st_d["n_deferred"] > 0.1 * len(allowed)  # crowded enough to matter
    assert st_d["n_spots"] + st_d["n_dropped_at_end"] == len(allowed)
    assert st_d["n_dropped_at_end"] < 0.01 * len(allowed)
    # the same drawn spots; deferral only delays them, by whole intervals
    merged = deferred.merge(allowed, on=["x_px", "y_px", "radius_px", "t_event_s"], suffixes=("", "_drawn"))
    assert len(merged) == len(deferred)
    assert (merged["frame"] >= merged["frame_drawn"]).all()
    assert (merged["t_s"] >= merged["t_event_s"]).all()
    assert deferred["frame"].is_monotonic_increasing
    for df in (rejected, deferred):
        for _, grp in df.groupby("frame"):
            x, y, r = grp["x_px"].to_numpy(), grp["y_px"].to_numpy(), grp["radius_px"].to_numpy()
            d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
            np.fill_diagonal(d, np.inf)
            assert (d >= r[:, None] + r[None, :] + 32).all()
    # rejection thins the crowded inner annulus; deferral keeps the profile
    inner = lambda df: int((df["r_mm"] < 17.7).sum())  # noqa: E731
    exp_inner = expected_count(rate, region, t_start_s=0, t_end_s=4000, r_max_mm=17.7)
    assert abs(inner(deferred) - exp_inner) < 3.5 * math.sqrt(exp_inner)
    assert inner(rejected) < exp_inner - 5 * math.sqrt(exp_inner)


@settings(max_examples=25, deadline=None)
@given(
    n_frames=st.integers(2, 12),
    dt=st.floats(0.5, 30.0),
    rate=st.floats(1e-5, 5e-3),
    lo=st.floats(0.5, 2.0),
    span=st.floats(0.0, 1.5),
    seed=st.integers(0, 2**32 - 1),
)
def test_sampler_invariants(n_frames, dt, rate, lo, span, seed):
    region = AnalysedRegion.from_scene((256, 256), _quadrant_scene())
    truth, stats = sample_spots(region, rate, n_frames=n_frames, frame_interval_s=dt, seed=seed,
                                spot_radius_boxes=(lo, lo + span))
    assert list(truth.columns[:4]) == list(TRUTH)
    assert truth["frame"].between(1, n_frames - 1).all()
    assert region.contains(truth["x_px"], truth["y_px"]).all()
    assert truth["radius_px"].between(lo * 16 - 1e-9, (lo + span) * 16 + 1e-9).all()
    np.testing.assert_allclose(truth["r_mm"], region.r_mm(truth["x_px"], truth["y_px"]))
    assert (truth["t_event_s"].diff().dropna() >= 0).all()
    assert stats["n_spots"] == len(truth)


def test_sampler_rejects_a_too_small_rate_max():
    region = AnalysedRegion.from_scene((256, 256), _quadrant_scene())
    with pytest.raises(InputError, match="rate_max"):
        sample_spots(region, 1e-2, n_frames=50, frame_interval_s=10.0, seed=1, rate_max=1e-3)


def test_pixels_only_rate_is_per_px2():
    region = AnalysedRegion.from_scene((128, 128), None)
    assert not region.has_geometry and region.area == 128 * 128
    truth, _ = sample_spots(region, 1e-5, n_frames=201, frame_interval_s=10.0, seed=9, overlap="allow")
    exp = 1e-5 * 128 * 128 * 2000
    assert abs(len(truth) - exp) < 3.5 * math.sqrt(exp)
    assert truth["r_mm"].isna().all()


def test_tabulated_rate_interpolates():
    tab = TabulatedRate((10.0, 20.0), (0.0, 100.0), ((1.0, 3.0), (2.0, 4.0)))
    np.testing.assert_allclose(tab(np.array([10.0, 20.0, 15.0, 15.0, 99.0]), np.array([0.0, 100.0, 50.0, 0.0, 1e9])),
                               [1.0, 4.0, 2.5, 1.5, 4.0])


# ---------------------------------------------------------------------------
# files: frames, dtypes, scene, mask, truth
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(("bit_depth", "dtype", "full"), [(8, np.uint8, 255), (12, np.uint16, 4095),
                                                          (16, np.uint16, 65535), (32, np.float32, 1.0)])
def test_bit_depths_and_dtypes(tmp_path, bit_depth, dtype, full):
    res = synthesize(tmp_path / "s", n_frames=2, shape=(64, 48), seed=2, bit_depth=bit_depth)
    f = tifffile.imread(res.frames[0])
    assert f.dtype == dtype and f.shape == (64, 48)
    assert f.max() <= full
    assert f.mean() == pytest.approx(0.1 * full, rel=0.15)
    if bit_depth != 32:
        assert f.max() > 0.5 * full  # speckle reaches well into the range


@pytest.mark.parametrize("bit_depth", [8, 16])
def test_png_frames(tmp_path, bit_depth):
    import cv2

    a = synthesize(tmp_path / "p", n_frames=3, shape=(40, 56), seed=7, bit_depth=bit_depth, fmt="png")
    b = synthesize(tmp_path / "t", n_frames=3, shape=(40, 56), seed=7, bit_depth=bit_depth)
    assert [f.suffix for f in a.frames] == [".png"] * 3
    for fp, ft in zip(a.frames, b.frames):
        img = cv2.imread(str(fp), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(img, tifffile.imread(ft))


@pytest.mark.parametrize("compress", [False, True])
def test_stack_and_compression(tmp_path, compress):
    single = synthesize(tmp_path / "a", n_frames=4, shape=(48, 48), seed=3, rate=1e-4)
    stack = synthesize(tmp_path / "b", n_frames=4, shape=(48, 48), seed=3, rate=1e-4, stack=True, compress=compress)
    assert [f.name for f in stack.frames] == ["frames.tif"]
    data = tifffile.imread(stack.frames[0])
    assert data.shape == (4, 48, 48)
    with tifffile.TiffFile(stack.frames[0]) as tf:
        assert len(tf.pages) == 4
    for k, f in enumerate(single.frames):
        np.testing.assert_array_equal(data[k], tifffile.imread(f))
    if compress:
        comp = synthesize(tmp_path / "c", n_frames=4, shape=(48, 48), seed=3, rate=1e-4, compress=True)
        for f, g in zip(single.frames, comp.frames):
            np.testing.assert_array_equal(tifffile.imread(f), tifffile.imread(g))


def test_scene_mask_and_truth_files(tmp_path):
    import cv2

    mask = np.ones((256, 256), np.uint8)
    mask[100:130, :] = 0  # a reflection strip
    res = synthesize(tmp_path / "s", n_frames=6, shape=(256, 256), seed=4, rate=2e-3,
                     radial_profile="r^-2", temporal_profile="exp:100", mask=mask,
                     window_s=20.0, annulus_mm=2.5, frame_interval_s=5.0,
                     **{**QUADRANT, "r_outer_mm": 25.0})
    out = res.out_dir
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"frame_{k:05d}.tif" for k in range(6)] + ["scene.toml", "mask.png", "truth.parquet"])
    sc = load_scene(out / "scene.toml")
    assert sc.camera.pixel_size_um == 100.0 and sc.camera.frame_interval_s == 5.0
    assert sc.cell.center_px == (-6.0, -6.0) and sc.cell.r_inner_mm == 12.7 and sc.cell.r_outer_mm == 25.0
    assert sc.density.window_s == 20.0 and sc.density.annulus_mm == 2.5
    assert sc.analysis.mask == str(out / "mask.png")
    m = cv2.imread(sc.analysis.mask, cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(m != 0, mask != 0)
    truth = read_parquet(out / "truth.parquet")
    assert list(truth.columns) == [*TRUTH, "t_s", "t_event_s", "r_mm", "x_obs_px", "y_obs_px", "observed_fraction"]
    assert dict(truth.dtypes.astype(str))["frame"] == "int64"
    pd.testing.assert_frame_equal(truth, res.truth)
    region = AnalysedRegion.from_scene((256, 256), sc, mask=m)
    assert region.contains(truth["x_px"], truth["y_px"]).all()
    prov = read_provenance(out / "truth.parquet")
    assert prov["command"] == "synth" and prov["seed"] == 4
    assert prov["sampler"]["n_spots"] == len(truth)
    assert prov["sampler"]["region_area"] == pytest.approx(region.area)
    rate = rate_from_provenance(prov)
    assert rate(np.array(25.4), np.array(100.0)) == pytest.approx(2e-3 * 0.25 * math.exp(-1))


def test_callable_rate_is_tabulated_in_the_provenance(tmp_path):
    def fn(r_mm, t_s):
        return 1e-3 * (12.7 / r_mm) * (1 + np.cos(t_s / 20.0)) / 2

    res = synthesize(tmp_path / "s", n_frames=5, shape=(128, 128), seed=4, rate=fn,
                     **{**QUADRANT, "r_outer_mm": 18.0})
    rate = rate_from_provenance(read_provenance(res.truth_path))
    assert isinstance(rate, TabulatedRate)
    r = np.array([14.0, 16.0])
    t = np.array([0.0, 20.0])
    np.testing.assert_allclose(rate(r, t), fn(r, t), rtol=0.02)


def test_empty_truth_keeps_the_schema(tmp_path):
    res = synthesize(tmp_path / "s", n_frames=3, shape=(32, 32), seed=1)
    truth = read_parquet(res.truth_path)
    assert len(truth) == 0
    assert list(truth.columns) == [*TRUTH, "t_s", "t_event_s", "r_mm", "x_obs_px", "y_obs_px", "observed_fraction"]
    assert truth["frame"].dtype == np.int64 and truth["x_px"].dtype == np.float64


def test_overwrite_replaces_and_refusal_leaves_it_alone(tmp_path):
    out = tmp_path / "s"
    a = synthesize(out, n_frames=2, shape=(32, 32), seed=1)
    before = _digest(a.frames[1])
    with pytest.raises(InputError, match="not empty"):
        synthesize(out, n_frames=3, shape=(32, 32), seed=2)
    assert _digest(a.frames[1]) == before and len(list(out.glob("frame_*"))) == 2
    b = synthesize(out, n_frames=3, shape=(32, 32), seed=2, overwrite=True)
    assert len(list(out.glob("frame_*"))) == 3 and _digest(b.frames[1]) != before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]  # no temporary folders left
    (tmp_path / "empty").mkdir()
    synthesize(tmp_path / "empty", n_frames=2, shape=(32, 32), seed=1)  # an empty folder is fine


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(n_frames=1), "n_frames"),
        (dict(shape=(8, 64)), "shape"),
        (dict(shape=(64,)), "shape"),
        (dict(seed=-1), "seed"),
        (dict(bit_depth=10), "bit_depth"),
        (dict(bit_depth=32, fmt="png"), "PNG"),
        (dict(fmt="jpg"), "fmt"),
        (dict(rate=-1.0), "rate"),
        (dict(rate=1e-4, radial_profile="r^-3"), "radial profile"),
        (dict(rate=1e-4, radial_profile="r^-2"), "geometry|pixel_size_um"),
        (dict(rate=1e-4, temporal_profile="exp:-5"), "temporal profile"),
        (dict(rate=1e-4, temporal_profile="sin:5"), "temporal profile"),
        (dict(rate=lambda r, t: -1.0 + 0 * t), "rate"),
        (dict(rate=lambda r, t: 1 / 0), "callable failed"),
        (dict(rate=lambda r, t: 1e-4, radial_profile="r^-2"), "callable"),
        (dict(mask=np.ones((10, 10))), "mask"),
        (dict(mask=np.zeros((64, 64))), "mask"),
        (dict(spot_radius_boxes=(2.0, 1.0)), "spot_radius_boxes"),
        (dict(overlap="merge"), "overlap"),
        (dict(params=SpeckleParams(speckle_px=1.0)), "speckle_px"),
        (dict(params=SpeckleParams(background_gI=1.0)), "background_gI"),
        (dict(params=SpeckleParams(mean_level=1.5)), "mean_level"),
        (dict(pixel_size_um=-3.0), "pixel_size_um"),
        (dict(box_px=128), "box_px"),
        (dict(no_such_key=1), "unknown scene key"),
    ],
)
def test_bad_input(tmp_path, kwargs, match):
    base = dict(n_frames=3, shape=(64, 64), seed=1)
    with pytest.raises(InputError, match=match):
        synthesize(tmp_path / "out", **{**base, **kwargs})
    assert list(tmp_path.iterdir()) == []  # nothing written


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


@pytest.fixture
def cli():
    import dwspipe.cli as cli_mod

    assert "synth" in cli_mod.COMMANDS
    return cli_mod.main


def test_cli_writes_a_sequence(tmp_path, cli, capsys):
    out = tmp_path / "seq"
    rc = cli(["synth", str(out), "--frames", "4", "--shape", "128", "128", "--seed", "3", "--bit-depth", "8",
              "--rate-per-mm2-s", "2e-3", "--radial-profile", "r^-2", "--temporal-profile", "log-creep:30",
              "--pixel-size-um", "100", "--center-px", "-6", "-6", "--r-inner-mm", "2", "--r-outer-mm", "12",
              "--frame-interval-s", "5", "--window-s", "10", "--mask-half", "--stack"])
    assert rc == 0
    assert "hot spots" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["frames.tif", "mask.png", "scene.toml", "truth.parquet"]
    assert tifffile.imread(out / "frames.tif").dtype == np.uint8
    sc = load_scene(out / "scene.toml")
    assert sc.cell.r_inner_mm == 2.0 and sc.density.window_s == 10.0 and sc.camera.frame_interval_s == 5.0
    prov = read_provenance(out / "truth.parquet")
    assert prov["rate"] == {"kind": "builtin", "base": 2e-3, "radial": "r^-2", "temporal": "log-creep:30",
                            "r0_mm": 2.0}


def test_cli_reads_a_scene_and_flags_override_it(tmp_path, cli):
    scene = tmp_path / "scene.toml"
    scene.write_text("[camera]\npixel_size_um = 50.0\nframe_interval_s = 2.0\n"
                     "[cell]\ncenter_px = [0.0, 0.0]\nr_inner_mm = 1.0\nr_outer_mm = 5.0\n")
    rc = cli(["synth", str(tmp_path / "o"), "--frames", "3", "--shape", "96", "96", "--seed", "1",
              "--scene", str(scene), "--frame-interval-s", "4", "--rate-per-mm2-s", "1e-3"])
    assert rc == 0
    sc = load_scene(tmp_path / "o" / "scene.toml")
    assert sc.camera.pixel_size_um == 50.0 and sc.camera.frame_interval_s == 4.0 and sc.cell.r_outer_mm == 5.0


@pytest.mark.parametrize(
    "argv",
    [
        ["--frames", "1", "--shape", "64", "64", "--seed", "1"],
        ["--frames", "3", "--shape", "64", "64", "--seed", "1", "--rate-per-mm2-s", "1e-3"],
        ["--frames", "3", "--shape", "64", "64", "--seed", "1", "--pixel-size-um", "10", "--rate-per-px2-s", "1"],
        ["--frames", "3", "--shape", "64", "64", "--seed", "1", "--radial-profile", "r^-2", "--rate-per-px2-s", "1"],
        ["--frames", "3", "--shape", "64", "64", "--seed", "1", "--bit-depth", "32", "--png"],
        ["--frames", "3", "--shape", "64", "64", "--seed", "1", "--temporal-profile", "exp:x"],
        ["--frames", "3", "--shape", "64", "64", "--seed", "1", "--scene", "missing.toml"],
        ["--frames", "3", "--shape", "64", "64", "--seed", "1", "--mask", "missing.png"],
        ["--frames", "3", "--shape", "64", "64", "--seed", "1", "--frame-times", "t.csv"],
        ["--frames", "3", "--shape", "64", "64", "--seed", "1", "--bit-depth", "10"],
        ["--frames", "3", "--shape", "64", "--seed", "1"],
    ],
)
def test_cli_bad_input_exits_2_with_one_line(tmp_path, cli, capsys, argv):
    rc = None
    try:
        rc = cli(["synth", str(tmp_path / "o"), *argv])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dwspipe: error:") and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
    assert [p for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_python_m_dwspipe_synth(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "dwspipe", "synth", str(out), "--frames", "2", "--shape", "32", "32",
                        "--seed", "1"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (out / "truth.parquet").is_file()
    r = subprocess.run([sys.executable, "-m", "dwspipe", "synth", str(out), "--frames", "2", "--shape", "32", "32",
                        "--seed", "1"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1


def test_cli_refuses_a_non_empty_out_dir(tmp_path, cli, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert cli(["synth", str(out), "--frames", "2", "--shape", "32", "32", "--seed", "1"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "x"
    assert cli(["synth", str(out), "--frames", "2", "--shape", "32", "32", "--seed", "1", "--overwrite"]) == 0
    assert not (out / "keep.txt").exists()


def test_scene_toml_round_trips_every_section(tmp_path):
    from dwspipe.synth import write_scene_toml

    src = tmp_path / "in.toml"
    src.write_text(
        "[camera]\npixel_size_um = 23.0\nframe_interval_s = 10.0\n"
        "[cell]\ncenter_px = [-3.5, 700.0]\nr_inner_mm = 12.7\nr_outer_mm = 50.0\n"
        "[analysis]\nbox_px = 8\nthreshold = 0.4\nmin_boxes = 2\nconnectivity = 4\n"
        "[density]\nannulus_mm = 2.5\nwindow_s = 1000.0\n"
        "[protocol]\nsigma0_pa = 1000.0\ndelta_pa = 10.0\nf_sigma_hz = 0.1\nwaveform = \"triangular\"\n"
        "modulation_start_s = 1500.0\n"
        "[model]\na = 1.0\nsigma_d_pa = 1250.0\nf0 = 1.0\ntime_scale_s = 100.0\n"
    )
    sc = load_scene(src)
    out = write_scene_toml(tmp_path / "out.toml", sc)
    again = load_scene(out)
    for sec in ("camera", "cell", "analysis", "density", "protocol", "model", "mechanics"):
        assert getattr(again, sec) == getattr(sc, sec), sec
