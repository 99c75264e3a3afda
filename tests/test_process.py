import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import tifffile

import dwspipe
from conftest import speckle_frames, write_frames
from dwspipe.cli import main
from dwspipe.io import read_provenance
from dwspipe.pipeline import output_paths
from dwspipe.schema import BOXES, PAIRS, SPOTS

SCENE = """
[camera]
pixel_size_um = 100.0
frame_interval_s = 10.0
[cell]
center_px = [0.0, 0.0]
r_inner_mm = 2.0
r_outer_mm = 30.0
[analysis]
box_px = 16
threshold = 0.5
"""


@pytest.fixture
def seqdir(tmp_path, rng):
    hot = {2: [(slice(32, 64), slice(48, 80))], 4: [(slice(80, 112), slice(16, 48))]}
    frames = speckle_frames(rng, 6, (128, 160), hot=hot)
    d = tmp_path / "frames"
    write_frames(d, frames)
    (d / "scene.toml").write_text(SCENE)
    return d


def dtypes(df):
    return {c: str(t) for c, t in df.dtypes.items()}


def test_process_api_finds_injected_spots(seqdir):
    spots, pairs = dwspipe.process(seqdir)
    assert list(spots.frame) == [2, 4]
    np.testing.assert_allclose(spots[["x_px", "y_px"]].to_numpy(), [[64, 48], [32, 96]], atol=8)
    assert (spots.n_boxes == 4).all()
    assert list(pairs.frame) == [1, 2, 3, 4, 5] and list(pairs.n_spots) == [0, 1, 0, 1, 0]
    np.testing.assert_allclose(pairs.t_s, [10, 20, 30, 40, 50])
    np.testing.assert_allclose(pairs.dt_s, 10.0)
    assert (pairs.gI_median > 0.9).all() and not pairs.excluded.any()
    assert spots.r_mm.notna().all()
    np.testing.assert_allclose(spots.r_mm, np.hypot(spots.x_px, spots.y_px) * 0.1)
    assert spots.attrs["dwspipe"]["frame_shape"] == [128, 160]


def test_cli_writes_three_tables_with_provenance(seqdir, tmp_path, capsys):
    out = tmp_path / "out" / "spots.parquet"
    out.parent.mkdir()
    assert main(["process", str(seqdir), "--out", str(out), "--quiet", "--maps", str(tmp_path / "m.tif")]) == 0
    paths = output_paths(out)
    spots = pd.read_parquet(paths["spots"])
    pairs = pd.read_parquet(paths["pairs"])
    boxes = pd.read_parquet(paths["boxes"])
    assert dtypes(spots) == SPOTS
    assert dtypes(pairs.drop(columns="undefined_boxes")) == {k: v for k, v in PAIRS.items() if k != "undefined_boxes"}
    assert dtypes(boxes) == BOXES
    prov = read_provenance(out)
    assert prov["n_frames"] == 6 and prov["scene"]["cell"]["r_outer_mm"] == 30.0
    assert prov["dependencies"]["numpy"] and prov["created_utc"].endswith("+00:00")
    assert json.loads(json.dumps(prov)) == prov
    maps = tifffile.imread(tmp_path / "m.tif")
    assert maps.shape == (5, 8, 10) and maps.dtype == np.float32
    # analysed boxes are those whose centre lies in the annulus 2..30 mm
    r = np.hypot(boxes.x_px, boxes.y_px) * 0.1
    assert ((r >= 2) & (r <= 30)).all()
    assert np.isnan(maps[0][~np.isin(np.arange(80).reshape(8, 10), boxes.flat)]).all()
    assert not list(tmp_path.glob("out/.*tmp*"))
    # ordinary permissions (mkstemp's 0o600 is not left on the outputs)
    from dwspipe.io import current_umask

    for p in paths.values():
        assert p.stat().st_mode & 0o777 == 0o666 & ~current_umask()


def test_empty_result_keeps_schema(tmp_path, rng):
    write_frames(tmp_path / "f", speckle_frames(rng, 3, (64, 64)))
    spots, pairs = dwspipe.process(tmp_path / "f", center_px=(0, 0), pixel_size_um=50.0)
    assert len(spots) == 0 and dtypes(spots) == SPOTS and len(pairs) == 2


def test_global_decorrelation_is_excluded(tmp_path, rng):
    frames = speckle_frames(rng, 4, (64, 64), hot={2: [(slice(0, 64), slice(0, 64))]})
    write_frames(tmp_path / "f", frames)
    spots, pairs = dwspipe.process(tmp_path / "f", center_px=(0, 0), pixel_size_um=50.0)
    assert list(pairs.excluded) == [False, True, False]
    assert pairs.n_spots.tolist() == [0, 0, 0] and len(spots) == 0
    assert pairs.hot_fraction.iloc[1] > 0.9
    # a looser exclusion keeps the spot
    spots, pairs = dwspipe.process(tmp_path / "f", center_px=(0, 0), pixel_size_um=50.0, exclude_fraction=1.0)
    assert not pairs.excluded.any() and len(spots) == 1


def test_no_scene_warns_once_and_reports_pixels(tmp_path, rng):
    write_frames(tmp_path / "f", speckle_frames(rng, 3, (64, 64), hot={1: [(slice(0, 32), slice(0, 32))]}))
    with pytest.warns(dwspipe.errors.DwspipeWarning, match="pixels only") as rec:
        spots, _ = dwspipe.process(tmp_path / "f")
    assert len(rec) == 1
    assert len(spots) == 1 and np.isnan(spots.r_mm).all() and spots.x_px.notna().all()


def test_constant_boxes_are_undefined_not_counted(tmp_path, rng):
    frames = speckle_frames(rng, 3, (64, 64))
    for f in frames:
        f[:16, :16] = 65535  # saturated box: zero variance -> NaN, never hot
    write_frames(tmp_path / "f", frames)
    spots, pairs = dwspipe.process(tmp_path / "f", center_px=(0, 0), pixel_size_um=50.0)
    assert len(spots) == 0
    assert (pairs.n_valid_boxes == 15).all()
    assert [list(u) for u in pairs.undefined_boxes] == [[0], [0]]


def test_mask_restricts_analysed_boxes(tmp_path, rng):
    import cv2

    frames = speckle_frames(rng, 3, (64, 64), hot={1: [(slice(0, 32), slice(0, 32))]})
    d = tmp_path / "f"
    write_frames(d, frames)
    mask = np.zeros((64, 64), np.uint8)
    mask[:, 32:] = 255
    cv2.imwrite(str(d / "mask.png"), mask)
    spots, pairs = dwspipe.process(d, mask=d / "mask.png", center_px=(0, 0), pixel_size_um=50.0)
    assert len(spots) == 0 and (pairs.n_valid_boxes == 8).all()
    assert len(pairs) == 2  # the mask file in the frames folder is not a frame


# --- bad input: exit 2, one line naming the culprit, nothing written --------------------------


def _bad(tmp_path, capsys, argv, words):
    out = tmp_path / "o.parquet"
    # a scene is given so that no "pixels only" warning precedes the error; argv's flags come later and win
    rc = main(["process", "--center-px", "0", "0", "--pixel-size-um", "50", *argv, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("dwspipe: error:"), err
    for w in words:
        assert w in err[0], err
    assert not out.exists() and not list(tmp_path.glob(".o.parquet*"))
    assert not list(tmp_path.glob("o.*.parquet"))


def test_bad_missing_and_empty_dir(tmp_path, capsys):
    _bad(tmp_path, capsys, [str(tmp_path / "nope")], ["nope", "no such"])
    (tmp_path / "empty").mkdir()
    _bad(tmp_path, capsys, [str(tmp_path / "empty")], ["empty", "no frames found"])


def test_bad_frames(tmp_path, capsys, rng):
    write_frames(tmp_path / "one", [np.zeros((32, 32), np.uint8)])
    _bad(tmp_path, capsys, [str(tmp_path / "one")], ["at least two"])
    write_frames(tmp_path / "shape", [np.zeros((32, 32), np.uint8), np.zeros((32, 48), np.uint8)])
    _bad(tmp_path, capsys, [str(tmp_path / "shape")], ["f1.tif", "shape"])
    write_frames(tmp_path / "dt", [np.zeros((32, 32), np.uint8), np.zeros((32, 32), np.uint16)])
    _bad(tmp_path, capsys, [str(tmp_path / "dt")], ["f1.tif", "dtype"])
    d = tmp_path / "rgb"
    d.mkdir()
    tifffile.imwrite(d / "a0.tif", np.zeros((32, 32, 3), np.uint8), photometric="rgb")
    tifffile.imwrite(d / "a1.tif", np.zeros((32, 32, 3), np.uint8), photometric="rgb")
    _bad(tmp_path, capsys, [str(d)], ["a0.tif", "RGB"])
    frames = speckle_frames(rng, 3, (32, 32))
    paths = write_frames(tmp_path / "trunc", frames)
    data = paths[1].read_bytes()
    paths[1].write_bytes(data[: len(data) // 3])
    _bad(tmp_path, capsys, [str(tmp_path / "trunc")], ["f1.tif", "truncated"])


def test_bad_parameters(tmp_path, capsys, rng):
    import cv2

    d = tmp_path / "f"
    write_frames(d, speckle_frames(rng, 3, (32, 32)))
    cv2.imwrite(str(tmp_path / "mask.png"), np.ones((16, 16), np.uint8))
    _bad(tmp_path, capsys, [str(d), "--mask", str(tmp_path / "mask.png")], ["mask", "shape"])
    _bad(tmp_path, capsys, [str(d), "--box-px", "64"], ["box_px", "larger than the frame"])
    _bad(tmp_path, capsys, [str(d), "--threshold", "1.5"], ["threshold", "(-1, 1]"])
    _bad(tmp_path, capsys, [str(d), "--threshold", "-1"], ["threshold"])
    _bad(tmp_path, capsys, [str(d), "--pixel-size-um", "0"], ["pixel_size_um", "positive"])
    _bad(tmp_path, capsys, [str(d), "--frame-interval-s", "-10"], ["frame_interval_s", "positive"])
    scene = tmp_path / "bad.toml"
    scene.write_text("[analysis]\nthreshhold = 0.5\n")
    _bad(tmp_path, capsys, [str(d), "--scene", str(scene)], ["bad.toml", "threshhold"])
    rc = main(["process", str(d), "--out", str(tmp_path / "no" / "dir" / "o.parquet"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "does not exist" in err[0]


def test_cli_subprocess_no_traceback(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "dwspipe", "process", str(tmp_path / "missing"), "--out", str(tmp_path / "o.parquet")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "dwspipe", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == f"dwspipe {dwspipe.__version__}"



def test_process_accepts_a_frame_sequence(seqdir):
    from dwspipe.frames import FrameSequence

    ref, _ = dwspipe.process(seqdir)
    spots, pairs = dwspipe.process(FrameSequence(seqdir, memmap=False))  # scene.toml found via its source
    pd.testing.assert_frame_equal(spots, ref)
    assert spots.r_mm.notna().all()


@pytest.mark.parametrize("values", [[0.5], [0.2, 0.9], [1.0, 1.0, 0.5, 0.5], [3.0, -1.0, 2.0], [0.99] * 6])
def test_median_inplace_equals_numpy(values):
    from dwspipe.pipeline import _median_inplace

    v = np.array(values, dtype=np.float64)
    assert _median_inplace(v.copy()) == np.median(v)


def test_median_inplace_random(rng):
    from dwspipe.pipeline import _median_inplace

    for n in (1, 2, 15, 16, 16384, 16383):
        v = np.round(rng.random(n), 3)  # ties
        assert _median_inplace(v.copy()) == np.median(v)


def _naive_detect(plan, k, gI):
    """``_detect`` by the scipy/bincount twin and separate NumPy passes (the form before the spots kernel)."""
    import naive

    a = plan.scene.analysis
    n_valid, n_hot, values, undefined = naive.pair_statistics(gI, a.threshold, plan.active)
    frac = n_hot / n_valid if n_valid else float("nan")
    median = float(np.median(values)) if n_valid else float("nan")
    excluded = bool(n_valid > 0 and frac > a.exclude_fraction)
    if excluded:
        labels, cols = np.zeros(gI.shape, dtype=np.int32), None
    else:
        labels, cols = naive.spot_columns(
            gI, box_px=a.box_px, threshold=a.threshold, min_boxes=a.min_boxes, connectivity=a.connectivity,
            frame=k, t_s=float(plan.times_s[k]), center_px=plan.center_px, pixel_size_um=plan.scene.camera.pixel_size_um,
        )
    n_spots = 0 if cols is None else len(cols["frame"])
    row = {"n_valid_boxes": n_valid, "gI_median": median, "hot_fraction": frac, "n_spots": n_spots,
           "excluded": excluded, "undefined_boxes": undefined}
    return labels, (cols if n_spots else None), row


@pytest.mark.parametrize("seed", range(6))
def test_detect_matches_naive(seed):
    """The pair row, labels and spot columns of one kernel call equal the separate NumPy/scipy passes, bit for bit."""
    from dwspipe.pipeline import Plan, _detect
    from dwspipe.scene import Scene

    rng = np.random.default_rng(seed)
    shape = [(128, 128), (7, 5), (1, 9), (1, 1), (33, 20), (64, 48)][seed]
    for trial in range(8):
        overrides = {"min_boxes": int(rng.integers(1, 4)), "connectivity": int(rng.choice([4, 8])),
                     "exclude_fraction": float(rng.choice([0.05, 0.5, 1.0]))}
        if trial % 2:
            overrides.update(center_px=(100.0, 80.0), pixel_size_um=25.0)
        scene = Scene().validated().with_overrides(**overrides)
        active = rng.random(shape) < [1.0, 0.9, 0.5, 0.0][trial % 4]
        plan = Plan(scene=scene, frame_shape=(shape[0] * 16, shape[1] * 16), dtype="uint16", n_frames=3,
                    times_s=np.array([0.0, 10.0, 25.0]), active=active)
        gI = np.minimum(0.997 + 0.002 * rng.standard_normal(shape), 1.0)
        gI[rng.random(shape) < rng.choice([0.01, 0.1, 0.6])] = rng.uniform(-0.1, 0.45)
        gI[rng.random(shape) < 0.05] = np.nan
        gI[~active & (rng.random(shape) < 0.8)] = np.nan
        if trial == 7:
            gI[:] = np.nan
        labels, cols, row = _detect(plan, 2, gI)
        ref_labels, ref_cols, ref = _naive_detect(plan, 2, gI)
        np.testing.assert_array_equal(labels, ref_labels)
        assert labels.dtype == np.int32
        assert (cols is None) == (ref_cols is None)
        if cols is not None:
            assert all(cols[c].tobytes() == ref_cols[c].tobytes() and cols[c].dtype == ref_cols[c].dtype for c in SPOTS)
        for key, want in ref.items():
            got = row[key]
            if key == "undefined_boxes":
                assert got.dtype == np.int64
                np.testing.assert_array_equal(got, want)
            elif isinstance(want, float) and np.isnan(want):
                assert np.isnan(got)
            else:
                assert got == want and type(got) is type(want), key
        assert row["frame"] == 2 and row["t_s"] == 25.0 and row["dt_s"] == 15.0 and not row["missing"]


def test_fingerprint_tells_runs_apart(tmp_path, rng):
    import dataclasses

    from dwspipe.pipeline import prepare

    write_frames(tmp_path / "f", speckle_frames(rng, 4, (64, 64)))
    _, plan = prepare(tmp_path / "f", center_px=(0, 0), pixel_size_um=50.0)
    # other frame times with the same sum, another analysed region of the same area
    times = plan.times_s.copy()
    times[1], times[2] = times[1] - 1.0, times[2] + 1.0
    one, other = np.zeros_like(plan.active), np.zeros_like(plan.active)
    one[0, 0] = other[1, 1] = True
    assert dataclasses.replace(plan, times_s=times).fingerprint() != plan.fingerprint()
    assert (dataclasses.replace(plan, active=one).fingerprint()
            != dataclasses.replace(plan, active=other).fingerprint())
    assert dataclasses.replace(plan).fingerprint() == plan.fingerprint()


def test_pair_map_returns_the_run_box(seqdir):
    from dwspipe.pipeline import pair_map

    pm = pair_map(seqdir, 2, box_px=8)
    assert pm.box_px == 8 and pm.gI.shape == (16, 20) and len(pm.spots) == 1
    assert pm.labels.max() == 1 and pm.analysed.dtype == bool
