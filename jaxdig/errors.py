"""User-facing errors.

:class:`JaxdigError` is an error the user can act on (a bad argument, a
missing or incompatible file); the command line prints its message as one
line, without a traceback. Scene validation raises
:class:`jaxdig.scene.SceneError` instead. :class:`RealisationError` is a
realisation's task that failed in a run with workers: the run stops at
once and keeps what the other tasks computed. :func:`checked_array` is the
one check of an array argument's shape and finiteness
(:func:`jaxdig.evaluate_forces`, :meth:`jaxdig.Packings.from_arrays`).
"""

__all__ = ["JaxdigError", "ArgumentError", "RealisationError"]


class JaxdigError(Exception):
    """An error caused by the user's input, reported as one line."""


class ArgumentError(JaxdigError, ValueError):
    """A bad argument of a Python call (:func:`jaxdig.run`), found before
    anything is computed: one line naming the argument and what it allows.
    A ``ValueError`` too, as Python's own argument errors are."""


class RealisationError(RuntimeError):
    """A realisation's task failed in a run with worker processes or an
    executor (:func:`jaxdig._engine.pool.run_groups`). The run stopped as soon as
    the failure was seen: tasks not started were cancelled, and on the local
    pool the running ones saved their checkpoints (if the run has any) after
    their chunk in flight and stopped. The task's own error is the
    ``__cause__``.

    Attributes:
      index: the failed realisation (``None`` if a worker process died,
        which fails every task it had not finished and cannot say whose).
      headline: what failed, in one line.
      finished: the indices of the realisations that had run to their stop
        rule, in the run's order.
      records: their plain records (:func:`jaxdig._engine.records.join_records`),
        ``None`` if none had finished.
      partial: the same as an ``xarray.Dataset`` (set by :func:`jaxdig.run`;
        ``None`` if none had finished).
    """

    def __init__(self, message: str, *, index: int | None, finished: list, records=None,
                 headline: str | None = None):
        super().__init__(message)
        self.index = index
        self.finished = list(finished)
        self.records = records
        self.headline = message if headline is None else headline
        self.partial = None

    def __reduce__(self):
        # keyword-only arguments: pickle (an outer process pool, Dask) needs
        # to be told how to rebuild the error
        return (_rebuild_realisation_error,
                (str(self), self.index, self.finished, self.records, self.headline, self.partial))


def _rebuild_realisation_error(message, index, finished, records, headline, partial):
    err = RealisationError(message, index=index, finished=finished, records=records,
                           headline=headline)
    err.partial = partial
    return err


def checked_array(name: str, value, shape: tuple, label: str):
    """``value`` as a finite float64 NumPy array of ``shape`` (an entry None
    takes any size; an int fixes it), else an ArgumentError naming ``name``
    and ``label``, the shape in words (``"[N, 2]"``). A JAX tracer (the
    argument of a function under ``jax.grad`` or ``jit``) is returned as it
    is once its shape is checked."""
    import numpy as np

    # (a tracer, under jax.grad or jit, has a shape but no values: it goes on
    # untouched, so the derivative survives)
    tracer = _is_tracer(value)
    array = value
    if not tracer:
        try:
            array = np.asarray(value, np.float64)
        except (TypeError, ValueError):
            raise ArgumentError(f"{name}: must be a numeric array of shape {label}") from None
    if len(array.shape) != len(shape) or any(want is not None and got != want
                                             for got, want in zip(array.shape, shape)):
        raise ArgumentError(f"{name} has shape {list(array.shape)}: must be {label}")
    if not tracer and not np.isfinite(array).all():
        bad = int((~np.isfinite(array)).sum())
        raise ArgumentError(f"{name}: must be finite ({bad} value{'s are' if bad > 1 else ' is'} "
                            f"not)")
    return array


def _is_tracer(value) -> bool:
    """Whether ``value`` is a JAX tracer (without importing JAX)."""
    import sys

    jax = sys.modules.get("jax")
    return jax is not None and isinstance(value, jax.core.Tracer)
