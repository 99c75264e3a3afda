"""Reading a spots table and resolving the scene for the commands that consume it."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError


def add_spots_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spots", type=Path, help="spots.parquet written by `dwspipe process` (its .pairs/.boxes tables beside it)")
    p.add_argument(
        "--scene",
        type=Path,
        help="scene TOML (default: the scene stored in the spots file); its geometry must match the run's",
    )


def _as_tuple(v) -> tuple[float, ...]:
    return tuple(float(x) for x in (v if isinstance(v, (tuple, list)) else (v,)))


def load_inputs(args: argparse.Namespace, **overrides):
    """``(spots, pairs, boxes, scene)``: the tables, and the run's scene
    (or ``--scene``) with ``overrides`` (None values ignored) applied."""
    from ..density import read_spot_tables, scene_of
    from ..scene import load_scene

    spots, pairs, boxes = read_spot_tables(args.spots)
    run_scene = scene_of(None, spots, pairs)
    if args.scene is not None:
        scene = load_scene(args.scene)
        if run_scene is not None:
            for label, a, b in (
                ("center_px", run_scene.cell.center_px, scene.cell.center_px),
                ("pixel_size_um", run_scene.camera.pixel_size_um, scene.camera.pixel_size_um),
                ("box_px", run_scene.analysis.box_px, scene.analysis.box_px),
            ):
                if a is not None and b is not None and _as_tuple(a) != _as_tuple(b):
                    raise InputError(
                        f"scene file {args.scene}: {label} {b!r} does not match the run that wrote {args.spots} ({a!r})"
                    )
    elif run_scene is not None:
        scene = run_scene
    else:
        from ..scene import Scene

        scene = Scene().validated()
    return spots, pairs, boxes, scene.with_overrides(**overrides)
