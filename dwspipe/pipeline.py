"""The core pipeline: frames -> g_I maps -> hot spots -> spot and pair tables.

Data flow (DESIGN.md): each frame is read once and its per-box sums are
computed once (:func:`dwspipe.correlate.frame_box_stats`), then reused by the
two pairs it belongs to; each pair (k-1, k) costs one cross-sum
(:func:`dwspipe.correlate.pair_correlation`), a threshold and a labelling
(:func:`dwspipe.spots.detect_spots`). Only the boxes of the analysed region
(mask ∩ image ∩ annulus r_inner..r_outer when the scene gives one) are
computed.

The work is expressed as :func:`process_chunk` over a frame range, which is
what chunked, resumable and distributed runs call too: a chunk of frames
``[start, stop)`` yields the pairs ``start+1 .. stop-1``, so chunks overlapping
by one frame cover every pair exactly once.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import DwspipeWarning, InputError
from .frames import FrameSequence, read_frame_times
from .geometry import analysed_boxes, box_centres_px, grid_shape, px_to_mm
from .scene import Scene, find_scene, load_scene
from .schema import BOXES, PAIRS, SPOTS, conform, empty
from .spots import detect_spots, hot_fraction

__all__ = [
    "Plan",
    "prepare",
    "process",
    "process_chunk",
    "pair_map",
    "boxes_table",
    "output_paths",
    "write_outputs",
]

NO_SCENE_WARNING = (
    "no scene (no scene.toml next to the frames and no --scene): positions are reported "
    "in pixels only and radial quantities are not computed"
)


@dataclass(frozen=True, eq=False)
class Plan:
    """Everything needed to process any frame range; small and picklable."""

    scene: Scene
    frame_shape: tuple[int, int]
    dtype: str
    n_frames: int
    times_s: np.ndarray  # (n_frames,)
    active: np.ndarray  # bool (ny, nx): the analysed boxes
    has_scene_file: bool

    @property
    def box_px(self) -> int:
        return self.scene.analysis.box_px

    @property
    def grid(self) -> tuple[int, int]:
        return self.active.shape

    @property
    def center_px(self):
        return self.scene.cell.center_px if self.scene.has_geometry else None

    def fingerprint(self) -> dict:
        """What determines the output, for checkpoints and provenance."""
        return {
            "scene": {k: v for k, v in self.scene.to_dict().items() if k in ("camera", "cell", "analysis")},
            "frame_shape": list(self.frame_shape),
            "dtype": self.dtype,
            "n_frames": self.n_frames,
            "times_s_sum": float(np.sum(self.times_s)),
            "n_active": int(self.active.sum()),
        }


def _read_mask(path: str) -> np.ndarray:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"mask {p}: not found")
    try:
        if p.suffix.lower() in (".tif", ".tiff"):
            import tifffile

            m = tifffile.imread(p)
        else:
            import cv2

            m = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if m is None:
                raise OSError("OpenCV could not decode it")
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"mask {p}: unreadable ({exc})") from None
    if m.ndim == 3:
        m = m.max(axis=2)
    return m


def resolve_scene(frames, scene: Scene | str | Path | None, overrides: dict) -> tuple[Scene, bool]:
    """Scene object, path, or ``scene.toml`` next to the frames, plus overrides."""
    found = True
    if scene is None:
        path = find_scene(frames)
        scene = load_scene(path) if path is not None else Scene().validated()
        found = path is not None
    elif isinstance(scene, (str, Path)):
        scene = load_scene(scene)
    elif not isinstance(scene, Scene):
        raise InputError(f"scene: expected a Scene or a path to a scene TOML, got {type(scene).__name__}")
    return scene.with_overrides(**overrides), found


def prepare(frames, scene: Scene | str | Path | None = None, **overrides) -> tuple[FrameSequence, Plan]:
    """Open the frames, resolve the scene, and plan the run (no frame beyond the first is read)."""
    scene, found = resolve_scene(frames, scene, overrides)
    mask_path = scene.analysis.mask
    seq = frames if isinstance(frames, FrameSequence) else FrameSequence(frames, exclude=[mask_path] if mask_path else [])
    n = len(seq)
    if n < 2:
        raise InputError(f"frames {seq.source}: found {n} frame, at least two are needed to form a pair")
    box = scene.analysis.box_px
    grid_shape(seq.shape, box)
    mask = _read_mask(mask_path) if mask_path else None
    active = analysed_boxes(seq.shape, box, mask=mask, scene=scene)
    if scene.camera.frame_times:
        times = read_frame_times(scene.camera.frame_times, n)
    else:
        times = np.arange(n, dtype=np.float64) * scene.camera.frame_interval_s
    if not scene.has_geometry:
        warnings.warn(NO_SCENE_WARNING, DwspipeWarning, stacklevel=3)
    plan = Plan(
        scene=scene,
        frame_shape=tuple(seq.shape),
        dtype=str(seq.dtype),
        n_frames=n,
        times_s=times,
        active=active,
        has_scene_file=found,
    )
    return seq, plan


def _pair_row(plan: Plan, k: int, gI: np.ndarray, n_spots: int, excluded: bool, frac: float, n_valid: int) -> dict:
    valid = np.isfinite(gI)
    undefined = np.flatnonzero(plan.active & ~valid).astype(np.int64)
    return {
        "frame": k,
        "t_s": float(plan.times_s[k]),
        "dt_s": float(plan.times_s[k] - plan.times_s[k - 1]),
        "n_valid_boxes": n_valid,
        "gI_median": float(np.median(gI[valid])) if n_valid else float("nan"),
        "hot_fraction": frac,
        "n_spots": n_spots,
        "excluded": excluded,
        "missing": False,
        "undefined_boxes": undefined,
    }


def analyse_pair(plan: Plan, k: int, gI: np.ndarray):
    """Detect the hot spots of pair ``k`` from its g_I map: ``(labels, spots, pair_row)``."""
    a = plan.scene.analysis
    n_valid, frac = hot_fraction(gI, threshold=a.threshold)
    det = detect_spots(
        gI,
        box_px=a.box_px,
        threshold=a.threshold,
        min_boxes=a.min_boxes,
        connectivity=a.connectivity,
        frame=k,
        t_s=float(plan.times_s[k]),
        center_px=plan.center_px,
        pixel_size_um=plan.scene.camera.pixel_size_um,
    )
    excluded = bool(n_valid > 0 and frac > a.exclude_fraction)
    spots = det.spots.iloc[:0] if excluded else det.spots
    labels = np.zeros_like(det.labels) if excluded else det.labels
    return labels, spots, _pair_row(plan, k, gI, len(spots), excluded, frac, n_valid)


def process_chunk(
    seq: FrameSequence,
    plan: Plan,
    start: int,
    stop: int,
    *,
    on_pair: Callable[[int, np.ndarray], None] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Process frames ``[start, stop)``: the pairs ``start+1 .. stop-1``.

    ``on_pair(k, gI)`` is called after each pair (progress bars, map writers).
    Returns the spot and pair tables of the chunk (full schema even when empty).
    """
    from .correlate import frame_box_stats, pair_correlation

    box = plan.box_px
    active = plan.active
    spot_parts, pair_rows = [], []
    prev = seq.read(start)
    prev_stats = frame_box_stats(prev, box=box, active=active)
    for k in range(start + 1, stop):
        cur = seq.read(k)
        cur_stats = frame_box_stats(cur, box=box, active=active)
        gI = pair_correlation(prev, cur, prev_stats, cur_stats, box=box, active=active)
        _, spots, row = analyse_pair(plan, k, gI)
        if len(spots):
            spot_parts.append(spots)
        pair_rows.append(row)
        if on_pair is not None:
            on_pair(k, gI)
        prev, prev_stats = cur, cur_stats
    spots = pd.concat(spot_parts, ignore_index=True) if spot_parts else empty(SPOTS)
    pairs = conform(pd.DataFrame(pair_rows), PAIRS) if pair_rows else empty(PAIRS)
    return spots, pairs


def boxes_table(plan: Plan) -> pd.DataFrame:
    """The static observation grid: one row per analysed box (BOXES schema)."""
    box = plan.box_px
    x, y = box_centres_px(plan.frame_shape, box)
    ii, jj = np.nonzero(plan.active)
    xs, ys = x[ii, jj], y[ii, jj]
    ps = plan.scene.camera.pixel_size_um
    if plan.center_px is not None:
        x_mm, y_mm, r_mm, _ = px_to_mm(xs, ys, plan.center_px, ps)
    else:
        x_mm = y_mm = r_mm = np.full(len(xs), np.nan)
    area = np.full(len(xs), box * box * (ps / 1000.0) ** 2 if ps is not None else np.nan)
    return conform(
        {
            "i": ii,
            "j": jj,
            "x_px": xs,
            "y_px": ys,
            "x_mm": x_mm,
            "y_mm": y_mm,
            "r_mm": r_mm,
            "area_mm2": area,
            "flat": ii * plan.grid[1] + jj,
        },
        BOXES,
    )


def run_provenance(seq: FrameSequence, plan: Plan, **extra) -> dict:
    """Provenance record of a processing run."""
    from .io import provenance

    return provenance(
        command="process",
        input=str(Path(seq.source).resolve()),
        frames=seq.metadata,
        n_frames=plan.n_frames,
        frame_shape=list(plan.frame_shape),
        dtype=plan.dtype,
        box_px=plan.box_px,
        grid=list(plan.grid),
        has_scene=plan.scene.has_geometry,
        scene_file=plan.scene.source,
        scene=plan.scene.to_dict(),
        **extra,
    )


def process(
    frames,
    scene: Scene | str | Path | None = None,
    *,
    progress: bool = False,
    maps: str | Path | None = None,
    **overrides,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Detect hot spots in every pair of successive frames.

    Parameters
    ----------
    frames : str, Path or FrameSequence
        Folder of frames, glob, or multi-page TIFF stack.
    scene : Scene, str or Path, optional
        The scene, or its TOML file; default ``scene.toml`` next to the frames.
        Without one, positions are in pixels only (a warning says so).
    progress : bool
        Show a progress bar on stderr.
    maps : str or Path, optional
        Also save the g_I maps as a float32 multi-page TIFF (one page per pair).
    **overrides
        Scene keys by bare name (``threshold=0.4``, ``box_px=8``, ``center_px=(x, y)``).

    Returns
    -------
    spots, pairs : pandas.DataFrame
        One row per hot spot (``dwspipe.schema.SPOTS``) and one per pair
        (``dwspipe.schema.PAIRS``). Both carry the run's provenance in
        ``df.attrs["dwspipe"]``; the analysed-box grid is
        ``boxes_table(plan)`` (written as ``*.boxes.parquet`` by the CLI).

    Examples
    --------
    >>> spots, pairs = dwspipe.process("sample_data/frames")   # doctest: +SKIP
    """
    seq, plan = prepare(frames, scene, **overrides)
    spots, pairs = _run(seq, plan, progress=progress, maps=maps)
    prov = run_provenance(seq, plan)
    spots.attrs["dwspipe"] = prov
    pairs.attrs["dwspipe"] = prov
    return spots, pairs


def _run(seq: FrameSequence, plan: Plan, *, progress: bool, maps: str | Path | None):
    from tqdm import tqdm

    bar = tqdm(total=plan.n_frames - 1, unit="pair", file=sys.stderr, disable=not progress, desc="process")
    writer = None
    ctx = None
    try:
        if maps is not None:
            import tifffile

            from .io import atomic_path

            ctx = atomic_path(maps)
            tmp = ctx.__enter__()
            writer = tifffile.TiffWriter(tmp, bigtiff=True)

        def on_pair(k, gI):
            if writer is not None:
                writer.write(gI.astype(np.float32), contiguous=True, metadata={"frame": k})
            bar.update(1)

        spots, pairs = process_chunk(seq, plan, 0, plan.n_frames, on_pair=on_pair)
        if writer is not None:
            writer.close()
            writer = None
            ctx.__exit__(None, None, None)
            ctx = None
        return spots, pairs
    except BaseException as exc:
        if writer is not None:
            writer.close()
        if ctx is not None:
            ctx.__exit__(type(exc), exc, exc.__traceback__)
        raise
    finally:
        bar.close()


def output_paths(out: str | Path) -> dict[str, Path]:
    """``spots.parquet`` -> its pair and box tables ``spots.pairs.parquet``, ``spots.boxes.parquet``."""
    out = Path(out)
    stem = out.name[: -len(".parquet")] if out.name.endswith(".parquet") else out.name
    return {
        "spots": out,
        "pairs": out.with_name(f"{stem}.pairs.parquet"),
        "boxes": out.with_name(f"{stem}.boxes.parquet"),
    }


def write_outputs(out: str | Path, spots: pd.DataFrame, pairs: pd.DataFrame, boxes: pd.DataFrame, prov: dict):
    """Write the three tables atomically; the spots table (``out``) last."""
    from .io import write_parquet

    paths = output_paths(out)
    write_parquet(boxes, paths["boxes"], {**prov, "table": "boxes"})
    write_parquet(pairs, paths["pairs"], {**prov, "table": "pairs"})
    write_parquet(spots, paths["spots"], {**prov, "table": "spots"})
    return paths


def pair_map(frames, k: int, scene: Scene | str | Path | None = None, **overrides):
    """g_I map and detections of one pair ``(k-1, k)``.

    Returns
    -------
    gI : ndarray (ny, nx) float64
    labels : ndarray (ny, nx) int32 of kept hot spots (0 = none)
    spots : DataFrame (SPOTS schema)
    analysed : ndarray (ny, nx) bool, the analysed boxes
    """
    from .correlate import frame_box_stats, pair_correlation

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DwspipeWarning)
        seq, plan = prepare(frames, scene, **overrides)
    if not 1 <= k < plan.n_frames:
        raise InputError(f"frame: {k} is not the later frame of a pair (expected 1..{plan.n_frames - 1})")
    a, b = seq.read(k - 1), seq.read(k)
    box, active = plan.box_px, plan.active
    gI = pair_correlation(
        a, b, frame_box_stats(a, box=box, active=active), frame_box_stats(b, box=box, active=active),
        box=box, active=active,
    )
    labels, spots, _ = analyse_pair(plan, k, gI)
    return gI, labels, spots, plan.active.copy()
