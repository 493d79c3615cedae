"""How an ensemble is split into groups of realisations run by worker
processes at once (:func:`jaxdig.engine.run_groups`), and where each group
checkpoints. Plain Python, no JAX: the command line checks the checkpoint
files before it imports the engine.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def checkpoint_files(checkpoint: str | os.PathLike, realisations: int,
                     workers: int) -> list[tuple[Path, list[int]]]:
    """The checkpoint files of a run of realisations ``0..realisations-1``
    with ``workers`` and the indices each holds: ``checkpoint`` itself for
    one worker, else one per group (:func:`worker_checkpoint`)."""
    if workers == 1:
        return [(Path(checkpoint), list(range(realisations)))]
    groups = split_groups(list(range(realisations)), workers)
    return [(worker_checkpoint(checkpoint, k, len(groups)), g) for k, g in enumerate(groups)]


def split_groups(indices: list, workers: int) -> list[list[int]]:
    """``indices`` in ``min(workers, len(indices))`` contiguous groups, as
    even as the count allows (the first ones one longer)."""
    return [g.tolist() for g in np.array_split(np.asarray(indices), min(workers, len(indices)))]


def worker_checkpoint(checkpoint: str | os.PathLike, k: int, workers: int) -> Path:
    """The checkpoint file of group ``k`` of ``workers``: ``run.ckpt`` ->
    ``run.w1of2.ckpt``."""
    path = Path(checkpoint)
    return path.with_name(f"{path.stem}.w{k + 1}of{workers}{path.suffix}")
