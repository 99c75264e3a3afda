import numpy as np
import pytest
import tifffile

from conftest import write_frames
from dwspipe.errors import InputError
from dwspipe.frames import BadFrameError, FrameSequence, natural_key, read_frame_times


def test_natural_sort(tmp_path, rng):
    frames = [np.full((8, 8), k, np.uint8) for k in range(12)]
    write_frames(tmp_path, frames)
    seq = FrameSequence(tmp_path)
    assert [p.name for p in seq.files][:3] == ["f0.tif", "f1.tif", "f2.tif"]
    assert [int(seq.read(k)[0, 0]) for k in range(12)] == list(range(12))
    assert sorted(["f10.tif", "f2.tif", "F1.tif"], key=natural_key) == ["F1.tif", "f2.tif", "f10.tif"]


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_dtypes_and_stack(tmp_path, rng, dtype):
    frames = [(rng.random((10, 12)) * 200).astype(dtype) for _ in range(3)]
    tifffile.imwrite(tmp_path / "stack.tif", np.stack(frames), photometric="minisblack")
    seq = FrameSequence(tmp_path / "stack.tif")
    assert len(seq) == 3 and seq.shape == (10, 12) and seq.dtype == dtype and seq.kind == "stack"
    for k in range(3):
        np.testing.assert_array_equal(seq.read(k), frames[k])


def test_png_and_glob_and_exclude(tmp_path, rng):
    frames = [(rng.random((10, 12)) * 60000).astype(np.uint16) for _ in range(3)]
    write_frames(tmp_path, frames, fmt="png")
    (tmp_path / "mask.png").write_bytes((tmp_path / "f0.png").read_bytes())
    seq = FrameSequence(str(tmp_path / "f*.png"))
    assert len(seq) == 3 and seq.dtype == np.uint16
    np.testing.assert_array_equal(seq.read(2), frames[2])
    seq2 = FrameSequence(tmp_path, exclude=[tmp_path / "mask.png"])
    assert len(seq2) == 3


def test_no_frames(tmp_path):
    with pytest.raises(InputError, match="no frames found"):
        FrameSequence(tmp_path)
    with pytest.raises(InputError, match="no frames found"):
        FrameSequence(str(tmp_path / "*.tif"))
    with pytest.raises(InputError, match="no such file"):
        FrameSequence(tmp_path / "missing")


def test_mismatched_frames(tmp_path):
    write_frames(tmp_path, [np.zeros((8, 8), np.uint8), np.zeros((8, 9), np.uint8), np.zeros((8, 8), np.uint16)])
    seq = FrameSequence(tmp_path)
    with pytest.raises(BadFrameError, match="f1.tif.*shape") as e:
        seq.read(1)
    assert e.value.index == 1
    with pytest.raises(BadFrameError, match="f2.tif.*dtype"):
        seq.read(2)


def test_rgb_and_truncated(tmp_path):
    tifffile.imwrite(tmp_path / "f0.tif", np.zeros((8, 8), np.uint8))
    tifffile.imwrite(tmp_path / "f1.tif", np.zeros((8, 8, 3), np.uint8), photometric="rgb")
    data = (tmp_path / "f0.tif").read_bytes()
    (tmp_path / "f2.tif").write_bytes(data[: len(data) // 2])
    seq = FrameSequence(tmp_path)
    with pytest.raises(BadFrameError, match="RGB"):
        seq.read(1)
    with pytest.raises(BadFrameError, match="f2.tif.*unreadable"):
        seq.read(2)


def test_pickle_stack(tmp_path, rng):
    import pickle

    tifffile.imwrite(tmp_path / "s.tif", (rng.random((3, 6, 6)) * 9).astype(np.uint8), photometric="minisblack")
    seq = FrameSequence(tmp_path / "s.tif")
    seq.read(1)
    seq2 = pickle.loads(pickle.dumps(seq))
    np.testing.assert_array_equal(seq2.read(2), seq.read(2))


def test_frame_times(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("t_s\n0\n9.5\n21\n")
    np.testing.assert_array_equal(read_frame_times(p, 3), [0, 9.5, 21])
    with pytest.raises(InputError, match="3 times for 4 frames"):
        read_frame_times(p, 4)
    p.write_text("t_s\n0\n5\n5\n")
    with pytest.raises(InputError, match="strictly increasing"):
        read_frame_times(p, 3)


@pytest.mark.parametrize("stack", [False, True])
def test_memmap_frames_equal_decoded_ones(tmp_path, rng, stack):
    frames = [(rng.random((40, 56)) * 60000).astype(np.uint16) for _ in range(4)]
    if stack:
        tifffile.imwrite(tmp_path / "s.tif", np.stack(frames), photometric="minisblack")
        src = tmp_path / "s.tif"
    else:
        write_frames(tmp_path, frames)
        src = tmp_path
    mm, cp = FrameSequence(src), FrameSequence(src, memmap=False)
    for k in range(4):
        a, b = mm.read(k), cp.read(k)
        assert type(a) is np.ndarray and type(b) is np.ndarray  # plain arrays, never subclasses
        np.testing.assert_array_equal(a, frames[k])
        np.testing.assert_array_equal(b, frames[k])
        assert not a.flags.writeable and b.flags.writeable  # a is a view of the mapped file


def test_memmap_falls_back_for_compressed_and_big_endian(tmp_path, rng):
    f = (rng.random((16, 16)) * 60000).astype(np.uint16)
    tifffile.imwrite(tmp_path / "z0.tif", f, compression="zlib")
    tifffile.imwrite(tmp_path / "z1.tif", f, byteorder=">")
    seq = FrameSequence(tmp_path)
    for k in range(2):
        img = seq.read(k)
        np.testing.assert_array_equal(img, f)
        assert img.flags.writeable


def test_prefault_returns_the_same_array(tmp_path, rng):
    from dwspipe.frames import prefault

    f = (rng.random((64, 4096)) * 60000).astype(np.uint16)
    write_frames(tmp_path, [f])
    img = FrameSequence(tmp_path).read(0)
    assert prefault(img) is img
    np.testing.assert_array_equal(img, f)
    own = np.ones((3, 3))
    assert prefault(own) is own


@pytest.mark.parametrize("n, step", [(1, 4096), (4095, 4096), (4097, 4096), (10000, 7)])
def test_touch_pages_kernel_against_numpy(rng, n, step):
    from dwspipe.kernels.pages import touch_pages

    flat = rng.integers(0, 256, n).astype(np.uint8)
    assert touch_pages(flat, step) == int(flat[::step].astype(np.int64).sum())


@pytest.mark.parametrize("first_compressed", [False, True])
def test_simple_mapper_is_skipped_after_a_first_frame_it_cannot_map(tmp_path, rng, monkeypatch, first_compressed):
    import dwspipe.frames as frames_mod

    f = (rng.random((16, 16)) * 60000).astype(np.uint16)
    tifffile.imwrite(tmp_path / "f0.tif", f, compression="zlib" if first_compressed else None)
    for k in (1, 2):
        tifffile.imwrite(tmp_path / f"f{k}.tif", f)
    calls = []
    real = frames_mod.map_simple_tiff
    monkeypatch.setattr(frames_mod, "map_simple_tiff", lambda p: calls.append(p) or real(p))
    seq = FrameSequence(tmp_path)
    for k in range(3):
        np.testing.assert_array_equal(seq.read(k), f)  # same frames either way
    assert len(calls) == (1 if first_compressed else 4)  # frame 0 read at construction, then 0, 1, 2
