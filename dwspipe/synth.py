"""Synthetic DWS speckle sequences with known hot spots (the ground truth).

Physical model
--------------
The sample surface carries a complex Gaussian field ``S`` (circular, unit mean
intensity, white on the pixel grid: every pixel is an independent
sub-resolution scatterer). The camera images it through a circular pupil: the
image field is ``E = IFFT(P * FFT(S))`` with ``P = 1`` inside the pupil radius
``rho`` (cycles per pixel), so the intensity ``|E|^2`` is fully developed
speckle (exponential statistics, contrast 1). Its normalised autocovariance
is ``|2 J1(v)/v|^2`` with ``v = 2 pi rho d``, whose full width at half maximum
is ``0.5145 / rho`` pixels: the *speckle grain* ``speckle_px`` sets
``rho = 0.5145 / speckle_px``. The default grain of 2.2 px keeps ``rho`` below
0.25 cycles/px, so the intensity (bandwidth ``2 rho``) is sampled without
aliasing, and gives about 45 independent speckles per 16 x 16 box, which keeps
the g_I estimator noise small (background std ~0.002, decorrelated boxes
std ~0.1). The field is computed on a grid padded by ``pad_px`` on every side
so that the periodic FFT does not wrap one image edge onto the other: the
surface simply continues beyond the field of view.

Between two frames the phase of every surface pixel takes a small Gaussian step
of standard deviation ``sigma``. The field correlation of a pair is then
``<exp(i sigma xi)> = exp(-sigma^2/2)`` and, by the Siegert relation, the
intensity correlation is ``g_I = exp(-sigma^2)``: ``sigma =
sqrt(-ln(background_gI))`` (0.0708 rad for the default 0.995). A hot spot
injected in pair ``k`` (frames ``k-1``, ``k``) replaces the surface field inside
its disk by a fresh, independent complex Gaussian field at frame ``k``: the
pair's g_I drops to 0 there (up to estimator noise), and since the change is
permanent the next pair (frames ``k``, ``k+1``) sees only the background
decorrelation. A spot therefore shows in pair ``k`` only.

Camera: ``lambda = photons * I`` photo-electrons per pixel (``photons`` is the
mean), shot noise Poisson(lambda) plus Gaussian read noise of ``read_noise_e``
electrons, then scaled so that the mean intensity sits at ``mean_level`` of the
full scale, rounded and clipped to ``[0, 2**bit_depth - 1]`` (8-bit frames as
uint8, 12- and 16-bit frames as uint16). ``bit_depth=32`` gives float32 frames
in units of the full scale (mean ``mean_level``), neither rounded nor clipped.
Shot noise is drawn exactly (``numpy.random.Generator.poisson``) where
``lambda < 100`` e-; above, it is drawn from its normal approximation (mean and
variance ``lambda``; the skewness ``1/sqrt(lambda)`` < 0.1 is the only
difference), which keeps a 512 x 512 frame at ~15 ms.

Hot spots
---------
Spots form an inhomogeneous Poisson process in space and time with a rate
``rate(r_mm, t_s)`` in spots per mm^2 per s (per px^2 per s without a pixel
size), drawn by thinning: candidates are drawn homogeneously with the bound
``rate_max`` over the bounding rectangle of the analysed region and over
``(0, T]`` (``T = (n_frames - 1) * frame_interval_s``); those whose centre falls
outside the analysed region are dropped (restricting a Poisson process to a
sub-region is exact, no area fraction is involved), and the rest are kept with
probability ``rate / rate_max``. The analysed region is the union of the boxes
dwspipe analyses (:func:`dwspipe.geometry.analysed_boxes`: whole boxes inside
the image and the mask, with their centre in the annulus ``r_inner_mm ..
r_outer_mm`` when the scene gives one), so the area that normalises an
injected density is exactly the area the pipeline observes. A spot drawn at
time ``t`` belongs to the pair ``k = ceil(t / frame_interval_s)`` whose time is
``t_s = k * frame_interval_s``. Radii are uniform in ``spot_radius_boxes``
(in boxes). Within one pair, a spot closer to an earlier one than the sum of
their radii plus ``gap_px`` (default two boxes, so their hot boxes cannot touch
under 8-connectivity) is rejected: the truth is then unambiguous and the
injected rate is the rate of *resolved* spots, ``rate * P(no conflict)``. The
number of rejected candidates is recorded in the provenance; keep it small
(a few per cent) when comparing with ``rate`` itself, or compare with the truth
table, which lists exactly what was injected.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError

__all__ = [
    "RateProfile",
    "TabulatedRate",
    "SpeckleParams",
    "AnalysedRegion",
    "sample_spots",
    "speckle_frames",
    "synthesize",
    "SynthResult",
    "expected_count",
    "rate_from_provenance",
    "write_scene_toml",
    "seed_streams",
]

#: FWHM of the intensity autocovariance |2 J1(v)/v|^2 is 0.5145 / rho pixels
_FWHM_FACTOR = 0.514497
#: shot noise is exact Poisson below this many electrons, normal above
_POISSON_EXACT_BELOW = 100.0


# ---------------------------------------------------------------------------
# Rate profiles
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RateProfile:
    """A built-in hot-spot rate ``rate(r, t) = base * radial(r) * temporal(t)``.

    Parameters
    ----------
    base : float
        Rate at ``r = r0_mm`` and ``t = 0``, in spots per mm^2 per s (per px^2
        per s when positions are in pixels only).
    radial : str
        ``"uniform"``, ``"r^-2"`` (``(r0/r)^2``) or ``"power:K"``
        (``(r/r0)^K``).
    temporal : str
        ``"constant"``, ``"exp:TAU_S"`` (``exp(-t/TAU)``) or
        ``"log-creep:T0_S"`` (``1/(1 + t/T0)``, the logarithmic creep whose
        cumulative count grows as ``T0 log(1 + t/T0)``).
    r0_mm : float or None
        Reference radius of the radial profile (the vane radius R0); required
        unless ``radial`` is uniform.

    Examples
    --------
    >>> p = RateProfile.parse(1e-3, "r^-2", "exp:100", r0_mm=10.0)
    >>> float(p(np.array(20.0), np.array(0.0)))
    0.00025
    """

    base: float
    radial: str = "uniform"
    temporal: str = "constant"
    r0_mm: float | None = None
    #: parsed exponent of the radial power law (0 for uniform)
    exponent: float = field(default=0.0, compare=False)
    #: parsed time scale of the temporal profile (None for constant)
    time_s: float | None = field(default=None, compare=False)
    temporal_kind: str = field(default="constant", compare=False)

    @classmethod
    def parse(cls, base: float, radial: str = "uniform", temporal: str = "constant", *,
              r0_mm: float | None = None) -> RateProfile:
        """Build a profile from the CLI spellings (see the class docstring)."""
        try:
            base = float(base)
        except (TypeError, ValueError):
            raise InputError(f"rate: must be a number of spots per mm^2 per s, got {base!r}") from None
        if not math.isfinite(base) or base < 0:
            raise InputError(f"rate: must be a finite number >= 0, got {base!r}")
        radial = str(radial).strip()
        if radial == "uniform":
            k = 0.0
        elif radial in ("r^-2", "r-2"):
            k = -2.0
        elif radial.startswith("power:"):
            try:
                k = float(radial.split(":", 1)[1])
            except ValueError:
                raise InputError(f"radial profile: power:K needs a number K, got {radial!r}") from None
            if not math.isfinite(k):
                raise InputError(f"radial profile: power:K needs a finite K, got {radial!r}")
        else:
            raise InputError(f"radial profile: expected 'uniform', 'r^-2' or 'power:K', got {radial!r}")
        if k != 0.0:
            if r0_mm is None:
                raise InputError(
                    f"radial profile {radial!r} needs the cell geometry (pixel_size_um, center_px, r_inner_mm)"
                )
            r0_mm = float(r0_mm)
            if not (math.isfinite(r0_mm) and r0_mm > 0):
                raise InputError(f"radial profile {radial!r}: reference radius r_inner_mm must be > 0, got {r0_mm!r}")
        temporal = str(temporal).strip()
        if temporal == "constant":
            kind, ts = "constant", None
        else:
            kind, _, val = temporal.partition(":")
            if kind not in ("exp", "log-creep") or not val:
                raise InputError(
                    f"temporal profile: expected 'constant', 'exp:TAU_S' or 'log-creep:T0_S', got {temporal!r}"
                )
            try:
                ts = float(val)
            except ValueError:
                raise InputError(f"temporal profile {temporal!r}: the time scale must be a number of seconds") from None
            if not (math.isfinite(ts) and ts > 0):
                raise InputError(f"temporal profile {temporal!r}: the time scale must be > 0 s")
        return cls(base, radial, temporal, r0_mm, exponent=k, time_s=ts, temporal_kind=kind)

    def radial_factor(self, r_mm) -> np.ndarray:
        r = np.asarray(r_mm, dtype=np.float64)
        if self.exponent == 0.0:
            return np.ones_like(r)
        with np.errstate(divide="ignore", invalid="ignore"):
            return (r / self.r0_mm) ** self.exponent

    def temporal_factor(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=np.float64)
        if self.temporal_kind == "constant":
            return np.ones_like(t)
        if self.temporal_kind == "exp":
            return np.exp(-t / self.time_s)
        return 1.0 / (1.0 + t / self.time_s)

    def __call__(self, r_mm, t_s) -> np.ndarray:
        """Rate in spots per mm^2 per s at radius ``r_mm`` and time ``t_s`` (broadcast)."""
        return self.base * self.radial_factor(r_mm) * self.temporal_factor(t_s)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "builtin", "base": self.base, "radial": self.radial,
                "temporal": self.temporal, "r0_mm": self.r0_mm}


@dataclass(frozen=True)
class TabulatedRate:
    """A rate tabulated on a grid ``(r_mm, t_s)``, evaluated by bilinear interpolation.

    Used to record a user-supplied callable rate in the provenance, and to
    rebuild it with :func:`rate_from_provenance`. Outside the grid the nearest
    edge value is used.
    """

    r_mm: tuple[float, ...]
    t_s: tuple[float, ...]
    rate: tuple[tuple[float, ...], ...]  # [len(r_mm)][len(t_s)]
    description: str = ""

    def __call__(self, r_mm, t_s) -> np.ndarray:
        r = np.asarray(self.r_mm, dtype=np.float64)
        t = np.asarray(self.t_s, dtype=np.float64)
        table = np.asarray(self.rate, dtype=np.float64)
        rq, tq = np.broadcast_arrays(np.asarray(r_mm, dtype=np.float64), np.asarray(t_s, dtype=np.float64))

        def _idx(grid, q):
            if len(grid) == 1:
                z = np.zeros(q.shape, dtype=np.int64)
                return z, z, np.zeros(q.shape)
            q = np.clip(q, grid[0], grid[-1])
            i = np.clip(np.searchsorted(grid, q, side="right") - 1, 0, len(grid) - 2)
            w = (q - grid[i]) / (grid[i + 1] - grid[i])
            return i, i + 1, w

        i0, i1, wr = _idx(r, rq)
        j0, j1, wt = _idx(t, tq)
        return ((1 - wr) * (1 - wt) * table[i0, j0] + wr * (1 - wt) * table[i1, j0]
                + (1 - wr) * wt * table[i0, j1] + wr * wt * table[i1, j1])

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "table", "description": self.description, "r_mm": list(self.r_mm),
                "t_s": list(self.t_s), "rate": [list(row) for row in self.rate]}


def rate_from_provenance(prov: dict[str, Any]) -> Callable:
    """Rebuild the injected rate ``rate(r_mm, t_s)`` from a truth file's provenance.

    ``prov`` is :func:`dwspipe.io.read_provenance` of ``truth.parquet`` (or its
    ``"rate"`` entry). Built-in profiles are rebuilt exactly; a callable rate
    comes back as the :class:`TabulatedRate` recorded at synthesis time.
    """
    d = prov.get("rate", prov)
    if not isinstance(d, dict) or d.get("kind") not in ("builtin", "table"):
        raise InputError("provenance: no injected rate profile found (expected a 'rate' entry)")
    if d["kind"] == "builtin":
        return RateProfile.parse(d["base"], d["radial"], d["temporal"], r0_mm=d.get("r0_mm"))
    return TabulatedRate(tuple(d["r_mm"]), tuple(d["t_s"]), tuple(tuple(row) for row in d["rate"]),
                         d.get("description", ""))


# ---------------------------------------------------------------------------
# The analysed region
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class AnalysedRegion:
    """The union of analysed boxes: where spot centres may fall.

    Attributes
    ----------
    boxes : numpy.ndarray
        Boolean ``(ny, nx)`` box grid (:func:`dwspipe.geometry.analysed_boxes`).
    box_px : int
    shape : tuple of int
        Frame shape ``(H, W)``.
    center_px : tuple of float or None
    pixel_size_um : float or None
        When None, areas and rates are per px^2 and radii are NaN.
    """

    boxes: np.ndarray
    box_px: int
    shape: tuple[int, int]
    center_px: tuple[float, float] | None = None
    pixel_size_um: float | None = None

    @classmethod
    def from_scene(cls, shape: tuple[int, int], scene=None, *, mask=None, box_px: int | None = None) -> AnalysedRegion:
        from .geometry import analysed_boxes

        box = int(box_px if box_px is not None else (scene.analysis.box_px if scene is not None else 16))
        boxes = analysed_boxes(tuple(shape), box, mask=mask, scene=scene)
        geom = scene is not None and scene.has_geometry
        return cls(boxes, box, tuple(int(s) for s in shape),
                   tuple(scene.cell.center_px) if geom else None,
                   float(scene.camera.pixel_size_um) if geom else None)

    @property
    def has_geometry(self) -> bool:
        return self.center_px is not None and self.pixel_size_um is not None

    @property
    def unit_area(self) -> float:
        """Area of one pixel in the rate's unit (mm^2, or 1 px^2 without geometry)."""
        return (self.pixel_size_um / 1000.0) ** 2 if self.has_geometry else 1.0

    @property
    def area(self) -> float:
        """Area of the region in mm^2 (px^2 without geometry)."""
        return float(self.boxes.sum()) * self.box_px**2 * self.unit_area

    def contains(self, x_px, y_px) -> np.ndarray:
        x = np.asarray(x_px, dtype=np.float64)
        y = np.asarray(y_px, dtype=np.float64)
        ny, nx = self.boxes.shape
        j = np.floor(x / self.box_px).astype(np.int64)
        i = np.floor(y / self.box_px).astype(np.int64)
        ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        out = np.zeros(x.shape, dtype=bool)
        out[ok] = self.boxes[i[ok], j[ok]]
        return out

    def r_mm(self, x_px, y_px) -> np.ndarray:
        if not self.has_geometry:
            return np.full(np.shape(x_px), np.nan)
        from .geometry import px_to_mm

        return px_to_mm(x_px, y_px, self.center_px, self.pixel_size_um)[2]

    def observed_part(self, x_px, y_px, radius_px) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centroid ``(x, y)`` and area fraction of each disk's part inside the region.

        A disk entirely inside analysed boxes gives its centre and 1; a cut
        disk is measured on the pixel grid (pixel centres inside the disk and
        inside an analysed box). A detector that sees only the analysed boxes can at best
        report this centroid: it differs from the disk centre for spots cut by
        the mask, the image edge or the annulus. NaN centroid where nothing of
        the disk is analysed.
        """
        x_px, y_px, radius_px = (np.asarray(v, dtype=np.float64) for v in (x_px, y_px, radius_px))
        n = x_px.size
        xo, yo, fr = np.full(n, np.nan), np.full(n, np.nan), np.zeros(n)
        h, w = self.shape
        b = self.box_px
        ny, nx = self.boxes.shape
        pix = np.zeros((h, w), dtype=bool)
        pix[: ny * b, : nx * b] = np.repeat(np.repeat(self.boxes, b, axis=0), b, axis=1)
        for k in range(n):
            x, y, r = x_px[k], y_px[k], radius_px[k]
            bi0, bi1 = int(math.floor((y - r) / b)), int(math.floor((y + r) / b)) + 1
            bj0, bj1 = int(math.floor((x - r) / b)), int(math.floor((x + r) / b)) + 1
            if bi0 >= 0 and bj0 >= 0 and bi1 <= ny and bj1 <= nx and self.boxes[bi0:bi1, bj0:bj1].all():
                xo[k], yo[k], fr[k] = x, y, 1.0  # the whole disk is analysed
                continue
            i0, i1 = max(int(math.floor(y - r)), 0), min(int(math.ceil(y + r)) + 1, h)
            j0, j1 = max(int(math.floor(x - r)), 0), min(int(math.ceil(x + r)) + 1, w)
            yy = np.arange(i0, i1, dtype=np.float64)[:, None] + 0.5
            xx = np.arange(j0, j1, dtype=np.float64)[None, :] + 0.5
            disk = (xx - x) ** 2 + (yy - y) ** 2 <= r * r
            seen = disk & pix[i0:i1, j0:j1]
            m = int(seen.sum())
            fr[k] = m / (math.pi * r * r)
            if m:
                yi, xi = np.nonzero(seen)
                xo[k] = float((xi + j0 + 0.5).mean())
                yo[k] = float((yi + i0 + 0.5).mean())
        return xo, yo, np.minimum(fr, 1.0)

    def bounds_px(self) -> tuple[float, float, float, float]:
        """Bounding rectangle ``(x0, x1, y0, y1)`` of the analysed boxes, pixels."""
        ii, jj = np.nonzero(self.boxes)
        b = self.box_px
        return float(jj.min() * b), float((jj.max() + 1) * b), float(ii.min() * b), float((ii.max() + 1) * b)

    def sample_points(self, n_sub: int = 4) -> tuple[np.ndarray, np.ndarray]:
        """Centres of an ``n_sub x n_sub`` sub-grid in every analysed box (for integrals)."""
        ii, jj = np.nonzero(self.boxes)
        off = (np.arange(n_sub) + 0.5) * self.box_px / n_sub
        ox, oy = np.meshgrid(off, off)
        x = (jj[:, None] * self.box_px + ox.ravel()[None, :]).ravel()
        y = (ii[:, None] * self.box_px + oy.ravel()[None, :]).ravel()
        return x, y


def expected_count(rate: Callable | float, region: AnalysedRegion, *, t_start_s: float, t_end_s: float,
                   r_min_mm: float = -np.inf, r_max_mm: float = np.inf, n_sub: int = 8,
                   n_t: int = 64) -> float:
    """Expected number of spots the sampler draws (before overlap rejection).

    Integrates ``rate(r, t)`` over the part of the analysed region with
    ``r_min_mm <= r < r_max_mm`` (midpoint rule on an ``n_sub x n_sub``
    sub-grid of every box) and over ``t_start_s .. t_end_s`` (``n_t`` midpoints).
    Without geometry the radius bounds must be left open.
    """
    x, y = region.sample_points(n_sub)
    r = region.r_mm(x, y)
    if region.has_geometry:
        sel = (r >= r_min_mm) & (r < r_max_mm)
        x, r = x[sel], r[sel]
    elif np.isfinite(r_min_mm) or np.isfinite(r_max_mm):
        raise InputError("expected_count: radius bounds need a region with geometry")
    cell_area = (region.box_px / n_sub) ** 2 * region.unit_area
    if t_end_s <= t_start_s or x.size == 0:
        return 0.0
    edges = np.linspace(t_start_s, t_end_s, n_t + 1)
    tm = 0.5 * (edges[1:] + edges[:-1])
    lam = _evaluate_rate(rate, r[:, None], tm[None, :])
    return float(lam.sum() * cell_area * (t_end_s - t_start_s) / n_t)


def _evaluate_rate(rate, r_mm, t_s) -> np.ndarray:
    if callable(rate):
        try:
            lam = np.asarray(rate(r_mm, t_s), dtype=np.float64)
        except InputError:
            raise
        except Exception as exc:  # a user callable: report, do not crash obscurely
            raise InputError(
                f"rate: the rate callable failed on arrays r_mm, t_s ({type(exc).__name__}: {exc})"
            ) from None
    else:
        lam = np.asarray(float(rate), dtype=np.float64)
    try:
        lam = np.broadcast_to(lam, np.broadcast_shapes(np.shape(r_mm), np.shape(t_s)))
    except ValueError:
        raise InputError("rate: the rate callable must return an array broadcastable to (r_mm, t_s)") from None
    if not np.all(np.isfinite(lam)) or np.any(lam < 0):
        raise InputError("rate: the rate must be finite and >= 0 everywhere in the analysed region")
    return lam


# ---------------------------------------------------------------------------
# Spot sampler
# ---------------------------------------------------------------------------


def sample_spots(
    region: AnalysedRegion,
    rate: Callable | float,
    *,
    n_frames: int,
    frame_interval_s: float,
    seed: int | np.random.Generator | np.random.SeedSequence,
    spot_radius_boxes: tuple[float, float] = (1.5, 3.0),
    gap_px: float | None = None,
    rate_max: float | None = None,
    overlap: str = "reject",
) -> tuple[Any, dict[str, Any]]:
    """Draw hot spots as an inhomogeneous Poisson process by thinning.

    Parameters
    ----------
    region : AnalysedRegion
        Where spot centres may fall.
    rate : callable or float
        ``rate(r_mm, t_s)`` in spots per mm^2 per s (per px^2 per s without
        geometry, when ``r_mm`` is NaN), vectorised over numpy arrays; or a
        constant.
    n_frames, frame_interval_s : int, float
        Frames are at ``t = k * frame_interval_s``; pair ``k`` covers
        ``((k-1) dt, k dt]``.
    seed : int, SeedSequence or Generator
    spot_radius_boxes : (float, float)
        Radii are uniform in this range, in boxes.
    gap_px : float or None
        Minimum free distance between two disks of one pair (default
        ``2 * box_px``).
    rate_max : float or None
        Upper bound of the rate over the region and run; by default the
        maximum on a fine (r, t) grid times 1.1. If a candidate exceeds the
        bound an :class:`InputError` asks for an explicit one.
    overlap : ``"reject"``, ``"defer"`` or ``"allow"``
        What to do with a spot closer to an earlier one of the same pair than
        their radii plus ``gap_px``: ``"reject"`` drops it (the rate is then
        that of *resolved* spots); ``"defer"`` moves it to the next pair where
        it fits (first come, first served; positions and counts are kept, its
        ``t_s`` is delayed by whole intervals; spots still pending after the
        last pair are dropped and counted); ``"allow"`` keeps overlaps (for
        testing the sampler: the truth is then ambiguous).

    Returns
    -------
    truth : pandas.DataFrame
        Schema :data:`dwspipe.schema.TRUTH` plus ``t_s`` (the pair's time),
        ``t_event_s`` (the drawn time), ``r_mm`` (NaN without geometry), and
        ``x_obs_px``, ``y_obs_px``, ``observed_fraction``: the centroid and
        area fraction of the disk's part inside the analysed region (see
        :meth:`AnalysedRegion.observed_part`).
    stats : dict
        ``rate_max``, ``n_candidates`` (homogeneous draws over the bounding
        rectangle), ``n_in_region``, ``n_thinned`` (kept by thinning),
        ``n_rejected_overlap``, ``n_deferred``, ``max_delay_pairs``,
        ``n_dropped_at_end``, ``n_spots``, ``region_area`` and its unit.
    """
    import pandas as pd

    from .schema import TRUTH, conform

    n_frames = _check_int(n_frames, "n_frames", minimum=2)
    dt = _check_positive(frame_interval_s, "frame_interval_s")
    rmin_b, rmax_b = _check_radius_range(spot_radius_boxes)
    box = region.box_px
    gap = 2.0 * box if gap_px is None else float(gap_px)
    if not (math.isfinite(gap) and gap >= 0):
        raise InputError(f"gap_px must be >= 0, got {gap_px!r}")
    if overlap not in ("reject", "defer", "allow"):
        raise InputError(f"overlap must be 'reject', 'defer' or 'allow', got {overlap!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    t_total = (n_frames - 1) * dt
    stats: dict[str, Any] = {
        "region_area": region.area,
        "region_area_unit": "mm2" if region.has_geometry else "px2",
        "region_n_boxes": int(region.boxes.sum()),
        "duration_s": t_total,
        "n_candidates": 0,
        "n_in_region": 0,
        "n_thinned": 0,
        "n_rejected_overlap": 0,
        "n_deferred": 0,
        "max_delay_pairs": 0,
        "n_dropped_at_end": 0,
        "n_spots": 0,
        "rate_max": 0.0,
    }
    columns = {**TRUTH, "t_s": "float64", "t_event_s": "float64", "r_mm": "float64",
               "x_obs_px": "float64", "y_obs_px": "float64", "observed_fraction": "float64"}
    if region.boxes.sum() == 0:
        stats["rate_max"] = float(rate_max or 0.0)
        return conform(pd.DataFrame({k: [] for k in columns}), columns), stats
    x0, x1, y0, y1 = region.bounds_px()
    if rate_max is None:
        lam_max = _rate_bound(rate, region, t_total)
    else:
        lam_max = _check_positive(rate_max, "rate_max", allow_zero=True)
    stats["rate_max"] = lam_max
    rect_area = (x1 - x0) * (y1 - y0) * region.unit_area
    n = int(rng.poisson(lam_max * rect_area * t_total)) if lam_max > 0 else 0
    stats["n_candidates"] = n
    # one draw of every candidate attribute, in a fixed order (determinism)
    t = rng.uniform(0.0, t_total, n)
    x = rng.uniform(x0, x1, n)
    y = rng.uniform(y0, y1, n)
    u = rng.uniform(0.0, 1.0, n)
    rad = rng.uniform(rmin_b * box, rmax_b * box, n)
    inside = region.contains(x, y)
    stats["n_in_region"] = int(inside.sum())
    t, x, y, u, rad = t[inside], x[inside], y[inside], u[inside], rad[inside]
    r_mm = region.r_mm(x, y)
    lam = _evaluate_rate(rate, r_mm if region.has_geometry else np.full(x.shape, np.nan), t)
    if lam.size and lam.max() > lam_max * (1 + 1e-12):
        raise InputError(
            f"rate_max: the rate reaches {lam.max():.6g} but the thinning bound is {lam_max:.6g}; "
            "pass a larger rate_max"
        )
    keep = u * lam_max < lam
    t, x, y, rad, r_mm = t[keep], x[keep], y[keep], rad[keep], r_mm[keep]
    stats["n_thinned"] = int(keep.sum())
    order = np.argsort(t, kind="stable")
    t, x, y, rad, r_mm = t[order], x[order], y[order], rad[order], r_mm[order]
    frame = np.clip(np.ceil(t / dt).astype(np.int64), 1, n_frames - 1)
    accepted, frame, n_deferred, max_delay = _resolve_overlaps(frame, x, y, rad, gap, overlap, n_frames)
    stats["n_rejected_overlap"] = int((~accepted).sum()) if overlap == "reject" else 0
    stats["n_dropped_at_end"] = int((~accepted).sum()) if overlap == "defer" else 0
    stats["n_deferred"] = n_deferred
    stats["max_delay_pairs"] = max_delay
    stats["n_spots"] = int(accepted.sum())
    x_obs, y_obs, frac = region.observed_part(x[accepted], y[accepted], rad[accepted])
    df = pd.DataFrame({
        "frame": frame[accepted],
        "x_px": x[accepted],
        "y_px": y[accepted],
        "radius_px": rad[accepted],
        "t_s": frame[accepted] * dt,
        "t_event_s": t[accepted],
        "r_mm": r_mm[accepted],
        "x_obs_px": x_obs,
        "y_obs_px": y_obs,
        "observed_fraction": frac,
    })
    df = df.sort_values("frame", kind="stable").reset_index(drop=True)  # deferred spots move later
    return conform(df, columns), stats


def _resolve_overlaps(frame, x, y, rad, gap, overlap, n_frames):
    """Apply the overlap policy to time-sorted spots; return (kept, frame, n_deferred, max_delay)."""
    accepted = np.ones(frame.shape, dtype=bool)
    frame = frame.copy()
    if overlap == "allow" or frame.size == 0:
        return accepted, frame, 0, 0
    drawn = frame.copy()
    by_pair: dict[int, list[int]] = {}
    for idx, f in enumerate(frame):
        by_pair.setdefault(int(f), []).append(idx)
    pending: list[int] = []
    n_deferred = 0
    for k in range(1, n_frames):
        kept: list[int] = []
        later: list[int] = []
        for idx in pending + by_pair.get(k, []):
            if kept:
                kk = np.asarray(kept)
                if np.any(np.hypot(x[kk] - x[idx], y[kk] - y[idx]) < rad[kk] + rad[idx] + gap):
                    if overlap == "reject":
                        accepted[idx] = False
                    else:
                        later.append(idx)
                    continue
            kept.append(idx)
            frame[idx] = k
        n_deferred += sum(1 for idx in later if drawn[idx] == k)
        pending = later
    for idx in pending:  # still waiting after the last pair
        accepted[idx] = False
    delay = frame[accepted] - drawn[accepted]
    return accepted, frame, n_deferred, int(delay.max()) if delay.size else 0


def _rate_bound(rate, region: AnalysedRegion, t_total: float) -> float:
    """1.1 x the maximum of the rate on a fine grid over the region's radii and (0, T]."""
    if not callable(rate):
        return float(_evaluate_rate(rate, np.zeros(1), np.zeros(1)).max())
    if region.has_geometry:
        ii, jj = np.nonzero(region.boxes)
        b = region.box_px
        xs = np.concatenate([jj * b, (jj + 1) * b, jj * b, (jj + 1) * b]).astype(np.float64)
        ys = np.concatenate([ii * b, ii * b, (ii + 1) * b, (ii + 1) * b]).astype(np.float64)
        xc, yc = region.sample_points(2)
        r_all = np.concatenate([region.r_mm(xs, ys), region.r_mm(xc, yc)])
        r_grid = np.unique(np.concatenate([np.linspace(r_all.min(), r_all.max(), 513), r_all]))
    else:
        r_grid = np.full(1, np.nan)
    t_grid = np.linspace(0.0, t_total, 1025)
    lam = _evaluate_rate(rate, r_grid[:, None], t_grid[None, :])
    return float(lam.max()) * 1.1


# ---------------------------------------------------------------------------
# Speckle frames
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SpeckleParams:
    """Optics, dynamics and camera of the synthetic speckle (see the module docstring)."""

    #: FWHM of the intensity autocorrelation, pixels (pupil radius 0.5145/speckle_px cycles/px)
    speckle_px: float = 2.2
    #: expected g_I of a background pair, before camera noise
    background_gI: float = 0.995
    #: 8, 12, 16 (integers) or 32 (float32)
    bit_depth: int = 16
    #: mean photo-electrons per pixel
    photons: float = 1000.0
    #: Gaussian read noise, electrons
    read_noise_e: float = 5.0
    #: mean intensity as a fraction of the full scale
    mean_level: float = 0.1
    #: padding of the FFT grid on every side, pixels
    pad_px: int = 16

    def validate(self) -> SpeckleParams:
        sp = _check_positive(self.speckle_px, "speckle_px")
        if not 2.0 <= sp <= 16.0:
            raise InputError(f"speckle_px must lie in [2, 16] pixels, got {sp!r}")
        g = float(self.background_gI)
        if not (math.isfinite(g) and 0.0 < g < 1.0):
            raise InputError(f"background_gI must lie in (0, 1), got {self.background_gI!r}")
        if self.bit_depth not in (8, 12, 16, 32) or isinstance(self.bit_depth, bool):
            raise InputError(f"bit_depth must be 8, 12, 16 or 32 (float32), got {self.bit_depth!r}")
        ph = _check_positive(self.photons, "photons")
        rn = _check_positive(self.read_noise_e, "read_noise_e", allow_zero=True)
        ml = _check_positive(self.mean_level, "mean_level")
        if ml >= 1.0:
            raise InputError(f"mean_level must lie in (0, 1), got {ml!r}")
        pad = _check_int(self.pad_px, "pad_px", minimum=0)
        return SpeckleParams(sp, g, int(self.bit_depth), ph, rn, ml, pad)

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(np.uint8 if self.bit_depth == 8 else np.float32 if self.bit_depth == 32 else np.uint16)


def _complex_gaussian(rng: np.random.Generator, shape) -> np.ndarray:
    out = np.empty(shape, dtype=np.complex64)
    out.real = rng.standard_normal(shape, dtype=np.float32)
    out.imag = rng.standard_normal(shape, dtype=np.float32)
    out *= np.float32(np.sqrt(0.5))
    return out


def speckle_frames(
    shape: tuple[int, int],
    n_frames: int,
    spots=None,
    *,
    seed: int | np.random.SeedSequence,
    params: SpeckleParams | None = None,
) -> Iterator[np.ndarray]:
    """Yield ``n_frames`` speckle frames with hot spots injected.

    Parameters
    ----------
    shape : (int, int)
        Frame shape ``(H, W)``.
    n_frames : int
    spots : DataFrame or None
        Rows with ``frame``, ``x_px``, ``y_px``, ``radius_px`` (e.g. from
        :func:`sample_spots`): the surface field inside each disk is renewed at
        that frame, so the spot decorrelates pair ``frame`` only.
    seed : int or SeedSequence
        Same seed, same frames (byte for byte, on a given software stack).
    params : SpeckleParams

    Yields
    ------
    numpy.ndarray
        ``(H, W)`` frames of ``params.dtype``.
    """
    import scipy.fft as sfft

    p = (params or SpeckleParams()).validate()
    h, w = _check_shape(shape)
    n_frames = _check_int(n_frames, "n_frames", minimum=1)
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(_check_seed(seed))
    s_surface, s_camera = ss.spawn(2)
    rng_s = np.random.default_rng(s_surface)
    rng_c = np.random.default_rng(s_camera)
    pad = p.pad_px
    ph, pw = sfft.next_fast_len(h + 2 * pad), sfft.next_fast_len(w + 2 * pad)
    rho = _FWHM_FACTOR / p.speckle_px
    ky = sfft.fftfreq(ph)[:, None]
    kx = sfft.fftfreq(pw)[None, :]
    pupil = (kx**2 + ky**2) <= rho**2
    n_pupil = int(pupil.sum())
    pupil = pupil.astype(np.float32)
    # E|E|^2 = n_pupil / (ph*pw) for a white unit field: scale to unit mean intensity
    i_scale = np.float32(ph * pw / n_pupil)
    sigma = np.float32(math.sqrt(-math.log(p.background_gI)))
    full = np.float32(1.0 if p.bit_depth == 32 else 2**p.bit_depth - 1)
    gain = np.float32(p.mean_level * full / p.photons)
    read2 = np.float32(p.read_noise_e**2)
    by_frame = _spots_by_frame(spots)
    workers = min(2, os.cpu_count() or 1)

    surface = _complex_gaussian(rng_s, (ph, pw))
    phase = np.empty((ph, pw), dtype=np.complex64)
    yy = np.arange(ph, dtype=np.float64)[:, None] - pad + 0.5  # pixel-centre coordinates
    xx = np.arange(pw, dtype=np.float64)[None, :] - pad + 0.5
    for k in range(n_frames):
        if k > 0:
            xi = rng_s.standard_normal((ph, pw), dtype=np.float32)
            xi *= sigma
            np.cos(xi, out=phase.real)
            np.sin(xi, out=phase.imag)
            surface *= phase
            for x_c, y_c, rad in by_frame.get(k, ()):
                i0 = max(int(math.floor(y_c - rad + pad)), 0)
                i1 = min(int(math.ceil(y_c + rad + pad)) + 1, ph)
                j0 = max(int(math.floor(x_c - rad + pad)), 0)
                j1 = min(int(math.ceil(x_c + rad + pad)) + 1, pw)
                if i0 >= i1 or j0 >= j1:
                    continue
                disk = (xx[:, j0:j1] - x_c) ** 2 + (yy[i0:i1, :] - y_c) ** 2 <= rad**2
                fresh = _complex_gaussian(rng_s, (int(disk.sum()),))
                surface[i0:i1, j0:j1][disk] = fresh
        spec = sfft.fft2(surface, workers=workers)
        spec *= pupil
        field_ = sfft.ifft2(spec, workers=workers, overwrite_x=True)[pad : pad + h, pad : pad + w]
        lam = field_.real**2
        lam += field_.imag**2
        lam *= i_scale * np.float32(p.photons)
        # camera: shot noise (normal approximation above 100 e-, exact Poisson below) + read noise
        z = rng_c.standard_normal((h, w), dtype=np.float32)
        e = lam + np.sqrt(lam + read2) * z
        low = np.flatnonzero(lam < _POISSON_EXACT_BELOW)
        if low.size:
            lam_low = lam.ravel()[low]
            e.ravel()[low] = rng_c.poisson(lam_low).astype(np.float32) + np.float32(p.read_noise_e) * z.ravel()[low]
        e *= gain
        if p.bit_depth == 32:
            yield e.astype(np.float32, copy=False)
        else:
            np.rint(e, out=e)
            np.clip(e, 0, full, out=e)
            yield e.astype(p.dtype)


def _spots_by_frame(spots) -> dict[int, list[tuple[float, float, float]]]:
    out: dict[int, list[tuple[float, float, float]]] = {}
    if spots is None or len(spots) == 0:
        return out
    for col in ("frame", "x_px", "y_px", "radius_px"):
        if col not in spots:
            raise InputError(f"spots: missing column {col!r} (need frame, x_px, y_px, radius_px)")
    for f, x, y, r in zip(spots["frame"], spots["x_px"], spots["y_px"], spots["radius_px"]):
        out.setdefault(int(f), []).append((float(x), float(y), float(r)))
    return out


# ---------------------------------------------------------------------------
# Writing a synthetic sequence
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SynthResult:
    """What :func:`synthesize` wrote."""

    out_dir: Path
    frames: list[Path]
    scene_path: Path
    truth_path: Path
    mask_path: Path | None
    truth: Any  # pandas.DataFrame
    stats: dict[str, Any]


def synthesize(
    out_dir: str | Path,
    *,
    n_frames: int,
    shape: tuple[int, int] = (512, 512),
    seed: int,
    scene=None,
    rate: Callable | float = 0.0,
    radial_profile: str = "uniform",
    temporal_profile: str = "constant",
    rate_max: float | None = None,
    spot_radius_boxes: tuple[float, float] = (1.5, 3.0),
    gap_px: float | None = None,
    overlap: str = "reject",
    mask: np.ndarray | str | Path | None = None,
    params: SpeckleParams | None = None,
    bit_depth: int | None = None,
    fmt: str = "tif",
    stack: bool = False,
    compress: bool = False,
    overwrite: bool = False,
    **scene_overrides: Any,
) -> SynthResult:
    """Write a synthetic speckle sequence with known hot spots.

    Parameters
    ----------
    out_dir : path
        Created (written to a temporary folder beside it and renamed when
        complete). An existing non-empty folder is refused unless
        ``overwrite``.
    n_frames : int
        Number of frames (>= 2); pairs are 1 .. n_frames-1.
    shape : (int, int)
        Frame shape ``(H, W)``.
    seed : int
        Same seed and parameters, byte-identical frames.
    scene : Scene, path or None
        The scene (cell geometry, pixel size, interval, boxes, mask). Keyword
        ``scene_overrides`` (bare scene keys: ``pixel_size_um=100``,
        ``center_px=(0, 0)``, ``window_s=200`` ...) are applied over it.
    rate : float or callable
        A number: the base rate of the built-in profile
        (``radial_profile``, ``temporal_profile``, see :class:`RateProfile`),
        in spots per mm^2 per s (per px^2 per s without a pixel size). A
        callable ``rate(r_mm, t_s)`` (vectorised) is used as is, and the
        profile names must be left at their defaults.
    rate_max : float or None
        Thinning bound (see :func:`sample_spots`).
    spot_radius_boxes : (float, float)
        Disk radii, uniform in this range, in boxes.
    gap_px : float or None
        Minimum free distance between disks of one pair (default 2 boxes).
    overlap : ``"reject"`` or ``"defer"``
        Policy for a spot too close to an earlier one of its pair (see
        :func:`sample_spots`).
    mask : array, path, ``"half"`` or None
        Analysed pixels are nonzero; ``"half"`` analyses the left half of the
        image (columns < W // 2). Overrides the scene's mask. Written as
        ``mask.png``.
    params : SpeckleParams
        Optics, dynamics and camera; ``bit_depth`` overrides ``params.bit_depth``.
    fmt : ``"tif"`` or ``"png"``
        Frame file format (PNG: 8 to 16 bit only).
    stack : bool
        Write one multi-page ``frames.tif`` instead of single frames.
    compress : bool
        zlib (deflate) compression of TIFF frames (lossless).
    overwrite : bool
        Replace a non-empty ``out_dir``.

    Returns
    -------
    SynthResult

    Examples
    --------
    >>> res = synthesize(tmp / "seq", n_frames=4, shape=(64, 64), seed=1, rate=1e-4)  # doctest: +SKIP
    """
    from .io import provenance, write_parquet
    from .scene import Scene, load_scene

    # ---- validate everything before touching the disk
    h, w = _check_shape(shape)
    n_frames = _check_int(n_frames, "n_frames", minimum=2)
    seed = _check_seed(seed)
    if fmt not in ("tif", "png"):
        raise InputError(f"fmt must be 'tif' or 'png', got {fmt!r}")
    p = params or SpeckleParams()
    if bit_depth is not None:
        p = SpeckleParams(**{**asdict(p), "bit_depth": bit_depth})
    p = p.validate()
    if fmt == "png" and p.bit_depth == 32:
        raise InputError("bit_depth 32 (float32) cannot be written as PNG; use fmt='tif'")
    if fmt == "png" and stack:
        raise InputError("stack: a multi-page stack is a TIFF; do not combine it with PNG")
    if scene is None:
        sc = Scene().validated()
    elif isinstance(scene, Scene):
        sc = scene.validated()
    else:
        sc = load_scene(scene)
    if scene_overrides.get("frame_times") is not None or sc.camera.frame_times is not None:
        raise InputError("frame_times: synth writes uniformly spaced frames; give frame_interval_s instead")
    if mask is not None:  # the explicit mask wins over a scene key
        scene_overrides.pop("mask", None)
    sc = sc.with_overrides(**scene_overrides)
    from .geometry import grid_shape

    grid_shape((h, w), sc.analysis.box_px)
    mask_arr = _resolve_mask(mask if mask is not None else sc.analysis.mask, (h, w))
    region = AnalysedRegion.from_scene((h, w), sc, mask=mask_arr)
    if callable(rate):
        if radial_profile != "uniform" or temporal_profile != "constant":
            raise InputError("rate: a callable rate replaces the built-in profiles; leave them at their defaults")
        rate_fn: Callable = rate
    else:
        r0 = sc.cell.r_inner_mm if sc.has_geometry else None
        rate_fn = RateProfile.parse(rate, radial_profile, temporal_profile, r0_mm=r0 if r0 else None)
        if isinstance(rate_fn, RateProfile) and rate_fn.exponent != 0.0 and not sc.has_geometry:
            raise InputError(f"radial profile {radial_profile!r} needs pixel_size_um and center_px")
    out_dir = Path(out_dir)
    _check_out_dir(out_dir, overwrite)
    dt = sc.camera.frame_interval_s
    s_frames, s_spots = seed_streams(seed)
    truth, stats = sample_spots(region, rate_fn, n_frames=n_frames, frame_interval_s=dt, seed=s_spots,
                                spot_radius_boxes=spot_radius_boxes, gap_px=gap_px, rate_max=rate_max,
                                overlap=overlap)

    # ---- write into a temporary folder, rename when complete
    parent = out_dir.parent
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=parent))
    try:
        frames = _write_frames(tmp, speckle_frames((h, w), n_frames, truth, seed=s_frames, params=p),
                               n_frames=n_frames, shape=(h, w), dtype=p.dtype, fmt=fmt, stack=stack,
                               compress=compress)
        mask_name = None
        if mask_arr is not None:
            import cv2

            mask_name = "mask.png"
            if not cv2.imwrite(str(tmp / mask_name), np.where(np.asarray(mask_arr) != 0, 255, 0).astype(np.uint8)):
                raise InputError(f"mask: could not write {out_dir / mask_name}")
        write_scene_toml(tmp / "scene.toml", sc, mask=mask_name)
        rate_record = rate_fn.to_dict() if hasattr(rate_fn, "to_dict") else _tabulate(rate_fn, region, n_frames, dt)
        prov = provenance(
            command="synth",
            seed=seed,
            shape=[h, w],
            n_frames=n_frames,
            frame_interval_s=dt,
            params=asdict(p),
            spot_radius_boxes=list(spot_radius_boxes),
            gap_px=2.0 * region.box_px if gap_px is None else float(gap_px),
            overlap=overlap,
            fmt=fmt,
            stack=bool(stack),
            rate=rate_record,
            sampler=stats,
            scene=sc.to_dict(),
        )
        write_parquet(truth, tmp / "truth.parquet", prov)
        _replace_dir(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return SynthResult(
        out_dir=out_dir,
        frames=[out_dir / f.name for f in frames],
        scene_path=out_dir / "scene.toml",
        truth_path=out_dir / "truth.parquet",
        mask_path=None if mask_name is None else out_dir / mask_name,
        truth=truth,
        stats=stats,
    )


def seed_streams(seed: int) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """The two independent streams :func:`synthesize` derives from ``seed``: (frames, spots).

    ``speckle_frames(shape, n, truth, seed=frames)`` and ``sample_spots(...,
    seed=spots)`` with them reproduce a synthesized sequence in memory.
    """
    return tuple(np.random.SeedSequence(_check_seed(seed)).spawn(2))


def _tabulate(rate_fn, region: AnalysedRegion, n_frames: int, dt: float) -> dict[str, Any]:
    """Record a callable rate as a table on (r, t) for the provenance."""
    if region.has_geometry and region.boxes.any():
        x, y = region.sample_points(2)
        r = region.r_mm(x, y)
        pad_r = region.box_px * region.pixel_size_um / 1000.0
        r_grid = np.linspace(max(r.min() - pad_r, 0.0), r.max() + pad_r, 65)
    else:
        r_grid = np.array([np.nan])
    t_total = (n_frames - 1) * dt
    t_grid = np.linspace(0.0, t_total, min(n_frames, 513))
    lam = _evaluate_rate(rate_fn, r_grid[:, None], t_grid[None, :])
    tab = TabulatedRate(tuple(np.nan_to_num(r_grid).tolist()), tuple(t_grid.tolist()),
                        tuple(tuple(row) for row in lam.tolist()), repr(rate_fn))
    return tab.to_dict()


def _write_frames(folder: Path, frames: Iterator[np.ndarray], *, n_frames: int, shape, dtype, fmt: str,
                  stack: bool, compress: bool) -> list[Path]:
    import tifffile

    compression = "zlib" if compress else None
    if stack:
        path = folder / "frames.tif"
        if compress:  # tifffile cannot stream compressed pages into one series: buffer
            tifffile.imwrite(path, np.stack(list(frames)), compression=compression, photometric="minisblack")
        else:
            tifffile.imwrite(path, frames, shape=(n_frames, *shape), dtype=dtype, photometric="minisblack")
        return [path]
    digits = max(5, len(str(n_frames - 1)))
    out = []
    for k, frame in enumerate(frames):
        path = folder / f"frame_{k:0{digits}d}.{fmt}"
        if fmt == "tif":
            tifffile.imwrite(path, frame, compression=compression, photometric="minisblack")
        else:
            import cv2

            if not cv2.imwrite(str(path), frame):
                raise InputError(f"could not write PNG frame {path}")
        out.append(path)
    return out


def _check_out_dir(out_dir: Path, overwrite: bool) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"OUT_DIR {out_dir}: exists and is not a directory")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not overwrite:
        raise InputError(f"OUT_DIR {out_dir}: exists and is not empty (use --overwrite to replace it)")
    parent = out_dir.parent
    if not parent.is_dir():
        raise InputError(f"OUT_DIR {out_dir}: parent folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"OUT_DIR {out_dir}: parent folder {parent} is not writable")


def _replace_dir(tmp: Path, out_dir: Path) -> None:
    """Move the finished temporary folder onto ``out_dir`` (replacing an old one)."""
    old = None
    if out_dir.exists():
        old = out_dir.with_name(f".{out_dir.name}.old.{os.getpid()}")
        os.replace(out_dir, old)
    try:
        os.replace(tmp, out_dir)
    except BaseException:
        if old is not None:
            os.replace(old, out_dir)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    from .io import current_umask

    with contextlib.suppress(OSError):
        os.chmod(out_dir, 0o777 & ~current_umask())  # mkdtemp made it 0o700


def _resolve_mask(mask, shape) -> np.ndarray | None:
    if mask is None:
        return None
    h, w = shape
    if isinstance(mask, str) and mask == "half":
        m = np.zeros((h, w), dtype=np.uint8)
        m[:, : w // 2] = 1
        return m
    if isinstance(mask, (str, Path)):
        path = Path(mask)
        if not path.is_file():
            raise InputError(f"mask {path}: not found")
        import cv2

        arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if arr is None:
            raise InputError(f"mask {path}: not a readable image")
        mask = arr
    arr = np.asarray(mask)
    if arr.shape != (h, w):
        raise InputError(f"mask: shape {arr.shape} does not match the frame shape {(h, w)}")
    if not arr.any():
        raise InputError("mask: no pixel is analysed (the mask is all zero)")
    return arr


# ---------------------------------------------------------------------------
# scene.toml writer
# ---------------------------------------------------------------------------


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def write_scene_toml(path: str | Path, scene, *, mask: str | None = None) -> Path:
    """Write ``scene`` as TOML readable by :func:`dwspipe.scene.load_scene`.

    ``[camera]``, ``[cell]`` and ``[analysis]`` are always written (keys that
    are None are left out); the other sections only where they differ from
    the defaults. ``mask`` (a file name relative to the scene) replaces the
    scene's mask; paths to frame times and mechanics logs are not written.
    """
    from dataclasses import fields

    from .io import atomic_path
    from .scene import Scene

    default = Scene()
    lines = ["# written by dwspipe synth", ""]
    for sec in ("camera", "cell", "analysis", "density", "mechanics", "protocol", "model"):
        part = getattr(scene, sec)
        if sec not in ("camera", "cell", "analysis") and part == getattr(default, sec):
            continue
        body = []
        for f in fields(part):
            v = getattr(part, f.name)
            if (sec, f.name) in (("camera", "frame_times"), ("mechanics", "file")):
                continue
            if (sec, f.name) == ("analysis", "mask"):
                v = mask
            if v is None:
                continue
            body.append(f"{f.name} = {_toml_value(v)}")
        if body:
            lines += [f"[{sec}]", *body, ""]
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------


def _check_int(v, name: str, *, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {v!r}")
    return int(v)


def _check_seed(v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
        raise InputError(f"seed must be an integer >= 0, got {v!r}")
    return int(v)


def _check_positive(v, name: str, *, allow_zero: bool = False) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {v!r}") from None
    if not math.isfinite(f) or f < 0 or (f == 0 and not allow_zero):
        raise InputError(f"{name} must be a finite number {'>=' if allow_zero else '>'} 0, got {v!r}")
    return f


def _check_shape(shape) -> tuple[int, int]:
    try:
        h, w = (int(s) for s in shape)
        ok = all(int(s) == s and not isinstance(s, bool) for s in shape)
    except (TypeError, ValueError):
        raise InputError(f"shape must be (H, W) in pixels, got {shape!r}") from None
    if not ok or h < 16 or w < 16 or h > 16384 or w > 16384:
        raise InputError(f"shape must be (H, W) integers in [16, 16384], got {shape!r}")
    return h, w


def _check_radius_range(r) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in r)
    except (TypeError, ValueError):
        raise InputError(f"spot_radius_boxes must be (min, max) in boxes, got {r!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise InputError(f"spot_radius_boxes must satisfy 0 < min <= max, got {r!r}")
    return lo, hi
