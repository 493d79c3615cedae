"""Where the realisations of a run with worker processes
(:func:`jaxdig._engine.pool.run_groups`: one task per realisation) checkpoint,
the default strategy, and how many worker processes ``workers="auto"`` means.
Plain Python, no JAX (but for the backend ``default_strategy`` asks about):
the command line checks the checkpoint files before it imports the engine.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

#: the largest realisation index and ensemble size (the push streams are
#: keyed by a 32-bit index) and the seed's bound (a 64-bit key): the command
#: line and :func:`jaxdig.run` both refuse what lies beyond
INDEX_LIMIT = 2 ** 31
SEED_LIMIT = 2 ** 63

#: the environment variable that, when set, replaces the core count of
#: ``workers="auto"`` (a batch job's share of the machine; the test suite
#: sets 1)
WORKERS_ENV = "JAXDIG_WORKERS"


def default_strategy() -> str:
    """The strategy the measurements favour (benchmarks/README.md,
    "Step cost and strategies"): on an accelerator ``vmap``; on a CPU ``map``, the fastest
    strategy that keeps every lane bit-identical to a run of that lane alone,
    and the only one with the one-lane loop's per-phase steps and no
    per-step selects. One process uses one core: the engine's worker pool
    (:mod:`jaxdig._engine.pool`) uses the others."""
    from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
    import jax  # (only here: the rest of this module is plain Python)

    if jax.default_backend() != "cpu":
        return "vmap"
    return "map"


def auto_workers(realisations: int, strategy: str = "auto") -> int:
    """What ``workers="auto"`` means: the cores this process may use
    (``os.sched_getaffinity`` where there is one, else ``os.cpu_count()``;
    :data:`WORKERS_ENV` overrides it), at most one per realisation. One
    process per core pays on the CPU with the ``map`` strategy (one process
    runs one compiled loop at a time, :func:`default_strategy`); on an
    accelerator, or with a strategy that lays the lanes out itself, it is 1."""
    if strategy == "auto":
        strategy = default_strategy()
    if strategy != "map":
        return 1
    from jaxdig.errors import ArgumentError

    text = os.environ.get(WORKERS_ENV, "").strip()
    if text:
        if not text.isdigit() or int(text) < 1:
            raise ArgumentError(f"{WORKERS_ENV} = {text!r}: must be an integer >= 1")
        cores = int(text)
    else:
        try:
            cores = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cores = os.cpu_count() or 1
    return max(1, min(cores, int(realisations)))


def unwritable(directory: str | os.PathLike, name: str) -> str | None:
    """Why no file can be created in ``directory`` (None if one can), found
    by creating and removing a probe file named after ``name``: ``os.access``
    says yes to root even where nothing can be written (a read-only mount,
    /sys), and a run would otherwise find out only at its first checkpoint,
    after the work it was to keep."""
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(prefix=f".{name}.", suffix=".probe", dir=directory)
    except OSError as exc:
        return str(exc.strerror or exc)
    os.close(fd)
    os.unlink(probe)
    return None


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


def checkpoints_of(checkpoint: str | os.PathLike) -> list[Path]:
    """The checkpoint files that a run given ``checkpoint`` writes and that
    exist now: ``checkpoint`` itself (a run in one process), then its
    per-realisation files (:func:`realisation_checkpoint`, a run with
    workers) by realisation index.

    Raises:
      JaxdigError: both kinds at once (one is left from another run).
    """
    path = Path(checkpoint)
    pattern = re.compile(re.escape(path.stem) + r"\.r(\d+)" + re.escape(path.suffix) + "$")
    folder = path.parent if str(path.parent) else Path(".")
    try:
        names = [q for q in folder.iterdir() if pattern.match(q.name) and q.is_file()]
    except OSError:
        names = []
    found = sorted(names, key=lambda q: int(pattern.match(q.name).group(1)))
    if found and path.is_file():
        from jaxdig.errors import JaxdigError
        raise JaxdigError(f"{path}: a one-process checkpoint beside per-realisation ones "
                          f"({found[0].name}, ...): one of them is left from another run; "
                          f"remove it")
    return [path] if path.is_file() else found
