"""Checkpoints of a processing run: a sidecar folder of per-chunk Parquet parts.

A checkpointed run (``dwspipe process``, :func:`dwspipe.pipeline.process_to_files`)
keeps its progress in a sidecar folder next to the output, ``<out>.partial/``::

    spots.parquet.partial/
        manifest.json               what the run is: plan fingerprint, inputs, chunks
        chunk-000000.spots.parquet  spots of chunk 0
        chunk-000000.pairs.parquet  pairs of chunk 0, written last: the chunk is done
        chunk-000000.maps.tif       g_I maps of chunk 0 (only with --maps)
        ...

Every file is written to a temporary name and renamed, so a run killed at any
moment (SIGKILL included) leaves only whole parts; a chunk counts as done
when its pairs part exists. ``--resume`` checks the manifest against the new
run (the plan's fingerprint and the size and modification time of every input
file) and refuses with :class:`~dwspipe.errors.InputError` when they differ.
At the end the parts are consolidated into the final tables, each written
atomically, and the sidecar is removed.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pandas as pd

from .errors import InputError
from .io import atomic_path, write_parquet

__all__ = ["Checkpoint", "sidecar_path", "input_files"]

MANIFEST_VERSION = 1


def sidecar_path(out: str | Path) -> Path:
    """The checkpoint folder of output ``out``: ``<out>.partial``."""
    out = Path(out)
    return out.with_name(out.name + ".partial")


def input_files(seq, plan) -> list[list]:
    """``[[path, size, mtime_ns], ...]`` of every file the run reads (frames, mask, frame times)."""
    files = [Path(f) for f in seq.files] if seq.files else [Path(seq.source)]
    extra = [plan.scene.analysis.mask, plan.scene.camera.frame_times]
    files += [Path(p) for p in extra if p]
    out = []
    for f in files:
        try:
            st = f.stat()
            out.append([str(f.resolve()), st.st_size, st.st_mtime_ns])
        except OSError:
            out.append([str(f.resolve()), None, None])
    return out


def _jsonable(obj):
    return json.loads(json.dumps(obj, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


class Checkpoint:
    """The sidecar checkpoint folder of one output.

    Parameters
    ----------
    out : str or Path
        The run's spots table; the sidecar is ``<out>.partial/``.
    """

    def __init__(self, out: str | Path):
        self.out = Path(out)
        self.path = sidecar_path(out)

    # -- state -------------------------------------------------------------
    @property
    def manifest_path(self) -> Path:
        return self.path / "manifest.json"

    def exists(self) -> bool:
        return self.manifest_path.is_file()

    def manifest(self) -> dict:
        try:
            return json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"--resume: checkpoint {self.manifest_path} is unreadable ({exc})") from None

    def part(self, i: int, table: str) -> Path:
        suffix = "tif" if table == "maps" else "parquet"
        return self.path / f"chunk-{i:06d}.{table}.{suffix}"

    def done(self, n_chunks: int) -> set[int]:
        """Indices of the chunks whose parts are complete."""
        return {i for i in range(n_chunks) if self.part(i, "pairs").is_file()}

    # -- writing -----------------------------------------------------------
    def start(self, manifest: dict) -> None:
        """Replace any existing sidecar by an empty one holding ``manifest``."""
        self.remove()
        self.path.mkdir(parents=True)
        self.write_manifest(manifest)

    def write_manifest(self, manifest: dict) -> None:
        """Write (or replace) the manifest atomically."""
        with atomic_path(self.manifest_path) as tmp:
            tmp.write_text(json.dumps(_jsonable(manifest), indent=1), encoding="utf-8")

    def check(self, manifest: dict) -> dict:
        """Compare the stored manifest with this run's; return the stored one.

        Raises
        ------
        InputError
            If the checkpoint was made with other inputs or parameters.
        """
        old = self.manifest()
        new = _jsonable(manifest)
        if old.get("version") != MANIFEST_VERSION:
            raise InputError(f"--resume: checkpoint {self.path} has an unknown format; run without --resume")
        differ = [k for k in ("fingerprint", "inputs", "maps") if old.get(k) != new.get(k)]
        if old.get("skip_bad_frames") and not new.get("skip_bad_frames"):
            differ.append("skip_bad_frames")
        if differ:
            raise InputError(
                f"--resume: checkpoint {self.path} was made with different inputs or parameters "
                f"({', '.join(differ)} differ); run without --resume to start again"
            )
        return old

    def write(self, i: int, spots: pd.DataFrame, pairs: pd.DataFrame) -> None:
        """Write the parts of chunk ``i``; the pairs part (the 'done' mark) last."""
        write_parquet(spots, self.part(i, "spots"))
        write_parquet(pairs, self.part(i, "pairs"))

    def read(self, i: int) -> tuple[pd.DataFrame, pd.DataFrame]:
        try:
            return pd.read_parquet(self.part(i, "spots")), pd.read_parquet(self.part(i, "pairs"))
        except (OSError, ValueError) as exc:
            raise InputError(f"checkpoint {self.path}: part {i} is unreadable ({exc}); run without --resume") from None

    def remove(self) -> None:
        if self.path.is_dir():
            shutil.rmtree(self.path)
        elif self.path.exists():
            os.unlink(self.path)
