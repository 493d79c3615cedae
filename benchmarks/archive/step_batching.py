"""Is there a fixed cost per step left to win, and can batching or
unrolling win it? (issue 4, the per-step target.)

The bare damped Verlet step of paper-0.762 packing 0 (the engine's pruned
half list, passed as data), pinned to one core, each variant compiled once
and timed in alternating rounds in one process (this machine's speed
drifts by up to ~2x within minutes, so only the ratios within a round are
compared):

- ``one lane``: ``fori_loop`` over the step, as ``step_ablation.py``;
- ``one lane, unroll U``: the same loop unrolled U times (``fori_loop(...,
  unroll=U)``), so the loop's own work per iteration is paid once per U
  steps;
- ``one lane, engine checks``: a ``while_loop`` that runs the engine's stop
  checks after every step (``jaxdig._engine.step_due``: convergence, step limit,
  health, the neighbour list's skin test; tolerances set so that it never
  stops), i.e. the engine's inner loop;
- ``one lane, engine checks, blocks of U``: U steps per iteration of that
  loop, each step's checks or-ed, as an unrolled engine loop would run
  them; ``keeping the start`` also carries the block's start state, which
  such a loop must keep to step a block in which it should have stopped
  again one step at a time (the exact form);
- ``flat L``: L copies of the packing as one system of L x 262 grains, each
  copy's list and digger candidates offset by its grains (one digger
  shared by all: this measures cost, not physics), per copy;
- ``vmap L``: L lanes, each with its own list, ``jax.vmap`` over the step
  (the ``vmap`` strategy's step), per lane.

If a step had no fixed cost, the per-copy time of ``flat L`` would equal
``one lane``'s; what it saves per copy bounds the fixed part (at large L
the copies' data outgrow the core's caches, and the time per copy rises
again). The numba loop of ``step_throughput`` runs first for scale.

Writes ``results/step_batching.{json,md}``.

    python benchmarks/archive/step_batching.py                 # about 3 minutes
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, _steps
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)


def variants(scene, packings, steps: int, unrolls, copies, lanes):
    """``{name: (compiled, args, realisations per call)}``."""
    import jax
    import jax.numpy as jnp
    from jaxdig._engine.program import step_due
    from jaxdig.physics.neighbors import PairIndex
    from _steps import pushed_start

    m, relaxer, p, dyn, nbrs, diam = pushed_start(scene, packings)
    idx, n = nbrs.idx, diam.shape[0]
    out = {}

    def add(name, fn, args, per_call):
        compiled = jax.jit(fn).lower(*args).compile()
        jax.block_until_ready(compiled(*args))
        out[name] = (compiled, args, per_call)

    for u in (1,) + tuple(unrolls):
        add("one lane" if u == 1 else f"one lane, unroll {u}",
            lambda d, ix, di, u=u: jax.lax.fori_loop(
                0, steps, lambda i, d: relaxer.step(d, di, ix, p), d, unroll=u),
            (dyn, idx, diam), 1)

    never = p._replace(tol_pe=jnp.asarray(-1.0, p.tol_pe.dtype), tol_ke=jnp.asarray(-1.0, p.tol_ke.dtype),
                       max_steps=jnp.asarray(2 * steps, p.max_steps.dtype))

    def checked(d, nb, di):
        def go(c):
            return ~c[3] & (c[2] < steps)

        def advance(c):
            d, k, it, _ = c
            d = relaxer.step(d, di, nb.idx, never)
            return d, k + 1, it + 1, step_due(m, nb, d, k + 1, never)
        return jax.lax.while_loop(go, advance, (d, jnp.int32(0), jnp.int32(0), jnp.bool_(False)))[0]

    add("one lane, engine checks", checked, (dyn, nbrs, diam), 1)

    def blocks(d, nb, di, u, keep_start):
        # u steps per iteration, the checks after each one or-ed: the form an
        # unrolled engine loop needs; keep_start also carries the block's
        # start state, which it must keep to step a block with an exit again
        def go(c):
            return ~c[4] & (c[3] < steps)

        def advance(c):
            _, d, k, it, hit = c
            start = d
            for _ in range(u):
                d = relaxer.step(d, di, nb.idx, never)
                k = k + 1
                hit = hit | step_due(m, nb, d, k, never)
            return (start if keep_start else None), d, k, it + u, hit
        first = d if keep_start else None
        return jax.lax.while_loop(go, advance, (first, d, jnp.int32(0), jnp.int32(0), jnp.bool_(False)))[1]

    for u in unrolls:
        add(f"one lane, engine checks, blocks of {u}",
            lambda d, nb, di, u=u: blocks(d, nb, di, u, False), (dyn, nbrs, diam), 1)
        add(f"one lane, engine checks, blocks of {u} keeping the start",
            lambda d, nb, di, u=u: blocks(d, nb, di, u, True), (dyn, nbrs, diam), 1)

    for L in copies:
        def offset(a, k, L=L):
            return jnp.where(a < n, a + k * n, L * n)
        flat_idx = PairIndex(jnp.concatenate([offset(idx.pairs, k) for k in range(L)], axis=1),
                             jnp.concatenate([offset(idx.near, k) for k in range(L)]))
        flat_dyn = jax.tree_util.tree_map(
            lambda x, L=L: jnp.concatenate([x] * L) if x.ndim >= 1 and x.shape[0] == n else x, dyn)
        add(f"flat {L}", lambda d, ix, di: jax.lax.fori_loop(
            0, steps, lambda i, d: relaxer.step(d, di, ix, p), d),
            (flat_dyn, flat_idx, jnp.concatenate([diam] * L)), L)

    for L in lanes:
        stack = lambda tree, L=L: jax.tree_util.tree_map(lambda x: jnp.stack([x] * L), tree)
        batched = jax.vmap(relaxer.step, (0, 0, 0, None))
        add(f"vmap {L}", lambda d, ix, di: jax.lax.fori_loop(
            0, steps, lambda i, d: batched(d, di, ix, p), d), (stack(dyn), stack(idx), stack(diam)), L)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--unrolls", default="2,4,8")
    ap.add_argument("--copies", default="2,5,10")
    ap.add_argument("--lanes", default="5")
    ap.add_argument("--core", type=int, default=0, help="the CPU this process is pinned to")
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.core})
    ints = lambda s: tuple(int(x) for x in s.split(",") if x)

    import jax
    import jaxdig
    from _steps import numba_rows

    scene = preset(args.scene).replace({"relax.method": "verlet"})
    packings = jaxdig.make_packings(scene, indices=[0], seed=0)
    numba = numba_rows(scene, packings, 20_000)
    print(numba, flush=True)
    loops = variants(scene, packings, args.steps, ints(args.unrolls), ints(args.copies), ints(args.lanes))
    times = {name: [] for name in loops}
    order = list(loops)
    for r in range(args.rounds):
        for name in (order if r % 2 == 0 else order[::-1]):
            compiled, call_args, per_call = loops[name]
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*call_args))
            times[name].append(1e6 * (time.perf_counter() - t0) / args.steps / per_call)
    one = np.asarray(times["one lane"])
    rows = []
    for name, (_, _, per_call) in loops.items():
        t = np.asarray(times[name])
        rows.append({"variant": name, "realisations": per_call,
                     "us_per_realisation_step_median": float(np.median(t)),
                     "us_per_realisation_step_min": float(t.min()),
                     "vs_one_lane": float(np.median(t / one))})
        print(rows[-1], flush=True)
    meta = {"scene": args.scene, "steps": args.steps, "rounds": args.rounds, "core": args.core,
            "numba_us_per_step": numba["us_per_realisation_step"]}
    write_tables("step_batching", rows, {
        **meta, **machine_info(), "command": "python benchmarks/archive/step_batching.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
