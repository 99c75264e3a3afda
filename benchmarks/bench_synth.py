"""Time the synthetic speckle generator: ms per frame, generation and writing.

    python benchmarks/bench_synth.py [--frames 40] [--repeat 3]

Prints the median over repeats of the per-frame time for 512 x 512 (and
1024 x 1024) frames at each bit depth, and of writing them as TIFF (plain and
zlib) into a temporary folder. The target is < 20 ms per 512 x 512 frame.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from dwspipe.synth import SpeckleParams, speckle_frames, synthesize


def time_generation(shape, n, bit_depth, spots) -> tuple[float, float]:
    """(wall ms, CPU ms) per frame; CPU time (all threads) is less sensitive to a busy machine."""
    it = speckle_frames(shape, n + 1, spots, seed=1, params=SpeckleParams(bit_depth=bit_depth))
    next(it)  # first frame: plan and allocation
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in it:
        pass
    return (time.perf_counter() - t0) / n * 1e3, (time.process_time() - c0) / n * 1e3


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    n = args.frames
    rng = np.random.default_rng(0)
    for shape in ((512, 512), (1024, 1024)):
        # ~5 spots per pair, as in the sample data
        k = 5 * n
        spots = pd.DataFrame({"frame": rng.integers(1, n + 1, k), "x_px": rng.uniform(0, shape[1], k),
                              "y_px": rng.uniform(0, shape[0], k), "radius_px": rng.uniform(24, 48, k)})
        for bd in (8, 16, 32):
            runs = [time_generation(shape, n, bd, spots) for _ in range(args.repeat)]
            wall = [r[0] for r in runs]
            cpu = [r[1] for r in runs]
            print(f"generate {shape[0]}x{shape[1]} {bd:2d}-bit: {statistics.median(wall):6.1f} ms/frame wall, "
                  f"{statistics.median(cpu):6.1f} ms CPU (wall runs: {', '.join(f'{m:.1f}' for m in wall)})")
    for compress in (False, True):
        ms = []
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                synthesize(Path(tmp) / "s", n_frames=n, shape=(512, 512), seed=1, bit_depth=8, compress=compress,
                           rate=1e-5)
                ms.append((time.perf_counter() - t0) / n * 1e3)
        print(f"synthesize 512x512 8-bit to TIFF{' (zlib)' if compress else ''}: "
              f"{statistics.median(ms):6.1f} ms/frame (generation + writing)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
