"""``dwspipe simulate``: solve the fluidity model across the cell.

Parameters come from a scene (physical values, converted by
:func:`dwspipe.model.params_from_scene`) or from dimensionless flags; flags
override the scene. Outputs: a time-series table (``--out``), f(r, t) profiles
(``--profiles``), the predicted hot-spot density per annulus and window
(``--density``, same columns as the measured radial density) and a figure
(``--plot``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError

NAME = "simulate"
HELP = "solve the local fluidity model across the cell (N_c, strain, f(r), predicted density)"

# physical flags: scene keys (section [protocol], [model], [cell], [density])
_PHYSICAL = (
    ("sigma0_pa", float, "mean stress at the vane, Pa"),
    ("delta_pa", float, "modulation amplitude, Pa"),
    ("f_sigma_hz", float, "modulation frequency, Hz"),
    ("modulation_start_s", float, "time at which the modulation starts, s"),
    ("sigma_d_pa", float, "dynamical threshold sigma_D, Pa"),
    ("time_scale_s", float, "seconds per dimensionless time unit"),
    ("r_inner_mm", float, "vane radius R0, mm"),
    ("r_outer_mm", float, "cell radius R, mm"),
    ("annulus_mm", float, "annulus width of the predicted density, mm (default 5)"),
    ("window_s", float, "time window of the predicted density, s (default 5000)"),
    ("start_s", float, "start of the first window, s (default 0)"),
)
# dimensionless flags: ModelParams fields
_DIMENSIONLESS = (
    ("s0", "mean stress at the vane / sigma_D"),
    ("delta", "modulation amplitude / sigma_D"),
    ("f_sigma", "modulation frequency per time unit"),
    ("r_inner", "vane radius R0 (any length unit)"),
    ("r_outer", "cell radius R (same unit)"),
    ("modulation_start", "dimensionless modulation start"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", type=Path, help="scene TOML with [protocol], [model] and [cell]")
    g = p.add_argument_group("model (shared by both ways of giving parameters)")
    g.add_argument("--a", type=float, help="ageing parameter a (default 1)")
    g.add_argument("--f0", type=float, help="initial fluidity (default 1)")
    g.add_argument("--waveform", choices=("triangular", "sinusoidal", "none"), help="modulation shape")
    g = p.add_argument_group("physical parameters (scene keys; override the scene file)")
    for key, typ, text in _PHYSICAL:
        g.add_argument("--" + key.replace("_", "-"), dest=key, type=typ, help=text)
    g = p.add_argument_group("dimensionless parameters (without a scene, or overriding it)")
    for key, text in _DIMENSIONLESS:
        g.add_argument("--" + key.replace("_", "-"), dest=key, type=float, help=text)
    g = p.add_argument_group("run")
    g.add_argument("--t-end", type=float, help="last dimensionless time (default 1e5)")
    g.add_argument("--t-end-s", type=float, help="last time in seconds (needs a time scale)")
    g.add_argument("--n-times", type=int, default=201, help="number of output times (default 201)")
    g.add_argument("--spacing", choices=("linear", "log"), default="linear", help="output times (default linear)")
    g.add_argument("--n-radii", type=int, default=48, help="radii of the f(r) profiles (default 48)")
    g.add_argument("--rtol", type=float, default=1e-8, help="relative tolerance (default 1e-8)")
    g.add_argument("--n-radial", type=int, default=32, help="Gauss-Legendre nodes for N_c and alpha (default 32)")
    g = p.add_argument_group("outputs")
    g.add_argument("--out", type=Path, help="time series (time, time_s, Nc, alpha, mean_strain) as Parquet")
    g.add_argument("--profiles", type=Path, help="f, int_f, gamma at every (time, radius) as Parquet")
    g.add_argument("--density", type=Path, help="predicted density per annulus and window as Parquet")
    g.add_argument("--plot", type=Path, help="figure (PNG, PDF, ...)")


def _params(args):
    """(ModelParams, scene or None, time_scale_s or None)."""
    from ..model import ModelParams, params_from_scene
    from ..scene import Scene, load_scene

    physical = {k: getattr(args, k) for k, _, _ in _PHYSICAL if getattr(args, k) is not None}
    shared = {k: getattr(args, k) for k in ("a", "f0", "waveform") if getattr(args, k) is not None}
    dimless = {k: getattr(args, k) for k, _ in _DIMENSIONLESS if getattr(args, k) is not None}
    density_keys = {"annulus_mm", "window_s", "start_s"}
    uses_scene = args.scene is not None or bool(set(physical) - density_keys - {"time_scale_s"})
    if uses_scene:
        scene = load_scene(args.scene) if args.scene is not None else Scene().validated()
        scene = scene.with_overrides(**physical, **shared)
        params = params_from_scene(scene)
        if dimless:
            params = params.replace(**dimless)
        return params, scene, scene.model.time_scale_s
    missing = [f"--{k.replace('_', '-')}" for k in ("s0", "r_inner", "r_outer") if k not in dimless]
    if missing:
        raise InputError(f"give --scene or the dimensionless parameters ({', '.join(missing)} missing)")
    scene = Scene().with_overrides(**{k: v for k, v in physical.items() if k in density_keys})
    values = {"a": 1.0, "f0": 1.0, "delta": 0.0, "f_sigma": 0.0, "waveform": "triangular"}
    values.update(shared)
    values.update(dimless)
    return ModelParams(**values), scene, physical.get("time_scale_s")


def _times(args, time_scale_s):
    import numpy as np

    if args.t_end is not None and args.t_end_s is not None:
        raise InputError("give --t-end or --t-end-s, not both")
    if args.t_end_s is not None:
        if time_scale_s is None:
            raise InputError("--t-end-s needs a time scale ([model] time_scale_s or --time-scale-s)")
        t_end = args.t_end_s / time_scale_s
    else:
        t_end = 1e5 if args.t_end is None else args.t_end
    if not (np.isfinite(t_end) and t_end > 0):
        raise InputError(f"the last time must be a positive number, got {t_end}")
    if args.n_times < 2:
        raise InputError(f"--n-times must be >= 2, got {args.n_times}")
    if args.spacing == "linear":
        return np.linspace(0.0, t_end, args.n_times)
    return np.concatenate([[0.0], np.geomspace(t_end * 1e-4, t_end, args.n_times - 1)])


def _print_table(series, result, stream) -> None:
    import numpy as np

    n = len(series)
    rows = np.unique(np.linspace(0, n - 1, min(n, 11)).round().astype(int))
    print(f"{'time':>12} {'time_s':>12} {'N_c':>14} {'mean_strain':>14}", file=stream)
    for i in rows:
        r = series.iloc[i]
        print(f"{r.time:12.5g} {r.time_s:12.5g} {r.Nc:14.6g} {r.mean_strain:14.6g}", file=stream)
    for line in result.messages():
        print(line, file=stream)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..io import atomic_path, check_writable, provenance, write_parquet
    from ..model import predicted_density, simulate

    outputs = [(args.out, "--out"), (args.profiles, "--profiles"), (args.density, "--density"), (args.plot, "--plot")]
    for path, what in outputs:
        if path is not None:
            check_writable(path, what=what)
    if args.n_radii < 2:
        raise InputError(f"--n-radii must be >= 2, got {args.n_radii}")
    params, scene, time_scale_s = _params(args)
    times = _times(args, time_scale_s)
    radii = np.linspace(params.r_inner, params.r_outer, args.n_radii)
    result = simulate(params, times=times, radii=radii, rtol=args.rtol, n_radial=args.n_radial)
    reference = None
    if args.plot is not None and params.modulated:
        reference = simulate(
            params.replace(waveform="none"), times=times, radii=radii, rtol=args.rtol, n_radial=args.n_radial
        )
    series = result.series_frame()
    series.insert(1, "time_s", times * time_scale_s if time_scale_s is not None else np.nan)
    density = None
    if args.density is not None or args.plot is not None:
        scale = 1.0 if time_scale_s is None else time_scale_s
        opts = scene.density
        r_edges = np.arange(params.r_inner, params.r_outer, opts.annulus_mm)
        r_edges = np.append(r_edges, params.r_outer) if r_edges[-1] < params.r_outer else r_edges
        t_last = times[-1] * scale
        t_edges = np.arange(opts.start_s, t_last + 1e-9 * opts.window_s, opts.window_s)
        t_edges = t_edges[t_edges >= 0]
        if t_edges.size >= 2:
            density = predicted_density(params, r_edges=r_edges, t_edges=t_edges, time_scale_s=scale, rtol=args.rtol)
        elif args.density is not None:
            raise InputError(
                f"--density: no complete window of {opts.window_s} s between {opts.start_s} s and {t_last:g} s"
            )
    prov = provenance(
        command="simulate",
        params=dict(vars(params)),
        time_scale_s=time_scale_s,
        scene=None if scene is None else scene.to_dict(),
        rtol=args.rtol,
        n_radial=args.n_radial,
    )
    figure = None
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..model_plots import plot_model_overview

        axes = plot_model_overview(result, reference=reference, density=density)
        figure = axes[0].figure
    # everything is computed: write the outputs (each atomically)
    try:
        if args.out is not None:
            write_parquet(series, args.out, prov)
        if args.profiles is not None:
            write_parquet(result.profiles_frame(), args.profiles, prov)
        if args.density is not None:
            write_parquet(density, args.density, prov)
        if figure is not None:
            with atomic_path(args.plot) as tmp:
                figure.savefig(tmp, dpi=110)
    finally:
        if figure is not None:
            plt.close(figure)
    _print_table(series, result, sys.stdout)
    return 0
