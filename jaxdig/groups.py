"""Where the realisations of a run with worker processes
(:func:`jaxdig.engine.run_groups`: one task per realisation) checkpoint.
Plain Python, no JAX: the command line checks the checkpoint files before
it imports the engine.
"""

from __future__ import annotations

import os
from pathlib import Path


def checkpoint_files(checkpoint: str | os.PathLike, realisations: int,
                     workers: int) -> list[tuple[Path, list[int]]]:
    """The checkpoint files of a run of realisations ``0..realisations-1``
    and the indices each holds: ``checkpoint`` itself in one process
    (``workers`` 1), else one per realisation (:func:`realisation_checkpoint`)."""
    if workers == 1:
        return [(Path(checkpoint), list(range(realisations)))]
    return [(realisation_checkpoint(checkpoint, i), [i]) for i in range(realisations)]


def realisation_checkpoint(checkpoint: str | os.PathLike, index: int) -> Path:
    """The checkpoint file of realisation ``index`` in a run with worker
    processes: ``run.nc.ckpt`` -> ``run.nc.r3.ckpt``."""
    path = Path(checkpoint)
    return path.with_name(f"{path.stem}.r{index}{path.suffix}")
