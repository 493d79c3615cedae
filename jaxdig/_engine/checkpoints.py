"""Checkpoints read back: :func:`peek_records`,
the records so far of a run that is still going or was stopped.

(A checkpoint is written by the host driver,
:meth:`jaxdig._engine.driver.Engine.checkpoint_arrays`, through
:func:`jaxdig.results.save_checkpoint`, atomically.)
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from jaxdig._engine.driver import Engine, packings_from
from jaxdig._engine.records import join_records, to_recorded_bumps
from jaxdig._groups import checkpoints_of
from jaxdig.scene import Scene


def peek_records(checkpoint: str | os.PathLike, *, loaded: list | None = None):
    """The records so far of a run that is still running, or was stopped:
    what its checkpoints hold (:func:`jaxdig._groups.checkpoints_of`), as the
    plain record a run would give, over the realisations that have one, in
    index order; with the run's scene, its seed and the files read
    (:func:`jaxdig.peek` makes the dataset).

    Each realisation's records end at its last checkpoint (up to
    ``checkpoint_every`` seconds of compute behind a running run). One still
    running (``stop_reason`` ``running``) is given as a run to the bumps it
    has recorded (:func:`jaxdig._engine.records.to_recorded_bumps`): its counters, travel and
    final digger position are those of its last recorded bump, while its
    lane at the checkpoint may be part-way through the next one;
    ``final_positions`` alone are the grains' positions at the checkpoint,
    mid-relaxation. ``wall_time`` is the longest compute time of the files
    (the run's if all its tasks ran side by side; less if some waited for a
    worker). The files are only read (the run replaces each atomically), so
    a run may go on while it is peeked at. ``loaded``: the files as
    :func:`jaxdig._checkpoint_io.load_run_checkpoints` read them, if the caller
    has (the command line reads them before JAX starts), so they are not
    read twice.

    Raises:
      JaxdigError: no checkpoint, files that are not checkpoints of one run,
        or a one-process checkpoint beside per-realisation ones.
    """
    from jaxdig._checkpoint_io import load_run_checkpoints
    from jaxdig.errors import JaxdigError
    from jaxdig.scene import SceneError

    if loaded is None:
        files = checkpoints_of(checkpoint)
        if not files:
            raise JaxdigError(f"{checkpoint}: no checkpoint of a run there (nor per-realisation "
                              f"files {Path(checkpoint).stem}.r<i>{Path(checkpoint).suffix})")
        loaded = load_run_checkpoints(files)
    files = [path for path, _, _ in loaded]
    parts, wall = [], 0.0
    try:
        scene, seed = Scene.from_dict(loaded[0][2]["scene"]), int(loaded[0][2]["seed"])
    except (SceneError, TypeError, ValueError, KeyError) as exc:
        raise JaxdigError(f"{files[0]}: its scene cannot be read ({exc})") from None
    for path, arrays, meta in loaded:
        try:
            engine = Engine(scene, [int(i) for i in meta["indices"]], seed, strategy="map",
                            packings=packings_from(arrays), capacity=int(meta["capacity"]))
            parts.append(to_recorded_bumps(engine.record(engine.restore(arrays, meta)),
                                           engine.heading()))
        except JaxdigError as exc:
            raise JaxdigError(f"{path}: {exc}") from None
        except (TypeError, ValueError, KeyError, IndexError) as exc:
            raise JaxdigError(f"{path}: cannot read this checkpoint's state ({exc})") from None
        wall = max(wall, float(meta["wall_time"]))
    record = join_records(parts)
    record["wall_time"] = np.float64(wall)
    return record, scene, seed, files
