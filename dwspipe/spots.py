"""Hot spots: connected regions of boxes with g_I below the threshold.

Labelling uses :func:`scipy.ndimage.label` (4- or 8-connectivity). Per-spot
statistics are computed with one ``bincount`` pass over the labelled boxes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy import ndimage

from .geometry import px_to_mm
from .schema import SPOTS, conform, empty

__all__ = ["Detection", "detect_spots", "label_hot_boxes", "spot_columns"]

_STRUCTURE = {
    4: ndimage.generate_binary_structure(2, 1),
    8: ndimage.generate_binary_structure(2, 2),
}


def label_hot_boxes(gI: np.ndarray, *, threshold: float, connectivity: int = 8) -> tuple[np.ndarray, int]:
    """Label connected hot boxes (``g_I < threshold``; NaN is never hot).

    Returns
    -------
    labels : ndarray of int32, shape of ``gI``
        0 for cold or unobserved boxes, 1..n for the regions.
    n : int
        Number of regions.
    """
    with np.errstate(invalid="ignore"):
        hot = gI < threshold  # NaN compares False
    labels, n = ndimage.label(hot, structure=_STRUCTURE[connectivity])
    return labels.astype(np.int32, copy=False), int(n)


class Detection(NamedTuple):
    """Hot spots of one g_I map."""

    labels: np.ndarray  # int32 (ny, nx): 0 = none, 1..n = kept spots (relabelled)
    spots: pd.DataFrame  # SPOTS schema, one row per kept spot


def spot_columns(
    gI: np.ndarray,
    *,
    box_px: int,
    threshold: float,
    min_boxes: int = 1,
    connectivity: int = 8,
    frame: int = 0,
    t_s: float = float("nan"),
    center_px: tuple[float, float] | None = None,
    pixel_size_um: float | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
    """The work of :func:`detect_spots` without building a DataFrame.

    Returns ``(labels, columns)`` where ``columns`` maps every SPOTS column to
    a 1-D array (None when there is no hot box at all). Streaming callers
    collect these and build one table per chunk, which saves the per-pair
    pandas overhead.
    """
    labels, n = label_hot_boxes(gI, threshold=threshold, connectivity=connectivity)
    if n == 0:
        return labels, None
    ii, jj = np.nonzero(labels)
    lab = labels[ii, jj]
    g = gI[ii, jj]
    counts = np.bincount(lab, minlength=n + 1)[1:]
    xs = np.bincount(lab, weights=box_px * (jj + 0.5), minlength=n + 1)[1:] / np.maximum(counts, 1)
    ys = np.bincount(lab, weights=box_px * (ii + 0.5), minlength=n + 1)[1:] / np.maximum(counts, 1)
    gsum = np.bincount(lab, weights=g, minlength=n + 1)[1:]
    gmin = np.full(n + 1, np.inf)
    np.minimum.at(gmin, lab, g)
    gmin = gmin[1:]
    keep = counts >= min_boxes
    # relabel kept regions 1..m, dropped ones to 0
    new_id = np.zeros(n + 1, dtype=np.int32)
    new_id[1:][keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    labels = new_id[labels]
    counts, xs, ys, gsum, gmin = counts[keep], xs[keep], ys[keep], gsum[keep], gmin[keep]
    m = len(counts)
    area_px2 = counts * float(box_px) ** 2
    if center_px is not None and pixel_size_um is not None:
        x_mm, y_mm, r_mm, th = px_to_mm(xs, ys, center_px, pixel_size_um)
    else:
        x_mm = y_mm = r_mm = th = np.full(m, np.nan)
    area_mm2 = area_px2 * (pixel_size_um / 1000.0) ** 2 if pixel_size_um is not None else np.full(m, np.nan)
    columns = {
        "frame": np.full(m, frame, dtype=np.int64),
        "t_s": np.full(m, t_s),
        "x_px": xs,
        "y_px": ys,
        "x_mm": x_mm,
        "y_mm": y_mm,
        "r_mm": r_mm,
        "theta_rad": th,
        "n_boxes": counts.astype(np.int64),
        "area_px2": area_px2,
        "area_mm2": area_mm2,
        "gI_min": gmin,
        "gI_mean": gsum / counts,
    }
    return labels, columns


def detect_spots(
    gI: np.ndarray,
    *,
    box_px: int,
    threshold: float,
    min_boxes: int = 1,
    connectivity: int = 8,
    frame: int = 0,
    t_s: float = float("nan"),
    center_px: tuple[float, float] | None = None,
    pixel_size_um: float | None = None,
) -> Detection:
    """Find hot spots in a g_I map and describe each in one row.

    Centroids are area-weighted means of the box centres ``box*(j+0.5)``,
    ``box*(i+0.5)`` in full-frame pixels; millimetre columns are NaN unless
    both ``center_px`` and ``pixel_size_um`` are given (``area_mm2`` needs
    only the pixel size). Regions smaller than ``min_boxes`` are dropped.
    """
    labels, columns = spot_columns(
        gI,
        box_px=box_px,
        threshold=threshold,
        min_boxes=min_boxes,
        connectivity=connectivity,
        frame=frame,
        t_s=t_s,
        center_px=center_px,
        pixel_size_um=pixel_size_um,
    )
    if columns is None:
        return Detection(labels, empty(SPOTS))
    return Detection(labels, conform(columns, SPOTS))
