"""End to end: ``process`` on synthetic sequences recovers the injected hot spots."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import dwspipe
from dwspipe.synth import synthesize


def match(spots: pd.DataFrame, truth: pd.DataFrame, box: int = 16):
    """Greedy one-to-one matching within a pair: a detection matches a spot when its
    centroid lies within the disk radius plus one box of the spot's centre."""
    pairs = []
    used: set[int] = set()
    for t in truth.itertuples():
        c = spots[(spots["frame"] == t.frame) & ~spots.index.isin(used)]
        if len(c) == 0:
            continue
        d = np.hypot(c["x_px"] - t.x_px, c["y_px"] - t.y_px)
        i = d.idxmin()
        if d[i] <= t.radius_px + box:
            used.add(i)
            pairs.append((t.Index, i))
    return pairs


@pytest.mark.parametrize(
    ("bit_depth", "kw"),
    [
        (8, dict(rate=4e-4, mask="half")),
        (16, dict(rate=4e-4, radial_profile="r^-2", overlap="defer")),
        (32, dict(rate=3e-4, temporal_profile="exp:200")),
    ],
)
def test_process_recovers_the_truth(tmp_path, bit_depth, kw):
    res = synthesize(tmp_path / "seq", n_frames=25, shape=(384, 384), seed=bit_depth, bit_depth=bit_depth,
                     pixel_size_um=100.0, center_px=(-6.0, -6.0), r_inner_mm=12.7, r_outer_mm=38.0, **kw)
    truth = res.truth
    assert len(truth) >= 20
    spots, pairs = dwspipe.process(res.out_dir)
    assert not pairs["excluded"].any()
    m = match(spots, truth)
    recall = len(m) / len(truth)
    precision = len(m) / len(spots)
    assert recall >= 0.95 and precision >= 0.95, (recall, precision)
    ti, si = (list(v) for v in zip(*m))
    err = np.hypot(spots.loc[si, "x_px"].to_numpy() - truth.loc[ti, "x_obs_px"].to_numpy(),
                   spots.loc[si, "y_px"].to_numpy() - truth.loc[ti, "y_obs_px"].to_numpy())
    assert err.max() < 16  # less than one box from the observable centroid
    # radii: the detected positions carry the scene's geometry (within one box, 1.6 mm)
    r_obs = 0.1 * np.hypot(truth.loc[ti, "x_obs_px"].to_numpy() + 6.0, truth.loc[ti, "y_obs_px"].to_numpy() + 6.0)
    np.testing.assert_allclose(spots.loc[si, "r_mm"].to_numpy(), r_obs, atol=1.6)
    # background pairs stay far above the threshold
    assert pairs["gI_median"].min() > 0.98
