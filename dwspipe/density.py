"""Radial hot-spot density and cumulative counts, with honest normalisation.

The density of hot spots in an annulus ``[r_min, r_max)`` and a time window
``(t_start, t_end]`` is

    density = N / Σ_p dt_p · A_p

where the sum runs over the *usable* pairs p of the window (neither
``excluded`` nor ``missing``), ``dt_p`` is the pair's exposure (``dt_s``, the
time between its two frames) and ``A_p`` the area of the analysed boxes whose
centres fall in the annulus, minus those whose g_I was undefined in that pair
(``undefined_boxes``). ``N`` counts the spots of those pairs whose centroid
falls in the annulus. The table reports the two factors of the denominator:
``observed_time_s = Σ_p dt_p`` and ``observed_area_mm2 = Σ_p dt_p·A_p / Σ_p dt_p``
(the exposure-weighted mean valid area), so that
``observed_area_mm2 · observed_time_s = Σ_p dt_p·A_p`` exactly. The standard
error is Poisson's, ``√N / (Σ_p dt_p·A_p)`` (zero when N = 0).

Window assignment: pair k covers ``(t_{k-1}, t_k]`` and is named by its later
frame; it belongs, with its spots and its exposure, to the window that
contains ``t_k`` (its ``t_s``). Windows are ``(start_s + w·window_s,
start_s + (w+1)·window_s]``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .errors import InputError
from .scene import Scene

__all__ = [
    "DENSITY",
    "CUMULATIVE",
    "radial_density",
    "cumulative_counts",
    "observation_grid",
    "scene_of",
    "read_spot_tables",
]

#: one row per (annulus, window) of :func:`radial_density`
DENSITY: dict[str, str] = {
    "annulus": "int64",  # annulus index, 0 = innermost
    "window": "int64",  # window index, 0 = first
    "r_min_mm": "float64",
    "r_max_mm": "float64",
    "t_start_s": "float64",
    "t_end_s": "float64",
    "count": "int64",  # spots of usable pairs with centroid in the annulus
    "observed_area_mm2": "float64",  # exposure-weighted mean valid area
    "observed_time_s": "float64",  # sum of dt_s of usable pairs
    "density_per_mm2_s": "float64",  # count / (area * time); NaN if area * time == 0
    "stderr": "float64",  # sqrt(count) / (area * time)
    "n_pairs": "int64",  # usable pairs in the window
    "annulus_partial": "bool",  # narrower than annulus_mm (the last one)
    "window_partial": "bool",  # the run covers only part of the window
}

#: one row per pair, in time order, of :func:`cumulative_counts`
CUMULATIVE: dict[str, str] = {
    "frame": "int64",
    "t_s": "float64",
    "dt_s": "float64",
    "usable": "bool",  # neither excluded nor missing
    "n_spots": "int64",  # spots counted in this pair (0 if not usable)
    "n_c": "int64",  # cumulative count N_c(t)
    "observed_area_mm2": "float64",  # valid area of this pair (0 if not usable)
    "observed_time_s": "float64",  # cumulative exposure of usable pairs
    "n_c_per_mm2": "float64",  # Σ n_p / A_p over usable pairs: N_c per unit observed area
}

_SPOT_COLUMNS = ("frame", "r_mm")
_PAIR_COLUMNS = ("frame", "t_s", "dt_s", "excluded", "missing", "undefined_boxes")
_BOX_COLUMNS = ("flat", "r_mm", "area_mm2")

# relative tolerance on bin edges and run lengths
_EPS = 1e-9


def _require(df: Any, columns, what: str) -> pd.DataFrame:
    if not isinstance(df, pd.DataFrame):
        raise InputError(f"{what}: expected a pandas DataFrame, got {type(df).__name__}")
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(f"{what}: missing column(s) {', '.join(missing)}")
    return df


def scene_of(scene: Scene | dict | str | Path | None, *tables: pd.DataFrame) -> Scene | None:
    """Resolve ``scene``: a Scene, a scene dict, a TOML path, or None for the
    scene stored in the provenance (``attrs["dwspipe"]["scene"]``) of the first
    table that has one. Returns None when there is none."""
    from .scene import load_scene

    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, (str, Path)):
        return load_scene(scene)
    if isinstance(scene, dict):
        return Scene.from_dict(scene, where="scene")
    if scene is not None:
        raise InputError(f"scene: expected a Scene, dict or TOML path, got {type(scene).__name__}")
    for t in tables:
        prov = getattr(t, "attrs", {}).get("dwspipe") if t is not None else None
        if prov and prov.get("scene"):
            return Scene.from_dict(prov["scene"], where="provenance scene")
    return None


def _provenance(*tables) -> dict:
    for t in tables:
        prov = getattr(t, "attrs", {}).get("dwspipe") if t is not None else None
        if prov:
            return prov
    return {}


def observation_grid(scene: Scene, frame_shape: tuple[int, int]) -> pd.DataFrame:
    """Rebuild the analysed-box grid (BOXES schema) from a scene and a frame shape.

    Uses the scene's mask (``[analysis] mask``) and annulus exactly as
    ``process`` does (:func:`dwspipe.geometry.scene_analysed_boxes`,
    :func:`dwspipe.geometry.box_table`), so it equals the ``*.boxes.parquet``
    table that ``process`` writes.
    """
    from .geometry import box_table, scene_analysed_boxes

    return box_table(frame_shape, scene, scene_analysed_boxes(frame_shape, scene))


def _boxes_for(boxes, scene: Scene | None, tables, *, need_radii: bool) -> pd.DataFrame | None:
    if boxes is not None:
        return _require(boxes, _BOX_COLUMNS, "boxes")
    if scene is None:
        return None
    prov = _provenance(*tables)
    shape = prov.get("frame_shape")
    if shape is None:
        if need_radii:
            raise InputError(
                "boxes: no box table given and the spot tables' provenance has no frame_shape "
                "to rebuild the analysed-box grid from"
            )
        return None
    if prov.get("box_px") is not None and int(prov["box_px"]) != scene.analysis.box_px:
        raise InputError(
            f"scene: box_px {scene.analysis.box_px} does not match the run's box_px {prov['box_px']}"
        )
    return observation_grid(scene, tuple(shape))


def _pairs_table(pairs) -> pd.DataFrame:
    pairs = _require(pairs, _PAIR_COLUMNS, "pairs")
    if len(pairs) == 0:
        raise InputError("pairs: the pair table is empty (no frame pairs were processed)")
    if pairs["frame"].duplicated().any():
        raise InputError("pairs: duplicate frame numbers in the pair table")
    p = pairs.sort_values("t_s", kind="stable").reset_index(drop=True)
    t = p["t_s"].to_numpy(np.float64)
    dt = p["dt_s"].to_numpy(np.float64)
    if not np.all(np.isfinite(t)):
        raise InputError("pairs: t_s must be finite in every pair")
    bad = ~(np.isfinite(dt) & (dt > 0))
    if bad.any():
        raise InputError(
            f"pairs: dt_s must be a positive exposure, got {dt[bad][0]!r} for frame {int(p['frame'][bad].iloc[0])}"
        )
    return p


def _usable(p: pd.DataFrame) -> np.ndarray:
    return ~(p["excluded"].to_numpy(bool) | p["missing"].to_numpy(bool))


def _counts_per_pair(spots, p: pd.DataFrame, usable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row index into ``p`` of each spot (NaN-free int array), and a keep mask."""
    pos = pd.Index(p["frame"].to_numpy(np.int64))
    idx = pos.get_indexer(spots["frame"].to_numpy(np.int64))
    if (idx < 0).any():
        f = int(spots["frame"].to_numpy()[idx < 0][0])
        raise InputError(f"spots: frame {f} has spots but no row in the pair table")
    return idx, usable[idx]


def _valid_area(p: pd.DataFrame, lookup_flat: pd.Index, box_bin: np.ndarray, box_area: np.ndarray, n_bins: int) -> np.ndarray:
    """Valid area (mm²) per pair and bin: the bin's boxes minus the pair's
    undefined ones, shape (n_pairs, n_bins). Exactly 0 when all are undefined."""
    inside = box_bin >= 0
    static = np.bincount(box_bin[inside], weights=box_area[inside], minlength=n_bins)
    n_static = np.bincount(box_bin[inside], minlength=n_bins)
    loss = np.zeros((len(p), n_bins))
    n_loss = np.zeros((len(p), n_bins), dtype=np.int64)
    lists = p["undefined_boxes"].to_numpy(object)
    lengths = np.fromiter((0 if v is None else len(v) for v in lists), dtype=np.int64, count=len(lists))
    if lengths.sum() == 0:
        return np.broadcast_to(static, (len(p), n_bins)).copy()
    flat = np.concatenate([np.asarray(v, dtype=np.int64) for v in lists if v is not None and len(v)])
    rows = np.repeat(np.arange(len(p)), lengths)
    b = lookup_flat.get_indexer(flat)
    if (b < 0).any():
        raise InputError(
            f"pairs: undefined box {int(flat[b < 0][0])} (frame {int(p['frame'].iloc[rows[b < 0][0]])}) "
            "is not an analysed box of the box table"
        )
    if np.unique(np.stack([rows, flat]), axis=1).shape[1] != len(flat):
        raise InputError("pairs: an undefined_boxes list names the same box twice")
    bins = box_bin[b]
    ok = bins >= 0
    np.add.at(loss, (rows[ok], bins[ok]), box_area[b][ok])
    np.add.at(n_loss, (rows[ok], bins[ok]), 1)
    # subtracting sums can leave round-off; a bin whose boxes are all undefined is exactly empty
    return np.where(n_loss == n_static[None, :], 0.0, static[None, :] - loss)


def _edges(lo: float, hi: float, width: float) -> np.ndarray:
    n = max(1, math.ceil((hi - lo) / width - _EPS))
    edges = lo + width * np.arange(n + 1, dtype=np.float64)
    edges[-1] = hi
    return edges


def _bin(values: np.ndarray, edges: np.ndarray, *, tol: float = 0.0) -> np.ndarray:
    """Bin index of each value in ``[e_k, e_{k+1})`` (last bin closed); -1 outside.

    Values within ``tol`` outside the whole range are put in the first/last bin.
    """
    lo, hi = edges[0], edges[-1]
    v = np.asarray(values, dtype=np.float64)
    scale = _EPS * max(abs(hi), abs(lo), 1.0)
    out = np.searchsorted(edges, v, side="right") - 1
    out = np.where((v >= hi - scale) & (v <= hi + tol + scale), len(edges) - 2, out)
    out = np.where((v < lo) & (v >= lo - tol - scale), 0, out)
    out = np.where(np.isfinite(v) & (v >= lo - tol - scale) & (v <= hi + tol + scale), out, -1)
    return out.astype(np.int64)


def _density_options(scene: Scene | None, annulus_mm, window_s, start_s) -> tuple[float, float, float]:
    """The three binning options: arguments over the scene's ``[density]`` over its defaults."""
    from .scene import DensityOptions

    d = scene.density if scene is not None else DensityOptions()
    values = {
        "annulus_mm": d.annulus_mm if annulus_mm is None else annulus_mm,
        "window_s": d.window_s if window_s is None else window_s,
        "start_s": d.start_s if start_s is None else start_s,
    }
    out = {}
    for name, v in values.items():
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise InputError(f"{name}: must be a number, got {v!r}") from None
        if not math.isfinite(v) or (name != "start_s" and v <= 0):
            raise InputError(f"{name}: must be a {'finite' if name == 'start_s' else 'positive'} number, got {v!r}")
        out[name] = v
    return out["annulus_mm"], out["window_s"], out["start_s"]


def radial_density(
    spots: pd.DataFrame,
    pairs: pd.DataFrame,
    scene: Scene | dict | str | Path | None = None,
    *,
    boxes: pd.DataFrame | None = None,
    annulus_mm: float | None = None,
    window_s: float | None = None,
    start_s: float | None = None,
) -> pd.DataFrame:
    """Hot-spot density per annulus and time window, in spots per mm² per s.

    Parameters
    ----------
    spots : DataFrame
        The spot table (``dwspipe.schema.SPOTS``; ``frame`` and ``r_mm`` are used).
    pairs : DataFrame
        The pair table (``dwspipe.schema.PAIRS``; ``frame``, ``t_s``, ``dt_s``,
        ``excluded``, ``missing``, ``undefined_boxes`` are used).
    scene : Scene, dict, str or Path, optional
        The run's scene. Default: the scene stored in the tables' provenance
        (``attrs["dwspipe"]["scene"]``). It gives the annulus range
        ``[r_inner_mm, r_outer_mm]`` (0 and the outermost box when not set) and,
        in ``[density]``, the defaults of the three options below.
    boxes : DataFrame, optional
        The analysed-box grid (``dwspipe.schema.BOXES``: ``flat``, ``r_mm``,
        ``area_mm2``), as written by ``process`` to ``*.boxes.parquet``. Default:
        rebuilt from the scene (mask included) and the ``frame_shape`` of the
        provenance with :func:`observation_grid`.
    annulus_mm, window_s, start_s : float, optional
        Annulus width (mm), window length (s) and start of the first window (s).
        Default: the scene's ``[density]`` section (5 mm, 5000 s, 0 s unless set).

    Returns
    -------
    DataFrame
        One row per (annulus, window), columns :data:`DENSITY`. A box counts for
        the annulus its centre falls in, a spot for the annulus its centroid
        falls in (a centroid less than half a box diagonal outside the whole
        range, which can happen at the rim of the analysed region, goes to the
        first or last annulus). ``observed_area_mm2 · observed_time_s`` equals
        ``Σ_p dt_p·A_p`` over the usable pairs p of the window, with ``A_p`` the
        annulus's analysed-box area minus the pair's undefined boxes, and
        ``density_per_mm2_s = count / Σ_p dt_p·A_p``, ``stderr =
        √count / Σ_p dt_p·A_p``. An annulus the camera does not see has zero
        area and NaN density and stderr. The last annulus may be narrower
        (``annulus_partial``); a window that the run covers only in part
        (``window_partial``) has ``t_start_s``/``t_end_s`` clipped to the run.

    Raises
    ------
    InputError
        Missing columns, no scene geometry (a run without a scene), an
        annulus width or window length ≤ 0, a window longer than the run, a
        start after the run, spots of frames absent from the pair table.

    Examples
    --------
    >>> d = radial_density(spots, pairs, annulus_mm=5, window_s=5000)   # doctest: +SKIP
    """
    spots = _require(spots, _SPOT_COLUMNS, "spots")
    p = _pairs_table(pairs)
    scene = scene_of(scene, spots, pairs)
    if scene is None or not scene.has_geometry or _provenance(spots, pairs).get("has_scene") is False:
        raise InputError(
            "spots: the run has no scene geometry (center_px and pixel_size_um), so radii are unknown; "
            "re-run `dwspipe process` with a scene"
        )
    annulus_mm, window_s, start_s = _density_options(scene, annulus_mm, window_s, start_s)
    bx = _boxes_for(boxes, scene, (spots, pairs), need_radii=True)
    box_r = bx["r_mm"].to_numpy(np.float64)
    box_area = bx["area_mm2"].to_numpy(np.float64)
    if len(bx) and not (np.all(np.isfinite(box_r)) and np.all(np.isfinite(box_area))):
        raise InputError("boxes: r_mm and area_mm2 must be finite (the run had no scene geometry)")
    r_lo = scene.cell.r_inner_mm if scene.cell.r_inner_mm is not None else 0.0
    if scene.cell.r_outer_mm is not None:
        r_hi = scene.cell.r_outer_mm
    elif len(bx):
        r_hi = float(box_r.max())
    else:
        raise InputError("boxes: no analysed boxes and no r_outer_mm in the scene: the radial range is unknown")
    if not r_hi > r_lo:
        raise InputError(f"scene: the radial range {r_lo}..{r_hi} mm is empty")
    r_edges = _edges(r_lo, r_hi, annulus_mm)
    n_ann = len(r_edges) - 1

    # time windows
    t = p["t_s"].to_numpy(np.float64)
    dt = p["dt_s"].to_numpy(np.float64)
    t_last = float(t.max())
    cover_start = float((t - dt).min())
    first = max(start_s, cover_start)
    if not t_last > start_s:
        raise InputError(f"start_s: {start_s} s is not before the end of the run ({t_last} s)")
    run_len = t_last - first
    if window_s > run_len * (1 + _EPS) + _EPS:
        raise InputError(
            f"window_s: a window of {window_s} s is longer than the run ({run_len:g} s from {first:g} s to {t_last:g} s)"
        )
    n_win = max(1, math.ceil((t_last - start_s) / window_s - _EPS))
    w_start = start_s + window_s * np.arange(n_win)
    w_end = w_start + window_s
    # pair -> window: t in (w_start, w_end]
    win = np.ceil((t - start_s) / window_s - _EPS).astype(np.int64) - 1
    win = np.where(t > start_s, np.clip(win, 0, n_win - 1), -1)

    usable = _usable(p) & (win >= 0)

    # observed area x time per (window, annulus)
    box_bin = _bin(box_r, r_edges)
    static = np.bincount(box_bin[box_bin >= 0], weights=box_area[box_bin >= 0], minlength=n_ann)
    valid = _valid_area(p, pd.Index(bx["flat"].to_numpy(np.int64)), box_bin, box_area, n_ann)  # (pairs, annuli)
    area_time = np.zeros((n_win, n_ann))
    time = np.zeros(n_win)
    npairs = np.zeros(n_win, dtype=np.int64)
    u = np.flatnonzero(usable)
    np.add.at(area_time, win[u], dt[u, None] * valid[u])
    np.add.at(time, win[u], dt[u])
    np.add.at(npairs, win[u], 1)

    # counts
    counts = np.zeros((n_win, n_ann), dtype=np.int64)
    if len(spots):
        idx, keep = _counts_per_pair(spots, p, usable)
        r = spots["r_mm"].to_numpy(np.float64)
        if keep.any() and not np.all(np.isfinite(r[keep])):
            raise InputError("spots: r_mm is NaN for some spots (the run had no scene geometry)")
        half_diag = 0.5 * math.sqrt(2.0) * scene.analysis.box_px * scene.camera.pixel_size_um / 1000.0
        a = _bin(r, r_edges, tol=half_diag)
        ok = keep & (a >= 0)
        np.add.at(counts, (win[idx[ok]], a[ok]), 1)

    # table
    ww, aa = np.meshgrid(np.arange(n_win), np.arange(n_ann), indexing="ij")
    ww, aa = ww.ravel(), aa.ravel()
    at = area_time.ravel()
    tt = time[ww]
    with np.errstate(divide="ignore", invalid="ignore"):
        area = np.where(tt > 0, at / np.where(tt > 0, tt, 1.0), static[aa])
        dens = np.where(at > 0, counts.ravel() / np.where(at > 0, at, 1.0), np.nan)
        err = np.where(at > 0, np.sqrt(counts.ravel()) / np.where(at > 0, at, 1.0), np.nan)
    t_start = np.maximum(w_start, cover_start)
    t_end = np.minimum(w_end, t_last)
    scale_t = _EPS * max(abs(t_last), 1.0)
    wpart = (w_start < cover_start - scale_t) | (w_end > t_last + scale_t)
    widths = np.diff(r_edges)
    apart = widths < annulus_mm * (1 - 1e-9)
    from .schema import conform

    out = conform(
        {
            "annulus": aa,
            "window": ww,
            "r_min_mm": r_edges[:-1][aa],
            "r_max_mm": r_edges[1:][aa],
            "t_start_s": t_start[ww],
            "t_end_s": t_end[ww],
            "count": counts.ravel(),
            "observed_area_mm2": area,
            "observed_time_s": tt,
            "density_per_mm2_s": dens,
            "stderr": err,
            "n_pairs": npairs[ww],
            "annulus_partial": apart[aa],
            "window_partial": wpart[ww],
        },
        DENSITY,
    )
    out.attrs["dwspipe"] = {
        "command": "density",
        "annulus_mm": annulus_mm,
        "window_s": window_s,
        "start_s": start_s,
        "r_inner_mm": r_lo,
        "r_outer_mm": r_hi,
    }
    return out


def cumulative_counts(
    spots: pd.DataFrame,
    pairs: pd.DataFrame,
    scene: Scene | dict | str | Path | None = None,
    *,
    boxes: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Cumulative hot-spot count N_c(t), in total and per unit observed area.

    Parameters
    ----------
    spots, pairs : DataFrame
        The spot and pair tables (``frame`` is used from the spots; ``frame``,
        ``t_s``, ``dt_s``, ``excluded``, ``missing``, ``undefined_boxes`` from
        the pairs).
    scene : Scene, dict, str or Path, optional
        Default: the scene of the tables' provenance. Only needed (with
        ``boxes``) for the areas; without geometry the area columns are NaN.
    boxes : DataFrame, optional
        The analysed-box grid (``flat``, ``area_mm2``); default rebuilt as in
        :func:`radial_density`.

    Returns
    -------
    DataFrame
        One row per pair in time order, columns :data:`CUMULATIVE`: ``n_c`` is
        the number of spots of usable pairs up to and including this one;
        ``observed_area_mm2`` the pair's valid area (all analysed boxes minus
        its undefined ones, 0 for an unusable pair); ``n_c_per_mm2`` the sum
        over usable pairs so far of ``n_p / A_p`` (= N_c / A when the valid
        area A is constant).
    """
    spots = _require(spots, ("frame",), "spots")
    p = _pairs_table(pairs)
    scene = scene_of(scene, spots, pairs)
    usable = _usable(p)
    n = np.zeros(len(p), dtype=np.int64)
    if len(spots):
        idx, keep = _counts_per_pair(spots, p, usable)
        np.add.at(n, idx[keep], 1)
    bx = None
    if boxes is not None or (scene is not None and scene.camera.pixel_size_um is not None):
        bx = _boxes_for(boxes, scene, (spots, pairs), need_radii=False)
    if bx is not None and len(bx) and np.all(np.isfinite(bx["area_mm2"].to_numpy(np.float64))):
        box_area = bx["area_mm2"].to_numpy(np.float64)
        zero = np.zeros(len(bx), dtype=np.int64)
        valid = _valid_area(p, pd.Index(bx["flat"].to_numpy(np.int64)), zero, box_area, 1)[:, 0]
        area = np.where(usable, valid, 0.0)
    else:
        area = np.full(len(p), np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        per = np.where(usable & (area > 0), n / np.where(area > 0, area, 1.0), 0.0)
    per = np.where(np.isnan(area), np.nan, per)
    dt = p["dt_s"].to_numpy(np.float64)
    from .schema import conform

    return conform(
        {
            "frame": p["frame"].to_numpy(np.int64),
            "t_s": p["t_s"].to_numpy(np.float64),
            "dt_s": dt,
            "usable": usable,
            "n_spots": n,
            "n_c": np.cumsum(n),
            "observed_area_mm2": area,
            "observed_time_s": np.cumsum(np.where(usable, dt, 0.0)),
            "n_c_per_mm2": np.cumsum(per),
        },
        CUMULATIVE,
    )


def read_spot_tables(path: str | Path) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame | None]:
    """Read ``spots.parquet`` and its ``spots.pairs.parquet`` (required) and
    ``spots.boxes.parquet`` (optional; None when absent), provenance in ``attrs``."""
    from .io import read_parquet, read_provenance

    path = Path(path)
    stem = path.name[: -len(".parquet")] if path.name.endswith(".parquet") else path.name
    pairs_path = path.with_name(f"{stem}.pairs.parquet")
    boxes_path = path.with_name(f"{stem}.boxes.parquet")
    spots = read_parquet(path, what="spots")
    if not pairs_path.is_file():
        raise InputError(f"spots {path}: its pair table {pairs_path} is missing (written by `dwspipe process`)")
    pairs = read_parquet(pairs_path, what="pairs")
    boxes = read_parquet(boxes_path, what="boxes") if boxes_path.is_file() else None
    for df, p in ((spots, path), (pairs, pairs_path), (boxes, boxes_path)):
        if df is not None and not df.attrs.get("dwspipe"):
            prov = read_provenance(p)
            if prov:
                df.attrs["dwspipe"] = prov
    return spots, pairs, boxes
