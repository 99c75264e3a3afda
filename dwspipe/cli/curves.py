"""``dwspipe curves spots.parquet --mechanics log.csv --plot curves.png [--out curves.parquet]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._spots_input import add_spots_arguments, load_inputs

NAME = "curves"
HELP = "cumulative hot-spot count N_c(t), strain γ(t), and fits of N_c against γ before/after the modulation"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_spots_arguments(p)
    p.add_argument("--mechanics", type=Path, help="mechanical log CSV (default [mechanics] file of the scene)")
    p.add_argument("--time-column", help="time column of the log, s (default [mechanics] time_column, t_s)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--strain-column", help="strain column of the log (dimensionless)")
    g.add_argument("--angle-column", help="vane-angle column of the log, rad: γ = α R0/(R − R0)")
    p.add_argument("--modulation-start-s", type=float, help="start of the modulation, s (default [protocol])")
    p.add_argument("--out", type=Path, help="N_c and γ per pair (Parquet); the fits go to <stem>.fits.parquet")
    p.add_argument("--plot", type=Path, help="N_c(t) and γ(t), and N_c σ0/S against γ (.png, .svg or .pdf)")
    p.add_argument("--quiet", action="store_true", help="do not print the slopes")


def fits_path(out: Path) -> Path:
    stem = out.name[: -len(".parquet")] if out.name.endswith(".parquet") else out.name
    return out.with_name(f"{stem}.fits.parquet")


def run(args: argparse.Namespace) -> int:
    import sys

    import numpy as np

    from ..io import check_writable, provenance, write_parquet
    from ..mechanics import curves, read_mechanics
    from ..plots import check_plot_path, plot_curves, plot_nc_vs_strain, save_figure

    if args.out is not None:
        check_writable(args.out, what="--out")
        check_writable(fits_path(args.out), what="--out")
    if args.plot is not None:
        check_plot_path(args.plot)
    spots, pairs, boxes, scene = load_inputs(args, modulation_start_s=args.modulation_start_s)
    log = None
    if args.mechanics is not None or scene.mechanics.file is not None:
        log = read_mechanics(
            args.mechanics,
            scene=scene,
            time_column=args.time_column,
            strain_column=args.strain_column,
            angle_column=args.angle_column,
        )
    curve, fits, info = curves(spots, pairs, scene, log=log, boxes=boxes)
    if args.out is not None:
        prov = provenance(
            command="curves",
            input=str(Path(args.spots).resolve()),
            mechanics=None if log is None else log.attrs["dwspipe"],
            argv=sys.argv[1:],
            normalisation=info,
            fits=fits.to_dict(orient="records"),
            scene=scene.to_dict(),
            run=spots.attrs.get("dwspipe", {}),
        )
        write_parquet(fits, fits_path(args.out), {**prov, "table": "fits"})
        write_parquet(curve, args.out, {**prov, "table": "curves"})
    if args.plot is not None:
        from matplotlib.figure import Figure

        has_strain = log is not None
        fig = Figure(figsize=(12.8 if has_strain else 6.4, 4.8), dpi=100, layout="constrained")
        ax1 = fig.add_subplot(1, 2 if has_strain else 1, 1)
        plot_curves(curve, ax=ax1, modulation_start_s=info["modulation_start_s"])
        if has_strain:
            ax2 = fig.add_subplot(1, 2, 2)
            plot_nc_vs_strain(curve, fits, ax=ax2, ylabel=info["ylabel"])
        save_figure(fig, args.plot)
    if not args.quiet:
        s_text = f"{info['area_mm2']:.6g} mm²" if np.isfinite(info["area_mm2"]) else "unknown (no pixel size)"
        sigma = f"{info['sigma0_pa']:g} Pa" if info["sigma0_pa"] is not None else "unknown (no [protocol] sigma0_pa)"
        print(f"N_c = {int(curve['n_c'].iloc[-1])} hot spots over {len(curve)} pairs; "
              f"observed area S = {s_text}; sigma0 = {sigma}")
        if log is None:
            print("no mechanical log (--mechanics or [mechanics] file): no strain, no fits")
        for _, f in fits.iterrows() if log is not None else ():
            print(
                f"{f['regime']:>6} (t {f['t_from_s']:g}–{f['t_to_s']:g} s, {f['n_points']} points): "
                f"dN_c/dγ = {f['slope']:.6g} ± {f['slope_stderr']:.3g}, "
                f"normalised {f['slope_normalised']:.6g} ± {f['slope_normalised_stderr']:.3g}"
            )
    return 0
