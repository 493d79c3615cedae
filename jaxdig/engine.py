"""The ensemble driver: many realisations of the bump protocol in one program.

Every realisation is a *lane* with its own state machine (SPEC 5): relaxing,
then, the moment its relaxation converges, recording the bump, applying the
stop rule and starting its next bump (capture or push) in the same compiled
loop, never waiting for the other lanes. The loop body is written over the
whole batch: the integration step is vmapped over lanes, while the rare
events (a lane finishing a bump, a neighbour list needing a rebuild) sit
behind one ``lax.cond`` on "any lane", so they cost nothing on the steps
where no lane needs them and a rebuild in one lane does not rebuild the
others.

The ``map`` and ``cores`` strategies run each lane alone, in a one-lane loop
(``lane_chunk``) that takes the same steps, rebuilds and bumps without the
batch's per-step selects and branches, and runs each phase of a relaxer with
phases (the hybrid) in a step function compiled for that phase alone.

The host runs the compiled loop in chunks of ``numerics.chunk_steps`` steps.
Between chunks it re-allocates overflowed neighbour lists and repeats the
chunk, collects the bump records, updates the progress bar and writes a
checkpoint. Strategies (``strategy=``): ``vmap`` (all lanes in one batched
loop), ``map`` (lanes one after another, the host calling one compiled
one-lane chunk for each lane, so one program serves every ensemble size),
``cores`` (lanes split over the host's CPU devices with
``shard_map``, each device running its share one after another), ``cores-vmap``
(the same split, each device's share one vmapped batch).
"""

from __future__ import annotations

import functools
import os
import sys
import time
from concurrent.futures import FIRST_EXCEPTION, wait
from pathlib import Path
from typing import Any, NamedTuple, Sequence

from jaxdig import _backend  # x64 and XLA flags before JAX starts
import jax
import jax.numpy as jnp
import numpy as np

from jaxdig.groups import (INDEX_LIMIT, SEED_LIMIT, checkpoint_files, checkpoints_of,
                           realisation_checkpoint, unwritable)
from jaxdig.packing import Packings, make_packings
from jaxdig.physics import api as physics_api
from jaxdig.physics.compose import (Model, allocate_neighbors, grow_capacity, make_model,
                                    needs_rebuild, overflowed, params_from_scene,
                                    update_neighbors)
from jaxdig.physics.terms import Bodies, Params, digger_geometry
from jaxdig.protocol import (STREAM_PUSH, capture, draw_push, push_digger,
                             realisation_key, stop_status, travel)
from jaxdig.relax import DIVERGENCE_KE, PHASE_ORDER, Dynamics, converged, make_relaxer, outcome
from jaxdig.scene import Scene
from jaxdig.status import Status

STRATEGIES = ("vmap", "map", "cores", "cores-vmap")

# bump kinds in the records
KIND_PUSH, KIND_EJECTION, KIND_INITIAL, KIND_PAD = 0, 1, 2, -1

#: indices of captured grains kept per bump (the count is always exact)
MAX_CAPTURE_IDS = 8

#: integration steps per iteration of the batched loop. A lane that converges inside the
#: block stops stepping at once (its state is that of the converging step)
#: and starts its next bump at the end of the block; health checks and bump
#: transitions run once per block. The neighbour lists are checked after
#: every step (jax-md's skin/2 rule, behind one cond on "any lane").
UNROLL = 4


class Records(NamedTuple):
    """One lane's bump records within a chunk, ``[C, ...]`` each."""
    bump: jax.Array
    kind: jax.Array
    n_ejected: jax.Array
    ejected: jax.Array
    n_push: jax.Array
    relax_steps: jax.Array
    pe: jax.Array
    ke: jax.Array
    digger_position: jax.Array
    resistance_force: jax.Array
    resistance_abs: jax.Array
    push_displacement: jax.Array
    relax_status: jax.Array


class Lane(NamedTuple):
    """The whole state of one realisation (a pytree; batched by the engine).

    ``bump`` is the index of the bump whose relaxation is under way; ``kind``,
    ``push``, ``n_captured``, ``captured``, ``res_net``/``res_abs`` describe it.
    """
    dyn: Dynamics
    nbrs: Any
    diam: jax.Array
    key: jax.Array
    start: jax.Array
    bump: jax.Array
    steps: jax.Array
    n_push: jax.Array
    n_eject: jax.Array
    status: jax.Array
    kind: jax.Array
    push: jax.Array
    n_captured: jax.Array
    captured: jax.Array
    res_net: jax.Array
    res_abs: jax.Array
    eject_count: jax.Array
    total_steps: jax.Array
    rec_count: jax.Array
    rec: Records


def step_due(model: Model, nbrs, dyn: Dynamics, steps, p: Params, *, sequenced: bool = True):
    """What the one-lane loop checks after every step, as one flag: the
    relaxation converged, reached ``max_steps`` or blew up (scalar health
    checks: a NaN energy compares false; ``outcome()`` has the full ones),
    or the neighbour list is stale. ``sequenced`` (the engine's form) orders
    the skin check after the step's energy (``needs_rebuild(...,
    after=pe)``); ``benchmarks/thunk_handoffs.py`` also times it without."""
    ok = jnp.isfinite(dyn.pe) & (dyn.ke < DIVERGENCE_KE)
    return (converged(dyn, p) | (steps >= p.max_steps) | ~ok
            | needs_rebuild(model, nbrs, dyn.pos, after=dyn.pe if sequenced else None,
                            dpos=dyn.dpos))


def _where(flag, a, b):
    return jax.tree_util.tree_map(lambda x, y: jnp.where(
        jnp.reshape(flag, flag.shape + (1,) * (x.ndim - flag.ndim)), x, y), a, b)


class Program(NamedTuple):
    """The compiled pieces of one scene: lane construction and the chunk."""
    scene: Scene
    model: Model
    init_lane: Any
    chunk: Any
    lane_chunk: Any


def make_program(scene: Scene, *, with_table: bool = False) -> Program:
    """The compiled pieces of ``scene`` (cached by the scene's static part:
    scenes that differ only in traced values share one program)."""
    return _make_program(static_part(scene), with_table=with_table)


def static_part(scene: Scene) -> Scene:
    """``scene`` with every traced value (see :class:`Params`) set to a
    canonical one: what decides the shape of the compiled program. The
    coefficients whose zero-ness switches a term keep it (1 or 0); the drag
    also keeps, for the hybrid, whether it overdamps the grains
    (``Scene.creep_applies``: its creep phase exists only then)."""
    c = scene.contact
    on = lambda v: 1.0 if v > 0 else 0.0
    mu = 5.0 if scene.creep_applies else on(c.mu)
    return scene.replace({
        "name": "static", "contact.eps": 1.0, "contact.b_n": on(c.b_n), "contact.b_t": on(c.b_t),
        "contact.mu": mu, "protocol.alpha_x": 1.0, "protocol.alpha_y": 1.0,
        "protocol.sigma": 0.01, "protocol.eject_offset": 0.0, "relax.dt": 0.01,
        "relax.tol_pe": 1e-12, "relax.tol_ke": 1e-12, "relax.max_steps": 1, "relax.switch": 1e-8,
        "relax.creep_switch": 1e-8 if scene.creep_applies else 0.0, "relax.creep_dt": 1.0,
        "stop.max_ejections": 1, "stop.max_travel": 1.0, "stop.max_bumps": 1,
        "digger.heading": 0.0, "digger.mass": 1.0, "numerics.chunk_steps": 1,
    })


@functools.lru_cache(maxsize=16)
def _make_program(scene: Scene, *, with_table: bool = False) -> Program:
    """Build the per-lane functions and the batched chunk loop of a scene.

    ``with_table``: pushes come from a per-lane table of heading-frame draws
    (cross-checks against an independent implementation) instead of the
    random stream.
    """
    model = make_model(scene)
    cons = make_model(scene, conservative=True) if scene.relax.method == "fire" else None
    relaxer = make_relaxer(scene, model, cons)
    dgeom = digger_geometry(model.displacement, recess=scene.digger.recess > 0)
    capture_fn = capture(dgeom, MAX_CAPTURE_IDS)
    dtype = _backend.real_dtype(scene)
    capacity_c = scene.numerics.record_capacity

    def empty_records():
        f = lambda *s: jnp.full((capacity_c,) + s, jnp.nan, dtype)
        i = lambda *s: jnp.full((capacity_c,) + s, -1, jnp.int32)
        return Records(i(), i(), i(), i(MAX_CAPTURE_IDS), i(), i(), f(), f(), f(2), f(2), f(2), f(2), i())

    def init_lane(pos, diam, dpos, key, nbrs, p: Params) -> Lane:
        b = Bodies(pos, jnp.zeros_like(pos), diam, dpos, jnp.zeros_like(dpos))
        dyn = relaxer.init(b, nbrs.idx, p)
        z = jnp.zeros((), jnp.int32)
        nan2 = jnp.full(2, jnp.nan, dtype)
        return Lane(dyn, nbrs, diam, key, dpos, z, z, z, z,
                    jnp.asarray(Status.RUNNING, jnp.int32), jnp.asarray(KIND_INITIAL, jnp.int32),
                    jnp.zeros(2, dtype), z, jnp.full(MAX_CAPTURE_IDS, -1, jnp.int32), nan2, nan2,
                    jnp.zeros(pos.shape[0], jnp.int32), z, z, empty_records())

    def record(lane: Lane, relax_status) -> Records:
        values = Records(lane.bump, lane.kind, lane.n_captured, lane.captured, lane.n_push,
                         lane.steps, lane.dyn.pe, lane.dyn.ke, lane.dyn.dpos, lane.res_net,
                         lane.res_abs, lane.push, relax_status)
        k = lane.rec_count
        return jax.tree_util.tree_map(lambda buf, v: buf.at[k].set(v), lane.rec, values)

    after_push = scene.protocol.capture_check == "pushed"

    def next_bump(lane: Lane, p: Params, table) -> Lane:
        """SPEC 5 steps 2-4: capture and eject, or push; then reset the
        relaxation. With ``protocol.capture_check = "pushed"`` (not SPEC)
        every bump pushes, and the capture check looks at the pushed state;
        a bump that captures is then an ejection event that also pushed,
        and its resistance force is that of the push (before the captured
        grains move)."""
        d = lane.dyn
        if table is None:
            draw = draw_push(jax.random.fold_in(lane.key, lane.n_push), p)
        else:
            draw = table[jnp.clip(lane.n_push, 0, table.shape[0] - 1)]
        if after_push:
            dpos = push_digger(d.dpos, draw, p)
            pushed = Bodies(d.pos, d.vel, lane.diam, dpos, d.dvel)
            cap = capture_fn(pushed, p)
            did_push = jnp.ones((), bool)
        else:
            cap = capture_fn(Bodies(d.pos, d.vel, lane.diam, d.dpos, d.dvel), p)
            draw = jnp.where(cap.count > 0, 0.0, draw)
            dpos = jnp.where(cap.count > 0, d.dpos, push_digger(d.dpos, draw, p))
            did_push = cap.count == 0
        captured = cap.count > 0
        nbrs = update_neighbors(model, lane.nbrs, cap.pos, dpos)
        nb = Bodies(cap.pos, d.vel, lane.diam, dpos, d.dvel)
        # the force of the push: on the grains as they were (pushed), or on
        # the bump's start (SPEC: no grain moved where the digger pushed)
        net, absum = physics_api.resistance_force(model.digger_contacts,
                                                  pushed if after_push else nb, p)
        nan2 = jnp.full(2, jnp.nan, dtype)
        dyn = relaxer.init(nb, nbrs.idx, p)
        return lane._replace(
            dyn=dyn, nbrs=nbrs, bump=lane.bump + 1, steps=jnp.zeros((), jnp.int32),
            n_push=lane.n_push + did_push.astype(jnp.int32),
            n_eject=lane.n_eject + cap.count,
            kind=jnp.where(captured, KIND_EJECTION, KIND_PUSH).astype(jnp.int32),
            push=draw, n_captured=cap.count, captured=cap.ids,
            res_net=jnp.where(did_push, net, nan2), res_abs=jnp.where(did_push, absum, nan2),
            eject_count=lane.eject_count + cap.mask.astype(jnp.int32))

    def finish(lane: Lane, flag, relax_status, p: Params, table) -> Lane:
        """Record the relaxed bump; stop the lane or start its next bump."""
        lane_rec = lane._replace(rec=record(lane, relax_status), rec_count=lane.rec_count + 1)
        moved = travel(lane.dyn.dpos, lane.start, p, scene.stop.travel)
        stop = stop_status(lane.n_eject, moved, lane.bump + 1, p)
        status = jnp.where(relax_status != Status.RUNNING, relax_status, stop)
        going = next_bump(lane_rec, p, table)
        out = _where(status == Status.RUNNING, going, lane_rec._replace(status=status))
        return _where(flag, out, lane)

    def chunk(lanes: Lane, params: Params, table):
        """Advance every lane by up to ``chunk_steps`` steps (batched)."""
        tbl_axis = None if table is None else 0

        def cond(c):
            it, L = c
            running = L.status == Status.RUNNING
            # (every lane carries the scene's one budget)
            return ((it < jnp.min(params.chunk_steps)) & jnp.any(running)
                    & ~jnp.any(jax.vmap(overflowed)(L.nbrs))
                    & jnp.all(L.rec_count < capacity_c))

        def body(c):
            it, L = c
            running = L.status == Status.RUNNING

            def substep(_, carry):
                dyn, nbrs, steps, active = carry
                new = jax.vmap(relaxer.step)(dyn, L.diam, nbrs.idx, params)
                dyn = _where(active, new, dyn)
                steps = steps + active.astype(jnp.int32)
                finished = jax.vmap(converged)(dyn, params) | (steps >= params.max_steps)
                stale = jax.vmap(lambda n, x, e, X: needs_rebuild(model, n, x, after=e, dpos=X))(
                    nbrs, dyn.pos, dyn.pe, dyn.dpos)
                nbrs = jax.lax.cond(
                    jnp.any(stale & active),
                    lambda n: jax.vmap(lambda n, x, X: update_neighbors(model, n, x, X))(
                        n, dyn.pos, dyn.dpos),
                    lambda n: n, nbrs)
                return dyn, nbrs, steps, active & ~finished

            dyn, nbrs, steps, active = jax.lax.fori_loop(
                0, UNROLL, substep, (L.dyn, L.nbrs, L.steps, running), unroll=True)
            relax_status = jax.vmap(outcome)(dyn, steps, params)
            done = running & (~active | (relax_status != Status.RUNNING))
            L = L._replace(dyn=dyn, nbrs=nbrs, steps=steps,
                           total_steps=L.total_steps + steps - L.steps)
            L = jax.lax.cond(
                jnp.any(done),
                lambda L: jax.vmap(finish, (0, 0, 0, 0, tbl_axis))(L, done, relax_status, params, table),
                lambda L: L, L)
            return it + UNROLL, L

        _, lanes = jax.lax.while_loop(cond, body, (jnp.zeros((), jnp.int32), lanes))
        return lanes

    # the step functions the one-lane loop runs: one per phase of the relaxer
    # (each carries only its phase's arithmetic), in the order a relaxation
    # passes through them (the hybrid: damped, creep, FIRE), or the
    # relaxer's one step
    lane_steps = (tuple(sorted(enumerate(relaxer.phases), key=lambda ks: PHASE_ORDER.index(ks[0])))
                  or ((None, relaxer.step),))

    def lane_chunk(lane: Lane, p: Params, table) -> Lane:
        """Advance one lane by up to ``chunk_steps`` steps (unbatched: the
        ``map`` and ``cores`` strategies).

        The same sequence of steps, rebuilds and bumps as :func:`chunk`
        (the same numbers to rounding: the batched step fuses differently,
        and the hybrid's FIRE step sums in another order; tests/test_engine.py
        finds the same steps per bump), in a cheaper loop: an inner loop
        steps while nothing else is due, with no selects and no branch per
        step, and leaves at the first step after which the neighbour list is
        stale, or the relaxation converged, hit its step limit or blew up;
        there the outer loop rebuilds the list, checks the lane's health and
        ends the bump (and starts the next). Each phase of a relaxer runs its
        own step function (:attr:`jaxdig.relax.Relaxer.phases`) in its own
        inner loop; the loops follow each other in the order a relaxation
        passes through the phases, each stepping while the lane is in its
        phase and nothing else is due, so a lane whose phase changed goes
        straight on into the next phase's loop.

        Until 2026-12-17 a ``lax.switch`` on the phase chose one loop per
        pass of the outer loop, and a phase change ended the pass. On the
        CPU each branch copied the whole lane state in and out, 24-35
        copies ready at once, which XLA's runtime handed to its thread pool
        on every pass (``benchmarks/thunk_graph.py``). The steps are the
        same: that pass did nothing but the full health check (positions
        and velocities finite, where the inner loop checks the energies)
        and jax-md's own skin test, which rounds skin/2 squared to float32;
        for the default skin 0.3 that threshold is above ``needs_rebuild``'s,
        so it never rebuilt where the inner loop had not stopped (for some
        other skins, e.g. 0.35 or 0.45, it is below, and the old pass could
        rebuild a little earlier). The ``vmap`` chunk rebuilds on
        ``needs_rebuild`` alone, as the one-lane loop now does between
        phases.
        """
        def steps_in(phase, step, dyn, nbrs, steps, it, due, before=()):
            """Step while in ``phase`` (None: always) and nothing is ``due``
            (a stale list, convergence, the step limit, a blow-up), at most
            up to the chunk's budget; returns what is due at the exit.
            ``before``: the phases of the loops before this one, if this is
            the last; it then takes any phase but those (only its own in a
            valid state), so a pass always steps unless something is due
            and an unknown phase code cannot stall the loop."""
            def go(c):
                dyn, steps, it, due = c
                if phase is None:
                    here = True
                elif before:
                    here = functools.reduce(jnp.logical_and, [dyn.phase != k for k in before])
                else:
                    here = dyn.phase == phase
                return here & ~due & (it < p.chunk_steps)

            def advance(c):
                dyn, steps, it, _ = c
                dyn = step(dyn, lane.diam, nbrs.idx, p)
                steps = steps + 1
                return dyn, steps, it + 1, step_due(model, nbrs, dyn, steps, p)

            return jax.lax.while_loop(go, advance, (dyn, steps, it, due))

        def cond(c):
            it, L = c
            return ((it < p.chunk_steps) & (L.status == Status.RUNNING) & ~overflowed(L.nbrs)
                    & (L.rec_count < capacity_c))

        def body(c):
            it, L = c
            # (False, derived from the lane's data so that inside shard_map it
            # varies over the lanes like the loops' outputs)
            dyn, steps, due = L.dyn, L.steps, L.steps < 0
            for n, (k, step) in enumerate(lane_steps):
                last = n == len(lane_steps) - 1 and n > 0
                before = tuple(c for c, _ in lane_steps[:n]) if last else ()
                dyn, steps, it, due = steps_in(k, step, dyn, L.nbrs, steps, it, due, before)
            nbrs = update_neighbors(model, L.nbrs, dyn.pos, dyn.dpos)  # jax-md's skin/2 rule
            relax_status = outcome(dyn, steps, p)
            # at the step limit unconverged, outcome() says STEP_LIMIT
            done = converged(dyn, p) | (relax_status != Status.RUNNING)
            L = L._replace(dyn=dyn, nbrs=nbrs, steps=steps,
                           total_steps=L.total_steps + steps - L.steps)
            L = jax.lax.cond(done, lambda L: finish(L, jnp.asarray(True), relax_status, p, table),
                             lambda L: L, L)
            return it, L

        _, lane = jax.lax.while_loop(cond, body, (jnp.zeros((), jnp.int32), lane))
        return lane

    return Program(scene, model, init_lane, chunk, lane_chunk)


# ---------------------------------------------------------------------------
# host side
# ---------------------------------------------------------------------------

def _stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


def _lane_params(scene: Scene, n: int) -> Params:
    p = params_from_scene(scene)
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), p)


@functools.lru_cache(maxsize=32)
def _one_lane(program: Program):
    """The jitted one-lane chunk: one program for every ensemble size."""
    return jax.jit(program.lane_chunk)


@jax.jit
def _take_lane(tree, r):
    return jax.tree_util.tree_map(lambda x: x[r], tree)


_stack_lanes = jax.jit(_stack)


@functools.lru_cache(maxsize=32)
def _compile(program: Program, strategy: str, n_lanes: int, with_table: bool):
    """The jitted chunk for a strategy (cached: a scene compiles once per
    strategy and batch shape; ``map``, once per scene)."""
    chunk = program.chunk
    if strategy == "vmap":
        return jax.jit(chunk)
    def mapped(lanes, params, table):
        return jax.lax.map(lambda args: program.lane_chunk(*args), (lanes, params, table))

    if strategy == "map":
        # The host hands the compiled one-lane chunk each lane in turn, as
        # lax.map would on one device: the same per-lane program (measured:
        # every lane bit for bit as under lax.map), but compiled once for any
        # number of lanes (a program of the whole batch compiles again for
        # each ensemble size, ~13 s for tiny), at a few small dispatches per
        # lane and chunk.
        one = _one_lane(program)

        def host_mapped(lanes, params, table):
            # (a missing push table, None, is an empty tree: it stays None)
            return _stack_lanes([one(*_take_lane((lanes, params, table), r))
                                 for r in range(n_lanes)])

        return host_mapped
    if strategy in ("cores", "cores-vmap"):
        # every host device runs its share of the lanes one after another;
        # the batch is padded with finished copies of lane 0 to a multiple of
        # the device count, so every lane runs the same program whatever the
        # ensemble size
        from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
        try:
            from jax import shard_map
        except ImportError:  # older jax
            from jax.experimental.shard_map import shard_map
        devices = jax.devices()
        pad = (-n_lanes) % len(devices)
        spec = P("lanes")
        per_device = mapped if strategy == "cores" else chunk
        mesh = Mesh(np.array(devices), ("lanes",))
        sharded = shard_map(per_device, mesh=mesh,
                            in_specs=(spec, spec, spec if with_table else None), out_specs=spec)

        def padded(lanes, params, table):
            if pad:
                extend = lambda x: jnp.concatenate([x, jnp.repeat(x[:1], pad, axis=0)])
                done = jnp.concatenate([lanes.status, jnp.full(pad, Status.MAX_BUMPS, jnp.int32)])
                lanes = jax.tree_util.tree_map(extend, lanes)._replace(status=done)
                params = jax.tree_util.tree_map(extend, params)
                table = None if table is None else extend(table)
            out = sharded(lanes, params, table)
            return jax.tree_util.tree_map(lambda x: x[:n_lanes], out)

        # every chunk takes and gives the lanes replicated on the mesh (each
        # device slices out its share): the set-up's lanes are on no mesh,
        # and the first chunk's output, on the mesh, would be a new input
        # type and compile the program a second time (measured: two compiles
        # of ~12 s per run on tiny)
        everywhere = NamedSharding(mesh, P())
        jitted = jax.jit(padded, out_shardings=everywhere)

        def on_the_mesh(lanes, params, table):
            return jitted(jax.device_put(lanes, everywhere), params, table)

        on_the_mesh._cache_size = jitted._cache_size  # (tests: compiles)
        return on_the_mesh
    raise ValueError(f"strategy = {strategy!r}: must be one of {', '.join(STRATEGIES)}")


@functools.lru_cache(maxsize=16)
def _compiled_init(program: Program):
    return jax.jit(jax.vmap(program.init_lane))


def default_strategy() -> str:
    """The strategy the measurements favour: on an accelerator ``vmap``; on
    a CPU ``map``, the fastest strategy that keeps every lane bit-identical
    to a run of that lane alone, and the only one with the one-lane loop's
    per-phase steps and no per-step selects. On this project's 2-core
    machine (``benchmarks/step_throughput.py``, 2026-12-15 07:05, paper-0.762,
    10 realisations) it measured 36.6 / 31.7 us per realisation-step (damped
    Verlet / default hybrid) against 45.2 / 85.1 for ``vmap`` (earlier, before
    the one-lane loop: ``map`` 49.5 / 68.1, ``vmap`` 47.6 / 60.3). One
    process uses one core: for both, ``run(..., workers=2)``."""
    if jax.default_backend() != "cpu":
        return "vmap"
    return "map"


class RunState(NamedTuple):
    """Host-side progress: the lanes, the neighbour capacity, every lane's
    bump records so far (``records[field][lane]`` a list of arrays), chunks
    run and compute time spent."""
    lanes: Lane
    capacity: int
    records: dict
    chunks: int
    wall_time: float


class Engine:
    """Runs the bump protocol of one scene for a set of realisations.

    Most users call :func:`run`; the class exists so notebooks, benchmarks and
    the command line can keep a compiled program and drive it chunk by chunk.
    """

    def __init__(self, scene: Scene, indices: Sequence[int], seed: int = 0, *,
                 strategy: str = "auto", packings: Packings | None = None,
                 push_table=None, capacity: int | None = None):
        if strategy == "auto":
            strategy = default_strategy()
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy = {strategy!r}: must be one of auto, {', '.join(STRATEGIES)}")
        self.scene = scene
        self.indices = [int(i) for i in indices]
        self.seed = int(seed)
        self.strategy = strategy
        self.dtype = _backend.real_dtype(scene)
        self.packings = packings if packings is not None else make_packings(
            scene, indices=self.indices, seed=self.seed)
        self.push_table = None if push_table is None else jnp.asarray(push_table, self.dtype)
        self.program = make_program(scene, with_table=self.push_table is not None)
        n = len(self.indices)
        self.params = _lane_params(scene, n)
        self._chunk = _compile(self.program, strategy, n, self.push_table is not None)
        self._init = _compiled_init(self.program)
        self.capacity = int(capacity) if capacity else self.program.model.capacity

    # -- lanes ------------------------------------------------------------
    def _neighbors(self, positions, capacity, diameters, digger_positions):
        model = self.program.model
        return _stack([allocate_neighbors(model, jnp.asarray(p, self.dtype), capacity, d,
                                          jnp.asarray(x, self.dtype))
                       for p, d, x in zip(positions, diameters, digger_positions)])

    def initial_state(self, capacity: int | None = None) -> RunState:
        """Lanes at the start of bump 0 (the packings, at rest)."""
        pk = self.packings
        capacity = capacity or self.capacity
        while True:
            nbrs = self._neighbors(pk.positions, capacity, pk.diameters, pk.digger_position)
            if not bool(jnp.any(jax.vmap(overflowed)(nbrs))):
                break
            capacity = grow_capacity(capacity)
        keys = jnp.stack([realisation_key(self.seed, STREAM_PUSH, i) for i in self.indices])
        lanes = self._init(jnp.asarray(pk.positions, self.dtype), jnp.asarray(pk.diameters, self.dtype),
                           jnp.asarray(pk.digger_position, self.dtype), keys, nbrs, self.params)
        records = {f: [[] for _ in self.indices] for f in Records._fields}
        return RunState(lanes, capacity, records, 0, 0.0)

    def with_capacity(self, lanes: Lane, capacity: int) -> Lane:
        """The same lanes with neighbour lists rebuilt at a new capacity."""
        return lanes._replace(nbrs=self._neighbors(np.asarray(lanes.dyn.pos), capacity,
                                                   np.asarray(lanes.diam),
                                                   np.asarray(lanes.dyn.dpos)))

    # -- chunks -----------------------------------------------------------
    def advance(self, state: RunState) -> RunState:
        """Run one chunk; on neighbour overflow grow the lists and repeat it
        from the chunk's starting state."""
        t0 = time.perf_counter()
        lanes, capacity = state.lanes, state.capacity
        while True:
            out = self._chunk(lanes, self.params, self.push_table)
            if not bool(jnp.any(jax.vmap(overflowed)(out.nbrs))):
                break
            capacity = grow_capacity(capacity)
            lanes = self.with_capacity(lanes, capacity)
        counts, rec = jax.device_get((out.rec_count, out.rec))
        records = {f: [list(v) for v in vals] for f, vals in state.records.items()}
        for f in Records._fields:
            col = getattr(rec, f)
            for r, k in enumerate(counts):
                if k:
                    records[f][r].append(np.asarray(col[r][:k]))
        reset = out._replace(rec_count=jnp.zeros_like(out.rec_count))
        return RunState(reset, capacity, records, state.chunks + 1,
                        state.wall_time + time.perf_counter() - t0)

    def running(self, state: RunState) -> bool:
        return bool(jnp.any(state.lanes.status == Status.RUNNING))

    # -- checkpoints ------------------------------------------------------
    def checkpoint_arrays(self, state: RunState) -> tuple[dict, dict]:
        """Everything needed to continue ``state`` bit for bit: the lanes'
        leaves, the records, the packings; and JSON metadata."""
        arrays: dict[str, np.ndarray] = {}
        for k, leaf in enumerate(jax.tree_util.tree_leaves(jax.device_get(state.lanes))):
            arrays[f"lane_{k:03d}"] = np.asarray(leaf)
        for f in Records._fields:
            for r, parts in enumerate(state.records[f]):
                arrays[f"rec_{f}_{r}"] = (np.concatenate(parts) if parts
                                          else np.zeros((0,) + _record_tail(self, f)))
        for name, value in self.packings._asdict().items():
            if value is not None:
                arrays[f"packing_{name}"] = np.asarray(value)
        meta = {"scene": self.scene.to_dict(), "seed": self.seed, "indices": self.indices,
                "capacity": state.capacity, "chunks": state.chunks, "wall_time": state.wall_time,
                "push_table": self.push_table is not None}
        return arrays, meta

    def restore(self, arrays: dict, meta: dict) -> RunState:
        """The inverse of :meth:`checkpoint_arrays` (this engine's scene)."""
        return _restore(self, arrays, meta)

    def record(self, state: RunState) -> dict[str, np.ndarray]:
        """The plain-array record :func:`jaxdig.results.to_dataset` reads."""
        return assemble_record(self, state)


def _record_tail(engine: Engine, field: str) -> tuple:
    return {"ejected": (MAX_CAPTURE_IDS,), "digger_position": (2,), "resistance_force": (2,),
            "resistance_abs": (2,), "push_displacement": (2,)}.get(field, ())


def _restore(engine: Engine, arrays: dict, meta: dict) -> RunState:
    template = engine.initial_state(capacity=int(meta["capacity"]))
    leaves, treedef = jax.tree_util.tree_flatten(template.lanes)
    n_saved = sum(1 for name in arrays if name.startswith("lane_"))
    saved = [arrays.get(f"lane_{k:03d}") for k in range(len(leaves))]
    if n_saved != len(leaves) or any(a is None or np.shape(a) != np.shape(b)
                                     for a, b in zip(saved, leaves)):
        from jaxdig.errors import JaxdigError
        raise JaxdigError(f"checkpoint does not match this scene's state layout ({n_saved} lane "
                          f"arrays saved, {len(leaves)} expected: written by another version "
                          f"of jaxdig?)")
    lanes = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(a) for a in saved])
    records = {f: [[arrays[f"rec_{f}_{r}"]] if len(arrays[f"rec_{f}_{r}"]) else []
                   for r in range(len(engine.indices))] for f in Records._fields}
    return RunState(lanes, int(meta["capacity"]), records, int(meta["chunks"]),
                    float(meta["wall_time"]))


def _packings_from(arrays: dict) -> Packings:
    return Packings(**{name: arrays.get(f"packing_{name}") for name in Packings._fields})


#: the per-bump fields of a plain record: name -> (field of :class:`Records`,
#: fill of the bumps a realisation did not reach, dtype)
PER_BUMP = {
    "digger_position": ("digger_position", np.nan, np.float64),
    "bump_kind": ("kind", KIND_PAD, np.int8),
    "n_ejected": ("n_ejected", -1, np.int64),
    "ejected_grains": ("ejected", -1, np.int64),
    "n_push": ("n_push", -1, np.int64),
    "relax_steps": ("relax_steps", -1, np.int64),
    "pe": ("pe", np.nan, np.float64),
    "ke": ("ke", np.nan, np.float64),
    "resistance_force": ("resistance_force", np.nan, np.float64),
    "resistance_abs": ("resistance_abs", np.nan, np.float64),
    "push_displacement": ("push_displacement", np.nan, np.float64),
    "relax_status": ("relax_status", -1, np.int64),
}


def assemble_record(engine: Engine, state: RunState) -> dict[str, np.ndarray]:
    """Concatenate every lane's records into arrays padded to the longest lane
    (fills: NaN for floats, -1 for integers, bump_kind -1)."""
    lanes = jax.device_get(state.lanes)
    n = len(engine.indices)
    cat = {f: [np.concatenate(parts) if parts else np.zeros((0,) + _record_tail(engine, f))
               for parts in state.records[f]] for f in Records._fields}
    n_bumps = np.array([len(c) for c in cat["bump"]], dtype=np.int64)
    nb = int(n_bumps.max()) if n else 0

    def pad(name, fill, dtype):
        tail = _record_tail(engine, name)
        out = np.full((n, nb) + tail, fill, dtype=dtype)
        for r, c in enumerate(cat[name]):
            out[r, : n_bumps[r]] = c
        return out

    pk = engine.packings
    heading = np.asarray(engine.scene.heading_vector)
    final_dpos = np.asarray(lanes.dyn.dpos, np.float64)
    return {
        "realisation": np.asarray(engine.indices, dtype=np.int64),
        "status": np.asarray(lanes.status, dtype=np.int64),
        "n_bumps": n_bumps,
        **{name: pad(field, fill, dtype) for name, (field, fill, dtype) in PER_BUMP.items()},
        "initial_positions": np.asarray(pk.positions, np.float64),
        "initial_digger_position": np.asarray(pk.digger_position, np.float64),
        "diameters": np.asarray(pk.diameters, np.float64),
        "final_positions": np.asarray(lanes.dyn.pos, np.float64),
        "final_digger_position": final_dpos,
        "eject_count": np.asarray(lanes.eject_count, np.int64),
        "n_push_total": np.asarray(lanes.n_push, np.int64),
        "n_eject_total": np.asarray(lanes.n_eject, np.int64),
        "travel": (final_dpos - np.asarray(pk.digger_position)) @ heading,
        "packing_phi": np.asarray(pk.phi, np.float64),
        "packing_max_overlap": np.asarray(pk.max_overlap, np.float64),
        "total_steps": np.asarray(lanes.total_steps, np.int64),
        "wall_time": np.float64(state.wall_time),
    }


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _indices(realisations) -> list[int]:
    """The realisation indices of ``run(realisations=...)``: a count R (0..R-1)
    or distinct integer indices; anything else is an ArgumentError."""
    from jaxdig.errors import ArgumentError

    if _is_int(realisations):
        if not 1 <= realisations < INDEX_LIMIT:
            raise ArgumentError(f"realisations = {realisations}: must be an integer in "
                                f"[1, 2**31) or a list of distinct indices >= 0")
        return list(range(int(realisations)))
    import collections.abc as abc
    if isinstance(realisations, (str, bytes, abc.Mapping)) or not isinstance(
            realisations, (abc.Sequence, np.ndarray)):
        raise ArgumentError(f"realisations = {realisations!r}: must be an integer >= 1 or a "
                            f"list of distinct indices >= 0")
    if not all(_is_int(i) for i in np.asarray(realisations, object).ravel()) \
            or np.ndim(realisations) != 1:
        raise ArgumentError(f"realisations = {realisations!r}: the indices must be integers "
                            f"(a flat list)")
    out = [int(i) for i in realisations]
    if not out or min(out) < 0 or max(out) >= INDEX_LIMIT or len(set(out)) != len(out):
        raise ArgumentError("realisations: must be distinct indices in [0, 2**31), at least one")
    return out


def _check_run_arguments(scene, seed, strategy, push_table, packings, n_lanes, checkpoint,
                         resume, checkpoint_every, capacity, executor) -> None:
    """:func:`run`'s arguments, before anything is computed: an
    ArgumentError (one line naming the argument and what it allows) for one
    the run could not use, or would find out about only at its first
    checkpoint, after the work it would lose."""
    from jaxdig.errors import ArgumentError

    if not isinstance(scene, Scene):
        raise ArgumentError(f"scene = {scene!r}: must be a jaxdig Scene (jaxdig.preset(name) or "
                            f"jaxdig.load_scene(path)), got {type(scene).__name__}")
    if not _is_int(seed) or not 0 <= seed < SEED_LIMIT:
        raise ArgumentError(f"seed = {seed!r}: must be an integer in [0, 2**63)")
    if strategy != "auto" and strategy not in STRATEGIES:
        raise ArgumentError(f"strategy = {strategy!r}: must be one of auto, {', '.join(STRATEGIES)}")
    if push_table is not None:
        shape = np.shape(push_table)
        if len(shape) != 3 or shape[0] != n_lanes or shape[1] < 1 or shape[2] != 2:
            raise ArgumentError(f"push_table: shape {shape}, must be [R, P, 2] with R = {n_lanes} "
                                f"(the realisations) and P >= 1 pushes")
        if not np.all(np.isfinite(np.asarray(push_table, float))):
            raise ArgumentError("push_table: must be finite")
    if packings is not None:
        if not isinstance(packings, Packings):
            raise ArgumentError(f"packings: must be jaxdig.Packings (make_packings or "
                                f"Packings.from_arrays), got {type(packings).__name__}")
        shape, want = np.shape(packings.positions), (n_lanes, scene.n_grains, 2)
        if shape != want:
            raise ArgumentError(f"packings: positions of shape {shape}, must be {want} "
                                f"(realisations, the scene's grains, xy)")
        if not (np.all(np.isfinite(packings.positions))
                and np.all(np.isfinite(packings.digger_position))):
            raise ArgumentError("packings: positions must be finite")
    if isinstance(checkpoint_every, bool) or not isinstance(checkpoint_every, (int, float, np.number)) \
            or not 0 <= checkpoint_every < float("inf"):
        raise ArgumentError(f"checkpoint_every = {checkpoint_every!r}: must be a finite number of "
                            f"seconds >= 0")
    if capacity is not None and (not _is_int(capacity) or capacity < 1):
        raise ArgumentError(f"capacity = {capacity!r}: must be an integer >= 1 (or None: the "
                            f"scene's)")
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ArgumentError(f"executor = {executor!r}: must be a concurrent.futures.Executor "
                            f"(with submit), or None")
    if resume and checkpoint is None:
        raise ArgumentError("resume = True: needs checkpoint (the file to resume from)")
    if checkpoint is not None:
        if not isinstance(checkpoint, (str, os.PathLike)):
            raise ArgumentError(f"checkpoint = {checkpoint!r}: must be a path (str or os.PathLike)")
        path = Path(checkpoint)
        if path.is_dir():
            raise ArgumentError(f"checkpoint = {str(path)!r}: is a directory, must be a file path")
        directory = path.parent
        if not directory.is_dir():
            raise ArgumentError(f"checkpoint = {str(path)!r}: directory {str(directory)!r} "
                                f"does not exist")
        reason = unwritable(directory, path.name)
        if reason is not None:
            raise ArgumentError(f"checkpoint = {str(path)!r}: directory {str(directory)!r} is not "
                                f"writable ({reason})")


def run(scene: Scene, realisations: int | Sequence[int] = 10, seed: int = 0, *,
        strategy: str = "auto", max_bumps: int | None = None, progress: bool = False,
        push_table=None, packings: Packings | None = None,
        checkpoint: str | os.PathLike | None = None, resume: bool = False,
        checkpoint_every: float = 30.0, capacity: int | None = None,
        workers: int = 1, executor=None):
    """Run realisations of the bump protocol of ``scene`` (SPEC 5).

    Args:
      scene: the scene.
      realisations: how many (indices 0..R-1), or a list of indices. Each
        realisation's packing and pushes depend only on (seed, index), so
        member i of an ensemble equals a run of index i alone.
      seed: the ensemble's seed.
      strategy: ``auto``, ``vmap``, ``map`` or ``cores``.
      max_bumps: overrides ``scene.stop.max_bumps``.
      progress: show a tqdm progress bar (ejections, bumps, pushes, steps).
      push_table: optional [R, P, 2] heading-frame push draws used in order
        instead of the random stream (cross-checks); a realisation that
        needs more than P pushes repeats the last draw.
      packings: optional pre-made packings (default: :func:`make_packings`).
      checkpoint: a file to save progress to (atomically, every
        ``checkpoint_every`` seconds of compute and at the end).
      resume: continue from ``checkpoint`` if it exists.
      capacity: initial neighbour-list capacity (default from the scene):
        slots per grain for the dense list, pair slots in all for the half
        list (``numerics.neighbor_format``); an overflow grows it and
        repeats the chunk.
      workers: run the realisations as tasks on this many processes at
        once (see :func:`run_groups`); each member is that of a run of its
        realisation alone, bit for bit with ``map``. 1: run here.
      executor: a ``concurrent.futures.Executor`` (for instance a Dask
        ``Client.get_executor()``) to run the tasks on instead of a local
        pool of ``workers`` processes (``workers`` then only scales the
        printed estimate).

    Returns:
      An ``xarray.Dataset`` (see :mod:`jaxdig.results`).
    """
    from jaxdig import results
    from jaxdig.errors import ArgumentError

    indices = _indices(realisations)
    _check_run_arguments(scene, seed, strategy, push_table, packings, len(indices), checkpoint,
                         resume, checkpoint_every, capacity, executor)
    if not _is_int(workers) or workers < 1:
        raise ArgumentError(f"workers = {workers!r}: must be an integer >= 1")
    seed = int(seed)
    if max_bumps is not None:
        scene = scene.replace({"stop.max_bumps": max_bumps})
    problem = scene.precision_problem()
    if problem is not None:
        import warnings
        warnings.warn(f"jaxdig: {problem}", RuntimeWarning, stacklevel=2)
    kwargs = dict(strategy=strategy, progress=progress, push_table=push_table, packings=packings,
                  checkpoint=checkpoint, resume=resume, checkpoint_every=checkpoint_every,
                  capacity=capacity)
    if workers == 1 and executor is None:
        record, used = _run_records(scene, indices, seed, **kwargs)
    else:
        from jaxdig.errors import RealisationError
        try:
            record, used = run_groups(scene, indices, seed, workers=int(workers),
                                      executor=executor, **kwargs)
        except RealisationError as err:
            if err.records is not None:
                err.partial = results.to_dataset(err.records, scene, seed=seed,
                                                  extra_attrs={"strategy": strategy})
            raise
    return results.to_dataset(record, scene, seed=seed, extra_attrs={"strategy": used})


def _run_records(scene: Scene, indices: list, seed: int, *, strategy: str, progress: bool,
                 push_table, packings, checkpoint, resume: bool, checkpoint_every: float,
                 capacity, estimate_lanes: float | None = None, report_estimate: bool = False,
                 board_slot: int | None = None) -> tuple[dict, str]:
    """The body of :func:`run` in this process: the plain record (see
    :func:`assemble_record`) and the strategy used. ``estimate_lanes``: the
    realisations' worth of steps the printed estimate is for (default: this
    run's). ``report_estimate``: report the estimate even without a bar
    (posted to the progress board if this task has a row on it, else
    printed). ``board_slot``: in a worker of :func:`run_groups`' own pool,
    this task's row of the progress board (:func:`_post_progress`), written
    after every chunk."""
    from jaxdig import results
    from jaxdig.errors import JaxdigError

    state = None
    arrays = meta = None
    if resume and checkpoint is not None and Path(checkpoint).exists():
        arrays, meta = results.load_checkpoint(checkpoint)
        if meta.get("scene") != scene.to_dict() or meta.get("seed") != seed \
                or meta.get("indices") != indices:
            raise JaxdigError(f"{checkpoint}: checkpoint is of another run (scene, seed or "
                              f"realisations differ); remove it or change --out")
        packings = _packings_from(arrays)
    engine = Engine(scene, indices, seed, strategy=strategy, packings=packings,
                    push_table=push_table, capacity=capacity)
    state = engine.restore(arrays, meta) if arrays is not None else engine.initial_state()
    bar = _progress(engine) if progress else None
    _post_progress(board_slot, state)
    last_save = state.wall_time
    timing = None
    first_chunk = state.chunks  # (a resumed run's first chunk here compiles too)
    # Ctrl-C from here on is taken between chunks (and saved), never inside
    # a compiled chunk or a JAX finalizer, where Python would drop it
    interrupt = _DeferredInterrupt()
    try:
        while engine.running(state):
            before = state
            state = engine.advance(state)
            if (interrupt.pending or (_WORKER_STOP is not None and _WORKER_STOP.is_set())) \
                    and engine.running(state):
                # (a chunk that ended the realisation is kept: it returns)
                raise KeyboardInterrupt
            _post_progress(board_slot, state)
            if bar is not None:
                _update_bar(bar, state)
            if ((bar is not None or report_estimate) and timing is None
                    and state.chunks == before.chunks + 1 and before.chunks >= first_chunk + 1):
                # the first chunk compiles; time the second
                timing = estimate(engine, before, state, lanes=estimate_lanes)
                if bar is not None:
                    bar.write(f"jaxdig: {timing}", file=sys.stderr)
                elif not _post_estimate(board_slot, timing):
                    print(f"jaxdig: {timing}", file=sys.stderr, flush=True)
            if checkpoint is not None and state.wall_time - last_save >= checkpoint_every:
                results.save_checkpoint(checkpoint, *engine.checkpoint_arrays(state))
                last_save = state.wall_time
    except KeyboardInterrupt:
        if checkpoint is not None:
            results.save_checkpoint(checkpoint, *engine.checkpoint_arrays(state))
        raise
    finally:
        interrupt.restore()
        if bar is not None:
            bar.close()
    if checkpoint is not None:
        results.save_checkpoint(checkpoint, *engine.checkpoint_arrays(state))
    return engine.record(state), engine.strategy


#: in a worker process of :func:`run_groups`: the pool's stop event (the
#: parent sets it on Ctrl-C; a task saves its checkpoint after its chunk in
#: flight and stops)
_WORKER_STOP = None
#: in a worker process of :func:`run_groups`' own pool with progress on: the
#: shared progress board, :data:`BOARD_FIELDS` per task
_WORKER_BOARD = None
#: what a task posts to the progress board after every chunk, summed over
#: its lanes (the :class:`Lane` fields), with the record fields that hold
#: the same counts when it ends; after the tasks' rows, the first task's
#: :class:`Estimate` (its fields, 0 until measured)
BOARD_FIELDS = ("n_eject", "bump", "n_push", "total_steps")
RECORD_COUNTS = ("n_eject_total", "n_bumps", "n_push_total", "total_steps")


def _board_size(tasks: int) -> int:
    return len(BOARD_FIELDS) * tasks + len(Estimate._fields)


def _worker_init(stop, board=None) -> None:
    """Start of a worker process: keep the stop event and the progress
    board; ignore SIGINT, which a terminal sends to the whole process group:
    the parent alone decides, through the event, so that a task is never
    interrupted twice or while idle."""
    import signal
    global _WORKER_STOP, _WORKER_BOARD
    _WORKER_STOP = stop
    _WORKER_BOARD = board
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _post_progress(slot: int | None, state: RunState) -> None:
    """Write a task's counts (:data:`BOARD_FIELDS`) to its row of the
    progress board, if it has one. The parent only reads it (a torn read
    shows a count one chunk old at worst)."""
    if slot is None or _WORKER_BOARD is None:
        return
    for f, count in enumerate(_lane_counts(state)):
        _WORKER_BOARD[slot * len(BOARD_FIELDS) + f] = float(np.sum(count))


def _lane_counts(state: RunState) -> list:
    """The lanes' :data:`BOARD_FIELDS`, one array each (fetched alone, not
    the whole lane state)."""
    return jax.device_get([getattr(state.lanes, name) for name in BOARD_FIELDS])


def _post_estimate(slot: int | None, timing: "Estimate") -> bool:
    """Put the run-time estimate on the progress board, for the parent to
    print above its bar (a worker's own stderr would cut through the bar);
    False if this task has no board."""
    if slot is None or _WORKER_BOARD is None:
        return False
    start = len(_WORKER_BOARD) - len(Estimate._fields)
    # the time (the last field) written last: the parent takes a nonzero
    # time for a complete estimate
    for f, value in enumerate(timing):
        _WORKER_BOARD[start + f] = float(value)
    return True


def _group_job(scene_dict: dict, indices: list, seed: int, kwargs: dict) -> tuple[dict, str]:
    """One task of :func:`run_groups` (a realisation), in a worker process.
    A task the pool had already queued when the run was told to stop (a
    process pool hands a worker its next task early, where it can no longer
    be cancelled) stops before it builds anything, and saves nothing.

    A task that fails sets the stop event itself before its error leaves
    the worker: the parent learns of the failure only when the error has
    come back to it, and by then this worker may already have taken the
    next task (with the event still clear, that task would have started
    a run and saved a checkpoint before seeing the stop)."""
    if _WORKER_STOP is not None and _WORKER_STOP.is_set():
        raise KeyboardInterrupt
    try:
        return _run_records(Scene.from_dict(scene_dict), indices, seed, **kwargs)
    except BaseException:
        if _WORKER_STOP is not None:
            _WORKER_STOP.set()
        raise


def run_groups(scene: Scene, indices: Sequence[int], seed: int, *, workers: int, executor=None,
               strategy: str = "auto", progress: bool = False, push_table=None,
               packings: Packings | None = None, checkpoint=None, resume: bool = False,
               checkpoint_every: float = 30.0, capacity: int | None = None) -> tuple[dict, str]:
    """Run every realisation as a task of its own on ``workers`` processes
    at once, and join their records (in the order of ``indices``).

    Why processes: on the CPU backend one process runs one compiled loop at
    a time (measured on the 2-core machine: two host devices, or two threads
    calling one device each, take as long as the two calls one after the
    other), while two processes each run at full speed on a core of their
    own. One task per realisation balances the load (realisations run to
    the stop rule in very different numbers of bumps); each process
    compiles the one-lane program once. Each realisation depends only on
    (seed, index), so every member is that of a one-process run, bit for
    bit with ``map`` unless the one-process run's neighbour capacity (one
    for all its lanes) grew past the member's own, in which case they agree
    to rounding (README, "Strategies").

    The tasks go to ``executor`` (any ``concurrent.futures.Executor``, for
    instance a Dask ``Client.get_executor()`` for a cluster) or to a local
    pool of ``workers`` spawned processes. Each realisation checkpoints to a
    file of its own (:func:`jaxdig.groups.realisation_checkpoint`), so a run
    resumes with any number of workers.

    With ``progress``: the run-time estimate of the first task, scaled to
    the ensemble (realisations / workers realisations' worth of steps per
    process), and a line on stderr as each realisation's task ends. On the
    local pool this process shows one bar for the whole ensemble, read
    every second from a board in shared memory that every task posts its
    counts to after each chunk, and prints the estimate the first task
    posts there; on another executor, whose tasks share no memory with this
    process, the bar and the estimate are the first task's, for its
    realisation only.

    If a task fails, the run stops at once, as on Ctrl-C (tasks not started
    are cancelled; on the local pool the running ones save their checkpoints
    and stop), and raises :class:`jaxdig.errors.RealisationError`, which
    names the realisation and keeps the records of those that had finished.
    """
    indices = list(indices)
    workers = min(workers, len(indices))
    scene_dict = scene.to_dict()
    own = executor is None
    # the ensemble's bar here, from the board (own pool), or the first task's
    board = progress and own
    jobs = []
    for k, index in enumerate(indices):
        one = slice(k, k + 1)
        kwargs = dict(strategy=strategy, progress=progress and k == 0 and not board,
                      report_estimate=progress and k == 0, board_slot=k if board else None,
                      push_table=None if push_table is None else np.asarray(push_table)[one],
                      packings=None if packings is None else Packings(
                          *(None if a is None else np.asarray(a)[one] for a in packings)),
                      checkpoint=None if checkpoint is None else realisation_checkpoint(
                          checkpoint, index),
                      resume=resume, checkpoint_every=checkpoint_every, capacity=capacity,
                      estimate_lanes=len(indices) / workers)
        jobs.append((scene_dict, [index], seed, kwargs))
    stop = shared = None
    if own:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        # spawn: a forked child would inherit JAX's threads mid-flight
        context = multiprocessing.get_context("spawn")
        stop = context.Event()
        if board:
            shared = context.Array("d", _board_size(len(indices)), lock=False)
        executor = ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                       initializer=_worker_init, initargs=(stop, shared))
    t0 = time.perf_counter()
    futures, failed = [], None
    try:
        futures = [executor.submit(_group_job, *job) for job in jobs]
        if progress:
            _report_done(futures, indices, t0, scene, shared)
        # in the order the tasks end, so that a failure is seen at once,
        # not after every task submitted before it
        wait(futures, return_when=FIRST_EXCEPTION)
        failed = _failed(futures)
        if failed is not None:
            # stop the others as on Ctrl-C (below), then say what is kept
            _stop_tasks(futures, stop)
    except BaseException:
        # Ctrl-C (or any error here): every running task saves its
        # checkpoint after its chunk in flight and stops; tasks not started
        # are cancelled
        _stop_tasks(futures, stop)
        raise
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    if failed is not None:
        raise _realisation_error(futures, indices, failed, checkpoint, time.perf_counter() - t0,
                                 own) from failed.exception()
    parts = [f.result() for f in futures]
    record = join_records([r for r, _ in parts])
    record["wall_time"] = np.float64(time.perf_counter() - t0)
    return record, parts[0][1]


def _failed(futures):
    """The first of the tasks, in the run's order, that ended with an error
    (not a cancelled one), or ``None``."""
    return next((f for f in futures if f.done() and not f.cancelled()
                 and f.exception() is not None), None)


def _stop_tasks(futures, stop) -> None:
    """Cancel the tasks not started; on the local pool (``stop``, the pool's
    event) also tell the running ones to save their checkpoints after their
    chunk in flight and stop. Tasks running on another executor cannot be
    reached and run on; their results are not waited for."""
    if stop is not None:
        stop.set()
    for f in futures:
        f.cancel()


def _realisation_error(futures, indices: list, failed, checkpoint, wall_time: float,
                       own_pool: bool):
    """The :class:`RealisationError` of a run whose task ``failed``: the
    realisations that finished before the run stopped keep their records.
    If a worker process died, the pool fails every task it had not finished
    with ``BrokenProcessPool`` and cannot say whose process it was: then no
    realisation is named, and the killed tasks saved nothing since their
    last periodic checkpoint."""
    from concurrent.futures.process import BrokenProcessPool

    from jaxdig.errors import RealisationError

    ok = [f.done() and not f.cancelled() and f.exception() is None for f in futures]
    finished = [i for i, good in zip(indices, ok) if good]
    records = join_records([f.result()[0] for f, good in zip(futures, ok) if good]) \
        if finished else None
    if records is not None:
        records["wall_time"] = np.float64(wall_time)
    cause = failed.exception()
    text = (" ".join(str(cause).split()[:40]) or "no message")  # one line
    if isinstance(cause, BrokenProcessPool):
        index = None
        headline = f"a worker process died ({text})"
        kept = "the unfinished realisations kept only their last periodic checkpoints"
    else:
        index = indices[futures.index(failed)]
        headline = f"realisation {index} failed ({type(cause).__name__}: {text})"
        kept = ("the running realisations saved their checkpoints and stopped" if own_pool else
                "tasks already running on the executor were not stopped and may still be "
                "writing their checkpoints")
    done = (f"realisation{'s' if len(finished) > 1 else ''} {', '.join(map(str, finished))} "
            f"had finished (their records: the error's .records and .partial)" if finished
            else "no realisation had finished")
    where = "" if checkpoint is None else f"; the checkpoints are beside {checkpoint}"
    return RealisationError(f"{headline}; the run stopped: {done}; {kept}{where}",
                            index=index, finished=finished, records=records, headline=headline)


def _report_done(futures, indices, t0: float, scene: Scene, board=None, poll: float = 1.0) -> None:
    """With progress on: one line on stderr as each realisation's task ends;
    with a progress ``board`` (:func:`run_groups`' own pool), also the
    ensemble's bar, updated from the board every ``poll`` seconds and, as
    each task ends, from its record. Returns at the first failed task, whose
    error ``run_groups`` raises."""
    from concurrent.futures import FIRST_COMPLETED

    position = {f: k for k, f in enumerate(futures)}
    width = len(BOARD_FIELDS)
    counts = np.zeros((len(futures), width))
    ended = np.zeros(len(futures), bool)  # rows set from the task's record
    bar = _ensemble_bar(scene, len(futures)) if board is not None else None
    say = (lambda line: bar.write(line, file=sys.stderr)) if bar is not None else (
        lambda line: print(line, file=sys.stderr, flush=True))
    pending, done, told = set(futures), 0, False
    try:
        while pending:
            finished, pending = wait(pending, timeout=poll, return_when=FIRST_COMPLETED)
            if board is not None:
                cells = np.asarray(board[:], dtype=float)
                live = cells[:len(futures) * width].reshape(len(futures), width)
                counts[~ended] = live[~ended]
                if not told and board[len(board) - 1] > 0:
                    # the time is posted last: once it is there, a fresh read
                    # of the estimate cannot catch it half written
                    timing = np.asarray(board[len(futures) * width:], dtype=float)
                    say(f"jaxdig: {Estimate(int(timing[0]), *timing[1:])}")
                    told = True
            for f in sorted(finished, key=position.get):
                if f.cancelled() or f.exception() is not None:
                    return
                record, _ = f.result()
                k = position[f]
                counts[k] = [np.sum(record[name]) for name in RECORD_COUNTS]
                ended[k] = True
                done += 1
                say(f"jaxdig: realisation {indices[k]} done: {int(record['n_bumps'][0])} bumps, "
                    f"{int(record['n_eject_total'][0])} ejected, travel "
                    f"{float(record['travel'][0]) / scene.digger.diameter:.3f} D_d "
                    f"({done}/{len(futures)} realisations, {time.perf_counter() - t0:.0f} s)")
            if bar is not None:
                _set_bar(bar, *counts.T)
    finally:
        if bar is not None:
            bar.close()


def peek(checkpoint: str | os.PathLike, *, loaded: list | None = None):
    """The results so far of a run that is still running, or was stopped:
    what its checkpoints hold (:func:`jaxdig.groups.checkpoints_of`), as the
    dataset :func:`run` would return, over the realisations that have one,
    in index order.

    Each realisation's records end at its last checkpoint (up to
    ``checkpoint_every`` seconds of compute behind a running run). One still
    running (``stop_reason`` ``running``) is given as a run to the bumps it
    has recorded (:func:`_to_recorded_bumps`): its counters, travel and
    final digger position are those of its last recorded bump, while its
    lane at the checkpoint may be part-way through the next one;
    ``final_positions`` alone are the grains' positions at the checkpoint,
    mid-relaxation. ``wall_time`` is the longest compute time of the files
    (the run's if all its tasks ran side by side; less if some waited for a
    worker). The files are only read (the run replaces each atomically), so
    a run may go on while it is peeked at. ``loaded``: the files as
    :func:`jaxdig.results.load_run_checkpoints` read them, if the caller
    has (the command line reads them before JAX starts), so they are not
    read twice.

    Raises:
      JaxdigError: no checkpoint, files that are not checkpoints of one run,
        or a one-process checkpoint beside per-realisation ones.
    """
    from jaxdig import results
    from jaxdig.errors import JaxdigError
    from jaxdig.scene import SceneError

    if loaded is None:
        files = checkpoints_of(checkpoint)
        if not files:
            raise JaxdigError(f"{checkpoint}: no checkpoint of a run there (nor per-realisation "
                              f"files {Path(checkpoint).stem}.r<i>{Path(checkpoint).suffix})")
        loaded = results.load_run_checkpoints(files)
    files = [path for path, _, _ in loaded]
    parts, wall = [], 0.0
    try:
        scene, seed = Scene.from_dict(loaded[0][2]["scene"]), int(loaded[0][2]["seed"])
    except (SceneError, TypeError, ValueError, KeyError) as exc:
        raise JaxdigError(f"{files[0]}: its scene cannot be read ({exc})") from None
    for path, arrays, meta in loaded:
        try:
            engine = Engine(scene, [int(i) for i in meta["indices"]], seed, strategy="map",
                            packings=_packings_from(arrays), capacity=int(meta["capacity"]))
            parts.append(_to_recorded_bumps(engine.record(engine.restore(arrays, meta)), scene))
        except JaxdigError as exc:
            raise JaxdigError(f"{path}: {exc}") from None
        except (TypeError, ValueError, KeyError, IndexError) as exc:
            raise JaxdigError(f"{path}: cannot read this checkpoint's state ({exc})") from None
        wall = max(wall, float(meta["wall_time"]))
    record = join_records(parts)
    record["wall_time"] = np.float64(wall)
    return results.to_dataset(record, scene, seed=seed, extra_attrs={
        "peeked_from": ", ".join(str(f) for f in files)})


def _to_recorded_bumps(record: dict, scene: Scene) -> dict:
    """A plain record in which every realisation still running is what a
    run to its recorded bumps would give: a lane's counters move when a bump
    starts (a push or a capture counts at once) and its digger while that
    bump relaxes, but a bump is recorded only once relaxed. So the pushes,
    ejections, per-grain ejection counts and relaxation steps are summed
    over the records (the pushes: the last bump's count), and the final
    digger position and travel are those
    after the last recorded bump. Finished realisations are left as they
    are (for them the two agree; a test checks it)."""
    out = dict(record)
    heading = np.asarray(scene.heading_vector)
    for name in ("n_push_total", "n_eject_total", "eject_count", "total_steps",
                 "final_digger_position", "travel"):
        out[name] = np.array(record[name], copy=True)
    for r in np.nonzero(record["status"] == Status.RUNNING)[0]:
        n = int(record["n_bumps"][r])
        kind = record["bump_kind"][r, :n]
        ejected = record["ejected_grains"][r, :n][kind == KIND_EJECTION]
        # (the pushes so far as recorded: a bump of protocol.capture_check
        # "pushed" can push and eject)
        out["n_push_total"][r] = record["n_push"][r, n - 1] if n else 0
        out["n_eject_total"][r] = np.sum(record["n_ejected"][r, :n][kind == KIND_EJECTION])
        out["eject_count"][r] = np.bincount(ejected[ejected >= 0],
                                            minlength=out["eject_count"].shape[1])
        out["total_steps"][r] = np.sum(record["relax_steps"][r, :n])
        if n:
            out["final_digger_position"][r] = record["digger_position"][r, n - 1]
            out["travel"][r] = (record["digger_position"][r, n - 1]
                                - record["initial_digger_position"][r]) @ heading
    return out


def join_records(parts: Sequence[dict]) -> dict:
    """Concatenate plain records of disjoint realisation groups along the
    realisation axis, padding the per-bump fields (:data:`PER_BUMP`) to the
    longest group with their fills. ``wall_time`` is left out: the caller
    knows the run's."""
    n_bumps = max(int(r["n_bumps"].max()) if r["n_bumps"].size else 0 for r in parts)
    out = {}
    for name in parts[0]:
        if name == "wall_time":
            continue
        arrays = [np.asarray(r[name]) for r in parts]
        if name in PER_BUMP:
            fill = PER_BUMP[name][1]
            arrays = [np.concatenate([a, np.full((a.shape[0], n_bumps - a.shape[1]) + a.shape[2:],
                                                 fill, a.dtype)], axis=1) for a in arrays]
        out[name] = np.concatenate(arrays)
    return out


#: SPEC 7 (Table I) pushes plus ejections per realisation of the paper
#: scenes, the expected length of a run to the stop rule
EXPECTED_BUMPS = {"paper-0.762": 15724, "paper-0.762-pbc": 7820, "paper-0.686": 8720,
                  "paper-0.610": 4467}


class Estimate(NamedTuple):
    """A run-time estimate from one timed chunk."""
    bumps: int                # expected bumps per realisation
    steps_per_bump: float     # measured so far (initial relaxation included)
    us_per_step: float        # per realisation-step, all lanes together
    seconds: float            # expected wall time for the whole ensemble

    def __str__(self):
        h = self.seconds / 3600
        when = f"{h:.1f} h" if h >= 1 else f"{self.seconds / 60:.0f} min"
        return (f"estimate {when} for the ensemble ({self.bumps} bumps per realisation expected x "
                f"{self.steps_per_bump:.0f} steps per bump x {self.us_per_step:.1f} us per "
                f"realisation-step, measured on the first timed chunk)")


def estimate(engine: Engine, before: RunState, after: RunState, lanes: float | None = None) -> Estimate:
    """Expected wall time of the whole run from the chunk between two states:
    bumps per realisation (Table I's count for a paper preset, else the stop
    rule's ``max_bumps``) x steps per bump so far x the chunk's wall time
    per realisation-step x realisations (``lanes``, default the engine's:
    with worker processes, realisations per worker)."""
    b0, b1 = jax.device_get((before.lanes, after.lanes))
    steps = float(np.sum(b1.total_steps) - np.sum(b0.total_steps))
    seconds = after.wall_time - before.wall_time
    us = 1e6 * seconds / max(steps, 1.0)
    per_bump = float(np.sum(b1.total_steps)) / max(1.0, float(np.sum(b1.bump)))
    bumps = min(engine.scene.stop.max_bumps, EXPECTED_BUMPS.get(engine.scene.name,
                                                                engine.scene.stop.max_bumps))
    n = len(engine.indices) if lanes is None else lanes
    return Estimate(int(bumps), per_bump, us, bumps * per_bump * us * 1e-6 * n)


class _DeferredInterrupt:
    """While a run is going, SIGINT only sets ``pending``; the host loop
    raises KeyboardInterrupt after the chunk in flight, with its state ready
    to checkpoint. Python delivers signals between bytecodes of the main
    thread, so a KeyboardInterrupt raised by the default handler can land in
    a finalizer or a gc callback (JAX runs them as arrays are freed), where
    it is printed as "Exception ignored" and lost. A second Ctrl-C while one
    is pending interrupts at once. Off the main thread, or where SIGINT is
    not Python's default handler (a background job, an embedding app),
    nothing changes."""

    def __init__(self):
        import signal
        import threading
        self.pending = False
        self.saved = None
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self.saved = signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum, frame):
        if self.pending:
            raise KeyboardInterrupt
        self.pending = True

    def restore(self):
        import signal
        if self.saved is not None:
            signal.signal(signal.SIGINT, self.saved)
            self.saved = None


def _ensemble_bar(scene: Scene, realisations: int):
    """A tqdm bar of ejections towards the stop rule's count for every
    realisation, with the bumps, pushes and steps so far beside it."""
    from tqdm.auto import tqdm
    target = scene.stop.max_ejections * realisations
    return tqdm(total=target, unit="ej", desc=f"{scene.name} x{realisations}",
                file=sys.stderr, dynamic_ncols=True, mininterval=2.0)


def _progress(engine: Engine):
    return _ensemble_bar(engine.scene, len(engine.indices))


def _set_bar(bar, n_eject, bumps, pushes, steps):
    """Show per-realisation counts (arrays, one entry per realisation) on a
    bar of :func:`_ensemble_bar`: ejections up to each one's target."""
    per_lane = bar.total // max(1, len(n_eject))
    bar.set_postfix(bumps=int(np.sum(bumps)), pushes=int(np.sum(pushes)),
                    steps=int(np.sum(steps)), refresh=False)
    bar.update(int(np.sum(np.minimum(n_eject, per_lane))) - bar.n)


def _update_bar(bar, state: RunState):
    _set_bar(bar, *_lane_counts(state))


def run_cli(args, scene: Scene, out: Path, ckpt: Path) -> int:
    """``jaxdig run`` after :mod:`jaxdig.cli` has checked its arguments: run
    the ensemble and write the results to ``out``.

    The results file is written once, atomically, at the end; progress is
    checkpointed to ``ckpt`` so that ``--resume`` continues an interrupted run
    (Ctrl-C or kill -9) to the same result. The checkpoint is removed once
    the results are written.
    """
    from jaxdig import results
    from jaxdig.errors import RealisationError

    if not args.quiet:
        print(f"jaxdig: {scene.name}, {args.realisations} realisations, seed {args.seed}, "
              f"{scene.n_grains} grains -> {out}", file=sys.stderr)
    workers = getattr(args, "workers", 1)
    saved = [path for path, _ in checkpoint_files(ckpt, args.realisations, workers)]
    try:
        ds = run(scene, args.realisations, args.seed, strategy=args.strategy,
                 progress=not args.quiet, checkpoint=ckpt, resume=args.resume,
                 checkpoint_every=args.checkpoint_every, workers=workers)
    except RealisationError as err:
        return _failed_run(err, args, out, saved)
    except KeyboardInterrupt:
        if not any(path.exists() for path in saved):
            print("jaxdig: interrupted before the first chunk finished; nothing to resume "
                  "(run the same command again)", file=sys.stderr)
            return 130
        where = ckpt if workers == 1 else ", ".join(str(p) for p in saved if p.exists())
        print(f"jaxdig: interrupted; progress saved to {where}. Continue with: "
              f"{resume_command(args, out)}", file=sys.stderr)
        return 130
    results.save(ds, out)
    for path in saved:
        path.unlink(missing_ok=True)
    if not args.quiet:
        _summary(ds)
    return 0


def _failed_run(err, args, out: Path, saved: list) -> int:
    """``jaxdig run``'s report of a run stopped by a failed task
    (:class:`jaxdig.errors.RealisationError`). A user error raised inside a
    task (a file it could not read or write, a checkpoint that does not fit
    the scene) is one line, exit code 2, as if raised here; anything else
    shows the task's traceback, then one line with what is kept and how to
    go on, exit code 1."""
    import traceback

    from jaxdig.errors import JaxdigError
    from jaxdig.scene import SceneError

    cause = err.__cause__
    where = "" if err.index is None else f"realisation {err.index}: "
    if isinstance(cause, (JaxdigError, SceneError)):
        raise JaxdigError(f"{where}{cause}") from None
    if isinstance(cause, OSError):
        name = f"{cause.filename}: " if cause.filename else ""
        raise JaxdigError(f"{where}{name}{cause.strerror or cause}") from None
    # the task's own traceback (a worker's comes with its remote one)
    traceback.print_exception(cause, file=sys.stderr)
    kept = [str(path) for path in saved if path.exists()]
    if kept:
        tail = (f"the run stopped; its progress is in {', '.join(kept)}. Continue with: "
                f"{resume_command(args, out)}")
    else:
        tail = "the run stopped before any checkpoint was saved; run the same command again"
    print(f"jaxdig: {err.headline}; {tail}", file=sys.stderr)
    return 1


def resume_command(args, out: Path) -> str:
    """The ``jaxdig run`` command that continues an interrupted run: every
    argument that decides the run (scene, realisations, seed, bump limit,
    strategy), shell-quoted."""
    import shlex
    words = ["jaxdig", "run", "--scene", str(args.scene), "--realisations", str(args.realisations),
             "--seed", str(args.seed), "--out", str(out)]
    if getattr(args, "max_bumps", None) is not None:
        words += ["--max-bumps", str(args.max_bumps)]
    if getattr(args, "strategy", "auto") != "auto":
        words += ["--strategy", args.strategy]
    if getattr(args, "workers", 1) != 1:
        words += ["--workers", str(args.workers)]
    if getattr(args, "checkpoint_every", None) is not None:
        words += ["--checkpoint-every", f"{args.checkpoint_every:g}"]
    if getattr(args, "quiet", False):
        words.append("--quiet")
    return " ".join(shlex.quote(w) for w in words + ["--resume"])


def _summary(ds) -> None:
    from jaxdig.status import STOP_REASONS
    print(f"{'realisation':>11} {'bumps':>6} {'pushes':>7} {'ejected':>7} {'travel/D_d':>10}  stop",
          file=sys.stderr)
    d = float(ds.attrs.get("scene.digger.diameter", 1.0))
    for r in range(ds.sizes["realisation"]):
        print(f"{int(ds.realisation[r]):>11} {int(ds.n_bumps[r]):>6} {int(ds.n_push_total[r]):>7} "
              f"{int(ds.n_eject_total[r]):>7} {float(ds.travel[r]) / d:>10.3f}  "
              f"{STOP_REASONS.get(int(ds.status[r]), '?')}", file=sys.stderr)
