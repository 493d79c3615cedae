"""Test set-up: import jaxdig before any test module imports JAX, so its XLA
CPU flags (one host device per core, single-threaded Eigen) are in force as
they are for users, and the core's x64 mode is on."""

import jaxdig  # noqa: F401  (sets XLA_FLAGS before JAX starts)
from jaxdig import _backend  # noqa: F401  (x64)
