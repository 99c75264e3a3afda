"""Calibration of the comparison over many synthetic round trips.

For each scene of tests/test_compare_roundtrip.py and each seed: synthesize with
rate C·f(r, t) -> process -> compare; print the fitted constant's pull against
the injected C (and against the effective C after the generator's overlap
rejection), chi2/dof, and the wrong-model p-values. Summary: mean and spread
of the pulls, the fraction of runs within 3 standard errors, mean chi2/dof.

    python benchmarks/compare_roundtrip.py [--seeds N] [--first S] [--overlap defer|reject] [--truth-only] [SCENE ...]
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np


def _sd(x) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else float("nan")


sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_compare_roundtrip import CONSTANT, N_FRAMES, SCENES, SHAPE, make_scene  # noqa: E402

from dwspipe.comparison import compare, run_comparison  # noqa: E402
from dwspipe.density import radial_density  # noqa: E402
from dwspipe.pipeline import boxes_table, prepare, process  # noqa: E402
from dwspipe.synth_model import synthesize_model  # noqa: E402


def one(kind: str, seed: int, folder: Path, overlap: str = "defer") -> dict:
    sc = make_scene(kind)
    C = CONSTANT[kind]
    syn = synthesize_model(
        folder / f"{kind}{seed}",
        scene=sc,
        constant=C,
        n_frames=N_FRAMES,
        shape=SHAPE,
        seed=seed,
        spot_radius_boxes=(1.0, 1.3),
        mechanics=False,
        overlap=overlap,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spots, pairs = process(syn.out_dir, syn.scene_path)
        _, plan = prepare(syn.out_dir, syn.scene_path)
    boxes = boxes_table(plan)
    res = run_comparison(spots, pairs, boxes, plan.scene)
    st = syn.stats
    c_eff = C * st["n_spots"] / st["n_thinned"]  # what was kept of what was drawn
    out = {
        "n": len(spots),
        "truth": st["n_spots"],
        "z": (res.constant - C) / res.constant_stderr,
        "z_eff": (res.constant - c_eff) / res.constant_stderr,
        "chi2_dof": res.chi2_per_dof,
        "dof": res.dof,
        "p": res.p_value,
    }
    if kind == "modulated":
        d = radial_density(spots, pairs, plan.scene, boxes=boxes)
        uni = d[["r_min_mm", "r_max_mm", "t_start_s", "t_end_s"]].assign(density_per_mm2_s=1.0)
        out["p_uniform"] = compare(d, uni).p_value
        out["p_relax"] = run_comparison(spots, pairs, boxes, plan.scene.with_overrides(waveform="none")).p_value
    return out


def one_truth(kind: str, seed: int, overlap: str = "defer") -> dict:
    """The same without speckle and detection: the sampler's truth as the spot table.

    Checks the model integration over the observed region and the statistics
    alone (many seeds in seconds)."""
    import pandas as pd

    from dwspipe.pipeline import Plan
    from dwspipe.synth import AnalysedRegion, sample_spots
    from dwspipe.synth_model import model_rate

    sc = make_scene(kind)
    C = CONSTANT[kind]
    rate, _ = model_rate(sc, constant=C, n_frames=N_FRAMES, shape=SHAPE)
    region = AnalysedRegion.from_scene(SHAPE, sc)
    dt = sc.camera.frame_interval_s
    plan = Plan(
        scene=sc,
        frame_shape=SHAPE,
        dtype="uint16",
        n_frames=N_FRAMES,
        times_s=np.arange(N_FRAMES) * dt,
        active=region.boxes,
        has_scene_file=True,
    )
    boxes = boxes_table(plan)
    k = np.arange(1, N_FRAMES)
    pairs = pd.DataFrame(
        {
            "frame": k,
            "t_s": k * dt,
            "dt_s": dt,
            "excluded": False,
            "missing": False,
            "undefined_boxes": [np.zeros(0, np.int64)] * len(k),
        }
    )
    truth, st = sample_spots(
        region, rate, n_frames=N_FRAMES, frame_interval_s=dt, seed=seed, spot_radius_boxes=(1.0, 1.3), overlap=overlap
    )
    res = run_comparison(truth[["frame", "t_s", "r_mm"]], pairs, boxes, sc)
    return {
        "n": len(truth),
        "truth": len(truth),
        "z": (res.constant - C) / res.constant_stderr,
        "z_eff": (res.constant - C * st["n_spots"] / st["n_thinned"]) / res.constant_stderr,
        "chi2_dof": res.chi2_per_dof,
        "dof": res.dof,
        "p": res.p_value,
    }


def main(n_seeds: int = 10, kinds=None, overlap: str = "defer", first: int = 1, truth_only: bool = False) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for kind in kinds or SCENES:
            rows = []
            t0 = time.perf_counter()
            for seed in range(first, first + n_seeds):
                r = one_truth(kind, seed, overlap) if truth_only else one(kind, seed, Path(tmp), overlap)
                rows.append(r)
                if truth_only and n_seeds > 20:
                    continue
                extra = f" p_uniform={r['p_uniform']:.2g} p_relax={r['p_relax']:.2g}" if "p_uniform" in r else ""
                print(
                    f"{kind:10s} seed {seed:2d}: spots {r['n']:4d} (truth {r['truth']:4d})  z={r['z']:+.2f} "
                    f"z_eff={r['z_eff']:+.2f}  chi2/dof={r['chi2_dof']:.2f} ({r['dof']})  p={r['p']:.3f}{extra}"
                )
            z = np.array([r["z"] for r in rows])
            ze = np.array([r["z_eff"] for r in rows])
            c = np.array([r["chi2_dof"] for r in rows])
            dof = rows[0]["dof"]
            print(
                f"{kind}: z mean {z.mean():+.2f} sd {_sd(z):.2f}, |z|<3 in {np.mean(np.abs(z) < 3):.0%}; "
                f"z_eff mean {ze.mean():+.2f} sd {_sd(ze):.2f}; chi2/dof mean {c.mean():.2f} sd "
                f"{_sd(c):.2f} (expected 1 ± {math.sqrt(2 / dof):.2f}); "
                f"within 1 ± 3·sqrt(2/dof): {np.mean(np.abs(c - 1) < 3 * math.sqrt(2 / dof)):.0%}; "
                f"{(time.perf_counter() - t0) / n_seeds:.1f} s per run"
            )
            if kind == "modulated" and not truth_only:
                pu = np.array([r["p_uniform"] for r in rows])
                pr = np.array([r["p_relax"] for r in rows])
                print(
                    f"  wrong models: uniform p < 0.01 in {np.mean(pu < 0.01):.0%} (max p {pu.max():.2g}); "
                    f"relaxation p < 0.01 in {np.mean(pr < 0.01):.0%} (max p {pr.max():.2g})"
                )


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", help=f"any of {list(SCENES)} (default all)")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first", type=int, default=1, help="first seed (default 1)")
    ap.add_argument(
        "--truth-only",
        action="store_true",
        help="no speckle or detection: compare the sampler's truth directly (fast, many seeds)",
    )
    ap.add_argument("--overlap", default="defer", choices=("defer", "reject"))
    a = ap.parse_args()
    main(a.seeds, a.scenes, a.overlap, a.first, a.truth_only)
