"""Time radial_density and cumulative_counts on a long run (10 000 pairs, 200 000 spots).

Prints the median of 5 runs of each, and the naive per-pair loop it replaces for comparison
(measured side by side in one run).

    python benchmarks/bench_density.py
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from dwspipe.density import cumulative_counts, radial_density
from dwspipe.scene import Scene
from dwspipe.schema import BOXES, PAIRS, SPOTS, conform


def tables(n_pairs=10_000, n_spots=200_000, n_boxes=16_384, seed=0):
    rng = np.random.default_rng(seed)
    r = rng.uniform(12.7, 50.0, n_boxes)
    boxes = conform({"i": np.zeros(n_boxes, int), "j": np.arange(n_boxes), "r_mm": r,
                     "area_mm2": np.full(n_boxes, 0.137), "flat": np.arange(n_boxes)}, BOXES)
    frames = np.arange(1, n_pairs + 1)
    undefined = [rng.choice(n_boxes, 5, replace=False) if f % 10 == 0 else np.zeros(0, np.int64) for f in frames]
    pairs = conform({"frame": frames, "t_s": frames * 10.0, "dt_s": np.full(n_pairs, 10.0),
                     "n_valid_boxes": np.zeros(n_pairs, int), "n_spots": np.zeros(n_pairs, int),
                     "excluded": frames % 50 == 0, "missing": np.zeros(n_pairs, bool),
                     "undefined_boxes": undefined}, PAIRS)
    sf = rng.integers(1, n_pairs + 1, n_spots)
    spots = conform({"frame": sf, "t_s": sf * 10.0, "r_mm": rng.uniform(12.7, 50.0, n_spots),
                     "n_boxes": np.ones(n_spots, int)}, SPOTS)
    scene = Scene().with_overrides(pixel_size_um=370.0, center_px=(0.0, 0.0), r_inner_mm=12.7, r_outer_mm=50.0)
    return spots, pairs, boxes, scene


def naive(spots, pairs, boxes, annulus_mm, window_s, r0, r1):
    """Per-pair loop: the obvious implementation (valid area recomputed for every pair)."""
    edges = np.append(np.arange(r0, r1, annulus_mm), r1)
    box_a = np.clip(np.searchsorted(edges, boxes["r_mm"].to_numpy(), side="right") - 1, 0, len(edges) - 2)
    area = boxes["area_mm2"].to_numpy()
    flat = pd.Index(boxes["flat"].to_numpy())
    n_w = int(np.ceil(pairs["t_s"].max() / window_s))
    at = np.zeros((n_w, len(edges) - 1))
    for _, p in pairs.iterrows():
        if p["excluded"] or p["missing"]:
            continue
        w = int(np.ceil(p["t_s"] / window_s)) - 1
        ok = np.ones(len(area), bool)
        ok[flat.get_indexer(p["undefined_boxes"])] = False
        at[w] += p["dt_s"] * np.bincount(box_a[ok], weights=area[ok], minlength=len(edges) - 1)
    return at


def median_time(fn, repeat=5):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    spots, pairs, boxes, scene = tables()
    t_rd = median_time(lambda: radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=5, window_s=5000))
    t_cc = median_time(lambda: cumulative_counts(spots, pairs, scene, boxes=boxes))
    t_nv = median_time(lambda: naive(spots, pairs, boxes, 5.0, 5000.0, 12.7, 50.0), repeat=1)
    d = radial_density(spots, pairs, scene, boxes=boxes, annulus_mm=5, window_s=5000)
    at = naive(spots, pairs, boxes, 5.0, 5000.0, 12.7, 50.0).ravel()
    got = (d["observed_area_mm2"] * d["observed_time_s"]).to_numpy()
    print(f"{len(pairs)} pairs, {len(spots)} spots, {len(boxes)} boxes")
    print(f"radial_density     {t_rd * 1e3:8.1f} ms (median of 5)")
    print(f"cumulative_counts  {t_cc * 1e3:8.1f} ms (median of 5)")
    print(f"naive area loop    {t_nv * 1e3:8.1f} ms  -> ratio {t_nv / t_rd:.0f}x; max rel. diff of area*time "
          f"{np.max(np.abs(got - at) / at):.1e}")


if __name__ == "__main__":
    main()
