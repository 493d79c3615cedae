"""A run's entry to the engine: its argument checks, and the realisations
run in this process or on a pool of worker processes, as plain records.

:func:`run_records` checks every argument before anything is computed (one
line naming the argument and what it allows), then runs the realisations
here (:func:`run_here`, the host driver with a progress bar, checkpoints and
clean interruption) or as one task each on worker processes
(:func:`jaxdig._engine.pool.run_groups`). :func:`jaxdig.run` (in
:mod:`jaxdig.api`) turns the records into the results dataset.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from jaxdig._engine.driver import run_here
from jaxdig.errors import RealisationError
from jaxdig._engine.pool import run_groups
from jaxdig._engine.strategies import STRATEGIES
from jaxdig._groups import INDEX_LIMIT, SEED_LIMIT, auto_workers, unwritable
from jaxdig.packing import Packings
from jaxdig.scene import Scene

def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _indices(realisations) -> list[int]:
    """The realisation indices of ``run(realisations=...)``: a count R (0..R-1)
    or distinct integer indices; anything else is an ArgumentError."""
    from jaxdig.errors import ArgumentError

    if _is_int(realisations):
        if not 1 <= realisations < INDEX_LIMIT:
            raise ArgumentError(f"realisations = {realisations}: must be an integer in "
                                f"[1, 2**31) or a list of distinct indices >= 0")
        return list(range(int(realisations)))
    import collections.abc as abc
    if isinstance(realisations, (str, bytes, abc.Mapping)) or not isinstance(
            realisations, (abc.Sequence, np.ndarray)):
        raise ArgumentError(f"realisations = {realisations!r}: must be an integer >= 1 or a "
                            f"list of distinct indices >= 0")
    if not all(_is_int(i) for i in np.asarray(realisations, object).ravel()) \
            or np.ndim(realisations) != 1:
        raise ArgumentError(f"realisations = {realisations!r}: the indices must be integers "
                            f"(a flat list)")
    out = [int(i) for i in realisations]
    if not out or min(out) < 0 or max(out) >= INDEX_LIMIT or len(set(out)) != len(out):
        raise ArgumentError("realisations: must be distinct indices in [0, 2**31), at least one")
    return out


def _check_run_arguments(scene, seed, strategy, push_table, packings, n_lanes, checkpoint,
                         resume, checkpoint_every, capacity, executor) -> None:
    """:func:`run`'s arguments, before anything is computed: an
    ArgumentError (one line naming the argument and what it allows) for one
    the run could not use, or would find out about only at its first
    checkpoint, after the work it would lose."""
    from jaxdig.errors import ArgumentError

    if not isinstance(scene, Scene):
        raise ArgumentError(f"scene = {scene!r}: must be a jaxdig Scene (jaxdig.preset(name) or "
                            f"jaxdig.load_scene(path)), got {type(scene).__name__}")
    if not _is_int(seed) or not 0 <= seed < SEED_LIMIT:
        raise ArgumentError(f"seed = {seed!r}: must be an integer in [0, 2**63)")
    if strategy != "auto" and strategy not in STRATEGIES:
        raise ArgumentError(f"strategy = {strategy!r}: must be one of auto, {', '.join(STRATEGIES)}")
    if push_table is not None and scene.n_diggers > 1:
        raise ArgumentError(f"push_table: the scene has {scene.n_diggers} diggers "
                            f"(digger.others), each drawing its pushes from its own stream; a "
                            f"push table is for one digger")
    if push_table is not None:
        shape = np.shape(push_table)
        if len(shape) != 3 or shape[0] != n_lanes or shape[1] < 1 or shape[2] != 2:
            raise ArgumentError(f"push_table: shape {shape}, must be [R, P, 2] with R = {n_lanes} "
                                f"(the realisations) and P >= 1 pushes")
        if not np.all(np.isfinite(np.asarray(push_table, float))):
            raise ArgumentError("push_table: must be finite")
    if packings is not None:
        if not isinstance(packings, Packings):
            raise ArgumentError(f"packings: must be jaxdig.Packings (make_packings or "
                                f"Packings.from_arrays), got {type(packings).__name__}")
        shape, want = np.shape(packings.positions), (n_lanes, scene.n_grains, 2)
        if shape != want:
            raise ArgumentError(f"packings: positions of shape {shape}, must be {want} "
                                f"(realisations, the scene's grains, xy)")
        if not (np.all(np.isfinite(packings.positions))
                and np.all(np.isfinite(packings.digger_position))):
            raise ArgumentError("packings: positions must be finite")
    if isinstance(checkpoint_every, bool) or not isinstance(checkpoint_every, (int, float, np.number)) \
            or not 0 <= checkpoint_every < float("inf"):
        raise ArgumentError(f"checkpoint_every = {checkpoint_every!r}: must be a finite number of "
                            f"seconds >= 0")
    if capacity is not None and (not _is_int(capacity) or capacity < 1):
        raise ArgumentError(f"capacity = {capacity!r}: must be an integer >= 1 (or None: the "
                            f"scene's)")
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ArgumentError(f"executor = {executor!r}: must be a concurrent.futures.Executor "
                            f"(with submit), or None")
    if resume and checkpoint is None:
        raise ArgumentError("resume = True: needs checkpoint (the file to resume from)")
    if checkpoint is not None:
        if not isinstance(checkpoint, (str, os.PathLike)):
            raise ArgumentError(f"checkpoint = {checkpoint!r}: must be a path (str or os.PathLike)")
        path = Path(checkpoint)
        if path.is_dir():
            raise ArgumentError(f"checkpoint = {str(path)!r}: is a directory, must be a file path")
        directory = path.parent
        if not directory.is_dir():
            raise ArgumentError(f"checkpoint = {str(path)!r}: directory {str(directory)!r} "
                                f"does not exist")
        reason = unwritable(directory, path.name)
        if reason is not None:
            raise ArgumentError(f"checkpoint = {str(path)!r}: directory {str(directory)!r} is not "
                                f"writable ({reason})")


def run_records(scene: Scene, realisations: int | Sequence[int] = 10, seed: int = 0, *,
        strategy: str = "auto", max_bumps: int | None = None, progress: bool = False,
        push_table=None, packings: Packings | None = None,
        checkpoint: str | os.PathLike | None = None, resume: bool = False,
        checkpoint_every: float = 30.0, capacity: int | None = None,
        workers: int | str = "auto", executor=None) -> tuple[dict, str, Scene, int]:
    """What :func:`jaxdig.run` computes, as plain records: every argument
    checked first (an :class:`jaxdig.errors.ArgumentError`, one line naming
    it, before anything is computed), then the realisations run here
    (:func:`run_here`) or as tasks (:func:`jaxdig._engine.pool.run_groups`).
    The arguments are :func:`jaxdig.run`'s. Returns the plain record
    (:func:`jaxdig._engine.records.assemble`), the strategy used, the scene
    as run (``max_bumps`` applied) and the seed."""
    from jaxdig.errors import ArgumentError

    indices = _indices(realisations)
    _check_run_arguments(scene, seed, strategy, push_table, packings, len(indices), checkpoint,
                         resume, checkpoint_every, capacity, executor)
    if workers != "auto" and (not _is_int(workers) or workers < 1):
        raise ArgumentError(f"workers = {workers!r}: must be an integer >= 1 or \"auto\"")
    seed = int(seed)
    if max_bumps is not None:
        scene = scene.replace({"stop.max_bumps": max_bumps})
    import warnings
    for problem in (scene.precision_problem(), scene.stability_problem()):
        if problem is not None:
            warnings.warn(f"jaxdig: {problem}", RuntimeWarning, stacklevel=3)
    kwargs = dict(strategy=strategy, progress=progress, push_table=push_table, packings=packings,
                  checkpoint=checkpoint, resume=resume, checkpoint_every=checkpoint_every,
                  capacity=capacity)
    if workers == "auto":
        workers = auto_workers(len(indices), strategy)
    if workers == 1 and executor is None:
        record, used = run_here(scene, indices, seed, **kwargs)
    else:
        try:
            record, used = run_groups(scene, indices, seed, workers=int(workers),
                                      executor=executor, **kwargs)
        except RealisationError as err:
            err.scene, err.seed = scene, seed  # (for the caller's partial results)
            raise
    return record, used, scene, seed
