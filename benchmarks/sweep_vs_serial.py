"""A sweep on a local Dask cluster against the same points one after
another in one process (issue 31).

Runs ``benchmarks/sweeps/phi_recess.toml`` (or ``--sweep FILE``) with
:func:`jaxdig.sweep` on a ``LocalCluster`` of ``--workers`` single-threaded
worker processes, then every point again with :func:`jaxdig.run` in this
process, one after another; checks that each point's numbers are the same
bit for bit, and writes both wall times (compiles included: the persistent
compile cache is off for both, so neither serves the other) and the
sweep's Table I columns per point to ``results/sweep_<name>.{json,md}``.

    python benchmarks/sweep_vs_serial.py                 # about 10 minutes on 2 cores
    python benchmarks/sweep_vs_serial.py --sweep my.toml --workers 4
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ["JAXDIG_COMPILE_CACHE"] = "0"   # (before JAX: the workers inherit it)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, machine_info, write_tables  # noqa: E402

HERE = Path(__file__).resolve().parent
COMPARED = ("digger_position", "relax_steps", "final_positions", "n_push", "bump_kind", "n_bumps")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default=str(HERE / "sweeps" / "phi_recess.toml"))
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--out", default=None, help="the sweep's directory (default: a temporary one)")
    args = ap.parse_args()

    import numpy as np

    import jaxdig
    from jaxdig import analysis, results, sweeps

    spec = sweeps.load_spec(args.sweep)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="jaxdig_sweep_"))
    if out.exists() and any(out.glob("*.nc")):
        raise SystemExit(f"{out}: holds results already; the timing needs an empty directory")
    t0 = time.perf_counter()
    report = jaxdig.sweep(spec, out, workers=args.workers, progress=True)
    sweep_s = time.perf_counter() - t0
    if report.failed:
        raise SystemExit(f"failed points: {report.failed}")

    serial_s, rows = 0.0, []
    for p in spec.points():
        t1 = time.perf_counter()
        alone = jaxdig.run(spec.scene_at(p), spec.realisations, spec.seed, workers=1)
        dt = time.perf_counter() - t1
        serial_s += dt
        swept = results.load(out / f"{sweeps.point_name(p)}.nc")
        same = all(np.array_equal(swept[v].values, alone[v].values, equal_nan=True)
                   for v in COMPARED)
        rows.append({"point": sweeps.point_name(p), "serial_s": dt, "bit_identical": same,
                     "bumps": int(alone.n_bumps.sum()), "steps": int(alone.total_steps.sum())})
    tab = sweeps.sweep_table(out)
    text = analysis.render_table(tab, markdown=True, paper=False)
    meta = {**machine_info(), "sweep": args.sweep, "points": len(rows),
            "realisations": spec.realisations, "workers": args.workers,
            "sweep_wall_s": sweep_s, "serial_wall_s": serial_s, "speedup": serial_s / sweep_s,
            "all_bit_identical": all(r["bit_identical"] for r in rows),
            "command": "python benchmarks/sweep_vs_serial.py " + " ".join(sys.argv[1:])}
    name = f"sweep_{spec.name}"
    write_tables(name, rows, meta)
    with open(RESULTS / f"{name}.md", "a") as f:
        f.write("\n## The sweep's table (jaxdig analyze DIR)\n\n" + text)
    print(f"sweep {sweep_s:.1f} s on {args.workers} workers, serial {serial_s:.1f} s, "
          f"x{serial_s / sweep_s:.2f}; bit-identical: {meta['all_bit_identical']}")
    print(text)
    if not args.out:
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
