"""One Table I row end to end (issue 4): a paper scene's ensemble with the
default relaxer, run to docs/model.md §5's stop rules, timed from the call to the
results dataset (packings, compiles and set-up included).

The run is ``jaxdig.run(scene, R, seed, strategy=..., workers=W)``, the same
as ``jaxdig run --scene SCENE --realisations R --workers W --strategy map``.
The numba loop of ``step_throughput`` runs first and again after the last
row, in the same process, as a yardstick of the machine's speed at either
end (this machine's speed has drifted by up to ~8x between days, and by
~1.5x within minutes). Rows: one per realisation (bumps,
pushes, ejections, travel along the heading in d_s, steps, why it stopped) and one for the ensemble
(wall time, the dataset's own compute time, realisation-steps, us per
realisation-step of wall time, the numba yardstick at the start and at
the end); the Table I row of the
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

``--together`` runs every row's realisations as tasks of one pool of
``--workers`` processes (:func:`run_together`): no core waits for a row's
slowest realisation, and each row reports when its last realisation
ended.

    python benchmarks/table_row.py                       # paper-0.762 x 10, ~15-25 min
    python benchmarks/table_row.py --realisations 2 --max-bumps 200 --name short
    python benchmarks/table_row.py --scene all --name table1
    python benchmarks/table_row.py --scene all --together --name table1_presets
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import RESULTS, machine_info, parse_sets, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)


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
    ap.add_argument("--together", action="store_true",
                    help="every row's realisations as tasks of one pool of --workers processes "
                         "(rows in the order given, each started once the one before has handed "
                         "over its tasks): a row's wall time is then from its start to its last "
                         "realisation's end, and the rows overlap")
    ap.add_argument("--out", default=None, help="keep the results file here")
    ap.add_argument("--name", default=None, help="results/table_row_NAME.{json,md}")
    args = ap.parse_args(argv)

    import jaxdig
    from jaxdig import analysis
    from _steps import numba_rows

    names = ALL_ROWS if args.scene == "all" else args.scene.split(",")
    changes = parse_sets(args.set)
    scenes = {n: preset(n).replace(changes) for n in names}
    yard_packing = jaxdig.make_packings(scenes[names[0]], indices=[0], seed=args.seed)
    yard = numba_rows(scenes[names[0]], yard_packing, args.numba_steps)
    print(yard, flush=True)
    rows, runs, total = [], {}, 0.0
    run = lambda scene, executor=None: jaxdig.run(
        scene, args.realisations, args.seed, strategy=args.strategy, max_bumps=args.max_bumps,
        workers=args.workers, executor=executor)
    if args.together:
        t_all = time.perf_counter()
        together = run_together(run, scenes, args.realisations, args.workers)
        total = time.perf_counter() - t_all
    for name, scene in scenes.items():
        if args.together:
            ds, wall = together[name]
        else:
            t0 = time.perf_counter()
            ds = run(scene)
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
    # the yardstick again once the rows are done: the machine's speed drifts
    # within a run, so the record has it at both ends
    yard_end = numba_rows(scenes[names[0]], yard_packing, args.numba_steps)
    for row in rows:
        if "numba_us_per_step" in row:
            row["numba_us_per_step_end"] = yard_end["us_per_realisation_step"]
    if len(names) > 1:
        how = "on one pool" if args.together else "one after another"
        rows.append({"what": f"the {len(names)} rows, {how}", "wall_s": total})
    name = "table_row" + (f"_{args.name}" if args.name else "")
    command = "python benchmarks/table_row.py " + " ".join(sys.argv[1:] if argv is None else argv)
    write_tables(name, rows, {"scenes": ",".join(names), "changes": str(changes),
                              "realisations": args.realisations, "seed": args.seed,
                              **machine_info(), "command": command})
    table = analysis.render_table(analysis.table(runs))
    with open(RESULTS / f"{name}.md", "a") as fh:
        fh.write("\nTable I of this run (`jaxdig.analysis`), beside the paper's:\n\n" + table + "\n")
    print(table)


class _Handover:
    """A pool's ``submit`` that counts the tasks handed over, so that the
    next row starts only after this one's are queued (the pool takes its
    tasks first come, first served)."""

    def __init__(self, pool, expected: int):
        import threading
        self.pool, self.expected, self.count = pool, expected, 0
        self.queued = threading.Event()

    def submit(self, *a, **k):
        future = self.pool.submit(*a, **k)
        self.count += 1
        if self.count >= self.expected:
            self.queued.set()
        return future


def run_together(run, scenes: dict, realisations: int, workers: int) -> dict:
    """Every row's realisations as tasks on one pool of ``workers`` spawned
    processes (``realisations`` tasks a row), the rows handed over in
    order (the longest first, as in :data:`ALL_ROWS`), each row's
    ``jaxdig.run`` waiting in a thread of its own. A worker whose row is
    done goes on with the next row's tasks instead of waiting for the
    slowest realisation. The workers share a persistent compilation cache
    in a fresh temporary folder (:mod:`jaxdig._compile_cache`), so a scene
    one has compiled is loaded by the other when it comes to that scene;
    nothing is kept from an earlier run. Returns ``{name: (dataset,
    seconds from the start of the table to the row's last result)}``."""
    import multiprocessing
    import tempfile
    import threading
    from concurrent.futures import ProcessPoolExecutor

    from jaxdig import _compile_cache

    out, errors, threads = {}, {}, []
    cache = tempfile.TemporaryDirectory(prefix="jaxdig-table-xla-")
    saved = {k: os.environ.get(k) for k in ("JAXDIG_COMPILE_CACHE", "JAX_COMPILATION_CACHE_DIR")}
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    os.environ["JAXDIG_COMPILE_CACHE"] = cache.name
    _compile_cache.enable()  # (the spawned workers read it from the environment)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))

    def one(name, scene, handover):
        t0 = time.perf_counter()
        try:
            ds = run(scene, executor=handover)
            out[name] = (ds, time.perf_counter() - t0)
        except BaseException as err:  # noqa: BLE001 (reported below, with the row's name)
            errors[name] = err
            handover.queued.set()

    try:
        for name, scene in scenes.items():
            handover = _Handover(pool, realisations)
            t = threading.Thread(target=one, args=(name, scene, handover))
            t.start()
            threads.append(t)
            handover.queued.wait()
        for t in threads:
            t.join()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        cache.cleanup()
    if errors:
        name, err = next(iter(errors.items()))
        raise SystemExit(f"--together: row {name} failed: {err}")
    return out


#: Table I's simulation rows
ALL_ROWS = ["paper-0.762", "paper-0.762-pbc", "paper-0.686", "paper-0.610"]


if __name__ == "__main__":
    main()
