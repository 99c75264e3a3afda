"""Distributed processing on a local Dask cluster: same tables as the single-machine run."""

import pandas as pd
import pytest

import dwspipe
from conftest import speckle_frames, write_frames
from dwspipe.checkpoint import sidecar_path
from dwspipe.cli import main
from dwspipe.errors import InputError
from dwspipe.frames import BadFrameError
from dwspipe.pipeline import output_paths, process_to_files

distributed = pytest.importorskip("distributed")

SCENE = """
[camera]
pixel_size_um = 100.0
[cell]
center_px = [10.0, 20.0]
[analysis]
box_px = 8
"""


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40
    )
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def seqdir(tmp_path_factory):
    import numpy as np

    rng = np.random.default_rng(7)
    d = tmp_path_factory.mktemp("dist") / "frames"
    hot = {k: [(slice(8 * (k % 4), 8 * (k % 4) + 16), slice(8, 24))] for k in range(1, 21, 2)}
    write_frames(d, speckle_frames(rng, 21, (48, 64), hot=hot))
    (d / "scene.toml").write_text(SCENE)
    return d


def assert_tables_equal(a, b):
    for x, y in zip(a, b, strict=True):
        pd.testing.assert_frame_equal(x.reset_index(drop=True), y.reset_index(drop=True))


@pytest.mark.parametrize("chunk_pairs", [1, 3, 7, None])
def test_distributed_equals_serial(client, seqdir, chunk_pairs):
    serial = dwspipe.process(seqdir)
    assert len(serial[0]) >= 8
    dist = dwspipe.process(seqdir, client=client, chunk_pairs=chunk_pairs)
    assert_tables_equal(serial, dist)


def test_distributed_checkpointed_run(client, seqdir, tmp_path):
    out = tmp_path / "o.parquet"
    process_to_files(seqdir, out, client=client, chunk_pairs=3)
    p = output_paths(out)
    assert_tables_equal((pd.read_parquet(p["spots"]), pd.read_parquet(p["pairs"])), dwspipe.process(seqdir))
    assert not sidecar_path(out).exists()
    with pytest.raises(InputError, match="maps"):
        process_to_files(seqdir, out, client=client, maps=tmp_path / "m.tif")


def test_worker_errors_reach_the_client(client, tmp_path):
    import numpy as np

    rng = np.random.default_rng(3)
    paths = write_frames(tmp_path / "f", speckle_frames(rng, 9, (32, 32)))
    data = paths[6].read_bytes()
    paths[6].write_bytes(data[: len(data) // 3])
    with pytest.raises(BadFrameError, match="f6.tif") as info:
        dwspipe.process(tmp_path / "f", client=client, chunk_pairs=2, center_px=(0, 0), pixel_size_um=10.0)
    assert info.value.index == 6
    _, pairs = dwspipe.process(
        tmp_path / "f", client=client, chunk_pairs=2, skip_bad_frames=True, center_px=(0, 0), pixel_size_um=10.0
    )
    assert list(pairs.frame[pairs.missing]) == [6, 7]


def test_cli_local_workers(seqdir, tmp_path, capsys):
    out = tmp_path / "o.parquet"
    assert main(["process", str(seqdir), "--out", str(out), "--quiet", "--workers", "1", "--chunk-pairs", "4"]) == 0
    p = output_paths(out)
    assert_tables_equal((pd.read_parquet(p["spots"]), pd.read_parquet(p["pairs"])), dwspipe.process(seqdir))
    rc = main(["process", str(seqdir), "--out", str(out), "--quiet", "--workers", "2", "--maps", str(tmp_path / "m.tif")])
    assert rc == 2 and "--maps" in capsys.readouterr().err


def test_cli_scheduler_address(client, seqdir, tmp_path, capsys, monkeypatch):
    res = tmp_path / "res"
    exp = seqdir.parent
    rc = main(["process-many", str(exp), "--out-dir", str(res), "--quiet", "--scheduler", client.scheduler.address])
    assert rc == 0, capsys.readouterr().err
    spots = pd.read_parquet(res / f"{exp.name}.parquet")
    pd.testing.assert_frame_equal(spots, dwspipe.process(seqdir)[0])
    capsys.readouterr()
    monkeypatch.setattr("dwspipe.distributed.CONNECT_TIMEOUT", "1s")
    rc = main(["process", str(seqdir), "--out", str(tmp_path / "x.parquet"), "--scheduler", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cannot connect" in err[0]


def test_cli_subprocess_with_local_workers(seqdir, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "o.parquet"
    r = subprocess.run(
        [sys.executable, "-m", "dwspipe", "process", str(seqdir), "--out", str(out), "--quiet", "--workers", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(pd.read_parquet(out), dwspipe.process(seqdir)[0])
