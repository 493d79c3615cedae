"""jaxdig: a JAX-vectorised ensemble simulator of a mechanical digger moving
through a dense two-dimensional packing of coarse frictional grains.

The model is that of Gao, Yang, Holcomb and Blawzdziewicz, "Digging through
two-dimensional densely-packed coarse granular media as a critical
phenomenon", as written down in the repository's ``docs/model.md``. The
data flows one way::

    Scene -> make_packings -> run (engine) -> xarray.Dataset -> analysis -> plots

What a user calls is named here (``__all__``) and in the public modules
(``_SUBMODULES``); the rest is internal.

Public names are loaded lazily, so ``import jaxdig.scene`` (and the command
line's ``--help``) does not import JAX.

Importing the numerical core enables JAX's 64-bit mode: the model's default
tolerances (mean energies of 1e-12 per body) need double precision. A scene
with ``numerics.dtype = "float32"`` runs in single precision all the same.
"""

from __future__ import annotations

import importlib

from jaxdig import _xla_flags  # noqa: F401  (XLA CPU flags, before anything imports JAX)

__all__ = [
    # scenes
    "Scene", "SceneError", "preset", "preset_names", "load_scene", "SPEC_READING",
    "PAPER_PROGRAM",
    # running
    "run", "peek", "sweep", "load_sweep", "make_packings", "Packings", "Status",
    # results, and the files other tools read
    "load", "save", "read_ic", "write_ic", "write_xyz",
    # the physics, for checks by hand
    "evaluate_forces", "potential_energy",
]

_LAZY = {
    "Scene": "jaxdig.scene", "SceneError": "jaxdig.scene", "preset": "jaxdig.scene",
    "preset_names": "jaxdig.scene", "load_scene": "jaxdig.scene",
    "SPEC_READING": "jaxdig.scene", "PAPER_PROGRAM": "jaxdig.scene",
    "run": "jaxdig.api", "peek": "jaxdig.api",
    "sweep": "jaxdig.sweeps", "load_sweep": "jaxdig.sweeps",
    "make_packings": "jaxdig.packing", "Packings": "jaxdig.packing", "Status": "jaxdig.status",
    "load": "jaxdig.results", "save": "jaxdig.results",
    "read_ic": "jaxdig.exchange", "write_ic": "jaxdig.exchange", "write_xyz": "jaxdig.exchange",
    "evaluate_forces": "jaxdig.physics", "potential_energy": "jaxdig.physics",
}

#: the public modules, reachable as attributes without an explicit import
#: (``jaxdig.analysis.analyze(ds)``, ``jaxdig.plots.trajectory(ds, 0)``); the
#: modules whose names start with an underscore (``jaxdig._engine``, the
#: compiled program and its host loop) are internal and may change
_SUBMODULES = {"scene", "packing", "physics", "relax", "protocol", "results", "analysis",
               "plots", "exchange", "sweeps", "status", "errors", "worked_case", "cli", "api"}

try:
    from importlib.metadata import version as _version
    __version__ = _version("jaxdig")
except Exception:  # not installed (running from a source tree)
    __version__ = "0.1.0"


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f"jaxdig.{name}")
    raise AttributeError(f"module 'jaxdig' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__) | _SUBMODULES)
