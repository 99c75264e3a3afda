"""dwspipe: Diffusing Wave Spectroscopy of granular and soft glassy materials.

Speckle frames -> g_I correlation maps -> hot spots -> radial densities ->
comparison with a local fluidity model. Public functions are imported lazily
so that ``import dwspipe`` (and the CLI's ``--help``) stay fast.

No submodule shares its name with a public function (``dwspipe.process`` is
the function, defined in :mod:`dwspipe.pipeline`; ``dwspipe.compare`` is
defined in :mod:`dwspipe.comparison`): importing a submodule binds its name on
the package and would shadow a function of the same name.
"""

from __future__ import annotations

import importlib

from ._version import __version__
from .errors import InputError

# public name -> module that defines it
_LAZY = {
    "correlation_map": "correlate",
    "process": "pipeline",
    "Scene": "scene",
    "load_scene": "scene",
    "FrameSequence": "frames",
    "synthesize": "synth",
    "radial_density": "density",
    "cumulative_counts": "density",
    "read_mechanics": "mechanics",
    "compare": "comparison",
    "simulate": "model",
    "ModelParams": "model",
}

__all__ = ["__version__", "InputError", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    if name in ("model",):
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'dwspipe' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
