"""``dwspipe process FRAMES --out spots.parquet``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import add_scene_arguments, scene_overrides

NAME = "process"
HELP = "frames -> g_I maps -> hot spots (spots.parquet, spots.pairs.parquet, spots.boxes.parquet)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("frames", help="folder of TIFF/PNG frames, a glob, or a multi-page TIFF stack")
    p.add_argument("--out", type=Path, required=True, help="spots table (Parquet); pairs/boxes tables beside it")
    p.add_argument("--maps", type=Path, help="also save the g_I maps as a float32 TIFF stack")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_scene_arguments(p)


def run(args: argparse.Namespace) -> int:
    import sys

    from ..io import check_writable
    from ..pipeline import boxes_table, prepare, run_provenance, write_outputs, _run, output_paths

    for path in output_paths(args.out).values():
        check_writable(path, what="--out")
    if args.maps is not None:
        check_writable(args.maps, what="--maps")
    seq, plan = prepare(args.frames, args.scene, **scene_overrides(args))
    spots, pairs = _run(seq, plan, progress=not args.quiet, maps=args.maps)
    prov = run_provenance(seq, plan, argv=sys.argv[1:])
    paths = write_outputs(args.out, spots, pairs, boxes_table(plan), prov)
    if not args.quiet:
        n_ex = int(pairs["excluded"].sum())
        print(
            f"dwspipe: {len(spots)} hot spots in {len(pairs)} pairs ({n_ex} excluded) -> {paths['spots']}",
            file=sys.stderr,
        )
    return 0
