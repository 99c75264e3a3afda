"""The fast TIFF mapper against tifffile: same pixels when it maps, None when it should not."""

import io
import os
import struct
import sys
import tempfile
import warnings

import numpy as np
import pytest
import tifffile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dwspipe._tiff import map_simple_tiff
from dwspipe.frames import FrameSequence

NATIVE = "<" if sys.byteorder == "little" else ">"
DTYPES = [np.uint8, np.uint16, np.float32, np.float64]


def _image(rng, shape, dtype):
    if np.dtype(dtype).kind == "f":
        return (rng.standard_normal(shape) * 1000).astype(dtype)
    return rng.integers(0, np.iinfo(dtype).max, shape, endpoint=True).astype(dtype)


def _mapped_equal(path, expected):
    img = map_simple_tiff(path)
    assert img is not None, "a simple file was not mapped"
    assert type(img) is np.ndarray and img.dtype == expected.dtype and img.shape == expected.shape
    assert not img.flags.writeable
    np.testing.assert_array_equal(img, expected)
    np.testing.assert_array_equal(img, tifffile.imread(path))


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("shape", [(1, 1), (3, 7), (37, 53), (256, 96)])
def test_maps_what_tifffile_writes(tmp_path, rng, dtype, shape):
    img = _image(rng, shape, dtype)
    path = tmp_path / "f.tif"
    tifffile.imwrite(path, img)
    _mapped_equal(path, img)


@pytest.mark.parametrize("kw", [
    {"rowsperstrip": 5},  # several contiguous strips
    {"bigtiff": True},
    {"bigtiff": True, "rowsperstrip": 3},
    {"description": "x" * 5000, "metadata": None},  # a long tag value stored outside the IFD
    {"imagej": True},
    {"resolution": (40.0, 40.0), "software": "camera v1"},
])
def test_maps_other_simple_layouts(tmp_path, rng, kw):
    img = _image(rng, (45, 31), np.uint16)
    path = tmp_path / "f.tif"
    tifffile.imwrite(path, img, **kw)
    _mapped_equal(path, img)


@pytest.mark.parametrize("case", ["zlib", "tiled", "foreign byte order", "two pages", "rgb", "int16",
                                  "uint32", "truncated", "not a tiff", "empty", "planar two samples"])
def test_declines_what_it_cannot_map(tmp_path, rng, case):
    path = tmp_path / "f.tif"
    img = _image(rng, (32, 48), np.uint16)
    if case == "zlib":
        tifffile.imwrite(path, img, compression="zlib")
    elif case == "tiled":
        tifffile.imwrite(path, img, tile=(16, 16))
    elif case == "foreign byte order":
        tifffile.imwrite(path, img, byteorder=">" if NATIVE == "<" else "<")
    elif case == "two pages":
        tifffile.imwrite(path, np.stack([img, img]), photometric="minisblack")
    elif case == "rgb":
        tifffile.imwrite(path, _image(rng, (32, 48, 3), np.uint8), photometric="rgb")
    elif case == "int16":
        tifffile.imwrite(path, img.astype(np.int16))
    elif case == "uint32":
        tifffile.imwrite(path, img.astype(np.uint32))
    elif case == "truncated":
        tifffile.imwrite(path, img)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) - 10])
    elif case == "not a tiff":
        path.write_bytes(rng.integers(0, 256, 3000).astype(np.uint8).tobytes())
    elif case == "empty":
        path.write_bytes(b"")
    elif case == "planar two samples":
        tifffile.imwrite(path, _image(rng, (2, 32, 48), np.uint16), planarconfig="separate",
                         photometric="minisblack", extrasamples=[0])
    assert map_simple_tiff(path) is None


def _handmade(img, *, strip_rows, reverse_strips=False, gap=0, ifd_at_end=True, extra=()):
    """A classic native-order TIFF whose strips and IFD we place ourselves."""
    bo = NATIVE
    dtype = img.dtype
    nrows = img.shape[0]
    strips = [img[r : r + strip_rows].tobytes() for r in range(0, nrows, strip_rows)]
    order = list(range(len(strips)))[::-1] if reverse_strips else list(range(len(strips)))
    data = bytearray()
    offsets = [0] * len(strips)
    base = 8 if ifd_at_end else 4096
    for k in order:
        offsets[k] = base + len(data)
        data += strips[k] + b"\0" * gap
    fmt = {np.dtype(np.uint8): (1, 8), np.dtype(np.uint16): (1, 16),
           np.dtype(np.float32): (3, 32), np.dtype(np.float64): (3, 64)}[dtype]
    ifd_off = base + len(data) if ifd_at_end else 8
    arrays = bytearray()
    n_tags = 9 + len(extra)
    arr_base = ifd_off + 2 + 12 * n_tags + 4

    def long_array(values):
        nonlocal arrays
        if len(values) == 1:
            return 1, struct.pack(bo + "I", values[0])
        where = arr_base + len(arrays)
        arrays += struct.pack(f"{bo}{len(values)}I", *values)
        return len(values), struct.pack(bo + "I", where)

    entries = []

    def tag(code, ftype, count, value):
        entries.append(struct.pack(bo + "HHI", code, ftype, count) + value)

    tag(256, 4, 1, struct.pack(bo + "I", img.shape[1]))
    tag(257, 4, 1, struct.pack(bo + "I", img.shape[0]))
    tag(258, 3, 1, struct.pack(bo + "HH", fmt[1], 0))
    tag(259, 3, 1, struct.pack(bo + "HH", 1, 0))
    tag(262, 3, 1, struct.pack(bo + "HH", 1, 0))
    count, value = long_array(offsets)
    tag(273, 4, count, value)
    tag(278, 4, 1, struct.pack(bo + "I", strip_rows))
    count, value = long_array([len(s) for s in strips])
    tag(279, 4, count, value)
    tag(339, 3, 1, struct.pack(bo + "HH", fmt[0], 0))
    for code, value in extra:  # SHORT tags; entries need not be sorted for this parser or tifffile
        tag(code, 3, 1, struct.pack(bo + "HH", value, 0))
    entries.sort(key=lambda e: struct.unpack(bo + "H", e[:2])[0])
    assert len(entries) == n_tags
    ifd = struct.pack(bo + "H", n_tags) + b"".join(entries) + struct.pack(bo + "I", 0) + bytes(arrays)
    head = (b"II" if bo == "<" else b"MM") + struct.pack(bo + "HI", 42, ifd_off)
    if ifd_at_end:
        return head + bytes(data) + ifd
    return (head + ifd).ljust(base, b"\0") + bytes(data)


@pytest.mark.parametrize("ifd_at_end", [True, False])
@pytest.mark.parametrize("strip_rows", [1, 7, 64])
def test_handmade_contiguous_strips_map(tmp_path, rng, ifd_at_end, strip_rows):
    img = _image(rng, (50, 40), np.uint16)
    path = tmp_path / "h.tif"
    path.write_bytes(_handmade(img, strip_rows=strip_rows, ifd_at_end=ifd_at_end))
    np.testing.assert_array_equal(tifffile.imread(path), img)  # the handmade file is valid TIFF
    _mapped_equal(path, img)


@pytest.mark.parametrize("kw", [{"reverse_strips": True}, {"gap": 2}])
def test_handmade_scattered_strips_are_decoded_not_mapped(tmp_path, rng, kw):
    img = _image(rng, (50, 40), np.uint16)
    path = tmp_path / "h.tif"
    path.write_bytes(_handmade(img, strip_rows=8, **kw))
    assert map_simple_tiff(path) is None
    np.testing.assert_array_equal(FrameSequence(path).read(0), img)  # tifffile decodes it


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ny=st.integers(1, 70), nx=st.integers(1, 70), dtype=st.sampled_from(DTYPES),
       rows=st.integers(1, 80), bigtiff=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_property_mapping_equals_tifffile(tmp_path_factory, ny, nx, dtype, rows, bigtiff, seed):
    img = _image(np.random.default_rng(seed), (ny, nx), dtype)
    path = tmp_path_factory.mktemp("p") / "f.tif"
    tifffile.imwrite(path, img, rowsperstrip=rows, bigtiff=bigtiff)
    _mapped_equal(path, img)


def test_sequence_uses_the_mapper_and_keeps_checks(tmp_path, rng):
    img = _image(rng, (20, 30), np.uint16)
    tifffile.imwrite(tmp_path / "f0.tif", img)
    tifffile.imwrite(tmp_path / "f1.tif", img.astype(np.uint8))
    seq = FrameSequence(tmp_path)
    assert seq.mapped
    first = seq.read(0)
    np.testing.assert_array_equal(first, img)
    del seq  # the array keeps its mapping alive
    np.testing.assert_array_equal(first, img)
    with pytest.raises(Exception, match="f1.tif.*dtype"):
        FrameSequence(tmp_path).read(1)


@pytest.mark.parametrize("code, value", [(317, 2), (266, 2), (277, 2)])  # predictor, fill order, samples
def test_handmade_unusual_tags_are_left_to_tifffile(tmp_path, rng, code, value):
    img = _image(rng, (16, 24), np.uint16)
    path = tmp_path / "h.tif"
    path.write_bytes(_handmade(img, strip_rows=16, extra=[(code, value)]))
    assert map_simple_tiff(path) is None
    path.write_bytes(_handmade(img, strip_rows=16, extra=[(code, 1)]))  # the same tag at 1 is harmless
    _mapped_equal(path, img)


# ---------------------------------------------------------------------------------------------
# The contract, for any file: map_simple_tiff returns None or exactly tifffile.imread's array,
# and raises nothing but OSError (for a file it cannot open or read).

FOREIGN = ">" if NATIVE == "<" else "<"


def _imread(path):
    """tifffile.imread's array, or the exception it raises."""
    try:
        with warnings.catch_warnings():  # tifffile may warn while reading a corrupt file
            warnings.simplefilter("ignore")
            return tifffile.imread(path)
    except Exception as exc:  # noqa: BLE001 - corrupt files raise many types
        return exc


def _assert_contract(path, note=""):
    """Check the contract on one file; return the mapped array or None.

    tifffile is asked only about mapped files: on some corrupt files it tries to decode an
    enormous image (an ImageLength of 2**32), whereas a mapped image fits in the file."""
    img = map_simple_tiff(path)  # any exception fails the test
    if img is None:
        return None
    expected = _imread(path)
    data = img.tobytes()  # reads every byte: a mapping beyond the end of the file would crash here
    assert not isinstance(expected, Exception), f"{note}: mapped a file tifffile cannot read ({expected!r})"
    assert type(img) is np.ndarray and not img.flags.writeable, note
    assert (img.dtype, img.shape) == (expected.dtype, expected.shape), note
    assert data == np.ascontiguousarray(expected).tobytes(), f"{note}: different pixels"
    return img


# --- a corpus written by tifffile ----------------------------------------------------------------

CORPUS_DTYPES = [bool, np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32, np.int64,
                 np.float16, np.float32, np.float64, np.complex64]
CORPUS_SHAPES = [(1, 1), (1, 23), (23, 1), (29, 34)]
MAPPABLE = {np.dtype(d) for d in DTYPES}


def _any_image(rng, shape, dtype):
    dtype = np.dtype(dtype)
    if dtype.kind == "b":
        return rng.integers(0, 2, shape).astype(bool)
    if dtype.kind == "c":
        return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)).astype(dtype)
    return _image(rng, shape, dtype)


def _palette(img):
    return np.zeros((3, 2 ** (8 * img.dtype.itemsize)), np.uint16)


# (name, how the 2-D image becomes the written data, TiffWriter.write keywords, TiffWriter keywords,
#  True if the native-order uint8/uint16/float32/float64 files must be mapped, False if no file
#  may be, None to check only the contract)
CORPUS = [
    ("plain", None, {}, {}, True),
    ("rowsperstrip=1", None, {"rowsperstrip": 1}, {}, True),
    ("rowsperstrip=7", None, {"rowsperstrip": 7}, {}, True),
    ("bigtiff", None, {}, {"bigtiff": True}, True),
    ("bigtiff rowsperstrip=3", None, {"rowsperstrip": 3}, {"bigtiff": True}, True),
    ("native byteorder", None, {}, {"byteorder": NATIVE}, True),
    ("foreign byteorder", None, {}, {"byteorder": FOREIGN}, False),
    ("foreign byteorder bigtiff", None, {}, {"byteorder": FOREIGN, "bigtiff": True}, False),
    ("minisblack", None, {"photometric": "minisblack"}, {}, True),
    ("miniswhite", None, {"photometric": "miniswhite"}, {}, True),
    ("palette", None, {"photometric": "palette", "colormap": _palette}, {}, True),
    ("metadata None", None, {"metadata": None}, {}, True),
    ("description", None, {"description": "camera frame 17"}, {}, True),  # two ImageDescription tags
    ("long description", None, {"description": "x" * 5000, "metadata": None}, {}, True),
    ("metadata axes", None, {"metadata": {"axes": "YX", "exposure": 0.01}}, {}, True),
    ("resolution software datetime", None,
     {"resolution": (40.0, 40.0), "resolutionunit": "CENTIMETER", "software": "camera v1", "datetime": True},
     {}, True),
    ("align 64", None, {"align": 64}, {}, True),
    ("imagej", None, {}, {"imagej": True}, True),
    ("imagej metadata", None, {"resolution": (2.0, 2.0), "metadata": {"spacing": 1.5, "unit": "um",
                                                                       "Ranges": (0.0, 1.0)}},
     {"imagej": True}, True),
    ("ome", None, {}, {"ome": True}, False),
    ("ome bigtiff", None, {}, {"ome": True, "bigtiff": True}, False),
    ("shaped 1xYxX", lambda a: a[None], {}, {}, False),
    ("shaped YxXx1", lambda a: a[..., None], {"photometric": "minisblack"}, {}, False),
    ("zlib", None, {"compression": "zlib"}, {}, False),
    ("zlib predictor", None, {"compression": "zlib", "predictor": True}, {}, False),
    ("tile 16", None, {"tile": (16, 16)}, {}, False),
    ("subfiletype reduced", None, {"subfiletype": 1}, {}, False),
    ("subifds", "subifds", {}, {}, False),
    ("2 pages", lambda a: np.stack([a, a]), {"photometric": "minisblack"}, {}, False),
    ("3 pages", lambda a: np.stack([a, a, a]), {"photometric": "minisblack"}, {}, False),
    ("3 pages bigtiff", lambda a: np.stack([a, a, a]), {"photometric": "minisblack"}, {"bigtiff": True}, False),
    ("2 pages imagej", lambda a: np.stack([a, a]), {}, {"imagej": True}, None),  # (2, 1, 1): one 2x1 page
    ("2 pages ome", lambda a: np.stack([a, a]), {}, {"ome": True}, False),
    ("contiguous series", "contiguous", {}, {}, False),
    ("truncate", lambda a: np.stack([a, a]), {"truncate": True, "photometric": "minisblack"}, {}, False),
    ("rgb contig", lambda a: np.stack([a] * 3, -1), {"photometric": "rgb"}, {}, False),
    ("rgb separate", lambda a: np.stack([a] * 3), {"photometric": "rgb", "planarconfig": "separate"}, {}, False),
    ("rgba extrasamples", lambda a: np.stack([a] * 4, -1), {"photometric": "rgb", "extrasamples": ["unassalpha"]},
     {}, False),
    ("2 samples extrasamples", lambda a: np.stack([a] * 2, -1),
     {"photometric": "minisblack", "planarconfig": "contig", "extrasamples": ["unspecified"]}, {}, False),
    ("planar 2 samples", lambda a: np.stack([a] * 2),
     {"photometric": "minisblack", "planarconfig": "separate", "extrasamples": ["unspecified"]}, {}, False),
    ("iccprofile", None, {"iccprofile": b"\0" * 64}, {}, False),
    ("STK UIC1 tag", None, {"extratags": [(33628, 4, 2, (1, 0), True)]}, {}, False),
    ("Micro-Manager tag", None, {"extratags": [(51123, 2, 0, '{"Summary": {}}', True)]}, {}, False),
    ("private ASCII tag", None, {"extratags": [(65000, 2, 0, "hello", True)]}, {}, False),
]


def _write_corpus_file(path, recipe, img):
    _, make, kw, writer_kw, _ = recipe
    kw = {k: (v(img) if callable(v) else v) for k, v in kw.items()}
    with warnings.catch_warnings():  # tifffile warns on some option combinations
        warnings.simplefilter("ignore")
        with tifffile.TiffWriter(path, **writer_kw) as tif:
            if make == "subifds":
                tif.write(img, subifds=1, **kw)
                tif.write(img[::2, ::2], subfiletype=1, **kw)
            elif make == "contiguous":
                tif.write(img, contiguous=True, **kw)
                tif.write(img, contiguous=True, **kw)
            else:
                tif.write(img if make is None else make(img), **kw)


@pytest.mark.parametrize("recipe", CORPUS, ids=[r[0] for r in CORPUS])
def test_corpus_mapped_or_declined(tmp_path, rng, recipe):
    name, *_, must_map = recipe
    written = mapped = 0
    for dtype in CORPUS_DTYPES:
        for shape in CORPUS_SHAPES:
            img = _any_image(rng, shape, dtype)
            path = tmp_path / f"{np.dtype(dtype).name}_{shape[0]}x{shape[1]}.tif"
            try:
                _write_corpus_file(path, recipe, img)
            except Exception:  # noqa: BLE001 - tifffile refuses some combinations (ImageJ float64, ...)
                continue
            written += 1
            got = _assert_contract(path, f"{name} {np.dtype(dtype)} {shape}")
            mapped += got is not None
            if must_map and np.dtype(dtype) in MAPPABLE:
                assert got is not None, f"{name} {np.dtype(dtype)} {shape}: a simple file was not mapped"
            if must_map is False:
                assert got is None, f"{name} {np.dtype(dtype)} {shape}: expected tifffile to read this"
    assert written >= len(CORPUS_SHAPES) * (2 if must_map else 1)


# --- hand-made files, one tag at a time --------------------------------------------------------------

_FMT = {1: "B", 2: "s", 3: "H", 4: "I", 7: "B", 16: "Q"}


def _build_tiff(pixels, tags, *, big=False, data_first=True, next_ifd=0):
    """A native-order TIFF with one IFD: the pixel bytes, then the IFD and its values (or the
    other way round). ``tags``: (code, field type, values) with values a tuple of ints, bytes
    (ASCII / UNDEFINED) or "OFFSETS" / "COUNTS" (one strip holding all the pixels)."""
    bo = NATIVE
    head_size, entry_size, value_size = (16, 20, 8) if big else (8, 12, 4)
    count_fmt, off_fmt = ("Q", "Q") if big else ("H", "I")
    encoded = []
    for code, ftype, values in tags:
        if isinstance(values, str):
            encoded.append(None)
        elif isinstance(values, bytes):
            encoded.append((values, len(values)))
        else:
            encoded.append((struct.pack(f"{bo}{len(values)}{_FMT[ftype]}", *values), len(values)))
    ifd_size = struct.calcsize(count_fmt) + len(tags) * entry_size + value_size
    extra_size = sum(len(e[0]) + len(e[0]) % 2 for e in encoded if e is not None and len(e[0]) > value_size)
    if data_first:
        data_off = head_size
        ifd_off = head_size + len(pixels) + len(pixels) % 2
    else:
        ifd_off = head_size
        data_off = ifd_off + ifd_size + extra_size
        data_off += -data_off % 8
    entries, extra = [], bytearray()
    for (code, ftype, values), enc in zip(tags, encoded):
        if isinstance(values, str):
            raw = struct.pack(bo + _FMT[ftype], data_off if values == "OFFSETS" else len(pixels))
            count = 1
        else:
            raw, count = enc
        if len(raw) > value_size:
            field = struct.pack(bo + off_fmt, ifd_off + ifd_size + len(extra))
            extra += raw + b"\0" * (len(raw) % 2)
        else:
            field = raw.ljust(value_size, b"\0")
        entries.append(struct.pack(bo + ("HHQ" if big else "HHI"), code, ftype, count) + field)
    ifd = struct.pack(bo + count_fmt, len(tags)) + b"".join(entries) + struct.pack(bo + off_fmt, next_ifd)
    mark = b"II" if bo == "<" else b"MM"
    head = mark + (struct.pack(bo + "HHHQ", 43, 8, 0, ifd_off) if big else struct.pack(bo + "HI", 42, ifd_off))
    if data_first:
        return (head + pixels).ljust(ifd_off, b"\0") + ifd + bytes(extra)
    return (head + ifd + bytes(extra)).ljust(data_off, b"\0") + pixels


def _plain_tags(img, *, override=None, drop=(), extra=()):
    """The tags of a plain one-strip file of ``img``; ``override`` replaces (type, values) by code."""
    fmt = {"u": 1, "i": 2, "f": 3}[img.dtype.kind]
    tags = {256: (4, (img.shape[1],)), 257: (4, (img.shape[0],)), 258: (3, (8 * img.dtype.itemsize,)),
            259: (3, (1,)), 262: (3, (1,)), 273: (4, "OFFSETS"), 277: (3, (1,)), 278: (4, (img.shape[0],)),
            279: (4, "COUNTS"), 339: (3, (fmt,))}
    tags.update(override or {})
    for code in drop:
        del tags[code]
    return [(code, t, v) for code, (t, v) in sorted(tags.items())] + list(extra)


def _desc(text):
    return [(270, 2, text.encode() + b"\0")]


IMG = np.arange(30, dtype=np.uint16).reshape(6, 5) * 2021
TWO = np.stack([IMG, IMG + 1])
# (name, pixels, tags, whether the mapper must map it). Every case that must not be mapped was
# mapped by an earlier version of the parser, into an array tifffile does not return (or from a
# file tifffile refuses to read); the comments say what tifffile does.
HANDMADE = [
    ("plain", IMG, _plain_tags(IMG), True),
    ("no photometric", IMG, _plain_tags(IMG, drop=[262]), True),
    ("no sample format", IMG, _plain_tags(IMG, drop=[339]), True),
    ("photometric miniswhite", IMG, _plain_tags(IMG, override={262: (3, (0,))}), True),
    ("photometric palette", IMG, _plain_tags(IMG, override={262: (3, (3,))}), True),
    ("orientation 3 (not applied by tifffile)", IMG, _plain_tags(IMG, extra=[(274, 3, (3,))]), True),
    ("shaped description", IMG, _plain_tags(IMG, extra=_desc('{"shape": [6, 5]}')), True),
    ("two descriptions", IMG, _plain_tags(IMG, extra=_desc("hello") + _desc('{"shape": [6, 5]}')), True),
    ("imagej one image", IMG, _plain_tags(IMG, extra=_desc("ImageJ=1.11a\nimages=1\nslices=1\n")), True),
    ("LONG8 width in classic TIFF", IMG, _plain_tags(IMG, override={256: (16, (5,))}), True),
    # tifffile raises: YCbCr is read as chroma subsampled
    ("photometric YCbCr", IMG, _plain_tags(IMG, override={262: (3, (6,))}), False),
    ("YCbCrSubSampling tag", IMG, _plain_tags(IMG, extra=[(530, 3, (2, 2))]), False),
    ("photometric RGB, 1 sample", IMG, _plain_tags(IMG, override={262: (3, (2,))}), False),  # page (6, 5, 1)
    # tifffile uses the first of duplicated tags: an image 4 pixels wide
    ("duplicated ImageWidth", IMG, sorted(_plain_tags(IMG) + [(256, 4, (4,))], key=lambda t: (t[0], t[2] != (4,))),
     False),
    # tifffile reads TileOffsets in preference to StripOffsets, with or without TileWidth
    ("TileOffsets without TileWidth", IMG, _plain_tags(IMG, extra=[(324, 4, (8 + 2,)), (325, 4, (60,))]), False),
    ("ImageWidth with 2 values", IMG, _plain_tags(IMG, override={256: (4, (5, 9))}), False),  # tifffile raises
    ("RowsPerStrip 0", IMG, _plain_tags(IMG, override={278: (4, (0,))}), False),
    ("RowsPerStrip 2, one strip listed", IMG, _plain_tags(IMG, override={278: (4, (2,))}), False),
    ("empty middle strip", IMG, _plain_tags(IMG, override={278: (4, (3,)), 273: (4, (8, 8)), 279: (4, (0, 60))}),
     False),  # tifffile decodes strip by strip: rows 0-2 zero
    ("shaped [1, 6, 5]", IMG, _plain_tags(IMG, extra=_desc('{"shape": [1, 6, 5]}')), False),  # (1, 6, 5)
    ("shaped [6, 5, 1]", IMG, _plain_tags(IMG, extra=_desc('{"shape": [6, 5, 1]}')), False),  # (6, 5, 1)
    ("shaped in 2nd description", IMG, _plain_tags(IMG, extra=_desc("x") + _desc('{"shape": [1, 6, 5]}')), False),
    ("shaped bad JSON", IMG, _plain_tags(IMG, extra=_desc('{"shape": [6, 5}')), False),  # tifffile raises
    ("shaped float shape", IMG, _plain_tags(IMG, extra=_desc('{"shape": [6.0, 5]}')), False),  # tifffile raises
    ("shaped deep JSON", IMG, _plain_tags(IMG, extra=_desc('{"shape":' + "[" * 100000)), False),
    # one IFD, two images stored contiguously: tifffile returns both (truncated shaped / ImageJ files)
    ("shaped [2, 6, 5], one IFD", TWO, _plain_tags(IMG, override={279: (4, (60,))},
                                                   extra=_desc('{"shape": [2, 6, 5]}')), False),
    ("imagej frames=2, one IFD", TWO, _plain_tags(IMG, override={279: (4, (60,))},
                                                  extra=_desc("ImageJ=1.11a\nimages=2\nframes=2\n")), False),
    ("OME-XML", IMG, _plain_tags(IMG, extra=_desc('<?xml version="1.0"?><OME></OME>')), False),
    ("ScanImage description", IMG, _plain_tags(IMG, extra=_desc("state.configPath='x'")), False),
    ("ScanImage software", IMG, _plain_tags(IMG, extra=[(305, 2, b"SI.LINUX\0")]), False),
    ("STK UIC2 tag", TWO, _plain_tags(IMG, override={279: (4, (60,))}, extra=[(33629, 4, (0,) * 12)]), False),
    ("NIH image header tag", IMG, _plain_tags(IMG, extra=[(43314, 7, b"\0" * 256)]), False),
    ("BitsPerSample 12", IMG, _plain_tags(IMG, override={258: (3, (12,))}), False),
    ("BitsPerSample 24", IMG, _plain_tags(IMG, override={258: (3, (24,))}), False),
    ("BitsPerSample [16, 16]", IMG, _plain_tags(IMG, override={258: (3, (16, 16))}), False),
    ("SampleFormat [1, 1]", IMG, _plain_tags(IMG, override={339: (3, (1, 1))}), False),
    ("LSM info tag", IMG, _plain_tags(IMG, extra=[(34412, 7, b"\0" * 64)]), False),
    ("ImageWidth as BYTE", IMG, _plain_tags(IMG, override={256: (1, (5,))}), False),  # tifffile: bytes, raises
    # found by the fuzz test: tifffile reads an offset of 0 from the current file position
    ("StripOffsets 0", IMG, _plain_tags(IMG, override={273: (4, (0,))}), False),
]


@pytest.mark.parametrize("name, pixels, tags, must_map", HANDMADE, ids=[c[0] for c in HANDMADE])
@pytest.mark.parametrize("big", [False, True])
def test_handmade_tags(tmp_path, name, pixels, tags, must_map, big):
    path = tmp_path / "h.tif"
    path.write_bytes(_build_tiff(pixels.tobytes(), tags, big=big))
    got = _assert_contract(path, name)
    assert (got is not None) == must_map, f"{name}: tifffile gives {_imread(path)!r:.80}"


def test_handmade_ndpi_name_is_left_to_tifffile(tmp_path):
    data = _build_tiff(IMG.tobytes(), _plain_tags(IMG))
    (tmp_path / "h.tif").write_bytes(data)
    _mapped_equal(tmp_path / "h.tif", IMG)
    (tmp_path / "h.ndpi").write_bytes(data)  # tifffile reads *.ndpi with 64-bit offsets
    assert _assert_contract(tmp_path / "h.ndpi") is None


def test_handmade_ifd_offset_zero_is_no_page(tmp_path):
    data = bytearray(_build_tiff(IMG.tobytes(), _plain_tags(IMG)))
    data[4:8] = b"\0\0\0\0"  # tifffile: no pages; read from offset 0, the IFD would hold 0x4949 tags
    (tmp_path / "h.tif").write_bytes(bytes(data) + b"\0" * 300000)
    assert _assert_contract(tmp_path / "h.tif") is None


def test_handmade_value_offset_below_8_is_invalid(tmp_path):
    tags = _plain_tags(IMG, override={279: (16, (60,))})  # LONG8 in classic TIFF: stored out of line
    data = bytearray(_build_tiff(IMG.tobytes(), tags))
    path = tmp_path / "h.tif"
    path.write_bytes(bytes(data))
    _mapped_equal(path, IMG)
    ifd = struct.unpack(NATIVE + "I", data[4:8])[0]
    k = [t[0] for t in tags].index(279)
    data[ifd + 2 + 12 * k + 8 : ifd + 2 + 12 * k + 12] = struct.pack(NATIVE + "I", 0)  # tifffile drops the tag
    path.write_bytes(bytes(data))
    assert _assert_contract(path) is None


def test_not_found_raises_oserror(tmp_path):
    with pytest.raises(OSError):
        map_simple_tiff(tmp_path / "missing.tif")
    with pytest.raises(OSError):
        map_simple_tiff(tmp_path)  # a directory


# --- fuzzing: corrupted simple files -----------------------------------------------------------------


def _fuzz_bases():
    """Valid simple files (bytes) with the byte ranges of their IFD and out-of-line tag values."""
    rng = np.random.default_rng(7)
    bases = []
    for k, (shape, dtype, kw, writer_kw) in enumerate([
        ((1, 1), np.uint8, {}, {}),
        ((3, 5), np.uint16, {}, {}),
        ((16, 16), np.float32, {"rowsperstrip": 4}, {}),
        ((40, 33), np.uint16, {"description": "frame"}, {}),
        ((7, 9), np.float64, {"metadata": None}, {}),
        ((3, 5), np.uint16, {}, {"bigtiff": True}),
        ((20, 12), np.uint8, {"rowsperstrip": 3}, {"bigtiff": True}),
        ((9, 31), np.uint16, {}, {"imagej": True}),
    ]):
        img = _image(rng, shape, dtype)
        buf = io.BytesIO()
        tifffile.imwrite(buf, img, **kw, **writer_kw)
        bases.append(buf.getvalue())
    bases.append(_handmade(_image(rng, (12, 10), np.uint16), strip_rows=5, ifd_at_end=False))
    bases.append(_handmade(_image(rng, (12, 10), np.float32), strip_rows=4, ifd_at_end=True))
    out = []
    for data in bases:
        with tifffile.TiffFile(io.BytesIO(data)) as tif:
            page = tif.pages[0]
            ifd_end = page.offset + tif.tiff.tagnosize + len(page.tags) * tif.tiff.tagsize + tif.tiff.offsetsize
            regions = [(0, min(512, len(data))), (page.offset, ifd_end)]
            regions += [(t.valueoffset, t.valueoffset + t.valuebytecount) for t in page.tags
                        if t.valuebytecount > tif.tiff.tagoffsetthreshold]
            entries = (page.offset + tif.tiff.tagnosize, len(page.tags), tif.tiff.tagsize)
        assert _map_bytes(data) is not None  # each base is mapped
        out.append((data, regions, entries))
    return out


def _map_bytes(data):
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "f.tif")
        with open(path, "wb") as f:
            f.write(data)
        img = map_simple_tiff(path)
        return None if img is None else img.copy()


_BASES = []

_INTERESTING = [0, 1, 2, 3, 4, 7, 8, 15, 16, 42, 43, 255, 256, 257, 258, 259, 262, 270, 273, 277, 278, 279,
                305, 322, 324, 330, 339, 4096, 4097, 2**15, 2**16 - 1, 2**16, 2**31 - 1, 2**31, 2**32 - 1,
                2**32, 2**63, 2**64 - 1]

_mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 2**20), st.integers(0, 7)),
    st.tuples(st.just("byte"), st.integers(0, 2**20), st.integers(0, 255)),
    st.tuples(st.just("field"), st.integers(0, 63), st.sampled_from(["code", "type", "count", "value"]),
              st.one_of(st.sampled_from(_INTERESTING), st.integers(0, 2**64 - 1))),
    st.tuples(st.just("truncate"), st.integers(0, 2**20)),
    st.tuples(st.just("append"), st.binary(min_size=1, max_size=64)),
)


def _mutate(data, regions, entries, mutation):
    data = bytearray(data)
    kind = mutation[0]
    if kind in ("flip", "byte"):
        sizes = [b - a for a, b in regions]
        pos = mutation[1] % sum(sizes)
        for (a, b), n in zip(regions, sizes):
            if pos < n:
                pos += a
                break
            pos -= n
        if pos >= len(data):  # truncated by an earlier mutation
            pass
        elif kind == "flip":
            data[pos] ^= 1 << mutation[2]
        else:
            data[pos] = mutation[2]
    elif kind == "field":
        first, n_tags, tagsize = entries
        start = first + (mutation[1] % n_tags) * tagsize
        big = tagsize == 20
        where = {"code": (0, "H"), "type": (2, "H"), "count": (4, "Q" if big else "I"),
                 "value": (12 if big else 8, "Q" if big else "I")}[mutation[2]]
        off, fmt = where
        value = mutation[3] % (1 << (8 * struct.calcsize(fmt)))
        if start + off + struct.calcsize(fmt) <= len(data):
            struct.pack_into(NATIVE + fmt, data, start + off, value)
    elif kind == "truncate":
        del data[mutation[1] % (len(data) + 1) :]
    else:
        data += mutation[1]
    return bytes(data)


@settings(max_examples=250, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(base=st.integers(0, 9), mutations=st.lists(_mutation, min_size=1, max_size=4))
def test_fuzz_corrupted_files(tmp_path, base, mutations):
    """Flipped and overwritten bytes (header, IFD, tag values), rewritten IFD fields, truncations
    and appended junk. A mapped file must be one tifffile reads, into the same array: mapping a
    file tifffile calls corrupt would accept it silently."""
    if not _BASES:
        _BASES.extend(_fuzz_bases())
    data, regions, entries = _BASES[base]
    for mutation in mutations:
        data = _mutate(data, regions, entries, mutation)
    path = tmp_path / "fuzz.tif"
    path.write_bytes(data)
    _assert_contract(path, f"mutations {mutations}")


def _descriptions(shape):
    y, x = shape
    return [
        f'{{"shape": [{y}, {x}]}}', f'{{"shape": [1, {y}, {x}]}}', f'{{"shape": [2, {y}, {x}]}}',
        f'{{"shape": [{y}, {x}, 1]}}', f'{{"shape": [{x}, {y}]}}', f'{{"shape": [{y * x}]}}',
        f'{{"shape": [{y}, {x}], "axes": "YX"}}', f'{{"shape": [{y}, {x}], "axes": "ZYX"}}',
        f'{{"shape": [{y}, {x}], "axes": 5}}', f'{{"shape": [{y}, {x}], "truncated": true}}',
        f'{{"shape": [{y}, {x}], "name": "a"}}', f'{{"shape": [{y}.0, {x}]}}', f'{{"shape": [{y}, {x}]',
        f'{{"shape": [{y}, {x}], "mibi.x": 1}}', f"shape=({y}, {x})", '["shape": 1]', '{"axes": "YX"}',
        "ImageJ=1.11a\n", "ImageJ=1.11a\nimages=1\nhyperstack=true\n", "ImageJ=1.11a\nimages=2\n",
        "ImageJ=1.11a\nimages=2\nframes=2\n", "ImageJ=1.11a\nslices=2\nchannels=1\n", "SCIFIO=0.1\nimages=1\n",
        '<?xml version="1.0"?><OME></OME>', "state.x=1", "Aperio Image", "hello", "", " ", "\xe9t\xe9",
    ]


_TAG_POOL = [254, 255, 256, 257, 258, 259, 262, 266, 270, 273, 274, 277, 278, 279, 282, 284, 305, 317, 320,
             322, 324, 330, 338, 339, 530, 32997, 33628, 34412, 50839, 65000]
_VALUES = [0, 1, 2, 3, 4, 5, 6, 8, 16, 32, 64, 2**16 - 1, 2**32 - 1]


@st.composite
def _random_ifd(draw):
    """A plain simple file, then a few random tag edits (type, count, value, new or duplicated tags)."""
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    shape = (draw(st.integers(1, 9)), draw(st.integers(1, 9)))
    img = _image(np.random.default_rng(draw(st.integers(0, 2**16))), shape, dtype)
    tags = _plain_tags(img)
    for _ in range(draw(st.integers(0, 4))):
        what = draw(st.sampled_from(["value", "type", "count", "drop", "add", "text", "duplicate"]))
        k = draw(st.integers(0, len(tags) - 1)) if tags else 0
        if what == "add":
            code = draw(st.sampled_from(_TAG_POOL))
            tags.append((code, draw(st.sampled_from([3, 4, 16])), (draw(st.sampled_from(_VALUES)),)))
        elif what == "text":
            code = draw(st.sampled_from([270, 270, 305]))
            text = draw(st.sampled_from(_descriptions(shape) + ["SI.LINUX", "camera"]))
            tags.append((code, 2, text.encode("utf-8") + b"\0"))
        elif not tags:
            continue
        elif what == "duplicate":
            tags.insert(k, tags[k])
        elif what == "drop":
            del tags[k]
        elif isinstance(tags[k][2], str) or tags[k][1] == 2:
            continue
        elif what == "value":
            values = tags[k][2]
            tags[k] = (tags[k][0], tags[k][1], (draw(st.sampled_from(_VALUES)),) + values[1:])
        elif what == "type":
            tags[k] = (tags[k][0], draw(st.sampled_from([1, 3, 4, 16])), tags[k][2])
        else:
            tags[k] = (tags[k][0], tags[k][1], tags[k][2] * draw(st.integers(2, 3)))
    pixels = img.tobytes() * draw(st.sampled_from([1, 1, 2]))
    def fit(t, v):  # values reduced to what the field type holds
        return v if isinstance(v, (str, bytes)) else tuple(x % (1 << (8 * struct.calcsize(_FMT[t]))) for x in v)

    tags = [(c, t, fit(t, v)) for c, t, v in tags]
    return _build_tiff(pixels, tags, big=draw(st.booleans()), data_first=draw(st.booleans()))


@settings(max_examples=200, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=_random_ifd())
def test_fuzz_random_tags(tmp_path, data):
    """Well-formed IFDs with random tag edits: the parser's rules against tifffile's."""
    path = tmp_path / "fuzz.tif"
    path.write_bytes(data)
    _assert_contract(path)
