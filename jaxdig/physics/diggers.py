"""Several diggers (``digger.others``, docs/model.md §5.4): the one-digger
terms applied to each digger in turn, and the contacts between diggers.

With K > 1 diggers the digger state is an array of K bodies: ``Bodies.dpos``
and ``Bodies.dvel`` are [K, 2] and ``Params.heading`` is [K, 2], one unit
heading per digger (one digger keeps its [2] arrays, and none of this
module reaches its program). Every digger has the scene's diameter, recess
and mass. The composer (:func:`jaxdig.physics.compose.make_model`) wraps the
grain-digger terms with :func:`each_digger` and adds :func:`digger_pairs`.
"""

from __future__ import annotations

import itertools

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.physics.terms import Bodies, Contribution, Params, Term, _unit


def _one(b: Bodies, p: Params, dpos, dvel, heading):
    """``b`` and ``p`` seen by one digger: its centre, velocity and heading."""
    return b._replace(dpos=dpos, dvel=dvel), p._replace(heading=heading)


def each_digger(term: Term) -> Term:
    """A one-digger term (grain-digger contacts, their damping) summed over
    the diggers: every grain feels each digger's contact as in the
    one-digger scene (docs/model.md §4, each digger in its own frame), each
    digger the reactions of its own contacts. The context (``near``) must
    list every grain (None): the engine allocates a several-digger scene's
    lists without digger candidates."""
    def per_digger(b, ctx, p, dpos, dvel, heading):
        bk, pk = _one(b, p, dpos, dvel, heading)
        return term(bk, ctx, pk)

    batched = jax.vmap(per_digger, (None, None, None, 0, 0, 0))

    def wrapped(b: Bodies, ctx, p: Params) -> Contribution:
        c = batched(b, ctx, p, b.dpos, b.dvel, p.heading)
        digger_force = c.digger_force
        if c.reaction is not None:
            digger_force = digger_force + jnp.sum(c.reaction, axis=1)
        energy = jnp.sum(c.energy)
        if c.grain_energy is not None:
            energy = energy + jnp.sum(c.grain_energy)
        return Contribution(jnp.sum(c.grain_force, axis=0), digger_force, energy)
    return wrapped


def summed_energy(term: Term) -> Term:
    """A term whose energy comes per digger ([K], the container walls on
    each digger) with that energy summed."""
    def wrapped(b: Bodies, ctx, p: Params) -> Contribution:
        c = term(b, ctx, p)
        return c._replace(energy=jnp.sum(c.energy))
    return wrapped


def digger_pairs(displacement, n_diggers: int) -> Term:
    """Elastic contacts between diggers (docs/model.md §5.4): two disks of
    diameter D_d at centre distance r overlap by ``delta = D_d - r`` and
    push apart along their normal with docs/model.md §3's law, ``eps delta
    / D_d^2`` (d_ij = D_d), energy ``eps/2 (1 - r / D_d)^2``. The recesses
    are left out of these contacts: each digger is a full disk to the
    others. No damping (like the grain-digger contacts); the base drag acts
    on each digger on its own. Coincident centres push apart along +-x."""
    i, j = (jnp.asarray(a, jnp.int32) for a in zip(*itertools.combinations(range(n_diggers), 2)))
    disp = jax.vmap(displacement)

    def term(b: Bodies, ctx, p: Params) -> Contribution:
        dr = disp(b.dpos[i], b.dpos[j])
        fallback = jnp.zeros_like(dr).at[:, 0].set(1.0)
        r, n = _unit(dr, fallback)
        diameter = 2.0 * p.radius
        overlap = jnp.maximum(diameter - r, 0.0)
        f = (p.eps * overlap / diameter ** 2)[:, None] * n
        force = jnp.zeros_like(b.dpos).at[i].add(f).at[j].add(-f)
        energy = jnp.sum(0.5 * p.eps * (overlap / diameter) ** 2)
        return Contribution(jnp.zeros_like(b.pos), force, energy)
    return term


def each_contacts(contact_forces):
    """``(bodies, params) -> (rows [K, C, N, 2], energy [K, N])``: the
    per-contact forces of :func:`jaxdig.physics.terms.digger_contact_forces`
    for each digger (the resistance force, :func:`resistance_each`)."""
    def one(b, p, dpos, dvel, heading):
        return contact_forces(*_one(b, p, dpos, dvel, heading))

    batched = jax.vmap(one, (None, None, 0, 0, 0))
    return lambda b, p: batched(b, p, b.dpos, b.dvel, p.heading)


def resistance_each(digger_contacts, bodies: Bodies, params: Params):
    """Each digger's resistance force (docs/model.md §5 step 4, §5.4): the
    net force of the grains on it [K, 2] and the sums of the |x| and |y|
    components over its contacts [K, 2] (the other diggers' contacts not
    included)."""
    rows, _ = digger_contacts(bodies, params)
    on_digger = -rows
    return jnp.sum(on_digger, axis=(1, 2)), jnp.sum(jnp.abs(on_digger), axis=(1, 2))
