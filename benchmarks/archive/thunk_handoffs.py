"""Thread hand-offs of XLA's CPU runtime inside the engine's step loops, and
what they cost (issue 4: where the time of a step goes).

XLA's CPU runtime runs the thunks (fusions, scatters, copies) of a loop body
as a dataflow graph: when more thunks are ready at once than its split
threshold, it hands half of them to its thread pool. On the project's 2-core
virtual machine a hand-off costs a context switch of the order of 100 µs,
more than a whole step, and with two worker processes the pool's threads only
compete with the other process for its core. This program counts the
context switches of the process (all threads, ``/proc/self/task/*/status``)
per step, pinned to one core, for:

- ``loop``: each phase step of the scene's relaxer in a ``while_loop`` with
  the engine's per-step stop checks (convergence, step limit, health, the
  neighbour list's skin check), the skin check either beside the step
  (``plain``: it needs only the new positions, so it is ready beside the
  force chain) or ordered after it (``sequenced``: what the engine does,
  ``needs_rebuild(..., after=pe)``);
- ``engine``: the whole engine (``map``, one realisation, ``--bumps`` bumps)
  for the damped Verlet and the default hybrid.

Writes ``results/thunk_handoffs.{json,md}``.

    python benchmarks/archive/thunk_handoffs.py              # about 4 minutes
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, _steps
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)


def context_switches() -> int:
    total = 0
    for t in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{t}/status") as f:
            total += sum(int(line.split()[1]) for line in f if "ctxt_switches" in line)
    return total


def loop_rows(scene, packings, steps: int, repeats: int) -> list[dict]:
    import jax
    import jax.numpy as jnp
    from jaxdig._engine.program import step_due
    from _steps import pushed_start

    m, relaxer, p, dyn, nbrs, diam = pushed_start(scene, packings)
    # never converged, so every loop runs its ``steps`` steps
    p = p._replace(tol_pe=jnp.asarray(-1.0), tol_ke=jnp.asarray(-1.0))
    phases = list(enumerate(relaxer.phases)) or [(0, relaxer.step)]
    names = {0: "damped", 1: "FIRE", 2: "creep"}
    rows = []
    for k, step in phases:
        for how in ("plain", "sequenced"):
            def loop(d, nbrs, diam, p, step=step, how=how):
                def go(c):
                    return ~c[3] & (c[2] < steps)

                def advance(c):
                    d, n, it, _ = c
                    d = step(d, diam, nbrs.idx, p)
                    n = n + 1
                    stop = step_due(m, nbrs, d, n, p, sequenced=how == "sequenced")
                    return d, n, it + 1, stop
                return jax.lax.while_loop(go, advance, (d, jnp.int32(0), jnp.int32(0), jnp.bool_(False)))

            compiled = jax.jit(loop).lower(dyn, nbrs, diam, p).compile()
            start = dyn._replace(phase=jnp.asarray(k, dyn.phase.dtype))
            jax.block_until_ready(compiled(start, nbrs, diam, p))
            best, switches, done = float("inf"), 0, 0
            for _ in range(repeats):
                c0, t0 = context_switches(), time.perf_counter()
                out = jax.block_until_ready(compiled(start, nbrs, diam, p))
                best = min(best, (time.perf_counter() - t0) / int(out[2]))
                switches += context_switches() - c0
                done += int(out[2])
            rows.append({"what": f"loop, {scene.relax.method} phase {k} ({names.get(k, k)})",
                         "skin_check": how, "steps": done, "us_per_step_min": 1e6 * best,
                         "context_switches_per_step": switches / done})
            print(rows[-1], flush=True)
    return rows


def engine_row(scene, packings, bumps: int) -> dict:
    from jaxdig._engine.driver import Engine
    from neighbor_format import engine_round

    e = Engine(scene.replace({"stop.max_bumps": bumps}), [0], seed=0, strategy="map", packings=packings)
    engine_round(e)   # compiles
    c0 = context_switches()
    row, _ = engine_round(e)
    return {"what": f"engine map x1, {scene.relax.method}, {bumps} bumps", "skin_check": "sequenced",
            "steps": row["realisation_steps"], "us_per_step_min": row["us_per_realisation_step"],
            "context_switches_per_step": (context_switches() - c0) / row["realisation_steps"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--bumps", type=int, default=4)
    ap.add_argument("--core", type=int, default=0, help="the CPU this process is pinned to")
    args = ap.parse_args(argv)
    os.sched_setaffinity(0, {args.core})

    import jaxdig
    hybrid = preset(args.scene)
    verlet = hybrid.replace({"relax.method": "verlet"})
    packings = jaxdig.make_packings(hybrid, indices=[0], seed=0)
    rows = loop_rows(verlet, packings, args.steps, args.repeats) + loop_rows(hybrid, packings, args.steps, args.repeats)
    for s in (verlet, hybrid):
        rows.append(engine_row(s, packings, args.bumps))
        print(rows[-1], flush=True)
    meta = machine_info() | {"scene": args.scene, "pinned_to_cpu": args.core,
                             "command": "python benchmarks/archive/thunk_handoffs.py " + " ".join(argv or sys.argv[1:])}
    write_tables("thunk_handoffs", rows, meta)


if __name__ == "__main__":
    main()
