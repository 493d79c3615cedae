"""JAX set-up shared by the numerical core: 64-bit mode and dtypes.

The model's default tolerances (mean energies below 1e-12 per body, SPEC 5)
are out of reach of single precision, so the core enables JAX's x64 mode when
it is imported; a scene asks for ``float32`` explicitly through
``numerics.dtype``.
"""

import os
import sys

# XLA's CPU thread pool costs more than it gives on the small arrays of one
# packing; the ``cores`` strategy instead runs one host device per core.
# These flags only take effect if jaxdig is imported before JAX starts; set
# JAXDIG_XLA_FLAGS=0 to leave XLA_FLAGS alone.
CPU_FLAGS = ("--xla_cpu_multi_thread_eigen=false", "intra_op_parallelism_threads=1")
if "jax" not in sys.modules and os.environ.get("JAXDIG_XLA_FLAGS", "1") != "0":
    flags = os.environ.get("XLA_FLAGS", "")
    extra = [f for f in CPU_FLAGS if f.split("=")[0] not in flags]
    if "xla_force_host_platform_device_count" not in flags:
        extra.append(f"--xla_force_host_platform_device_count={os.cpu_count() or 1}")
    os.environ["XLA_FLAGS"] = " ".join([flags] + extra).strip()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

jax.config.update("jax_enable_x64", True)


def real_dtype(scene):
    """The floating dtype a scene computes in."""
    return jnp.float64 if scene.numerics.dtype == "float64" else jnp.float32
