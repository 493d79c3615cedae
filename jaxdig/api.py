"""The public entry points that return results: :func:`run` and
:func:`peek` (the engine's plain records, turned into the results dataset
of :mod:`jaxdig.results`). ``jaxdig.run`` and ``jaxdig.peek`` are these.
"""

from __future__ import annotations

import os
from typing import Sequence

from jaxdig import results
from jaxdig._engine.api import run_records
from jaxdig._engine.checkpoints import peek_records
from jaxdig.errors import RealisationError
from jaxdig.packing import Packings
from jaxdig.scene import Scene


def run(scene: Scene, realisations: int | Sequence[int] = 10, seed: int = 0, *,
        strategy: str = "auto", max_bumps: int | None = None, progress: bool = False,
        push_table=None, packings: Packings | None = None,
        checkpoint: str | os.PathLike | None = None, resume: bool = False,
        checkpoint_every: float = 30.0, capacity: int | None = None,
        workers: int | str = "auto", executor=None):
    """Run realisations of the bump protocol of ``scene`` (docs/model.md §5).

    Args:
      scene: the scene.
      realisations: how many (indices 0..R-1), or a list of indices. Each
        realisation's packing and pushes depend only on (seed, index), so
        member i of an ensemble equals a run of index i alone.
      seed: the ensemble's seed.
      strategy: ``auto``, ``vmap``, ``map`` or ``cores``.
      max_bumps: overrides ``scene.stop.max_bumps``.
      progress: show a tqdm progress bar (ejections, bumps, pushes, steps).
      push_table: optional [R, P, 2] heading-frame push draws used in order
        instead of the random stream (cross-checks); a realisation that
        needs more than P pushes repeats the last draw.
      packings: optional pre-made packings (default: :func:`make_packings`).
      checkpoint: a file to save progress to (atomically, every
        ``checkpoint_every`` seconds of compute and at the end).
      resume: continue from ``checkpoint`` if it exists.
      capacity: initial neighbour-list capacity (default from the scene):
        slots per grain for the dense list, pair slots in all for the half
        list (``numerics.neighbor_format``); an overflow grows it and
        repeats the chunk.
      workers: run the realisations as tasks on this many processes at
        once (:func:`jaxdig._engine.pool.run_groups`); each member is that of
        a run of its realisation alone, bit for bit with ``map``. 1: run
        here, in this process. ``"auto"`` (:func:`auto_workers`): one
        process per core on a CPU, capped by the realisations; 1 on an
        accelerator or with a strategy other than ``map``.
      executor: a ``concurrent.futures.Executor`` (for instance a Dask
        ``Client.get_executor()``) to run the tasks on instead of a local
        pool of ``workers`` processes (``workers`` then only scales the
        printed estimate).

    Returns:
      An ``xarray.Dataset`` (see :mod:`jaxdig.results`).
    """
    try:
        record, used, scene, seed = run_records(
            scene, realisations, seed, strategy=strategy, max_bumps=max_bumps, progress=progress,
            push_table=push_table, packings=packings, checkpoint=checkpoint, resume=resume,
            checkpoint_every=checkpoint_every, capacity=capacity, workers=workers,
            executor=executor)
    except RealisationError as err:
        if err.records is not None and getattr(err, "scene", None) is not None:
            err.partial = results.to_dataset(err.records, err.scene, seed=err.seed,
                                             extra_attrs={"strategy": strategy})
        raise
    return results.to_dataset(record, scene, seed=seed, extra_attrs={"strategy": used})


def peek(checkpoint: str | os.PathLike, *, loaded: list | None = None):
    """The results so far of a run that is still running, or was stopped:
    what its checkpoints hold, as the dataset :func:`run` would return, over
    the realisations that have one, in index order
    (:func:`jaxdig._engine.checkpoints.peek_records` says how a realisation
    still running is read). ``loaded``: the files as
    :func:`jaxdig.results.load_run_checkpoints` read them, if the caller has.

    Raises:
      JaxdigError: no checkpoint, files that are not checkpoints of one run,
        or a one-process checkpoint beside per-realisation ones.
    """
    record, scene, seed, files = peek_records(checkpoint, loaded=loaded)
    return results.to_dataset(record, scene, seed=seed, extra_attrs={
        "peeked_from": ", ".join(str(f) for f in files)})
