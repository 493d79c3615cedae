"""The ``map`` strategy's two forms, alternating in one process (issue 4):
the host handing each lane in turn to one compiled one-lane chunk (what
the engine does) against a ``lax.map`` of that chunk over the batch, whose
program compiles again for each ensemble size. Both run the same per-lane
program, so the records must agree bit for bit and the chunk time should
too; the host loop's gain is the compiles it saves.

Each form is compiled by a first run that is not kept; then ``--repeats``
rounds of one run each, ``--realisations`` realisations to ``--bumps``
bumps from the same packings. Rows: the compiled chunks' time alone
(``RunState.wall_time``, via ``neighbor_format.engine_round``), steps and
bumps; the program checks that both forms end with the same records, bit
for bit.

Writes ``results/<--name>.{json,md}``.

    python benchmarks/archive/map_strategy.py                          # paper-0.762, about 2 minutes
    python benchmarks/archive/map_strategy.py --scene tiny --bumps 20 --name map_strategy_tiny
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, _steps
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)
from neighbor_format import engine_round  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--realisations", type=int, default=4)
    ap.add_argument("--bumps", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--name", default="map_strategy", help="results file name")
    args = ap.parse_args()

    import jax
    import numpy as np
    import jaxdig
    from jaxdig._engine.driver import Engine

    scene = preset(args.scene).replace({"stop.max_bumps": args.bumps})
    lanes = list(range(args.realisations))
    packings = jaxdig.make_packings(scene, indices=lanes, seed=0)
    engines = {"host loop": Engine(scene, lanes, 0, strategy="map", packings=packings),
               "lax.map": Engine(scene, lanes, 0, strategy="map", packings=packings)}
    program = engines["lax.map"].program
    engines["lax.map"]._chunk = jax.jit(lambda lanes, params, table: jax.lax.map(
        lambda a: program.lane_chunk(*a), (lanes, params, table)))
    records = {name: engine_round(engine)[1]   # compile, and the records compared
               for name, engine in engines.items()}
    for field, value in records["host loop"].items():
        if field != "wall_time" and not np.array_equal(np.asarray(value), np.asarray(records["lax.map"][field]), equal_nan=True):
            raise SystemExit(f"the two forms differ in {field}")
    rows = []
    for rep in range(args.repeats):
        for name, engine in engines.items():
            rows.append({"round": rep + 1, "form": name, **engine_round(engine)[0]})
            print(rows[-1], flush=True)
    for name in engines:
        total = sum(r["chunk_s"] for r in rows if r["form"] == name)
        rows.append({"round": "sum", "form": name, "chunk_s": total})
    write_tables(args.name, rows, {**machine_info(), "scene": args.scene,
                                   "realisations": args.realisations, "bumps": args.bumps,
                                   "command": "python benchmarks/archive/map_strategy.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
