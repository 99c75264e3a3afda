"""Synthetic sequences whose hot spots follow the fluidity model: rate = C · f(r, t).

The hot spots form an inhomogeneous Poisson process in space and time with
rate ``C · f(r, t_s / time_scale_s)`` spots per mm² per s, ``f`` the model's
fluidity for the scene's ``[protocol]`` and ``[model]`` (:func:`dwspipe.model.simulate`).
They are drawn by the generator's thinning sampler
(:func:`dwspipe.synth.sample_spots`) with the callable :class:`ModelRate`.

What is exact. Only the number of spots per pair can be observed (a spot drawn
at any time in ``(t_{k-1}, t_k]`` shows in pair k), and for a Poisson process
that number depends on the rate only through its integral over the pair. So
:class:`ModelRate` is the *pair-averaged* rate

    rate(r, t) = C · time_scale_s · [F(r, t_k) − F(r, t_{k-1})] / (t_k − t_{k-1})
    for t in (t_{k-1}, t_k],   F = ∫_0^t f dτ  (model time),

which gives exactly the per-pair spot counts of the instantaneous rate
``C f(r, t)``, however fast f changes within a pair (the modulation can be
faster than the frame rate, as in the paper), with no time discretisation.
In radius, ``F`` is computed on ``n_radii`` uniformly spaced radii spanning the
analysed region and interpolated linearly (relative error ~1e-4 for
``f ∝ r⁻²`` at 257 radii); positions a fraction of a box outside
``[r_inner_mm, r_outer_mm]`` (the corners of the outermost boxes) take the
value at the nearest end.

Two spots of one pair too close to be told apart are, by default here
(``overlap="defer"`` of :func:`dwspipe.synth.sample_spots`), not dropped but
moved to the next pair where they fit: every drawn spot is kept (except the
few still pending after the last pair, ``stats["n_dropped_at_end"]``), so the
injected constant is C itself; the price is a delay of a pair or two for a few
per cent of the spots. ``overlap="reject"`` (the generator's default) would
thin the process where it is densest and bias the fitted C low by the
rejected fraction.

:func:`synthesize_model` also writes a mechanical log ``mechanics.csv``
(``t_s, strain``: the model's mean strain at every frame time), a synthetic
rheometer for the N_c-against-strain slopes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError

__all__ = ["ModelRate", "model_rate", "synthesize_model"]


@dataclass(frozen=True, eq=False)
class ModelRate:
    """Pair-averaged model rate ``rate(r_mm, t_s)`` (see the module docstring).

    Attributes
    ----------
    r_grid_mm : ndarray (nr,)
        Radii of the table, ascending.
    pair_rate : ndarray (n_frames - 1, nr)
        Rate of pair k (row k - 1), spots per mm² per s.
    frame_interval_s : float
    constant : float
        C, spots per mm² per s per unit dimensionless fluidity.
    """

    r_grid_mm: np.ndarray
    pair_rate: np.ndarray
    frame_interval_s: float
    constant: float

    def __call__(self, r_mm, t_s) -> np.ndarray:
        r, t = np.broadcast_arrays(np.asarray(r_mm, dtype=np.float64), np.asarray(t_s, dtype=np.float64))
        n_pairs = self.pair_rate.shape[0]
        # the generator's convention: a spot at t belongs to pair ceil(t / dt), clipped to 1..n-1
        k = np.clip(np.ceil(t / self.frame_interval_s).astype(np.int64), 1, n_pairs) - 1
        g = self.r_grid_mm
        rc = np.clip(r, g[0], g[-1])
        j = np.clip(np.searchsorted(g, rc, side="right") - 1, 0, len(g) - 2)
        w = (rc - g[j]) / (g[j + 1] - g[j])
        return (1.0 - w) * self.pair_rate[k, j] + w * self.pair_rate[k, j + 1]

    def to_dict(self) -> dict[str, Any]:
        """Provenance record (the table itself, rounded to 8 significant digits)."""
        return {
            "kind": "model",
            "constant": self.constant,
            "frame_interval_s": self.frame_interval_s,
            "r_grid_mm": [float(f"{v:.8g}") for v in self.r_grid_mm],
            "pair_rate": [[float(f"{v:.8g}") for v in row] for row in self.pair_rate],
        }

    def expected_per_pair(self, r_mm, area_mm2) -> np.ndarray:
        """Expected spots per pair over points ``r_mm`` of areas ``area_mm2`` (a midpoint rule)."""
        rates = self(
            np.asarray(r_mm, dtype=np.float64)[None, :],
            (np.arange(self.pair_rate.shape[0]) + 1.0)[:, None] * self.frame_interval_s,
        )
        return rates @ np.asarray(area_mm2, dtype=np.float64) * self.frame_interval_s


def model_rate(
    scene, *, constant: float, n_frames: int, shape: tuple[int, int], mask=None, n_radii: int = 257, rtol: float = 1e-10
):
    """The pair-averaged model rate of a scene on its analysed region.

    Parameters
    ----------
    scene : Scene
        With ``[protocol]``, ``[model]``, the cell geometry and ``frame_interval_s``.
    constant : float
        C, spots per mm² per s per unit dimensionless fluidity (> 0).
    n_frames : int
        Frames at ``k · frame_interval_s``, k = 0 .. n_frames - 1.
    shape : (int, int)
        Frame shape (for the analysed region).
    mask : array, optional
        Analysed pixels nonzero.
    n_radii : int
        Radii of the interpolation table.
    rtol : float
        Model solver tolerance.

    Returns
    -------
    rate : ModelRate
    result : dwspipe.model.ModelResult
        ``simulate`` at the frame times (model units) on the table's radii.
    """
    from .comparison import _scene_model
    from .model import simulate
    from .synth import AnalysedRegion

    if not (isinstance(constant, (int, float)) and math.isfinite(constant) and constant > 0):
        raise InputError(f"constant: the model rate's constant C must be a positive number, got {constant!r}")
    if isinstance(n_radii, bool) or not isinstance(n_radii, int) or n_radii < 2:
        raise InputError(f"n_radii must be an integer >= 2, got {n_radii!r}")
    params, tau = _scene_model(scene)
    region = AnalysedRegion.from_scene(tuple(shape), scene, mask=mask)
    if not region.boxes.any():
        raise InputError("model rate: the scene analyses no box of the frame (check center_px and the radii)")
    x, y = region.sample_points(4)
    r = region.r_mm(x, y)
    half = region.box_px * region.pixel_size_um / 1000.0
    lo = max(params.r_inner, float(r.min()) - half)
    hi = min(params.r_outer, float(r.max()) + half)
    if not hi > lo:
        lo, hi = params.r_inner, params.r_outer
    grid = np.linspace(lo, hi, n_radii)
    dt = scene.camera.frame_interval_s
    times_s = np.arange(n_frames, dtype=np.float64) * dt
    res = simulate(params, times=times_s / tau, radii=grid, rtol=rtol)
    tb = np.asarray(res.t_blowup, dtype=np.float64)
    if np.any(np.isfinite(tb)):
        k = int(np.nanargmin(tb))
        raise InputError(
            f"model rate: the fluidity diverges at r = {grid[k]:.4g} mm at t = {tb[k] * tau:.6g} s, within the "
            f"{times_s[-1]:g} s of the sequence"
        )
    F = np.asarray(res.int_f, dtype=np.float64)
    pair_rate = constant * tau * np.diff(F, axis=0) / dt
    if not np.all(np.isfinite(pair_rate)) or np.any(pair_rate < 0):
        raise InputError("model rate: the model's fluidity is not finite and >= 0 over the sequence")
    return ModelRate(grid, pair_rate, float(dt), float(constant)), res


def synthesize_model(
    out_dir: str | Path,
    *,
    scene,
    constant: float,
    n_frames: int,
    shape: tuple[int, int] = (384, 384),
    seed: int,
    mechanics: bool = True,
    n_radii: int = 257,
    overlap: str = "defer",
    **kwargs: Any,
):
    """Write a synthetic sequence whose hot-spot rate is ``C · f(r, t)`` of the scene's model.

    Parameters
    ----------
    out_dir : path
        As for :func:`dwspipe.synth.synthesize`.
    scene : Scene or path
        Must have ``[protocol]`` ``sigma0_pa``, ``[model]`` ``sigma_d_pa`` and
        ``time_scale_s``, and the cell geometry (``pixel_size_um``,
        ``center_px``, ``r_inner_mm``, ``r_outer_mm``). Written to
        ``out_dir/scene.toml`` with every section.
    constant : float
        C, spots per mm² per s per unit dimensionless fluidity.
    n_frames, shape, seed
        As for :func:`dwspipe.synth.synthesize`.
    mechanics : bool
        Also write ``out_dir/mechanics.csv`` (``t_s, strain``): the model's
        mean strain at every frame time.
    n_radii : int
        Radii of the rate table.
    overlap : ``"defer"`` or ``"reject"``
        Policy for spots too close to an earlier one of their pair (see the
        module docstring).
    **kwargs
        Passed to :func:`dwspipe.synth.synthesize` (``spot_radius_boxes``,
        ``gap_px``, ``params``, ``mask``, ``bit_depth``, ``overwrite``, scene
        keys ...), except ``rate`` and the built-in profiles.

    Returns
    -------
    dwspipe.synth.SynthResult
        ``stats`` also holds ``"constant"`` and ``"expected_spots"`` (the
        expected number before overlap rejection, box-centre midpoint rule).
    """
    import pandas as pd

    from .io import atomic_path
    from .scene import Scene, load_scene
    from .synth import _resolve_mask, synthesize

    for bad in ("rate", "radial_profile", "temporal_profile"):
        if bad in kwargs:
            raise InputError(f"{bad}: synthesize_model draws with the model's rate; do not pass {bad}")
    sc = scene if isinstance(scene, Scene) else load_scene(scene)
    scene_keys = {k: kwargs.pop(k) for k in list(kwargs) if k in _scene_keys() and k != "mask"}
    sc = sc.with_overrides(**scene_keys)
    mask = kwargs.get("mask")
    mask_arr = (
        _resolve_mask(mask if mask is not None else sc.analysis.mask, tuple(shape))
        if (mask is not None or sc.analysis.mask)
        else None
    )
    rate, res = model_rate(sc, constant=constant, n_frames=n_frames, shape=shape, mask=mask_arr, n_radii=n_radii)
    out = synthesize(out_dir, n_frames=n_frames, shape=shape, seed=seed, scene=sc, rate=rate, overlap=overlap, **kwargs)
    from .synth import AnalysedRegion

    region = AnalysedRegion.from_scene(tuple(shape), sc, mask=mask_arr)
    ii, jj = np.nonzero(region.boxes)
    b = region.box_px
    r_c = region.r_mm(b * (jj + 0.5), b * (ii + 0.5))
    out.stats["constant"] = float(constant)
    out.stats["expected_spots"] = float(rate.expected_per_pair(r_c, np.full(r_c.shape, b * b * region.unit_area)).sum())
    if mechanics:
        log = pd.DataFrame(
            {
                "t_s": np.arange(n_frames) * sc.camera.frame_interval_s,
                "strain": np.asarray(res.mean_strain, dtype=np.float64),
            }
        )
        with atomic_path(Path(out_dir) / "mechanics.csv") as tmp:
            log.to_csv(tmp, index=False, float_format="%.12g")
    return out


def _scene_keys() -> set[str]:
    from .scene import _KEY_SECTION

    return set(_KEY_SECTION)
