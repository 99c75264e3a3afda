"""The shipped sample against its ground truth (fresh synthetic runs: test_synth_roundtrip.py)."""

from pathlib import Path

import numpy as np
import pandas as pd

import dwspipe
from dwspipe.io import read_parquet

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "frames"


def match(truth: pd.DataFrame, spots: pd.DataFrame, max_dist_px: float):
    """Greedy one-to-one matching within a frame by centroid distance < ``max_dist_px``.

    Returns (n_matched, distances of the matches)."""
    dists = []
    for frame, t in truth.groupby("frame"):
        d = spots[spots.frame == frame]
        if d.empty:
            continue
        dd = np.hypot(t.x_px.to_numpy()[:, None] - d.x_px.to_numpy()[None, :],
                      t.y_px.to_numpy()[:, None] - d.y_px.to_numpy()[None, :])
        used_t, used_d = set(), set()
        for flat in np.argsort(dd, axis=None):
            i, j = np.unravel_index(flat, dd.shape)
            if dd[i, j] >= max_dist_px:
                break
            if i in used_t or j in used_d:
                continue
            used_t.add(i)
            used_d.add(j)
            dists.append(dd[i, j])
    return len(dists), np.array(dists)


def scores(truth, spots, box):
    n, d = match(truth, spots, box)
    return n / len(truth), n / max(len(spots), 1), d


def test_shipped_sample_against_truth():
    spots, pairs = dwspipe.process(SAMPLE)
    truth = read_parquet(SAMPLE / "truth.parquet")
    recall, precision, d = scores(truth, spots, 16)
    assert recall >= 0.95 and precision >= 0.95, (recall, precision)
    assert d.max() < 16
    assert not pairs.excluded.any() and len(pairs) == 79
    # radial positions are consistent with the truth's
    assert spots.r_mm.between(12.7 - 1.2, 50 + 1.2).all()
