"""Cost against the number of realisations and the number of grains
(issue 4, benchmark 3).

- Realisations: paper-0.762 with 1 ... 64 realisations, for each strategy
  in ``--strategies`` (default: the default strategy, ``map`` on the CPU,
  and ``vmap``),
  microseconds per realisation-step of the whole engine.
- Grains: the paper-0.762 scene in a box scaled by k in both directions
  (same phi and digger, so N grows about as k^2: 262 ... ~20,200 grains), one
  realisation, microseconds per step and per grain-step. From N = 2000 the
  neighbour lists are built with jax-md's cell list.

Packing time is reported apart from run time, and compile (plus the first
chunk) apart from both. Writes ``results/scaling.{json,md}``.

    python benchmarks/scaling.py                       # about 15 minutes
    python benchmarks/scaling.py --realisations 1,2,4 --scales 1,2 --seconds 5
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)
from engine_strategies import measure  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", default="1,2,4,8,16,32,64")
    ap.add_argument("--scales", default="1,2,4,8")
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--strategies", default=None, help="comma-separated (default: the default strategy and vmap)")
    args = ap.parse_args()

    import jaxdig
    from jaxdig._groups import default_strategy

    base = preset("paper-0.762").replace({"numerics.chunk_steps": 2000})
    rows = []
    strategy = default_strategy()
    strategies = (args.strategies.split(",") if args.strategies
                  else list(dict.fromkeys([strategy, "vmap"])))
    counts = [int(x) for x in args.realisations.split(",")]
    t0 = time.perf_counter()
    packings = jaxdig.make_packings(base, indices=list(range(max(counts))), seed=0)
    pack_s = time.perf_counter() - t0
    for n, strat in ((n, s) for n in counts for s in strategies):
        sub = type(packings)(*(None if a is None else a[:n] for a in packings))
        r = measure(base, list(range(n)), strat, args.seconds, sub)
        rows.append({"sweep": "realisations", "realisations": n, "grains": base.n_grains,
                     "strategy": strat, "us_per_realisation_step": r["us_per_lane_step"],
                     "us_per_grain_step": r["us_per_lane_step"] / base.n_grains,
                     "packing_s": pack_s if n == max(counts) else float("nan"),
                     "compile_and_first_chunk_s": r["compile_and_first_chunk_s"]})
        print(rows[-1], flush=True)
    for k in (int(x) for x in args.scales.split(",")):
        c = base.container
        scene = base.replace({"name": f"paper-0.762 x{k}", "container.length": c.length * k,
                              "container.width": c.width * k,
                              "numerics.chunk_steps": max(200, 2000 // k ** 2)})
        t0 = time.perf_counter()
        pk = jaxdig.make_packings(scene, indices=[0], seed=0)
        pack_s = time.perf_counter() - t0
        r = measure(scene, [0], strategy, args.seconds, pk)
        rows.append({"sweep": "grains", "realisations": 1, "grains": scene.n_grains,
                     "strategy": strategy, "us_per_realisation_step": r["us_per_lane_step"],
                     "us_per_grain_step": r["us_per_lane_step"] / scene.n_grains,
                     "packing_s": pack_s, "compile_and_first_chunk_s": r["compile_and_first_chunk_s"]})
        print(rows[-1], flush=True)
    write_tables("scaling", rows, {**machine_info(),
                                   "command": "python benchmarks/scaling.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
