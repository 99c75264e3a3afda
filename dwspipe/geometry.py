"""Box grid geometry: box centres, radii and the analysed region.

Conventions (see DESIGN.md): x = column, y = row, in full-frame pixels; the
centre of box (i, j) is at ``(x, y) = (box*(j + 0.5), box*(i + 0.5))``;
millimetres are measured from the cell axis ``center_px`` scaled by
``pixel_size_um``. Boxes that would cross the right or bottom edge are dropped.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError

__all__ = [
    "grid_shape",
    "box_centres_px",
    "box_radii_mm",
    "mask_boxes",
    "analysed_boxes",
    "scene_analysed_boxes",
    "box_table",
    "px_to_mm",
]


def grid_shape(frame_shape: tuple[int, int], box: int) -> tuple[int, int]:
    """Number of whole boxes ``(ny, nx)`` in a frame of ``frame_shape``."""
    h, w = frame_shape
    if box > h or box > w:
        raise InputError(f"box_px: a box of {box} px is larger than the frame ({h}x{w} px)")
    return h // box, w // box


def box_centres_px(frame_shape: tuple[int, int], box: int) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``(x, y)`` of all boxes as 2-D float64 arrays of shape ``(ny, nx)``."""
    ny, nx = grid_shape(frame_shape, box)
    x = box * (np.arange(nx) + 0.5)
    y = box * (np.arange(ny) + 0.5)
    return np.broadcast_to(x[None, :], (ny, nx)).copy(), np.broadcast_to(y[:, None], (ny, nx)).copy()


def px_to_mm(x_px, y_px, center_px: tuple[float, float], pixel_size_um: float):
    """Full-frame pixel coordinates to mm relative to the cell axis: ``(x_mm, y_mm, r_mm, theta_rad)``.

    ``y_mm`` grows with the row index (image convention) so that ``theta_rad``
    is measured from the +x axis towards +y (clockwise on screen).
    """
    scale = pixel_size_um / 1000.0
    x_mm = (np.asarray(x_px, dtype=np.float64) - center_px[0]) * scale
    y_mm = (np.asarray(y_px, dtype=np.float64) - center_px[1]) * scale
    return x_mm, y_mm, np.hypot(x_mm, y_mm), np.arctan2(y_mm, x_mm)


def box_radii_mm(frame_shape: tuple[int, int], box: int, center_px, pixel_size_um: float) -> np.ndarray:
    """Distance (mm) of every box centre from the cell axis, shape ``(ny, nx)``."""
    x, y = box_centres_px(frame_shape, box)
    return px_to_mm(x, y, center_px, pixel_size_um)[2]


def mask_boxes(mask: np.ndarray | None, frame_shape: tuple[int, int], box: int) -> np.ndarray:
    """Boolean ``(ny, nx)``: True where every pixel of the box is inside ``mask`` (nonzero)."""
    ny, nx = grid_shape(frame_shape, box)
    if mask is None:
        return np.ones((ny, nx), dtype=bool)
    mask = np.asarray(mask)
    if mask.shape != tuple(frame_shape):
        raise InputError(f"mask: shape {mask.shape} does not match the frames' shape {tuple(frame_shape)}")
    m = mask[: ny * box, : nx * box] != 0
    return m.reshape(ny, box, nx, box).all(axis=(1, 3))


def analysed_boxes(frame_shape: tuple[int, int], box: int, *, mask=None, scene=None) -> np.ndarray:
    """Boxes to compute: inside the image, entirely inside the mask, and with
    their centre in the annulus ``r_inner_mm <= r <= r_outer_mm`` when the
    scene gives one. Boolean array of shape ``(ny, nx)``.
    """
    active = mask_boxes(mask, frame_shape, box)
    if scene is not None and scene.has_geometry:
        r = box_radii_mm(frame_shape, box, scene.cell.center_px, scene.camera.pixel_size_um)
        if scene.cell.r_inner_mm is not None:
            active &= r >= scene.cell.r_inner_mm
        if scene.cell.r_outer_mm is not None:
            active &= r <= scene.cell.r_outer_mm
    return active


def scene_analysed_boxes(frame_shape: tuple[int, int], scene) -> np.ndarray:
    """:func:`analysed_boxes` for a scene, reading its ``[analysis] mask`` if any."""
    from .frames import read_mask

    mask = read_mask(scene.analysis.mask) if scene.analysis.mask else None
    return analysed_boxes(tuple(frame_shape), scene.analysis.box_px, mask=mask, scene=scene)


def box_table(frame_shape: tuple[int, int], scene, active: np.ndarray):
    """The static observation grid: one row per analysed box (``dwspipe.schema.BOXES``).

    Positions in mm are NaN when the scene has no geometry, areas when it has
    no pixel size.
    """
    from .schema import BOXES, conform

    box = scene.analysis.box_px
    x, y = box_centres_px(tuple(frame_shape), box)
    ii, jj = np.nonzero(active)
    xs, ys = x[ii, jj], y[ii, jj]
    ps = scene.camera.pixel_size_um
    if scene.has_geometry:
        x_mm, y_mm, r_mm, _ = px_to_mm(xs, ys, scene.cell.center_px, ps)
    else:
        x_mm = y_mm = r_mm = np.full(len(xs), np.nan)
    area = np.full(len(xs), box * box * (ps / 1000.0) ** 2 if ps is not None else np.nan)
    return conform(
        {"i": ii, "j": jj, "x_px": xs, "y_px": ys, "x_mm": x_mm, "y_mm": y_mm, "r_mm": r_mm,
         "area_mm2": area, "flat": ii * active.shape[1] + jj},
        BOXES,
    )
