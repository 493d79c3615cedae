"""Is the step's cost per-kernel dispatch or arithmetic? The bare damped
Verlet step of paper-0.762 on a flat system of L copies of one packing
(L x 262 grains in one array, each copy's neighbour indices offset, so the
same kernels run on L times the elements), against L = 1 (issue 4, the
profile of the step-cost target).

If a step were dominated by the fixed cost of its ~35 XLA kernels, the
cost per copy would fall as 1/L; if by the arithmetic on its elements, it
stays flat. (The copies' digger is shared and the copies overlap in
space, so the forces are not a physical system's: this measures cost
only.) The numba loop of ``step_throughput`` runs first in the same process
for scale.

Writes ``results/step_layout.{json,md}``.

    python benchmarks/archive/step_layout.py              # about a minute
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, _steps
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", default="1,2,5,10,40")
    ap.add_argument("--steps", type=int, default=1000)
    args = ap.parse_args()

    import jax
    import jax.numpy as jnp
    import jaxdig
    from jaxdig.physics import Bodies, allocate_neighbors, make_model, params_from_scene
    from jaxdig.relax import make_relaxer
    from _steps import numba_rows

    # the dense list: this benchmark copies its [N, K] slots
    scene = preset("paper-0.762").replace({"relax.method": "verlet",
                                                  "numerics.neighbor_format": "dense"})
    pk = jaxdig.make_packings(scene, indices=[0], seed=0)
    rows = [numba_rows(scene, pk, 20_000)]
    print(rows[-1], flush=True)
    model, p = make_model(scene), params_from_scene(scene)
    relaxer = make_relaxer(scene, model)
    pos0, diam0 = jnp.asarray(pk.positions[0]), jnp.asarray(pk.diameters[0])
    n = pos0.shape[0]
    idx0 = allocate_neighbors(model, pos0, model.capacity).idx
    for copies in (int(x) for x in args.copies.split(",")):
        pos = jnp.concatenate([pos0] * copies)
        diam = jnp.concatenate([diam0] * copies)
        idx = jnp.concatenate([jnp.where(idx0 < n, idx0 + k * n, copies * n) for k in range(copies)])
        b = Bodies(pos, jnp.zeros_like(pos) + 1e-3, diam,
                   jnp.asarray(pk.digger_position[0]) + jnp.array([0.3, 0.0]), jnp.zeros(2))
        dyn = relaxer.init(b, idx, p)
        loop = jax.jit(lambda d, idx=idx, diam=diam: jax.lax.fori_loop(
            0, args.steps, lambda i, d: relaxer.step(d, diam, idx, p), d))
        compiled = loop.lower(dyn).compile()
        jax.block_until_ready(compiled(dyn))
        best = min(_timed(compiled, dyn) for _ in range(5))
        us = 1e6 * best / args.steps
        rows.append({"what": "bare damped Verlet step, flat copies", "copies": copies,
                     "grains": copies * n, "us_per_step": us, "us_per_copy_step": us / copies})
        print(rows[-1], flush=True)
    single = rows[1]["us_per_copy_step"]
    for r in rows[1:]:
        r["per_copy_vs_one"] = r["us_per_copy_step"] / single
    write_tables("step_layout", rows, {"scene": "paper-0.762", **machine_info(),
                                       "command": "python benchmarks/archive/step_layout.py " + " ".join(sys.argv[1:])})


def _timed(compiled, dyn):
    import jax
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(dyn))
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
