"""Column schemas of the tables dwspipe writes.

Empty results keep every column with its dtype (:func:`empty`). Units travel
in the names (``_px``, ``_mm``, ``_mm2``, ``_s``); NaN means "not observed"
(for example ``r_mm`` without a scene).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["SPOTS", "PAIRS", "BOXES", "TRUTH", "empty", "conform"]

#: one row per hot spot
SPOTS: dict[str, str] = {
    "frame": "int64",  # index of the later frame of the pair
    "t_s": "float64",  # time of that frame
    "x_px": "float64",  # area-weighted centroid, full-frame pixels (x = column)
    "y_px": "float64",  # (y = row)
    "x_mm": "float64",  # relative to the cell axis; NaN without a scene
    "y_mm": "float64",
    "r_mm": "float64",
    "theta_rad": "float64",
    "n_boxes": "int64",  # number of hot boxes in the spot
    "area_px2": "float64",  # n_boxes * box_px**2
    "area_mm2": "float64",  # NaN without a pixel size
    "gI_min": "float64",
    "gI_mean": "float64",
}

#: one row per frame pair (frame k-1, frame k), named by k
PAIRS: dict[str, str] = {
    "frame": "int64",
    "t_s": "float64",
    "dt_s": "float64",  # t_k - t_{k-1}: the exposure time of this pair
    "n_valid_boxes": "int64",  # analysed boxes whose g_I is defined
    "gI_median": "float64",  # over valid boxes; NaN if none
    "hot_fraction": "float64",  # fraction of valid boxes below threshold
    "n_spots": "int64",
    "excluded": "bool",  # global decorrelation: contributes no spots
    "missing": "bool",  # a frame of the pair was unreadable (skipped)
    # analysed boxes whose g_I was undefined in this pair (zero variance), as
    # flat indices i * nx + j into the box grid; usually empty
    "undefined_boxes": "object",
}

#: one row per analysed box (the static observation grid)
BOXES: dict[str, str] = {
    "i": "int64",  # box row
    "j": "int64",  # box column
    "x_px": "float64",  # box centre
    "y_px": "float64",
    "x_mm": "float64",
    "y_mm": "float64",
    "r_mm": "float64",
    "area_mm2": "float64",
    "flat": "int64",  # i * nx + j, the index used by PAIRS.undefined_boxes
}

#: synthetic ground truth, one row per injected hot spot
TRUTH: dict[str, str] = {
    "frame": "int64",
    "x_px": "float64",
    "y_px": "float64",
    "radius_px": "float64",
}


def empty(schema: dict[str, str]) -> pd.DataFrame:
    """An empty DataFrame with every column of ``schema`` and its dtype."""
    return pd.DataFrame({k: pd.Series(dtype=v) for k, v in schema.items()})


def conform(df: pd.DataFrame | dict, schema: dict[str, str]) -> pd.DataFrame:
    """Order and cast the columns of ``df`` to ``schema`` (extra columns kept at the end).

    Rows keep their order; the result has a fresh 0..n-1 index whatever the
    input's index was.
    """
    df = pd.DataFrame(df)
    n = len(df)
    out = {}
    for k, v in schema.items():
        col = df[k].to_numpy() if k in df else np.full(n, np.nan)
        out[k] = pd.Series(col).astype(v) if v != "object" else pd.Series(list(col), dtype=object)
    for k in df.columns:
        if k not in schema:
            out[k] = pd.Series(df[k].to_numpy())
    return pd.DataFrame(out, index=pd.RangeIndex(n))
