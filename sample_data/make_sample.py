"""Regenerate the shipped sample sequence: ``python sample_data/make_sample.py``.

One quadrant of a Couette cell of the paper's geometry (vane R0 = 12.7 mm,
cell R = 50 mm) seen by a 512 x 512 camera at 100 um per pixel, the cell axis
6 px outside the top-left corner; 80 frames at 10 s (0.1 Hz, as in the paper),
8-bit, zlib-compressed TIFF. Hot spots at a rate of 2e-3 per mm^2 per s at the
vane, decreasing as (R0/r)^2 with the radius and as 1/(1 + t/300 s) in time
(logarithmic creep); spots that would touch another one of the same pair are
deferred to the next pair where they fit. A slanted reflection strip is
masked out. Same seed, same files.

The equivalent command line, given the strip mask drawn by :func:`strip_mask`
saved as ``strip.png``::

    dwspipe synth sample_data/frames --frames 80 --shape 512 512 --seed 20261213 \\
        --bit-depth 8 --compress --pixel-size-um 100 --center-px -6 -6 \\
        --r-inner-mm 12.7 --r-outer-mm 50 --frame-interval-s 10 \\
        --annulus-mm 5 --window-s 200 --rate-per-mm2-s 2e-3 \\
        --radial-profile r^-2 --temporal-profile log-creep:300 \\
        --spot-radius-boxes 1.5 2.0 --overlap defer --mask strip.png --overwrite
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

SHAPE = (512, 512)

#: every argument of dwspipe.synthesize used for the sample
SETTINGS = dict(
    n_frames=80,
    shape=SHAPE,
    seed=20261213,
    bit_depth=8,
    compress=True,
    rate=2e-3,
    radial_profile="r^-2",
    temporal_profile="log-creep:300",
    spot_radius_boxes=(1.5, 2.0),
    overlap="defer",
    pixel_size_um=100.0,
    center_px=(-6.0, -6.0),
    r_inner_mm=12.7,
    r_outer_mm=50.0,
    frame_interval_s=10.0,
    annulus_mm=5.0,
    window_s=200.0,
)


def strip_mask(shape=SHAPE) -> np.ndarray:
    """A 28 px wide reflection strip, slanted at 35 degrees, masked out (0); the rest is analysed (255)."""
    h, w = shape
    yy, xx = np.mgrid[:h, :w]
    a = np.deg2rad(35.0)
    d = xx * np.sin(a) - yy * np.cos(a) - 150.0
    return np.where(np.abs(d) < 14.0, 0, 255).astype(np.uint8)


def build(out: str | Path, *, overwrite: bool = True):
    """Write the sample sequence into ``out``; return :class:`dwspipe.synth.SynthResult`."""
    from dwspipe.synth import synthesize

    return synthesize(out, mask=strip_mask(), overwrite=overwrite, **SETTINGS)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "frames")
    args = p.parse_args(argv)
    res = build(args.out)
    st = res.stats
    print(f"wrote {len(res.frames)} frames and {st['n_spots']} hot spots to {res.out_dir} "
          f"({st['n_deferred']} deferred, {st['n_dropped_at_end']} dropped at the end)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
