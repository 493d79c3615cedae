"""Engine throughput per strategy on a paper scene.

For each strategy: build the engine (packings excluded), run one chunk to
compile (reported apart), then run chunks for ``--seconds`` and report
microseconds per realisation-step, bumps per second and steps per relaxation.
Writes ``results/engine_strategies.json`` and ``.md``.

    python benchmarks/engine_strategies.py --scene paper-0.762 --realisations 10
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import machine_info, write_tables
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)


def measure(scene, indices, strategy, seconds, packings):
    import jax

    from jaxdig._engine.driver import Engine

    t0 = time.perf_counter()
    engine = Engine(scene, indices, seed=0, strategy=strategy, packings=packings)
    state = engine.initial_state()
    state = engine.advance(state)
    jax.block_until_ready(state.lanes.dyn.pos)
    compile_s = time.perf_counter() - t0
    steps0 = int(np.sum(state.lanes.total_steps))
    bumps0 = int(np.sum(state.lanes.bump))
    t1 = time.perf_counter()
    while time.perf_counter() - t1 < seconds and engine.running(state):
        state = engine.advance(state)
    jax.block_until_ready(state.lanes.dyn.pos)
    wall = time.perf_counter() - t1
    steps = int(np.sum(state.lanes.total_steps)) - steps0
    bumps = int(np.sum(state.lanes.bump)) - bumps0
    rec = engine.record(state)
    rs = rec["relax_steps"][rec["bump_kind"] >= 0]
    rs = rs[rec["bump_kind"][rec["bump_kind"] >= 0] != 2]
    return {
        "strategy": strategy, "realisations": len(indices), "compile_and_first_chunk_s": compile_s,
        "run_s": wall, "lane_steps": steps, "us_per_lane_step": 1e6 * wall / max(steps, 1),
        "bumps": bumps, "bumps_per_s": bumps / wall,
        "steps_per_relaxation_median": float(np.median(rs)) if rs.size else float("nan"),
        "steps_per_relaxation_mean": float(np.mean(rs)) if rs.size else float("nan"),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--realisations", type=int, default=10)
    ap.add_argument("--strategies", default="map,vmap,cores")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--chunk-steps", type=int, default=5000)
    args = ap.parse_args()

    import jaxdig

    scene = preset(args.scene).replace({"numerics.chunk_steps": args.chunk_steps})
    indices = list(range(args.realisations))
    t0 = time.perf_counter()
    packings = jaxdig.make_packings(scene, indices=indices, seed=0)
    packing_s = time.perf_counter() - t0
    rows = []
    for strategy in args.strategies.split(","):
        row = measure(scene, indices, strategy, args.seconds, packings)
        rows.append(row)
        print(row, flush=True)
    write_tables("engine_strategies", rows, {
        "scene": args.scene, "packing_s (incl. compile)": packing_s, **machine_info()})


if __name__ == "__main__":
    main()
