"""Parquet with provenance, and atomic writes.

Every table dwspipe writes carries its provenance as JSON under the Parquet
key-value metadata key ``dwspipe`` (package and dependency versions, the run's
parameters, its input, UTC time). Every output is first written to a
temporary name in the destination folder and renamed when complete, so a
crash never leaves a partial file at the destination.
"""

from __future__ import annotations

import contextlib
import functools
import datetime as _dt
import json
import os
import platform
import sys
import tempfile
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

from .errors import InputError

__all__ = [
    "PROVENANCE_KEY",
    "atomic_path",
    "check_writable",
    "provenance",
    "write_parquet",
    "read_parquet",
    "read_provenance",
]

PROVENANCE_KEY = b"dwspipe"

_DEPENDENCIES = (
    "numpy",
    "numba",
    "scipy",
    "pandas",
    "pyarrow",
    "tifffile",
    "opencv-python-headless",
    "scikit-image",
    "matplotlib",
)


@functools.lru_cache(maxsize=None)
def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def provenance(**fields: Any) -> dict[str, Any]:
    """A provenance record: versions, UTC time, and the given fields.

    Examples
    --------
    >>> p = provenance(command="process", input="frames/")
    >>> sorted(p)[:3]
    ['command', 'created_utc', 'dwspipe_version']
    """
    from ._version import __version__

    record: dict[str, Any] = {
        "dwspipe_version": __version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "dependencies": {d: _version(d) for d in _DEPENDENCIES},
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    record.update(fields)
    return record


def check_writable(path: str | Path, *, what: str = "output") -> Path:
    """Check that ``path`` can be created, before any work is done.

    Raises
    ------
    InputError
        If the folder does not exist or is not writable, or ``path`` is a folder.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise InputError(f"{what} {path}: is a directory, expected a file path")
    if not folder.is_dir():
        raise InputError(f"{what} {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{what} {path}: folder {folder} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"{what} {path}: file exists and is not writable")
    return path


def current_umask() -> int:
    """The process's file-creation mask (read without changing it for good)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is untouched.
    The temporary name keeps the suffix so that writers choosing a format by
    extension (matplotlib, tifffile) still work.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent or ".")
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates 0o600; give the result the permissions of an ordinary new file
        os.chmod(tmp_path, 0o666 & ~current_umask())
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def write_parquet(df, path: str | Path, prov: dict[str, Any] | None = None) -> Path:
    """Write ``df`` to Parquet atomically, with ``prov`` as JSON metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    if prov is not None:
        meta[PROVENANCE_KEY] = json.dumps(prov, default=_jsonable).encode()
    table = table.replace_schema_metadata(meta)
    path = Path(path)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_provenance(path: str | Path) -> dict[str, Any]:
    """The provenance record stored in a dwspipe Parquet file ({} if none)."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    raw = meta.get(PROVENANCE_KEY)
    return json.loads(raw) if raw else {}


def read_parquet(path: str | Path, *, what: str = "table"):
    """Read a Parquet file into a DataFrame; ``InputError`` if unreadable."""
    import pandas as pd
    import pyarrow

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} {path}: not found")
    try:
        return pd.read_parquet(path)
    except (pyarrow.ArrowException, OSError, ValueError) as exc:
        raise InputError(f"{what} {path}: not a readable Parquet file ({exc})") from None
