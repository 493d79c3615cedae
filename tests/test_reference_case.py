"""The worked case of docs/model.md §9 (jaxdig/data/small_walled_case.json):
jaxdig must reproduce the independent implementation's relaxed digger
positions after each of 31 bumps to ~1e-8 d_s, for both integration schemes.

At the case's tolerance (mean PE and KE per body below 1e-20) that takes
millions of steps, so the full check is ``slow``; the default suite runs the
first two bumps at a looser tolerance, which already exercises the capture at
bump 1.
"""

import numpy as np
import pytest

from jaxdig import worked_case


@pytest.fixture(scope="module")
def case():
    if not worked_case.DEFAULT_PATH.exists():
        pytest.skip(f"{worked_case.DEFAULT_PATH} not available")
    return worked_case.load()


def test_first_bumps_at_a_loose_tolerance(case):
    bumps, scheme = 2, "one-eval"
    ds = case.run(scheme, tol=1e-10, bumps=bumps)
    where, captured = case.expected(scheme)
    assert np.array_equal(ds.n_ejected.values[0, :bumps], captured[:bumps])
    # a 1e-10 tolerance leaves the digger ~1e-3 d_s short of the tight minimum
    assert np.abs(ds.digger_position.values[0, :bumps] - where[:bumps]).max() < 5e-3


@pytest.mark.slow
@pytest.mark.parametrize("scheme", list(worked_case.SCHEMES))
def test_all_bumps_to_1e_8(case, scheme):
    ds = case.run(scheme)
    where, captured = case.expected(scheme)
    bumps = len(where)
    assert int(ds.n_bumps[0]) == bumps
    assert np.array_equal(ds.n_ejected.values[0, :bumps], captured)
    err = np.abs(ds.digger_position.values[0, :bumps] - where).max()
    assert err < 1e-8, f"largest deviation {err:.2e} d_s"
