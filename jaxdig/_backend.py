"""JAX set-up shared by the numerical core: 64-bit mode and dtypes.

The model's default tolerances (mean energies below 1e-12 per body, docs/model.md §5)
are out of reach of single precision, so the core enables JAX's x64 mode when
it is imported; a scene asks for ``float32`` explicitly through
``numerics.dtype``.
"""

import warnings

from jaxdig import _xla_flags  # noqa: F401  (before JAX starts)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

jax.config.update("jax_enable_x64", True)

# jax-md 0.2.29's dense neighbour-list pruning scatters int64 into int32
# under x64; harmless today, and not ours to fix.
warnings.filterwarnings("ignore", message="scatter inputs have incompatible types",
                        category=FutureWarning)


def real_dtype(scene):
    """The floating dtype a scene computes in."""
    return jnp.float64 if scene.numerics.dtype == "float64" else jnp.float32
