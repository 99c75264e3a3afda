"""Zero-copy mapping of simple TIFF files without a full TIFF parser.

Most camera software writes each frame as a single-page, uncompressed,
strip-organised TIFF whose pixel data is one contiguous block. For such files
:func:`map_simple_tiff` reads the first image file directory (IFD) with
:mod:`struct` and returns a read-only view of the memory-mapped pixel block:
about 0.03 ms per file, against about 0.2 ms for opening the file with
:class:`tifffile.TiffFile` (which parses every tag, ImageJ and OME metadata
included). That difference is about a tenth of the cost of processing one
2048x2048 frame pair.

The contract is: for any file, the result is either None or exactly what
``tifffile.imread(path)`` returns (dtype, shape and values). So the parser
accepts only what it can prove tifffile reads the same way, and returns None
for everything else: compression, tiles, several pages, several samples per
pixel, non-native byte order, strips that are not one contiguous block, a
truncated file, an unknown sample format, any tag outside a short list of
tags known not to change how tifffile reads a page (private tags of
microscope and camera formats such as STK, LSM, FluoView, Micro-Manager or
NIH Image select other readers in tifffile), and image descriptions that make
tifffile build another series from the page (a tifffile "shaped" description
whose shape is not the page's, an ImageJ description with more than one
image, OME-XML and other XML, ScanImage, Aperio). The caller then reads the
file with tifffile, which decodes it or reports what is wrong with it.
"""

from __future__ import annotations

import json
import mmap
import os
import struct
import sys

import numpy as np

__all__ = ["map_simple_tiff"]

_NATIVE = b"II" if sys.byteorder == "little" else b"MM"
_BO = "<" if sys.byteorder == "little" else ">"

# TIFF field types: (struct code, size in bytes) of the integer types a layout tag may use: SHORT,
# LONG, LONG8 (tifffile reads BYTE values as bytes, which it cannot use as a width or offset)
_INT_TYPES = {3: ("H", 2), 4: ("I", 4), 16: ("Q", 8)}
_ASCII = 2

_SUBFILE, _OLD_SUBFILE, _WIDTH, _LENGTH, _BITS, _COMPRESSION, _PHOTOMETRIC = 254, 255, 256, 257, 258, 259, 262
_FILL_ORDER, _DESCRIPTION, _STRIP_OFFSETS, _SAMPLES, _ROWS_PER_STRIP, _STRIP_COUNTS = 266, 270, 273, 277, 278, 279
_PLANAR, _SOFTWARE, _PREDICTOR, _SAMPLE_FORMAT, _IMAGE_DEPTH = 284, 305, 317, 339, 32997

# Single-valued tags the parser reads, with the values it accepts (None: any value). tifffile's
# TiffPage.is_final requires compression, fill order and predictor at 1; one sample per pixel and
# an image depth of 1 keep the page 2-D; photometric RGB (2) makes tifffile's page shape (Y, X, 1)
# and YCbCr (6) is read as chroma-subsampled, which tifffile refuses to read uncompressed.
_SCALARS = {
    _SUBFILE: (0,),
    _OLD_SUBFILE: (1,),
    _WIDTH: None,
    _LENGTH: None,
    _BITS: None,
    _COMPRESSION: (1,),
    _PHOTOMETRIC: (0, 1, 3, 4, 5, 8, 32803, 34892),
    _FILL_ORDER: (1,),
    _SAMPLES: (1,),
    _ROWS_PER_STRIP: None,
    _PLANAR: (1, 2),
    _PREDICTOR: (1,),
    _SAMPLE_FORMAT: None,
    _IMAGE_DEPTH: (1,),
}
# Tags that may be present and are not read: tifffile only reports them as metadata (and drops
# them if their value cannot be read), whatever their value. Orientation is not applied by
# tifffile, nor a colour map or transfer function.
_IGNORED = frozenset({
    263, 264, 265,  # Thresholding, CellWidth, CellLength
    269, 271, 272, 274,  # DocumentName, Make, Model, Orientation
    280, 281, 282, 283,  # MinSampleValue, MaxSampleValue, XResolution, YResolution
    285, 286, 287,  # PageName, XPosition, YPosition
    290, 291, 296, 297,  # GrayResponseUnit, GrayResponseCurve, ResolutionUnit, PageNumber
    301, 306, 315, 316,  # TransferFunction, DateTime, Artist, HostComputer
    318, 319, 320, 321,  # WhitePoint, PrimaryChromaticities, ColorMap, HalftoneHints
    340, 341, 33432,  # SMinSampleValue, SMaxSampleValue, Copyright
    34665, 50838, 50839,  # ExifIFD, IJMetadataByteCounts, IJMetadata (ImageJ's LUTs, ranges, labels)
})
_ALLOWED = frozenset(_SCALARS) | _IGNORED | {_DESCRIPTION, _SOFTWARE, _STRIP_OFFSETS, _STRIP_COUNTS}
_NEEDED = (_WIDTH, _LENGTH, _BITS, _STRIP_OFFSETS, _STRIP_COUNTS)

# (SampleFormat, BitsPerSample) -> dtype; SampleFormat 1 = unsigned integer, 3 = IEEE float
_DTYPES = {
    (1, 8): np.dtype(np.uint8),
    (1, 16): np.dtype(np.uint16),
    (3, 32): np.dtype(np.float32),
    (3, 64): np.dtype(np.float64),
}

# Software names for which tifffile reads a page in a format-specific way (ScanImage virtual
# frames, Philips/QPI/Indica/Vista/Ventana fixes); such files go to tifffile.
_SOFTWARE_PREFIXES = ("SI.", "Philips DP", "PerkinElmer-QPI", "IndicaLabs", "ISS Vista", "MetaSeries",
                      "Ventana", "ScanOutputManager", "TVX TIFF")
# ImageDescription starts that make tifffile treat the file as another format (OME, Leica SCN,
# Philips and other XML; Aperio SVS; ScanImage; old-style "shape=" descriptions).
_DESCRIPTION_PREFIXES = ("<", "Aperio ", "state.", "shape=")
_IMAGEJ_COUNTS = ("images", "frames", "slices", "channels")

_HEAD = 4096  # first read: the header and, for most writers, the whole IFD
_MAX_ENTRIES = 4096  # tifffile refuses IFDs with more entries
_MAX_TEXT = 1 << 20  # longer descriptions (never a camera's) go to tifffile rather than into memory here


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


def _value_bytes(r: _Reader, entry, size: int, value_size: int, off_fmt: str) -> bytes | None:
    """The raw bytes of a tag value (``size`` bytes), inline or at the offset the entry holds.

    Like tifffile, an out-of-line value must start at or after byte 8 and end within the file.
    """
    field = entry[3]
    if size <= value_size:
        return field[:size]
    (where,) = struct.unpack(off_fmt, field)
    if where < 8:
        return None
    return r.read(where, size)


def _ints(r: _Reader, entry, value_size: int, off_fmt: str) -> tuple[int, ...] | None:
    _, ftype, count, _ = entry
    t = _INT_TYPES.get(ftype)
    if t is None or count < 1:
        return None
    code_char, size = t
    raw = _value_bytes(r, entry, size * count, value_size, off_fmt)
    if raw is None:
        return None
    return struct.unpack(f"{_BO}{count}{code_char}", raw)


def _text(r: _Reader, entry, value_size: int, off_fmt: str) -> str | None:
    """An ASCII tag's value decoded as tifffile decodes it, or None."""
    _, ftype, count, _ = entry
    if ftype != _ASCII or not 0 < count <= _MAX_TEXT:
        return None
    raw = _value_bytes(r, entry, count, value_size, off_fmt)
    if raw is None:
        return None
    raw = raw.rstrip(b"\0")
    for codec in ("utf-8", "cp1252"):
        try:
            return raw.decode(codec).strip()
        except UnicodeDecodeError:
            pass
    return None  # tifffile keeps undecodable text as bytes and ignores it; not worth mirroring


def _descriptions_ok(descriptions: list[str], shape: tuple[int, int]) -> bool:
    """Whether tifffile reads the page as one (Y, X) image despite its ImageDescription tags.

    tifffile looks at the first two descriptions: a JSON one with a "shape" key makes a
    "shaped" series of that (unsqueezed) shape, an ImageJ one a hyperstack; others select
    the OME, SCN, Philips, SVS or ScanImage readers.
    """
    for d in descriptions:
        if d.startswith(_DESCRIPTION_PREFIXES) or d.endswith(">") or "scanimage.SI" in d[-256:]:
            return False
    for d in descriptions:  # tifffile's TiffPage.shaped_description: the first match wins
        if d and '"mibi.' not in d and d[:1] == "{" and '"shape":' in d:
            try:
                meta = json.loads(d)
            except Exception:  # noqa: BLE001 - ValueError, RecursionError: tifffile raises too
                return False
            if type(meta) is not dict:
                return False
            reshape = meta.get("shape")
            if (type(reshape) is not list or len(reshape) != 2
                    or any(type(v) is not int for v in reshape) or tuple(reshape) != shape):
                return False
            axes = meta.get("axes", "YX")
            return type(axes) is str and len(axes) == 2
    for d in descriptions:  # tifffile's TiffPage.imagej_description
        if d[:7] in ("ImageJ=", "SCIFIO="):
            counts = {}
            for line in d.splitlines():  # as tifffile.imagej_description_metadata
                key, sep, value = line.partition("=")
                if sep and key.strip() in _IMAGEJ_COUNTS:
                    counts[key.strip()] = value.strip()
            return all(v == "1" for v in counts.values())
    return True


def _layout(r: _Reader) -> tuple[np.dtype, tuple[int, int], int] | None:
    """``(dtype, shape, data offset)`` of a simple file, else None."""
    h = r.head
    if len(h) < 8 or h[:2] != _NATIVE:
        return None
    (magic,) = struct.unpack(_BO + "H", h[2:4])
    if magic == 42:  # classic TIFF: 2-byte entry count, 12-byte entries, 4-byte offsets
        (ifd,) = struct.unpack(_BO + "I", h[4:8])
        count_fmt, entry_size, value_size, off_fmt, entry_fmt = "H", 12, 4, "I", "HHI4s"
    elif magic == 43:  # BigTIFF: 8-byte entry count, 20-byte entries, 8-byte offsets
        if len(h) < 16:
            return None
        bytesize, zero, ifd = struct.unpack(_BO + "HHQ", h[4:16])
        if bytesize != 8 or zero != 0:
            return None
        count_fmt, entry_size, value_size, off_fmt, entry_fmt = "Q", 20, 8, "Q", "HHQ8s"
    else:
        return None
    if ifd == 0:
        return None  # no pages
    off_fmt = _BO + off_fmt
    csize = struct.calcsize(count_fmt)
    raw = r.read(ifd, csize)
    if raw is None:
        return None
    (n_entries,) = struct.unpack(_BO + count_fmt, raw)
    if not 0 < n_entries <= _MAX_ENTRIES:
        return None
    block = r.read(ifd + csize, n_entries * entry_size + value_size)
    if block is None:
        return None
    (next_ifd,) = struct.unpack(off_fmt, block[n_entries * entry_size :])
    if next_ifd != 0:
        return None  # several pages (or a broken chain): tifffile decides

    entries = {}
    descriptions = []
    for entry in struct.iter_unpack(_BO + entry_fmt, block[: n_entries * entry_size]):
        code = entry[0]
        if code not in _ALLOWED:
            return None  # a tag that might change how tifffile reads the file
        if code == _DESCRIPTION:
            descriptions.append(entry)
        elif code in entries:
            return None  # duplicated tag: tifffile uses the first, a mirror is not worth it
        else:
            entries[code] = entry
    if any(code not in entries for code in _NEEDED) or len(descriptions) > 2:
        return None

    values = {}
    for code, accepted in _SCALARS.items():
        entry = entries.get(code)
        if entry is None:
            continue
        if entry[2] != 1:
            return None  # one value expected; tifffile would take a tuple or only its first items
        v = _ints(r, entry, value_size, off_fmt)
        if v is None or accepted is not None and v[0] not in accepted:
            return None
        values[code] = v[0]
    dtype = _DTYPES.get((values.get(_SAMPLE_FORMAT, 1), values[_BITS]))
    if dtype is None:
        return None
    width, length = values[_WIDTH], values[_LENGTH]
    nbytes = width * length * dtype.itemsize
    if width < 1 or length < 1 or nbytes > r.size:
        return None
    rows = min(values.get(_ROWS_PER_STRIP, length), length)
    if rows < 1:
        return None
    n_strips = -(-length // rows)  # tifffile truncates longer offset/count lists to this
    oe, ce = entries[_STRIP_OFFSETS], entries[_STRIP_COUNTS]
    if oe[2] != n_strips or ce[2] != n_strips:
        return None
    offsets = _ints(r, oe, value_size, off_fmt)
    counts = _ints(r, ce, value_size, off_fmt)
    if offsets is None or counts is None:
        return None
    start = offsets[0]
    if start < 8:
        return None  # in the header; tifffile reads an offset of 0 as "where the file position is"
    if sum(counts) != nbytes or start % dtype.itemsize or start + nbytes > r.size:
        return None  # padded or short strips, unaligned or truncated data
    if n_strips > 1:  # the strips must follow each other without gaps (tifffile's is_contiguous)
        if 0 in counts:
            return None  # tifffile decodes strip by strip then, filling the empty ones
        if n_strips > 32:  # no overflow: each count <= nbytes <= size and start <= size
            o = np.array(offsets, dtype=np.uint64)
            if not (o[1:] == o[:-1] + np.array(counts[:-1], dtype=np.uint64)).all():
                return None
        elif any(offsets[k] != offsets[k - 1] + counts[k - 1] for k in range(1, n_strips)):
            return None

    if descriptions:
        texts = [_text(r, entry, value_size, off_fmt) for entry in descriptions]
        if None in texts or not _descriptions_ok(texts, (length, width)):
            return None
    if _SOFTWARE in entries:
        software = _text(r, entries[_SOFTWARE], value_size, off_fmt)
        if software is None or software.startswith(_SOFTWARE_PREFIXES):
            return None
    return dtype, (length, width), start


def map_simple_tiff(path: str | os.PathLike) -> np.ndarray | None:
    """A read-only view of a simple TIFF file's memory-mapped pixels, or None.

    "Simple" means: one page, one sample per pixel, no compression, no
    predictor, no tiles, normal fill order, native byte order, uint8 / uint16 /
    float32 / float64 samples stored as one contiguous, aligned block (one
    strip, or strips that follow each other without gaps), only common
    baseline tags, and no image description that tifffile reads as another
    shape or format. When the result is not None it equals
    ``tifffile.imread(path)``; other files, and files this parser cannot read,
    give None: read them with tifffile.

    The returned array keeps the mapping alive; it is unmapped when the array
    (and every view of it) is garbage-collected. Do not truncate or rewrite
    the file while the array is in use.

    Raises
    ------
    OSError
        If the file cannot be opened or read.
    """
    if os.fsdecode(path).lower().endswith(".ndpi"):
        return None  # tifffile reads classic TIFF named *.ndpi with 64-bit offsets
    with open(path, "rb", buffering=0) as f:  # unbuffered: a few small reads, then the mapping
        size = os.fstat(f.fileno()).st_size
        if size < 8:
            return None
        layout = _layout(_Reader(f, size))
        if layout is None:
            return None
        dtype, shape, start = layout
        try:
            mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:  # the file became empty since fstat
            return None
    count = shape[0] * shape[1]
    if start + count * dtype.itemsize > len(mapped):  # the file shrank since fstat
        mapped.close()
        return None
    return np.frombuffer(mapped, dtype=dtype, count=count, offset=start).reshape(shape)
