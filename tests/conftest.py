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

from jaxdig import _compile_cache  # (no JAX)

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    # set in the first process that loads this file (xdist's controller, or
    # the only one); the workers and subprocesses inherit it. The command
    # line's settings (jaxdig/_compile_cache.py): every compile, however
    # quick or small, and a bound, whose eviction locks the folder so that no
    # worker reads an entry another process is still writing
    _cache = tempfile.mkdtemp(prefix="jaxdig-tests-xla-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ[_compile_cache.ENV] = _cache
    _compile_cache.enable()

import jaxdig  # noqa: E402,F401  (sets XLA_FLAGS before JAX starts)
from jaxdig import _backend  # noqa: E402,F401  (x64)
