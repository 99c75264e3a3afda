"""The core pipeline: frames -> g_I maps -> hot spots -> spot and pair tables.

Data flow (DESIGN.md): each frame is read once and its per-box sums are
computed once (:func:`dwspipe.correlate.frame_box_stats`), then reused by the
two pairs it belongs to; each pair (k-1, k) costs one cross-sum
(:func:`dwspipe.correlate.pair_correlation`), a threshold and a labelling
(:func:`dwspipe.spots.detect_spots`). Only the boxes of the analysed region
(mask ∩ image ∩ annulus r_inner..r_outer when the scene gives one) are
computed.

Uncompressed TIFF frames are memory-mapped (zero copy: the kernels read the
page cache directly). Decoded frames (compressed TIFF, PNG) are read ahead by a
reader thread into a bounded queue (``prefetch`` frames), so decoding overlaps
with the kernels (which release the GIL). Spot rows are gathered as arrays and
become one table per chunk.

The work is expressed as :func:`process_chunk` over a frame range, which is
what every run calls: a chunk of frames ``[start, stop)`` yields the pairs
``start+1 .. stop-1``, so the chunks of :func:`chunk_ranges`, overlapping by
one frame, cover every pair exactly once, and :func:`merge_results`
concatenates their tables in frame order. :func:`process` runs them in memory
(locally or on a Dask client, :mod:`dwspipe.distributed`);
:func:`process_to_files` (the CLI) also checkpoints every chunk into a sidecar
(:mod:`dwspipe.checkpoint`) so that a killed run can be resumed.
"""

from __future__ import annotations

import hashlib
import queue
import sys
import threading
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from .errors import DwspipeWarning, InputError
from .frames import BadFrameError, FrameSequence, prefault, read_frame_times
from .geometry import box_table, grid_shape, scene_analysed_boxes
from .scene import Scene, find_scene, load_scene
from .schema import PAIRS, SPOTS, conform, empty
from .spots import _columns, _measure

__all__ = [
    "Plan",
    "prepare",
    "process",
    "process_chunk",
    "pair_map",
    "PairMap",
    "boxes_table",
    "output_paths",
    "write_outputs",
    "chunk_ranges",
    "merge_results",
    "process_to_files",
]

#: frames decoded ahead of the computation by the reader thread
#: frames read ahead by the reader thread when frames are decoded (not memory-mapped)
DEFAULT_PREFETCH = 4
#: pairs per checkpointed chunk (``--chunk-pairs``)
DEFAULT_CHUNK_PAIRS = 256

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
            # digests, not sums or counts: other frame times or another mask of the
            # same area must not pass for the same run
            "times_s_sha256": hashlib.sha256(np.ascontiguousarray(self.times_s, dtype="<f8").tobytes()).hexdigest(),
            "active_sha256": hashlib.sha256(np.packbits(self.active).tobytes()).hexdigest(),
        }


def resolve_scene(frames, scene: Scene | str | Path | None, overrides: dict) -> Scene:
    """Scene object, path, or ``scene.toml`` next to the frames, plus overrides."""
    if scene is None:
        path = find_scene(frames.source if isinstance(frames, FrameSequence) else frames)
        scene = load_scene(path) if path is not None else Scene().validated()
    elif isinstance(scene, (str, Path)):
        scene = load_scene(scene)
    elif not isinstance(scene, Scene):
        raise InputError(f"scene: expected a Scene or a path to a scene TOML, got {type(scene).__name__}")
    return scene.with_overrides(**overrides)


def prepare(frames, scene: Scene | str | Path | None = None, **overrides) -> tuple[FrameSequence, Plan]:
    """Open the frames, resolve the scene, and plan the run (no frame beyond the first is read)."""
    scene = resolve_scene(frames, scene, overrides)
    mask_path = scene.analysis.mask
    seq = frames if isinstance(frames, FrameSequence) else FrameSequence(frames, exclude=[mask_path] if mask_path else [])
    n = len(seq)
    if n < 2:
        raise InputError(f"frames {seq.source}: found {n} frame, at least two are needed to form a pair")
    grid_shape(seq.shape, scene.analysis.box_px)
    active = scene_analysed_boxes(seq.shape, scene)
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
    )
    return seq, plan


def _pair_row(plan: Plan, k: int, n_valid: int, undefined: np.ndarray, median: float, n_spots: int,
              excluded: bool, frac: float) -> dict:
    return {
        "frame": k,
        "t_s": float(plan.times_s[k]),
        "dt_s": float(plan.times_s[k] - plan.times_s[k - 1]),
        "n_valid_boxes": n_valid,
        "gI_median": median,
        "hot_fraction": frac,
        "n_spots": n_spots,
        "excluded": excluded,
        "missing": False,
        "undefined_boxes": undefined,
    }


def _missing_row(plan: Plan, k: int) -> dict:
    """Pair row of a pair touching an unreadable frame (``--skip-bad-frames``)."""
    return {
        "frame": k,
        "t_s": float(plan.times_s[k]),
        "dt_s": float(plan.times_s[k] - plan.times_s[k - 1]),
        "n_valid_boxes": 0,
        "gI_median": float("nan"),
        "hot_fraction": float("nan"),
        "n_spots": 0,
        "excluded": False,
        "missing": True,
        "undefined_boxes": np.zeros(0, dtype=np.int64),
    }


def _median_inplace(values: np.ndarray) -> float:
    """Exact median of a 1-D array, reordering it in place.

    Equal to ``np.median`` but about 6x faster on a g_I map: one single-``kth``
    partition, then the largest of the lower half for an even count, instead
    of ``np.median``'s copy and two-``kth`` partition (0.03 against 0.2 ms
    for 16384 boxes).
    """
    n = values.size
    k = n // 2
    values.partition(k)
    upper = float(values[k])
    return upper if n % 2 else 0.5 * (float(values[:k].max()) + upper)


def _detect(plan: Plan, k: int, gI: np.ndarray):
    """``(labels, spot columns or None, pair_row)`` of pair ``k``; see :func:`analyse_pair`.

    One kernel call (:func:`dwspipe.spots._measure`) labels and measures the
    hot boxes and also gives the pair statistics: the valid (finite) boxes,
    those below the threshold, the valid values for the median and the
    analysed boxes that are undefined (not finite).
    """
    a = plan.scene.analysis
    values = np.empty(gI.size)
    meas = _measure(gI, a.threshold, a.connectivity, a.min_boxes, values, plan.active)
    n_valid = meas.n_valid
    frac = float(meas.n_hot) / n_valid if n_valid else float("nan")
    median = _median_inplace(values[:n_valid]) if n_valid else float("nan")
    excluded = bool(n_valid > 0 and frac > a.exclude_fraction)
    if excluded:  # a global decorrelation: no spots
        labels, cols = np.zeros(gI.shape, dtype=np.int32), None
    else:
        labels, cols = _columns(
            meas,
            box_px=a.box_px,
            frame=k,
            t_s=float(plan.times_s[k]),
            center_px=plan.center_px,
            pixel_size_um=plan.scene.camera.pixel_size_um,
        )
    n_spots = 0 if cols is None else len(cols["frame"])
    if n_spots == 0:
        cols = None
    return labels, cols, _pair_row(plan, k, n_valid, meas.undefined, median, n_spots, excluded, frac)


def analyse_pair(plan: Plan, k: int, gI: np.ndarray):
    """Detect the hot spots of pair ``k`` from its g_I map: ``(labels, spots, pair_row)``."""
    labels, cols, row = _detect(plan, k, gI)
    spots = empty(SPOTS) if cols is None else conform(cols, SPOTS)
    return labels, spots, row


class _Prefetch:
    """Read frames ``indices`` in a background thread into a bounded queue.

    Items are ``(k, frame, exc)``: ``exc`` is the exception raised by
    ``seq.read(k)`` (then ``frame`` is None). At most ``depth`` decoded frames
    wait in the queue, so memory stays bounded whatever the sequence length.
    Decoding (tifffile/OpenCV) releases the GIL during I/O and copies, and the
    Numba kernels release it while they compute, so reading the next frames
    overlaps with processing the current pair. Memory-mapped frames are
    pre-faulted here (:func:`dwspipe.frames.prefault`), so that the kernels do
    not stall on page faults.
    """

    def __init__(self, seq: FrameSequence, indices: range, depth: int):
        self._seq = seq
        self._indices = indices
        self._q: queue.Queue = queue.Queue(maxsize=max(1, depth))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, name="dwspipe-reader", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        for k in self._indices:
            if self._stop.is_set():
                return
            try:
                item = (k, prefault(self._seq.read(k)), None)
            except BaseException as exc:  # noqa: BLE001 - handed to the consumer
                item = (k, None, exc)
            while not self._stop.is_set():
                try:
                    self._q.put(item, timeout=0.05)
                    break
                except queue.Full:
                    continue

    def __iter__(self):
        for _ in self._indices:
            yield self._q.get()

    def close(self) -> None:
        self._stop.set()
        while self._thread.is_alive():
            try:
                self._q.get(timeout=0.05)
            except queue.Empty:
                pass
        self._thread.join()


def _frames(seq: FrameSequence, indices: range, prefetch: int | None):
    """Yield ``(k, frame, exc)`` for ``indices``, read ahead by ``prefetch`` frames (0: inline; None: auto)."""
    if prefetch is None:
        prefetch = 0 if seq.mapped else DEFAULT_PREFETCH
    if prefetch <= 0:
        for k in indices:
            try:
                yield k, seq.read(k), None
            except BadFrameError as exc:
                yield k, None, exc
        return
    reader = _Prefetch(seq, indices, prefetch)
    try:
        yield from reader
    finally:
        reader.close()


def process_chunk(
    seq: FrameSequence,
    plan: Plan,
    start: int,
    stop: int,
    *,
    on_pair: Callable[[int, np.ndarray], None] | None = None,
    skip_bad_frames: bool = False,
    prefetch: int | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Process frames ``[start, stop)``: the pairs ``start+1 .. stop-1``.

    This one function does the work of every run: serial, checkpointed and
    distributed runs call it on the chunks of :func:`chunk_ranges` and
    :func:`merge_results` concatenates what it returns.

    Parameters
    ----------
    seq, plan : from :func:`prepare`
    start, stop : int
        Frame range; chunks overlapping by one frame cover every pair once.
    on_pair : callable, optional
        ``on_pair(k, gI)`` after each pair (progress bars, map writers); the
        map of a missing pair is all NaN.
    skip_bad_frames : bool
        If False (default) an unreadable or mismatched frame raises
        :class:`~dwspipe.frames.BadFrameError` naming the file. If True the
        two pairs touching it get rows with ``missing=True`` (NaN statistics,
        no spots) and a :class:`~dwspipe.errors.DwspipeWarning` names it.
    prefetch : int or None
        Frames decoded ahead in a reader thread (0: read inline). None (auto):
        0 when the frames are memory-mapped (uncompressed TIFF: the kernels
        read the page cache directly, so a reader thread has no copy left to
        overlap and only takes a core from the kernels), else
        ``DEFAULT_PREFETCH``.

    Returns
    -------
    spots, pairs : pandas.DataFrame
        The chunk's tables (full schema even when empty).
    """
    from .correlate import frame_box_stats, pair_correlation

    if not 0 <= start < stop <= plan.n_frames:
        raise InputError(f"chunk: frame range [{start}, {stop}) outside 0..{plan.n_frames}")
    box = plan.box_px
    active = plan.active
    spot_cols: list[dict] = []
    pair_rows: list[dict] = []
    nan_map = None
    prev = prev_stats = None
    for k, cur, exc in _frames(seq, range(start, stop), prefetch):
        if exc is not None:
            if not (skip_bad_frames and isinstance(exc, BadFrameError)):
                raise exc
            warnings.warn(f"skipping bad frame: {exc}", DwspipeWarning, stacklevel=2)
            cur = cur_stats = None
        else:
            cur_stats = frame_box_stats(cur, box=box, active=active)
        if k > start:
            if prev is None or cur is None:
                row = _missing_row(plan, k)
                if nan_map is None:
                    nan_map = np.full(plan.grid, np.nan)
                gI = nan_map
            else:
                gI = pair_correlation(prev, cur, prev_stats, cur_stats, box=box, active=active)
                _, cols, row = _detect(plan, k, gI)
                if cols is not None:
                    spot_cols.append(cols)
            pair_rows.append(row)
            if on_pair is not None:
                on_pair(k, gI)
        prev, prev_stats = cur, cur_stats
    if spot_cols:
        spots = conform({c: np.concatenate([d[c] for d in spot_cols]) for c in SPOTS}, SPOTS)
    else:
        spots = empty(SPOTS)
    pairs = conform(pd.DataFrame(pair_rows), PAIRS) if pair_rows else empty(PAIRS)
    return spots, pairs


def chunk_ranges(n_frames: int, chunk_pairs: int | None = None) -> list[tuple[int, int]]:
    """Split ``n_frames`` frames into frame ranges overlapping by one frame.

    Chunk ``i`` is ``[i*p, min(i*p + p + 1, n_frames))``: it holds the pairs
    ``i*p + 1 .. i*p + p``, so the chunks cover every pair exactly once.
    ``chunk_pairs=None`` gives one chunk.

    Examples
    --------
    >>> chunk_ranges(8, 3)
    [(0, 4), (3, 7), (6, 8)]
    """
    if n_frames < 2:
        raise InputError(f"chunk_ranges: {n_frames} frames, at least two are needed")
    p = n_frames - 1 if chunk_pairs is None else int(chunk_pairs)
    if p < 1:
        raise InputError(f"chunk_pairs: must be >= 1, got {chunk_pairs!r}")
    return [(s, min(s + p + 1, n_frames)) for s in range(0, n_frames - 1, p)]


def merge_results(parts) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Concatenate chunk results ``[(spots, pairs), ...]`` given in frame order.

    Associative (merging merged results gives the same tables), and the
    result of merging the chunks of :func:`chunk_ranges` equals the result
    of one chunk over the whole sequence.
    """
    parts = list(parts)
    spots = [s for s, _ in parts if len(s)]
    pairs = [p for _, p in parts if len(p)]
    s = pd.concat(spots, ignore_index=True) if spots else empty(SPOTS)
    p = pd.concat(pairs, ignore_index=True) if pairs else empty(PAIRS)
    return s, p


def boxes_table(plan: Plan) -> pd.DataFrame:
    """The static observation grid: one row per analysed box (BOXES schema)."""
    return box_table(plan.frame_shape, plan.scene, plan.active)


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
    skip_bad_frames: bool = False,
    client=None,
    chunk_pairs: int | None = None,
    prefetch: int | None = None,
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
        Not with ``client``.
    skip_bad_frames : bool
        Mark the two pairs touching an unreadable frame as missing and go on
        (default: stop with :class:`~dwspipe.frames.BadFrameError`).
    client : distributed.Client, optional
        Run the chunks on this Dask cluster (see :mod:`dwspipe.distributed`).
    chunk_pairs : int, optional
        Pairs per chunk (default: one chunk; with ``client``, enough chunks to
        keep every worker busy, at most ``DEFAULT_CHUNK_PAIRS`` pairs each).
        The result does not depend on it.
    prefetch : int or None
        Frames decoded ahead in a reader thread (0: read inline). None (auto):
        0 when the frames are memory-mapped (uncompressed TIFF: the kernels
        read the page cache directly, so a reader thread has no copy left to
        overlap and only takes a core from the kernels), else
        ``DEFAULT_PREFETCH``.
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
    if client is not None and maps is not None:
        raise InputError("maps: cannot save g_I maps from a distributed run (drop --maps or --workers/--scheduler)")
    chunks = chunk_ranges(plan.n_frames, _chunk_size(plan, chunk_pairs, client))
    results: dict[int, tuple] = {}
    map_path = None if maps is None else (lambda i: Path(maps))
    if maps is not None and len(chunks) > 1:
        raise InputError("maps: saving g_I maps needs a single chunk (leave chunk_pairs unset)")
    _execute(
        seq,
        plan,
        chunks,
        list(range(len(chunks))),
        results.__setitem__,
        progress=progress,
        skip_bad_frames=skip_bad_frames,
        prefetch=prefetch,
        client=client,
        map_path=map_path,
    )
    spots, pairs = merge_results(results[i] for i in range(len(chunks)))
    prov = run_provenance(seq, plan)
    spots.attrs["dwspipe"] = prov
    pairs.attrs["dwspipe"] = prov
    return spots, pairs


def _chunk_size(plan: Plan, chunk_pairs: int | None, client) -> int | None:
    if chunk_pairs is not None or client is None:
        return chunk_pairs
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    return max(1, min(DEFAULT_CHUNK_PAIRS, -(-(plan.n_frames - 1) // (4 * n_workers))))


def _execute(
    seq: FrameSequence,
    plan: Plan,
    chunks: list[tuple[int, int]],
    todo: list[int],
    on_result: Callable[[int, tuple], None],
    *,
    progress: bool = False,
    skip_bad_frames: bool = False,
    prefetch: int | None = None,
    client=None,
    map_path: Callable[[int], Path] | None = None,
) -> None:
    """Run :func:`process_chunk` on chunks ``todo``, locally or on ``client``.

    ``on_result(i, (spots, pairs))`` receives each chunk's result (in chunk
    order locally, as they complete on a cluster). ``map_path(i)``, if
    given, is where chunk ``i``'s g_I maps are written (atomically).
    """
    from tqdm import tqdm

    n_pairs = sum(chunks[i][1] - chunks[i][0] - 1 for i in todo)
    bar = tqdm(total=n_pairs, unit="pair", file=sys.stderr, disable=not progress, desc="process")
    try:
        if client is not None:
            from .distributed import map_chunks

            def on_done(i, result):
                on_result(i, result)
                bar.update(chunks[i][1] - chunks[i][0] - 1)

            map_chunks(client, seq, plan, chunks, todo, on_done, skip_bad_frames=skip_bad_frames)
            return
        for i in todo:
            start, stop = chunks[i]
            if map_path is None:
                result = process_chunk(
                    seq, plan, start, stop, on_pair=lambda k, gI: bar.update(1),
                    skip_bad_frames=skip_bad_frames, prefetch=prefetch,
                )
            else:
                result = _chunk_with_maps(seq, plan, start, stop, map_path(i), bar, skip_bad_frames, prefetch)
            on_result(i, result)
    finally:
        bar.close()


def _chunk_with_maps(seq, plan, start, stop, path: Path, bar, skip_bad_frames: bool, prefetch: int):
    import tifffile

    from .io import atomic_path

    with atomic_path(path) as tmp:
        with tifffile.TiffWriter(tmp, bigtiff=True) as writer:

            def on_pair(k, gI):
                writer.write(gI.astype(np.float32), contiguous=True, metadata={"frame": k})
                bar.update(1)

            return process_chunk(
                seq, plan, start, stop, on_pair=on_pair, skip_bad_frames=skip_bad_frames, prefetch=prefetch
            )


def process_to_files(
    frames,
    out: str | Path,
    scene: Scene | str | Path | None = None,
    *,
    resume: bool = False,
    skip_bad_frames: bool = False,
    client=None,
    chunk_pairs: int | None = None,
    maps: str | Path | None = None,
    progress: bool = False,
    prefetch: int | None = None,
    log: Callable[[str], None] | None = None,
    provenance: dict | None = None,
    **overrides,
) -> dict[str, Path]:
    """Process a sequence into ``out`` and its sibling tables, checkpointing every chunk.

    This is what ``dwspipe process`` runs. Each chunk of ``chunk_pairs``
    pairs (default ``DEFAULT_CHUNK_PAIRS``) is saved as Parquet parts in the
    sidecar ``<out>.partial/`` (see :mod:`dwspipe.checkpoint`) as soon as it
    is done; at the end the parts are consolidated into ``out``,
    ``*.pairs.parquet`` and ``*.boxes.parquet`` (each written atomically, the
    spots table last) and the sidecar is removed. A killed run started again
    with ``resume=True`` redoes only the chunks that were not saved, and its
    tables are identical to those of an uninterrupted run.

    Parameters
    ----------
    frames, scene, **overrides
        As for :func:`process`.
    out : str or Path
        The spots table.
    resume : bool
        Continue from the sidecar if there is one (its chunking is kept).
        Without it an existing sidecar is replaced.
    skip_bad_frames, client, prefetch
        As for :func:`process`.
    chunk_pairs : int, optional
        Pairs per checkpointed chunk.
    maps : str or Path, optional
        Also save the g_I maps (float32 TIFF stack, one page per pair); not with ``client``.
    progress : bool
        Progress bar on stderr.
    log : callable, optional
        Receives one-line progress messages (resumed chunks).
    provenance : dict, optional
        Extra provenance fields (the CLI passes its ``argv``).

    Returns
    -------
    dict
        ``{"spots": Path, "pairs": Path, "boxes": Path}`` (and ``"maps"``).

    Raises
    ------
    InputError
        Bad input, or ``resume`` on a checkpoint made with other inputs or parameters.
    """
    from .checkpoint import MANIFEST_VERSION, Checkpoint, input_files

    seq, plan = prepare(frames, scene, **overrides)
    if client is not None and maps is not None:
        raise InputError("--maps: cannot save g_I maps from a distributed run (drop --maps or --workers/--scheduler)")
    ck = Checkpoint(out)
    p = chunk_pairs
    if p is None:
        p = DEFAULT_CHUNK_PAIRS if client is None else _chunk_size(plan, None, client)
    manifest = {
        "version": MANIFEST_VERSION,
        "fingerprint": plan.fingerprint(),
        "inputs": input_files(seq, plan),
        "maps": maps is not None,
        "skip_bad_frames": bool(skip_bad_frames),
        "chunk_pairs": int(p),
    }
    done: set[int] = set()
    if resume and ck.exists():
        old = ck.check(manifest)
        p = int(old["chunk_pairs"])
        manifest["chunk_pairs"] = p
        if manifest["skip_bad_frames"] and not old.get("skip_bad_frames"):
            ck.write_manifest(manifest)  # parts may now hold missing pairs: a later resume must skip too
        chunks = chunk_ranges(plan.n_frames, p)
        done = ck.done(len(chunks))
        if log is not None:
            log(f"resuming from {ck.path}: {len(done)} of {len(chunks)} chunks already done")
    else:
        chunks = chunk_ranges(plan.n_frames, p)
        ck.start(manifest)
    todo = [i for i in range(len(chunks)) if i not in done]
    try:
        _execute(
            seq,
            plan,
            chunks,
            todo,
            lambda i, r: ck.write(i, *r),
            progress=progress,
            skip_bad_frames=skip_bad_frames,
            prefetch=prefetch,
            client=client,
            map_path=None if maps is None else (lambda i: ck.part(i, "maps")),
        )
    except BaseException:
        if not ck.done(len(chunks)):
            ck.remove()  # nothing worth resuming
        raise
    if log is not None and resume:
        log(f"computed {len(todo)} chunks")
    spots, pairs = merge_results(ck.read(i) for i in range(len(chunks)))
    prov = run_provenance(seq, plan, **(provenance or {}))
    maps_path = None
    if maps is not None:
        parts = [ck.part(i, "maps") for i in range(len(chunks))]
        maps_path = _consolidate_maps(parts, Path(maps), pairs["frame"])
    paths = write_outputs(out, spots, pairs, boxes_table(plan), prov)
    if maps_path is not None:
        paths["maps"] = maps_path
    ck.remove()
    return paths


def _consolidate_maps(parts: list[Path], dest: Path, frames) -> Path:
    """Concatenate the per-chunk map stacks into ``dest`` (atomically), pages in pair order."""
    import tifffile

    from .io import atomic_path

    frames = iter(int(k) for k in frames)
    with atomic_path(dest) as tmp, tifffile.TiffWriter(tmp, bigtiff=True) as writer:
        for part in parts:
            with tifffile.TiffFile(part) as tif:
                for page in tif.pages:
                    writer.write(page.asarray(), contiguous=True, metadata={"frame": next(frames)})
    return dest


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


class PairMap(NamedTuple):
    """The g_I map of one pair and what was detected in it (see :func:`pair_map`)."""

    gI: np.ndarray  # (ny, nx) float64, NaN where not analysed or undefined
    labels: np.ndarray  # (ny, nx) int32 of kept hot spots (0 = none)
    spots: pd.DataFrame  # SPOTS schema
    analysed: np.ndarray  # (ny, nx) bool, the analysed boxes
    box_px: int  # the box size the map was computed with


def pair_map(frames, k: int, scene: Scene | str | Path | None = None, **overrides) -> PairMap:
    """g_I map and detections of one pair ``(k-1, k)``, with the same scene rules as :func:`process`."""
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
    return PairMap(gI, labels, spots, plan.active.copy(), box)
