"""The bare-step set-up the timing programs share: the numba yardstick's
row, the pushed starting state of a bare step, the compiled ``fori_loop``
of bare steps, and its timed row with the kernels of its body."""

from __future__ import annotations

import re
import time

import numpy as np


def numba_rows(scene, packings, steps):
    import numba_step as ns
    pos = packings.positions[0].copy()
    diam = packings.diameters[0]
    dpos = packings.digger_position[0] + np.array([0.3, 0.0])
    rng = np.random.default_rng(0)
    vel = rng.normal(0, 1e-2, pos.shape)
    err = ns.check_forces(scene, pos + rng.normal(0, 0.03, pos.shape), vel, diam, dpos, np.zeros(2))
    if err > 1e-10:
        raise RuntimeError(f"numba forces differ from jaxdig's by {err}")
    c, box, md = ns.coefficients(scene)
    t0 = time.perf_counter()
    ns.relax(pos.copy(), vel.copy(), diam, dpos.copy(), np.zeros(2), box, c, md,
             scene.relax.dt, 0.0, 0.0, 10, scene.numerics.skin)
    compile_s = time.perf_counter() - t0
    best = np.inf
    for _ in range(3):
        p, v, X, V = pos.copy(), vel.copy(), dpos.copy(), np.zeros(2)
        t0 = time.perf_counter()
        n = ns.relax(p, v, diam, X, V, box, c, md, scene.relax.dt, 0.0, 0.0, steps, scene.numerics.skin)
        best = min(best, (time.perf_counter() - t0) / n)
    return {"what": "numba single core (min of 3)", "realisations": 1, "us_per_realisation_step": 1e6 * best,
            "compile_s": compile_s, "force_check_max_abs_diff": err}


def pushed_start(scene, packings, leave_out=()):
    """The start of the bare-step benchmarks: packing 0 with small grain
    velocities and the digger pushed 0.3 d_s. Returns ``(model, relaxer,
    params, start state, neighbour list, diameters)``. ``leave_out``: force
    terms the model leaves out (``make_model``; ``step_ablation.py``)."""
    import jax.numpy as jnp
    from jaxdig.physics import Bodies, allocate_neighbors, make_model, params_from_scene
    from jaxdig.relax import make_relaxer

    m = make_model(scene, leave_out=leave_out)
    relaxer = make_relaxer(scene, m)
    p = params_from_scene(scene)
    pos = jnp.asarray(packings.positions[0])
    diam = jnp.asarray(packings.diameters[0])
    b = Bodies(pos, jnp.zeros_like(pos) + 1e-3, diam,
               jnp.asarray(packings.digger_position[0]) + jnp.array([0.3, 0.0]), jnp.zeros(2))
    nbrs = allocate_neighbors(m, pos, m.capacity, diam, b.dpos)
    return m, relaxer, p, relaxer.init(b, nbrs.idx, p), nbrs, diam


def compile_bare_step(scene, packings, steps, lanes=1, *, lane_lists=False):
    """The compiled ``fori_loop`` of ``steps`` bare ``relax.step`` calls with
    a fixed neighbour list, from :func:`pushed_start`.
    ``lanes`` > 1: the same lane repeated, vmapped on one device, sharing
    one list (or, ``lane_lists``, each lane its own, as in the ``vmap``
    strategy). Returns ``(compiled, start state, compile s, list)``."""
    import jax
    import jax.numpy as jnp

    _, relaxer, p, dyn, nbrs, diam = pushed_start(scene, packings)
    idx = nbrs.idx
    step = relaxer.step
    if lanes > 1:
        stack = lambda tree: jax.tree_util.tree_map(lambda x: jnp.stack([x] * lanes), tree)
        dyn = stack(dyn)
        if lane_lists:
            idx, diam = stack((idx, diam))
            step = jax.vmap(relaxer.step, (0, 0, 0, None))
        else:
            step = jax.vmap(relaxer.step, (0, None, None, None))
    loop = jax.jit(lambda d: jax.lax.fori_loop(0, steps, lambda i, d: step(d, diam, idx, p), d))
    t0 = time.perf_counter()
    compiled = loop.lower(dyn).compile()
    return compiled, dyn, time.perf_counter() - t0, nbrs


def bare_step_row(scene, packings, steps, lanes=1):
    import jax

    compiled, dyn, compile_s, _ = compile_bare_step(scene, packings, steps, lanes)
    ops = _loop_body_ops(compiled.as_text())
    fusions = ops.pop("fusion", 0)
    others = sum(ops.values())
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(dyn))
        best = min(best, (time.perf_counter() - t0) / steps / lanes)
    return {"what": f"jax bare step ({scene.relax.method}, one device, min of 3)", "realisations": lanes,
            "us_per_realisation_step": 1e6 * best, "compile_s": compile_s,
            "kernels_in_step": f"{fusions} fusions + {others} other ops"}


def _loop_body_ops(hlo: str) -> dict:
    """Count the operations (XLA kernels) of the compiled while loop's body,
    leaving out the free ones (constants, tuples, bitcasts)."""
    name = re.search(r"while\(.*?body=%([\w.\-]+)", hlo).group(1)
    body = re.search(r"^%" + re.escape(name) + r" .*?^}", hlo, flags=re.M | re.S).group(0)
    ops = {}
    for op in re.findall(r"= \S+ ([a-z\-]+)\(", body):
        if op not in ("constant", "get-tuple-element", "bitcast", "tuple", "parameter"):
            ops[op] = ops.get(op, 0) + 1
    return ops
