"""Sequences of frames: a folder, a glob, or one multi-page TIFF stack.

Frames are plain 2-D ndarrays read on demand (streaming: memory use stays at a
few frames whatever the length of the sequence); metadata travels in
:attr:`FrameSequence.metadata`. Files are sorted naturally by the numbers in
their names (``f2.tif`` before ``f10.tif``). Shape and dtype come from the
first frame; every later frame is checked against them.

Supported frame types: single-channel uint8, uint16 (12- or 16-bit data) and
float32 (float64 is accepted too). TIFF is read with tifffile, PNG with
OpenCV (``IMREAD_UNCHANGED``: 16-bit PNGs stay 16-bit).
"""

from __future__ import annotations

import glob as _glob
import re
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from ._tiff import map_simple_tiff
from .errors import InputError

__all__ = ["FrameSequence", "BadFrameError", "natural_key", "read_frame_times", "read_mask", "prefault", "SUPPORTED_DTYPES"]

FRAME_SUFFIXES = (".tif", ".tiff", ".png")
SUPPORTED_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32), np.dtype(np.float64))


class BadFrameError(InputError):
    """A frame that cannot be read or does not match the sequence; ``index`` says which."""

    def __init__(self, message: str, index: int):
        super().__init__(message)
        self.index = index

    def __reduce__(self):  # picklable with its index (errors travel back from Dask workers)
        return (type(self), (str(self), self.index))


def natural_key(path: str | Path) -> list:
    """Sort key splitting digits from text, so ``f2`` sorts before ``f10``."""
    parts = re.split(r"(\d+)", Path(path).name)
    return [(0, int(p), "") if p.isdigit() else (1, 0, p.lower()) for p in parts]


def _memmap_page(path: Path, tif, page) -> np.ndarray | None:
    """A read-only, zero-copy view of an uncompressed, contiguous, native-order page; None if not possible."""
    if not page.is_memmappable or tif.byteorder != ("<" if sys.byteorder == "little" else ">"):
        return None
    offset = int(page.dataoffsets[0])
    shape = tuple(int(n) for n in page.shape)
    dtype = np.dtype(page.dtype)
    if offset + int(np.prod(shape)) * dtype.itemsize > path.stat().st_size:
        return None  # truncated: let the decoder report it
    return np.asarray(np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape))


def _is_mapped(img: np.ndarray) -> bool:
    base = img
    while isinstance(base, np.ndarray) and base.base is not None:
        base = base.base
    return not isinstance(base, np.ndarray) and base is not None


def prefault(img: np.ndarray) -> np.ndarray:
    """Touch every memory page of a file-backed (memory-mapped) frame; return it.

    Reading one element per 4 KiB page makes the kernel map the frame's pages
    now (in a reader thread) rather than during a kernel's pass. Arrays that
    own their memory are returned untouched.
    """
    if img.size == 0 or not _is_mapped(img):
        return img  # in-memory array: nothing to fault
    if not img.flags.c_contiguous:
        return img
    from .kernels.pages import touch_pages

    touch_pages(img.reshape(-1).view(np.uint8), 4096)  # outside the GIL; the sum is discarded
    return img


def _read_file(path: Path, *, memmap: bool = False, simple: bool = True) -> tuple[np.ndarray, bool]:
    """``(frame, mapped by map_simple_tiff)``; ``simple=False`` goes straight to tifffile."""
    if path.suffix.lower() == ".png":
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise OSError("OpenCV could not decode it")
        return img, False
    if memmap and simple:
        img = map_simple_tiff(path)  # the common camera layout, without a full TIFF parse
        if img is not None:
            return img, True
    import tifffile

    with tifffile.TiffFile(path) as tif:
        if len(tif.pages) != 1:
            raise OSError(f"expected a single-page TIFF, found {len(tif.pages)} pages")
        page = tif.pages[0]
        img = _memmap_page(path, tif, page) if memmap else None
        return (page.asarray() if img is None else img), False


class FrameSequence:
    """A naturally sorted sequence of frames, read one at a time.

    Parameters
    ----------
    source : str or Path
        A folder of single-page TIFF/PNG files, a glob pattern (``"run/f*.tif"``),
        or one multi-page TIFF stack.
    exclude : iterable of paths, optional
        Files to leave out of a folder or glob (e.g. the scene's mask image).
    memmap : bool
        Return uncompressed, contiguous TIFF frames as read-only views of the
        memory-mapped file (default) instead of copies: the kernels then read
        the page cache directly, which saves one copy of every frame (the
        frame read is most of the cost of ``process``). Compressed TIFF and
        PNG frames are always decoded into new arrays. Do not modify or
        truncate a frame's file while its array is in use.

    Raises
    ------
    InputError
        If nothing matches ("no frames found"), or the stack cannot be opened.

    Examples
    --------
    >>> seq = FrameSequence("sample_data/frames")   # doctest: +SKIP
    >>> len(seq), seq.shape, seq.dtype              # doctest: +SKIP
    (48, (512, 512), dtype('uint16'))
    """

    def __init__(self, source: str | Path, *, exclude: Iterable[str | Path] = (), memmap: bool = True):
        self.source = str(source)
        self.memmap = bool(memmap)
        excluded = {Path(p).resolve() for p in exclude if p is not None}
        p = Path(source)
        self._stack: Path | None = None
        self._tif = None
        if p.is_file() and p.suffix.lower() in (".tif", ".tiff") and self._n_pages(p) > 1:
            self._stack = p
            self.files: list[Path] = []
            self._n = self._n_pages(p)
            kind = "stack"
        else:
            if p.is_dir():
                files = [f for f in p.iterdir() if f.is_file() and f.suffix.lower() in FRAME_SUFFIXES]
                what = f"folder {p}"
                kind = "folder"
            elif any(ch in str(source) for ch in "*?["):
                files = [Path(f) for f in _glob.glob(str(source)) if Path(f).is_file()]
                what = f"pattern {source!r}"
                kind = "glob"
            elif p.is_file():
                files = [p]
                what = f"file {p}"
                kind = "file"
            else:
                raise InputError(f"frames {source}: no such file or folder")
            if excluded:  # resolving every file is slow on long sequences: only when needed
                files = [f for f in files if f.resolve() not in excluded]
            if not files:
                raise InputError(f"frames {what}: no frames found (expected {', '.join(FRAME_SUFFIXES)} files)")
            self.files = sorted(files, key=natural_key)
            self._n = len(self.files)
        self.kind = kind
        # a sequence's files share one layout: when the first is not one map_simple_tiff
        # maps, the others go straight to tifffile instead of being parsed twice
        self._simple = True
        first = self.read(0, check=False)
        self.shape: tuple[int, int] = tuple(first.shape)
        self.dtype: np.dtype = first.dtype
        #: True when frames are read as zero-copy views of memory-mapped files
        self.mapped: bool = _is_mapped(first)

    @staticmethod
    def _n_pages(path: Path) -> int:
        import tifffile

        try:
            with tifffile.TiffFile(path) as tif:
                return len(tif.pages)
        except Exception as exc:  # noqa: BLE001 - any decoder failure is bad input
            raise InputError(f"frames {path}: cannot read TIFF ({exc})") from None

    def __len__(self) -> int:
        return self._n

    def name(self, k: int) -> str:
        """A human-readable name of frame ``k`` (file, or stack page)."""
        return f"{self._stack} page {k}" if self._stack is not None else str(self.files[k])

    @property
    def metadata(self) -> dict:
        """Source, kind, frame count, shape and dtype (JSON-serialisable)."""
        return {
            "source": self.source,
            "kind": self.kind,
            "n_frames": self._n,
            "shape": list(self.shape),
            "dtype": str(self.dtype),
            "first": self.name(0),
            "last": self.name(self._n - 1),
        }

    def read(self, k: int, *, check: bool = True) -> np.ndarray:
        """Read frame ``k`` as a 2-D ndarray.

        Raises
        ------
        BadFrameError
            If the frame is unreadable or truncated, not single-channel, of an
            unsupported dtype, or of another shape or dtype than frame 0.
        """
        if not 0 <= k < self._n:
            raise IndexError(k)
        name = self.name(k)
        try:
            if self._stack is not None:
                if self._tif is None:
                    import tifffile

                    self._tif = tifffile.TiffFile(self._stack)
                page = self._tif.pages[k]
                img = _memmap_page(self._stack, self._tif, page) if self.memmap else None
                if img is None:
                    img = page.asarray()
            else:
                img, simple = _read_file(self.files[k], memmap=self.memmap, simple=self._simple)
                if k == 0:
                    self._simple = simple
        except Exception as exc:  # noqa: BLE001 - truncated/corrupt files raise many types
            raise BadFrameError(f"frame {name}: unreadable or truncated ({exc})", k) from None
        img = np.asarray(img)
        if img.ndim == 3 and img.shape[-1] in (3, 4) or img.ndim == 3 and img.shape[0] in (3, 4):
            raise BadFrameError(f"frame {name}: RGB/multi-channel image {img.shape}, expected a single-channel frame", k)
        if img.ndim != 2:
            raise BadFrameError(f"frame {name}: expected a 2-D single-channel image, got shape {img.shape}", k)
        if img.dtype not in SUPPORTED_DTYPES:
            raise BadFrameError(
                f"frame {name}: dtype {img.dtype} not supported (expected uint8, uint16, float32 or float64)", k
            )
        if check:
            if tuple(img.shape) != self.shape:
                raise BadFrameError(f"frame {name}: shape {img.shape} differs from the first frame's {self.shape}", k)
            if img.dtype != self.dtype:
                raise BadFrameError(f"frame {name}: dtype {img.dtype} differs from the first frame's {self.dtype}", k)
        return img

    __getitem__ = read

    def __iter__(self) -> Iterator[np.ndarray]:
        for k in range(self._n):
            yield self.read(k)

    def close(self) -> None:
        if self._tif is not None:
            self._tif.close()
            self._tif = None

    def __getstate__(self):  # picklable for distributed workers: drop the open handle
        state = self.__dict__.copy()
        state["_tif"] = None
        return state

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


def read_frame_times(path: str | Path, n_frames: int) -> np.ndarray:
    """Per-frame times (s) from a CSV: column ``t_s`` (or ``time_s``/``t``), else the first column.

    Raises
    ------
    InputError
        If unreadable, too short for ``n_frames``, non-finite or not strictly increasing.
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise InputError(f"frame_times {path}: not found")
    try:
        df = pd.read_csv(path)
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"frame_times {path}: not a readable CSV ({exc})") from None
    col = next((c for c in ("t_s", "time_s", "t") if c in df.columns), None)
    if col is None:
        if df.shape[1] == 0:
            raise InputError(f"frame_times {path}: no columns")
        col = df.columns[0]
    t = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=np.float64)
    if len(t) < n_frames:
        raise InputError(f"frame_times {path}: {len(t)} times for {n_frames} frames")
    t = t[:n_frames]
    if not np.all(np.isfinite(t)):
        raise InputError(f"frame_times {path}: column {col!r} has non-numeric or missing values")
    if np.any(np.diff(t) <= 0):
        raise InputError(f"frame_times {path}: times in column {col!r} must be strictly increasing")
    return t


def read_mask(path: str | Path) -> np.ndarray:
    """Read a mask image (PNG/TIFF/...); nonzero pixels are analysed.

    A multi-channel image is reduced with ``max`` over its channels.

    Raises
    ------
    InputError
        If the file is missing or cannot be decoded.
    """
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
