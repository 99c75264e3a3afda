"""Zero-copy mapping of simple TIFF files without a full TIFF parser.

Most camera software writes each frame as a single-page, uncompressed,
strip-organised TIFF whose pixel data is one contiguous block. For such files
:func:`map_simple_tiff` reads the first image file directory (IFD) with
:mod:`struct` and returns a read-only view of the memory-mapped pixel block:
about 0.03 ms per file, against about 0.2 ms for opening the file with
:class:`tifffile.TiffFile` (which parses every tag, ImageJ and OME metadata
included). That difference is about a tenth of the cost of processing one
2048x2048 frame pair.

Anything else (compression, tiles, several pages, several samples per pixel,
non-native byte order, strips that are not one contiguous block, a truncated
file, an unknown sample format) returns None: the caller then reads the file
with tifffile, which decodes it or reports what is wrong with it.
"""

from __future__ import annotations

import mmap
import os
import struct
import sys

import numpy as np

__all__ = ["map_simple_tiff"]

_NATIVE = b"II" if sys.byteorder == "little" else b"MM"

# TIFF field types: (struct code, size in bytes) of the integer types a layout tag may use
_INT_TYPES = {1: ("B", 1), 3: ("H", 2), 4: ("I", 4), 16: ("Q", 8)}

_WIDTH, _LENGTH, _BITS, _COMPRESSION = 256, 257, 258, 259
_STRIP_OFFSETS, _SAMPLES, _ROWS_PER_STRIP, _STRIP_COUNTS = 273, 277, 278, 279
_PLANAR, _TILE_WIDTH, _SAMPLE_FORMAT, _SUB_IFDS = 284, 322, 339, 330
_FILL_ORDER, _PREDICTOR, _IMAGE_DEPTH = 266, 317, 32997
# tags whose value, if not 1, means the pixels are not stored as plain samples (tifffile's
# TiffPage.is_final also requires FillOrder 1 and Predictor 1)
_MUST_BE_ONE = (_COMPRESSION, _SAMPLES, _FILL_ORDER, _PREDICTOR, _IMAGE_DEPTH)
_NEEDED = (_WIDTH, _LENGTH, _BITS, _STRIP_OFFSETS, _STRIP_COUNTS)

# (SampleFormat, BitsPerSample) -> dtype; SampleFormat 1 = unsigned integer, 3 = IEEE float
_DTYPES = {
    (1, 8): np.dtype(np.uint8),
    (1, 16): np.dtype(np.uint16),
    (3, 32): np.dtype(np.float32),
    (3, 64): np.dtype(np.float64),
}

_HEAD = 4096  # first read: the header and, for most writers, the whole IFD


class _Reader:
    """Random access to a file's bytes through one small cached head block."""

    def __init__(self, f, size: int):
        self.f = f
        self.size = size
        self.head = f.read(_HEAD)

    def read(self, offset: int, n: int) -> bytes | None:
        if offset < 0 or n < 0 or offset + n > self.size:
            return None
        if offset + n <= len(self.head):
            return self.head[offset : offset + n]
        self.f.seek(offset)
        data = self.f.read(n)
        return data if len(data) == n else None


def _layout(r: _Reader) -> tuple[np.dtype, tuple[int, int], int] | None:
    """``(dtype, shape, data offset)`` of a simple file, else None."""
    h = r.head
    if len(h) < 8 or h[:2] != _NATIVE:
        return None
    bo = "<" if h[:2] == b"II" else ">"
    (magic,) = struct.unpack(bo + "H", h[2:4])
    if magic == 42:  # classic TIFF: 2-byte entry count, 12-byte entries, 4-byte offsets
        (ifd,) = struct.unpack(bo + "I", h[4:8])
        count_fmt, entry_size, value_size, off_fmt = "H", 12, 4, "I"
    elif magic == 43:  # BigTIFF: 8-byte entry count, 20-byte entries, 8-byte offsets
        if len(h) < 16:
            return None
        bytesize, _, ifd = struct.unpack(bo + "HHQ", h[4:16])
        if bytesize != 8:
            return None
        count_fmt, entry_size, value_size, off_fmt = "Q", 20, 8, "Q"
    else:
        return None
    csize = struct.calcsize(count_fmt)
    raw = r.read(ifd, csize)
    if raw is None:
        return None
    (n_entries,) = struct.unpack(bo + count_fmt, raw)
    osize = struct.calcsize(off_fmt)
    block = r.read(ifd + csize, n_entries * entry_size + osize)
    if block is None:
        return None
    (next_ifd,) = struct.unpack(bo + off_fmt, block[n_entries * entry_size :])
    if next_ifd != 0:
        return None  # several pages: tifffile decides
    entry_fmt = bo + "HH" + ("I" if magic == 42 else "Q")
    tags: dict[int, tuple[int, ...]] = {}
    for e in range(n_entries):
        entry = block[e * entry_size : (e + 1) * entry_size]
        code, ftype, count = struct.unpack(entry_fmt, entry[: entry_size - value_size])
        if code in (_TILE_WIDTH, _SUB_IFDS):
            return None
        if code not in _NEEDED and code not in _MUST_BE_ONE and code not in (_ROWS_PER_STRIP, _PLANAR,
                                                                              _SAMPLE_FORMAT):
            continue
        if ftype not in _INT_TYPES or count < 1:
            return None
        code_char, size = _INT_TYPES[ftype]
        nbytes = size * count
        value = entry[entry_size - value_size :]
        if nbytes > value_size:  # stored elsewhere; the entry holds its offset
            (where,) = struct.unpack(bo + off_fmt, value)
            value = r.read(where, nbytes)
            if value is None:
                return None
        tags[code] = struct.unpack(f"{bo}{count}{code_char}", value[:nbytes])
    if any(code not in tags for code in _NEEDED):
        return None
    if any(tags.get(code, (1,)) != (1,) for code in _MUST_BE_ONE):
        return None  # compressed, several samples, bit-reversed, predicted or a volume
    if len(tags[_BITS]) != 1 or len(tags.get(_SAMPLE_FORMAT, (1,))) != 1:
        return None
    dtype = _DTYPES.get((tags.get(_SAMPLE_FORMAT, (1,))[0], tags[_BITS][0]))
    if dtype is None:
        return None
    width, length = tags[_WIDTH][0], tags[_LENGTH][0]
    offsets, counts = tags[_STRIP_OFFSETS], tags[_STRIP_COUNTS]
    if width < 1 or length < 1 or len(offsets) != len(counts):
        return None
    for k in range(1, len(offsets)):
        if offsets[k] != offsets[k - 1] + counts[k - 1]:
            return None  # strips are not one contiguous block
    nbytes = width * length * dtype.itemsize
    start = offsets[0]
    if sum(counts) != nbytes or start % dtype.itemsize or start + nbytes > r.size:
        return None  # padded or short strips, unaligned or truncated data
    return dtype, (length, width), start


def map_simple_tiff(path: str | os.PathLike) -> np.ndarray | None:
    """A read-only view of a simple TIFF file's memory-mapped pixels, or None.

    "Simple" means: one page, one sample per pixel, no compression, no
    predictor, no tiles, normal fill order, native byte order, uint8 / uint16 / float32 / float64 samples stored as
    one contiguous, aligned block (one strip, or strips that follow each other
    without gaps). Other files, and files this parser cannot read, give None;
    read them with tifffile.

    The returned array keeps the mapping alive; it is unmapped when the array
    (and every view of it) is garbage-collected. Do not truncate or rewrite
    the file while the array is in use.

    Raises
    ------
    OSError
        If the file cannot be opened or read.
    """
    with open(path, "rb", buffering=0) as f:  # unbuffered: a few small reads, then the mapping
        size = os.fstat(f.fileno()).st_size
        if size < 8:
            return None
        layout = _layout(_Reader(f, size))
        if layout is None:
            return None
        dtype, shape, start = layout
        mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    count = shape[0] * shape[1]
    return np.frombuffer(mapped, dtype=dtype, count=count, offset=start).reshape(shape)
