"""Sleeping grains (``sleep.*``, docs/model.md §5.5): the damped dynamics
integrated on the region a push disturbs, not on the whole packing.

Below jamming most grains far from the digger touch nothing and are at
rest; a grain with no overlap and no velocity feels no force, so
integrating it changes nothing. The sleeping relaxer wraps a damped
relaxer (Verlet, with or without coasting) and steps it on a *region*:
the grains that are awake, and around them the sleeping grains they could
touch (held, as fixed obstacles), gathered into a buffer whose size steps
up in powers of two (a ``lax.switch`` over the size classes, one compiled
step each; the largest class is every grain, with the neighbour list as
it is). The arrays keep their shapes, so the same program runs batched
and on an accelerator.

Bookkeeping (the step after :attr:`SleepState.due` was set, and the first
step after ``init``): a grain is *active* if its speed is above
``sleep.speed`` or its net force above ``sleep.force``; it is *awake* if
it is active, within ``HALO`` contacts (each its contact range plus the
skin) of an active grain, or within the digger's reach plus the skin; the other grains fall asleep
(velocity zero, position held). The region is the awake grains and the
sleeping grains within contact range plus skin of one; its pairs are the
neighbour list's pairs with an awake grain within contact range plus
skin. The region's potential energy plus that of everything outside it
(constant while it sleeps, ``SleepState.frozen``) is the scene's.

A bookkeeping is due once (checked after every step, on the region only):
an awake grain has moved skin/2 from where the neighbour list was built
(the list is then rebuilt, jax-md's rule, and the region's pairs with
it); the digger has moved skin/2; an awake grain next to a sleeping one
became active (its push would reach the sleeper: the wake-up comes before
it has closed the skin); or ``sleep.interval`` steps have passed (grains
that came to rest fall asleep). Between two bookkeepings an awake grain
moves less than one skin and a sleeping one not at all, so no grain
outside the region's pairs can touch another, and no sleeping grain
outside the region can meet the digger.

What differs from the full integration: a grain's velocity below
``sleep.speed`` is set to zero when it falls asleep, and a sleeping
grain's net force below ``sleep.force`` is not integrated.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.physics import neighbors as N
from jaxdig.physics.compose import Forces, Model
from jaxdig.physics.terms import Bodies, Params
from jaxdig.relax.state import Dynamics, Relaxer, dot, without_drag

#: the smallest region buffer (grains)
MIN_REGION = 64
#: region buffers up to this fraction of the grains; above, every grain
TOP_FRACTION = 0.75
#: the awake region reaches this many contacts beyond the active grains (a
#: disturbance must cross them before a bookkeeping is due)
HALO = 3


class SleepState(NamedTuple):
    """The sleeping relaxer's bookkeeping (``Dynamics.sleep``).

    Attributes:
      awake: which grains are awake [N] (bool).
      members: the region's grains, ascending [N] (padded with N).
      slot_awake: per region slot, the grain is awake [N].
      slot_edge: per region slot, the grain is awake, not active, and next
        to a sleeping grain [N]: if it becomes active, a bookkeeping is due.
      pairs: the region's pairs, numbered by slot [2, P] (padded with N).
      size: the region's size class (int; the last: every grain), also
        ``Dynamics.phase`` (the one-lane loop runs one loop per class).
      frozen: the potential energy outside the region (eps, a sum).
      dref: the digger's position at the bookkeeping [2].
      room: how far the digger was, at the bookkeeping, from touching a
        sleeping grain outside the region (d_s).
      since: steps since the bookkeeping.
      due: a bookkeeping is due before the next step.
      stale: an awake grain or the digger has moved skin/2 (the neighbour
        list may need its rebuild first).
      n_awake, n_members: awake grains and region grains (diagnostics).
    """
    awake: jax.Array
    members: jax.Array
    slot_awake: jax.Array
    slot_edge: jax.Array
    pairs: jax.Array
    size: jax.Array
    frozen: jax.Array
    dref: jax.Array
    room: jax.Array
    since: jax.Array
    due: jax.Array
    stale: jax.Array
    n_awake: jax.Array
    n_members: jax.Array


class View(NamedTuple):
    """What the region's force function reads: the composer's index
    (:class:`~jaxdig.physics.neighbors.SubIndex`, or the neighbour list's
    own for every grain), which slots are awake [S], the energy outside."""
    index: Any
    awake: jax.Array
    frozen: jax.Array


def region_classes(n: int, pair_slots: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The region buffers below every grain: ``MIN_REGION`` grains doubling
    while below ``TOP_FRACTION n``, each with ``2 S P / n`` pair slots
    (twice the list's mean per grain), at most ``pair_slots``."""
    sizes, s = [], MIN_REGION
    while s < TOP_FRACTION * n:
        sizes.append(s)
        s *= 2
    return tuple(sizes), tuple(min(pair_slots, 2 * math.ceil(s * pair_slots / n)) for s in sizes)


def held(model: Model) -> Model:
    """``model`` on a region (:class:`View`): the sleeping slots feel no
    force, so they stay where they are bit for bit; the energy adds what
    lies outside; the stopping measure is per body of the region."""
    def forces(b: Bodies, view: View, p: Params) -> Forces:
        f = model.forces(b, view.index, p)
        energy = f.energy + view.frozen
        return Forces(jnp.where(view.awake[:, None], f.grain_force, 0.0), f.digger_force, energy,
                      energy / (b.pos.shape[0] + 1))
    return model._replace(forces=forces)


def sleeping(model: Model, make_inner: Callable[[Model], Relaxer], *, n: int, box,
             pair_slots: int, drag_cached: bool = True) -> Relaxer:
    """The relaxer ``make_inner(model)`` stepped on the awake region
    (module docstring).

    Args:
      model: the scene's force model (a half-pruned neighbour list).
      make_inner: builds the damped relaxer from a model; it is given the
        region's (:func:`held`).
      n: the grain count.
      box: the container's sides (L, W): the padding slots sit half a box
        from the digger, where they reach nothing.
      pair_slots: the region's pair buffer (the default pruned list's).
      drag_cached: the scheme's cached accelerations include the drag
        (not ``exact-drag``).
    """
    region_model = held(model)
    inner = make_inner(region_model)
    sizes, slots = region_classes(n, pair_slots)
    top = len(sizes)
    disp = model.displacement
    vdisp = jax.vmap(disp)
    half_box = 0.5 * jnp.asarray(box)
    skin = model.skin

    def reach(diam):
        return jnp.maximum(model.digger_radius + 0.5 * diam, model.digger_corner)

    def init(b: Bodies, nbr_idx, p: Params) -> Dynamics:
        every = b.diam > -1.0            # (True, from the lane's data)
        izero = jnp.zeros_like(p.max_steps)
        dyn = inner.init(b, View(nbr_idx, every, jnp.zeros_like(p.dt)), p)
        st = SleepState(awake=every, members=jnp.arange(n, dtype=jnp.int32) + izero,
                        slot_awake=every, slot_edge=~every,
                        pairs=jnp.full((2, pair_slots), n, jnp.int32) + izero,
                        size=izero + top, frozen=jnp.zeros_like(p.dt), dref=b.dpos,
                        room=jnp.zeros_like(p.dt) + jnp.inf, since=izero, due=izero == 0, stale=izero == 0,
                        n_awake=izero + n, n_members=izero + n)
        return dyn._replace(phase=st.size, sleep=st)

    # -- the region of class k as a state of its own -----------------------
    def region(k: int, dyn: Dynamics, diam, nbr_idx):
        """``(sub, diam_s, view, members, real)``: the region's state (the
        sleeping slots at rest), diameters and view. Class ``top`` is every
        grain in place."""
        st = dyn.sleep
        if k == top:
            awake = st.awake
            sub = dyn._replace(vel=jnp.where(awake[:, None], dyn.vel, 0.0),
                               acc=jnp.where(awake[:, None], dyn.acc, 0.0), sleep=None)
            return sub, diam, View(nbr_idx, awake, st.frozen), None, None
        size, width = sizes[k], slots[k]
        members = st.members[:size]
        real = members < n
        g = jnp.minimum(members, n - 1)
        awake = st.slot_awake[:size]
        pos = jnp.where(real[:, None], dyn.pos[g], dyn.dpos + half_box)
        sub = dyn._replace(pos=pos, vel=jnp.where(awake[:, None], dyn.vel[g], 0.0),
                           acc=jnp.where(awake[:, None], dyn.acc[g], 0.0), prev_pos=pos,
                           sleep=None)
        view = View(N.SubIndex(st.pairs[:, :width], real), awake, st.frozen)
        return sub, jnp.where(real, diam[g], 1.0), view, members, real

    def stepper(k: int):
        size = n if k == top else sizes[k]
        scale = (n + 1) / (size + 1)

        def run(dyn: Dynamics, diam, nbr_idx, p: Params) -> Dynamics:
            st = dyn.sleep
            sub, diam_s, view, members, real = region(k, dyn, diam, nbr_idx)
            moved = dyn.dpos - st.dref
            room = st.room - jnp.sqrt(dot(moved, moved))
            # the region's measures are per body of the region: the
            # tolerances the inner relaxer reads (coasting) scale with it
            q = p._replace(tol_pe=p.tol_pe * scale, tol_ke=p.tol_ke * scale,
                           sleep=p.sleep._replace(room=room))
            out = inner.step(sub, diam_s, view, q)
            awake = view.awake
            if k == top:
                pos, vel = out.pos, out.vel
                acc = jnp.where(awake[:, None], out.acc, dyn.acc)
                ref = nbr_idx.reference
            else:
                w = jnp.where(awake, members, n)
                pos = dyn.pos.at[w].set(out.pos, mode="drop")
                vel = dyn.vel.at[w].set(out.vel, mode="drop")
                acc = dyn.acc.at[w].set(out.acc, mode="drop")
                ref = nbr_idx.reference[jnp.minimum(members, n - 1)]
            # what makes a bookkeeping due (module docstring)
            dr = vdisp(model.to_cells(out.pos), ref)
            stale = awake & (dot(dr, dr) > (0.5 * skin) ** 2)
            edge = st.slot_edge if k == top else st.slot_edge[:size]
            th = p.sleep
            lively = edge & ((dot(out.vel, out.vel) > th.speed ** 2)
                             | (dot(out.acc, out.acc) * diam_s ** 4 > th.force ** 2))
            dd = out.dpos - st.dref
            since = st.since + 1
            stale = jnp.any(stale) | (dot(dd, dd) > (0.5 * skin) ** 2)
            due = stale | jnp.any(lively) | (since >= th.interval)
            return out._replace(pos=pos, vel=vel, acc=acc, prev_pos=dyn.prev_pos,
                                pe=out.pe / scale, ke=out.ke / scale,
                                sleep=st._replace(since=since, due=due, stale=stale))
        return run

    def evaluator(k: int):
        """The region's potential energy and the accelerations of its awake
        grains (scattered onto every grain's [N, 2]) at the state as it is."""
        def run(dyn: Dynamics, diam, nbr_idx, p: Params):
            sub, diam_s, view, members, real = region(k, dyn, diam, nbr_idx)
            q = p if drag_cached else without_drag(p)
            f = region_model.forces(Bodies(sub.pos, sub.vel, diam_s, sub.dpos, sub.dvel), view, q)
            acc = f.grain_force / (diam_s ** 2)[:, None]
            if k != top:
                acc = jnp.zeros_like(dyn.acc).at[jnp.where(view.awake, members, n)].set(
                    acc, mode="drop")
            return f.energy - view.frozen, acc
        return run

    steppers = [stepper(k) for k in range(top + 1)]
    evaluators = [evaluator(k) for k in range(top + 1)]
    size_cap = jnp.asarray(sizes + (n,), jnp.int32)
    slot_cap = jnp.asarray(slots + (1 << 30,), jnp.int32)

    def book(dyn: Dynamics, diam, nbr_idx, p: Params) -> Dynamics:
        """Which grains are awake, the region and its class (module
        docstring); the woken grains' accelerations evaluated afresh."""
        st, th = dyn.sleep, p.sleep
        m = diam ** 2
        active = (dot(dyn.vel, dyn.vel) > th.speed ** 2) | (dot(dyn.acc, dyn.acc) * m ** 2 > th.force ** 2)
        to_digger = jax.vmap(disp, (0, None))(dyn.pos, dyn.dpos)
        r = jnp.sqrt(dot(to_digger, to_digger))
        gap = r - reach(diam)
        pairs = nbr_idx.pairs
        valid = (pairs[0] < n) & (pairs[1] < n)
        a, b = jnp.minimum(pairs[0], n - 1), jnp.minimum(pairs[1], n - 1)
        d_ab = vdisp(dyn.pos[a], dyn.pos[b])
        close = valid & (dot(d_ab, d_ab) < (0.5 * (diam[a] + diam[b]) + skin) ** 2)

        def mark(flags, where_a, where_b):
            return (flags.at[jnp.where(where_a, a, n)].set(True, mode="drop")
                    .at[jnp.where(where_b, b, n)].set(True, mode="drop"))

        awake = active | (gap < skin)
        for _ in range(HALO):
            hit = close & (awake[a] | awake[b])
            awake = mark(awake, hit, hit)
        wa, wb = awake[a], awake[b]
        link = close & (wa != wb)
        member = mark(awake, link, link)
        edge = mark(jnp.zeros_like(awake), link & wa, link & wb) & ~active
        count = jnp.cumsum(member.astype(jnp.int32))
        n_members = count[-1]
        slot = jnp.where(member, count - 1, n)
        members = jnp.full(n, n, jnp.int32).at[slot].set(jnp.arange(n, dtype=jnp.int32), mode="drop")
        slot_awake = jnp.zeros_like(awake).at[slot].set(awake, mode="drop")
        slot_edge = jnp.zeros_like(awake).at[slot].set(edge, mode="drop")
        keep = close & (wa | wb)
        kept = jnp.cumsum(keep.astype(jnp.int32))
        dest = jnp.where(keep, kept - 1, pair_slots)
        local = jnp.full((2, pair_slots), n, jnp.int32).at[:, dest].set(
            jnp.stack([slot[a], slot[b]]).astype(jnp.int32), mode="drop")
        fits = (n_members <= size_cap) & (kept[-1] <= slot_cap)
        size = jnp.argmax(fits).astype(jnp.int32)          # (the last always fits)
        # every grain in place: the slots are the grains
        everyone = size == top
        members = jnp.where(everyone, jnp.arange(n, dtype=jnp.int32), members)
        slot_awake = jnp.where(everyone, awake, slot_awake)
        slot_edge = jnp.where(everyone, edge, slot_edge)
        room = jnp.where(everyone, jnp.inf, jnp.min(jnp.where(member, jnp.inf, gap)))
        woken = awake & ~st.awake
        new = SleepState(awake=awake, members=members, slot_awake=slot_awake, slot_edge=slot_edge,
                         pairs=local, size=size, frozen=st.frozen, dref=dyn.dpos,
                         room=room.astype(dyn.pe.dtype), since=jnp.zeros_like(st.since),
                         due=jnp.zeros_like(st.due), stale=jnp.zeros_like(st.due), n_awake=jnp.sum(awake.astype(jnp.int32)).astype(jnp.int32),
                         n_members=n_members)
        dyn = dyn._replace(vel=jnp.where(awake[:, None], dyn.vel, 0.0), sleep=new)
        # the energy outside the new region: the scene's as the last step
        # measured it, less the region's (the same partition the steps sum)
        e_region, fresh = jax.lax.switch(size, evaluators, dyn, diam, nbr_idx, p)
        frozen = dyn.pe * (n + 1) - e_region
        return dyn._replace(acc=jnp.where(woken[:, None], fresh, dyn.acc), phase=size,
                            sleep=new._replace(frozen=frozen))

    def prepare(dyn: Dynamics, diam, nbr_idx, p: Params) -> Dynamics:
        return jax.lax.cond(dyn.sleep.due, lambda d: book(d, diam, nbr_idx, p), lambda d: d, dyn)

    def step(dyn: Dynamics, diam, nbr_idx, p: Params) -> Dynamics:
        dyn = prepare(dyn, diam, nbr_idx, p)
        return jax.lax.switch(dyn.phase, steppers, dyn, diam, nbr_idx, p)

    # the one-lane loop runs each class's step in a loop of its own, and the
    # bookkeeping between them (``Relaxer.prepare``): a conditional around
    # the whole state copies it, which would cost every step O(N)
    return Relaxer(init, step, phases=tuple(steppers), prepare=prepare)
