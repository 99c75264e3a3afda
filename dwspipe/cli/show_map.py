"""``dwspipe show-map frames/ --frame K --plot map.png``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import add_scene_arguments, scene_overrides

NAME = "show-map"
HELP = "draw the g_I map of one pair with its hot spots outlined and the non-analysed region shaded"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("frames", help="folder of TIFF/PNG frames, a glob, or a multi-page TIFF stack")
    p.add_argument("--frame", type=int, required=True, help="K: the pair (frame K-1, frame K)")
    p.add_argument("--plot", type=Path, required=True, help="output image (.png, .svg or .pdf)")
    add_scene_arguments(p)


def run(args: argparse.Namespace) -> int:
    import sys

    from ..plots import check_plot_path, plot_gi_map, save_figure
    from ..pipeline import pair_map

    check_plot_path(args.plot)
    overrides = scene_overrides(args)
    gI, labels, spots, analysed, box = pair_map(args.frames, args.frame, args.scene, **overrides)
    ax = plot_gi_map(gI, labels=labels, analysed=analysed, box_px=box)
    ax.set_title(f"pair {args.frame - 1}–{args.frame}: {len(spots)} hot spots")
    save_figure(ax.figure, args.plot)
    print(f"dwspipe: pair {args.frame}: {len(spots)} hot spots -> {args.plot}", file=sys.stderr)
    return 0
