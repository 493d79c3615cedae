"""The compiled per-lane program of a scene (device side only).

Every realisation is a *lane* with its own state machine (docs/model.md §5): relaxing,
then, the moment its relaxation converges, recording the bump, applying the
stop rule and starting its next bump (capture or push) in the same compiled
loop, never waiting for the other lanes.

Two loops advance lanes by up to ``numerics.chunk_steps`` steps: ``chunk``
is written over the whole batch (the integration step vmapped over lanes,
the rare events, a lane finishing a bump or a neighbour list needing a
rebuild, behind one ``lax.cond`` on "any lane", so they cost nothing on the
steps where no lane needs them), and ``lane_chunk`` runs one lane alone (the
``map`` and ``cores`` strategies), with each phase of a relaxer with phases
(the hybrid) in a step function compiled for that phase alone. The
strategies (:mod:`jaxdig._engine.strategies`) compile one or the other.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

from jaxdig import _backend  # x64 and XLA flags before JAX starts
import jax
import jax.numpy as jnp

from jaxdig._engine.records import AUTOMATED_RECORDS, MAX_CAPTURE_IDS, RECORD_FIELDS
from jaxdig._params import Params, static_part
from jaxdig.physics import api as physics_api
from jaxdig.physics.compose import Model, make_model
from jaxdig.physics.neighbors import needs_rebuild, overflowed, update_neighbors
from jaxdig.physics.diggers import resistance_each
from jaxdig.physics.terms import Bodies, digger_geometry
from jaxdig.protocol import (automated_move, capture, capture_each, draw_push, initial_heading,
                             push_digger, push_each, stop_each, stop_status, travel, travel_each)
from jaxdig.relax import (DIVERGENCE_KE, PHASE_ORDER, Dynamics, converged, make_relaxer, outcome,
                          vibrate_if)
from jaxdig.scene import Scene
from jaxdig.status import BumpKind, MovePhase, Status

#: integration steps per iteration of the batched loop. A lane that converges inside the
#: block stops stepping at once (its state is that of the converging step)
#: and starts its next bump at the end of the block; health checks and bump
#: transitions run once per block. The neighbour lists are checked after
#: every step (jax-md's skin/2 rule, behind one cond on "any lane").
UNROLL = 4


class Records(NamedTuple):
    """One lane's bump records within a chunk, ``[C, ...]`` each; ``theta``
    (the heading Theta, degrees) and ``phase`` (the
    :class:`jaxdig.status.MovePhase`) only in an automated scene (None,
    no leaves, in a numerical one)."""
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
    theta: Any = None
    phase: Any = None


assert Records._fields == tuple(RECORD_FIELDS)  # (the host side reads them by name)


class Frames(NamedTuple):
    """One lane's kept configurations within a chunk (``numerics.frames_every``),
    ``[F, ...]`` each: the relaxed bump's index, grain and digger positions."""
    bump: jax.Array
    positions: jax.Array
    digger_position: jax.Array


#: configurations a lane can keep within one chunk (a full buffer ends the
#: chunk, like a full record buffer)
FRAME_CAPACITY = 8


class Lane(NamedTuple):
    """The whole state of one realisation (a pytree; batched by the engine).

    ``bump`` is the index of the bump whose relaxation is under way; ``kind``,
    ``push``, ``n_captured``, ``captured``, ``res_net``/``res_abs`` describe it.
    ``frames``/``frame_count``: the kept configurations, or None (no leaves)
    when the scene keeps none. ``heading``: an automated scene's
    :class:`jaxdig.protocol.Heading` (docs/model.md §5.3), None in a
    numerical one. ``digger_status``: with several diggers (docs/model.md
    §5.4) each digger's own stop code [K] (RUNNING while it still digs),
    None with one; the per-bump fields and ``key``, ``start``, ``n_push``,
    ``n_eject`` then hold one entry per digger.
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
    frames: Any = None
    frame_count: Any = None
    heading: Any = None
    digger_status: Any = None


def physics_params(lane: Lane, p: Params) -> Params:
    """The coefficients the physics of ``lane`` sees: in an automated scene
    with the lane's own heading in place of the reference direction (the
    recess, the capture and the ejection turn with it); ``p`` itself in a
    numerical one. (The stop rule's travel keeps the reference.)"""
    return p if lane.heading is None else p._replace(heading=lane.heading.vector)


def step_due(model: Model, nbrs, dyn: Dynamics, steps, p: Params, *, sequenced: bool = True):
    """What the one-lane loop checks after every step, as one flag: the
    relaxation converged, reached ``max_steps`` or blew up (scalar health
    checks: a NaN energy compares false; ``outcome()`` has the full ones),
    or the neighbour list is stale. ``sequenced`` (the engine's form) orders
    the skin check after the step's energy (``needs_rebuild(...,
    after=pe)``); (the benchmarks time it without)."""
    ok = jnp.isfinite(dyn.pe) & (dyn.ke < DIVERGENCE_KE)
    if dyn.sleep is not None:
        # sleeping grains (docs/model.md §5.5): the relaxer checks its awake
        # grains against the list itself, and is due whenever it would be stale
        return converged(dyn, p) | (steps >= p.max_steps) | ~ok | dyn.sleep.due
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
    capture_each_fn = capture_each(dgeom, MAX_CAPTURE_IDS)
    dtype = _backend.real_dtype(scene)
    capacity_c = scene.numerics.record_capacity
    frames_every = scene.numerics.frames_every
    automated = scene.protocol.automated
    # several diggers (docs/model.md §5.4): K of them, every per-digger
    # field with a leading [K]; one digger keeps its scalars and [2] arrays
    several = scene.n_diggers > 1
    each = (scene.n_diggers,) if several else ()

    def empty_records():
        f = lambda *s: jnp.full((capacity_c,) + s, jnp.nan, dtype)
        i = lambda *s: jnp.full((capacity_c,) + s, -1, jnp.int32)
        extra = dict(theta=f(), phase=i()) if automated else {}
        assert tuple(extra) == (AUTOMATED_RECORDS if automated else ())
        return Records(bump=i(), kind=i(*each), n_ejected=i(*each),
                       ejected=i(*each, MAX_CAPTURE_IDS), n_push=i(*each),
                       relax_steps=i(), pe=f(), ke=f(), digger_position=f(*each, 2),
                       resistance_force=f(*each, 2), resistance_abs=f(*each, 2),
                       push_displacement=f(*each, 2), relax_status=i(), **extra)

    def init_lane(pos, diam, dpos, key, nbrs, p: Params) -> Lane:
        b = Bodies(pos, jnp.zeros_like(pos), diam, dpos, jnp.zeros_like(dpos))
        # (bump 0 relaxes the packing with the recess still, docs/model.md §5.2;
        # an automated digger faces the reference direction for it)
        dyn = vibrate_if(relaxer.init(b, nbrs.idx, p), False, p)
        heading = initial_heading(p) if automated else None
        z = jnp.zeros((), jnp.int32)
        ze = jnp.zeros(each, jnp.int32)
        nan2 = jnp.full(each + (2,), jnp.nan, dtype)
        frames = frame_count = None
        if frames_every:
            frames = Frames(bump=jnp.full(FRAME_CAPACITY, -1, jnp.int32),
                            positions=jnp.full((FRAME_CAPACITY,) + pos.shape, jnp.nan, dtype),
                            digger_position=jnp.full((FRAME_CAPACITY,) + dpos.shape, jnp.nan,
                                                     dtype))
            frame_count = z
        return Lane(dyn=dyn, nbrs=nbrs, diam=diam, key=key, start=dpos, bump=z, steps=z,
                    n_push=ze, n_eject=ze, status=jnp.asarray(Status.RUNNING, jnp.int32),
                    kind=jnp.full(each, int(BumpKind.INITIAL), jnp.int32),
                    push=jnp.zeros(each + (2,), dtype),
                    n_captured=ze, captured=jnp.full(each + (MAX_CAPTURE_IDS,), -1, jnp.int32),
                    res_net=nan2, res_abs=nan2, eject_count=jnp.zeros(pos.shape[0], jnp.int32),
                    total_steps=z, rec_count=z, rec=empty_records(), frames=frames,
                    frame_count=frame_count, heading=heading,
                    digger_status=jnp.full(each, int(Status.RUNNING), jnp.int32) if several
                    else None)

    def keep_frame(lane: Lane) -> Lane:
        """Keep the relaxed configuration of a bump whose index is a multiple
        of ``frames_every``, or of an ejection event (written outside the
        dynamics: nothing here feeds back into the state)."""
        ejected = lane.kind == int(BumpKind.EJECTION)
        if several:
            ejected = jnp.any(ejected)
        want = ((lane.bump % frames_every) == 0) | ejected
        k = lane.frame_count
        values = Frames(bump=lane.bump, positions=lane.dyn.pos, digger_position=lane.dyn.dpos)
        # (slot k is written either way; it is kept only if the count moves on)
        kept = jax.tree_util.tree_map(lambda buf, v: buf.at[k].set(v), lane.frames, values)
        return lane._replace(frames=kept, frame_count=k + want.astype(jnp.int32))

    def room(L: Lane):
        """Space left in every lane's buffers for one more bump."""
        ok = jnp.all(L.rec_count < capacity_c)
        if frames_every:
            ok = ok & jnp.all(L.frame_count < FRAME_CAPACITY)
        return ok

    def record(lane: Lane, relax_status) -> Records:
        values = Records(bump=lane.bump, kind=lane.kind, n_ejected=lane.n_captured,
                         ejected=lane.captured, n_push=lane.n_push, relax_steps=lane.steps,
                         pe=lane.dyn.pe, ke=lane.dyn.ke, digger_position=lane.dyn.dpos,
                         resistance_force=lane.res_net, resistance_abs=lane.res_abs,
                         push_displacement=lane.push, relax_status=relax_status,
                         **(dict(theta=lane.heading.theta, phase=lane.heading.phase)
                            if automated else {}))
        k = lane.rec_count
        return jax.tree_util.tree_map(lambda buf, v: buf.at[k].set(v), lane.rec, values)

    after_push = scene.protocol.capture_check == "pushed"

    def begin(lane: Lane, cap, dpos, push, moved, attempt, vibrating, p: Params,
              force_on=None, **changes) -> Lane:
        """The lane with its next bump begun (docs/model.md §5 steps 2-4): the
        grains where the capture ``cap`` put them, the digger at ``dpos``,
        the neighbour list brought up to date, the resistance force of the
        move recorded where ``moved`` (on ``force_on``, else on the bump's
        start), the counters moved on (``attempt``: the bump counts as a
        push) and the relaxation reset, vibrating where ``vibrating``;
        ``p``: the coefficients the lane's physics sees."""
        d = lane.dyn
        nbrs = update_neighbors(model, lane.nbrs, cap.pos, dpos)
        nb = Bodies(cap.pos, d.vel, lane.diam, dpos, d.dvel)
        net, absum = physics_api.resistance_force(model.digger_contacts,
                                                  nb if force_on is None else force_on, p)
        nan2 = jnp.full(2, jnp.nan, dtype)
        dyn = vibrate_if(relaxer.init(nb, nbrs.idx, p), vibrating, p)
        return lane._replace(
            dyn=dyn, nbrs=nbrs, bump=lane.bump + 1, steps=jnp.zeros((), jnp.int32),
            n_push=lane.n_push + attempt.astype(jnp.int32),
            n_eject=lane.n_eject + cap.count,
            kind=jnp.where(cap.count > 0, int(BumpKind.EJECTION),
                           int(BumpKind.PUSH)).astype(jnp.int32),
            push=push, n_captured=cap.count, captured=cap.ids,
            res_net=jnp.where(moved, net, nan2), res_abs=jnp.where(moved, absum, nan2),
            eject_count=lane.eject_count + cap.mask.astype(jnp.int32), **changes)

    def next_automated(lane: Lane, p: Params) -> Lane:
        """docs/model.md §5.3: capture and eject, or the automated digger's
        next move (a forward move or sub-move along its heading, or the
        retreat), with the grains held; then reset the relaxation, which
        vibrates (where the scene says so) after a retreat."""
        d = lane.dyn
        here = physics_params(lane, p)
        cap = capture_fn(Bodies(d.pos, d.vel, lane.diam, d.dpos, d.dvel), here)
        captured = cap.count > 0
        heading, along, attempt = automated_move(lane.heading, captured, lane.key, p)
        there = p._replace(heading=heading.vector)
        return begin(lane, cap, d.dpos + along * heading.vector,
                     jnp.stack([along, jnp.zeros_like(along)]), ~captured, attempt,
                     heading.phase == MovePhase.RETREAT, there, heading=heading)

    def next_bump(lane: Lane, p: Params, table) -> Lane:
        """docs/model.md §5 steps 2-4: capture and eject, or push; then reset the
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
        # the force of the push: on the grains as they were (pushed), or on
        # the bump's start (SPEC: no grain moved where the digger pushed); a
        # vibrating recess vibrates in the relaxation after a push only
        # (docs/model.md §5.2)
        return begin(lane, cap, dpos, draw, did_push, did_push, did_push, p,
                     force_on=pushed if after_push else None)

    def next_bumps(lane: Lane, p: Params) -> Lane:
        """docs/model.md §5.4: every digger still digging takes its own step
        of §5 steps 2-4 from the relaxed state, with the grains and the
        other diggers held: it captures and ejects the grains in its
        recess, or else is pushed by a draw from its own stream; a stopped
        digger is held. Then the relaxation is reset once for all (the
        recesses vibrate, where the scene says so, if any digger pushed)."""
        d = lane.dyn
        going = lane.digger_status == Status.RUNNING
        draws = jax.vmap(lambda k, n: draw_push(jax.random.fold_in(k, n), p))(lane.key, lane.n_push)
        cap = capture_each_fn(Bodies(d.pos, d.vel, lane.diam, d.dpos, d.dvel), p, going)
        captured = cap.count > 0
        pushes = going & ~captured
        draws = jnp.where(pushes[:, None], draws, 0.0)
        dpos = jnp.where(pushes[:, None], push_each(d.dpos, draws, p), d.dpos)
        nbrs = update_neighbors(model, lane.nbrs, cap.pos, dpos)
        nb = Bodies(cap.pos, d.vel, lane.diam, dpos, d.dvel)
        net, absum = resistance_each(model.digger_contacts, nb, p)
        nan2 = jnp.full(each + (2,), jnp.nan, dtype)
        dyn = vibrate_if(relaxer.init(nb, nbrs.idx, p), jnp.any(pushes), p)
        kind = jnp.where(captured, int(BumpKind.EJECTION),
                         jnp.where(pushes, int(BumpKind.PUSH), int(BumpKind.HELD)))
        return lane._replace(
            dyn=dyn, nbrs=nbrs, bump=lane.bump + 1, steps=jnp.zeros((), jnp.int32),
            n_push=lane.n_push + pushes.astype(jnp.int32), n_eject=lane.n_eject + cap.count,
            kind=kind.astype(jnp.int32), push=draws, n_captured=cap.count, captured=cap.ids,
            res_net=jnp.where(pushes[:, None], net, nan2),
            res_abs=jnp.where(pushes[:, None], absum, nan2),
            eject_count=lane.eject_count + jnp.sum(cap.mask, axis=0).astype(jnp.int32))

    def finish(lane: Lane, flag, relax_status, p: Params, table) -> Lane:
        """Record the relaxed bump; stop the lane or start its next bump."""
        lane_rec = lane._replace(rec=record(lane, relax_status), rec_count=lane.rec_count + 1)
        if frames_every:
            lane_rec = keep_frame(lane_rec)
        if several:
            moved = travel_each(lane.dyn.dpos, lane.start, p, scene.stop.travel)
            each_stop, stop = stop_each(lane.n_eject, moved, lane.digger_status, lane.bump + 1, p)
            lane_rec = lane_rec._replace(digger_status=each_stop)
        else:
            moved = travel(lane.dyn.dpos, lane.start, p, scene.stop.travel)
            stop = stop_status(lane.n_eject, moved, lane.bump + 1, p)
        status = jnp.where(relax_status != Status.RUNNING, relax_status, stop)
        if several:
            going = next_bumps(lane_rec, p)
        else:
            going = next_automated(lane_rec, p) if automated else next_bump(lane_rec, p, table)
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
                    & room(L))

        def body(c):
            it, L = c
            running = L.status == Status.RUNNING

            here = jax.vmap(physics_params)(L, params) if automated else params

            def substep(_, carry):
                dyn, nbrs, steps, active = carry
                new = jax.vmap(relaxer.step)(dyn, L.diam, nbrs.idx, here)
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
    lane_steps = (tuple(sorted(enumerate(relaxer.phases),
                               key=lambda ks: (PHASE_ORDER + (ks[0],)).index(ks[0])))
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
        """
        def steps_in(phase, step, dyn, nbrs, steps, it, due, lane_p, before=()):
            """Step while in ``phase`` (None: always) and nothing is ``due``
            (a stale list, convergence, the step limit, a blow-up), at most
            up to the chunk's budget; returns what is due at the exit.
            ``lane_p``: the coefficients the lane's physics sees
            (:func:`physics_params`).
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
                dyn = step(dyn, lane.diam, nbrs.idx, lane_p)
                steps = steps + 1
                return dyn, steps, it + 1, step_due(model, nbrs, dyn, steps, p)

            return jax.lax.while_loop(go, advance, (dyn, steps, it, due))

        def cond(c):
            it, L = c
            return ((it < p.chunk_steps) & (L.status == Status.RUNNING) & ~overflowed(L.nbrs)
                    & room(L))

        def body(c):
            it, L = c
            # (False, derived from the lane's data so that inside shard_map it
            # varies over the lanes like the loops' outputs)
            dyn, steps, due = L.dyn, L.steps, L.steps < 0
            if relaxer.prepare is not None:
                dyn = relaxer.prepare(dyn, L.diam, L.nbrs.idx, p)
            for n, (k, step) in enumerate(lane_steps):
                last = n == len(lane_steps) - 1 and n > 0
                before = tuple(c for c, _ in lane_steps[:n]) if last else ()
                dyn, steps, it, due = steps_in(k, step, dyn, L.nbrs, steps, it, due,
                                               physics_params(L, p), before)
            if dyn.sleep is None:
                nbrs = update_neighbors(model, L.nbrs, dyn.pos, dyn.dpos)  # jax-md's skin/2 rule
            else:
                # sleeping grains: only the awake ones move, and the relaxer
                # says when one of them (or the digger) has moved skin/2
                nbrs = jax.lax.cond(dyn.sleep.stale,
                                    lambda n: update_neighbors(model, n, dyn.pos, dyn.dpos),
                                    lambda n: n, L.nbrs)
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

    return Program(scene=scene, model=model, init_lane=init_lane, chunk=chunk,
                   lane_chunk=lane_chunk)
