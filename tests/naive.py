"""Naive NumPy twins of the kernels, written for obviousness, not speed."""

from __future__ import annotations

import numpy as np

# --------------------------------------------------------------------------- correlation


def correlation_map(a, b, box, mask=None):
    """Two-pass float64 Pearson coefficient per box, one box at a time.

    NaN where a box is not entirely inside ``mask``, holds a NaN pixel, or is
    constant (all pixels equal) in either frame.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ny, nx = a.shape[0] // box, a.shape[1] // box
    g = np.full((ny, nx), np.nan)
    for i in range(ny):
        for j in range(nx):
            sl = np.s_[i * box : (i + 1) * box, j * box : (j + 1) * box]
            if mask is not None and not np.all(np.asarray(mask)[sl] != 0):
                continue
            x = a[sl].ravel()
            y = b[sl].ravel()
            if np.isnan(x).any() or np.isnan(y).any():
                continue
            if x.min() == x.max() or y.min() == y.max():
                continue
            dx = x - x.mean()
            dy = y - y.mean()
            g[i, j] = np.sum(dx * dy) / np.sqrt(np.sum(dx * dx) * np.sum(dy * dy))
    return g
