"""``dwspipe process-many EXPERIMENT_DIRS... --out-dir results/``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import add_scene_arguments, scene_overrides
from .process import add_run_arguments, check_run_arguments, client_for

NAME = "process-many"
HELP = "process many experiments (EXP/frames/ or EXP/ itself, each with its scene.toml) into OUT_DIR/EXP.parquet"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "experiments",
        nargs="+",
        type=Path,
        metavar="EXPERIMENT_DIR",
        help="experiment folder: frames in EXP/frames/ if it exists, else in EXP/; scene in EXP/scene.toml "
        "(or next to the frames)",
    )
    p.add_argument("--out-dir", type=Path, required=True, help="folder for EXP.parquet (+ .pairs/.boxes) per experiment")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_run_arguments(p)
    add_scene_arguments(p)
    for action in p._actions:  # --scene means a fallback here
        if action.dest == "scene":
            action.help = "scene TOML for experiments that have no scene.toml of their own"


def experiment_inputs(exp: Path) -> tuple[Path, Path | None]:
    """``(frames, scene file or None)`` of an experiment folder."""
    from ..errors import InputError
    from ..scene import find_scene

    if not exp.is_dir():
        raise InputError(f"experiment {exp}: not a folder")
    frames = exp / "frames" if (exp / "frames").is_dir() else exp
    scene = exp / "scene.toml" if (exp / "scene.toml").is_file() else find_scene(frames)
    return frames, scene


def run(args: argparse.Namespace) -> int:
    import sys
    import warnings

    from ..errors import DwspipeWarning, InputError
    from ..io import check_writable
    from ..pipeline import process_to_files

    check_run_arguments(args)
    if not args.out_dir.is_dir():
        try:
            args.out_dir.mkdir(parents=True)
        except OSError as exc:
            raise InputError(f"--out-dir {args.out_dir}: cannot create it ({exc})") from None
    names: dict[str, Path] = {}
    for exp in args.experiments:
        name = exp.resolve().name
        if name in names:
            raise InputError(f"experiments {names[name]} and {exp}: same name {name!r}, outputs would collide")
        names[name] = exp
    overrides = scene_overrides(args)

    def log(msg: str) -> None:
        print(f"dwspipe: {msg}", file=sys.stderr)

    failed: list[tuple[Path, str]] = []
    with client_for(args) as client:
        for i, (name, exp) in enumerate(names.items(), 1):
            out = args.out_dir / f"{name}.parquet"
            log(f"[{i}/{len(names)}] {exp} -> {out}")
            try:
                frames, scene = experiment_inputs(exp)
                check_writable(out, what="--out-dir")
                with warnings.catch_warnings():
                    warnings.simplefilter("always", DwspipeWarning)
                    process_to_files(
                        frames,
                        out,
                        scene if scene is not None else args.scene,
                        resume=args.resume,
                        skip_bad_frames=args.skip_bad_frames,
                        client=client,
                        chunk_pairs=args.chunk_pairs,
                        progress=not args.quiet,
                        prefetch=args.prefetch,
                        log=lambda m, name=name: log(f"{name}: {m}"),
                        provenance={"argv": sys.argv[1:], "experiment": str(exp)},
                        **overrides,
                    )
            except Exception as exc:  # noqa: BLE001 - report and continue with the next experiment
                msg = str(exc) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
                log(f"{exp}: FAILED: {msg}")
                failed.append((exp, msg))
    n_ok = len(names) - len(failed)
    log(f"{n_ok} of {len(names)} experiments processed into {args.out_dir}")
    if failed:
        for exp, msg in failed:
            print(f"dwspipe: error: {exp}: {msg}", file=sys.stderr)
        return 1
    return 0
