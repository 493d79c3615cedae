"""Test set-up.

* A JAX persistent compilation cache for the whole session, shared by the
  xdist workers and by every subprocess the tests start (``jaxdig run``,
  ``run(workers=2)``): the suite builds the same few scenes' programs in
  many places (fresh closures, fresh processes), and XLA's cache is keyed by
  the compiled program itself, so each one compiles once per session. It is
  a fresh temporary folder (removed at the end), unless
  ``JAX_COMPILATION_CACHE_DIR`` is already set, which is then used as it is.
* The test files run heaviest first (``FILE_SECONDS`` below), so that the
  two xdist workers finish together.
* ``workers="auto"`` means one process here (``JAXDIG_WORKERS=1``, inherited
  by the subprocesses the tests start): a test that runs an ensemble tests
  the run, not the pool, and spawning a compiling process per core for each
  would double the suite's time; the tests of the pool and of "auto" ask
  for workers or clear the variable themselves.
* Then import jaxdig before any test module imports JAX, so its XLA CPU flags
  (one host device per core, single-threaded Eigen) are in force as they are
  for users, and the core's x64 mode is on.
"""

import atexit
import os
import shutil
import tempfile

from jaxdig import _compile_cache  # (no JAX)

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    # set in the first process that loads this file (xdist's controller, or
    # the only one); the workers and subprocesses inherit it. The command
    # line's settings (jaxdig/_compile_cache.py), every compile however
    # quick or small, but no bound: JAX's eviction lists the whole folder on
    # every write, which cost the suite ~25% of its time (the folder is
    # removed at the end anyway). Unbounded, nothing is locked: an entry read
    # while another process writes it is compiled again, with JAX's warning
    _cache = tempfile.mkdtemp(prefix="jaxdig-tests-xla-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ[_compile_cache.ENV] = _cache
    _compile_cache.enable(bounded=False)

os.environ.setdefault("JAXDIG_WORKERS", "1")

import jaxdig  # noqa: E402,F401  (sets XLA_FLAGS before JAX starts)
from jaxdig import _backend  # noqa: E402,F401  (x64)


# The test files' measured cost (seconds of worker time, compiles included,
# under `pytest -n 2 --dist loadfile` with the unbounded cache; runs of one
# tree differ by up to 1.6x per file on the project's machine).
# The files run heaviest first (with `--no-loadscope-reorder`, pyproject's
# addopts: xdist would otherwise order them by their number of tests), so
# that the two workers finish together instead of one of them running the
# last heavy file alone (754 s of wall time for 1,340 s of work, before).
# A file not listed runs after these; the order changes no result.
FILE_SECONDS = {
    "test_hard_cases.py": 290, "test_engine.py": 222, "test_relax.py": 157,
    "test_packing.py": 72, "test_faults.py": 150, "test_physics.py": 61,
    "test_cli_analysis.py": 36, "test_reference_case.py": 36, "test_cli_run.py": 60,
    "test_plots.py": 15, "test_dask.py": 25, "test_model_choices.py": 45, "test_coast.py": 35,
    "test_sweeps.py": 70, "test_exchange.py": 45, "test_vibration.py": 80,
}


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=lambda item: -FILE_SECONDS.get(item.path.name, 0))
