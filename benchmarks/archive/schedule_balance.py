"""How evenly do ten realisations share two workers? (issue 4: the per-step
target's ensemble runs on ``workers=2``.)

``run_groups`` runs each realisation as one task, taken in order by
whichever worker is free, so a run ends when its busiest worker does. This
replays that schedule on the step counts of finished runs (no timing: a
step is taken to cost the same everywhere) and prints, for the first B
bumps of every realisation, the busiest worker's steps over an even split
of all steps: the factor by which the unequal tasks alone stretch the
run's wall time over what the two cores could give. The realisations
cannot be split (each bump starts from the last), so the even split is a
bound no schedule of whole realisations need reach.

Reads the runs kept in ``benchmarks/runs/spec2000/`` (10 x 2,000 paper-0.762
bumps, SPEC's damped Verlet and the default relaxer) unless given others;
writes ``results/schedule_balance.{json,md}``.

    python benchmarks/archive/schedule_balance.py                  # a few seconds
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, _steps
from _common import machine_info, write_tables  # noqa: E402

from jaxdig._engine.pool import busiest_over_even  # noqa: E402

RUNS = Path(__file__).resolve().parent / "runs" / "spec2000"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*", help="result files (.nc); default: benchmarks/runs/spec2000/*.nc")
    ap.add_argument("--bumps", default="21,200,2000", help="first B bumps of every realisation")
    ap.add_argument("--workers", default="2")
    args = ap.parse_args()

    import xarray as xr

    files = [Path(f) for f in args.runs] or sorted(RUNS.glob("*.nc"))
    if not files:
        raise SystemExit(f"no runs given and none in {RUNS}")
    rows = []
    for f in files:
        with xr.open_dataset(f) as ds:
            steps = ds.relax_steps.values
            method = ds.attrs.get("scene.relax.method", "?")
        steps = np.where(steps > 0, steps, 0)
        for b in (int(x) for x in args.bumps.split(",")):
            per_task = steps[:, :b].sum(axis=1).astype(float)
            for w in (int(x) for x in args.workers.split(",")):
                rows.append({"run": f.stem, "relaxer": method, "realisations": len(per_task),
                             "bumps": b, "workers": w,
                             "task_steps_min_over_mean": float(per_task.min() / per_task.mean()),
                             "task_steps_max_over_mean": float(per_task.max() / per_task.mean()),
                             "busiest_worker_over_even_split": busiest_over_even(per_task, w)})
                print(rows[-1], flush=True)
    write_tables("schedule_balance", rows, {
        **machine_info(), "command": "python benchmarks/archive/schedule_balance.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
