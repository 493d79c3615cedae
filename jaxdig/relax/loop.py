"""A scene's relaxer, the stopping rule and health checks (status codes,
not exceptions), and the loop that relaxes one configuration to the
tolerances (:func:`relax`, for tests and notebooks; the engine runs its
own chunked loop over the same steps)."""

from __future__ import annotations

import functools
from typing import NamedTuple

from jaxdig import _backend
import jax
import jax.numpy as jnp

from jaxdig.physics.compose import Model
from jaxdig.physics.terms import Bodies, Params
from jaxdig.relax.coasting import coasting
from jaxdig.relax.fire import fire
from jaxdig.relax.hybrid import hybrid
from jaxdig.relax.sleeping import sleeping
from jaxdig.relax.state import DIVERGENCE_KE, Dynamics, Relaxer, vibrating
from jaxdig.relax.verlet import damped_verlet
from jaxdig.status import Status


def make_relaxer(scene, model: Model, conservative_model: Model | None = None) -> Relaxer:
    """The relaxer a scene asks for (``relax.method``, ``relax.scheme``;
    damped Verlet on the awake grains only with ``sleep.enabled``,
    :mod:`jaxdig.relax.sleeping`)."""
    if scene.relax.method == "hybrid":
        # the hybrid's damped phase is one-eval unless exact-drag is asked for
        return hybrid(model, "exact-drag" if scene.relax.scheme == "exact-drag" else "one-eval",
                      creep=scene.creep_applies,
                      creep_stages=scene.relax.creep_stages)
    if scene.relax.method == "fire":
        if conservative_model is None:
            raise ValueError("FIRE needs the conservative model (make_model(scene, conservative=True))")
        return fire(conservative_model)
    def damped(model: Model) -> Relaxer:
        step = damped_verlet(model, scene.relax.scheme)
        if scene.relax.coast and scene.contact.mu > 0:
            return coasting(step, model, scheme=scene.relax.scheme,
                            walls=None if scene.periodic else scene.box,
                            recess=scene.digger.recess > 0, rule=scene.relax.stop_rule)
        return step

    if scene.effects().sleeping:
        from jaxdig.physics.neighbors import pruned_slots
        return sleeping(model, damped, n=scene.n_grains, box=scene.box,
                        pair_slots=pruned_slots(model, model.capacity),
                        drag_cached=scene.relax.scheme != "exact-drag")
    return damped(model)


def converged(dyn: Dynamics, p: Params) -> jax.Array:
    """The stopping rule: the potential and kinetic measures of
    ``relax.stop_rule`` (docs/model.md §5: mean PE and mean KE per body) both below
    their tolerances; with a vibrating recess, once it has stopped
    (docs/model.md §5.2: ``t >= vibration.duration``), never before."""
    done = (dyn.pe < p.tol_pe) & (dyn.ke < p.tol_ke)
    if dyn.clock is not None:
        done = done & ~vibrating(dyn, p)
    return done


def health(dyn: Dynamics) -> jax.Array:
    """Status code of a state: RUNNING, NONFINITE or DIVERGED."""
    finite = (jnp.all(jnp.isfinite(dyn.pos)) & jnp.all(jnp.isfinite(dyn.vel))
              & jnp.all(jnp.isfinite(dyn.dpos)) & jnp.isfinite(dyn.pe) & jnp.isfinite(dyn.ke))
    return jnp.where(~finite, Status.NONFINITE,
                     jnp.where(dyn.ke > DIVERGENCE_KE, Status.DIVERGED, Status.RUNNING)).astype(jnp.int32)


def outcome(dyn: Dynamics, steps, p: Params) -> jax.Array:
    """How a relaxation stands after ``steps`` steps: NONFINITE or DIVERGED
    if the state is unhealthy, STEP_LIMIT if ``p.max_steps`` steps did not
    meet the tolerances, RUNNING otherwise (converged or still going)."""
    h = health(dyn)
    limit = ~converged(dyn, p) & (steps >= p.max_steps)
    return jnp.where(h != Status.RUNNING, h,
                     jnp.where(limit, Status.STEP_LIMIT, Status.RUNNING)).astype(jnp.int32)


class RelaxResult(NamedTuple):
    """Outcome of :func:`relax`: the final state, the steps taken and a
    status (RUNNING means converged; STEP_LIMIT, NONFINITE or DIVERGED)."""
    dyn: Dynamics
    steps: jax.Array
    status: jax.Array


def relax_loop(relaxer: Relaxer, model: Model):
    """A jit-able loop ``(bodies, nbrs, params) -> (RelaxResult, nbrs)`` that
    steps until converged, failed or ``params.max_steps``, keeping the
    neighbour list current (jax-md's skin rule)."""
    from jaxdig.physics.neighbors import overflowed, update_neighbors

    def run(b: Bodies, nbrs, p: Params):
        dyn = relaxer.init(b, nbrs.idx, p)

        def cond(c):
            dyn, nbrs, steps, status = c
            return (status == Status.RUNNING) & ~converged(dyn, p) & ~overflowed(nbrs)

        def body(c):
            dyn, nbrs, steps, _ = c
            dyn = relaxer.step(dyn, b.diam, nbrs.idx, p)
            nbrs = update_neighbors(model, nbrs, dyn.pos, dyn.dpos)
            return dyn, nbrs, steps + 1, outcome(dyn, steps + 1, p)

        steps0 = jnp.zeros((), jnp.int32)
        dyn, nbrs, steps, status = jax.lax.while_loop(
            cond, body, (dyn, nbrs, steps0, outcome(dyn, steps0, p)))
        status = jnp.where(overflowed(nbrs), Status.NEIGHBOR_OVERFLOW, status)
        return RelaxResult(dyn, steps, status.astype(jnp.int32)), nbrs

    return run


def relax(scene, positions, diameters, digger_position, velocities=None, digger_velocity=None):
    """Relax one configuration with the scene's relaxer until the docs/model.md §5
    tolerances hold (or ``relax.max_steps``); returns a :class:`RelaxResult`.
    A vibrating recess (docs/model.md §5.2) vibrates here as in the
    relaxation after a push, from the start for ``vibration.duration``.

    Args:
      scene: the scene (physics, relaxer, tolerances).
      positions: grain centres [N, 2]; diameters: [N]; digger_position: [2].
      velocities, digger_velocity: starting velocities (zero if None).
    """
    from jaxdig._params import params_from_scene, static_part
    from jaxdig.physics.neighbors import allocate_neighbors, grow_capacity

    dtype = _backend.real_dtype(scene)
    # keyed on the scene's static part: tolerances, dt, coefficients and the
    # step limit are traced, so changing them does not recompile
    model, run = _compiled_relax(static_part(scene))
    pos = jnp.asarray(positions, dtype)
    vel = jnp.zeros_like(pos) if velocities is None else jnp.asarray(velocities, dtype)
    dvel = jnp.zeros(2, dtype) if digger_velocity is None else jnp.asarray(digger_velocity, dtype)
    b = Bodies(pos, vel, jnp.asarray(diameters, dtype), jnp.asarray(digger_position, dtype), dvel)
    capacity = model.capacity
    while True:
        nbrs = allocate_neighbors(model, pos, capacity, b.diam, b.dpos)
        result, nbrs = run(b, nbrs, params_from_scene(scene, dtype))
        if int(result.status) != Status.NEIGHBOR_OVERFLOW:
            return result
        capacity = grow_capacity(capacity)


@functools.lru_cache(maxsize=16)
def _compiled_relax(scene):
    """The scene's model and jitted relaxation loop (compiled once per static
    scene, :func:`jaxdig._params.static_part`)."""
    from jaxdig.physics.compose import make_model

    model = make_model(scene)
    cons = make_model(scene, conservative=True) if scene.relax.method == "fire" else None
    return model, jax.jit(relax_loop(make_relaxer(scene, model, cons), model))
