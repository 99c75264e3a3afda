"""Throughput and memory of ``dwspipe process`` on 2048x2048 uint16 frames.

Prints, measured in one run (medians of ``--repeat`` runs):

- the time to read all N frames with ``tifffile.imread`` alone (from the page
  cache: the frames were just written or read),
- the time of ``dwspipe.process`` over them, in-process, after a warm-up on
  two frames (Numba compilation and imports are not counted), and the ratio
  process / read-only (target <= 1.5),
- the start-up cost of the CLI (``dwspipe process`` on two frames),
- the peak resident memory of the CLI for N and for 5N frames (target
  < 500 MB, growing by < 20 %); the 5N sequence cycles through the N files
  via symbolic links,
- error against run time for box sizes 8, 16 and 32: detection precision and
  recall against the truth of a ``dwspipe.synthesize`` sequence, next to the
  throughput of each box size on the 2048x2048 frames.

Usage::

    python benchmarks/bench_process.py [--frames N] [--cache DIR] [--repeat R]

The frames are generated once into ``--cache`` (default: a folder under the
system temporary directory) and reused by later runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

SHAPE = (2048, 2048)
SCENE = """
[camera]
pixel_size_um = 25.0
frame_interval_s = 10.0
[cell]
center_px = [1024.0, 1024.0]
[analysis]
box_px = 16
"""


# --- synthetic frames ----------------------------------------------------------------------------


def _field(rng, shape, grain_px=3.0):
    """Complex Gaussian speckle field through a circular pupil (grain ~ grain_px)."""
    noise = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    fy = np.fft.fftfreq(shape[0])[:, None]
    fx = np.fft.fftfreq(shape[1])[None, :]
    pupil = (fx**2 + fy**2) <= (1.0 / grain_px) ** 2
    return np.fft.ifft2(np.fft.fft2(noise) * pupil)


def make_frames(folder: Path, n: int, *, seed: int = 0, spots_per_frame: int = 4) -> list[Path]:
    """N speckle frames: slight decorrelation everywhere, full decorrelation in a few disks."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"frame_{k:05d}.tif" for k in range(n)]
    if all(p.is_file() for p in paths):
        return paths
    import tifffile

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    field = _field(rng, SHAPE)
    scale = None
    eps = 0.003  # background g_I ~ 0.997
    for k, p in enumerate(paths):
        if k:
            fresh = _field(rng, SHAPE)
            field = np.sqrt(1 - eps) * field + np.sqrt(eps) * fresh
            for _ in range(spots_per_frame):
                cy, cx = rng.uniform(100, SHAPE[0] - 100, 2)
                r = rng.uniform(24, 48)
                disk = (yy - cy) ** 2 + (xx - cx) ** 2 < r * r
                field[disk] = fresh[disk]
        intensity = np.abs(field) ** 2
        if scale is None:
            scale = 8000.0 / intensity.mean()
        img = intensity * scale + rng.normal(0, 20, SHAPE)
        if not p.is_file():
            tifffile.imwrite(p, np.clip(img, 0, 65535).astype(np.uint16))
    return paths


def linked_sequence(folder: Path, sources: list[Path], n: int) -> Path:
    """A folder of ``n`` symbolic links cycling through ``sources`` (plus the scene)."""
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(n):
        link = folder / f"frame_{k:05d}.tif"
        if not link.exists():
            link.symlink_to(sources[k % len(sources)].resolve())
    (folder / "scene.toml").write_text(SCENE)
    return folder


# --- measurements --------------------------------------------------------------------------------


def time_read(paths) -> float:
    import tifffile

    t0 = time.perf_counter()
    for p in paths:
        tifffile.imread(p)
    return time.perf_counter() - t0


def time_process(folder: Path, **kw) -> float:
    import dwspipe

    t0 = time.perf_counter()
    dwspipe.process(folder, **kw)
    return time.perf_counter() - t0


RSS_WRAPPER = """
import resource, subprocess, sys, time
t0 = time.perf_counter()
r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
wall = time.perf_counter() - t0
if r.returncode:
    sys.exit(r.stderr)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, wall)
"""


def cli_run(folder: Path, out: Path, *extra: str) -> tuple[float, float]:
    """``(peak RSS MB, wall s)`` of one ``dwspipe process`` subprocess."""
    cmd = [sys.executable, "-c", RSS_WRAPPER, sys.executable, "-m", "dwspipe", "process", str(folder),
           "--out", str(out), "--quiet", *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    kb, wall = r.stdout.split()
    return int(kb) / 1024.0, float(wall)


def accuracy(work: Path, box_sizes, *, n_frames: int, seed: int = 11) -> dict[int, dict]:
    """Precision and recall against ``dwspipe.synthesize`` truth for each box size."""
    try:
        from dwspipe.synth import synthesize
    except ImportError:
        return {}
    import dwspipe

    seq = work / f"synth_{n_frames}_{seed}"
    if not (seq / "truth.parquet").is_file():
        synthesize(seq, n_frames=n_frames, shape=(1024, 1024), seed=seed, rate=4e-4,
                   pixel_size_um=25.0, center_px=(512.0, 512.0), overwrite=True)
    import pandas as pd

    truth = pd.read_parquet(seq / "truth.parquet")
    frames = seq / "frames" if (seq / "frames").is_dir() else seq
    out = {}
    for box in box_sizes:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            spots, _ = dwspipe.process(frames, box_px=box)
        out[box] = match(truth, spots, box_px=box)
    return out


def match(truth, spots, *, box_px: int) -> dict:
    """Greedy one-to-one matching per pair: a detection matches a truth disk when its
    centroid lies within the disk's radius plus one box of the disk's centre."""
    tp = 0
    for k, t in truth.groupby("frame"):
        d = spots[spots.frame == k]
        if not len(d):
            continue
        dist = np.hypot(t.x_px.to_numpy()[:, None] - d.x_px.to_numpy()[None, :],
                        t.y_px.to_numpy()[:, None] - d.y_px.to_numpy()[None, :])
        ok = dist <= (t.radius_px.to_numpy()[:, None] + box_px)
        used_t, used_d = set(), set()
        for i, j in sorted(zip(*np.nonzero(ok)), key=lambda ij: dist[ij]):
            if i not in used_t and j not in used_d:
                used_t.add(i)
                used_d.add(j)
        tp += len(used_t)
    n_t, n_d = len(truth), len(spots)
    return {
        "n_truth": n_t,
        "n_detected": n_d,
        "precision": tp / n_d if n_d else float("nan"),
        "recall": tp / n_t if n_t else float("nan"),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100, help="N (default 100)")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "dwspipe-bench",
                    help="folder holding the generated frames (reused)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--box-frames", type=int, default=40, help="frames for the per-box-size throughput")
    ap.add_argument("--synth-frames", type=int, default=40, help="frames of the synthetic accuracy sequence")
    ap.add_argument("--skip-memory", action="store_true", help="skip the CLI memory runs")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    n = args.frames
    cache = args.cache
    print(f"generating/reusing {n} frames {SHAPE[0]}x{SHAPE[1]} uint16 in {cache} ...", flush=True)
    sources = make_frames(cache / "frames", n)
    seq = linked_sequence(cache / f"seq_{n}", sources, n)
    two = linked_sequence(cache / "seq_2", sources, 2)
    res: dict = {"frames": n, "shape": list(SHAPE), "cpus": os.cpu_count()}

    import dwspipe.kernels  # noqa: F401  (sets OMP_WAIT_POLICY=PASSIVE unless set)
    import numba

    res.update(omp_wait_policy=os.environ.get("OMP_WAIT_POLICY"), numba_threads=numba.get_num_threads())
    print(f"{os.cpu_count()} CPUs, Numba {res['numba_threads']} threads, OMP_WAIT_POLICY={res['omp_wait_policy']}, "
          f"load average {os.getloadavg()[0]:.1f}")
    time_process(two)  # warm-up: imports, Numba compilation / cache load
    time_read(sources)  # page cache
    from dwspipe.frames import FrameSequence

    reads, procs, procs4, procs_copy = [], [], [], []
    for _ in range(args.repeat):  # interleaved, so all variants see the same machine load
        reads.append(time_read(sources))
        procs.append(time_process(seq))  # defaults: memory-mapped frames, no reader thread
        procs4.append(time_process(seq, prefetch=4))  # memory-mapped, pre-faulted by a reader thread
        procs_copy.append(time_process(FrameSequence(seq, memmap=False)))  # decoded copies + reader thread
    read_s, proc_s = statistics.median(reads), statistics.median(procs)
    res.update(read_s=read_s, process_s=proc_s, ratio=proc_s / read_s,
               read_ms_per_frame=1e3 * read_s / n, process_ms_per_pair=1e3 * proc_s / (n - 1))
    print(f"read only (tifffile, page cache): {read_s:8.3f} s  {res['read_ms_per_frame']:6.2f} ms/frame")
    print(f"dwspipe.process (in-process):     {proc_s:8.3f} s  {res['process_ms_per_pair']:6.2f} ms/pair")
    print(f"ratio process / read:             {res['ratio']:8.2f}   (target <= 1.5)")
    for key, label, times in (("process_prefetch4_s", "with a reader thread (prefetch=4):", procs4),
                              ("process_copy_s", "frames copied, not mapped:", procs_copy)):
        res[key] = statistics.median(times)
        print(f"  {label:32s}{res[key]:8.3f} s  ratio {res[key] / read_s:.2f}")

    with tempfile.TemporaryDirectory() as tmp:
        starts = [cli_run(two, Path(tmp) / "two.parquet")[1] for _ in range(args.repeat)]
        res["cli_startup_s"] = statistics.median(starts)
        print(f"CLI start-up (process on 2 frames): {res['cli_startup_s']:6.2f} s")
        if not args.skip_memory:
            seq5 = linked_sequence(cache / f"seq_{5 * n}", sources, 5 * n)
            rss_n, wall_n = cli_run(seq, Path(tmp) / "n.parquet")
            rss_5n, wall_5n = cli_run(seq5, Path(tmp) / "5n.parquet")
            growth = rss_5n / rss_n - 1
            res.update(rss_n_mb=rss_n, rss_5n_mb=rss_5n, rss_growth=growth, cli_n_s=wall_n, cli_5n_s=wall_5n)
            print(f"CLI peak RSS, {n:5d} frames:       {rss_n:6.0f} MB  ({wall_n:.1f} s)")
            print(f"CLI peak RSS, {5 * n:5d} frames:       {rss_5n:6.0f} MB  ({wall_5n:.1f} s)  "
                  f"growth {100 * growth:+.1f} %  (targets < 500 MB, < 20 %)")

    boxes = (8, 16, 32)
    nb = min(args.box_frames, n)
    seqb = linked_sequence(cache / f"seq_{nb}", sources, nb)
    times: dict[int, list[float]] = {b: [] for b in boxes}
    for box in boxes:
        time_process(two, box_px=box)  # warm-up
    for _ in range(args.repeat):  # interleaved, so every box size sees the same machine load
        for box in boxes:
            times[box].append(time_process(seqb, box_px=box))
    thr = {b: (nb - 1) / statistics.median(times[b]) for b in boxes}
    acc = accuracy(cache, boxes, n_frames=args.synth_frames)
    res["options"] = {str(b): {"pairs_per_s": thr[b], **acc.get(b, {})} for b in boxes}
    print("\nbox_px  pairs/s (2048^2)  precision  recall  (vs dwspipe.synthesize truth)")
    for b in boxes:
        a = acc.get(b)
        pr = f"{a['precision']:9.3f}  {a['recall']:6.3f}" if a else "   (dwspipe.synthesize not available)"
        print(f"{b:6d}  {thr[b]:15.1f}  {pr}")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
