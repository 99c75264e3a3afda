"""Radial density and cumulative counts on hand-built tables (exact values)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dwspipe.density import DENSITY, cumulative_counts, observation_grid, radial_density
from dwspipe.errors import InputError
from dwspipe.scene import Scene
from dwspipe.schema import BOXES, PAIRS, SPOTS, conform


def make_scene(**kw) -> Scene:
    base = dict(pixel_size_um=1000.0, center_px=(0.0, 0.0), r_inner_mm=0.0, r_outer_mm=12.5, box_px=2)
    base.update(kw)
    return Scene().with_overrides(**base)


def make_boxes(r, area=1.0) -> pd.DataFrame:
    r = np.asarray(r, dtype=float)
    n = len(r)
    return conform(
        {"i": np.zeros(n, int), "j": np.arange(n), "x_px": r, "y_px": np.zeros(n), "x_mm": r,
         "y_mm": np.zeros(n), "r_mm": r, "area_mm2": np.broadcast_to(area, n).astype(float), "flat": np.arange(n)},
        BOXES,
    )


def make_pairs(t, *, dt=None, excluded=(), missing=(), undefined=None) -> pd.DataFrame:
    t = np.asarray(t, dtype=float)
    n = len(t)
    frames = np.arange(1, n + 1)
    if dt is None:
        dt = np.diff(np.concatenate([[0.0], t]))
    undefined = undefined or {}
    return conform(
        {
            "frame": frames,
            "t_s": t,
            "dt_s": dt,
            "n_valid_boxes": np.zeros(n, int),
            "gI_median": np.full(n, 0.99),
            "hot_fraction": np.zeros(n),
            "n_spots": np.zeros(n, int),
            "excluded": np.isin(frames, list(excluded)),
            "missing": np.isin(frames, list(missing)),
            "undefined_boxes": [np.asarray(undefined.get(int(f), []), dtype=np.int64) for f in frames],
        },
        PAIRS,
    )


def make_spots(frames, r) -> pd.DataFrame:
    frames = np.asarray(frames, dtype=int)
    r = np.asarray(r, dtype=float)
    return conform({"frame": frames, "t_s": frames * 10.0, "x_mm": r, "y_mm": 0 * r, "r_mm": r,
                    "n_boxes": np.ones(len(r), int)}, SPOTS)


@pytest.fixture
def case():
    scene = make_scene()
    boxes = make_boxes([1, 2, 6, 7, 11, 12])
    pairs = make_pairs([10, 20, 30, 40, 50, 60], excluded=[3], missing=[5], undefined={2: [0], 4: [2, 3]})
    spots = make_spots([1, 2, 3, 4, 4, 5, 6, 6], [1.5, 6, 1, 11, 11, 1, 12.5, 7])
    return spots, pairs, boxes, scene


def cell(d, a, w):
    row = d[(d["annulus"] == a) & (d["window"] == w)]
    assert len(row) == 1
    return row.iloc[0]


def test_exact_counts_areas_times(case):
    spots, pairs, boxes, scene = case
    d = radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=5, window_s=30)
    assert list(d.columns) == list(DENSITY)
    assert len(d) == 6
    # area x time per (annulus, window), worked out by hand
    expect_at = {(0, 0): 30, (1, 0): 40, (2, 0): 40, (0, 1): 40, (1, 1): 20, (2, 1): 40}
    expect_n = {(0, 0): 1, (1, 0): 1, (2, 0): 0, (0, 1): 0, (1, 1): 1, (2, 1): 3}
    for (a, w), at in expect_at.items():
        row = cell(d, a, w)
        assert row["observed_time_s"] == 20.0
        assert row["n_pairs"] == 2
        assert row["observed_area_mm2"] * row["observed_time_s"] == pytest.approx(at, rel=1e-14)
        assert row["count"] == expect_n[(a, w)]
        assert row["density_per_mm2_s"] == pytest.approx(expect_n[(a, w)] / at, rel=1e-14)
        assert row["stderr"] == pytest.approx(math.sqrt(expect_n[(a, w)]) / at, rel=1e-14)
    assert cell(d, 0, 0)["observed_area_mm2"] == pytest.approx(1.5)
    assert list(d["r_min_mm"].unique()) == [0, 5, 10]
    assert list(d["r_max_mm"].unique()) == [5, 10, 12.5]
    assert d.loc[d["annulus"] == 2, "annulus_partial"].all()
    assert not d.loc[d["annulus"] < 2, "annulus_partial"].any()
    assert not d["window_partial"].any()
    assert list(d["t_start_s"].unique()) == [0, 30]
    assert list(d["t_end_s"].unique()) == [30, 60]


def test_area_time_is_sum_dt_area(case):
    spots, pairs, boxes, scene = case
    # uneven exposures
    pairs = pairs.assign(dt_s=[10.0, 7.0, 3.0, 10.0, 4.0, 6.0])
    d = radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=5, window_s=30)
    # window 0, annulus 0: pair 1 (dt 10, A 2) + pair 2 (dt 7, A 1)
    row = cell(d, 0, 0)
    assert row["observed_time_s"] == 17.0
    assert row["observed_area_mm2"] * row["observed_time_s"] == pytest.approx(10 * 2 + 7 * 1)
    assert row["observed_area_mm2"] == pytest.approx(27 / 17)


def test_unseen_annulus_is_nan_with_zero_area():
    scene = make_scene()
    boxes = make_boxes([1, 2, 11, 12])
    pairs = make_pairs([10, 20, 30])
    spots = make_spots([1, 2], [1.0, 11.0])
    d = radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=5, window_s=30)
    row = cell(d, 1, 0)
    assert row["observed_area_mm2"] == 0.0
    assert row["count"] == 0
    assert math.isnan(row["density_per_mm2_s"]) and math.isnan(row["stderr"])
    assert cell(d, 0, 0)["density_per_mm2_s"] == pytest.approx(1 / 60)


def test_zero_count_has_zero_density():
    d = radial_density(make_spots([], []), make_pairs([10, 20]), make_scene(), boxes=make_boxes([1]),
                       annulus_mm=5, window_s=20)
    row = cell(d, 0, 0)
    assert row["count"] == 0 and row["density_per_mm2_s"] == 0.0 and row["stderr"] == 0.0


def test_partial_last_window_and_window_assignment():
    scene = make_scene()
    boxes = make_boxes([1])
    pairs = make_pairs([10, 20, 30, 40, 50, 60])
    spots = make_spots([2, 3, 5, 6], [1, 1, 1, 1])
    d = radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=20, window_s=25)
    # windows (0,25], (25,50], (50,75]: pairs {1,2}, {3,4,5}, {6}
    assert list(d["n_pairs"]) == [2, 3, 1]
    assert list(d["count"]) == [1, 2, 1]
    assert list(d["observed_time_s"]) == [20, 30, 10]
    assert list(d["window_partial"]) == [False, False, True]
    assert list(d["t_end_s"]) == [25, 50, 60]
    # r_outer 12.5 with 20 mm annuli: one annulus, narrower than asked
    assert d["annulus_partial"].all() and (d["r_max_mm"] == 12.5).all()


def test_pair_on_window_edge_belongs_to_earlier_window():
    d = radial_density(make_spots([3], [1.0]), make_pairs([10, 20, 30, 40]), make_scene(),
                       boxes=make_boxes([1]), annulus_mm=5, window_s=30)
    assert list(d.loc[d["annulus"] == 0, "count"]) == [1, 0]


def test_start_s_drops_earlier_pairs():
    pairs = make_pairs([10, 20, 30, 40, 50])
    spots = make_spots([1, 2, 3, 4, 5], [1, 1, 1, 1, 1])
    d = radial_density(spots, pairs, make_scene(), boxes=make_boxes([1]), annulus_mm=5, window_s=15,
                       start_s=20)
    a0 = d[d["annulus"] == 0]
    # windows (20, 35] and (35, 50]: the pairs at 10 s and 20 s are before the first
    assert list(a0["count"]) == [1, 2]
    assert list(a0["t_start_s"]) == [20, 35]
    assert list(a0["t_end_s"]) == [35, 50]
    assert list(a0["observed_time_s"]) == [10, 20]
    assert not a0["window_partial"].any()


def test_density_defaults_come_from_scene(case):
    spots, pairs, boxes, _ = case
    scene = make_scene(annulus_mm=5, window_s=30)
    d1 = radial_density(spots, pairs, scene, boxes=boxes)
    d2 = radial_density(spots, pairs, make_scene(), boxes=boxes, annulus_mm=5, window_s=30)
    pd.testing.assert_frame_equal(d1, d2)
    d3 = radial_density(spots, pairs, scene, boxes=boxes, window_s=60)  # flag overrides the scene
    assert d3["window"].nunique() == 1


def test_scene_from_provenance(case):
    spots, pairs, boxes, scene = case
    spots = spots.copy()
    spots.attrs["dwspipe"] = {"scene": scene.to_dict()}
    d1 = radial_density(spots, pairs, boxes=boxes, annulus_mm=5, window_s=30)
    d2 = radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=5, window_s=30)
    pd.testing.assert_frame_equal(d1, d2)


def test_rebuilt_grid_equals_given_grid():
    scene = make_scene(pixel_size_um=500.0, center_px=(-3.0, 5.0), r_inner_mm=2.0, r_outer_mm=20.0, box_px=4)
    shape = (40, 52)
    grid = observation_grid(scene, shape)
    # every analysed box's centre lies in the annulus, and the others do not
    ny, nx = shape[0] // 4, shape[1] // 4
    x = 4 * (np.arange(nx) + 0.5)
    y = 4 * (np.arange(ny) + 0.5)
    r = np.hypot((x[None, :] + 3) * 0.5, (y[:, None] - 5) * 0.5)
    inside = (r >= 2) & (r <= 20)
    assert sorted(grid["flat"]) == sorted(np.flatnonzero(inside.ravel()))
    np.testing.assert_allclose(grid["r_mm"], r.ravel()[grid["flat"]])
    assert np.all(grid["area_mm2"] == 4.0)
    rng = np.random.default_rng(1)
    pairs = make_pairs(np.arange(1, 11) * 10.0, undefined={3: [int(grid["flat"].iloc[5])]})
    spots = make_spots(rng.integers(1, 11, 30), rng.uniform(2, 20, 30))
    spots.attrs["dwspipe"] = {"scene": scene.to_dict(), "frame_shape": list(shape), "box_px": 4}
    d1 = radial_density(spots, pairs, annulus_mm=5, window_s=50)
    d2 = radial_density(spots, pairs, scene, boxes=grid, annulus_mm=5, window_s=50)
    pd.testing.assert_frame_equal(d1, d2)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"annulus_mm": 0}, "annulus_mm"),
        ({"annulus_mm": -1}, "annulus_mm"),
        ({"window_s": 0}, "window_s"),
        ({"window_s": 61}, "longer than the run"),
        ({"window_s": 30, "start_s": 60}, "start_s"),
        ({"window_s": 30, "start_s": 40}, "longer than the run"),
    ],
)
def test_bad_options(case, kwargs, match):
    spots, pairs, boxes, scene = case
    with pytest.raises(InputError, match=match):
        radial_density(spots, pairs, scene, boxes=boxes, **{"annulus_mm": 5, **kwargs})


def test_window_equal_to_run_is_fine(case):
    spots, pairs, boxes, scene = case
    d = radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=5, window_s=60)
    assert d["window"].nunique() == 1 and not d["window_partial"].any()


@pytest.mark.parametrize("table, column", [("spots", "r_mm"), ("spots", "frame"), ("pairs", "dt_s"),
                                           ("pairs", "undefined_boxes"), ("pairs", "excluded"),
                                           ("boxes", "area_mm2"), ("boxes", "flat")])
def test_missing_columns(case, table, column):
    spots, pairs, boxes, scene = case
    tables = {"spots": spots, "pairs": pairs, "boxes": boxes}
    tables[table] = tables[table].drop(columns=[column])
    with pytest.raises(InputError, match=f"{table}: missing column.*{column}"):
        radial_density(tables["spots"], tables["pairs"], scene, boxes=tables["boxes"], annulus_mm=5, window_s=30)


def test_no_scene_geometry(case):
    spots, pairs, boxes, _ = case
    with pytest.raises(InputError, match="no scene geometry"):
        radial_density(spots, pairs, Scene().validated(), boxes=boxes, window_s=30)
    with pytest.raises(InputError, match="no scene geometry"):
        radial_density(spots, pairs, boxes=boxes, window_s=30)


def test_inconsistent_tables(case):
    spots, pairs, boxes, scene = case
    with pytest.raises(InputError, match="frame 99"):
        radial_density(make_spots([99], [1.0]), pairs, scene, boxes=boxes, annulus_mm=5, window_s=30)
    bad = make_pairs([10, 20, 30, 40, 50, 60], undefined={2: [77]})
    with pytest.raises(InputError, match="undefined box 77"):
        radial_density(spots, bad, scene, boxes=boxes, annulus_mm=5, window_s=30)
    with pytest.raises(InputError, match="dt_s"):
        radial_density(spots, pairs.assign(dt_s=0.0), scene, boxes=boxes, annulus_mm=5, window_s=30)
    with pytest.raises(InputError, match="empty"):
        radial_density(spots, pairs.iloc[:0], scene, boxes=boxes, annulus_mm=5, window_s=30)


def test_spots_just_outside_range_go_to_edge_annuli():
    scene = make_scene(r_inner_mm=1.0)
    boxes = make_boxes([1.2, 12.0])
    # 0.5 mm inside the tolerance (half-diagonal of a 2 mm box: 1.41 mm); 15 mm is outside
    spots = make_spots([1, 1, 1], [0.5, 13.0, 15.0])
    d = radial_density(spots, make_pairs([10]), scene, boxes=boxes, annulus_mm=5, window_s=10)
    assert list(d["count"]) == [1, 0, 1]


# --- naive twin: loop over pairs, boxes and spots --------------------------------------------


def naive_density(spots, pairs, boxes, r_edges, w_edges):
    n_a, n_w = len(r_edges) - 1, len(w_edges) - 1
    at = np.zeros((n_w, n_a))
    time = np.zeros(n_w)
    count = np.zeros((n_w, n_a), int)
    for _, p in pairs.iterrows():
        if p["excluded"] or p["missing"]:
            continue
        w = [k for k in range(n_w) if w_edges[k] < p["t_s"] <= w_edges[k + 1]]
        if not w:
            continue
        w = w[0]
        time[w] += p["dt_s"]
        undefined = set(int(v) for v in p["undefined_boxes"])
        for _, b in boxes.iterrows():
            for a in range(n_a):
                last = a == n_a - 1
                if r_edges[a] <= b["r_mm"] < r_edges[a + 1] or (last and b["r_mm"] == r_edges[-1]):
                    if int(b["flat"]) not in undefined:
                        at[w, a] += p["dt_s"] * b["area_mm2"]
        for _, s in spots[spots["frame"] == p["frame"]].iterrows():
            for a in range(n_a):
                last = a == n_a - 1
                if r_edges[a] <= s["r_mm"] < r_edges[a + 1] or (last and s["r_mm"] == r_edges[-1]):
                    count[w, a] += 1
    return count, at, time


@settings(max_examples=40, deadline=None)
@given(
    n_pairs=st.integers(1, 12),
    n_boxes=st.integers(1, 15),
    n_spots=st.integers(0, 25),
    annulus=st.floats(0.7, 9.0),
    window_frac=st.floats(0.05, 1.0),
    seed=st.integers(0, 2**31),
)
def test_matches_naive(n_pairs, n_boxes, n_spots, annulus, window_frac, seed):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(1, 10, n_pairs)) + 5
    dt = np.diff(np.concatenate([[5.0], t]))
    box_r = np.round(rng.uniform(0, 12.5, n_boxes), 1)
    boxes = make_boxes(box_r, area=rng.uniform(0.5, 2, n_boxes))
    frames = np.arange(1, n_pairs + 1)
    undefined = {int(f): rng.choice(n_boxes, rng.integers(0, n_boxes + 1), replace=False) for f in frames}
    pairs = make_pairs(t, dt=dt, excluded=frames[rng.random(n_pairs) < 0.2], missing=frames[rng.random(n_pairs) < 0.1],
                       undefined=undefined)
    spots = make_spots(rng.integers(1, n_pairs + 1, n_spots), np.round(rng.uniform(0, 12.5, n_spots), 1))
    run = t[-1] - 5.0
    window = window_frac * run
    d = radial_density(spots, pairs, make_scene(), boxes=boxes, annulus_mm=annulus, window_s=window, start_s=5.0)
    n_a, n_w = d["annulus"].max() + 1, d["window"].max() + 1
    r_edges = np.append(np.sort(d["r_min_mm"].unique()), 12.5)
    w_edges = 5.0 + window * np.arange(n_w + 1)
    # radial_density treats times within 1e-9 window of an edge as on it (round-off in t / window)
    w_edges[-1] = max(w_edges[-1], t[-1]) if t[-1] - w_edges[-1] < 1e-9 * window else w_edges[-1]
    count, at, time = naive_density(spots, pairs, boxes, r_edges, w_edges)
    got_at = (d["observed_area_mm2"] * d["observed_time_s"]).to_numpy().reshape(n_w, n_a)
    np.testing.assert_array_equal(d["count"].to_numpy().reshape(n_w, n_a), count)
    np.testing.assert_allclose(got_at, at, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d["observed_time_s"].to_numpy().reshape(n_w, n_a)[:, 0], time, rtol=1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        np.testing.assert_allclose(d["density_per_mm2_s"].to_numpy().reshape(n_w, n_a),
                                   np.where(at > 0, count / at, np.nan), rtol=1e-12)


# --- cumulative counts ------------------------------------------------------------------------


def test_cumulative_counts(case):
    spots, pairs, boxes, scene = case
    c = cumulative_counts(spots, pairs, scene, boxes=boxes)
    assert list(c["frame"]) == [1, 2, 3, 4, 5, 6]
    assert list(c["usable"]) == [True, True, False, True, False, True]
    assert list(c["n_spots"]) == [1, 1, 0, 2, 0, 2]
    assert list(c["n_c"]) == [1, 2, 2, 4, 4, 6]
    assert list(c["observed_area_mm2"]) == [6, 5, 0, 4, 0, 6]
    assert list(c["observed_time_s"]) == [10, 20, 20, 30, 30, 40]
    np.testing.assert_allclose(c["n_c_per_mm2"], np.cumsum([1 / 6, 1 / 5, 0, 2 / 4, 0, 2 / 6]))


def test_cumulative_counts_without_scene_has_nan_areas(case):
    spots, pairs, _, _ = case
    c = cumulative_counts(spots, pairs)
    assert list(c["n_c"]) == [1, 2, 2, 4, 4, 6]
    assert c["observed_area_mm2"].isna().all() and c["n_c_per_mm2"].isna().all()


def test_cumulative_counts_sorted_by_time(case):
    spots, pairs, boxes, scene = case
    c1 = cumulative_counts(spots, pairs.iloc[::-1], scene, boxes=boxes)
    c2 = cumulative_counts(spots, pairs, scene, boxes=boxes)
    pd.testing.assert_frame_equal(c1, c2)


def test_run_without_scene_is_refused_even_with_a_scene_now(case):
    spots, pairs, boxes, scene = case
    spots = spots.copy()
    spots.attrs["dwspipe"] = {"has_scene": False, "scene": Scene().validated().to_dict()}
    with pytest.raises(InputError, match="no scene geometry"):
        radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=5, window_s=30)


def test_rebuilt_grid_applies_the_mask(tmp_path):
    import cv2

    from dwspipe.geometry import analysed_boxes

    shape = (48, 64)
    mask = np.zeros(shape, np.uint8)
    mask[:, :40] = 255
    mask[10:20, 8:12] = 0  # knocks out the boxes that touch it
    cv2.imwrite(str(tmp_path / "mask.png"), mask)
    scene = make_scene(pixel_size_um=250.0, center_px=(0.0, 0.0), r_inner_mm=1.0, r_outer_mm=15.0, box_px=4,
                       mask=str(tmp_path / "mask.png"))
    grid = observation_grid(scene, shape)
    active = analysed_boxes(shape, 4, mask=mask, scene=scene)
    assert sorted(grid["flat"]) == sorted(np.flatnonzero(active.ravel()))
    assert not active[:, 10:].any() and not active[2:5, 2:3].any()
    np.testing.assert_allclose(grid["area_mm2"], 1.0)
