"""g_I correlation maps: Pearson coefficient of two frames over square boxes.

TEMPORARY pure-NumPy implementation defining the API; to be replaced by the
Numba kernels in kernels/correlation.py.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .errors import InputError
from .geometry import grid_shape, mask_boxes

__all__ = ["BoxStats", "correlation_map", "frame_box_stats", "pair_correlation"]


class BoxStats(NamedTuple):
    """Per-frame, per-box statistics reused by both pairs a frame belongs to."""

    mean: np.ndarray  # (ny, nx) float64, NaN where not computed
    m2: np.ndarray  # (ny, nx) float64: sum of squared deviations from the mean


def _blocks(frame, box):
    ny, nx = frame.shape[0] // box, frame.shape[1] // box
    f = np.asarray(frame, dtype=np.float64)[: ny * box, : nx * box]
    return f.reshape(ny, box, nx, box).transpose(0, 2, 1, 3).reshape(ny, nx, box * box)


def frame_box_stats(frame: np.ndarray, *, box: int, active: np.ndarray) -> BoxStats:
    """Per-box mean and sum of squared deviations, only where ``active``."""
    b = _blocks(frame, box)
    mean = b.mean(axis=2)
    m2 = ((b - mean[..., None]) ** 2).sum(axis=2)
    mean[~active] = np.nan
    m2[~active] = np.nan
    return BoxStats(mean, m2)


def pair_correlation(a, b, stats_a: BoxStats, stats_b: BoxStats, *, box: int, active: np.ndarray) -> np.ndarray:
    """g_I of a pair from the two frames and their per-box statistics."""
    ba, bb = _blocks(a, box), _blocks(b, box)
    cross = ((ba - stats_a.mean[..., None]) * (bb - stats_b.mean[..., None])).sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = cross / np.sqrt(stats_a.m2 * stats_b.m2)
    g[~active | (stats_a.m2 == 0) | (stats_b.m2 == 0)] = np.nan
    return g


def correlation_map(a: np.ndarray, b: np.ndarray, *, box: int = 16, mask: np.ndarray | None = None) -> np.ndarray:
    """Pearson correlation of ``a`` and ``b`` over each ``box`` x ``box`` box."""
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim != 2 or a.shape != b.shape:
        raise InputError(f"frames must be 2-D of equal shape, got {a.shape} and {b.shape}")
    grid_shape(a.shape, box)
    active = mask_boxes(mask, a.shape, box)
    sa = frame_box_stats(a, box=box, active=active)
    sb = frame_box_stats(b, box=box, active=active)
    return pair_correlation(a, b, sa, sb, box=box, active=active)
