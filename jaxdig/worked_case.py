"""The worked case of ``docs/model.md`` §9 (``jaxdig/data/small_walled_case.json``).

An independent implementation of the model relaxed a small walled scene (80
grains, digger of diameter 6, recess 1.5) from a given overlapping placement
and ran 30 more bumps with given push draws, at a tolerance of 1e-20 on the
mean PE and KE per body. :func:`load` turns the file into what
:func:`jaxdig.run` takes; ``scripts/worked_case.py`` and the tests compare.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxdig.scene import Container, Digger, Grains, Numerics, Relax, Scene, Stop

#: expected-result keys in the file, by ``relax.scheme``
SCHEMES = {"reference": "reference_scheme", "one-eval": "one_evaluation_scheme"}

#: the worked case, shipped with the package
DEFAULT_PATH = Path(__file__).resolve().parent / "data" / "small_walled_case.json"


class WorkedCase(NamedTuple):
    """The case as jaxdig inputs: ``scene(scheme, tol, bumps)`` builds the
    scene, ``packing`` the starting placement (a :class:`Packings` of one),
    ``push_table`` [1, P, 2] heading-frame draws, ``expected(scheme)`` the
    relaxed digger positions [B, 2] and capture counts [B]."""
    data: dict

    def scene(self, scheme: str = "reference", tol: float | None = None,
              bumps: int | None = None) -> Scene:
        d = self.data
        c, dg, k = d["container"], d["digger"], d["contact"]
        tol = d["relax"]["tol_pe"] if tol is None else tol
        bumps = len(d["expected"][SCHEMES[scheme]]) if bumps is None else bumps
        return Scene(
            name="worked-case",
            container=Container(c["length"], c["width"], c["boundary"]),
            grains=Grains(count=len(d["diameters"])),
            digger=Digger(diameter=dg["diameter"], recess=dg["recess"], start=tuple(dg["start"]),
                          heading=dg["heading_degrees"], mass=dg["mass"]),
            relax=Relax(method="verlet", scheme=scheme, dt=d["relax"]["dt"], tol_pe=tol, tol_ke=tol,
                        max_steps=10_000_000),
            stop=Stop(max_ejections=1000, max_travel=10.0, max_bumps=bumps),
            numerics=Numerics(chunk_steps=500_000),
        ).replace({"contact.b_n": k["b_n"], "contact.b_t": k["b_t"], "contact.mu": k["mu"],
                   "contact.eps": k["eps"], "contact.digger_damping": k["digger_damping"],
                   "protocol.eject_offset": d["protocol"]["eject_offset"]})

    @property
    def packing(self):
        from jaxdig.packing import Packings
        d = self.data
        return Packings.from_arrays(np.asarray(d["initial_positions"])[None],
                                    np.asarray(d["diameters"])[None],
                                    np.asarray(d["digger"]["start"])[None])

    @property
    def push_table(self) -> np.ndarray:
        return np.asarray(self.data["push_draws_heading_frame"])[None]

    def expected(self, scheme: str) -> tuple[np.ndarray, np.ndarray]:
        rows = self.data["expected"][SCHEMES[scheme]]
        return (np.array([r["digger_position"] for r in rows]),
                np.array([r["captured"] for r in rows]))

    def run(self, scheme: str = "reference", tol: float | None = None, bumps: int | None = None):
        """Run the case with jaxdig; returns the results Dataset."""
        from jaxdig.api import run
        return run(self.scene(scheme, tol, bumps), 1, packings=self.packing,
                   push_table=self.push_table)


def load(path: str | Path = DEFAULT_PATH) -> WorkedCase:
    return WorkedCase(json.loads(Path(path).read_text()))
