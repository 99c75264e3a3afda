"""Benchmark: g_I maps of 2048x2048 uint16 pairs, ms per pair, side by side.

Measured in one run, methods interleaved within every repeat (the machine is
shared; medians over repeats are reported):

- ``dwspipe``: full streaming usage as in :func:`dwspipe.process`: per pair one
  :func:`~dwspipe.correlate.frame_box_stats` (of the new frame; the older
  frame's statistics are reused) and one :func:`~dwspipe.correlate.pair_correlation`
  (the new frame's sums are fused into the pair's pass);
- ``dwspipe eager stats``: the same with ``lazy=False`` (a separate pass for the
  new frame's sums), for comparison;
- ``dwspipe quarter ...``: the same with an analysed region of a quarter of the
  boxes: an annulus centred on the image (two short arcs per box row, the
  hardest case), an annulus centred on a corner (a quarter cell, like the
  sample data: one arc per box row), one image quadrant;
- ``numpy``: a vectorised two-pass NumPy reference (reshape into boxes);
- ``opencv``: ``cv2.resize(..., INTER_AREA)`` box means of I, J, I^2, J^2, IJ
  (float32), then ``cov / sqrt(var var)``;
- ``roofline``: one parallel Numba pass that only sums both frames (contiguous
  row blocks per thread, per-column sums: the cheapest loop reading every pixel).

All methods cycle over more frames than fit in the 32 MiB L3 cache (default 12
frames = 96 MiB), as a real sequence does. Run::

    NUMBA_CACHE_DIR=$PWD/.numba_cache python benchmarks/bench_correlation.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numba
import numpy as np

from dwspipe.correlate import frame_box_stats, pair_correlation
from dwspipe.kernels.correlation import sum_two_frames

TARGETS = {"numpy": 30.0, "opencv": 8.0, "roofline": 3.0, "quarter": 0.40}


def numpy_reference(a, b, box):
    """Vectorised two-pass NumPy g_I (float64)."""
    ny, nx = a.shape[0] // box, a.shape[1] // box
    A = a[: ny * box, : nx * box].astype(np.float64).reshape(ny, box, nx, box)
    B = b[: ny * box, : nx * box].astype(np.float64).reshape(ny, box, nx, box)
    A = A - A.mean(axis=(1, 3), keepdims=True)
    B = B - B.mean(axis=(1, 3), keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (A * B).sum(axis=(1, 3)) / np.sqrt((A * A).sum(axis=(1, 3)) * (B * B).sum(axis=(1, 3)))


def opencv_route(a, b, box):
    """Box means by INTER_AREA resizing of I, J, I^2, J^2 and IJ (float32)."""
    ny, nx = a.shape[0] // box, a.shape[1] // box
    fa = a[: ny * box, : nx * box].astype(np.float32)
    fb = b[: ny * box, : nx * box].astype(np.float32)

    def mean(x):
        return cv2.resize(x, (nx, ny), interpolation=cv2.INTER_AREA)

    ma, mb = mean(fa), mean(fb)
    caa = mean(cv2.multiply(fa, fa)) - ma * ma
    cbb = mean(cv2.multiply(fb, fb)) - mb * mb
    cab = mean(cv2.multiply(fa, fb)) - ma * mb
    with np.errstate(invalid="ignore", divide="ignore"):
        return cab / np.sqrt(caa * cbb)


def quarter_ring(grid):
    """An annulus centred on the image holding a quarter of the boxes."""
    ny, nx = grid
    y, x = np.mgrid[0:ny, 0:nx]
    r = np.hypot(y + 0.5 - ny / 2, x + 0.5 - nx / 2)
    r_in = 0.35 * min(ny, nx)
    order = np.sort(r[r >= r_in])
    r_out = order[int(0.25 * ny * nx) - 1]
    return (r >= r_in) & (r <= r_out)


def quarter_corner_annulus(grid):
    """An annulus centred on the top-left corner (a quarter cell, as the sample data) holding a quarter of the boxes."""
    ny, nx = grid
    y, x = np.mgrid[0:ny, 0:nx]
    r = np.hypot(y + 0.5, x + 0.5)
    r_in = 0.5 * min(ny, nx)
    order = np.sort(r[r >= r_in])
    r_out = order[int(0.25 * ny * nx) - 1]
    return (r >= r_in) & (r <= r_out)


def quarter_quadrant(grid):
    ny, nx = grid
    act = np.zeros(grid, dtype=bool)
    act[: ny // 2, : nx // 2] = True
    return act


def make_frames(n, shape, seed):
    """Speckle-like uint16 frames: exponential intensities, successive frames partly correlated."""
    rng = np.random.default_rng(seed)
    field = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    frames = []
    for _ in range(n):
        field = 0.95 * field + np.sqrt(1 - 0.95**2) * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
        frames.append(np.clip(np.abs(field) ** 2 * 4000.0, 0, 65535).astype(np.uint16))
    return frames


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--frames", type=int, default=12, help="frames cycled (12 x 8 MiB > 32 MiB L3)")
    p.add_argument("--pairs", type=int, default=24, help="pairs per repeat for the Numba methods")
    p.add_argument("--slow-pairs", type=int, default=3, help="pairs per repeat for NumPy and OpenCV")
    p.add_argument("--box", type=int, default=16)
    p.add_argument("--size", type=int, default=2048)
    p.add_argument("--threads", type=int, default=None, help="Numba threads (default: all)")
    args = p.parse_args(argv)
    if args.threads:
        numba.set_num_threads(args.threads)
        cv2.setNumThreads(args.threads)

    box, nf = args.box, args.frames
    frames = make_frames(nf, (args.size, args.size), 0)
    grid = (args.size // box, args.size // box)
    full = np.ones(grid, dtype=bool)
    regions = {
        "dwspipe": full,
        "dwspipe quarter ring": quarter_ring(grid),
        "dwspipe quarter corner ring": quarter_corner_annulus(grid),
        "dwspipe quarter quadrant": quarter_quadrant(grid),
    }
    out = np.zeros(numba.get_num_threads(), dtype=np.uint64)

    # compile and check agreement once
    g = pair_correlation(frames[0], frames[1], frame_box_stats(frames[0], box=box, active=full),
                         frame_box_stats(frames[1], box=box, active=full), box=box, active=full)
    ref = numpy_reference(frames[0], frames[1], box)
    err_kernel = float(np.nanmax(np.abs(g - ref)))
    err_cv = float(np.nanmax(np.abs(opencv_route(frames[0], frames[1], box) - ref)))
    sum_two_frames(frames[0], frames[1], numba.get_num_threads(), out)

    def streaming(active, lazy=True):
        # each method carries its own position and the last frame's statistics over
        # from one repeat to the next, exactly as a pipeline streaming a long sequence
        state = {"k": 0, "st": frame_box_stats(frames[0], box=box, active=active, lazy=False)}

        def run(npairs):
            k, st = state["k"], state["st"]
            t0 = time.perf_counter()
            for _ in range(npairs):
                k += 1
                nxt = frame_box_stats(frames[k % nf], box=box, active=active, lazy=lazy)
                pair_correlation(frames[(k - 1) % nf], frames[k % nf], st, nxt, box=box, active=active)
                st = nxt
            dt = time.perf_counter() - t0
            state["k"], state["st"] = k, st
            return dt / npairs
        return run

    def per_pair(fn):
        state = {"k": 0}

        def run(npairs):
            k = state["k"]
            t0 = time.perf_counter()
            for _ in range(npairs):
                k += 1
                fn(frames[(k - 1) % nf], frames[k % nf])
            state["k"] = k
            return (time.perf_counter() - t0) / npairs
        return run

    methods = {name: (streaming(act), args.pairs) for name, act in regions.items()}
    methods["dwspipe eager stats"] = (streaming(full, lazy=False), args.pairs)
    methods["numpy"] = (per_pair(lambda a, b: numpy_reference(a, b, box)), args.slow_pairs)
    methods["opencv"] = (per_pair(lambda a, b: opencv_route(a, b, box)), args.slow_pairs)
    methods["roofline"] = (per_pair(lambda a, b: sum_two_frames(a, b, numba.get_num_threads(), out)), args.pairs)

    times = {name: [] for name in methods}
    for _ in range(args.repeats):
        for name, (run, npairs) in methods.items():
            times[name].append(run(npairs))
    med = {name: float(np.median(v)) * 1e3 for name, v in times.items()}
    lo = {name: float(np.min(v)) * 1e3 for name, v in times.items()}

    def ratio_per_repeat(num, den):
        return float(np.median(np.array(times[num]) / np.array(times[den])))

    load = " ".join(open("/proc/loadavg").read().split()[:3]) if os.path.exists("/proc/loadavg") else "n/a"

    print(f"g_I of {args.size}x{args.size} uint16 pairs, box {box}, {nf} frames cycled "
          f"({nf * frames[0].nbytes / 2**20:.0f} MiB), {numba.get_num_threads()} threads, {args.repeats} repeats, "
          f"load average {load}")
    print(f"{'method':28s} {'median ms/pair':>15s} {'min ms/pair':>12s}")
    for name in methods:
        print(f"{name:28s} {med[name]:15.3f} {lo[name]:12.3f}")
    def row(label, num, den, target, better):
        r_med = med[num] / med[den]
        r_min = lo[num] / lo[den]
        ok = r_med >= target if better == ">=" else r_med <= target
        print(f"{label:28s} {r_med:11.2f} {ratio_per_repeat(num, den):21.2f} {r_min:11.2f} "
              f"{better + ' ' + format(target, 'g'):>8s} {'ok' if ok else 'MISSED'}")

    print(f"{'ratio':28s} {'of medians':>11s} {'median of per-repeat':>21s} {'of minima':>11s} {'target':>8s}")
    row("speed-up vs numpy", "numpy", "dwspipe", TARGETS["numpy"], ">=")
    row("speed-up vs opencv", "opencv", "dwspipe", TARGETS["opencv"], ">=")
    row("cost / roofline", "dwspipe", "roofline", TARGETS["roofline"], "<=")
    row("quarter ring / full", "dwspipe quarter ring", "dwspipe", TARGETS["quarter"], "<=")
    row("quarter corner ring / full", "dwspipe quarter corner ring", "dwspipe", TARGETS["quarter"], "<=")
    row("quarter quadrant / full", "dwspipe quarter quadrant", "dwspipe", TARGETS["quarter"], "<=")
    row("eager stats / roofline", "dwspipe eager stats", "roofline", TARGETS["roofline"], "<=")
    print(f"max |g - numpy two-pass|: dwspipe {err_kernel:.2e}, opencv float32 route {err_cv:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
