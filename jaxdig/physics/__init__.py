"""The model's forces (docs/model.md §3-4): one module of small term factories
(:mod:`~jaxdig.physics.terms`), one composer (:mod:`~jaxdig.physics.compose`),
the neighbour lists the forces run over (:mod:`~jaxdig.physics.neighbors`),
and the plain-array entry points :func:`evaluate_forces` and
:func:`potential_energy` for tests and users."""

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
from jaxdig.physics.api import evaluate_forces, potential_energy, resistance_force
from jaxdig.physics.compose import Forces, Model, make_model, make_space, params_from_scene
from jaxdig.physics.neighbors import (PairIndex, PrunedNeighbors, all_pairs, allocate_neighbors,
                                      default_capacity, grow_capacity, needs_rebuild, overflowed,
                                      rebuild_neighbors, update_neighbors)
from jaxdig.physics.terms import Bodies, Params

__all__ = ["Bodies", "Params", "Forces", "Model", "make_model", "make_space", "params_from_scene",
           "PairIndex", "PrunedNeighbors", "allocate_neighbors", "all_pairs", "default_capacity",
           "grow_capacity", "rebuild_neighbors", "update_neighbors", "needs_rebuild", "overflowed",
           "evaluate_forces", "potential_energy", "resistance_force"]
