"""The ensemble engine: many realisations of the bump protocol in one call.

The modules, in the order a run flows through them:

- :mod:`~jaxdig.engine.records`: a run's bump records as plain NumPy arrays.
- :mod:`~jaxdig.engine.program`: the compiled per-lane program of a scene
  (the bump state machine, device side).
- :mod:`~jaxdig.engine.strategies`: how lanes are laid out on the devices
  (``vmap``, ``map``, ``cores``, ``cores-vmap``), compiled and cached.
- :mod:`~jaxdig.engine.progress`: the progress bar, the run-time estimate,
  and the signals that stop a run between chunks.
- :mod:`~jaxdig.engine.driver`: the host loop over chunks (:class:`Engine`,
  :func:`drive`), checkpoints written; a run in this process (:func:`run_here`).
- :mod:`~jaxdig.engine.checkpoints`: checkpoints read back (:func:`peek_records`).
- :mod:`~jaxdig.engine.pool`: one task per realisation on worker processes
  or any executor, with a shared progress board and a clean stop.
- :mod:`~jaxdig.engine.api`: a run's argument checks and its records
  (:func:`run_records`); :func:`jaxdig.run` (:mod:`jaxdig.api`) makes the
  results dataset of them.
"""

from jaxdig.engine.api import run_records
from jaxdig.engine.checkpoints import peek_records
from jaxdig.engine.driver import Engine, RunState, drive, packings_from, run_here
from jaxdig.engine.pool import ProgressBoard, report_done, run_groups
from jaxdig.engine.program import UNROLL, Lane, Program, Records, make_program, step_due
from jaxdig.engine.progress import (COUNTS, EXPECTED_BUMPS, Estimate, Interrupted, StopSignals,
                                    estimate, stop_fraction)
from jaxdig.engine.records import (MAX_CAPTURE_IDS, PER_BUMP, assemble, join_records,
                                   to_recorded_bumps)
from jaxdig.engine.strategies import STRATEGIES, compiled_chunk, one_lane
from jaxdig.groups import WORKERS_ENV, auto_workers, default_strategy
from jaxdig.params import static_part

__all__ = [
    "run_records", "run_here", "auto_workers", "WORKERS_ENV", "peek_records", "packings_from", "Engine",
    "RunState", "drive", "run_groups", "ProgressBoard", "report_done", "make_program", "Program",
    "Lane", "Records", "step_due", "UNROLL", "STRATEGIES", "default_strategy", "compiled_chunk",
    "one_lane", "EXPECTED_BUMPS", "Estimate", "estimate", "Interrupted", "StopSignals", "COUNTS",
    "stop_fraction", "MAX_CAPTURE_IDS", "PER_BUMP", "assemble", "join_records",
    "to_recorded_bumps", "static_part",
]
