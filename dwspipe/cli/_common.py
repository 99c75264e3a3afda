"""Arguments and helpers shared by several commands."""

from __future__ import annotations

import argparse
from pathlib import Path



def add_scene_arguments(p: argparse.ArgumentParser, *, analysis: bool = True) -> None:
    """``--scene`` and one flag per scene key (same name with dashes)."""
    g = p.add_argument_group("scene (flags override the scene file)")
    g.add_argument("--scene", type=Path, help="scene TOML (default: scene.toml next to the frames)")
    g.add_argument("--pixel-size-um", type=float, help="pixel size on the sample surface, um")
    g.add_argument("--frame-interval-s", type=float, help="time between frames, s (default 10)")
    g.add_argument("--frame-times", type=Path, help="CSV of per-frame times, s")
    g.add_argument("--center-px", type=float, nargs=2, metavar=("X", "Y"), help="cell axis, pixels")
    g.add_argument("--r-inner-mm", type=float, help="vane radius R0, mm")
    g.add_argument("--r-outer-mm", type=float, help="cell radius R, mm")
    if analysis:
        g.add_argument("--box-px", type=int, help="correlation box side, pixels (default 16)")
        g.add_argument("--threshold", type=float, help="hot where g_I < threshold (default 0.5)")
        g.add_argument("--min-boxes", type=int, help="smallest hot spot kept, boxes (default 1)")
        g.add_argument("--connectivity", type=int, help="4 or 8 (default 8)")
        g.add_argument("--mask", type=Path, help="mask image: nonzero pixels are analysed")
        g.add_argument("--exclude-fraction", type=float, help="exclude pairs hotter than this (default 0.5)")


_SCENE_FLAGS = (
    "pixel_size_um",
    "frame_interval_s",
    "frame_times",
    "center_px",
    "r_inner_mm",
    "r_outer_mm",
    "box_px",
    "threshold",
    "min_boxes",
    "connectivity",
    "mask",
    "exclude_fraction",
    "annulus_mm",
    "window_s",
    "start_s",
    "modulation_start_s",
)


def scene_overrides(args: argparse.Namespace) -> dict:
    """The scene keys given on the command line (None = not given)."""
    out = {}
    for key in _SCENE_FLAGS:
        value = getattr(args, key, None)
        if value is None:
            continue
        out[key] = tuple(value) if key == "center_px" else value
    return out
