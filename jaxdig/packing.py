"""Bidisperse packings: random placement, quasi-static growth, thinning (SPEC 2).

:func:`make_packings` prepares the initial grain configuration of every
realisation of a scene, following SPEC section 2:

1. **Placement.** ``N_base`` grain centres are drawn uniformly at random in the
   container, each at least its final radius away from the walls (walled
   scenes) and from the digger disk (centre ``scene.digger_start``, radius
   ``D_d/2``, the recess ignored). Periodic scenes draw in ``[0, L) x [0, W)``.
   The grains are listed small first (``round(small_fraction * N_base)`` of
   diameter 1), then large (diameter ``size_ratio``); the centres are
   independent draws, so the order carries no spatial information.
2. **Growth.** Every diameter is scaled by a common factor ``s`` that grows in
   ``growth_steps`` stages from ``phi(s) = phi_start`` to ``s = 1``, linearly in
   ``phi``. After each growth step the elastic energy (SPEC 3: grain-grain and
   grain-digger ``eps/2 (1 - r/d)^2``, walls ``eps/2 (1 - 2h/d)^2``) is
   minimised with the digger held fixed, by FIRE (default) or L-BFGS. An
   intermediate stage ends when the largest force is below
   ``stage_force_tol``, the last one when it is below ``final_force_tol``;
   below jamming that is a state with (numerically) no overlap at all.
   Every stage has a step cap, so a target near or above jamming still
   returns, with its residual overlaps reported in ``max_overlap`` and
   ``converged`` False.
3. **Thinning** (``grains.thin_fraction > 0``, the paper's 0.686 and 0.610
   scenes). The growth makes a base packing at ``phi / (1 - thin_fraction)``
   (``scene.n_base_grains`` grains), then ``N_base - scene.n_grains`` grains
   are removed at random, which creates no overlap and keeps the structure of
   the dense packing. How many of them are small is the same for every
   realisation: of the splits within 3 of the proportional one, the one that
   brings ``phi_2D`` closest to ``grains.phi`` (the proportional split when the
   scene fixes ``grains.count``). Which grains go is random.

The area fraction is SPEC 2's ``phi_2D = sum_i pi d_i^2 / 4 / (L_c W_c - pi D_d^2/4)``.
With fixed diameters it moves in steps of one grain's area, so the achieved
``phi`` is the one of ``N`` grains closest to the target, not the target
itself (``paper-0.610``: 0.6112 for a target of 0.610).

Randomness: realisation ``i`` uses the key
``fold_in(fold_in(PRNGKey(seed), 1), i)`` (stream 1 of the seed; the engine uses
others), so its packing depends on ``(seed, i)`` only, never on which other
realisations are made in the same call. All realisations are made in one
compiled, vmapped call.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import minimize, space

from jaxdig import _backend
from jaxdig.physics.compose import make_model, params_from_scene
from jaxdig.physics.terms import Bodies
from jaxdig.scene import Scene

__all__ = ["Packings", "PackingOptions", "make_packings", "packing_key", "thinning_split",
           "PACKING_STREAM"]

#: The random stream of the seed that packings draw from.
PACKING_STREAM = 1
METHODS = ("fire", "lbfgs")


@dataclass(frozen=True)
class PackingOptions:
    """How packings are computed (not what they are). Changing any field
    recompiles.

    Attributes:
      method: ``"fire"`` (jax-md's FIRE) or ``"lbfgs"`` (optax L-BFGS with a
        zoom line search).
      growth_steps: growth stages from ``phi_start`` to the final diameters.
      phi_start: area fraction of the first stage (capped at the final one).
      stage_force_tol: an intermediate stage ends when every grain's force
        (``|grad E|``, eps/d_s) is below this.
      final_force_tol: the same for the last stage; below jamming the energy
        reaches exactly zero before this.
      max_stage_steps: iterations cap of an intermediate stage.
      max_final_steps: iterations cap of the last stage.
      dt_max: FIRE's largest time step (grains have unit mass here).
    """
    method: str = "fire"
    growth_steps: int = 10
    phi_start: float = 0.3
    stage_force_tol: float = 1e-3
    final_force_tol: float = 1e-12
    max_stage_steps: int = 2_000
    max_final_steps: int = 50_000
    dt_max: float = 0.4

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"method = {self.method!r}: must be one of {', '.join(METHODS)}")
        if self.growth_steps < 1:
            raise ValueError(f"growth_steps = {self.growth_steps!r}: must be >= 1")
        if not 0 < self.phi_start < 1:
            raise ValueError(f"phi_start = {self.phi_start!r}: must be in (0, 1)")


class Packings(NamedTuple):
    """Prepared packings, one row per realisation (numpy arrays, d_s units).

    Attributes:
      positions: grain centres [n, N, 2] (wrapped into the box if periodic).
      diameters: grain diameters [n, N]; small grains first.
      digger_position: the digger centre [n, 2] (``scene.digger_start``).
      phi: achieved ``phi_2D`` [n] (SPEC 2, digger area excluded).
      max_overlap: largest overlap [n] over grain-grain (``d_ij - r_ij``),
        grain-digger (``D_d/2 + d_i/2 - r``, the full disk) and grain-wall
        (``d_i/2 - h``) contacts; 0 if none.
      indices: realisation indices [n].
      converged: [n] True where the last stage met ``final_force_tol``.
      steps: minimiser iterations [n], all stages together.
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
    base_positions: np.ndarray | None = None
    base_diameters: np.ndarray | None = None
    base_phi: np.ndarray | None = None
    kept: np.ndarray | None = None


def packing_key(seed: int, index) -> jax.Array:
    """The key of realisation ``index``'s packing: stream 1 of ``seed``."""
    base = jax.random.fold_in(jax.random.PRNGKey(seed), PACKING_STREAM)
    return jax.random.fold_in(base, index)


def phi_2d(scene: Scene, diameters) -> np.ndarray:
    """SPEC 2's area fraction of each row of ``diameters`` [..., N]."""
    d = np.asarray(diameters, np.float64)
    return np.sum(np.pi * d ** 2 / 4, axis=-1) / scene.free_area


def thinning_split(scene: Scene) -> tuple[int, int]:
    """How many (small, large) grains thinning removes from the base packing.

    The total is ``N_base - scene.n_grains``. Of the splits within 3 of the
    proportional one, the one whose ``phi_2D`` is closest to ``grains.phi``
    (ties: the one nearer proportional); with ``grains.count`` set, the
    proportional split.
    """
    g = scene.grains
    n_base = scene.n_base_grains
    n_small = _n_small_base(scene)
    n_large = n_base - n_small
    removed = n_base - scene.n_grains
    proportional = int(round(removed * n_small / n_base)) if n_base else 0
    lo, hi = max(0, removed - n_large), min(removed, n_small)
    proportional = min(max(proportional, lo), hi)
    if g.count:
        return proportional, removed - proportional
    area = lambda ns, nl: math.pi / 4 * (ns + nl * g.size_ratio ** 2) / scene.free_area
    best = min(range(max(lo, proportional - 3), min(hi, proportional + 3) + 1),
               key=lambda k: (abs(area(n_small - k, n_large - removed + k) - g.phi),
                              abs(k - proportional)))
    return best, removed - best


def _n_small_base(scene: Scene) -> int:
    return int(round(scene.grains.small_fraction * scene.n_base_grains))


def _base_diameters(scene: Scene) -> np.ndarray:
    n_base, n_small = scene.n_base_grains, _n_small_base(scene)
    return np.where(np.arange(n_base) < n_small, 1.0, scene.grains.size_ratio)


# --------------------------------------------------------------------------
# minimisers: (start(pos, diam) -> state, step(state, diam) -> (state, pos,
# force), restart(state) -> state)
# --------------------------------------------------------------------------

def _fire(energy, opts: PackingOptions):
    dt_start = 0.1 * opts.dt_max / 0.4
    alpha_start = 0.1
    init, apply = minimize.fire_descent(energy, space.free()[1], dt_start=dt_start,
                                        dt_max=opts.dt_max, alpha_start=alpha_start)

    def start(pos, diam):
        return init(pos, diam=diam)

    def step(state, diam):
        state = apply(state, diam=diam)
        return state, state.position, state.force

    def restart(state):
        # the stored force is the previous stage's; the first step of the new
        # stage starts from rest, so it only nudges, then uses fresh forces
        dt = state.dt
        return state.set(momentum=jnp.zeros_like(state.momentum),
                         dt=jnp.full_like(dt, dt_start),
                         alpha=jnp.full_like(state.alpha, alpha_start),
                         n_pos=jnp.zeros_like(state.n_pos))

    return start, step, restart


def _lbfgs(energy, opts: PackingOptions):
    import optax

    opt = optax.lbfgs()

    def start(pos, diam):
        return pos, opt.init(pos)

    def step(state, diam):
        x, s = state
        fn = lambda y: energy(y, diam=diam)
        value, grad = optax.value_and_grad_from_state(fn)(x, state=s)
        updates, s = opt.update(grad, s, x, value=value, grad=grad, value_fn=fn)
        x = optax.apply_updates(x, updates)
        new_grad = optax.tree_utils.tree_get(s, "grad")
        return (x, s), x, -new_grad

    def restart(state):
        x, _ = state
        return x, opt.init(x)

    return start, step, restart


# --------------------------------------------------------------------------
# the compiled preparation of one realisation
# --------------------------------------------------------------------------

def _preparation_scene(scene: Scene) -> Scene:
    """The scene whose energy the growth minimises: elastic terms only, and a
    full digger disk (a recess would let grains settle in it)."""
    return scene.replace({"digger.recess": 0.0, "contact.b_n": 0.0, "contact.b_t": 0.0,
                          "contact.mu": 0.0, "contact.digger_damping": False})


@functools.lru_cache(maxsize=16)
def _compiled(scene: Scene, opts: PackingOptions):
    dtype = _backend.real_dtype(scene)
    prep = _preparation_scene(scene)
    model = make_model(prep)
    params = params_from_scene(prep, dtype)
    displacement = model.displacement
    box = jnp.asarray(scene.box, dtype)
    dpos = jnp.asarray(scene.digger_start, dtype)
    radius = scene.digger.diameter / 2
    periodic = scene.periodic

    d_final_np = _base_diameters(scene)
    n_base = d_final_np.shape[0]
    d_final = jnp.asarray(d_final_np, dtype)
    phi_base = float(phi_2d(scene, d_final_np))
    phi0 = min(opts.phi_start, phi_base)
    scales = jnp.asarray(np.sqrt(np.linspace(phi0 / phi_base, 1.0, opts.growth_steps)), dtype)
    last_stage = opts.growth_steps - 1

    # all-pairs "neighbour list": row i holds every j != i
    others = (np.arange(n_base)[:, None] + 1 + np.arange(n_base - 1)[None, :]) % n_base
    nbr_idx = jnp.asarray(np.sort(others, axis=1), jnp.int32)
    zeros = jnp.zeros((n_base, 2), dtype)
    dzero = jnp.zeros(2, dtype)

    def energy(pos, diam):
        return model.forces(Bodies(pos, zeros, diam, dpos, dzero), nbr_idx, params).energy

    start, step, restart = (_fire if opts.method == "fire" else _lbfgs)(energy, opts)

    digger_dist = jax.vmap(lambda p: space.distance(displacement(p, dpos)))

    def place(key):
        """Uniform centres outside the digger (and the walls' reach)."""
        lo = jnp.zeros((n_base, 2), dtype) if periodic else 0.5 * d_final[:, None] * jnp.ones(2, dtype)
        hi = box - lo

        def one(k, lo_i, hi_i, d_i):
            def draw(attempt):
                u = jax.random.uniform(jax.random.fold_in(k, attempt), (2,), dtype)
                return lo_i + (hi_i - lo_i) * u

            def outside(p):
                return space.distance(displacement(p, dpos)) >= radius + 0.5 * d_i

            def cond(c):
                attempt, p = c
                return (~outside(p)) & (attempt < 10_000)

            def body(c):
                attempt, _ = c
                return attempt + 1, draw(attempt + 1)

            return jax.lax.while_loop(cond, body, (0, draw(0)))[1]

        keys = jax.random.split(key, n_base)
        return jax.vmap(one)(keys, lo, hi, d_final)

    def grow(pos0):
        def body(c):
            state, stage, n_stage, n_total, _, _ = c
            state, _, force = step(state, d_final * scales[stage])
            fmax = jnp.sqrt(jnp.max(jnp.sum(force * force, axis=-1)))
            last = stage == last_stage
            ok = fmax <= jnp.where(last, opts.final_force_tol, opts.stage_force_tol)
            cap = jnp.where(last, opts.max_final_steps, opts.max_stage_steps)
            stage_end = ok | (n_stage + 1 >= cap)
            advance = stage_end & ~last
            state = jax.tree.map(lambda a, b: jnp.where(advance, a, b), restart(state), state)
            return (state, stage + advance, jnp.where(advance, 0, n_stage + 1), n_total + 1,
                    stage_end & last, ok & last)

        c0 = (start(pos0, d_final * scales[0]), jnp.int32(0), jnp.int32(0), jnp.int32(0),
              jnp.bool_(False), jnp.bool_(False))
        state, _, _, n_total, _, converged = jax.lax.while_loop(lambda c: ~c[4], body, c0)
        pos = state.position if opts.method == "fire" else state[0]
        return pos, n_total, converged

    def max_overlap(pos, diam):
        n = pos.shape[0]
        dr = jax.vmap(jax.vmap(displacement, (None, 0)), (0, None))(pos, pos)
        r = jnp.sqrt(jnp.sum(dr * dr, axis=-1))
        pair = 0.5 * (diam[:, None] + diam[None, :]) - r
        worst = jnp.max(jnp.where(jnp.eye(n, dtype=bool), -jnp.inf, pair)) if n > 1 else -jnp.inf
        worst = jnp.maximum(worst, jnp.max(radius + 0.5 * diam - digger_dist(pos)))
        if not periodic:
            half = 0.5 * diam[:, None]
            worst = jnp.maximum(worst, jnp.max(jnp.maximum(half - pos, half - (box - pos))))
        return jnp.maximum(worst, 0.0)

    thin = scene.grains.thin_fraction > 0
    n_small_base = _n_small_base(scene)
    remove_small, remove_large = thinning_split(scene) if thin else (0, 0)

    def keep(key):
        ks, kl = jax.random.split(key)
        small = jax.random.permutation(ks, n_small_base)[remove_small:]
        large = n_small_base + jax.random.permutation(kl, n_base - n_small_base)[remove_large:]
        return jnp.concatenate([jnp.sort(small), jnp.sort(large)])

    def one(key):
        pos, n_total, converged = grow(place(jax.random.fold_in(key, 0)))
        if periodic:
            pos = jnp.mod(pos, box)
        out = {"base_positions": pos, "steps": n_total, "converged": converged}
        if thin:
            kept = keep(jax.random.fold_in(key, 1))
            out["kept"] = kept
            pos, diam = pos[kept], d_final[kept]
        else:
            diam = d_final
        out["positions"], out["diameters"] = pos, diam
        out["max_overlap"] = max_overlap(pos, diam)
        return out

    return jax.jit(jax.vmap(one))


def make_packings(scene: Scene, n: int | None = None, seed: int = 0, *,
                  indices: Sequence[int] | None = None,
                  options: PackingOptions | None = None) -> Packings:
    """Prepare the initial packings of realisations of ``scene`` (SPEC 2).

    Args:
      scene: the scene (container, grains, digger start, boundary, dtype).
      n: make realisations ``0 .. n-1``.
      seed: the ensemble seed; realisation ``i`` uses stream 1 of it
        (:func:`packing_key`), so its packing depends on ``(seed, i)`` only.
      indices: realisation indices to make instead of ``range(n)``.
      options: numerics of the growth (:class:`PackingOptions`).

    Returns:
      :class:`Packings` with ``scene.n_grains`` grains per realisation; for a
      thinned scene also the base packing and the indices kept.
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
    out = jax.device_get(_compiled(scene, options)(keys))
    n_real = idx.size
    dpos = np.broadcast_to(np.asarray(scene.digger_start, np.float64), (n_real, 2)).copy()
    diam = np.asarray(out["diameters"])
    result = dict(
        positions=np.asarray(out["positions"]), diameters=diam, digger_position=dpos,
        phi=phi_2d(scene, diam), max_overlap=np.asarray(out["max_overlap"]),
        indices=idx, converged=np.asarray(out["converged"]), steps=np.asarray(out["steps"]),
    )
    if "kept" in out:
        base_d = np.broadcast_to(_base_diameters(scene), (n_real, scene.n_base_grains)).copy()
        result.update(base_positions=np.asarray(out["base_positions"]), base_diameters=base_d,
                      base_phi=phi_2d(scene, base_d), kept=np.asarray(out["kept"]))
    return Packings(**result)
