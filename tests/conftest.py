"""Test set-up.

* A JAX persistent compilation cache for the whole session, shared by the
  xdist workers and by every subprocess the tests start (``jaxdig run``,
  ``run(workers=2)``): the suite builds the same few scenes' programs in
  many places (fresh closures, fresh processes), and XLA's cache is keyed by
  the compiled program itself, so each one compiles once per session. It is
  a fresh temporary folder (removed at the end), unless
  ``JAX_COMPILATION_CACHE_DIR`` is already set, which is then used as it is.
* Then import jaxdig before any test module imports JAX, so its XLA CPU flags
  (one host device per core, single-threaded Eigen) are in force as they are
  for users, and the core's x64 mode is on.
"""

import atexit
import os
import shutil
import tempfile

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    # set in the first process that loads this file (xdist's controller, or
    # the only one); the workers and subprocesses inherit it
    _cache = tempfile.mkdtemp(prefix="jaxdig-tests-xla-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    # a bound turns on JAX's eviction, whose file lock keeps a worker from
    # reading an entry another process is still writing
    os.environ["JAX_COMPILATION_CACHE_MAX_SIZE"] = str(4 << 30)
# cache every compile, however quick or small (the defaults skip those under 1 s)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jaxdig  # noqa: E402,F401  (sets XLA_FLAGS before JAX starts)
from jaxdig import _backend  # noqa: E402,F401  (x64)
