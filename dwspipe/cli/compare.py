"""``dwspipe compare spots.parquet --scene scene.toml --out compare.parquet --plot compare.png``."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "compare"
HELP = "measured hot-spot density against the fluidity model: fitted rate constant, chi2, residuals, N_c slopes"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "spots", type=Path, help="spots table from `dwspipe process` (its .pairs and .boxes tables beside it)"
    )
    p.add_argument(
        "--scene",
        type=Path,
        help="scene TOML with [protocol] and [model] (default: the scene recorded in the spots table)",
    )
    p.add_argument("--out", type=Path, required=True, help="comparison table (Parquet), one row per (annulus, window)")
    p.add_argument(
        "--plot",
        type=Path,
        help="figure: density profiles per window with the model, and residuals; "
        "N_c against strain goes to NAME.nc.EXT beside it",
    )
    p.add_argument("--annulus-mm", type=float, help="annulus width, mm (default: scene [density], 5)")
    p.add_argument("--window-s", type=float, help="time window, s (default: scene [density], 5000)")
    p.add_argument("--start-s", type=float, help="start of the first window, s (default: scene [density], 0)")
    p.add_argument("--modulation-start-s", type=float, help="override [protocol] modulation_start_s")
    p.add_argument(
        "--fit",
        metavar="NAMES",
        help="also fit model parameters, e.g. 'a,time_scale_s' or "
        "'a=0.2:5,time_scale_s' (bounds LO:HI); fittable: a, sigma_d_pa, f0, time_scale_s, sigma0_pa, delta_pa",
    )
    p.add_argument(
        "--mechanics", type=Path, help="mechanical log CSV (time and strain or vane angle) for the measured N_c slopes"
    )
    p.add_argument("--time-column", help="time column of the mechanical log (default t_s)")
    p.add_argument("--strain-column", help="strain column of the mechanical log")
    p.add_argument("--angle-column", help="vane-angle column (rad) of the mechanical log")
    p.add_argument("--rtol", type=float, default=1e-8, help="model solver tolerance (default 1e-8)")
    p.add_argument("--quiet", action="store_true", help="no summary on stdout")


def _scene(args):
    from ..errors import InputError
    from ..io import read_provenance
    from ..scene import Scene, load_scene

    if args.scene is not None:
        scene = load_scene(args.scene)
    else:
        rec = read_provenance(args.spots).get("scene")
        if not rec:
            raise InputError(f"--scene: not given, and {args.spots} records no scene")
        scene = Scene.from_dict(rec, where=f"scene recorded in {args.spots}")
    over = {
        "modulation_start_s": args.modulation_start_s,
        "mechanics": args.mechanics,
        "time_column": args.time_column,
        "strain_column": args.strain_column,
        "angle_column": args.angle_column,
    }
    return scene.with_overrides(**over)


def run(args: argparse.Namespace) -> int:
    import sys

    from ..comparison import run_comparison
    from ..errors import InputError
    from ..io import check_writable, provenance, read_parquet, write_parquet
    from ..pipeline import output_paths

    check_writable(args.out, what="--out")
    if args.plot is not None:
        from ..compare_plots import nc_plot_path

        check_writable(args.plot, what="--plot")
        check_writable(nc_plot_path(args.plot), what="--plot")
    if not (args.rtol > 0 and args.rtol < 1):
        raise InputError(f"--rtol: must lie in (0, 1), got {args.rtol!r}")
    paths = output_paths(args.spots)
    spots = read_parquet(paths["spots"], what="spots")
    pairs = read_parquet(paths["pairs"], what="pairs table")
    boxes = read_parquet(paths["boxes"], what="boxes table")
    scene = _scene(args)
    strain = None
    if scene.mechanics.file is not None:
        from ..comparison import mechanics_strain

        strain = mechanics_strain(scene)
    res = run_comparison(
        spots,
        pairs,
        boxes,
        scene,
        annulus_mm=args.annulus_mm,
        window_s=args.window_s,
        start_s=args.start_s,
        fit=args.fit,
        measured_strain=strain,
        rtol=args.rtol,
    )
    prov = provenance(
        command="compare",
        input=str(Path(args.spots).resolve()),
        scene_file=scene.source,
        scene=scene.to_dict(),
        argv=sys.argv[1:],
        summary=res.summary(),
    )
    write_parquet(res.table, args.out, prov)
    if args.plot is not None:
        from ..compare_plots import save_compare_plots

        save_compare_plots(res, args.plot)
    if not args.quiet:
        print(format_summary(res))
    return 0


def format_summary(res) -> str:
    """Human-readable summary of a CompareResult (printed by the command)."""
    lines = [
        f"rate constant C = {res.constant:.6g} ± {res.constant_stderr:.2g} spots/mm²/s per unit fluidity",
        f"chi2 = {res.chi2:.2f} for {res.dof} dof (chi2/dof = {res.chi2_per_dof:.3f}, p = {res.p_value:.3g}); "
        f"deviance = {res.deviance:.2f} (p = {res.deviance_p_value:.3g}); {res.n_bins} bins",
    ]
    if res.fit is not None:
        lines.append("fitted parameters:")
        for nm, v, e in zip(res.fit.names, res.fit.values, res.fit.stderr):
            lines.append(f"  {nm} = {v:.6g} ± {e:.2g}")
        lines.append("  correlation: " + "; ".join(" ".join(f"{c:+.2f}" for c in row) for row in res.fit.correlation))
    if res.slopes is not None:
        lines.append("N_c against strain (regime: measured ± stderr | model):")
        for r in res.slopes.itertuples(index=False):
            if r.slope_measured == r.slope_measured:
                meas = f"{r.slope_measured:.5g} ± {r.stderr_measured:.2g}"
            else:
                meas = (
                    "n/a (no mechanical log)"
                    if res.curves is None or res.curves["strain_measured"].isna().all()
                    else "n/a"
                )
            if r.slope_model == r.slope_model or r.slope_measured == r.slope_measured:
                lines.append(f"  {r.regime}: {meas} | {r.slope_model:.5g}")
    return "\n".join(lines)
