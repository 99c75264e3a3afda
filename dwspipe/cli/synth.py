"""``dwspipe synth OUT_DIR``: write a synthetic speckle sequence with known hot spots."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from ._common import add_scene_arguments, scene_overrides

NAME = "synth"
HELP = "write a synthetic speckle sequence with known hot spots (frames, scene.toml, truth.parquet)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("out_dir", type=Path, metavar="OUT_DIR", help="folder to create (refused if not empty)")
    p.add_argument("--frames", type=int, required=True, metavar="N", help="number of frames (>= 2)")
    p.add_argument("--shape", type=int, nargs=2, required=True, metavar=("H", "W"), help="frame shape, pixels")
    p.add_argument("--seed", type=int, required=True, metavar="S", help="random seed (same seed, same bytes)")
    p.add_argument("--bit-depth", type=int, default=16, choices=(8, 12, 16, 32),
                   help="8 (uint8), 12 or 16 (uint16), 32 (float32); default 16")
    rate = p.add_argument_group("hot spots")
    rate.add_argument("--rate-per-mm2-s", type=float, metavar="X",
                      help="hot-spot rate at r = r_inner and t = 0, spots per mm^2 per s (needs a pixel size)")
    rate.add_argument("--rate-per-px2-s", type=float, metavar="X",
                      help="hot-spot rate in spots per px^2 per s (scenes without a pixel size)")
    rate.add_argument("--radial-profile", default="uniform",
                      help="'uniform' (default), 'r^-2' (~ (R0/r)^2) or 'power:K' (~ (r/R0)^K)")
    rate.add_argument("--temporal-profile", default="constant",
                      help="'constant' (default), 'exp:TAU_S' or 'log-creep:T0_S' (~ 1/(1 + t/T0))")
    rate.add_argument("--rate-max", type=float, help="thinning bound (default: 1.1 x the maximum on a grid)")
    rate.add_argument("--spot-radius-boxes", type=float, nargs=2, default=(1.5, 3.0), metavar=("MIN", "MAX"),
                      help="disk radii, uniform in this range, boxes (default 1.5 3)")
    rate.add_argument("--overlap", choices=("reject", "defer"), default="reject",
                      help="a spot too close to an earlier one of its pair is rejected (default) or deferred "
                           "to the next pair where it fits")
    rate.add_argument("--gap-px", type=float, help="minimum free distance between disks of one pair (default 2 boxes)")
    opt = p.add_argument_group("speckle and camera")
    opt.add_argument("--speckle-px", type=float, default=2.2, help="speckle grain (FWHM), pixels (default 2.2)")
    opt.add_argument("--background-gi", type=float, default=0.995, help="background g_I before noise (default 0.995)")
    opt.add_argument("--photons", type=float, default=1000.0, help="mean photo-electrons per pixel (default 1000)")
    opt.add_argument("--read-noise-e", type=float, default=5.0, help="read noise, electrons (default 5)")
    opt.add_argument("--mean-level", type=float, default=0.1,
                     help="mean intensity as a fraction of the full scale (default 0.1)")
    add_scene_arguments(p, analysis=True)
    p.add_argument("--annulus-mm", type=float, help="[density] annulus width written to the scene, mm")
    p.add_argument("--window-s", type=float, help="[density] window length written to the scene, s")
    out = p.add_argument_group("output")
    out.add_argument("--mask-half", action="store_true", help="analyse only the left half of the image (mask.png)")
    out.add_argument("--stack", action="store_true", help="write one multi-page frames.tif")
    out.add_argument("--png", action="store_true", help="write PNG frames instead of TIFF (8 to 16 bit)")
    out.add_argument("--compress", action="store_true", help="zlib-compress TIFF frames (lossless)")
    out.add_argument("--overwrite", action="store_true", help="replace a non-empty OUT_DIR")


def run(args: argparse.Namespace) -> int:
    from ..synth import SpeckleParams, synthesize

    if args.mask_half and args.mask is not None:
        raise InputError("--mask-half and --mask are exclusive")
    if args.rate_per_mm2_s is not None and args.rate_per_px2_s is not None:
        raise InputError("--rate-per-mm2-s and --rate-per-px2-s are exclusive")
    overrides = scene_overrides(args)
    mask = "half" if args.mask_half else None
    if args.mask is not None:
        mask = args.mask
        overrides.pop("mask", None)
    scene = args.scene
    if scene is not None and not Path(scene).is_file():
        raise InputError(f"scene file {scene}: not found")

    # the unit of the rate depends on whether a pixel size is known
    from ..scene import Scene, load_scene

    base = load_scene(scene) if scene is not None else Scene().validated()
    has_px = overrides.get("pixel_size_um", base.camera.pixel_size_um) is not None
    if args.rate_per_mm2_s is not None and not has_px:
        raise InputError("--rate-per-mm2-s needs a pixel size (--pixel-size-um or the scene); use --rate-per-px2-s")
    if args.rate_per_px2_s is not None and has_px:
        raise InputError("--rate-per-px2-s is for scenes without a pixel size; use --rate-per-mm2-s")
    rate = args.rate_per_mm2_s if args.rate_per_mm2_s is not None else (args.rate_per_px2_s or 0.0)

    params = SpeckleParams(
        speckle_px=args.speckle_px,
        background_gI=args.background_gi,
        bit_depth=args.bit_depth,
        photons=args.photons,
        read_noise_e=args.read_noise_e,
        mean_level=args.mean_level,
    )
    res = synthesize(
        args.out_dir,
        n_frames=args.frames,
        shape=tuple(args.shape),
        seed=args.seed,
        scene=base,
        rate=rate,
        radial_profile=args.radial_profile,
        temporal_profile=args.temporal_profile,
        rate_max=args.rate_max,
        spot_radius_boxes=tuple(args.spot_radius_boxes),
        gap_px=args.gap_px,
        overlap=args.overlap,
        mask=mask,
        params=params,
        fmt="png" if args.png else "tif",
        stack=args.stack,
        compress=args.compress,
        overwrite=args.overwrite,
        **overrides,
    )
    st = res.stats
    note = (f"{st['n_rejected_overlap']} rejected as overlapping" if args.overlap == "reject"
            else f"{st['n_deferred']} deferred, {st['n_dropped_at_end']} dropped at the end")
    print(f"dwspipe synth: wrote {args.frames} frames, {st['n_spots']} hot spots ({note}) to {res.out_dir}")
    return 0
