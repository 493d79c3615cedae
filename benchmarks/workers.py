"""Both CPU cores for one ensemble: ``run(..., workers=W)`` against one
process, on the default relaxer of a paper scene (issue 4).

On the CPU backend one process runs one compiled loop at a time, so an
ensemble in one process uses one core whatever the strategy; ``workers``
runs contiguous groups of realisations in processes of their own at once
(:func:`jaxdig.engine.run_groups`). For each worker count the ensemble is
run twice, to ``--bumps`` and to ``--bumps + --extra`` bumps, from the same
packings; the difference of the two wall times over the difference of
their realisation-steps is the cost of a step with compile, start-up and
the first bumps taken out. Rows: wall times, realisation-steps, us per
realisation-step, bumps per second, and the speed-up over one process.

Writes ``results/workers.{json,md}``.

    python benchmarks/workers.py                     # about 5 minutes
    python benchmarks/workers.py --workers 1,2 --bumps 10 --extra 60
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, write_tables  # noqa: E402


def timed_run(scene, packings, n, bumps, workers):
    from jaxdig.engine import run
    t0 = time.perf_counter()
    ds = run(scene, n, seed=0, max_bumps=bumps, packings=packings, workers=workers)
    wall = time.perf_counter() - t0
    return wall, int(ds.total_steps.values.sum()), int(ds.n_bumps.values.sum())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--realisations", type=int, default=10)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--bumps", type=int, default=10, help="bumps of the short run")
    ap.add_argument("--extra", type=int, default=60, help="bumps the long run adds")
    args = ap.parse_args()

    import jaxdig
    scene = jaxdig.preset(args.scene)
    packings = jaxdig.make_packings(scene, indices=list(range(args.realisations)), seed=0)
    rows = []
    for w in (int(x) for x in args.workers.split(",")):
        short = timed_run(scene, packings, args.realisations, args.bumps, w)
        long = timed_run(scene, packings, args.realisations, args.bumps + args.extra, w)
        steps = long[1] - short[1]
        seconds = long[0] - short[0]
        rows.append({"workers": w, "realisations": args.realisations,
                     "wall_short_s": short[0], "wall_long_s": long[0],
                     "extra_realisation_steps": steps, "extra_bumps": long[2] - short[2],
                     "us_per_realisation_step": 1e6 * seconds / steps,
                     "bumps_per_s": (long[2] - short[2]) / seconds})
        print(rows[-1], flush=True)
    base = rows[0]["us_per_realisation_step"]
    for r in rows:
        r["speedup_vs_first_row"] = base / r["us_per_realisation_step"]
    write_tables("workers", rows, {"scene": args.scene, "relaxer": scene.relax.method,
                                   **machine_info(),
                                   "command": "python benchmarks/workers.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
