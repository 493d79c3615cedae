"""The worked case of SPEC 9 (shared/reference/small_walled_case.json).

An independent implementation of SPEC.md relaxed a small walled scene (80
grains, digger of diameter 6, recess 1.5) from a given overlapping placement
and ran 30 more bumps with given push draws; we must reproduce its relaxed
digger positions to ~1e-8 d_s for both integration schemes. At its tolerance
(mean PE and KE per body below 1e-20) that takes millions of steps, so the
full check is ``slow``; the default suite runs the first bumps at a looser
tolerance, which already exercises the capture at bump 1.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from jaxdig.engine import run
from jaxdig.packing import Packings
from jaxdig.scene import Container, Digger, Grains, Numerics, Relax, Scene, Stop

CASE_FILE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "small_walled_case.json"
SCHEMES = {"reference": "reference_scheme", "one-eval": "one_evaluation_scheme"}


@pytest.fixture(scope="module")
def case():
    if not CASE_FILE.exists():
        pytest.skip(f"{CASE_FILE} not available")
    return json.loads(CASE_FILE.read_text())


def _scene(case, scheme, tol, bumps):
    c, d, k = case["container"], case["digger"], case["contact"]
    return Scene(
        name="worked-case",
        container=Container(c["length"], c["width"], c["boundary"]),
        grains=Grains(count=len(case["diameters"])),
        digger=Digger(diameter=d["diameter"], recess=d["recess"], start=tuple(d["start"]),
                      heading=d["heading_degrees"], mass=d["mass"]),
        relax=Relax(scheme=scheme, dt=case["relax"]["dt"], tol_pe=tol, tol_ke=tol,
                    max_steps=10_000_000),
        stop=Stop(max_ejections=1000, max_travel=10.0, max_bumps=bumps),
        numerics=Numerics(chunk_steps=500_000),
    ).replace({"contact.b_n": k["b_n"], "contact.b_t": k["b_t"], "contact.mu": k["mu"],
               "contact.eps": k["eps"], "contact.digger_damping": k["digger_damping"],
               "protocol.eject_offset": case["protocol"]["eject_offset"]})


def _run(case, scheme, tol, bumps):
    pos = np.asarray(case["initial_positions"])[None]
    n = pos.shape[1]
    packings = Packings(**{f: None for f in Packings._fields})._replace(
        positions=pos, diameters=np.asarray(case["diameters"])[None],
        digger_position=np.asarray(case["digger"]["start"])[None], phi=np.zeros(1),
        max_overlap=np.zeros(1), indices=np.zeros(1, int))
    table = np.asarray(case["push_draws_heading_frame"])[None]
    ds = run(_scene(case, scheme, tol, bumps), 1, packings=packings, push_table=table)
    assert ds.sizes["grain"] == n
    return ds


def _expected(case, scheme, bumps):
    rows = case["expected"][SCHEMES[scheme]][:bumps]
    return (np.array([r["digger_position"] for r in rows]),
            np.array([r["captured"] for r in rows]))


def test_first_bumps_at_a_loose_tolerance(case):
    bumps, scheme = 2, "one-eval"
    ds = _run(case, scheme, 1e-10, bumps)
    where, captured = _expected(case, scheme, bumps)
    got = ds.digger_position.values[0, :bumps]
    assert np.array_equal(ds.n_ejected.values[0, :bumps], captured)
    # a 1e-10 tolerance leaves the digger ~1e-3 d_s short of the tight minimum
    assert np.abs(got - where).max() < 5e-3


@pytest.mark.slow
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_all_bumps_to_1e_8(case, scheme):
    bumps = len(case["expected"][SCHEMES[scheme]])
    ds = _run(case, scheme, case["relax"]["tol_pe"], bumps)
    where, captured = _expected(case, scheme, bumps)
    assert np.array_equal(ds.n_ejected.values[0, :bumps], captured)
    err = np.abs(ds.digger_position.values[0, :bumps] - where).max()
    assert err < 1e-8, f"largest deviation {err:.2e} d_s"
