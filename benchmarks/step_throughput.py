"""Microseconds per realisation-step of the damped dynamics on a paper scene,
per strategy, for 1 and 10 realisations, against a hand-written single-core
numba loop of the same step measured in the same run (issue 4, benchmark 1).

Rows:
- ``numba``: :mod:`numba_step`, the same model and one-eval step over a half
  Verlet list (its forces are checked against jaxdig's first).
- ``jax bare step``: one realisation, ``fori_loop`` of ``relax.step`` with a
  fixed neighbour list: the floor of jaxdig's per-step cost; with the number
  of XLA kernels (HLO fusions and other ops) in the compiled loop body. (The
  step is bound by the work on its elements, not by the number of its
  kernels: ``step_layout.py``.)
- ``engine <strategy> xR``: the whole engine (bump protocol, neighbour
  upkeep, records) on ``--seconds`` of chunks after the first (compile
  reported apart), for each relaxer in ``--methods``.

Writes ``results/step_throughput.{json,md}``.

    python benchmarks/step_throughput.py                      # about 10 minutes
    python benchmarks/step_throughput.py --seconds 10 --strategies cores
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import bench_preset, machine_info, write_tables  # noqa: E402
from engine_strategies import measure  # noqa: E402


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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--strategies", default="cores,cores-vmap,vmap,map")
    ap.add_argument("--realisations", default="1,10")
    ap.add_argument("--methods", default="verlet,hybrid")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--numba-steps", type=int, default=20_000)
    args = ap.parse_args()

    import jaxdig
    base = bench_preset(args.scene).replace({"numerics.chunk_steps": 4000})
    packings = jaxdig.make_packings(base, indices=list(range(10)), seed=0)
    rows = [numba_rows(base.replace({"relax.method": "verlet"}), packings, args.numba_steps)]
    print(rows[-1], flush=True)
    for method in args.methods.split(","):
        for lanes in (1, 10):
            rows.append(bare_step_row(base.replace({"relax.method": method}), packings, 3000, lanes))
            print(rows[-1], flush=True)
    for method in args.methods.split(","):
        scene = base.replace({"relax.method": method})
        for n in (int(x) for x in args.realisations.split(",")):
            sub = type(packings)(*(None if a is None else a[:n] for a in packings))
            for strategy in args.strategies.split(","):
                if n == 1 and strategy != args.strategies.split(",")[0]:
                    continue  # one lane: the strategies differ only in overhead
                r = measure(scene, list(range(n)), strategy, args.seconds, sub)
                rows.append({"what": f"engine {method} {strategy}", "realisations": n,
                             "us_per_realisation_step": r["us_per_lane_step"],
                             "compile_s": r["compile_and_first_chunk_s"],
                             "bumps_per_s": r["bumps_per_s"],
                             "steps_per_relaxation_median": r["steps_per_relaxation_median"]})
                print(rows[-1], flush=True)
    numba_us = rows[0]["us_per_realisation_step"]
    for r in rows:
        r["speedup_vs_numba"] = numba_us / r["us_per_realisation_step"]
    write_tables("step_throughput", rows, {"scene": args.scene, **machine_info(),
                                           "command": "python benchmarks/step_throughput.py "
                                                      + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
