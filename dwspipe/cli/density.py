"""``dwspipe density spots.parquet --annulus-mm 5 --window-s 5000 --out density.parquet --plot density.png``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._spots_input import add_spots_arguments, load_inputs

NAME = "density"
HELP = "radial hot-spot density per annulus and time window (spots per mm² per s)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_spots_arguments(p)
    p.add_argument("--annulus-mm", type=float, help="annulus width, mm (default [density] annulus_mm, 5)")
    p.add_argument("--window-s", type=float, help="time window, s (default [density] window_s, 5000)")
    p.add_argument("--start-s", type=float, help="start of the first window, s (default [density] start_s, 0)")
    p.add_argument("--out", type=Path, help="density table (Parquet)")
    p.add_argument("--plot", type=Path, help="radial profiles, one curve per window (.png, .svg or .pdf)")
    p.add_argument("--quiet", action="store_true", help="do not print the table")


def run(args: argparse.Namespace) -> int:
    import sys

    from ..density import radial_density
    from ..errors import InputError
    from ..io import check_writable, provenance, write_parquet
    from ..plots import check_plot_path, plot_radial_density, save_figure

    for name, v in (("--annulus-mm", args.annulus_mm), ("--window-s", args.window_s)):
        if v is not None and not v > 0:
            raise InputError(f"{name}: must be a positive number, got {v!r}")
    if args.out is not None:
        check_writable(args.out, what="--out")
    if args.plot is not None:
        check_plot_path(args.plot)
    spots, pairs, boxes, scene = load_inputs(
        args, annulus_mm=args.annulus_mm, window_s=args.window_s, start_s=args.start_s
    )
    table = radial_density(spots, pairs, scene, boxes=boxes)
    if args.out is not None:
        prov = provenance(
            command="density",
            input=str(Path(args.spots).resolve()),
            argv=sys.argv[1:],
            options=table.attrs["dwspipe"],
            scene=scene.to_dict(),
            run=spots.attrs.get("dwspipe", {}),
        )
        write_parquet(table, args.out, prov)
    if args.plot is not None:
        ax = plot_radial_density(table)
        ax.set_title(f"{Path(args.spots).name}: {scene.density.annulus_mm:g} mm annuli, {scene.density.window_s:g} s windows")
        save_figure(ax.figure, args.plot)
    if not args.quiet:
        cols = ["r_min_mm", "r_max_mm", "t_start_s", "t_end_s", "count", "observed_area_mm2",
                "observed_time_s", "density_per_mm2_s", "stderr"]
        print(table[cols].to_string(index=False))
    return 0
