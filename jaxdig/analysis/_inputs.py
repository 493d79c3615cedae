"""Argument checks shared by the analysis modules: one-line errors that
name the argument and its range."""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any, Sequence

import xarray as xr

from jaxdig.errors import JaxdigError


def check_number(name: str, value: Any, lo: float, hi: float = math.inf, *, integer: bool = False,
           lo_open: bool = False, hi_open: bool = False):
    """``value`` if it is a number in the range, else a one-line JaxdigError."""
    kind = Integral if integer else Real
    if isinstance(value, bool) or not isinstance(value, kind):
        raise JaxdigError(f"{name} = {value!r}: must be {'an integer' if integer else 'a number'}")
    bad_lo = value <= lo if lo_open else value < lo
    bad_hi = value >= hi if hi_open else value > hi
    if bad_lo or bad_hi or (not integer and not math.isfinite(value)):
        left = "(" if lo_open else "["
        right = ")" if hi_open or hi == math.inf else "]"
        top = "inf" if hi == math.inf else f"{hi:g}"
        raise JaxdigError(f"{name} = {value!r}: must lie in {left}{lo:g}, {top}{right}")
    return value


def require(ds: xr.Dataset, names: Sequence[str]) -> None:
    if "digger" in ds.dims:
        # several diggers (docs/model.md §5.4): the paper's statistics are
        # of one digger's run
        raise JaxdigError(f"the results hold {ds.sizes['digger']} diggers (digger.others, "
                          f"docs/model.md §5.4): the analysis reads one digger's results")
    missing = [n for n in names if n not in ds.variables]
    if missing:
        raise JaxdigError(f"dataset lacks {', '.join(missing)}: not a jaxdig results dataset")
