"""Plain-array entry points to the forces, for tests, notebooks and users."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jaxdig import _backend
from jaxdig.errors import ArgumentError, checked_array
from jaxdig.physics.compose import make_model, params_from_scene
from jaxdig.physics.terms import Bodies, Params
from jaxdig.scene import Scene


@functools.lru_cache(maxsize=32)
def compiled_forces(scene: Scene):
    """``(model, evaluate)``: the scene's force model and its jitted
    ``evaluate(bodies, nbr_idx, params) -> Forces``, made once per scene
    (the physics tests compare formats and boundaries through it)."""
    model = make_model(scene)

    @jax.jit
    def evaluate(bodies, nbr_idx, params):
        return model.forces(bodies, nbr_idx, params)

    return model, evaluate


def _bodies(scene, positions, velocities, diameters, digger_position, digger_velocity):
    """The arrays as Bodies in the scene's dtype; a wrong shape or a
    non-finite value is one ArgumentError naming the argument."""
    if not isinstance(scene, Scene):
        raise ArgumentError(f"scene: must be a jaxdig Scene, not {type(scene).__name__}")
    pos = checked_array("positions", positions, (None, 2), "[N, 2]")
    n = pos.shape[0]
    diam = checked_array("diameters", diameters, (n,), f"[N] = [{n}], as positions")
    vel = (jnp.zeros(pos.shape) if velocities is None else
           checked_array("velocities", velocities, (n, 2), f"[N, 2] = [{n}, 2], as positions"))
    dpos = checked_array("digger_position", digger_position, (2,), "[2]")
    dvel = (jnp.zeros(2) if digger_velocity is None else
            checked_array("digger_velocity", digger_velocity, (2,), "[2]"))
    dtype = _backend.real_dtype(scene)
    return Bodies(*(jnp.asarray(a, dtype) for a in (pos, vel, diam, dpos, dvel)))


def _evaluate(scene, bodies):
    model, evaluate = compiled_forces(scene)
    nbrs = model.neighbor_fn.allocate(model.to_cells(bodies.pos))
    return evaluate(bodies, nbrs.idx, params_from_scene(scene))


def evaluate_forces(scene: Scene, positions, velocities, diameters, digger_position,
                    digger_velocity):
    """Total force on every grain and on the digger (docs/model.md §3-4).

    Args:
      scene: the scene whose contact law, digger, recess and boundary apply.
      positions: grain centres [N, 2] in d_s.
      velocities: grain velocities [N, 2] (None for zeros).
      diameters: grain diameters [N] in d_s.
      digger_position: digger centre [2].
      digger_velocity: digger velocity [2] (None for zero).

    A wrong shape, or a value that is not finite, is one
    :class:`jaxdig.errors.ArgumentError` naming the argument.

    Returns:
      ``(grain_forces [N, 2], digger_force [2])`` in eps/d_s.
    """
    f = _evaluate(scene, _bodies(scene, positions, velocities, diameters,
                                 digger_position, digger_velocity))
    return f.grain_force, f.digger_force


def potential_energy(scene: Scene, positions, velocities, diameters, digger_position,
                     digger_velocity=None):
    """Total elastic energy (eps) of every contact: grain pairs, grain-digger
    (disk and recess walls) and container walls. Velocities are ignored."""
    b = _bodies(scene, positions, None, diameters, digger_position, None)
    return _evaluate(scene, b).energy


def resistance_force(digger_contacts, bodies: Bodies, params: Params):
    """The force the grains exert on the digger, contact by contact (docs/model.md §5
    step 4): the net vector [2] and the sums of |x| and |y| components [2]
    over contacts (each disk contact and each recess-wall contact counts
    once)."""
    rows, _ = digger_contacts(bodies, params)
    on_digger = -rows
    return jnp.sum(on_digger, axis=(0, 1)), jnp.sum(jnp.abs(on_digger), axis=(0, 1))
