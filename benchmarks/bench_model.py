"""Work-precision of the fluidity-model solver against scipy.integrate.solve_ivp.

Problem: the paper's parameter set (a = 1, s0 = 0.8, delta = 0.005, f_sigma = 0.2,
f0 = 1, R0 = 12.7, R = 50) to t_end. The error of a run is the largest of the
relative errors at t_end of f and gamma at r = R0 and of N_c on 4 Gauss-Legendre
radii (the same radii for every method, so the radial quadrature cancels out),
against a tight reference (dwspipe's direct path at rtol 1e-14, checked against
scipy DOP853 at rtol 1e-13 called once per ramp).

scipy is called the way a user would: one solve_ivp call over [0, t_end] with
the fluidity equation as right-hand side (it steps over the kinks of the
triangular wave without knowing them). dwspipe is timed through
dwspipe.model.simulate (wrapper included), median of repeats.

Also: 500 radii to t = 1e6 with the fast path (and the direct path measured on a
subset, scaled), and the compile time (cold cache, in a subprocess) separately
from the cached load.

Usage::

    NUMBA_CACHE_DIR=$PWD/.numba_cache python benchmarks/bench_model.py [--t-end 1000] [--png bench_model.png] [--quick]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from dwspipe.model import ModelParams, simulate

PAPER = ModelParams(a=1.0, s0=0.8, delta=0.005, f_sigma=0.2, f0=1.0, r_inner=12.7, r_outer=50.0)
N_NODES = 4


def nodes_and_weights(p):
    x, w = np.polynomial.legendre.leggauss(N_NODES)
    h = (p.r_outer - p.r_inner) / 2
    return p.r_inner + h * (x + 1), w * h


def measures(p, f_r0, gamma_r0, int_f_nodes):
    r, w = nodes_and_weights(p)
    return np.array([f_r0, gamma_r0, np.sum(w * r * int_f_nodes)])


def run_dwspipe(p, t_end, rtol, *, fast=True):
    r, _ = nodes_and_weights(p)
    res = simulate(p, times=[t_end], radii=np.concatenate([[p.r_inner], r]), rtol=rtol, n_radial=2, fast=fast)
    return measures(p, res.f[0, 0], res.gamma[0, 0], res.int_f[0, 1:])


def scipy_one_radius(p, r, t_end, rtol, method):
    from scipy.integrate import solve_ivp

    q = (p.r_inner / r) ** 2
    a, s0, d, fs = p.a, p.s0, p.delta, p.f_sigma
    w = 2 * np.pi * fs
    rate = 4 * d * fs

    def rhs(t, z):
        s = s0 + d * (2 / np.pi) * np.arcsin(np.clip(np.sin(w * t), -1.0, 1.0))
        sd = rate if np.cos(w * t) >= 0 else -rate
        sig, sigd = q * s, q * sd
        f = z[0]
        g = sigd + f * sig
        return [-a * (f * f - g * g), f, sig * f]

    sol = solve_ivp(rhs, (0.0, t_end), [p.f0, 0.0, 0.0], method=method, rtol=rtol, atol=rtol * 1e-6)
    f, i_f, j_f = sol.y[:, -1]
    s_end = s0 + d * (2 / np.pi) * np.arcsin(np.clip(np.sin(w * t_end), -1.0, 1.0))
    return f, i_f, q * s_end - q * s0 + j_f, sol.nfev


def run_scipy(p, t_end, rtol, method):
    r, _ = nodes_and_weights(p)
    f0, _, g0, _ = scipy_one_radius(p, p.r_inner, t_end, rtol, method)
    ints = np.array([scipy_one_radius(p, rr, t_end, rtol, method)[1] for rr in r])
    return measures(p, f0, g0, ints)


def timed(fn, *, repeats):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


def error(values, ref):
    return float(np.max(np.abs(values / ref - 1)))


def compile_time():
    """Seconds to import + first call with a cold cache, and with the warm cache (subprocesses)."""
    code = (
        "import time; t0=time.perf_counter();"
        "from dwspipe.model import ModelParams, simulate;"
        "p=ModelParams(a=1,s0=0.8,delta=0.005,f_sigma=0.2,f0=1,r_inner=1,r_outer=2);"
        "simulate(p,times=[1.0,100.0],radii=[1.5]); print(time.perf_counter()-t0)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout)
        warm = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout)
    return cold, warm


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=1000.0)
    ap.add_argument("--png", default="bench_model.png")
    ap.add_argument("--quick", action="store_true", help="fewer tolerances, skip Radau below 1e-8")
    ap.add_argument("--budget-s", type=float, default=20.0, help="stop a scipy sweep after a run this long")
    args = ap.parse_args(argv)
    p, t_end = PAPER, args.t_end

    cold, warm = compile_time()
    print(f"compile: cold cache {cold:.1f} s (import + compile + first call), warm cache {warm:.2f} s")
    run_dwspipe(p, 10.0, 1e-8)  # load compiled code in this process

    ref = run_dwspipe(p, t_end, 1e-14, fast=False)
    ref_check = reference_check(p, t_end, ref)
    print(f"reference: dwspipe direct rtol 1e-14; scipy DOP853 rtol 1e-13 per ramp differs by {ref_check:.1e}")

    rtols = [1e-4, 1e-6, 1e-8, 1e-10, 1e-12] if args.quick else [1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12]
    rows = []
    for rt in rtols:
        for fast, name in ((True, "dwspipe"), (False, "dwspipe direct")):
            vals, sec = timed(lambda: run_dwspipe(p, t_end, rt, fast=fast), repeats=7)
            rows.append((name, rt, error(vals, ref), sec))
    for method in ("LSODA", "DOP853", "Radau"):
        for rt in rtols:
            if args.quick and method == "Radau" and rt < 1e-8:
                break
            vals, sec = timed(lambda: run_scipy(p, t_end, rt, method), repeats=1)
            rows.append((f"scipy {method}", rt, error(vals, ref), sec))
            print(f"  {method} rtol {rt:.0e}: error {rows[-1][2]:.2e}, {sec:.3f} s", flush=True)
            if sec > args.budget_s:
                break

    print()
    print(f"Work-precision, t_end = {t_end:g}, f and gamma at R0 + N_c on {N_NODES} radii (5 radii solved per run)")
    print(f"{'method':<16} {'rtol':>7} {'error':>9} {'time (s)':>10}")
    for name, rt, err, sec in rows:
        print(f"{name:<16} {rt:7.0e} {err:9.2e} {sec:10.5f}")

    # speed ratio at equal error: for each scipy point, the cheapest dwspipe run at least as accurate
    ours = [(e, s) for n, _, e, s in rows if n == "dwspipe"]
    print()
    print("speed-up at equal or better error (dwspipe default vs each scipy run):")
    best_ratio = {}
    for name, rt, err, sec in rows:
        if not name.startswith("scipy"):
            continue
        cands = [s for e, s in ours if e <= err]
        if not cands:
            print(f"  {name} rtol {rt:.0e}: error {err:.1e} (no dwspipe run that coarse)")
            continue
        ratio = sec / min(cands)
        best_ratio.setdefault(rt, []).append((ratio, name))
        print(f"  {name:<13} rtol {rt:.0e} error {err:.1e}: {ratio:9.0f}x")
    # against the fastest scipy method at each error level
    scipy_pts = sorted((e, s, n) for n, _, e, s in rows if n.startswith("scipy"))
    print("against the fastest scipy run reaching each error level:")
    for target in (1e-4, 1e-6, 1e-8, 1e-10):
        s_best = [(s, n) for e, s, n in scipy_pts if e <= target]
        d_best = [s for e, s in ours if e <= target]
        if s_best and d_best:
            s, n = min(s_best)
            print(f"  error <= {target:.0e}: fastest scipy {n} {s:.3f} s, dwspipe {min(d_best) * 1e3:.3f} ms -> {s / min(d_best):.0f}x")
        else:
            print(f"  error <= {target:.0e}: {'no scipy run' if not s_best else 'no dwspipe run'} reaches it")

    # long times: 500 radii to t = 1e6
    radii = np.linspace(p.r_inner, p.r_outer, 500)
    times = np.array([1e3, 1e4, 1e5, 1e6])
    _, fast_s = timed(lambda: simulate(p, times=times, radii=radii), repeats=3)
    sub = radii[::25]
    _, direct_sub = timed(lambda: simulate(p, times=times, radii=sub, n_radial=2, fast=False), repeats=1)
    fa = simulate(p, times=times, radii=sub, n_radial=2)
    di = simulate(p, times=times, radii=sub, n_radial=2, fast=False)
    agree = max(error(fa.f.ravel(), di.f.ravel()), error(fa.int_f.ravel(), di.int_f.ravel()))
    direct_500 = direct_sub * 500 / sub.size
    print()
    print(f"500 radii to t = 1e6 (+ 32 quadrature nodes): fast path {fast_s:.2f} s (median of 3); "
          f"direct path ~{direct_500:.1f} s (measured on {sub.size} radii, scaled) -> {direct_500 / fast_s:.0f}x; "
          f"fast vs direct max rel. difference {agree:.1e}")

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 5), layout="constrained")
        for name in dict.fromkeys(n for n, *_ in rows):
            pts = [(s, e) for n, _, e, s in rows if n == name]
            ax.loglog([s for s, _ in pts], [max(e, 1e-16) for _, e in pts], marker="o", label=name)
        ax.set_xlabel("run time (s)")
        ax.set_ylabel("max relative error of f, gamma, N_c at t_end")
        ax.set_title(f"work-precision, paper parameters, t_end = {t_end:g}")
        ax.legend()
        fig.savefig(args.png, dpi=110)
        plt.close(fig)
        print(f"plot: {args.png}")
    except Exception as exc:  # the table matters more than the plot
        print(f"plot not written: {exc}")


def reference_check(p, t_end, ref):
    """Relative difference between the reference and scipy DOP853 at rtol 1e-13, one call per ramp."""
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
    from naive import model_scipy

    r, _ = nodes_and_weights(p)
    f0, _, g0, _ = model_scipy(p, np.array([t_end]), p.r_inner, rtol=1e-13)
    ints = np.array([model_scipy(p, np.array([t_end]), rr, rtol=1e-13)[1][0] for rr in r])
    return error(measures(p, f0[0], g0[0], ints), ref)


if __name__ == "__main__":
    main()
