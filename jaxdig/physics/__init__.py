"""The model's forces (SPEC 3-4): one module of small term factories
(:mod:`~jaxdig.physics.terms`), one composer (:mod:`~jaxdig.physics.compose`),
and the plain-array entry points :func:`evaluate_forces` and
:func:`potential_energy` for tests and users."""

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
from jaxdig.physics.api import evaluate_forces, potential_energy, resistance_force
from jaxdig.physics.compose import (Forces, Model, all_pairs, allocate_neighbors, make_model, overflowed,
                                    needs_rebuild, params_from_scene, rebuild_neighbors,
                                    update_neighbors)
from jaxdig.physics.terms import Bodies, Params

__all__ = ["Bodies", "Params", "Forces", "Model", "make_model", "params_from_scene",
           "allocate_neighbors", "all_pairs", "rebuild_neighbors", "update_neighbors", "needs_rebuild",
           "overflowed", "evaluate_forces", "potential_energy", "resistance_force"]
