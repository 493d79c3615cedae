"""Could the hybrid's damped phase be damped Verlet's own step? One step
of the hybrid's phase-fixed damped step (``Relaxer.phases``) against
``damped_verlet(model, "one-eval").step`` from the same pushed state of
paper-0.762+spec (equal positions, velocities and kinetic measure?), and
both timed in ``fori_loop``s of 2,000 steps, alternating.

    python benchmarks/archive/hybrid_composition.py

Writes ``results/hybrid_composition.{json,md}``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, _steps
from _common import machine_info, write_tables  # noqa: E402
from _steps import pushed_start  # noqa: E402


def main():
    import jax
    import jax.numpy as jnp

    import jaxdig
    from jaxdig.relax import PHASE_DAMPED, damped_verlet

    scene = jaxdig.preset("paper-0.762+spec")
    packings = jaxdig.make_packings(scene, 1, seed=0)
    model, relaxer, p, dyn, nbrs, diam = pushed_start(scene, packings)
    hybrid = dict(zip((0, 1, 2), relaxer.phases))[PHASE_DAMPED]
    verlet = damped_verlet(model, "one-eval").step
    idx = nbrs.idx
    a = jax.jit(lambda d: hybrid(d, diam, idx, p))(dyn)
    b = jax.jit(lambda d: verlet(d, diam, idx, p))(dyn)
    same = {"positions equal": bool(jnp.all(a.pos == b.pos)),
            "velocities equal": bool(jnp.all(a.vel == b.vel)),
            "kinetic measure equal": bool(a.ke == b.ke),
            "kinetic measure relative difference": float(abs(a.ke - b.ke) / b.ke)}
    print(same, flush=True)
    steps = 2000
    loops = {name: jax.jit(lambda d, f=f: jax.lax.fori_loop(
        0, steps, lambda i, d: f(d, diam, idx, p), d)) for name, f in
        (("hybrid damped phase", hybrid), ("damped_verlet one-eval", verlet))}
    for f in loops.values():
        jax.block_until_ready(f(dyn))
    rows = []
    for r in range(4):
        for name, f in loops.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(dyn))
            rows.append({"round": r, "step": name,
                         "us_per_step": 1e6 * (time.perf_counter() - t0) / steps, **same})
            print(rows[-1], flush=True)
    write_tables("hybrid_composition", rows, {"scene": "paper-0.762+spec", **machine_info(),
                                              "command": "python benchmarks/archive/hybrid_composition.py"})


if __name__ == "__main__":
    main()
