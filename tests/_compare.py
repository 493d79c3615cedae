"""Comparison helpers shared by the test files (not a test module)."""

from __future__ import annotations

import numpy as np


def assert_same_datasets(a, b, skip=("wall_time",), names=None) -> None:
    """The variables ``names`` (default: every variable of ``b`` but
    ``skip``) of the results datasets ``a`` and ``b``, bit for bit, NaN
    padding included."""
    for name in names if names is not None else [n for n in b.data_vars if n not in skip]:
        x, y = a[name].values, b[name].values
        assert np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"), name


def one_line(exc, field: str) -> str:
    """The message of ``exc``: one line that names ``field``."""
    message = str(exc)
    assert "\n" not in message and field in message, message
    return message
