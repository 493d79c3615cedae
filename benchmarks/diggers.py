"""What a bump costs with 2 and 3 diggers against one (docs/model.md §5.4).

Each row runs ``R`` realisations of a scene for ``B`` bumps in one process
(``strategy=map``, one worker, after a warm-up run that compiles) and
reports the wall time per bump, the relaxation steps per bump and the time
per step. The scenes are the tiny preset's physics (its pushes, relaxer and
tolerances) in a 40 x 12 box with 1, 2 or 3 diggers of 6 d_s in file along
+x (starts x = 5.6, 18, 30), at the same phi, so that the grains, the
diggers' contacts and the relaxations all grow with the diggers; the stop
rule's ejection and travel limits are lifted, so every row runs B bumps.

    python benchmarks/diggers.py                  # R 2, B 200: a few minutes
    python benchmarks/diggers.py --realisations 1 --bumps 40 --name short

Writes ``results/diggers[_NAME].{json,md}``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info, write_tables  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=2)
    ap.add_argument("--bumps", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)

    import jaxdig
    from jaxdig.scene import preset

    base = preset("tiny").replace({"container.length": 40.0, "stop.max_ejections": 10 ** 6,
                                   "stop.max_travel": 1e3})
    others = [[18.0, 6.0, 0.0], [30.0, 6.0, 0.0]]
    rows = []
    for k in (1, 2, 3):
        scene = base.replace({"digger.others": others[: k - 1]})
        jaxdig.run(scene, 1, seed=args.seed + 99, strategy="map", workers=1, max_bumps=3)
        t0 = time.perf_counter()
        ds = jaxdig.run(scene, args.realisations, seed=args.seed, strategy="map", workers=1,
                        max_bumps=args.bumps)
        wall = time.perf_counter() - t0
        bumps = int(ds.n_bumps.values.sum())
        steps = int(ds.total_steps.values.sum())
        rows.append({"diggers": k, "grains": scene.n_grains, "realisations": args.realisations,
                     "bumps": bumps, "wall_s": round(wall, 1),
                     "ms_per_bump": round(1e3 * wall / max(bumps, 1), 2),
                     "steps_per_bump": round(steps / max(bumps, 1), 1),
                     "us_per_step": round(1e6 * wall / max(steps, 1), 2)})
        print(rows[-1], flush=True)
    for row in rows:
        row["bump_cost_vs_one"] = round(row["ms_per_bump"] / rows[0]["ms_per_bump"], 2)
        row["step_cost_vs_one"] = round(row["us_per_step"] / rows[0]["us_per_step"], 2)
    name = "diggers" + (f"_{args.name}" if args.name else "")
    write_tables(name, rows, {**machine_info(), "command": "python benchmarks/diggers.py "
                              + " ".join(argv if argv is not None else sys.argv[1:])})


if __name__ == "__main__":
    main()
