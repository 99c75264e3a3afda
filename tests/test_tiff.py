"""The fast TIFF mapper against tifffile: same pixels when it maps, None when it should not."""

import struct
import sys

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
