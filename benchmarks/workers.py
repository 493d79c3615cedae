"""Both CPU cores for one ensemble: ``run(..., workers=W)`` against one
process, on the default relaxer of a paper scene (issue 4).

On the CPU backend one process runs one compiled loop at a time, so an
ensemble in one process uses one core whatever the strategy; ``workers``
runs the realisations as tasks on that many processes at once
(:func:`jaxdig._engine.run_groups`). For each worker count the ensemble is
run twice, to ``--bumps`` and to ``--bumps + --extra`` bumps, from the same
packings; the difference of the two wall times over the difference of
their realisation-steps is the cost of a step with compile, start-up and
the first bumps taken out. Rows: wall times, realisation-steps, us per
realisation-step, bumps per second, the speed-up over one process, and the
wall time of one Table I row at that rate (``EXPECTED_BUMPS`` bumps per
realisation x the measured steps per bump x us per realisation-step x
realisations). The numba loop of ``step_throughput`` runs first, in the
same process, and the bump's cost is compared with it: the SPEC baseline's
``--spec-steps`` steps per push (``accuracy_cost``) at numba's speed
against the measured steps per bump at jaxdig's.

``--method verlet`` runs the scene's damped Verlet (SPEC's relaxation,
``relax.dt`` 0.05) instead of the default relaxer: the issue's per-step
target is stated for it (damped Verlet, 10 realisations, x64, <= 4 us per
realisation-step and >= 1.5x faster than the numba loop). The numba loop
then runs before the first row and after every row, and each row is
compared with the mean of the loops just before and after it (this
machine's speed drifts by up to ~2x within minutes).

``--stages`` runs each worker count with each ``relax.creep_stages``
(1: the Euler creep; s > 1: the s-stage Chebyshev creep), so that their
steps per bump and cost per step come from the same run.

Writes ``results/workers.{json,md}``.

    python benchmarks/workers.py                     # about 6 minutes
    python benchmarks/workers.py --workers 1,2 --bumps 10 --extra 100
    python benchmarks/workers.py --method verlet --workers 2 --bumps 1 --extra 4 --name workers_verlet
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)


def timed_run(scene, packings, n, bumps, workers):
    from jaxdig import run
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
    ap.add_argument("--extra", type=int, default=100, help="bumps the long run adds")
    ap.add_argument("--stages", default=None,
                    help="comma-separated relax.creep_stages to run each worker count with "
                         "(default: the scene's)")
    ap.add_argument("--spec-steps", type=float, default=87_770,
                    help="steps per push of the SPEC baseline (accuracy_cost)")
    ap.add_argument("--method", default=None, choices=("verlet",),
                    help="verlet: SPEC's damped Verlet at dt 0.05 (default: the scene's relaxer)")
    ap.add_argument("--name", default="workers", help="results/NAME.{json,md}")
    args = ap.parse_args()

    import jaxdig
    from jaxdig._engine.progress import EXPECTED_BUMPS
    from _steps import numba_rows
    scene = preset(args.scene)
    if args.method == "verlet":
        scene = scene.replace({"relax.method": "verlet", "relax.dt": 0.05})
    packings = jaxdig.make_packings(scene, indices=list(range(args.realisations)), seed=0)
    numba = numba_rows(scene.replace({"relax.method": "verlet", "relax.dt": 0.05}), packings, 20_000)
    numba_bump_s = args.spec_steps * numba["us_per_realisation_step"] * 1e-6
    first_numba_us = numba["us_per_realisation_step"]
    print(numba, flush=True)
    bumps = EXPECTED_BUMPS.get(args.scene, scene.stop.max_bumps)
    rows = []
    stages = [int(x) for x in args.stages.split(",")] if args.stages else [scene.relax.creep_stages]
    for w, st in ((int(x), st) for x in args.workers.split(",") for st in stages):
        sc = scene.replace({"relax.creep_stages": st})
        short = timed_run(sc, packings, args.realisations, args.bumps, w)
        long = timed_run(sc, packings, args.realisations, args.bumps + args.extra, w)
        steps = long[1] - short[1]
        seconds = long[0] - short[0]
        n_bumps = long[2] - short[2]
        us = 1e6 * seconds / steps
        rows.append({"workers": w, "creep_stages": st, "realisations": args.realisations,
                     "wall_short_s": short[0], "wall_long_s": long[0],
                     "extra_realisation_steps": steps, "extra_bumps": n_bumps,
                     "steps_per_bump": steps / n_bumps, "us_per_realisation_step": us,
                     "bumps_per_s": n_bumps / seconds,
                     "bump_cheaper_than_numba": numba_bump_s / (steps / n_bumps * us * 1e-6),
                     "table1_row_h": bumps * steps / n_bumps * us * 1e-6 * args.realisations / 3600})
        if args.method == "verlet":
            # the numba loop after every row, so that each row is compared
            # with the mean of the loop just before and just after it
            after = numba_rows(scene, packings, 20_000)
            before_us, after_us = numba["us_per_realisation_step"], after["us_per_realisation_step"]
            rows[-1]["numba_us_before_after"] = f"{before_us:.2f} / {after_us:.2f}"
            rows[-1]["speedup_vs_numba"] = 0.5 * (before_us + after_us) / us
            numba = after
        print(rows[-1], flush=True)
    base = rows[0]["us_per_realisation_step"]
    for r in rows:
        r["speedup_vs_first_row"] = base / r["us_per_realisation_step"]
    write_tables(args.name, rows, {"scene": args.scene, "relaxer": scene.relax.method,
                                   "numba_us_per_step_first": first_numba_us,
                                   "spec_steps_per_push": args.spec_steps,
                                   "expected_bumps": bumps,
                                   **machine_info(),
                                   "command": "python benchmarks/workers.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
