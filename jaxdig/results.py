"""Results: the ensemble record as an :class:`xarray.Dataset`, netCDF in and
out (the engine's checkpoints: :mod:`jaxdig._checkpoint_io`, re-exported here).

This is the only module where the engine meets xarray (STYLE 5): the engine
hands over a plain dict of numpy arrays, :func:`to_dataset` turns it into a
self-describing dataset, and :func:`save` / :func:`load` write and read it as
netCDF-4. The module imports numpy, xarray and the pure-Python parts of
jaxdig only, never JAX.

The dataset (format version :data:`FORMAT_VERSION`)
---------------------------------------------------
Dimensions: ``realisation`` (R), ``bump`` (B, the most bumps any realisation
recorded; bump 0 is the initial relaxation), ``grain`` (N), ``slot`` (M, the
most grains captured at one bump) and ``xy`` (``"x"``, ``"y"``: lab-frame
components, except ``push_displacement``, whose x and y are along and across
the digger's heading).

Per bump (``realisation, bump[, ...]``), docs/model.md §5-6: ``digger_position``,
``bump_kind``, ``n_ejected``, ``ejected_grains`` (``slot``), ``n_push``,
``relax_steps``, ``pe``, ``ke``, ``resistance_force``, ``resistance_abs``,
``push_displacement``, ``relax_status``; an automated scene's results
(docs/model.md §5.3) add ``heading_angle`` (Theta) and ``bump_phase``.
A scene with several diggers (``digger.others``, docs/model.md §5.4) adds a
``digger`` dimension to the per-digger variables (:data:`PER_DIGGER`: the
digger's track, bump kinds, which may then be ``held``, captures, pushes,
forces, its start, end and totals) and ``digger_status`` (realisation,
digger), each digger's stop code.
Per grain (``realisation, grain[, xy]``): ``initial_positions``,
``diameters``, ``final_positions``, ``eject_count``.
Per realisation: ``status``, ``stop_reason`` (the status as a name),
``n_bumps``, ``n_push_total``, ``n_eject_total``, ``travel``,
``initial_digger_position``, ``final_digger_position``, ``packing_phi``,
``packing_max_overlap``; and the scalar ``wall_time``.

Padding: realisation r recorded ``n_bumps[r]`` bumps, so per-bump entries at
``bump >= n_bumps[r]`` are padding: NaN in float variables, -1 in integer ones
(``bump_kind`` and ``relax_status`` included); ``ejected_grains`` is also -1
in the slots beyond ``n_ejected``. Each padded variable says so in its
``_FillValue`` attribute, and :func:`valid_bumps` gives the mask. Two values
that are not padding: ``resistance_force`` and ``resistance_abs`` are NaN on
bumps that made no push, and ``push_displacement`` is 0 there.

Every variable carries CF attributes ``units`` (``d_s``, ``eps``, ``eps/d_s``,
``steps``, ``s``, or ``1`` for counts, indices, codes and fractions) and
``long_name``; the code variables carry ``flag_values`` and
``flag_meanings``. Global attributes hold the scene (``scene_json``, exact,
read back by :func:`scene_of`; and ``scene.<section>.<field>`` scalars for
browsing), the ``seed``, library versions and the creation time.

Files are written with fill values left undecoded: :func:`load` opens them with
``mask_and_scale=False``, so integer variables stay integers with -1 padding
(a decoded -1 would turn them into floats) and a saved dataset loads back
identical.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import threading
from importlib.metadata import PackageNotFoundError, version as _dist_version
from numbers import Integral, Real
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import xarray as xr

from jaxdig._checkpoint_io import (CHECKPOINT_VERSION, RUN_CHECKPOINT_KEYS,  # noqa: F401
                                  atomic_write, load_checkpoint, load_run_checkpoints, reason,
                                  save_checkpoint)
from jaxdig.errors import JaxdigError
from jaxdig.scene import Scene
from jaxdig.status import (BUMP_KIND_NAMES, DIGGER_BUMP_KIND_NAMES, MOVE_PHASE_NAMES, STOP_REASONS,
                           BumpKind, Status)

__all__ = [
    "FORMAT_VERSION", "BUMP_PUSH", "BUMP_EJECTION", "BUMP_INITIAL", "BUMP_KINDS",
    "VARIABLES", "to_dataset", "save", "load", "scene_of", "valid_bumps", "compact",
    "save_checkpoint", "load_checkpoint",
]

#: Version of the dataset layout; :func:`load` refuses files from a newer one.
FORMAT_VERSION = 1

#: the ``bump_kind`` codes (:class:`jaxdig.status.BumpKind`, which the engine writes)
BUMP_PUSH, BUMP_EJECTION, BUMP_INITIAL = BumpKind.PUSH, BumpKind.EJECTION, BumpKind.INITIAL
BUMP_KINDS = {int(k): name for k, name in BUMP_KIND_NAMES.items()}
MOVE_PHASES = {int(k): name for k, name in MOVE_PHASE_NAMES.items()}

_PADDING = -1
_PER_BUMP = ("realisation", "bump")

# name: (dims, dtype, units, long_name, padding, extra attributes)
# padding None: the variable has no padded entries and no _FillValue.
VARIABLES: dict[str, tuple] = {
    "status": (("realisation",), "int32", "1",
               "why the realisation stopped (jaxdig.status.Status code)", None,
               {"flag_values": np.array(list(STOP_REASONS), np.int32),
                "flag_meanings": " ".join(STOP_REASONS.values())}),
    "n_bumps": (("realisation",), "int32", "1",
                "bumps recorded, bump 0 (the initial relaxation) included", None, {}),
    "digger_position": ((*_PER_BUMP, "xy"), "float64", "d_s",
                        "relaxed digger centre after the bump, lab frame, unwrapped", np.nan, {}),
    "bump_kind": (_PER_BUMP, "int8", "1", "kind of bump", _PADDING,
                  {"flag_values": np.array(list(BUMP_KINDS), np.int8),
                   "flag_meanings": " ".join(BUMP_KINDS.values())}),
    "n_ejected": (_PER_BUMP, "int32", "1", "grains captured and ejected at this bump", _PADDING, {}),
    "ejected_grains": ((*_PER_BUMP, "slot"), "int32", "1",
                       "indices of the grains captured at this bump", _PADDING,
                       {"comment": "-1 in the slots beyond n_ejected and on padded bumps"}),
    "n_push": (_PER_BUMP, "int32", "1", "pushes so far, this bump included", _PADDING, {}),
    "relax_steps": (_PER_BUMP, "int32", "steps",
                    "integration steps of the relaxation after this bump", _PADDING, {}),
    "pe": (_PER_BUMP, "float64", "eps",
           "mean potential energy per body at the end of the relaxation", np.nan, {}),
    "ke": (_PER_BUMP, "float64", "eps",
           "mean kinetic energy per body at the end of the relaxation", np.nan, {}),
    "resistance_force": ((*_PER_BUMP, "xy"), "float64", "eps/d_s",
                         "net force of the grains on the digger right after the push "
                         "(resistance force f_R), lab frame", np.nan,
                         {"comment": "NaN on bumps that made no push"}),
    "resistance_abs": ((*_PER_BUMP, "xy"), "float64", "eps/d_s",
                       "sums over contacts of the absolute x and y components of the "
                       "grains' force on the digger right after the push", np.nan,
                       {"comment": "NaN on bumps that made no push"}),
    "push_displacement": ((*_PER_BUMP, "xy"), "float64", "d_s",
                          "drawn push of the digger in its heading frame", np.nan,
                          {"comment": "x along the heading, y across it (+90 degrees); "
                                      "0 on ejection bumps and on bump 0"}),
    "relax_status": (_PER_BUMP, "int32", "1",
                     "status of the relaxation after this bump (jaxdig.status.Status code)",
                     _PADDING,
                     {"flag_values": np.array(list(STOP_REASONS), np.int32),
                      "flag_meanings": " ".join("ok" if code == Status.RUNNING else name
                                                for code, name in STOP_REASONS.items())}),
    "initial_positions": (("realisation", "grain", "xy"), "float64", "d_s",
                          "grain centres of the packing as generated, before bump 0", None, {}),
    "initial_digger_position": (("realisation", "xy"), "float64", "d_s",
                                "digger centre of the packing as generated, before bump 0",
                                None, {}),
    "diameters": (("realisation", "grain"), "float64", "d_s", "grain diameter", None, {}),
    "final_positions": (("realisation", "grain", "xy"), "float64", "d_s",
                        "grain centres at the end of the realisation", None, {}),
    "final_digger_position": (("realisation", "xy"), "float64", "d_s",
                              "digger centre at the end of the realisation, unwrapped", None, {}),
    "eject_count": (("realisation", "grain"), "int32", "1",
                    "times the grain was captured and ejected", None, {}),
    "n_push_total": (("realisation",), "int32", "1", "total pushes N_push^tot", None, {}),
    "n_eject_total": (("realisation",), "int32", "1",
                      "total grains ejected N_eject^tot", None, {}),
    "total_steps": (("realisation",), "int64", "steps",
                    "integration steps over all relaxations", None, {}),
    "travel": (("realisation",), "float64", "d_s",
               "final displacement of the digger along its heading", None, {}),
    "packing_phi": (("realisation",), "float64", "1",
                    "area fraction phi_2D of the packing, digger area excluded", None, {}),
    "packing_max_overlap": (("realisation",), "float64", "d_s",
                            "largest overlap left in the generated packing", None, {}),
    "wall_time": ((), "float64", "s", "wall-clock time of the run", None, {}),
}

#: the kept configurations, present only in the results of a scene with
#: ``numerics.frames_every > 0`` (same layout as :data:`VARIABLES`); frames
#: are padded beyond each realisation's last one (frame_bump -1, NaN)
FRAME_VARIABLES: dict[str, tuple] = {
    "frame_bump": (("realisation", "frame"), "int32", "1",
                   "bump whose relaxed configuration the frame holds", _PADDING,
                   {"comment": "every bump that is a multiple of numerics.frames_every, and "
                               "every ejection event"}),
    "frame_positions": (("realisation", "frame", "grain", "xy"), "float64", "d_s",
                        "relaxed grain centres after the frame's bump", np.nan, {}),
    "frame_digger_position": (("realisation", "frame", "xy"), "float64", "d_s",
                              "relaxed digger centre after the frame's bump, unwrapped",
                              np.nan, {}),
}

#: what an automated scene (``protocol.kind = "automated"``, docs/model.md
#: §5.3) records of each bump besides :data:`VARIABLES`, present only in
#: its results (same layout)
AUTOMATED_VARIABLES: dict[str, tuple] = {
    "heading_angle": (_PER_BUMP, "float64", "degree",
                      "heading Theta of the bump's move, from digger.heading", np.nan,
                      {"comment": "Theta = theta_1 + theta_2; bump 0 faces Theta = 0"}),
    "bump_phase": (_PER_BUMP, "int8", "1", "move of the automated digger", _PADDING,
                   {"flag_values": np.array(list(MOVE_PHASES), np.int8),
                    "flag_meanings": " ".join(MOVE_PHASES.values())}),
}

#: what a scene with several diggers (``digger.others``, docs/model.md §5.4)
#: records beside :data:`VARIABLES`, present only in its results; those
#: results also put a ``digger`` dimension on :data:`PER_DIGGER`
DIGGER_VARIABLES: dict[str, tuple] = {
    "digger_status": (("realisation", "digger"), "int32", "1",
                      "why each digger stopped (jaxdig.status.Status code)", None,
                      {"flag_values": np.array(list(STOP_REASONS), np.int32),
                       "flag_meanings": " ".join(STOP_REASONS.values()),
                       "comment": "running: still digging when the run stopped"}),
}

#: the variables that hold one entry per digger in the results of a scene
#: with several diggers (docs/model.md §5.4): a ``digger`` dimension after
#: ``realisation`` and ``bump`` (or ``frame``); digger 0 is the main
#: ``[digger]``, digger k the (k-1)-th of ``digger.others``
PER_DIGGER = ("digger_position", "bump_kind", "n_ejected", "ejected_grains", "n_push",
              "resistance_force", "resistance_abs", "push_displacement",
              "initial_digger_position", "final_digger_position", "n_push_total",
              "n_eject_total", "travel", "frame_digger_position")

#: the variables a record may hold beyond :data:`VARIABLES`, by group: all
#: of a group or none
OPTIONAL_GROUPS = (FRAME_VARIABLES, AUTOMATED_VARIABLES, DIGGER_VARIABLES)


def _per_digger(dims: tuple) -> tuple:
    """``dims`` with ``digger`` after ``realisation`` and ``bump`` / ``frame``."""
    at = 1 + sum(d in ("bump", "frame") for d in dims[1:2])
    return dims[:at] + ("digger",) + dims[at:]


def _several(name: str, entry: tuple) -> tuple:
    """A variable's description in the results of several diggers."""
    dims, dtype, units, long_name, fill, extra = entry
    if name not in PER_DIGGER:
        return entry
    if name == "bump_kind":
        kinds = {int(k): v for k, v in DIGGER_BUMP_KIND_NAMES.items()}
        extra = {**extra, "flag_values": np.array(list(kinds), np.int8),
                 "flag_meanings": " ".join(kinds.values())}
    return (_per_digger(dims), dtype, units, long_name, fill, extra)

_COORD_ATTRS = {
    "realisation": {"units": "1", "long_name": "realisation index"},
    "bump": {"units": "1", "long_name": "bump index (0 = the initial relaxation)"},
    "grain": {"units": "1", "long_name": "grain index"},
    "slot": {"units": "1", "long_name": "slot in the list of grains captured at one bump"},
    "xy": {"long_name": "lab-frame component"},
    "frame": {"units": "1", "long_name": "kept configuration"},
    "digger": {"units": "1", "long_name": "digger index (0: the main digger, k: "
                                          "digger.others[k - 1])"},
}

_PADDING_NOTE = (
    "per-bump variables are padded beyond n_bumps[realisation]: NaN in floats, -1 in "
    "integers (see each _FillValue); ejected_grains is -1 beyond n_ejected")

_VERSIONED = ("jaxdig", "jax", "jax-md", "numpy", "xarray", "netCDF4")


# --------------------------------------------------------------------------
# record -> Dataset
# --------------------------------------------------------------------------

def to_dataset(record: Mapping[str, Any], scene: Scene, *, seed: int,
               extra_attrs: Mapping[str, Any] | None = None) -> xr.Dataset:
    """The engine's record as a self-describing dataset (layout: module docstring).

    Args:
      record: numpy arrays keyed by the names of :data:`VARIABLES` (without
        ``stop_reason``, which is derived from ``status``) plus ``realisation``
        [R], the realisation indices. Shapes: [R], [R, B], [R, B, 2],
        [R, B, M], [R, N], [R, N, 2] as the variables' dims say; ``wall_time``
        a scalar. Per-bump arrays padded beyond ``n_bumps`` (NaN / -1).
      scene: the scene that was run.
      seed: the ensemble's random seed.
      extra_attrs: more global attributes (device, strategy...); they are
        converted to netCDF attribute types like the rest.

    Returns:
      The dataset, with the attributes and dtypes it will have after
      :func:`save` and :func:`load`.

    Raises:
      ValueError: a key is missing or unknown, or an array has the wrong shape
        or values its dtype cannot hold.
    """
    names = set(VARIABLES) | {"realisation"}
    optional = []
    for group in OPTIONAL_GROUPS:
        present = [name for name in group if name in record]
        if present and len(present) != len(group):
            raise ValueError(f"record has {', '.join(present)} but not all of "
                             f"{', '.join(group)}")
        optional += present
    framed = [name for name in FRAME_VARIABLES if name in record]
    missing = sorted(names - set(record))
    unknown = sorted(set(record) - names - set(optional))
    if missing:
        raise ValueError(f"record is missing {', '.join(missing)}")
    if unknown:
        raise ValueError(f"record has unknown entries {', '.join(unknown)}; "
                         f"describe them in jaxdig.results.VARIABLES first")

    realisation = _cast("realisation", record["realisation"], "int32")
    if realisation.ndim != 1:
        raise ValueError(f"record['realisation']: must be 1-D, got shape {realisation.shape}")
    described = {**VARIABLES, **{name: group[name] for group in OPTIONAL_GROUPS
                                 for name in group if name in optional}}
    several = "digger_status" in record
    if several:
        described = {name: _several(name, entry) for name, entry in described.items()}
    sizes = {
        "realisation": realisation.shape[0],
        "bump": _size(record, "bump_kind", 1, described),
        "grain": _size(record, "diameters", 1, described),
        "slot": _size(record, "ejected_grains", 3 if several else 2, described),
        "xy": 2,
    }
    if several:
        sizes["digger"] = _size(record, "digger_status", 1, described)
    if framed:
        sizes["frame"] = _size(record, "frame_bump", 1, described)
    data_vars = {}
    for name, (dims, dtype, units, long_name, fill, extra) in described.items():
        values = _cast(name, record[name], dtype)
        want = tuple(sizes[d] for d in dims)
        if values.shape != want:
            shown = ", ".join(f"{d}={sizes[d]}" for d in dims) or "a scalar"
            raise ValueError(f"record[{name!r}]: shape {values.shape}, expected ({shown})")
        attrs = {"units": units, "long_name": long_name}
        if fill is not None:
            attrs["_FillValue"] = np.array(fill, dtype=dtype)[()]
        attrs.update(extra)
        data_vars[name] = (dims, values, attrs)

    n_bumps = data_vars["n_bumps"][1]
    if np.any(n_bumps > sizes["bump"]) or np.any(n_bumps < 0):
        raise ValueError(f"record['n_bumps']: values must lie in [0, {sizes['bump']}]")
    codes = data_vars["status"][1]
    data_vars["stop_reason"] = (
        ("realisation",),
        np.array([STOP_REASONS.get(int(c), f"unknown_{int(c)}") for c in codes], dtype=str),
        {"units": "1", "long_name": "why the realisation stopped (name of status)"})

    coords = {
        "realisation": ("realisation", realisation, _COORD_ATTRS["realisation"]),
        "bump": ("bump", np.arange(sizes["bump"], dtype=np.int32), _COORD_ATTRS["bump"]),
        "grain": ("grain", np.arange(sizes["grain"], dtype=np.int32), _COORD_ATTRS["grain"]),
        "slot": ("slot", np.arange(sizes["slot"], dtype=np.int32), _COORD_ATTRS["slot"]),
        "xy": ("xy", np.array(["x", "y"]), _COORD_ATTRS["xy"]),
    }
    if framed:
        coords["frame"] = ("frame", np.arange(sizes["frame"], dtype=np.int32),
                           _COORD_ATTRS["frame"])
    if several:
        coords["digger"] = ("digger", np.arange(sizes["digger"], dtype=np.int32),
                            _COORD_ATTRS["digger"])
    ds = xr.Dataset(data_vars, coords=coords, attrs=_netcdf_attrs(_global_attrs(scene, seed, sizes, extra_attrs)))
    for var in ds.variables.values():
        var.attrs = _netcdf_attrs(var.attrs)
    return ds


def _size(record: Mapping[str, Any], name: str, axis: int, described: Mapping) -> int:
    """The length of the dimension that ``record[name]`` has along ``axis``."""
    dims = described[name][0]
    shape = np.shape(record[name])
    if len(shape) != len(dims):
        raise ValueError(f"record[{name!r}]: shape {shape}, expected ({', '.join(dims)})")
    return shape[axis]


def _cast(name: str, value: Any, dtype: str) -> np.ndarray:
    """``value`` as ``dtype``, refusing a cast that would change values."""
    a = np.asarray(value)
    target = np.dtype(dtype)
    if target.kind in "iu":
        if a.dtype.kind == "f":
            if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
                raise ValueError(f"record[{name!r}]: holds non-integer values, expected integers")
        elif a.dtype.kind not in "iub":
            raise ValueError(f"record[{name!r}]: dtype {a.dtype}, expected integers")
        info = np.iinfo(target)
        if a.size and (a.min() < info.min or a.max() > info.max):
            raise ValueError(f"record[{name!r}]: values beyond the range of {dtype}")
    elif a.dtype.kind not in "biuf":
        raise ValueError(f"record[{name!r}]: dtype {a.dtype}, expected numbers")
    return a.astype(target, copy=True)


def _global_attrs(scene: Scene, seed: int, sizes: Mapping[str, int],
                  extra: Mapping[str, Any] | None) -> dict[str, Any]:
    created = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    versions = {f"{dist.lower().replace('-', '_')}_version": _installed(dist) for dist in _VERSIONED}
    attrs: dict[str, Any] = {
        "Conventions": "CF-1.10",
        "title": f"jaxdig results: scene {scene.name}, {sizes['realisation']} realisations",
        "source": f"jaxdig {versions['jaxdig_version']}",
        "history": f"{created} created by jaxdig {versions['jaxdig_version']}",
        "references": "Gao, Yang, Holcomb and Blawzdziewicz, Digging through two-dimensional "
                      "densely-packed coarse granular media as a critical phenomenon",
        "jaxdig_kind": "results",
        "jaxdig_format": FORMAT_VERSION,
        "created": created,
        "seed": seed,
        "padding": _PADDING_NOTE,
        "units_note": "lengths in d_s (small grain diameter), energies in eps (contact "
                      "stiffness scale), forces in eps/d_s",
        **versions,
        "scene_json": json.dumps(scene.to_dict()),
        **{f"scene.{key}": value for key, value in scene.flat().items()},
    }
    for key, value in (extra or {}).items():
        if key in ("jaxdig_kind", "jaxdig_format", "scene_json"):
            raise ValueError(f"extra_attrs[{key!r}]: reserved attribute")
        attrs[str(key)] = value
    return attrs


def _installed(dist: str) -> str:
    try:
        return _dist_version(dist)
    except PackageNotFoundError:
        return "not installed"


def _netcdf_attrs(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """Attributes converted to types a netCDF-4 file holds and reads back unchanged.

    Booleans become 0/1, None the string "null", mappings and mixed lists JSON
    strings, numeric lists arrays (one element: a scalar), empty lists "[]".
    """
    return {str(key): _netcdf_attr(value) for key, value in attrs.items()}


def _netcdf_attr(value: Any) -> Any:
    if value is None:
        return "null"
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (np.integer, np.floating)):
        return value  # typed on purpose (_FillValue must match its variable)
    if isinstance(value, Integral):
        value = int(value)
        return value if -2**63 <= value < 2**63 else str(value)
    if isinstance(value, Real):
        return float(value)
    if isinstance(value, (str, bytes)):
        return value
    if isinstance(value, Mapping):
        return json.dumps(value, default=str)
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iuf" and value.ndim <= 1:
            return value[()] if value.ndim == 0 else (value[0] if value.size == 1 else
                                                       value if value.size else "[]")
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        items = list(value)
        if not items:
            return "[]"
        if all(isinstance(v, (bool, np.bool_)) for v in items):
            items = [int(v) for v in items]
        if all(isinstance(v, str) for v in items):
            return items[0] if len(items) == 1 else items
        if all(isinstance(v, Real) and not isinstance(v, (bool, np.bool_)) for v in items):
            kind = np.int64 if all(isinstance(v, Integral) for v in items) else np.float64
            try:
                array = np.array(items, dtype=kind)
            except OverflowError:
                return json.dumps(items)
            return array[0] if array.size == 1 else array
        return json.dumps(items, default=str)
    return str(value)


#: per-bump variables :func:`compact` leaves out: the relaxation's own
#: diagnostics, which no analysis or figure reads
COMPACT_DROPS = ("relax_steps", "pe", "ke", "push_displacement", "relax_status")


def compact(ds: xr.Dataset) -> xr.Dataset:
    """The results dataset to archive: what :mod:`jaxdig.analysis` and
    :mod:`jaxdig.plots` read, in small types.

    The per-bump relaxation diagnostics (:data:`COMPACT_DROPS`) are left
    out; per-bump floats (the digger track, the resistance forces) are
    stored as float32 (positions to ~1e-6 d_s) and the per-bump codes and
    grain indices as the smallest integers that hold them. A paper-0.762
    row of 10 realisations to the stop rule takes a few MB instead of ~10.
    The global attribute ``compact`` says so; :func:`load` reads it like any
    results file.
    """
    out = ds.drop_vars([v for v in COMPACT_DROPS if v in ds])
    small = {"digger_position": np.float32, "resistance_force": np.float32,
             "resistance_abs": np.float32, "bump_kind": np.int8, "n_ejected": np.int16,
             "ejected_grains": np.int16 if ds.sizes.get("grain", 0) < 2 ** 15 else np.int32,
             "frame_positions": np.float32, "frame_digger_position": np.float32,
             "heading_angle": np.float32}
    for name, dtype in small.items():
        if name in out:
            out[name] = out[name].astype(dtype)
            if "_FillValue" in out[name].attrs:
                out[name].attrs["_FillValue"] = dtype(out[name].attrs["_FillValue"])
    out.attrs = {**ds.attrs, "compact": 1}
    return out


def valid_bumps(ds: xr.Dataset) -> xr.DataArray:
    """Mask [realisation, bump]: True where a bump was recorded (not padding)."""
    return (ds["bump"] < ds["n_bumps"]).transpose("realisation", "bump")


# --------------------------------------------------------------------------
# netCDF
# --------------------------------------------------------------------------

def save(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write a dataset to a netCDF-4 file, atomically.

    The file is written under a temporary name in the target directory and
    renamed over ``path`` only once complete, so a crash or an error never
    leaves a half-written file and never touches an existing ``path``.
    Attributes are converted as in :func:`to_dataset`; variables without a
    ``_FillValue`` attribute get none in the file; numeric variables are
    compressed; booleans are stored as int8 and read back as booleans.

    Args:
      ds: the dataset, usually from :func:`to_dataset` (or :func:`load`).
      path: the file to write.

    Returns:
      ``path`` as a :class:`~pathlib.Path`.

    Raises:
      JaxdigError: the directory is missing or not writable, the disk is
        full, or a variable holds objects other than strings; one line that
        names ``path``.
    """
    path = Path(path)
    out = _encodable(ds, path)

    def write(tmp):
        write_netcdf(out, tmp, format="NETCDF4")
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())

    return atomic_write(path, "results", write)


#: HDF5, under netCDF-4, is not safe for threads: two threads of one process
#: reading or writing netCDF files at once can crash it (a sweep's points run
#: from a thread pool do). Every netCDF read and write in jaxdig holds this
#: lock; other processes are unaffected.
NETCDF_LOCK = threading.RLock()


def write_netcdf(ds: xr.Dataset, tmp, **kwargs) -> None:
    """``ds.to_netcdf(tmp, engine="netcdf4", ...)`` under :data:`NETCDF_LOCK`."""
    with NETCDF_LOCK:
        ds.to_netcdf(tmp, engine="netcdf4", **kwargs)


def _encodable(ds: xr.Dataset, path: Path) -> xr.Dataset:
    """A shallow copy with netCDF-safe attributes and a fresh encoding.

    Encodings carried over from a loaded file (chunk sizes, source, ...) are
    dropped: they may not fit a subset of the data.
    """
    out = ds.copy(deep=False)
    out.attrs = _netcdf_attrs(ds.attrs)
    out.encoding = {}
    for name, var in out.variables.items():
        if var.dtype.kind == "O":  # written as variable-length strings if all are str
            bad = next((v for v in var.values.ravel() if not isinstance(v, str)), None)
            if bad is not None:
                raise JaxdigError(f"{path}: cannot write variable {name!r}: it holds "
                                  f"{type(bad).__name__} objects, only strings can be saved")
        if var.dtype.kind == "c":
            raise JaxdigError(f"{path}: cannot write variable {name!r}: complex values")
        var.attrs = _netcdf_attrs(var.attrs)
        encoding: dict[str, Any] = {}
        if "_FillValue" not in var.attrs:
            encoding["_FillValue"] = None
        if var.dtype.kind == "f" and var.dtype.itemsize < 4:
            encoding["dtype"] = "float32"
        if var.dtype.kind in "biuf" and var.ndim:
            encoding.update(zlib=True, complevel=4, shuffle=True)
        var.encoding = encoding
    return out


def load(path: str | os.PathLike) -> xr.Dataset:
    """Read a results file written by :func:`save`, fully into memory.

    The file is closed on return. Fill values are not decoded (see the module
    docstring), so the dataset equals the one that was saved.

    Raises:
      JaxdigError: the file is missing, not netCDF, not a jaxdig results file
        or from a newer jaxdig; one line that names the file.
    """
    path = Path(path)
    return check_results(read_netcdf(path, "results file"), path)


def read_netcdf(path: Path, noun: str = "netCDF file", dir_noun: str | None = None) -> xr.Dataset:
    """Read a netCDF file fully into memory, fill values undecoded; a
    missing, directory or unreadable path gives one line naming it
    (``noun``, ``dir_noun`` say what was expected)."""
    if not path.exists():
        raise JaxdigError(f"{path}: no such {noun}")
    if path.is_dir():
        raise JaxdigError(f"{path}: is a directory, not a {dir_noun or noun}")
    try:
        with NETCDF_LOCK, xr.open_dataset(path, engine="netcdf4", mask_and_scale=False) as src:
            return src.load()
    except Exception as exc:  # netCDF4/HDF5 raise OSError, RuntimeError, KeyError...
        raise JaxdigError(f"{path}: not a readable netCDF file ({reason(exc)})") from None


def check_results(ds: xr.Dataset, path: Path) -> xr.Dataset:
    """``ds`` if it is a jaxdig results dataset of a readable format."""
    if ds.attrs.get("jaxdig_kind") != "results":
        raise JaxdigError(f"{path}: not a jaxdig results file (no jaxdig_kind = \"results\" "
                          f"attribute)")
    fmt = ds.attrs.get("jaxdig_format")
    if not isinstance(fmt, Integral) or not 1 <= fmt <= FORMAT_VERSION:
        raise JaxdigError(f"{path}: results format {fmt!r} is not readable by this jaxdig "
                          f"(reads 1 to {FORMAT_VERSION})")
    return ds


def scene_of(ds: xr.Dataset) -> Scene:
    """The scene a results dataset was computed from (from ``scene_json``).

    Raises:
      JaxdigError: the dataset has no readable ``scene_json`` attribute.
      SceneError: the stored scene is not valid in this version of jaxdig.
    """
    text = ds.attrs.get("scene_json")
    if not isinstance(text, str):
        raise JaxdigError("dataset has no scene_json attribute: not a jaxdig results dataset")
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise JaxdigError(f"scene_json attribute is not valid JSON ({exc})") from None
    return Scene.from_dict(data, source="scene_json")
