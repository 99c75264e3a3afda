"""The project's single Numba decorator.

All kernels are compiled with ``cache=True`` (compiled code is reused across
processes; set ``NUMBA_CACHE_DIR`` to relocate the cache), ``nogil=True`` (so
a prefetching reader thread keeps running while a kernel computes),
``error_model="numpy"`` (division by zero gives inf/NaN rather than raising)
and an explicit fastmath set.

The fastmath set deliberately leaves out ``nnan`` and ``ninf``: the kernels
rely on NaN meaning "not observed" and on ``x != x`` tests, which those flags
would let LLVM fold away. It also leaves out ``reassoc``, so that sums are
evaluated in program order and results do not depend on vector width.
"""

from __future__ import annotations

import os

# OpenMP threads that spin while waiting (GNU libgomp's default) steal the
# cores that a frame-reader thread and any other process need: on a shared
# 2-core machine every 2-thread kernel call cost ~8 ms whatever its size, and
# 1.6 ms with passive waiting (README, sections correlation and scale).
# libgomp reads this when it is loaded, at the first parallel kernel call, so
# setting it here (every kernel module imports this one) is early enough; a
# value set by the user wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402

#: fastmath flags used by every kernel (no ``nnan``/``ninf``/``reassoc``).
FASTMATH = frozenset({"nsz", "arcp", "contract", "afn"})


def jit(*args, parallel: bool = False, **kwargs):
    """Compile a kernel with the project's options.

    Use as ``@jit`` or ``@jit(parallel=True)``. Extra keyword arguments are
    passed to :func:`numba.njit` (for example explicit signatures). Never pass
    Python callables into cached kernels.
    """
    options = dict(cache=True, nogil=True, error_model="numpy", fastmath=set(FASTMATH))
    options.update(kwargs)
    options["parallel"] = parallel
    if args and callable(args[0]) and len(args) == 1 and not kwargs:
        return numba.njit(**options)(args[0])
    if args:
        return numba.njit(*args, **options)
    return numba.njit(**options)
