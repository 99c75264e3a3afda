"""Hot spots: connected regions of boxes with g_I below the threshold.

Labelling (union-find, 4- or 8-connectivity) and the per-spot statistics are
one Numba kernel, :func:`dwspipe.kernels.spots.label_measure`: regions are
numbered in the raster order of their first box, as
:func:`scipy.ndimage.label` numbers them, and the per-spot sums are
accumulated in raster order, as ``np.bincount`` accumulates them, so the
results are those of the scipy/bincount form bit for bit (its twin in
``tests/naive.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd

from .errors import InputError
from .geometry import px_to_mm
from .kernels import spots as _k
from .schema import SPOTS, conform, empty

__all__ = ["Detection", "detect_spots", "label_hot_boxes", "spot_columns"]

#: the ``values`` and ``active`` arguments of the kernel when the valid values
#: and the undefined boxes are not wanted
_NO_VALUES = np.empty(0)
_NO_ACTIVE = np.empty((0, 0), dtype=bool)


class _Measured(NamedTuple):
    """What the kernel returns, named (see :func:`dwspipe.kernels.spots.label_measure`)."""

    labels: np.ndarray  # int32 (ny, nx), kept regions 1..m
    n_regions: int  # regions before min_boxes
    counts: np.ndarray  # int64 (m,)
    sum_x: np.ndarray  # float64 (m,): sums of j + 0.5
    sum_y: np.ndarray  # float64 (m,): sums of i + 0.5
    sum_g: np.ndarray  # float64 (m,)
    min_g: np.ndarray  # float64 (m,)
    n_valid: int  # finite boxes
    n_hot: int  # finite boxes below the threshold
    undefined: np.ndarray  # int64: flat indices of the active boxes that are not finite


def _measure(gI: np.ndarray, threshold: float, connectivity: int, min_boxes: int,
             values: np.ndarray | None = None, active: np.ndarray | None = None) -> _Measured:
    """Validate, allocate the label image and run the kernel.

    ``values``, if given, is a float64 buffer of ``gI.size`` entries that
    receives the finite values of ``gI`` in raster order (``gI[np.isfinite(gI)]``
    in its first ``n_valid`` entries). ``active``, if given (bool, shape of
    ``gI``), gives ``undefined = np.flatnonzero(active & ~np.isfinite(gI))``;
    else ``undefined`` is empty.
    """
    gI = np.ascontiguousarray(gI, dtype=np.float64)
    if gI.ndim != 2:
        raise InputError(f"gI: expected a 2-D map, got {gI.ndim} dimensions")
    if connectivity not in (4, 8):
        raise InputError(f"connectivity must be 4 or 8, got {connectivity!r}")
    if values is None:
        values = _NO_VALUES
    elif values.dtype != np.float64 or values.shape != (gI.size,):
        raise InputError(f"values: expected a float64 buffer of {gI.size} entries")
    if active is None:
        active = _NO_ACTIVE
    else:
        active = np.ascontiguousarray(active, dtype=bool)
        if active.shape != gI.shape:
            raise InputError(f"active: shape {active.shape} does not match the map {gI.shape}")
    labels = np.empty(gI.shape, dtype=np.int32)
    out = _k.label_measure(gI, float(threshold), connectivity == 8, int(min_boxes), active, labels, values)
    n, counts, sx, sy, gsum, gmin, n_valid, n_hot, undefined = out
    return _Measured(labels, int(n), counts, sx, sy, gsum, gmin, int(n_valid), int(n_hot), undefined)


def label_hot_boxes(gI: np.ndarray, *, threshold: float, connectivity: int = 8) -> tuple[np.ndarray, int]:
    """Label connected hot boxes (``g_I < threshold``; NaN is never hot).

    Parameters
    ----------
    gI : ndarray, 2-D
        The g_I map (compared in float64).
    threshold : float
        A box is hot where ``gI < threshold``.
    connectivity : {4, 8}
        Boxes touching by a side (4) or also by a corner (8) are connected.

    Returns
    -------
    labels : ndarray of int32, shape of ``gI``
        0 for cold or unobserved boxes, 1..n for the regions, numbered in the
        raster order of their first box (as :func:`scipy.ndimage.label`).
    n : int
        Number of regions.
    """
    m = _measure(gI, threshold, connectivity, 1)
    return m.labels, m.n_regions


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
    return _columns(
        _measure(gI, threshold, connectivity, min_boxes),
        box_px=box_px,
        frame=frame,
        t_s=t_s,
        center_px=center_px,
        pixel_size_um=pixel_size_um,
    )


def _columns(
    meas: _Measured,
    *,
    box_px: int,
    frame: int,
    t_s: float,
    center_px: tuple[float, float] | None,
    pixel_size_um: float | None,
) -> tuple[np.ndarray, dict[str, np.ndarray] | None]:
    """``(labels, columns)`` of :func:`spot_columns` from the kernel's measurements."""
    labels = meas.labels
    if meas.n_regions == 0:
        return labels, None
    counts = meas.counts
    # exact: the sums of j + 0.5 are multiples of 0.5, so box_px * sum is what
    # bincount gives with the weights box_px * (j + 0.5)
    xs = box_px * meas.sum_x / np.maximum(counts, 1)
    ys = box_px * meas.sum_y / np.maximum(counts, 1)
    return labels, _assemble(xs, ys, counts, meas.sum_g, meas.min_g, box_px=box_px, frame=frame, t_s=t_s,
                             center_px=center_px, pixel_size_um=pixel_size_um)


def _assemble(xs, ys, counts, gsum, gmin, *, box_px, frame, t_s, center_px, pixel_size_um) -> dict[str, np.ndarray]:
    """The SPOTS columns of regions with centroids ``xs, ys`` (px), box counts, g_I sums and minima."""
    m = len(counts)
    area_px2 = counts * float(box_px) ** 2
    if center_px is not None and pixel_size_um is not None:
        x_mm, y_mm, r_mm, th = px_to_mm(xs, ys, center_px, pixel_size_um)
    else:
        x_mm = y_mm = r_mm = th = np.full(m, np.nan)
    area_mm2 = area_px2 * (pixel_size_um / 1000.0) ** 2 if pixel_size_um is not None else np.full(m, np.nan)
    return {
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
