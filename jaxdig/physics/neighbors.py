"""Neighbour lists of a scene's grains, and the pruned list the force loop
runs over (docs/model.md §3's contacts are pairwise; a list radius keeps the loop
linear in the grain count).

jax-md's ``partition`` builds the lists (``Dense`` per grain, or
``OrderedSparse``, each pair once); this module sizes them from the scene
alone (never from the data, so a realisation's arithmetic does not depend
on its batch-mates), prunes the half list per pair at each rebuild
(:class:`PrunedNeighbors`), lists the grains that can touch the digger,
and decides when a list is stale (jax-md's skin rule). As jax-md keeps
``partition`` apart from ``space`` and ``energy``, the composer
(:mod:`jaxdig.physics.compose`) only calls what is here.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition

from jaxdig.scene import Scene

if TYPE_CHECKING:
    from jaxdig.physics.compose import Model

__all__ = ["CELL_LIST_MIN_GRAINS", "DIGGER_MARGIN", "PairIndex", "SubIndex", "PrunedNeighbors",
           "half_list", "list_radius", "uses_cell_list", "default_capacity", "prune_ratio", "digger_corner", "digger_ratio",
           "make_neighbor_fn", "make_cell_list", "CellGrid", "cell_slots", "allocate_lanes", "prune_pairs", "pruned_slots", "digger_slots", "list_near", "allocate_neighbors",
           "all_pairs", "grow_capacity", "rebuild_neighbors", "update_neighbors",
           "sequenced_after", "needs_rebuild", "overflowed"]

# From this many grains on, the neighbour list is built with jax-md's cell
# list: the all-pairs build's N^2 work then dominates the step (2x slower a
# step at 985 grains, 4-5x at 1,794; benchmarks/results/cell_list.md). Every
# preset holds fewer, so their arithmetic (the pairs' order) is the
# all-pairs build's.
CELL_LIST_MIN_GRAINS = 600

#: centres of grains closer than this share of the small diameter are not
#: expected in a cell (overlaps stay far below it); it sizes the cell list
CELL_MIN_SPACING = 0.9


def list_radius(scene: Scene) -> float:
    """jax-md's one list radius plus the skin, ``max(1, size_ratio) +
    skin``: the reach of its list, and the least side of its cells."""
    return max(1.0, scene.grains.size_ratio) + scene.numerics.skin


def uses_cell_list(scene: Scene) -> bool:
    """The scene's lists are built with jax-md's cell list (at least
    ``CELL_LIST_MIN_GRAINS`` grains), not from all pairs."""
    return scene.n_base_grains >= CELL_LIST_MIN_GRAINS


def half_list(scene: Scene) -> bool:
    """The scene's neighbour list holds each pair once (``half`` and
    ``half-pruned``; ``dense`` holds it twice)."""
    return scene.numerics.neighbor_format != "dense"


def default_capacity(scene: Scene) -> int:
    """Neighbour-list capacity from the scene alone (never from the data,
    so a realisation's arithmetic does not depend on its batch-mates).

    Dense list: slots per grain, the mean count within the list radius at
    the densest possible disk packing (area fraction 0.9069), times
    ``numerics.capacity``. Half list: pair slots in all, the mean count at
    the scene's own area fraction times ``numerics.capacity``, times N/2
    (every pair once; the slots are shared by all grains, so a crowded
    grain takes what a sparse one leaves, and the scene's phi is enough).
    Either grows by half on an overflow (the engine repeats the chunk).
    """
    area = math.pi * list_radius(scene) ** 2
    if half_list(scene):
        mean = scene.grains.phi / scene.mean_grain_area * area
        n = scene.n_grains
        return min(int(math.ceil(scene.numerics.capacity * mean * n / 2)) + 1, n * (n - 1) // 2)
    mean = 0.9069 / scene.mean_grain_area * area
    return int(math.ceil(scene.numerics.capacity * mean)) + 1


def prune_ratio(scene: Scene) -> float:
    """Slots of the per-pair pruned list per slot of jax-md's half list,
    from the scene alone: the mean count of pairs within their own contact
    distance plus the skin, ``(d_a + d_b)/2 + skin``, over the mean count
    within jax-md's one radius ``max(1, size_ratio) + skin``, for uniformly
    placed centres (species mixed by number). 0.704 for the paper scenes;
    their relaxed packings keep 570-582 of 983 slots, 0.58-0.59
    (``benchmarks/archive/pair_slots.py``), so the margin is that of
    ``numerics.capacity`` and a little more."""
    g, skin = scene.grains, scene.numerics.skin
    sizes = ((g.small_fraction, 1.0), (1.0 - g.small_fraction, g.size_ratio))
    r_list = list_radius(scene)
    mean = sum(fa * fb * (0.5 * (da + db) + skin) ** 2 for fa, da in sizes for fb, db in sizes)
    return min(1.0, mean / r_list ** 2)


#: the pruned list's digger candidates reach this many skins beyond the
#: digger (:class:`PrunedNeighbors`)
DIGGER_MARGIN = 2.5


def digger_corner(scene: Scene) -> float:
    """How far from the digger's centre its recess square reaches: its
    mouth's corners, ``hypot(R, s/2)``; with a vibrating recess
    (docs/model.md §5.2), whose mouth may move out by up to the amplitude,
    below s, ``hypot(R + s, s/2)`` (a bound from the static part alone, so
    the amplitude stays traced)."""
    d = scene.digger
    radius = d.diameter / 2
    out = d.recess if scene.effects().vibration else 0.0
    return math.hypot(radius + out, 0.5 * d.recess)


def digger_ratio(scene: Scene) -> float:
    """Slots of the digger's candidate list (:class:`PrunedNeighbors`) per
    slot of jax-md's half list, from the scene alone: the mean count of
    centres in the ring a grain must be in to be listed (:func:`list_near`),
    ``R <= r < max(R + d_L/2, corner) + DIGGER_MARGIN skin`` (the corner
    :func:`digger_corner`, ``hypot(R, s/2)`` for a still recess), plus
    the recess square (``s^2``), at the scene's number density, times
    ``numerics.capacity``, plus 8. For paper-0.762: 52 slots (its relaxed
    packing 0 has 31 grains within 7.5 d_s of the digger's centre, the
    ring's outer radius is 7.42); an overflow grows it with the pair
    slots."""
    d, g, skin = scene.digger, scene.grains, scene.numerics.skin
    radius = d.diameter / 2
    outer = max(radius + 0.5 * max(1.0, g.size_ratio), digger_corner(scene)) \
        + DIGGER_MARGIN * skin
    density = g.phi / scene.mean_grain_area
    expected = density * (math.pi * (outer ** 2 - radius ** 2) + d.recess ** 2)
    return (math.ceil(scene.numerics.capacity * expected) + 8) / max(1, default_capacity(scene))


class PairIndex(NamedTuple):
    """What the forces read of a pruned list (``PrunedNeighbors.idx``): the
    kept pairs [2, slots] and the digger's candidate grains [K] (both padded
    with N). :func:`make_model`'s ``forces`` takes this or a plain index
    array (then the digger's contacts are evaluated on every grain).
    ``reference``: the positions [N, 2] (in the list's frame) the list was
    built at, which the skin rule measures from (the sleeping relaxer checks
    its awake grains against it; the forces do not read it)."""
    pairs: jax.Array
    near: jax.Array
    reference: jax.Array | None = None


class SubIndex(NamedTuple):
    """What the forces read for a part of the grains (the sleeping
    relaxer's integrated region, ``jaxdig.relax.sleeping``): its pairs
    [2, P] in the half format, numbered within the part and padded with an
    index at least its size, and which of its slots hold a grain [S] (the
    rest pad the part to its size). The digger's contacts are evaluated on
    every slot; the per-grain energies and forces on the digger of the
    padding slots are left out."""
    pairs: jax.Array
    real: jax.Array


class PrunedNeighbors(NamedTuple):
    """The half list pruned per pair (``numerics.neighbor_format =
    "half-pruned"``).

    jax-md lists every pair out to one radius, the large-large contact
    distance plus the skin; a small-small pair that far apart cannot touch
    before the next rebuild. At each rebuild the pairs within their own
    contact distance plus the skin are copied, in order, into ``idx`` (the
    rest of its slots hold the empty index N), and the force loop runs over
    ``idx`` only. jax-md's rule (rebuild once a grain has moved skin/2)
    holds for the pruned pairs too: a pair left out was more than
    ``contact + skin`` apart and has closed by less than ``skin`` since.
    A left-out pair's force would be an exact zero and the kept order is
    jax-md's, so the forces are those of the half list bit for bit; the
    energy, a sum over fewer slots that XLA reduces in another order, to
    rounding (2.6e-16 relative, ``tests/test_engine.py``).

    The same rebuilds also list the grains that can touch the digger
    (``near``): those whose centre is within ``max(R + d_i/2, hypot(R,
    s/2)) + 2.5 skin`` of the digger's (a grain touches the disk only with
    its centre within ``R + d_i/2``, and the recess walls act only on
    centres inside the square, whose mouth corners are ``hypot(R, s/2)``
    from the centre), where the digger was then (``near_ref``). The list
    is rebuilt when jax-md's is, and when the digger has moved more than
    one skin from ``near_ref`` (:func:`needs_rebuild`,
    :func:`update_neighbors`): between two listings every grain moves at
    most one skin (skin/2 from jax-md's reference on either side of a
    listing the digger triggered) and the digger at most one skin, so a
    grain left out stays out of reach; the last half skin covers the one
    step a force evaluation can run ahead of the staleness check (a step
    moves a grain far less). Its contact force would be an exact zero; the
    digger's contacts are evaluated on ``near`` only (52 slots for 262
    grains on paper-0.762, ~10% of the damped step on the CPU). A list allocated without the digger's position lists
    every grain (``near`` of N slots) and keeps no digger bookkeeping.
    Both overflow flags are sticky: once set, only a new allocation (with
    more slots) clears them.

    Attributes:
      inner: jax-md's half list (``OrderedSparse``), the candidates.
      pairs: the kept pairs [2, slots], padded with N.
      diam: the grain diameters [N] the pruning reads.
      error: True if more pairs were kept than ``pairs`` has slots.
      near: the digger's candidate grains [K], padded with N.
      near_ref: the digger's position when ``near`` was built [2].
      near_error: True if more grains were in reach than ``near`` has slots.
    """
    inner: partition.NeighborList
    pairs: jax.Array
    diam: jax.Array
    error: jax.Array
    near: jax.Array
    near_ref: jax.Array
    near_error: jax.Array

    @property
    def idx(self) -> PairIndex:
        """What the forces read: :class:`PairIndex`."""
        return PairIndex(self.pairs, self.near, self.inner.reference_position)

    @property
    def tracks_digger(self) -> bool:
        """(static) ``near`` is a candidate list, not every grain."""
        return self.near.shape[-1] < self.diam.shape[-1]

    @property
    def reference_position(self):
        return self.inner.reference_position

    @property
    def did_buffer_overflow(self):
        return jnp.asarray(self.inner.did_buffer_overflow, bool) | self.error | self.near_error


def prune_pairs(model: Model, idx: jax.Array, pos: jax.Array, diam: jax.Array, slots: int):
    """Copy the pairs of ``idx`` [2, C] within their own contact distance
    plus the skin, in order, into [2, slots]; and whether they overflowed."""
    n = pos.shape[0]
    valid = (idx[0] < n) & (idx[1] < n)
    a, b = jnp.minimum(idx[0], n - 1), jnp.minimum(idx[1], n - 1)
    dr = jax.vmap(model.displacement)(pos[a], pos[b])
    reach = 0.5 * (diam[a] + diam[b]) + jnp.asarray(model.skin, pos.dtype)
    keep = valid & (dr[:, 0] ** 2 + dr[:, 1] ** 2 < reach ** 2)
    dest = jnp.where(keep, jnp.cumsum(keep) - 1, slots)
    out = jnp.full((2, slots), n, idx.dtype).at[:, dest].set(idx, mode="drop")
    return out, jnp.sum(keep) > slots


def pruned_slots(model: Model, capacity: int) -> int:
    """Slots of the pruned list beside a jax-md list of ``capacity``."""
    return max(1, int(math.ceil(capacity * model.prune_ratio)))


def digger_slots(model: Model, capacity: int, n: int) -> int:
    """Slots of the digger's candidate list beside a jax-md list of
    ``capacity``, for ``n`` grains (at most ``n``)."""
    return min(n, max(1, int(math.ceil(capacity * model.digger_ratio))))


def list_near(model: Model, pos: jax.Array, diam: jax.Array, dpos: jax.Array, slots: int):
    """The grains within ``max(R + d_i/2, corner) + DIGGER_MARGIN skin`` of
    the digger's centre ``dpos`` (:class:`PrunedNeighbors`), in index
    order, in [slots] (padded with N); and whether they overflowed."""
    n = pos.shape[0]
    dr = jax.vmap(model.displacement, (0, None))(pos, dpos)
    reach = jnp.maximum(model.digger_radius + 0.5 * diam, model.digger_corner) \
        + DIGGER_MARGIN * model.skin
    keep = dr[:, 0] ** 2 + dr[:, 1] ** 2 < reach ** 2
    dest = jnp.where(keep, jnp.cumsum(keep) - 1, slots)
    out = jnp.full((slots,), n, jnp.int32).at[dest].set(jnp.arange(n, dtype=jnp.int32), mode="drop")
    return out, jnp.sum(keep) > slots


def _digger_moved(model: Model, nbrs, dpos) -> jax.Array:
    """True if a pruned list's digger candidates are stale: the digger has
    moved more than one skin since they were listed (False where ``nbrs``
    lists every grain)."""
    if not (model.pruned and nbrs.tracks_digger):
        return jnp.zeros((), bool)
    if dpos is None:
        raise ValueError("the pruned neighbour list tracks the digger: pass its position (dpos)")
    dd = dpos - nbrs.near_ref
    return dd[0] ** 2 + dd[1] ** 2 > jnp.asarray(model.skin, dd.dtype) ** 2


def _relist_near(model: Model, nbrs, pos, dpos, when):
    """``(near, near_ref, near_error)`` of ``nbrs``: its digger candidates
    listed again around ``dpos`` where ``when`` (a traced flag; None:
    always), else as they were."""
    if not nbrs.tracks_digger:
        return nbrs.near, nbrs.near_ref, nbrs.near_error
    if dpos is None:
        raise ValueError("the pruned neighbour list tracks the digger: pass its position (dpos)")
    if when is None:
        near, err = list_near(model, pos, nbrs.diam, dpos, nbrs.near.shape[0])
        return near, dpos, nbrs.near_error | err
    near, err = jax.lax.cond(
        when, lambda: list_near(model, pos, nbrs.diam, dpos, nbrs.near.shape[0]),
        lambda: (nbrs.near, nbrs.near_error))
    return near, jnp.where(when, dpos, nbrs.near_ref), nbrs.near_error | err


def make_neighbor_fn(scene: Scene, displacement, cell_box) -> partition.NeighborListFns:
    """jax-md's neighbour-list functions for ``scene``: every pair within
    the large-large contact distance plus the skin, rebuilt by the skin
    rule, in the half format (``OrderedSparse``) unless the scene asks for
    ``dense``; a cell list only for big packings."""
    r_cut = max(1.0, scene.grains.size_ratio)
    return partition.neighbor_list(
        displacement, jnp.asarray(cell_box), r_cut, dr_threshold=scene.numerics.skin,
        capacity_multiplier=scene.numerics.capacity,
        disable_cell_list=not uses_cell_list(scene),
        format=partition.OrderedSparse if half_list(scene) else partition.Dense)


class CellGrid(NamedTuple):
    """The cell list every neighbour list of a model is built with.

    jax-md makes a new cell-list function, and sizes its cells from the
    positions, at each allocation; both are static fields of the list, so
    each allocation (a new run, a grown list) would compile the chunk again,
    and the pairs' order (slots within a cell) would follow the data. One
    grid per model, sized from the scene alone, keeps one program and a
    realisation's arithmetic independent of its batch-mates and of when its
    lists were allocated (a resumed run's are the uninterrupted run's).

    Attributes:
      fns: jax-md's cell-list functions for the neighbour-list box.
      capacity: slots per cell, :func:`cell_capacity`.
    """
    fns: partition.CellListFns
    capacity: int


def cell_capacity(scene: Scene, cell_box) -> int:
    """Slots per cell of the neighbour list's cell grid, from the scene
    alone: the most centres a cell of side ``c`` can hold when no two are
    closer than ``s = CELL_MIN_SPACING`` small diameters. Disks of diameter
    ``s`` on those centres lie within the cell grown by ``s/2`` on each side
    and cover at most the densest packing's share of it, pi / (2 sqrt 3), so
    at most ``(c + s)^2 2 / (sqrt(3) s^2)``: 11-12 for the paper scenes'
    cells of about 2 d_s, where jax-md's estimate from a relaxed packing
    (its fullest cell times ``numerics.capacity``) is 4-7. jax-md's cells
    have the list radius plus the skin at least, stretched to fill the box.
    """
    cutoff = list_radius(scene)
    cell = max(float(side) / math.floor(float(side) / cutoff) for side in np.ravel(cell_box))
    s = CELL_MIN_SPACING * min(1.0, scene.grains.size_ratio)
    return int(math.floor((cell + s) ** 2 * 2.0 / (math.sqrt(3.0) * s ** 2)))


def make_cell_list(scene: Scene, cell_box) -> CellGrid | None:
    """The model's :class:`CellGrid`, or None where its lists are built
    from all pairs (fewer than ``CELL_LIST_MIN_GRAINS`` grains, or a box
    less than three cells across, where jax-md builds no cell list)."""
    cutoff = list_radius(scene)
    box = np.asarray(cell_box, dtype=float)
    if not uses_cell_list(scene) or not np.all(cutoff < box / 3.0):
        return None
    fns = partition.cell_list(jnp.asarray(cell_box), cutoff, scene.numerics.capacity)
    return CellGrid(fns, cell_capacity(scene, cell_box))


def _on_grid(model: Model, template, floor: int | None = None):
    """jax-md's freshly allocated list moved onto the model's cell grid.
    The capacity is the scene's unless these positions crowd a cell beyond
    it (a packing's first random placement, a grain squeezed past its
    neighbours), where jax-md's own estimate from them is kept; at least
    ``floor``."""
    grid = model.cells
    if grid is None or template.cell_list_fn is None:
        return template
    capacity = max(grid.capacity, int(template.cell_list_capacity), int(floor or 0))
    return dataclasses.replace(template, cell_list_fn=grid.fns, cell_list_capacity=capacity)


def cell_slots(nbrs) -> int | None:
    """The slots per cell ``nbrs`` was built with (None: all pairs)."""
    return getattr(getattr(nbrs, "inner", nbrs), "cell_list_capacity", None)


def allocate_lanes(model: Model, positions, capacity: int, diams, dposs) -> list:
    """One list per lane (:func:`allocate_neighbors`; ``dposs`` entries may
    be None), all with the same static structure so that they stack: where
    a lane's positions crowd a cell past the scene's slots, every lane is
    listed with that lane's."""
    def each(floor=None):
        return [allocate_neighbors(model, p, capacity, d, x, cell_capacity=floor)
                for p, d, x in zip(positions, diams, dposs)]
    lists = each()
    slots = {cell_slots(nb) for nb in lists}
    if len(slots) > 1:
        lists = each(max(slots))
    return lists


def allocate_neighbors(model: Model, pos: jax.Array, capacity: int, diam=None, dpos=None,
                       cell_capacity: int | None = None):
    """A neighbour list for ``pos`` [N, 2] with exactly ``capacity`` slots
    (static, so every lane of a batch shares it): per grain, ``idx``
    [N, capacity], for the dense list; in all, ``idx`` [2, capacity], for
    the half list. The pruned half list (:class:`PrunedNeighbors`) needs the
    diameters ``diam`` [N]; its pairs have :func:`pruned_slots` slots. With
    the digger's position ``dpos`` [2] it also lists the digger's candidate
    grains (:func:`digger_slots` slots), and its updates then need the
    digger's position too; without, its candidates are every grain.
    ``cell_capacity``: the fewest slots per cell of a cell-list build
    (:class:`CellGrid`; the scene's by default)."""
    cells = model.to_cells(pos)
    with warnings.catch_warnings():
        # jax-md 0.2.29 scatters int64 into int32 while pruning under x64
        warnings.filterwarnings("ignore", "scatter inputs have incompatible types", FutureWarning)
        template = _on_grid(model, model.neighbor_fn.allocate(cells), cell_capacity)
    n = pos.shape[0]
    if model.half:
        capacity = min(int(capacity), n * (n - 1) // 2)  # jax-md's limit: every pair
        shape = (2, capacity)
    else:
        capacity = min(int(capacity), n)  # jax-md never gives a grain more than N slots
        shape = (n, capacity)
    template = dataclasses.replace(template, max_occupancy=capacity,
                                   idx=jnp.full(shape, n, template.idx.dtype))
    if model.pruned:
        if diam is None:
            raise ValueError("allocate_neighbors: the pruned half list needs the diameters")
        slots = pruned_slots(model, capacity)
        k = n if dpos is None else digger_slots(model, capacity, n)
        template = PrunedNeighbors(template, jnp.full((2, slots), n, template.idx.dtype),
                                   jnp.asarray(diam, pos.dtype), jnp.asarray(False),
                                   jnp.arange(n, dtype=jnp.int32) if k == n
                                   else jnp.full((k,), n, jnp.int32),
                                   jnp.zeros(2, pos.dtype), jnp.asarray(False))
    return rebuild_neighbors(model, template, pos, dpos)


def all_pairs(model: Model, n: int) -> jax.Array:
    """Every pair of ``n`` grains, as the ``idx`` of a neighbour list in the
    model's format: dense ``[n, n-1]`` (every j != i for each i) or half
    ``[2, n(n-1)/2]`` (row 0 j, row 1 i, j < i). For small systems and
    tests, where a list radius is not worth its bookkeeping."""
    if model.half:
        i, j = np.tril_indices(n, -1)
        return jnp.asarray(np.stack([j, i]), jnp.int32)
    others = (np.arange(n)[:, None] + 1 + np.arange(max(n - 1, 0))[None, :]) % max(n, 1)
    return jnp.asarray(np.sort(others, axis=1), jnp.int32)


def grow_capacity(capacity: int) -> int:
    """The capacity an overflowed neighbour list is re-allocated with: half
    as many slots again (the engine and :func:`jaxdig.relax.relax`)."""
    return int(capacity * 1.5) + 1


def rebuild_neighbors(model: Model, nbrs, pos: jax.Array, dpos=None):
    """Rebuild ``nbrs`` for ``pos`` unconditionally (keeps its capacity):
    the reference positions are moved by one skin, beyond jax-md's skin/2
    rebuild threshold. A pruned list that tracks the digger lists its
    candidates around ``dpos``."""
    cells = model.to_cells(pos)
    moved = cells.at[:, 0].add(jnp.asarray(model.skin, pos.dtype))
    if model.pruned:
        inner = model.neighbor_fn.update(cells, nbrs.inner.set(reference_position=moved))
        pairs, error = prune_pairs(model, inner.idx, pos, nbrs.diam, nbrs.pairs.shape[1])
        near, near_ref, near_error = _relist_near(model, nbrs, pos, dpos, None)
        return nbrs._replace(inner=inner, pairs=pairs, error=nbrs.error | error, near=near,
                             near_ref=near_ref,
                             near_error=near_error)
    return model.neighbor_fn.update(cells, nbrs.set(reference_position=moved))


def update_neighbors(model: Model, nbrs, pos: jax.Array, dpos=None):
    """jax-md's skin rule: rebuild only if a grain has moved skin/2 (the
    pruned list is pruned again where jax-md rebuilt, and lists the
    digger's candidates again there or where the digger, at ``dpos``, has
    moved more than one skin since they were listed)."""
    if model.pruned:
        inner = model.neighbor_fn.update(model.to_cells(pos), nbrs.inner)
        rebuilt = jnp.any(inner.reference_position != nbrs.inner.reference_position)
        pairs, error = jax.lax.cond(
            rebuilt, lambda: prune_pairs(model, inner.idx, pos, nbrs.diam, nbrs.pairs.shape[1]),
            lambda: (nbrs.pairs, nbrs.error))
        near, near_ref, near_error = _relist_near(
            model, nbrs, pos, dpos, rebuilt | _digger_moved(model, nbrs, dpos))
        return nbrs._replace(inner=inner, pairs=pairs, error=nbrs.error | error, near=near,
                             near_ref=near_ref,
                             near_error=near_error)
    return model.neighbor_fn.update(model.to_cells(pos), nbrs)


def sequenced_after(x: jax.Array, after: jax.Array) -> jax.Array:
    """``x`` unchanged, but computed after the scalar ``after``: ``x * (1 +
    0 * after)``, which is ``x`` bit for bit (sign and NaN included) for any
    finite ``after``; a NaN or infinite ``after`` gives NaN, which the
    relaxation's health check stops on. (XLA's CPU kernels flush subnormals
    to zero, in this product as in every other arithmetic they do.)

    Why: XLA's CPU runtime runs the thunks (kernels) of a loop body as a
    dataflow graph, and when more than 8 are ready at once it hands half of
    them to its thread pool, a context switch (~100 µs on the 2-core
    machine) on a ~50 µs step. Work that only needs the step's inputs is
    ready beside the force chain; ordering it after a scalar of that chain
    keeps the ready set small (benchmarks/archive/thunk_handoffs.py).
    """
    return x * (1.0 + 0.0 * after).astype(x.dtype)


def needs_rebuild(model: Model, nbrs, pos: jax.Array, after: jax.Array | None = None,
                  dpos: jax.Array | None = None) -> jax.Array:
    """True where a grain has moved more than skin/2 since the last build,
    or (a pruned list that tracks the digger) the digger, at ``dpos``, has
    moved more than one skin since its candidates were listed.

    ``after``: a scalar from the end of the step (the engine passes the
    potential energy); the squared displacements are ordered after it
    (:func:`sequenced_after`) so that the check runs after the step's force
    evaluation instead of beside it. The values are unchanged for a finite
    ``after``; a NaN makes the check False, and the health check stops the
    loop. XLA's CPU runtime
    runs the thunks of a loop body as a dataflow graph and hands ready
    thunks to its thread pool when several are ready at once; the check,
    which needs only the new positions, was ready beside the force chain
    and cost a thread hand-off per step (0.6-0.74 context switches per
    step, ~30-45 µs of a ~45 µs step on the 2-core machine; with ``after``:
    0.01 in the damped phases, and the engine's damped Verlet 1.6x faster on
    one core; ``benchmarks/archive/thunk_handoffs.py``). The hybrid's creep and FIRE
    loops also needed ``forces`` to order its per-grain terms after the pair
    terms (:func:`sequenced_after`; benchmarks/archive/thunk_handoffs.py).
    """
    dr = jax.vmap(model.displacement)(model.to_cells(pos), nbrs.reference_position)
    # components added explicitly: a sum over the axis of 2 is a kernel of its own on CPU
    d2 = dr[:, 0] ** 2 + dr[:, 1] ** 2
    if after is not None:
        d2 = sequenced_after(d2, after)
    return jnp.any(d2 > (0.5 * model.skin) ** 2) | _digger_moved(model, nbrs, dpos)


def overflowed(nbrs) -> jax.Array:
    """True if the neighbour list ran out of slots (jax-md's error bits)."""
    return jnp.asarray(nbrs.did_buffer_overflow) != 0
