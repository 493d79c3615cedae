"""Bidisperse packings: random placement, quasi-static growth, thinning (docs/model.md §2).

:func:`make_packings` prepares the initial grain configuration of every
realisation of a scene, following docs/model.md §2:

1. **Placement.** ``N_base`` grain centres are drawn uniformly at random in the
   container, each at least its final radius away from the walls (walled
   scenes) and from the digger disk (centre ``scene.digger_start``, radius
   ``D_d/2``, the recess ignored). Periodic scenes draw in ``[0, L) x [0, W)``.
   The grains are listed small first (``round(small_fraction * N_base)`` of
   diameter 1), then large (diameter ``size_ratio``); the centres are
   independent draws, so the order carries no spatial information.
2. **Growth.** Every diameter is scaled by a common factor ``s`` that grows in
   ``grains.growth_steps`` stages from ``phi(s) = grains.phi_start`` to
   ``s = 1``, linearly in ``phi`` (one stage: ``s = 1`` at once). After each growth step the elastic energy
   (docs/model.md §3: grain-grain and grain-digger ``eps/2 (1 - r/d)^2``, walls
   ``eps/2 (1 - 2h/d)^2``) is minimised with the digger held fixed, by
   ``grains.minimizer``: L-BFGS (default) or FIRE. These three are scene
   fields, since they decide what the packing is. An
   intermediate stage ends when the largest force is below
   ``stage_force_tol``, the last one when it is below ``final_force_tol``;
   below jamming that is a state with (numerically) no overlap at all.
   Every stage has a step cap, so a target near or above jamming still
   returns, its residual overlaps reported in ``max_overlap`` (``converged``
   is False where a cap ended the last stage; a jammed state that meets the
   force tolerance with overlaps left is converged, its overlaps reported).
3. **Thinning** (``grains.thin_fraction > 0``, the paper's 0.686 and 0.610
   scenes). The growth makes a base packing at ``phi / (1 - thin_fraction)``
   (``scene.n_base_grains`` grains), then ``N_base - scene.n_grains`` grains
   are removed at random, which creates no overlap and keeps the structure of
   the dense packing. How many of them are small is the same for every
   realisation: of the splits within 3 of the proportional one, the one that
   brings ``phi_2D`` closest to ``grains.phi`` (the proportional split when the
   scene fixes ``grains.count``). Which grains go is random.

The area fraction is docs/model.md §2's ``phi_2D = sum_i pi d_i^2 / 4 / (L_c W_c - pi D_d^2/4)``.
With fixed diameters it moves in steps of one grain's area, so the achieved
``phi`` is the one of ``N`` grains closest to the target, not the target
itself (``paper-0.610``: 0.6112 for a target of 0.610).

Randomness: realisation ``i`` uses the key
``fold_in(fold_in(PRNGKey(seed), 1), i)`` (stream 1 of the seed; the engine uses
others), so its packing depends on ``(seed, i)`` only, never on which other
realisations are made in the same call. The realisations run one after
another through one compiled one-realisation program, whatever their number
(by default; in one batched ``vmap`` call on request: :class:`PackingOptions`);
the neighbour list's capacity comes from the scene alone, and an overflow
redoes the call with a larger one.
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax_md import minimize, space

from jaxdig import _backend
from jaxdig.physics.compose import make_model, make_space, params_from_scene
from jaxdig.physics.neighbors import (all_pairs, allocate_neighbors, needs_rebuild,
                                      rebuild_neighbors, update_neighbors)
from jaxdig.physics.terms import Bodies
from jaxdig.scene import Contact, Digger, Grains, Numerics, Scene

__all__ = ["Packings", "PackingOptions", "make_packings", "packing_key", "packing_capacity",
           "growth_scene", "compiled_growth",
           "thinning_split", "phi_2d", "PACKING_STREAM"]

#: The random stream of the seed that packings draw from.
PACKING_STREAM = 1
STRATEGIES = ("map", "vmap")
NEIGHBORS = ("list", "all-pairs")


@dataclass(frozen=True)
class PackingOptions:
    """How packings are computed (not what they are: the growth's stages
    and minimiser are the scene's, ``grains.growth_steps``, ``phi_start``
    and ``minimizer``). Changing any field recompiles.

    Attributes:
      strategy: how realisations share the compiled call: ``"map"`` (one after
        the other, one compiled program for any count; each stops when it is
        done, and a realisation is bit for bit the same whatever else is in
        the call) or ``"vmap"``
        (in lock-step, every lane runs as many steps as the slowest; the
        batched arithmetic can differ from a lone run in the last bits, and
        the minimisation amplifies that into a different packing).
      neighbors: ``"list"`` (the scene's dense jax-md neighbour list, rebuilt
        by the skin rule) or ``"all-pairs"``.
      stage_force_tol: an intermediate stage ends when every grain's force
        (``|grad E|``, eps/d_s) is below this.
      final_force_tol: the same for the last stage; below jamming the energy
        reaches exactly zero before this.
      max_stage_steps: iteration cap of an intermediate stage.
      max_final_steps: iteration cap of the last stage.
      dt_max: FIRE's largest time step.
      capacity: neighbour slots per grain; 0 chooses from the scene
        (:func:`packing_capacity`). It grows by half on an overflow.
    """
    strategy: str = "map"
    neighbors: str = "list"
    stage_force_tol: float = 1e-2
    final_force_tol: float = 1e-12
    max_stage_steps: int = 2_000
    max_final_steps: int = 50_000
    dt_max: float = 0.4
    capacity: int = 0

    def __post_init__(self):
        for name, allowed in (("strategy", STRATEGIES),
                              ("neighbors", NEIGHBORS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} = {getattr(self, name)!r}: must be one of "
                                 f"{', '.join(allowed)}")
        def number(name, lo, *, integer=False, lo_open=False, hi=None):
            value = getattr(self, name)
            ok_type = (isinstance(value, numbers.Integral) if integer
                       else isinstance(value, numbers.Real)) and not isinstance(value, bool)
            kind = "an integer" if integer else "a finite number"
            bad = not ok_type or not math.isfinite(value) or (value <= lo if lo_open else value < lo) \
                or (hi is not None and value >= hi)
            if bad:
                where = f"{'>' if lo_open else '>='} {lo:g}" + ("" if hi is None else f" and < {hi:g}")
                raise ValueError(f"{name} = {value!r}: must be {kind} {where}")

        number("stage_force_tol", 0.0, lo_open=True)
        number("final_force_tol", 0.0, lo_open=True)
        number("max_stage_steps", 1, integer=True)
        number("max_final_steps", 1, integer=True)
        number("dt_max", 0.0, lo_open=True)
        number("capacity", 0, integer=True)


class Packings(NamedTuple):
    """Prepared packings, one row per realisation (numpy arrays, d_s units).

    Attributes:
      positions: grain centres [n, N, 2] (wrapped into the box if periodic).
      diameters: grain diameters [n, N]; small grains first.
      digger_position: the digger centre [n, 2] (``scene.digger_start``);
        with several diggers (docs/model.md §5.4) every centre [n, K, 2].
      phi: achieved ``phi_2D`` [n] (docs/model.md §2, digger area excluded).
      max_overlap: largest overlap [n] over grain-grain (``d_ij - r_ij``),
        grain-digger (``D_d/2 + d_i/2 - r``, the full disk) and grain-wall
        (``d_i/2 - h``) contacts; 0 if none.
      indices: realisation indices [n].
      converged: [n] True where the last stage met ``final_force_tol``.
      steps: minimiser iterations [n], all stages together.
      stage_steps: iterations of each growth stage [n, grains.growth_steps].
      base_positions: the packing before thinning [n, N_base, 2], or None.
      base_diameters: its diameters [n, N_base], or None.
      base_phi: its ``phi_2D`` [n], or None.
      kept: indices into the base packing of the grains kept [n, N], or None.
    """
    positions: np.ndarray
    diameters: np.ndarray
    digger_position: np.ndarray
    phi: np.ndarray
    max_overlap: np.ndarray
    indices: np.ndarray
    converged: np.ndarray
    steps: np.ndarray
    stage_steps: np.ndarray
    base_positions: np.ndarray | None = None
    base_diameters: np.ndarray | None = None
    base_phi: np.ndarray | None = None
    kept: np.ndarray | None = None

    @classmethod
    def from_arrays(cls, positions, diameters, digger_position, scene: Scene | None = None,
                    indices=None) -> "Packings":
        """Wrap given configurations ([n, N, 2], [n, N], [n, 2]; with a scene
        of several diggers [n, K, 2], docs/model.md §5.4) as packings
        (hand-made or external starting states); phi is computed when a
        scene is given, otherwise NaN; so is the largest overlap (grain
        pairs, the full digger disk, the walls), otherwise NaN. A wrong
        shape or a non-finite value is one ArgumentError naming the array."""
        from jaxdig.errors import ArgumentError, checked_array

        positions = checked_array("positions", positions, (None, None, 2), "[n, N, 2]")
        n, grains = positions.shape[:2]
        diameters = checked_array("diameters", diameters, (n, grains),
                                  f"[n, N] = [{n}, {grains}], as positions")
        k = scene.n_diggers if scene is not None else 1
        if k == 1:
            digger_position = checked_array("digger_position", digger_position, (n, 2),
                                            f"[n, 2] = [{n}, 2], as positions")
        else:   # several diggers (docs/model.md §5.4): every centre
            digger_position = checked_array("digger_position", digger_position, (n, k, 2),
                                            f"[n, K, 2] = [{n}, {k}, 2], as positions and "
                                            f"the scene's diggers")
        if indices is not None:
            indices = np.asarray(indices)
            if indices.shape != (n,) or (n and not np.issubdtype(indices.dtype, np.integer)):
                raise ArgumentError(f"indices: must be {n} integers, one per configuration")
        phi = phi_2d(scene, diameters) if scene is not None else np.full(n, np.nan)
        overlap = (np.array([_overlap_np(scene, x, d, X) for x, d, X in
                             zip(positions, diameters, digger_position)])
                   if scene is not None else np.full(n, np.nan))
        return cls(positions=positions, diameters=diameters,
                   digger_position=digger_position, phi=phi,
                   max_overlap=overlap,
                   indices=np.arange(n) if indices is None else np.asarray(indices),
                   converged=np.ones(n, bool), steps=np.zeros(n, np.int64),
                   stage_steps=np.zeros((n, 0), np.int64))


def _overlap_np(scene: Scene, pos, diam, dpos) -> float:
    """The largest overlap of one configuration (numpy; 0 if none)."""
    box = np.asarray(scene.box, np.float64)
    dr = pos[:, None, :] - pos[None, :, :]
    if scene.periodic:
        dr -= box * np.round(dr / box)
    pair = 0.5 * (diam[:, None] + diam[None, :]) - np.linalg.norm(dr, axis=-1)
    np.fill_diagonal(pair, -np.inf)
    worst = np.max(pair, initial=-np.inf)
    for centre in np.reshape(dpos, (-1, 2)):   # one digger, or several (§5.4)
        dd = pos - centre
        if scene.periodic:
            dd -= box * np.round(dd / box)
        worst = max(worst, np.max(scene.digger.diameter / 2 + 0.5 * diam
                                  - np.linalg.norm(dd, axis=-1)))
    if not scene.periodic:
        half = 0.5 * diam[:, None]
        worst = max(worst, np.max(np.maximum(half - pos, half - (box - pos))))
    return float(max(worst, 0.0))


def packing_key(seed: int, index) -> jax.Array:
    """The key of realisation ``index``'s packing: stream 1 of ``seed``."""
    base = jax.random.fold_in(jax.random.PRNGKey(seed), PACKING_STREAM)
    return jax.random.fold_in(base, index)


def phi_2d(scene: Scene, diameters) -> np.ndarray:
    """docs/model.md §2's area fraction of each row of ``diameters`` [..., N]."""
    d = np.asarray(diameters, np.float64)
    return np.sum(np.pi * d ** 2 / 4, axis=-1) / scene.free_area


def thinning_split(scene: Scene) -> tuple[int, int]:
    """How many (small, large) grains thinning removes: :meth:`Scene.thinning_split`."""
    return scene.thinning_split()


def _n_small_base(scene: Scene) -> int:
    return int(round(scene.grains.small_fraction * scene.n_base_grains))


def _base_diameters(scene: Scene) -> np.ndarray:
    n_base, n_small = scene.n_base_grains, _n_small_base(scene)
    return np.where(np.arange(n_base) < n_small, 1.0, scene.grains.size_ratio)


# --------------------------------------------------------------------------
# minimisers: start(pos, diam, nbr_idx) -> state; step(state, diam, nbr_idx)
# -> (state, pos, force); restart(state) -> state (a new growth stage)
# --------------------------------------------------------------------------

def _fire(energy, opts: PackingOptions):
    dt_start = 0.25 * opts.dt_max
    alpha_start = 0.1
    init, apply = minimize.fire_descent(energy, space.free()[1], dt_start=dt_start,
                                        dt_max=opts.dt_max, alpha_start=alpha_start)

    def start(pos, diam, nbr_idx):
        return init(pos, diam=diam, nbr_idx=nbr_idx)

    def step(state, diam, nbr_idx):
        state = apply(state, diam=diam, nbr_idx=nbr_idx)
        return state, state.position, state.force

    def restart(state):
        # The stored force is the previous stage's; the new stage starts from
        # rest, so that force only nudges the first step, then fresh ones act.
        return state.set(momentum=jnp.zeros_like(state.momentum),
                         dt=jnp.full_like(state.dt, dt_start),
                         alpha=jnp.full_like(state.alpha, alpha_start),
                         n_pos=jnp.zeros_like(state.n_pos))

    return start, step, restart


def _lbfgs(energy, opts: PackingOptions):
    opt = optax.lbfgs()

    def start(pos, diam, nbr_idx):
        return pos, opt.init(pos)

    def step(state, diam, nbr_idx):
        x, s = state
        fn = lambda y: energy(y, diam=diam, nbr_idx=nbr_idx)
        value, grad = optax.value_and_grad_from_state(fn)(x, state=s)
        updates, s = opt.update(grad, s, x, value=value, grad=grad, value_fn=fn)
        x = optax.apply_updates(x, updates)
        return (x, s), x, -optax.tree_utils.tree_get(s, "grad")

    def restart(state):
        x, _ = state
        return x, opt.init(x)

    return start, step, restart


# --------------------------------------------------------------------------
# the compiled preparation
# --------------------------------------------------------------------------

def growth_scene(scene: Scene) -> Scene:
    """The scene of the base packing, with everything the growth does not
    read set to defaults: scenes that share a base packing (``paper-0.762``,
    ``-0.686``, ``-0.610``) share one compiled growth. Its energy has the
    elastic terms only, with a full digger disk (a recess would let grains
    settle in it). It computes in float64 whatever the scene's dtype: a
    preparation is a one-off, and float32 cannot resolve the zero-overlap
    state (its force floor of ~1e-5 leaves overlaps of ~1e-3 d_s at the soft
    grain-digger contact)."""
    g, c, nu = scene.grains, scene.container, scene.numerics
    return Scene(
        name="packing", container=c,
        grains=Grains(size_ratio=g.size_ratio, small_fraction=g.small_fraction,
                      count=scene.n_base_grains, growth_steps=g.growth_steps,
                      phi_start=g.phi_start, minimizer=g.minimizer),
        digger=Digger(diameter=scene.digger.diameter, recess=0.0, start=scene.digger_start,
                      others=scene.digger.others),
        contact=Contact(eps=scene.contact.eps, b_n=0.0, b_t=0.0, mu=0.0),
        # the dense list: the growth's packings do not depend on the engine's
        # neighbour format (packing_capacity counts slots per grain)
        numerics=Numerics(dtype="float64", skin=nu.skin, capacity=nu.capacity,
                          neighbor_format="dense"))


def packing_capacity(scene: Scene) -> int:
    """Neighbour slots per grain for the growth, from the scene alone.

    The list holds pairs closer than ``size_ratio + skin``. The random start
    is a Poisson cloud of centres (mean count ``mu`` in that disk), so the
    capacity is ``mu + 7 sqrt(mu)``; at least the count of a hexagonal patch
    of small grains, the densest end state.
    """
    r_list = max(1.0, scene.grains.size_ratio) + scene.numerics.skin
    area = math.pi * r_list ** 2
    mu = scene.n_base_grains / scene.free_area * area
    hexagonal = 2 / math.sqrt(3) * area + 4
    return int(math.ceil(max(mu + 7 * math.sqrt(mu), hexagonal)))


def _overlap_fn(scene: Scene):
    """``(pos [N, 2], diam [N]) -> the largest overlap``, over all pairs, the
    full digger disk and (with walls) the container walls; 0 if none."""
    dtype = jnp.float64
    displacement = make_space(scene)[0]
    box = jnp.asarray(scene.box, dtype)
    dpos = jnp.asarray(scene.digger_start, dtype)
    radius = scene.digger.diameter / 2
    pair_disp = jax.vmap(jax.vmap(displacement, (None, 0)), (0, None))
    others = [jnp.asarray(x, dtype) for x in scene.digger_starts[1:]]
    digger_disp = jax.vmap(displacement, (0, None))

    def max_overlap(pos, diam):
        dr = pair_disp(pos, pos)
        pair = 0.5 * (diam[:, None] + diam[None, :]) - jnp.sqrt(jnp.sum(dr * dr, axis=-1))
        worst = jnp.max(jnp.where(jnp.eye(pos.shape[0], dtype=bool), -jnp.inf, pair))
        dd = digger_disp(pos, dpos)
        worst = jnp.maximum(worst, jnp.max(radius + 0.5 * diam - jnp.sqrt(jnp.sum(dd * dd, -1))))
        for other in others:   # several diggers (docs/model.md §5.4)
            dd = digger_disp(pos, other)
            worst = jnp.maximum(worst, jnp.max(radius + 0.5 * diam
                                               - jnp.sqrt(jnp.sum(dd * dd, -1))))
        if not scene.periodic:
            half = 0.5 * diam[:, None]
            worst = jnp.maximum(worst, jnp.max(jnp.maximum(half - pos, half - (box - pos))))
        return jnp.maximum(worst, 0.0)

    return max_overlap


@functools.lru_cache(maxsize=16)
def compiled_growth(gscene: Scene, opts: PackingOptions, capacity: int):
    """``keys [n] -> dict of [n, ...] arrays``: placement and growth of the
    base packing of each key, jitted (for ``map``, the one-key program,
    called for each key in turn)."""
    dtype = _backend.real_dtype(gscene)
    model = make_model(gscene)
    params = params_from_scene(gscene, dtype)
    displacement = model.displacement
    box = jnp.asarray(gscene.box, dtype)
    dpos = jnp.asarray(gscene.digger_start, dtype)
    radius = gscene.digger.diameter / 2
    periodic = gscene.periodic
    # several diggers (docs/model.md §5.4): the growth holds them all
    several = gscene.n_diggers > 1
    centres = jnp.asarray(gscene.digger_starts, dtype)

    d_final_np = _base_diameters(gscene)
    n_base = d_final_np.shape[0]
    d_final = jnp.asarray(d_final_np, dtype)
    phi_base = float(phi_2d(gscene, d_final_np))
    growth = gscene.grains
    n_stages = growth.growth_steps
    # evenly spaced in phi, the first at phi_start and the last at the
    # targets (one stage: the targets at once)
    first = min(growth.phi_start, phi_base) / phi_base if n_stages > 1 else 1.0
    scales = np.sqrt(np.linspace(first, 1.0, n_stages))
    scales = jnp.asarray(scales, dtype)
    zeros = jnp.zeros((n_base, 2), dtype)
    dzero = jnp.zeros(2, dtype)
    if several:
        dpos, dzero = centres, jnp.zeros_like(centres)

    def energy(pos, diam, nbr_idx):
        return model.forces(Bodies(pos, zeros, diam, dpos, dzero), nbr_idx, params).energy

    fire = growth.minimizer == "fire"
    start, step, restart = (_fire if fire else _lbfgs)(energy, opts)

    def place(key):
        """Uniform centres, each its final radius clear of the digger disk
        (and of the walls), by rejection."""
        half = 0.5 * d_final[:, None] * jnp.ones(2, dtype)
        lo = jnp.zeros_like(half) if periodic else half
        hi = box - lo

        def one(k, lo_i, hi_i, d_i):
            def draw(attempt):
                u = jax.random.uniform(jax.random.fold_in(k, attempt), (2,), dtype)
                return lo_i + (hi_i - lo_i) * u

            def inside_digger(p):
                if several:
                    near = jax.vmap(lambda c: space.distance(displacement(p, c)))(centres)
                    return jnp.any(near < radius + 0.5 * d_i)
                return space.distance(displacement(p, dpos)) < radius + 0.5 * d_i

            def body(c):
                attempt, _ = c
                return attempt + 1, draw(attempt + 1)

            return jax.lax.while_loop(
                lambda c: inside_digger(c[1]) & (c[0] < 10_000), body, (0, draw(0)))[1]

        return jax.vmap(one)(jax.random.split(key, n_base), lo, hi, d_final)

    if opts.neighbors == "list":
        # The template fixes the capacity and, for big scenes, the cell-list
        # size, from a placement that depends on the scene alone.
        template = allocate_neighbors(model, jax.jit(place)(jax.random.PRNGKey(0)), capacity)
        build = lambda pos: rebuild_neighbors(model, template, pos)
        update = lambda nbrs, pos: update_neighbors(model, nbrs, pos)
        # a force from a list that the step has outgrown may miss contacts
        valid = lambda nbrs, pos: ~needs_rebuild(model, nbrs, pos)
        indices = lambda nbrs: nbrs.idx
        overflow = lambda nbrs: jnp.asarray(nbrs.did_buffer_overflow, bool)
    else:
        every_pair = all_pairs(model, n_base)
        build = lambda pos: ()
        update = lambda nbrs, pos: ()
        valid = lambda nbrs, pos: jnp.bool_(True)
        indices = lambda nbrs: every_pair
        overflow = lambda nbrs: jnp.bool_(False)

    def grow(pos0):
        """All growth stages in one loop: minimise, and on convergence (or at
        the stage's step cap) scale the diameters up and start afresh."""
        def body(c):
            state, nbrs, stage, n_stage, stage_steps, _, _ = c
            state, pos, force = step(state, d_final * scales[stage], indices(nbrs))
            fmax = jnp.sqrt(jnp.max(jnp.sum(force * force, axis=-1)))
            last = stage == n_stages - 1
            ok = (fmax <= jnp.where(last, opts.final_force_tol, opts.stage_force_tol)) & valid(nbrs, pos)
            nbrs = update(nbrs, pos)
            cap = jnp.where(last, opts.max_final_steps, opts.max_stage_steps)
            stage_end = ok | (n_stage + 1 >= cap)
            advance = stage_end & ~last
            state = jax.tree.map(lambda a, b: jnp.where(advance, a, b), restart(state), state)
            stage_steps = stage_steps.at[stage].add(1)
            done = (stage_end & last) | overflow(nbrs)
            return (state, nbrs, stage + advance, jnp.where(advance, 0, n_stage + 1),
                    stage_steps, done, ok & last)

        nbrs = build(pos0)
        c0 = (start(pos0, d_final * scales[0], indices(nbrs)), nbrs, jnp.int32(0),
              jnp.int32(0), jnp.zeros(n_stages, jnp.int32), jnp.bool_(False), jnp.bool_(False))
        state, nbrs, _, _, stage_steps, _, converged = jax.lax.while_loop(
            lambda c: ~c[5], body, c0)
        pos = state.position if fire else state[0]
        return pos, stage_steps, converged, overflow(nbrs)

    max_overlap = _overlap_fn(gscene)

    def one(key):
        pos, stage_steps, converged, overflowed = grow(place(jax.random.fold_in(key, 0)))
        if periodic:
            pos = jnp.mod(pos, box)
        return {"positions": pos, "stage_steps": stage_steps, "converged": converged,
                "overflow": overflowed, "max_overlap": max_overlap(pos, d_final)}

    if opts.strategy == "map":
        # The host hands each key in turn to one jitted one-key program, as
        # lax.map would: the same per-realisation arithmetic, but compiled
        # once for any number of realisations (a lax.map over the keys
        # compiles again for every count, ~8 s for tiny on the project's
        # machine), at one dispatch per realisation. The results are stacked
        # on the host (make_packings fetches them anyway): an eager jnp.stack
        # would compile again for every count.
        grow_one = jax.jit(one)

        def one_at_a_time(keys):
            out = jax.device_get([grow_one(k) for k in keys])
            return jax.tree_util.tree_map(lambda *xs: np.stack(xs), *out)

        one_at_a_time._cache_size = grow_one._cache_size  # (tests: compiles)
        return one_at_a_time
    return jax.jit(jax.vmap(one))


@functools.lru_cache(maxsize=16)
def _thinner(scene: Scene):
    """``(keys [n], base positions [n, N_base, 2]) -> dict``: the random
    removal of thinning (same split for every key), jitted."""
    dtype = jnp.float64
    n_base, n_small = scene.n_base_grains, _n_small_base(scene)
    remove_small, remove_large = thinning_split(scene)
    d_base = jnp.asarray(_base_diameters(scene), dtype)
    max_overlap = _overlap_fn(scene)

    def one(key, base):
        ks, kl = jax.random.split(jax.random.fold_in(key, 1))
        small = jax.random.permutation(ks, n_small)[remove_small:]
        large = n_small + jax.random.permutation(kl, n_base - n_small)[remove_large:]
        kept = jnp.concatenate([jnp.sort(small), jnp.sort(large)])
        pos = base[kept]
        return {"kept": kept, "positions": pos, "max_overlap": max_overlap(pos, d_base[kept])}

    return jax.jit(jax.vmap(one))


def make_packings(scene: Scene, n: int | None = None, seed: int = 0, *,
                  indices: Sequence[int] | None = None,
                  options: PackingOptions | None = None) -> Packings:
    """Prepare the initial packings of realisations of ``scene`` (docs/model.md §2).

    Args:
      scene: the scene (container, grains, digger start, boundary). Packings
        are computed in float64 whatever its dtype.
      n: make realisations ``0 .. n-1``.
      seed: the ensemble seed; realisation ``i`` uses stream 1 of it
        (:func:`packing_key`), so its packing depends on ``(seed, i)`` only.
      indices: realisation indices to make instead of ``range(n)``.
      options: numerics of the growth (:class:`PackingOptions`).

    Returns:
      :class:`Packings` with ``scene.n_grains`` grains per realisation; for a
      thinned scene also the base packing and the indices kept.

    Example:
      >>> from jaxdig.scene import preset
      >>> p = make_packings(preset("tiny"), 2, seed=0)
      >>> p.positions.shape, bool(p.max_overlap.max() < 1e-6)
      ((2, 77, 2), True)
    """
    if indices is None:
        if n is None:
            raise ValueError("make_packings: give n or indices")
        indices = range(int(n))
    idx = np.asarray(list(indices), dtype=np.int64).reshape(-1)
    if idx.size == 0:
        raise ValueError("make_packings: no realisations asked for")
    if np.any(idx < 0) or np.any(idx >= 2 ** 31):
        raise ValueError("make_packings: realisation indices must be in [0, 2^31)")
    options = options or PackingOptions()
    keys = jax.vmap(lambda i: packing_key(seed, i))(jnp.asarray(idx, jnp.uint32))

    gscene = growth_scene(scene)
    capacity = options.capacity or packing_capacity(gscene)
    for _ in range(6):
        grown = jax.device_get(compiled_growth(gscene, options, capacity)(keys))
        if not np.any(grown["overflow"]):
            break
        capacity = int(math.ceil(1.5 * capacity))
    else:
        raise RuntimeError(f"make_packings: the neighbour list still overflows with "
                           f"{capacity} slots per grain")

    n_real = idx.size
    stuck = idx[~np.asarray(grown["converged"])]
    if stuck.size:
        import warnings
        warnings.warn(
            f"make_packings: realisation(s) {', '.join(map(str, stuck[:8]))}"
            f"{' ...' if stuck.size > 8 else ''} did not reach final_force_tol = "
            f"{options.final_force_tol:g} within max_final_steps = {options.max_final_steps} "
            f"(largest overlap {np.asarray(grown['max_overlap']).max():.2g} d_s; at "
            f"grains.phi = {scene.grains.phi:g} the packing may be beyond jamming, ~0.84 for "
            f"these disks); Packings.converged says which", RuntimeWarning, stacklevel=2)
    diam_base = np.broadcast_to(_base_diameters(scene), (n_real, scene.n_base_grains)).copy()
    stage_steps = np.asarray(grown["stage_steps"])
    result = dict(
        positions=np.asarray(grown["positions"]), diameters=diam_base,
        digger_position=(np.tile(np.asarray(scene.digger_start, np.float64), (n_real, 1))
                         if scene.n_diggers == 1 else
                         np.tile(np.asarray(scene.digger_starts, np.float64), (n_real, 1, 1))),
        phi=phi_2d(scene, diam_base), max_overlap=np.asarray(grown["max_overlap"]),
        indices=idx, converged=np.asarray(grown["converged"]),
        steps=stage_steps.sum(axis=1), stage_steps=stage_steps,
    )
    if scene.grains.thin_fraction > 0:
        thinned = jax.device_get(_thinner(scene)(keys, grown["positions"]))
        kept = np.asarray(thinned["kept"])
        diam = np.take_along_axis(diam_base, kept, axis=1)
        result.update(
            base_positions=result["positions"], base_diameters=diam_base,
            base_phi=result["phi"], kept=kept, positions=np.asarray(thinned["positions"]),
            diameters=diam, phi=phi_2d(scene, diam),
            max_overlap=np.asarray(thinned["max_overlap"]))
    return Packings(**result)
