"""Chunked, prefetched, checkpointed and resumable processing; bad frames; process-many."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tifffile
from hypothesis import given, settings
from hypothesis import strategies as st

import dwspipe
from conftest import speckle_frames, write_frames
from dwspipe.checkpoint import Checkpoint, sidecar_path
from dwspipe.cli import main
from dwspipe.errors import DwspipeWarning, InputError
from dwspipe.frames import BadFrameError
from dwspipe.pipeline import (
    chunk_ranges,
    merge_results,
    output_paths,
    prepare,
    process_chunk,
    process_to_files,
)

SCENE = """
[camera]
pixel_size_um = 100.0
frame_interval_s = 10.0
[cell]
center_px = [0.0, 0.0]
[analysis]
box_px = 8
threshold = 0.5
"""


def make_sequence(folder, rng, n=23, shape=(48, 64), every=2):
    """Frames with a decorrelated patch at every ``every``-th frame (spots in many pairs)."""
    hot = {k: [(slice(8 * (k % 5), 8 * (k % 5) + 16), slice(4 * (k % 7), 4 * (k % 7) + 16))] for k in range(1, n, every)}
    paths = write_frames(folder, speckle_frames(rng, n, shape, hot=hot))
    (folder / "scene.toml").write_text(SCENE)
    return paths


@pytest.fixture
def seqdir(tmp_path, rng):
    make_sequence(tmp_path / "frames", rng)
    return tmp_path / "frames"


def assert_tables_equal(a, b):
    for x, y in zip(a, b, strict=True):
        pd.testing.assert_frame_equal(x.reset_index(drop=True), y.reset_index(drop=True))


def read_tables(out):
    p = output_paths(out)
    return pd.read_parquet(p["spots"]), pd.read_parquet(p["pairs"])


# --- chunks ------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 200), p=st.integers(1, 250))
def test_chunks_cover_every_pair_once_overlapping_by_one_frame(n, p):
    chunks = chunk_ranges(n, p)
    pairs = [k for a, b in chunks for k in range(a + 1, b)]
    assert pairs == list(range(1, n))
    assert chunks[0][0] == 0 and chunks[-1][1] == n
    for (a0, b0), (a1, b1) in zip(chunks, chunks[1:]):
        assert a1 == b0 - 1 and b0 - a0 == p + 1
    assert all(1 <= b - a - 1 <= p for a, b in chunks)


def test_chunk_ranges_examples_and_bad_input():
    assert chunk_ranges(8, 3) == [(0, 4), (3, 7), (6, 8)]
    assert chunk_ranges(5) == [(0, 5)]
    with pytest.raises(InputError, match="chunk_pairs"):
        chunk_ranges(5, 0)


@pytest.mark.parametrize("chunk_pairs", [1, 2, 5, 7, 21, 22, 1000])
def test_chunked_equals_serial(seqdir, chunk_pairs):
    serial = dwspipe.process(seqdir)
    assert len(serial[0]) > 5  # the sequence has spots in many pairs
    chunked = dwspipe.process(seqdir, chunk_pairs=chunk_pairs)
    assert_tables_equal(serial, chunked)


def test_merge_is_associative_and_handles_empty_parts(seqdir):
    seq, plan = prepare(seqdir)
    parts = [process_chunk(seq, plan, a, b) for a, b in chunk_ranges(plan.n_frames, 3)]
    assert any(len(s) == 0 for s, _ in parts)  # some chunks have no spots
    flat = merge_results(parts)
    nested = merge_results([merge_results(parts[:2]), merge_results(parts[2:5]), merge_results(parts[5:])])
    assert_tables_equal(flat, nested)
    assert_tables_equal(flat, process_chunk(seq, plan, 0, plan.n_frames))
    empty = merge_results([])
    assert len(empty[0]) == 0 and list(empty[0].columns) == list(flat[0].columns)


def test_prefetch_depths_agree_and_reader_thread_stops(seqdir):
    seq, plan = prepare(seqdir)
    ref = process_chunk(seq, plan, 0, plan.n_frames, prefetch=0)
    for depth in (1, 3, 50):
        assert_tables_equal(ref, process_chunk(seq, plan, 0, plan.n_frames, prefetch=depth))
    # an exception in the consumer stops the reader thread
    before = {t.ident for t in threading.enumerate()}

    def boom(k, gI):
        if k == 3:
            raise RuntimeError("stop")

    with pytest.raises(RuntimeError):
        process_chunk(seq, plan, 0, plan.n_frames, on_pair=boom, prefetch=2)
    time.sleep(0.05)
    assert not [t for t in threading.enumerate() if t.name == "dwspipe-reader" and t.ident not in before]


def test_reader_thread_reads_ahead_but_boundedly(seqdir):
    seq, plan = prepare(seqdir)
    read = []
    original = seq.read
    seq.read = lambda k, **kw: (read.append(k), original(k, **kw))[1]
    seen = {}

    def slow(k, gI):
        if k == 1:
            time.sleep(0.3)  # the consumer is busy: the reader fills the queue meanwhile
            seen["ahead"] = max(read)

    process_chunk(seq, plan, 0, plan.n_frames, on_pair=slow, prefetch=3)
    # frames 0, 1 in use, 3 queued, at most one more decoded and waiting for room
    assert 4 <= seen["ahead"] <= 5
    assert read == list(range(plan.n_frames))


def test_process_chunk_rejects_bad_range(seqdir):
    seq, plan = prepare(seqdir)
    with pytest.raises(InputError, match="chunk"):
        process_chunk(seq, plan, 5, 5)


# --- bad frames --------------------------------------------------------------------------------


def truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])


@pytest.mark.parametrize("bad", [7, 9, 22])
def test_skip_bad_frames_marks_two_pairs_missing(tmp_path, rng, bad):
    paths = make_sequence(tmp_path / "f", rng)
    good = dwspipe.process(tmp_path / "f")
    truncate(paths[bad])
    with pytest.raises(BadFrameError, match=f"f{bad}.tif") as info:
        dwspipe.process(tmp_path / "f")
    assert info.value.index == bad
    for chunk_pairs in (None, 4, 8):  # frame 9 is a chunk boundary for 4 and 8 pairs per chunk
        with pytest.warns(DwspipeWarning, match=f"f{bad}.tif"):
            spots, pairs = dwspipe.process(tmp_path / "f", skip_bad_frames=True, chunk_pairs=chunk_pairs)
        touched = [k for k in (bad, bad + 1) if k < len(paths)]
        miss = pairs[pairs.missing]
        assert list(miss.frame) == touched
        assert miss.gI_median.isna().all() and miss.hot_fraction.isna().all()
        assert (miss.n_spots == 0).all() and (miss.n_valid_boxes == 0).all() and not miss.excluded.any()
        assert len(pairs) == len(good[1]) and list(pairs.frame) == list(good[1].frame)
        # every other pair is exactly as in the intact sequence
        keep_p = ~good[1].frame.isin(touched)
        pd.testing.assert_frame_equal(
            pairs[keep_p].reset_index(drop=True), good[1][keep_p].reset_index(drop=True)
        )
        keep_s = ~good[0].frame.isin(touched)
        pd.testing.assert_frame_equal(spots.reset_index(drop=True), good[0][keep_s].reset_index(drop=True))


def test_cli_bad_frame_error_and_skip(tmp_path, rng, capsys):
    paths = make_sequence(tmp_path / "f", rng)
    truncate(paths[13])
    out = tmp_path / "o.parquet"
    rc = main(["process", str(tmp_path / "f"), "--out", str(out), "--quiet", "--chunk-pairs", "4", "--prefetch", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "f13.tif" in err[0] and "--skip-bad-frames --resume" in err[0]
    assert not out.exists() and sidecar_path(out).is_dir()
    # the chunks done before the bad frame are kept and reused
    with pytest.warns(DwspipeWarning, match="f13.tif"):
        rc = main(["process", str(tmp_path / "f"), "--out", str(out), "--quiet", "--resume", "--skip-bad-frames"])
    err = capsys.readouterr().err
    assert rc == 0 and "3 of 6 chunks already done" in err and "computed 3 chunks" in err
    assert not sidecar_path(out).exists()
    _, pairs = read_tables(out)
    assert list(pairs.frame[pairs.missing]) == [13, 14]
    assert not sidecar_path(out).exists()
    # same tables as a fresh run with --skip-bad-frames
    out2 = tmp_path / "o2.parquet"
    with pytest.warns(DwspipeWarning, match="f13.tif"):
        assert main(["process", str(tmp_path / "f"), "--out", str(out2), "--quiet", "--skip-bad-frames"]) == 0
    capsys.readouterr()
    assert_tables_equal(read_tables(out), read_tables(out2))


def test_cli_rejects_bad_run_options(seqdir, tmp_path, capsys):
    for argv, word in ((["--chunk-pairs", "0"], "--chunk-pairs"), (["--prefetch", "-1"], "--prefetch"),
                       (["--workers", "0"], "--workers")):
        assert main(["process", str(seqdir), "--out", str(tmp_path / "o.parquet"), "--quiet", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and word in err[0]
    assert [p.name for p in tmp_path.iterdir()] == ["frames"]


def test_failure_before_any_chunk_leaves_no_sidecar(tmp_path, rng, capsys):
    paths = make_sequence(tmp_path / "f", rng)
    truncate(paths[2])
    out = tmp_path / "o.parquet"
    assert main(["process", str(tmp_path / "f"), "--out", str(out), "--quiet"]) == 2
    assert "f2.tif" in capsys.readouterr().err
    assert not sidecar_path(out).exists() and not out.exists()


# --- checkpoints -------------------------------------------------------------------------------


def test_checkpointed_run_equals_in_memory_run(seqdir, tmp_path):
    out = tmp_path / "o.parquet"
    paths = process_to_files(seqdir, out, chunk_pairs=5, maps=tmp_path / "m.tif")
    assert_tables_equal(read_tables(out), dwspipe.process(seqdir))
    assert not sidecar_path(out).exists() and set(paths) == {"spots", "pairs", "boxes", "maps"}
    # maps consolidated from chunk parts equal the maps of a single-chunk run
    dwspipe.process(seqdir, maps=tmp_path / "m1.tif")
    np.testing.assert_array_equal(tifffile.imread(tmp_path / "m.tif"), tifffile.imread(tmp_path / "m1.tif"))
    assert len(tifffile.TiffFile(tmp_path / "m.tif").pages) == 22


def test_resume_refuses_other_inputs_or_parameters(seqdir, tmp_path):
    out = tmp_path / "o.parquet"
    seq, plan = prepare(seqdir)
    ck = Checkpoint(out)
    # a checkpoint with some chunks done, as left by a killed run
    from dwspipe.checkpoint import MANIFEST_VERSION, input_files

    manifest = {
        "version": MANIFEST_VERSION,
        "fingerprint": plan.fingerprint(),
        "inputs": input_files(seq, plan),
        "maps": False,
        "skip_bad_frames": False,
        "chunk_pairs": 4,
    }
    ck.start(manifest)
    chunks = chunk_ranges(plan.n_frames, 4)
    for i in (0, 1):
        ck.write(i, *process_chunk(seq, plan, *chunks[i]))
    with pytest.raises(InputError, match="different inputs or parameters.*fingerprint"):
        process_to_files(seqdir, out, resume=True, threshold=0.4)
    assert ck.done(len(chunks)) == {0, 1}  # refusing keeps the checkpoint
    os.utime(seqdir / "f3.tif", ns=(0, 0))
    with pytest.raises(InputError, match="inputs"):
        process_to_files(seqdir, out, resume=True)
    # without --resume the sidecar is replaced and the run completes
    process_to_files(seqdir, out)
    assert_tables_equal(read_tables(out), dwspipe.process(seqdir))
    assert not ck.path.exists()


def test_resume_uses_the_checkpoint_chunking_and_its_parts(seqdir, tmp_path):
    out = tmp_path / "o.parquet"
    seq, plan = prepare(seqdir)
    logs = []
    process_to_files(seqdir, out, chunk_pairs=3)
    ref = read_tables(out)
    # rebuild the sidecar of a run killed after chunks 0..2, then resume with another --chunk-pairs
    from dwspipe.checkpoint import MANIFEST_VERSION, input_files

    ck = Checkpoint(out)
    ck.start(
        {
            "version": MANIFEST_VERSION,
            "fingerprint": plan.fingerprint(),
            "inputs": input_files(seq, plan),
            "maps": False,
            "skip_bad_frames": False,
            "chunk_pairs": 3,
        }
    )
    chunks = chunk_ranges(plan.n_frames, 3)
    for i in range(3):
        ck.write(i, *process_chunk(seq, plan, *chunks[i]))
    out.unlink()
    process_to_files(seqdir, out, resume=True, chunk_pairs=10, log=logs.append)
    assert logs == ["resuming from " + str(ck.path) + ": 3 of 8 chunks already done", "computed 5 chunks"]
    assert_tables_equal(read_tables(out), ref)


def test_resume_without_checkpoint_starts_fresh(seqdir, tmp_path):
    out = tmp_path / "o.parquet"
    process_to_files(seqdir, out, resume=True)
    assert_tables_equal(read_tables(out), dwspipe.process(seqdir))


def _wait_for_parts(side: Path, n: int, proc, timeout_s=60.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if side.is_dir() and len(list(side.glob("chunk-*.pairs.parquet"))) >= n:
            return
        if proc.poll() is not None:
            raise AssertionError("the run finished before it could be killed")
        time.sleep(0.002)
    raise AssertionError("no checkpoint parts appeared")


def test_sigkill_then_resume_gives_identical_tables(tmp_path, rng):
    frames = tmp_path / "f"
    make_sequence(frames, rng, n=160, shape=(256, 256), every=3)
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    cmd = [sys.executable, "-m", "dwspipe", "process", str(frames), "--quiet", "--chunk-pairs", "3"]
    ref_out = tmp_path / "ref.parquet"
    subprocess.run([*cmd, "--out", str(ref_out)], check=True, env=env, capture_output=True)

    out = tmp_path / "o.parquet"
    side = sidecar_path(out)
    proc = subprocess.Popen([*cmd, "--out", str(out)], env=env, stderr=subprocess.PIPE)
    try:
        _wait_for_parts(side, 3, proc)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    assert not out.exists()  # never a partial output
    assert not [p for p in tmp_path.glob("o.*") if p != side]
    n_chunks = len(chunk_ranges(160, 3))
    done = len(list(side.glob("chunk-*.pairs.parquet")))
    assert 3 <= done < n_chunks
    r = subprocess.run([*cmd, "--out", str(out), "--resume"], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert f"{done} of {n_chunks} chunks already done" in r.stderr
    # redone: only the chunks that were not saved (at most the one in progress was lost)
    assert f"computed {n_chunks - done} chunks" in r.stderr
    assert_tables_equal(read_tables(out), read_tables(ref_out))
    assert not side.exists()


# --- process-many ------------------------------------------------------------------------------


def test_process_many_continues_past_a_failing_experiment(tmp_path, rng, capsys):
    a = tmp_path / "expA"
    make_sequence(a / "frames", rng, n=7)  # layout EXP/frames/ (scene next to the frames)
    b = tmp_path / "expB"
    make_sequence(b, rng, n=6)  # layout EXP/ itself
    (b / "scene.toml").write_text(SCENE.replace("box_px = 8", "box_px = 16"))
    bad = tmp_path / "expC"
    bad.mkdir()
    res = tmp_path / "results"
    rc = main(["process-many", str(a), str(bad), str(b), "--out-dir", str(res), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "2 of 3 experiments processed" in err and "expC" in err.strip().splitlines()[-1]
    assert sorted(p.name for p in res.iterdir()) == sorted(
        f"exp{x}.{t}parquet" for x in "AB" for t in ("", "pairs.", "boxes.")
    )
    assert_tables_equal(read_tables(res / "expA.parquet"), dwspipe.process(a / "frames"))
    assert_tables_equal(read_tables(res / "expB.parquet"), dwspipe.process(b))
    boxes_b = pd.read_parquet(res / "expB.boxes.parquet")
    assert (boxes_b.x_px % 16 == 8).all()  # its own scene: 16-px boxes


def test_process_many_all_good_exit_0_and_bad_names(tmp_path, rng, capsys):
    a = tmp_path / "x" / "same"
    b = tmp_path / "y" / "same"
    make_sequence(a, rng, n=4)
    make_sequence(b, rng, n=4)
    res = tmp_path / "r"
    assert main(["process-many", str(a), "--out-dir", str(res), "--quiet"]) == 0
    assert (res / "same.parquet").is_file()
    capsys.readouterr()
    assert main(["process-many", str(a), str(b), "--out-dir", str(res), "--quiet"]) == 2
    assert "same name" in capsys.readouterr().err


# --- without dask ------------------------------------------------------------------------------

NO_DASK = """
import sys
sys.modules["dask"] = None
sys.modules["distributed"] = None
import warnings
warnings.simplefilter("ignore")
import dwspipe
from dwspipe.cli import main
spots, pairs = dwspipe.process(sys.argv[1], chunk_pairs=4)
assert len(pairs) == 22, len(pairs)
assert "dask" not in sys.modules or sys.modules["dask"] is None
sys.exit(main(["process", sys.argv[1], "--out", sys.argv[2], "--workers", "2", "--quiet"]))
"""


def test_works_without_dask_and_cli_says_how_to_install(seqdir, tmp_path):
    r = subprocess.run(
        [sys.executable, "-c", NO_DASK, str(seqdir), str(tmp_path / "o.parquet")], capture_output=True, text=True
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "dwspipe[distributed]"' in lines[0]
    assert not (tmp_path / "o.parquet").exists()


def test_resume_with_skip_is_remembered(tmp_path, rng, monkeypatch):
    paths = make_sequence(tmp_path / "f", rng)
    truncate(paths[13])
    out = tmp_path / "o.parquet"
    with pytest.raises(BadFrameError):
        process_to_files(tmp_path / "f", out, chunk_pairs=4)
    # resume with --skip-bad-frames, and crash before consolidating
    monkeypatch.setattr("dwspipe.pipeline.merge_results", lambda parts: (_ for _ in ()).throw(RuntimeError("crash")))
    with pytest.warns(DwspipeWarning), pytest.raises(RuntimeError):
        process_to_files(tmp_path / "f", out, resume=True, skip_bad_frames=True)
    monkeypatch.undo()
    # the parts now hold missing pairs: resuming without --skip-bad-frames is refused
    with pytest.raises(InputError, match="skip_bad_frames"):
        process_to_files(tmp_path / "f", out, resume=True)
    process_to_files(tmp_path / "f", out, resume=True, skip_bad_frames=True)
    assert list(read_tables(out)[1].query("missing").frame) == [13, 14]
