"""``dwspipe process FRAMES --out spots.parquet``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import add_scene_arguments, scene_overrides

NAME = "process"
HELP = "frames -> g_I maps -> hot spots (spots.parquet, spots.pairs.parquet, spots.boxes.parquet)"


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by ``process`` and ``process-many``: resume, bad frames, chunks, Dask."""
    g = p.add_argument_group("checkpoints and bad frames")
    g.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed or failed run from its checkpoint (OUT.partial/); refuses if inputs or parameters changed",
    )
    g.add_argument(
        "--skip-bad-frames",
        action="store_true",
        help="mark the two pairs touching an unreadable frame as missing and go on (default: stop with an error)",
    )
    g.add_argument("--chunk-pairs", type=int, help="pairs per checkpointed chunk (default 256; on a cluster, fewer)")
    g.add_argument(
        "--prefetch", type=int, default=None, metavar="N",
        help="frames decoded ahead by a reader thread (0 reads inline; default: 0 for memory-mapped "
        "uncompressed TIFF, 4 otherwise)",
    )
    d = p.add_argument_group("distributed (needs: pip install \"dwspipe[distributed]\")")
    x = d.add_mutually_exclusive_group()
    x.add_argument("--scheduler", metavar="ADDRESS", help="run the chunks on this Dask scheduler (tcp://HOST:PORT)")
    x.add_argument("--workers", type=int, metavar="N", help="run the chunks on a local Dask cluster of N processes")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("frames", help="folder of TIFF/PNG frames, a glob, or a multi-page TIFF stack")
    p.add_argument("--out", type=Path, required=True, help="spots table (Parquet); pairs/boxes tables beside it")
    p.add_argument("--maps", type=Path, help="also save the g_I maps as a float32 TIFF stack")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_run_arguments(p)
    add_scene_arguments(p)


def client_for(args: argparse.Namespace):
    """A context manager yielding the Dask client asked for, or None."""
    import contextlib

    if args.scheduler is None and args.workers is None:
        return contextlib.nullcontext(None)
    from ..distributed import connect

    return connect(scheduler=args.scheduler, workers=args.workers)


def check_run_arguments(args: argparse.Namespace) -> None:
    from ..errors import InputError

    if args.chunk_pairs is not None and args.chunk_pairs < 1:
        raise InputError(f"--chunk-pairs: must be >= 1, got {args.chunk_pairs}")
    if args.prefetch is not None and args.prefetch < 0:
        raise InputError(f"--prefetch: must be >= 0, got {args.prefetch}")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    if getattr(args, "maps", None) is not None and (args.scheduler or args.workers):
        raise InputError("--maps: cannot save g_I maps from a distributed run (drop --maps or --workers/--scheduler)")


def _resume_hint(out: Path):
    """Add to a bad-frame error how to go on from the kept checkpoint."""
    import contextlib

    from ..checkpoint import sidecar_path
    from ..errors import InputError
    from ..frames import BadFrameError

    @contextlib.contextmanager
    def hint():
        try:
            yield
        except BadFrameError as exc:
            side = sidecar_path(out)
            if side.is_dir():
                raise InputError(f"{exc} (progress is kept in {side}: add --skip-bad-frames --resume to go on)") from None
            raise

    return hint()


def run(args: argparse.Namespace) -> int:
    import sys

    from ..io import check_writable
    from ..pipeline import output_paths, process_to_files

    check_run_arguments(args)
    for path in output_paths(args.out).values():
        check_writable(path, what="--out")
    if args.maps is not None:
        check_writable(args.maps, what="--maps")

    def log(msg: str) -> None:
        print(f"dwspipe: {msg}", file=sys.stderr)

    with client_for(args) as client, _resume_hint(args.out):
        paths = process_to_files(
            args.frames,
            args.out,
            args.scene,
            resume=args.resume,
            skip_bad_frames=args.skip_bad_frames,
            client=client,
            chunk_pairs=args.chunk_pairs,
            maps=args.maps,
            progress=not args.quiet,
            prefetch=args.prefetch,
            log=log,
            provenance={"argv": sys.argv[1:]},
            **scene_overrides(args),
        )
    if not args.quiet:
        import pandas as pd

        pairs = pd.read_parquet(paths["pairs"], columns=["excluded", "missing"])
        n_spots = pd.read_parquet(paths["spots"], columns=["frame"]).shape[0]
        n_ex, n_miss = int(pairs["excluded"].sum()), int(pairs["missing"].sum())
        extra = f", {n_miss} missing" if n_miss else ""
        log(f"{n_spots} hot spots in {len(pairs)} pairs ({n_ex} excluded{extra}) -> {paths['spots']}")
    return 0
