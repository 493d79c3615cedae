"""One Table I row end to end (issue 4): a paper scene's ensemble with the
default relaxer, run to SPEC 5's stop rules, timed from the call to the
results dataset (packings, compiles and set-up included).

The run is ``jaxdig.run(scene, R, seed, strategy=..., workers=W)``, the same
as ``jaxdig run --scene SCENE --realisations R --workers W --strategy map``.
The numba loop of ``step_throughput`` runs first, in the same process, as a
yardstick of the machine's speed at the time (this machine's speed has
drifted by up to ~8x between days). Rows: one per realisation (bumps,
pushes, ejections, travel along the heading in d_s, steps, why it stopped) and one for the ensemble
(wall time, the dataset's own compute time, realisation-steps, us per
realisation-step of wall time, the numba yardstick); the Table I row of the
run beside the paper's is written after the table.

``--scene`` takes a comma-separated list (``--scene all``: the four
simulation rows, paper-0.762, paper-0.762-pbc, paper-0.686, paper-0.610),
run one after another, each timed end to end; the ensemble rows then add
the whole table's wall time. ``--set FIELD=VALUE`` (repeatable) changes a
scene field of every row, e.g. ``--set relax.dt=0.3``; a row named
``NAME+spec`` (``paper-0.762+spec``) runs that preset at SPEC's reading.

Writes ``results/table_row[_NAME].{json,md}``; ``--out FILE.nc`` keeps the
results file (``jaxdig analyze FILE.nc`` prints the row again; with several
rows, ``FILE.nc`` becomes ``FILE.<scene>.nc``).

    python benchmarks/table_row.py                       # paper-0.762 x 10, ~15-25 min
    python benchmarks/table_row.py --realisations 2 --max-bumps 200 --name short
    python benchmarks/table_row.py --scene all --name table1
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import bench_preset, RESULTS, machine_info, parse_sets, write_tables  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762",
                    help="a preset, a comma-separated list, or 'all' (the four simulation rows)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="change a scene field of every row (repeatable)")
    ap.add_argument("--realisations", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--strategy", default="map")
    ap.add_argument("--max-bumps", type=int, default=None)
    ap.add_argument("--numba-steps", type=int, default=20_000)
    ap.add_argument("--out", default=None, help="keep the results file here")
    ap.add_argument("--name", default=None, help="results/table_row_NAME.{json,md}")
    args = ap.parse_args(argv)

    import jaxdig
    from jaxdig import analysis
    from step_throughput import numba_rows

    names = ALL_ROWS if args.scene == "all" else args.scene.split(",")
    changes = parse_sets(args.set)
    scenes = {n: bench_preset(n).replace(changes) for n in names}
    yard = numba_rows(scenes[names[0]],
                      jaxdig.make_packings(scenes[names[0]], indices=[0], seed=args.seed),
                      args.numba_steps)
    print(yard, flush=True)
    rows, runs, total = [], {}, 0.0
    for name, scene in scenes.items():
        t0 = time.perf_counter()
        ds = jaxdig.run(scene, args.realisations, args.seed, strategy=args.strategy,
                        max_bumps=args.max_bumps, workers=args.workers)
        wall = time.perf_counter() - t0
        total += wall
        runs[name] = ds
        if args.out:
            out = Path(args.out)
            ds.to_netcdf(out if len(names) == 1 else out.with_suffix(f".{name}.nc"))
        steps = int(ds.total_steps.sum())
        for r in range(ds.sizes["realisation"]):
            one = ds.isel(realisation=r)
            rows.append({"what": f"{name} realisation {int(ds.realisation[r])}",
                         "bumps": int(one.n_bumps), "pushes": int(one.n_push_total),
                         "ejections": int(one.n_eject_total), "travel_d_s": float(one.travel),
                         "steps": int(one.total_steps),
                         "steps_per_bump": float(one.total_steps) / max(1, int(one.n_bumps)),
                         "stop_reason": str(one.stop_reason.values)})
        rows.append({"what": f"{name} ensemble, {args.workers} worker(s), {args.strategy}",
                     "bumps": int(ds.n_bumps.sum()), "pushes": int(ds.n_push_total.sum()),
                     "ejections": int(ds.n_eject_total.sum()), "steps": steps,
                     "steps_per_bump": steps / max(1, int(ds.n_bumps.sum())),
                     "wall_s": wall, "dataset_wall_s": float(ds.wall_time),
                     "us_per_realisation_step_wall": 1e6 * wall / max(1, steps),
                     "numba_us_per_step": yard["us_per_realisation_step"]})
        print(rows[-1], flush=True)
    if len(names) > 1:
        rows.append({"what": f"the {len(names)} rows, one after another", "wall_s": total})
    name = "table_row" + (f"_{args.name}" if args.name else "")
    command = "python benchmarks/table_row.py " + " ".join(sys.argv[1:] if argv is None else argv)
    write_tables(name, rows, {"scenes": ",".join(names), "changes": str(changes),
                              "realisations": args.realisations, "seed": args.seed,
                              **machine_info(), "command": command})
    table = analysis.render_table(analysis.table(runs))
    with open(RESULTS / f"{name}.md", "a") as fh:
        fh.write("\nTable I of this run (`jaxdig.analysis`), beside the paper's:\n\n" + table + "\n")
    print(table)


#: Table I's simulation rows
ALL_ROWS = ["paper-0.762", "paper-0.762-pbc", "paper-0.686", "paper-0.610"]


if __name__ == "__main__":
    main()
