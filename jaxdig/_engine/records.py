"""The engine's bump records as plain NumPy arrays: what a run hands to
:func:`jaxdig.results.to_dataset` (NumPy only, no JAX).

A realisation records one entry per relaxed bump (docs/model.md §5-6). The host
collects each lane's entries chunk by chunk; :func:`assemble` pads them to
the longest realisation into the *plain record* (a dict of arrays, the
variables of :mod:`jaxdig.results`), :func:`join_records` concatenates the
plain records of disjoint realisation groups (one per worker task), and
:func:`to_recorded_bumps` turns a realisation caught mid-run (a checkpoint)
into what a run to its recorded bumps would give.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from jaxdig.status import BumpKind, MovePhase, Status

#: indices of captured grains kept per bump (the count is always exact)
MAX_CAPTURE_IDS = 8

#: the fields of one bump's record (:class:`jaxdig._engine.program.Records`),
#: in order, with the shape of one entry
RECORD_FIELDS = {
    "bump": (), "kind": (), "n_ejected": (), "ejected": (MAX_CAPTURE_IDS,), "n_push": (),
    "relax_steps": (), "pe": (), "ke": (), "digger_position": (2,), "resistance_force": (2,),
    "resistance_abs": (2,), "push_displacement": (2,), "relax_status": (),
    "theta": (), "phase": (),
}

#: the record fields only an automated scene has (docs/model.md §5.3)
AUTOMATED_RECORDS = ("theta", "phase")

#: the record fields that hold one entry per digger in a scene with
#: several (docs/model.md §5.4): their entries gain a leading [K]
PER_DIGGER_RECORDS = ("kind", "n_ejected", "ejected", "n_push", "digger_position",
                      "resistance_force", "resistance_abs", "push_displacement")


def entry_shape(field: str, n_diggers: int = 1) -> tuple:
    """The shape of one bump's entry of a record field: :data:`RECORD_FIELDS`'s,
    with a leading [K] for a per-digger field of a scene with K > 1 diggers."""
    shape = RECORD_FIELDS[field]
    return ((n_diggers,) + shape) if n_diggers > 1 and field in PER_DIGGER_RECORDS else shape


def along(moved: np.ndarray, heading) -> np.ndarray:
    """Displacements [..., 2] along the heading: one digger's [2] (a
    product with it), or several diggers' [K, 2] (each along its own,
    ``moved`` [..., K, 2])."""
    heading = np.asarray(heading, np.float64)
    if heading.ndim == 1:
        return moved @ heading
    return np.sum(moved * heading, axis=-1)


def record_fields(scene) -> tuple[str, ...]:
    """The record fields a scene's lanes write: :data:`RECORD_FIELDS`, less
    :data:`AUTOMATED_RECORDS` in a numerical scene."""
    skip = () if scene.protocol.automated else AUTOMATED_RECORDS
    return tuple(f for f in RECORD_FIELDS if f not in skip)

#: the per-bump variables of a plain record: name -> (record field, fill of
#: the bumps a realisation did not reach, dtype)
PER_BUMP = {
    "digger_position": ("digger_position", np.nan, np.float64),
    "bump_kind": ("kind", int(BumpKind.PAD), np.int8),
    "n_ejected": ("n_ejected", -1, np.int64),
    "ejected_grains": ("ejected", -1, np.int64),
    "n_push": ("n_push", -1, np.int64),
    "relax_steps": ("relax_steps", -1, np.int64),
    "pe": ("pe", np.nan, np.float64),
    "ke": ("ke", np.nan, np.float64),
    "resistance_force": ("resistance_force", np.nan, np.float64),
    "resistance_abs": ("resistance_abs", np.nan, np.float64),
    "push_displacement": ("push_displacement", np.nan, np.float64),
    "relax_status": ("relax_status", -1, np.int64),
    "heading_angle": ("theta", np.nan, np.float64),
    "bump_phase": ("phase", int(MovePhase.PAD), np.int8),
}

#: the per-bump variables only an automated scene's record has
AUTOMATED_VARIABLES = ("heading_angle", "bump_phase")


#: the kept configurations (``numerics.frames_every``): the variable of a
#: plain record -> the field of :class:`jaxdig._engine.program.Frames`, its
#: fill, dtype
FRAME_VARIABLES = {
    "frame_bump": ("bump", -1, np.int64),
    "frame_positions": ("positions", np.nan, np.float64),
    "frame_digger_position": ("digger_position", np.nan, np.float64),
}


def frame_shape(field: str, n_grains: int, n_diggers: int = 1) -> tuple:
    """The shape of one kept entry of a :class:`~jaxdig._engine.program.Frames` field."""
    digger = (n_diggers, 2) if n_diggers > 1 else (2,)
    return {"bump": (), "positions": (n_grains, 2), "digger_position": digger}[field]


def empty_entries(field: str, n_diggers: int = 1) -> np.ndarray:
    """No entries of a record field (a realisation that recorded none)."""
    return np.zeros((0,) + entry_shape(field, n_diggers))


def concatenated(parts: list, field: str, n_diggers: int = 1) -> np.ndarray:
    """One realisation's entries of ``field``, its chunks joined."""
    return np.concatenate(parts) if parts else empty_entries(field, n_diggers)


def assemble(entries: dict, lanes, packings, indices: Sequence[int], heading,
             wall_time: float, frames: dict | None = None) -> dict[str, np.ndarray]:
    """The plain record of a run: every realisation's entries
    (``entries[field][r]``, a list of chunks) padded to the longest
    realisation (NaN for floats, -1 for integers, ``bump_kind`` PAD), and
    the per-realisation and per-grain results read from the final ``lanes``
    (host arrays of :class:`jaxdig._engine.program.Lane`). ``frames``: the
    kept configurations (``frames[field][r]``, one array per realisation),
    padded likewise into the :data:`FRAME_VARIABLES`; None when the scene
    keeps none (the record then has none of them). With several diggers
    (``heading`` [K, 2], one per digger, docs/model.md §5.4) the per-digger
    fields have a digger axis, and the record adds ``digger_status`` [R, K]."""
    n = len(indices)
    k_diggers = 1 if np.ndim(heading) == 1 else np.shape(heading)[0]
    cat = {f: [concatenated(parts, f, k_diggers) for parts in entries[f]] for f in RECORD_FIELDS
           if f in entries}
    n_bumps = np.array([len(c) for c in cat["bump"]], dtype=np.int64)
    nb = int(n_bumps.max()) if n else 0

    def pad(field, fill, dtype):
        out = np.full((n, nb) + entry_shape(field, k_diggers), fill, dtype=dtype)
        for r, c in enumerate(cat[field]):
            out[r, : n_bumps[r]] = c
        return out

    final_dpos = np.asarray(lanes.dyn.dpos, np.float64)
    kept = {}
    if frames is not None:
        n_frames = [len(f) for f in frames["bump"]]
        nf = max(n_frames, default=0)
        for name, (field, fill, dtype) in FRAME_VARIABLES.items():
            shape = frame_shape(field, np.shape(packings.positions)[1], k_diggers)
            out = np.full((n, nf) + shape, fill, dtype=dtype)
            for r, c in enumerate(frames[field]):
                out[r, : n_frames[r]] = c
            kept[name] = out
    several = {}
    if k_diggers > 1:
        several["digger_status"] = np.asarray(lanes.digger_status, np.int64)
    return {
        **kept,
        **several,
        "realisation": np.asarray(indices, dtype=np.int64),
        "status": np.asarray(lanes.status, dtype=np.int64),
        "n_bumps": n_bumps,
        **{name: pad(field, fill, dtype) for name, (field, fill, dtype) in PER_BUMP.items()
           if field in cat},
        "initial_positions": np.asarray(packings.positions, np.float64),
        "initial_digger_position": np.asarray(packings.digger_position, np.float64),
        "diameters": np.asarray(packings.diameters, np.float64),
        "final_positions": np.asarray(lanes.dyn.pos, np.float64),
        "final_digger_position": final_dpos,
        "eject_count": np.asarray(lanes.eject_count, np.int64),
        "n_push_total": np.asarray(lanes.n_push, np.int64),
        "n_eject_total": np.asarray(lanes.n_eject, np.int64),
        "travel": along(final_dpos - np.asarray(packings.digger_position), heading),
        "packing_phi": np.asarray(packings.phi, np.float64),
        "packing_max_overlap": np.asarray(packings.max_overlap, np.float64),
        "total_steps": np.asarray(lanes.total_steps, np.int64),
        "wall_time": np.float64(wall_time),
    }


def join_records(parts: Sequence[dict]) -> dict:
    """Concatenate plain records of disjoint realisation groups along the
    realisation axis, padding the per-bump variables (:data:`PER_BUMP`) to
    the longest group with their fills. ``wall_time`` is left out: the
    caller knows the run's."""
    n_bumps = max(int(r["n_bumps"].max()) if r["n_bumps"].size else 0 for r in parts)
    out = {}
    for name in parts[0]:
        if name == "wall_time":
            continue
        arrays = [np.asarray(r[name]) for r in parts]
        if name in PER_BUMP or name in FRAME_VARIABLES:
            fill = PER_BUMP[name][1] if name in PER_BUMP else FRAME_VARIABLES[name][1]
            width = n_bumps if name in PER_BUMP else max(a.shape[1] for a in arrays)
            arrays = [np.concatenate([a, np.full((a.shape[0], width - a.shape[1]) + a.shape[2:],
                                                 fill, a.dtype)], axis=1) for a in arrays]
        out[name] = np.concatenate(arrays)
    return out


def to_recorded_bumps(record: dict, heading) -> dict:
    """A plain record in which every realisation still running is what a
    run to its recorded bumps would give: a lane's counters move when a bump
    starts (a push or a capture counts at once) and its digger while that
    bump relaxes, but a bump is recorded only once relaxed. So the pushes,
    ejections, per-grain ejection counts and relaxation steps are summed
    over the records (the pushes: the last bump's count), and the final
    digger position and travel are those after the last recorded bump.
    Finished realisations are left as they are (for them the two agree)."""
    out = dict(record)
    heading = np.asarray(heading)
    for name in ("n_push_total", "n_eject_total", "eject_count", "total_steps",
                 "final_digger_position", "travel"):
        out[name] = np.array(record[name], copy=True)
    several = heading.ndim == 2
    for r in np.nonzero(record["status"] == Status.RUNNING)[0]:
        n = int(record["n_bumps"][r])
        kind = record["bump_kind"][r, :n]
        ejected = record["ejected_grains"][r, :n][kind == BumpKind.EJECTION]
        if several:
            # (several diggers, docs/model.md §5.4: per digger, kind [n, K])
            out["n_push_total"][r] = record["n_push"][r, n - 1] if n else 0
            out["n_eject_total"][r] = np.sum(np.where(kind == BumpKind.EJECTION,
                                                      record["n_ejected"][r, :n], 0), axis=0)
        else:
            out["n_push_total"][r] = record["n_push"][r, n - 1] if n else 0
            out["n_eject_total"][r] = np.sum(
                record["n_ejected"][r, :n][kind == BumpKind.EJECTION])
        # (the pushes so far as recorded: a bump of protocol.capture_check
        # "pushed" can push and eject)
        out["eject_count"][r] = np.bincount(ejected[ejected >= 0],
                                            minlength=out["eject_count"].shape[1])
        out["total_steps"][r] = np.sum(record["relax_steps"][r, :n])
        if n:
            out["final_digger_position"][r] = record["digger_position"][r, n - 1]
            out["travel"][r] = along(record["digger_position"][r, n - 1]
                                     - record["initial_digger_position"][r], heading)
    return out
