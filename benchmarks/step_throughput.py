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
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)
from engine_strategies import measure  # noqa: E402
from _steps import bare_step_row, numba_rows  # noqa: E402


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
    base = preset(args.scene).replace({"numerics.chunk_steps": 4000})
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
