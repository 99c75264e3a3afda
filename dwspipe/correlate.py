"""g_I correlation maps: Pearson coefficient of two frames over square boxes.

The public functions validate their inputs, allocate the outputs and call one
Numba kernel of :mod:`dwspipe.kernels.correlation` (see that module for the
streaming layout and the exactness argument).

Streaming use (what :func:`dwspipe.process` does): every frame's per-box sums
are computed once (:func:`frame_box_stats`) and reused by the two pairs the
frame belongs to; each pair then adds one cross-sum (:func:`pair_correlation`).
For integer frames the new frame's sums are by default computed lazily, in the
same pass as the cross-sum of the pair that first uses them, so each pair
reads both frames exactly once. :func:`correlation_map` is the one-shot form.

Supported dtypes: uint8, uint16 (exact integer sums), float32, float64
(two-pass form). One conversion rule for everything else: float16 becomes
float32; any other integer dtype (int8, int16, int32, int64, uint32, uint64)
becomes float64 (exact for |values| < 2**53) and takes the float path;
non-native byte order is swapped to native. bool, complex and object arrays
are rejected.
"""

from __future__ import annotations

import numbers

import numba
import numpy as np

from .errors import InputError
from .geometry import mask_boxes
from .kernels import correlation as _k

__all__ = ["BoxStats", "correlation_map", "frame_box_stats", "pair_correlation"]

#: dtypes the kernels take directly
_INT = (np.dtype(np.uint8), np.dtype(np.uint16))
_FLOAT = (np.dtype(np.float32), np.dtype(np.float64))
#: int64 accumulators hold sum(I*J) <= n * max^2 and r^2 < n^2 below this
_INT64_LIMIT = 2**63 - 1


class BoxStats:
    """Per-frame, per-box statistics reused by both pairs a frame belongs to.

    Opaque to callers: build it with :func:`frame_box_stats` and pass it to
    :func:`pair_correlation`. Integer frames store the nearest-integer box mean
    ``shift`` and ``resid = sum I - n * shift`` (int64); float frames store the
    float64 box mean and ``resid = sum (I - mean)``. ``m2`` is the sum of
    squared deviations from the box mean and ``inv_sd = 1 / sqrt(m2)`` (NaN
    where the variance is zero or undefined), both float64. Entries of boxes
    that are not ``active`` are meaningless.

    Statistics of integer frames may be *pending* (``frame_box_stats(...,
    lazy=True)``, the default): they hold a reference to the frame and are
    computed exactly once, either inside the first :func:`pair_correlation`
    that has this frame as its later frame ``b`` (fused with that pair's cross
    sums: one pass over both frames) or on first access to the arrays or
    :meth:`compute`.
    """

    __slots__ = ("shape", "dtype", "box", "active", "_shift", "_resid", "_m2", "_inv_sd", "_frame")

    def __init__(self, shape, dtype, box, active, shift, resid, m2, inv_sd, frame=None):
        self.shape = shape
        self.dtype = dtype
        self.box = box
        self.active = active
        self._shift, self._resid, self._m2, self._inv_sd = shift, resid, m2, inv_sd
        self._frame = frame  # not None while pending

    @property
    def pending(self) -> bool:
        """True until the sums have been computed."""
        return self._frame is not None

    def compute(self) -> "BoxStats":
        """Compute pending sums now (no-op otherwise); returns ``self``."""
        if self._frame is not None:
            _k.frame_stats_int(
                self._frame, self.box, self.active, numba.get_num_threads(),
                self._shift, self._resid, self._m2, self._inv_sd,
            )
            self._frame = None
        return self

    @property
    def shift(self) -> np.ndarray:
        return self.compute()._shift

    @property
    def resid(self) -> np.ndarray:
        return self.compute()._resid

    @property
    def m2(self) -> np.ndarray:
        return self.compute()._m2

    @property
    def inv_sd(self) -> np.ndarray:
        return self.compute()._inv_sd

    def __repr__(self) -> str:
        state = "pending" if self.pending else "computed"
        return f"BoxStats({self.shape[0]}x{self.shape[1]} {self.dtype}, box={self.box}, {int(self.active.sum())} active boxes, {state})"


def _same_buffer(x: np.ndarray, y: np.ndarray) -> bool:
    """True when ``x`` and ``y`` view exactly the same memory with the same layout."""
    if x is y:
        return True
    return (
        x.shape == y.shape
        and x.strides == y.strides
        and x.dtype == y.dtype
        and x.__array_interface__["data"][0] == y.__array_interface__["data"][0]
    )


def _as_frame(x, name: str) -> np.ndarray:
    """Validate one frame and apply the documented dtype rule."""
    x = np.asarray(x)
    if x.ndim != 2:
        raise InputError(f"{name}: expected a 2-D frame, got an array of shape {x.shape}")
    if x.size == 0:
        raise InputError(f"{name}: the frame is empty (shape {x.shape})")
    dt = x.dtype
    if dt.kind == "b" or dt.kind not in "uif":
        raise InputError(f"{name}: unsupported dtype {dt} (expected uint8, uint16, float32 or float64)")
    if not dt.isnative:
        dt = dt.newbyteorder("=")
    if dt in _INT or dt in _FLOAT:
        target = dt
    elif dt.kind == "f" and dt.itemsize < 4:
        target = np.dtype(np.float32)
    elif dt.kind == "f":
        raise InputError(f"{name}: unsupported dtype {dt} (expected uint8, uint16, float32 or float64)")
    else:
        target = np.dtype(np.float64)
    return np.ascontiguousarray(x, dtype=target)


def _as_pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Validate two frames: 2-D, same shape, same dtype (before conversion)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim == 2 and b.ndim == 2:
        if a.shape != b.shape:
            raise InputError(f"b: frame shape {b.shape} differs from a's shape {a.shape}")
        if a.dtype.newbyteorder("=") != b.dtype.newbyteorder("="):
            raise InputError(f"b: frame dtype {b.dtype} differs from a's dtype {a.dtype}")
    return _as_frame(a, "a"), _as_frame(b, "b")


def _check_box(box, shape) -> int:
    if isinstance(box, bool) or not isinstance(box, numbers.Integral):
        raise InputError(f"box: expected an integer number of pixels, got {box!r}")
    box = int(box)
    h, w = shape
    if box < 2:
        raise InputError(f"box: expected at least 2 pixels, got {box}")
    if box > h or box > w:
        raise InputError(f"box: a box of {box} px is larger than the frame ({h}x{w} px)")
    return box


def _check_active(active, grid) -> np.ndarray:
    active = np.asarray(active)
    if active.shape != grid:
        raise InputError(f"active: expected a boolean array of shape {grid} (boxes), got shape {active.shape}")
    if active.dtype != np.bool_:
        raise InputError(f"active: expected a boolean array, got dtype {active.dtype}")
    return np.ascontiguousarray(active)


def _check_exact(dtype: np.dtype, box: int) -> None:
    """The int64 box sums (at most box^2 * max^2) and r^2 < box^4 must not overflow."""
    top = int(np.iinfo(dtype).max)
    n = box * box
    if n * top * top > _INT64_LIMIT or n * n > _INT64_LIMIT:
        raise InputError(f"box: {box} px is too large for exact {dtype} sums (box^2 * max^2 must stay below 2^63)")


def frame_box_stats(frame: np.ndarray, *, box: int, active: np.ndarray, lazy: bool = True) -> BoxStats:
    """Per-box sums of one frame, computed only where ``active``.

    Parameters
    ----------
    frame : ndarray, shape (H, W)
        uint8, uint16, float32 or float64 (other dtypes: see the module rule).
    box : int
        Box side in pixels, ``2 <= box <= min(H, W)``.
    active : ndarray of bool, shape (H // box, W // box)
        Boxes to compute; the others are not touched at all, so a frame whose
        analysed region is a quarter of the image costs about a quarter.
    lazy : bool, default True
        For integer frames, defer the sums: they are computed once, fused
        into the first :func:`pair_correlation` that has this frame as ``b``
        (one pass over both frames instead of 1.5), or on first access. The
        frame must not be modified in place until then. Float frames are
        always computed at once.

    Returns
    -------
    BoxStats
        Opaque statistics for :func:`pair_correlation`.

    Raises
    ------
    InputError
        For a frame that is not 2-D, an unsupported dtype, a bad ``box`` or an
        ``active`` array of the wrong shape or dtype.
    """
    frame = _as_frame(frame, "frame")
    box = _check_box(box, frame.shape)
    grid = (frame.shape[0] // box, frame.shape[1] // box)
    active = _check_active(active, grid)
    # entries of inactive boxes are never read: no need to fill them
    m2 = np.empty(grid)
    inv_sd = np.empty(grid)
    if frame.dtype in _INT:
        _check_exact(frame.dtype, box)
        shift = np.empty(grid, dtype=np.int64)
        resid = np.empty(grid, dtype=np.int64)
        stats = BoxStats(frame.shape, frame.dtype, box, active.copy(), shift, resid, m2, inv_sd, frame)
        return stats if lazy else stats.compute()
    shift = np.empty(grid)
    resid = np.empty(grid)
    _k.frame_stats_float(frame, box, active, numba.get_num_threads(), shift, resid, m2, inv_sd)
    return BoxStats(frame.shape, frame.dtype, box, active.copy(), shift, resid, m2, inv_sd)


def pair_correlation(
    a: np.ndarray, b: np.ndarray, stats_a: BoxStats, stats_b: BoxStats, *, box: int, active: np.ndarray
) -> np.ndarray:
    """g_I of the pair ``(a, b)`` from the frames and their :func:`frame_box_stats`.

    Parameters
    ----------
    a, b : ndarray, shape (H, W)
        The two frames (same shape and dtype), exactly those the statistics
        were computed from (and not modified since).
    stats_a, stats_b : BoxStats
        Statistics of ``a`` and ``b`` computed with the same ``box`` on (at
        least) the ``active`` boxes.
    box : int
        Box side in pixels.
    active : ndarray of bool, shape (H // box, W // box)
        Boxes to compute.

    Returns
    -------
    ndarray of float64, shape (H // box, W // box)
        Pearson coefficient per box; NaN where not active, where either frame
        has zero variance over the box, or where a float box holds a NaN.

    Raises
    ------
    InputError
        For frames of different shapes or dtypes, statistics that do not
        match the frames, ``box`` or ``active``.
    """
    a, b = _as_pair(a, b)
    box = _check_box(box, a.shape)
    grid = (a.shape[0] // box, a.shape[1] // box)
    active = _check_active(active, grid)
    same_active = {}
    for name, st in (("stats_a", stats_a), ("stats_b", stats_b)):
        if not isinstance(st, BoxStats):
            raise InputError(f"{name}: expected BoxStats from frame_box_stats, got {type(st).__name__}")
        if st.shape != a.shape or st.dtype != a.dtype or st.box != box:
            raise InputError(
                f"{name}: statistics of a {st.shape} {st.dtype} frame with box {st.box} do not match "
                f"the {a.shape} {a.dtype} frames with box {box}"
            )
        same_active[name] = np.array_equal(st.active, active)
        if not same_active[name] and np.any(active & ~st.active):
            raise InputError(f"{name}: statistics were not computed for every active box")
    g = np.full(grid, np.nan)
    nthreads = numba.get_num_threads()
    if a.dtype in _INT:
        sa = stats_a.compute()
        if stats_b.pending and same_active["stats_b"] and _same_buffer(stats_b._frame, b):
            # one pass over both frames: b's sums fused with the cross sums
            _k.pair_int_fused(
                a, b, box, active, nthreads, sa._shift, sa._resid, sa._inv_sd,
                stats_b._shift, stats_b._resid, stats_b._m2, stats_b._inv_sd, g,
            )
            stats_b._frame = None
        else:
            sb = stats_b.compute()
            _k.pair_int(
                a, b, box, active, nthreads, sa._shift, sa._resid, sa._inv_sd, sb._shift, sb._resid, sb._inv_sd, g
            )
    else:
        _k.pair_float(
            a, b, box, active, nthreads,
            stats_a.shift, stats_a.resid, stats_a.inv_sd, stats_b.shift, stats_b.resid, stats_b.inv_sd, g,
        )
    return g


def correlation_map(a: np.ndarray, b: np.ndarray, *, box: int = 16, mask: np.ndarray | None = None) -> np.ndarray:
    """Pearson correlation of ``a`` and ``b`` over each ``box`` x ``box`` box.

    Parameters
    ----------
    a, b : ndarray, shape (H, W)
        Two frames of the same shape and dtype: uint8 and uint16 are summed
        exactly in integers; float32 and float64 use a per-box two-pass form.
        Other dtypes: float16 becomes float32, any other integer dtype becomes
        float64 (exact below 2**53); bool and complex are rejected.
    box : int, default 16
        Box side in pixels, ``2 <= box <= min(H, W)``. Boxes that would cross
        the right or bottom edge are dropped.
    mask : ndarray, shape (H, W), optional
        Nonzero pixels are analysed; a box not entirely inside the mask is NaN
        and is not computed.

    Returns
    -------
    ndarray of float64, shape (H // box, W // box)
        g_I per box; NaN where undefined (zero variance in either frame, a NaN
        pixel) or outside the mask. Accurate to a few ulp against a two-pass
        float64 reference, whatever the intensity offset.

    Raises
    ------
    InputError
        For frames that are not 2-D, of different shapes or dtypes, of an
        unsupported dtype, a bad ``box`` or a mask of the wrong shape.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> a = rng.integers(0, 4096, (64, 64), dtype=np.uint16)
    >>> g = correlation_map(a, a, box=16)
    >>> g.shape, bool(np.allclose(g, 1.0))
    ((4, 4), True)
    """
    a, b = _as_pair(a, b)
    box = _check_box(box, a.shape)
    active = mask_boxes(mask, a.shape, box)
    sa = frame_box_stats(a, box=box, active=active)
    sb = frame_box_stats(b, box=box, active=active)
    return pair_correlation(a, b, sa, sb, box=box, active=active)
