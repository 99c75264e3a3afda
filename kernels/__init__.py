"""Numba kernels of dwspipe: arrays in, arrays out, no I/O, no pandas.

This folder is shipped inside the ``dwspipe`` distribution as
``dwspipe.kernels`` (see ``package-dir`` in ``pyproject.toml``); it imports
nothing from ``dwspipe``. Every kernel is compiled through :func:`jit` so that
caching, GIL release and the fastmath set are decided in one place.
"""

from ._jit import FASTMATH, jit

__all__ = ["FASTMATH", "jit"]
