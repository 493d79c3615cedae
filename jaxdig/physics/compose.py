"""Build a scene's force function from the terms it calls for.

:func:`make_model` is the one place that reads a scene's :class:`Effects` and
decides which terms of :mod:`jaxdig.physics.terms` exist; everything
downstream (relaxation, protocol, engine) calls the functions it returns.
The neighbour lists the forces run over are :mod:`jaxdig.physics.neighbors`'.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition, space

from jaxdig import _backend  # noqa: F401  (x64 before JAX computes)
from jaxdig.physics import diggers as D
from jaxdig.physics import neighbors as N
from jaxdig.physics import terms as T
from jaxdig._params import params_from_scene  # noqa: F401  (re-exported)
from jaxdig.physics.terms import Bodies, Params
from jaxdig.scene import Scene

class Forces(NamedTuple):
    """Total forces and energy: grains [N, 2], digger [2], potential energy.

    ``stop_energy``: the potential energy the stopping rule
    (``relax.stop_rule``) measures: docs/model.md §5's mean per body, ``energy / (N +
    1)``, or the authors' program's sum (:func:`authors_stop_energy`)."""
    grain_force: jax.Array
    digger_force: jax.Array
    energy: jax.Array
    stop_energy: jax.Array


class Model(NamedTuple):
    """Everything compiled code needs to know about a scene's physics.

    Attributes:
      forces: ``(bodies, nbr_idx, params) -> Forces``, every active term.
      digger_contacts: ``(bodies, params) -> (rows [C, N, 2], energy [N])``,
        the elastic forces the digger exerts per contact (resistance force).
      displacement: the jax-md displacement function (free or periodic).
      neighbor_fn: jax-md neighbour-list functions (``Dense`` or, for
        the half formats, ``OrderedSparse``).
      to_cells: maps positions to the frame the neighbour list is built in.
      capacity: default neighbour-list capacity: slots per grain (dense) or
        pair slots in all (half).
      term_names: names of the active terms, in order.
      skin: neighbour-list skin (a list is rebuilt when a grain moved skin/2).
      half: True for the half list (each pair once, forces scattered).
      pruned: True for ``half-pruned``: the half list pruned per pair
        (:class:`~jaxdig.physics.neighbors.PrunedNeighbors`).
      prune_ratio: the pruned list's slots per slot of jax-md's list
        (:func:`~jaxdig.physics.neighbors.prune_ratio`).
      digger_radius, digger_corner: the digger's radius R and the distance
        from its centre to the recess mouth's corners, ``hypot(R, s/2)``
        (R without a recess; a vibrating recess's bound,
        :func:`~jaxdig.physics.neighbors.digger_corner`): what the pruned
        list's digger candidates are listed by
        (:func:`~jaxdig.physics.neighbors.list_near`).
      digger_ratio: slots of the pruned list's digger candidates per slot
        of jax-md's list (:func:`~jaxdig.physics.neighbors.digger_ratio`).
      stop_rule: ``relax.stop_rule``, what the relaxation's stopping test
        measures (:mod:`jaxdig.relax`).
      vibration: the recess vibrates (``Scene.effects().vibration``,
        docs/model.md §5.2): the forces read ``params.vibration.offset``,
        and the relaxers keep the clock that sets it.
    """
    forces: Callable
    digger_contacts: Callable
    displacement: Callable
    neighbor_fn: partition.NeighborListFns
    to_cells: Callable
    capacity: int
    term_names: tuple
    skin: float
    half: bool = False
    pruned: bool = False
    prune_ratio: float = 1.0
    digger_radius: float = 0.0
    digger_corner: float = 0.0
    digger_ratio: float = 1.0
    stop_rule: str = "mean"
    vibration: bool = False
    #: how many diggers (``digger.others``, docs/model.md §5.4): with more
    #: than one, ``digger_contacts`` gives rows per digger [K, C, N, 2]
    #: (:func:`jaxdig.physics.diggers.each_contacts`)
    diggers: int = 1
    #: the cell grid every neighbour list is built with
    #: (:class:`~jaxdig.physics.neighbors.CellGrid`; None: all pairs)
    cells: object = None


def make_space(scene: Scene):
    """jax-md displacement and the neighbour-list box for a scene.

    Positions are stored unwrapped in periodic scenes (the digger's travel
    must be continuous); the periodic displacement takes minimum images of
    differences, and positions are wrapped only to build neighbour lists.
    With walls the list is built in a box padded by one large diameter on each
    side, so a grain pressed slightly past a wall stays in a valid cell.
    """
    box = np.asarray(scene.box, dtype=np.float64)
    if scene.periodic:
        # the minimum image of the difference, with the side in the
        # positions' dtype: a float64 side (a strongly typed array under x64)
        # would promote a float32 run's digger forces and energies to float64
        def displacement(ra, rb, **unused):
            return T.minimum_image(space.pairwise_displacement(ra, rb), box)

        to_cells = lambda pos: jnp.mod(pos, jnp.asarray(box, pos.dtype))
        cell_box = box
    else:
        displacement, _ = space.free()
        pad = 2.0 * scene.grains.size_ratio
        to_cells = lambda pos: pos + jnp.asarray(pad, pos.dtype)
        cell_box = box + 2 * pad
    return displacement, to_cells, cell_box


#: the terms whose force is per pair slot of the neighbour list (a
#: ``SlotForce``, summed over slots by the pair layout); ``forces`` evaluates
#: them first and the others after the pair energy
PAIR_TERMS = ("grain_elastic", "grain_damping")
#: the terms that take the digger's candidate grains (a pruned list's
#: ``near``, or None: every grain) as their context
NEAR_TERMS = ("digger_elastic",)


def make_model(scene: Scene, *, conservative: bool = False, leave_out: tuple = ()) -> Model:
    """Compose the force function of ``scene`` (docs/model.md §3-4).

    With ``conservative=True`` the velocity-dependent terms (damping, drag)
    are left out: the elastic forces an energy minimiser (FIRE) descends.
    ``leave_out``: names of terms not to build, for measuring what each
    costs (``benchmarks/archive/step_ablation.py``); such a model is not the
    scene's physics. ``grain_elastic`` cannot be left out.

    Terms, each present only when the scene calls for it: grain-grain
    elastic contacts (always); grain-grain normal damping (``b_n > 0``) and
    tangential damping (``b_t > 0``); grain-digger elastic contacts with the
    recess carving (always) and recess walls (``recess > 0``), the recess
    displaced by ``params.vibration.offset`` where it vibrates
    (``vibration.amplitude > 0``, docs/model.md §5.2); damping on
    grain-digger contacts (``digger_damping``); container walls (boundary
    ``walls``); base-plate drag (``mu > 0``).
    """
    fx = scene.effects()
    displacement, to_cells, cell_box = make_space(scene)
    dgeom = T.digger_geometry(displacement, recess=fx.recess, vibration=fx.vibration)
    law = scene.contact.wall_law
    dcontacts = T.digger_contact_forces(dgeom, recess=fx.recess, wall_law=law)

    active: list[tuple[str, T.Term]] = [("grain_elastic", T.grain_elastic())]
    if conservative:
        fx = dataclasses.replace(fx, normal_damping=False, tangential_damping=False,
                                 digger_damping=False, drag=False)
    if fx.normal_damping or fx.tangential_damping:
        active.append(("grain_damping", T.grain_damping(
            normal=fx.normal_damping, tangential=fx.tangential_damping)))
    active.append(("digger_elastic", T.digger_elastic(dcontacts)))
    if fx.digger_damping:
        active.append(("digger_damping", T.digger_damping(
            dgeom, normal=scene.contact.b_n > 0, tangential=scene.contact.b_t > 0)))
    if fx.walls:
        active.append(("container_walls", T.container_walls(scene.box, law)))
    if fx.drag:
        active.append(("base_drag", T.base_drag()))
    if fx.diggers > 1:
        active = _several_diggers(active, displacement, fx.diggers)
        dcontacts = D.each_contacts(dcontacts)

    if isinstance(leave_out, str) or not isinstance(leave_out, (tuple, list, set, frozenset)):
        raise ValueError(f"leave_out = {leave_out!r}: must be a tuple of term names")
    optional = [n for n, _ in active[1:]]
    unknown = sorted(set(leave_out) - set(optional))
    if unknown:
        raise ValueError(f"leave_out: {', '.join(unknown)} cannot be left out of this scene; "
                         f"its terms that can: {', '.join(optional) or 'none'}")
    active = [(n, t) for n, t in active if n not in leave_out]
    damped = any(n == "grain_damping" for n, _ in active)

    half = N.half_list(scene)
    # the relative velocities are gathered only for the damping term
    pairs = T.pair_geometry(scene.box, scene.periodic, velocities=damped, half=half)

    pair_terms = [(n, t) for n, t in active if n in PAIR_TERMS]
    stop_rule = scene.relax.stop_rule
    stop_energy_fn = (authors_stop_energy(dgeom, recess=fx.recess, wall_law=law)
                      if stop_rule == "authors" else None)

    def forces(b: Bodies, nbr_idx, p: Params) -> Forces:
        # a pruned list's PairIndex: the pairs, and the digger's candidates
        # (every grain where it lists them all)
        near = real = None
        if isinstance(nbr_idx, N.SubIndex):
            nbr_idx, real = nbr_idx.pairs, nbr_idx.real
        if isinstance(nbr_idx, N.PairIndex):
            nbr_idx, near = nbr_idx.pairs, nbr_idx.near
            if near.shape[-1] >= b.pos.shape[0]:
                near = None
        gf = jnp.zeros_like(b.pos)
        df = jnp.zeros_like(b.dpos)
        energy = jnp.zeros((), b.pos.dtype)
        per_grain = []  # [N] arrays summed over grains in one reduction
        reaction = None
        with jax.named_scope("pair_geometry"):
            geometry = pairs.geometry(b, nbr_idx)
        # the pair terms first, then the others on positions ordered after
        # the pair energy (the same values, sequenced_after; measured bit for
        # bit on paper-0.762 in float64 on the CPU, where XLA could in
        # principle fuse, and so round, differently); every term is still
        # added in the order of ``active``
        parts = {}
        slots = None
        for name, term in pair_terms:
            with jax.named_scope(name):
                parts[name] = c = term(b, geometry, p)
            slots = c.grain_force if slots is None else slots + c.grain_force
        if slots is not None:
            pair_energy = pairs.energy(slots)
        late = b if slots is None else b._replace(pos=N.sequenced_after(b.pos, pair_energy))
        for name, term in active:
            if name not in parts:
                with jax.named_scope(name):
                    parts[name] = term(late, near if name in NEAR_TERMS else geometry, p)
        for name, _ in active:
            c = parts[name]
            if isinstance(c.grain_force, T.SlotForce) != (name in PAIR_TERMS):
                # (at trace time) a slot force outside PAIR_TERMS would be lost
                raise TypeError(f"force term {name!r}: a SlotForce exactly when it is in PAIR_TERMS")
            if not isinstance(c.grain_force, T.SlotForce):
                gf = gf + c.grain_force
            df, energy = df + c.digger_force, energy + c.energy
            if real is not None:
                # (a part of the grains: its padding slots add nothing)
                c = c._replace(
                    reaction=None if c.reaction is None else jnp.where(real[:, None], c.reaction, 0.0),
                    grain_energy=None if c.grain_energy is None
                    else jnp.where(real, c.grain_energy, 0.0))
            if c.reaction is not None:
                reaction = c.reaction if reaction is None else reaction + c.reaction
            if c.grain_energy is not None:
                per_grain.append(c.grain_energy)
        if slots is not None:
            gf, se = pairs.total(slots, nbr_idx, gf)
            energy = energy + pair_energy
            if se is not None:
                per_grain.append(se)
        rows = [T.sum_rows(jnp.stack(per_grain))] if per_grain else []
        if reaction is not None:
            rows += [reaction[:, 0], reaction[:, 1]]
        if rows:
            # one reduction for every sum over grains of this evaluation
            sums = jnp.sum(jnp.stack(rows), axis=1)
            if per_grain:
                energy = energy + sums[0]
            if reaction is not None:
                df = df + sums[-2:]
        if stop_energy_fn is None:
            return Forces(gf, df, energy, energy / (b.pos.shape[0] + fx.diggers))
        walls = parts.get("container_walls")
        with jax.named_scope("authors_stop_energy"):
            pairs_total = pair_energy if se is None else pair_energy + jnp.sum(se)
            stop = stop_energy_fn(late, pairs_total,
                                  None if walls is None else (walls.grain_energy, walls.energy), p)
        return Forces(gf, df, energy, stop)

    neighbor_fn = N.make_neighbor_fn(scene, displacement, cell_box)
    pruned = scene.numerics.neighbor_format == "half-pruned"
    return Model(forces=forces, digger_contacts=dcontacts, displacement=displacement,
                 neighbor_fn=neighbor_fn, to_cells=to_cells, capacity=N.default_capacity(scene),
                 term_names=tuple(n for n, _ in active), skin=scene.numerics.skin, half=half,
                 pruned=pruned, prune_ratio=N.prune_ratio(scene) if pruned else 1.0,
                 digger_radius=scene.digger.diameter / 2, digger_corner=N.digger_corner(scene),
                 digger_ratio=N.digger_ratio(scene) if pruned else 1.0, stop_rule=stop_rule,
                 vibration=fx.vibration, diggers=fx.diggers,
                 cells=N.make_cell_list(scene, cell_box))


def _several_diggers(active: list, displacement, n_diggers: int) -> list:
    """The terms of a scene with several diggers (docs/model.md §5.4): the
    grain-digger terms applied to each digger, the walls' energy summed over
    them, and the digger-digger contacts after the digger's own terms."""
    out = []
    for name, term in active:
        if name in ("digger_elastic", "digger_damping"):
            term = D.each_digger(term)
        elif name == "container_walls":
            term = D.summed_energy(term)
        out.append((name, term))
        if name == "digger_elastic":
            out.append(("digger_pairs", D.digger_pairs(displacement, n_diggers)))
    return out


def authors_stop_energy(geometry, *, recess: bool, wall_law: str = "mirror"):
    """The potential energy the authors' program stops on
    (``relax.stop_rule = "authors"``; not docs/model.md §5's mean per body).

    ``E = sum_pairs eps/2 (1 - r_ij/d_ij)^2 + (E_walls + E_recess) / N``: the
    grain-grain elastic energy summed over pairs, plus the container-wall
    energy of every body and the recess-wall energy of the grains, each
    divided by the grain count N; the grain-digger disk contacts are left
    out. Returns ``fn(bodies, pair_energy, walls, params) -> []`` where
    ``walls`` is ``(grain wall energies [N], digger wall energy [])`` or
    None (periodic)."""
    def fn(b: Bodies, pair_energy, walls, p: Params):
        n = b.pos.shape[0]
        per_grain = jnp.zeros((), b.pos.dtype)
        if walls is not None:
            per_grain = per_grain + jnp.sum(walls[0]) + walls[1]
        if recess:
            _, e_recess = T.recess_walls(geometry(b, p), b, p, wall_law)
            per_grain = per_grain + jnp.sum(e_recess)
        return pair_energy + per_grain / n
    return fn


