"""Shared machinery of the relaxation benchmarks: one bump of the protocol
from a given relaxed state, and a batch of independent relaxations run on
every host CPU device (the engine's ``cores`` layout: ``shard_map`` over the
devices, ``lax.map`` over each device's share, so every relaxation stops on
its own step count).

Not part of the package: the engine strings bumps together itself; these
pieces let a benchmark start many relaxers from the *same* pre-bump states.
"""

from __future__ import annotations

import functools
import time

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags first)
import jax
import jax.numpy as jnp
import numpy as np

from jaxdig._engine.records import MAX_CAPTURE_IDS
from jaxdig._params import static_part
from jaxdig.physics.compose import make_model, params_from_scene
from jaxdig.physics.neighbors import allocate_neighbors, default_capacity
from jaxdig.physics.terms import Bodies, digger_geometry
from jaxdig.protocol import STREAM_PUSH, capture, draw_push, push_digger, realisation_key
from jaxdig.relax import make_relaxer, relax_loop
from jaxdig.status import Status


class State:
    """Relaxed states of a batch, numpy arrays ``[B, ...]``."""

    def __init__(self, pos, vel, dpos, dvel):
        self.pos, self.vel, self.dpos, self.dvel = (np.asarray(a) for a in (pos, vel, dpos, dvel))

    def take(self, idx):
        return State(self.pos[idx], self.vel[idx], self.dpos[idx], self.dvel[idx])

    @staticmethod
    def concat(states):
        return State(*(np.concatenate([getattr(s, f) for s in states])
                       for f in ("pos", "vel", "dpos", "dvel")))


@functools.lru_cache(maxsize=None)
def bump_fn(scene):
    """``jit(vmap(bump))(pos, vel, diam, dpos, dvel, key, n_push, params)``:
    docs/model.md §5 steps 2-3 from a relaxed state (capture and eject, or push with
    the push draw ``fold_in(key, n_push)``). Returns the new grain and digger
    positions and whether it was a capture."""
    model = make_model(scene)
    cap_fn = capture(digger_geometry(model.displacement, recess=scene.digger.recess > 0),
                     MAX_CAPTURE_IDS)

    def bump(pos, vel, diam, dpos, dvel, key, n_push, p):
        cap = cap_fn(Bodies(pos, vel, diam, dpos, dvel), p)
        captured = cap.count > 0
        draw = draw_push(jax.random.fold_in(key, n_push), p)
        new_dpos = jnp.where(captured, dpos, push_digger(dpos, draw, p))
        return cap.pos, new_dpos, captured

    return jax.jit(jax.vmap(bump, (0, 0, 0, 0, 0, 0, 0, None)))


@functools.lru_cache(maxsize=None)
def relax_fn(scene, n_batch: int):
    """A jitted ``(bodies [B], nbrs [B], params [B]) -> (RelaxResult, nbrs)``
    for ``n_batch`` independent relaxations with the scene's relaxer, the
    batch split over the host devices (padded to a multiple of their count)."""
    from jax.sharding import Mesh, PartitionSpec as P
    from jax import shard_map

    model = make_model(scene)
    cons = make_model(scene, conservative=True) if scene.relax.method == "fire" else None
    loop = relax_loop(make_relaxer(scene, model, cons), model)

    def mapped(b, nbrs, p):
        return jax.lax.map(lambda a: loop(*a), (b, nbrs, p))

    devices = jax.devices()
    spec = P("lanes")
    sharded = shard_map(mapped, mesh=Mesh(np.array(devices), ("lanes",)),
                        in_specs=(spec, spec, spec), out_specs=(spec, spec))
    return model, jax.jit(sharded), len(devices)


def lane_params(scene, n):
    p = params_from_scene(scene)
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), p)


def relax_batch(scene, pos, vel, diam, dpos, dvel, *, capacity_factor=1.5):
    """Relax a batch of configurations with ``scene``'s relaxer.

    Returns ``(State, steps [B], status [B], seconds)``; seconds is the wall
    time of the compiled call alone (the first call of a shape compiles
    first: call :func:`warm` to keep compilation out of timings)."""
    dtype = _backend.real_dtype(scene)
    n = len(pos)
    model, fn, n_dev = relax_fn(static_part(scene), n)
    pad = (-n) % n_dev
    take = lambda a: np.concatenate([a, np.repeat(a[:1], pad, axis=0)]) if pad else a
    pos, vel, diam, dpos, dvel = (take(np.asarray(a)) for a in (pos, vel, diam, dpos, dvel))
    cap = int(default_capacity(scene) * capacity_factor)
    # with the digger's position: its contacts over the grains in reach, as
    # in the engine (the pruned list's candidates)
    nbrs = [allocate_neighbors(model, jnp.asarray(x, dtype), cap, jnp.asarray(d, dtype),
                               jnp.asarray(X, dtype))
            for x, d, X in zip(pos, diam, dpos)]
    nbrs = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *nbrs)
    b = Bodies(*(jnp.asarray(a, dtype) for a in (pos, vel, diam, dpos, dvel)))
    p = lane_params(scene, len(pos))
    t0 = time.perf_counter()
    res, _ = fn(b, nbrs, p)
    jax.block_until_ready(res)
    seconds = time.perf_counter() - t0
    status = np.asarray(res.status)[:n]
    if np.any(status == Status.NEIGHBOR_OVERFLOW):
        raise RuntimeError("neighbour list overflow in a benchmark relaxation: raise capacity_factor")
    d = res.dyn
    state = State(np.asarray(d.pos)[:n], np.asarray(d.vel)[:n], np.asarray(d.dpos)[:n],
                  np.asarray(d.dvel)[:n])
    return state, np.asarray(res.steps)[:n], status, seconds


def push_keys(seed, realisations):
    return jnp.stack([realisation_key(seed, STREAM_PUSH, i) for i in realisations])


def apply_bumps(scene, state: State, diam, keys, n_push):
    """One bump from every relaxed state; returns (pos, dpos, captured)."""
    dtype = _backend.real_dtype(scene)
    fn = bump_fn(static_part(scene))
    pos, dpos, captured = fn(jnp.asarray(state.pos, dtype), jnp.asarray(state.vel, dtype),
                             jnp.asarray(diam, dtype), jnp.asarray(state.dpos, dtype),
                             jnp.asarray(state.dvel, dtype), keys, jnp.asarray(n_push, jnp.int32),
                             params_from_scene(scene))
    return np.asarray(pos), np.asarray(dpos), np.asarray(captured)
