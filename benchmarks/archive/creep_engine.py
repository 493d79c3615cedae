"""The whole engine with the Euler creep against the Chebyshev creep
(``relax.creep_stages``), and with the creep starting at different levels
(``relax.creep_switch``), runs alternating in one process so that the
machine's drift hits all alike (issue 4).

The Chebyshev step takes s force evaluations over ~0.97 s^2 creep_dt of
overdamped time, so it needs fewer steps per push than the Euler creep, but
each stage carries more arithmetic and state, and an earlier creep shifts
the mix of damped, creep and FIRE steps: only the whole engine's time per
bump says what a setting buys.

Each setting is an :class:`jaxdig._engine.Engine` compiled by a first run
that is not kept; then ``--repeats`` rounds of one run per setting,
``--realisations`` realisations to ``--bumps`` bumps from the same
packings (same pushes while the outcomes agree). Rows: the compiled
chunks' time alone (``chunk_s``, ``RunState.wall_time``, through
``neighbor_format.engine_round``) and the run's wall time with its set-up
(``wall_s``: lists, lanes), realisation-steps, bumps, microseconds per
realisation-step and milliseconds per realisation-bump (both of
``chunk_s``, so the set-up each run repeats does not enter them).

Writes ``results/<--name>.{json,md}``.

    python benchmarks/archive/creep_engine.py                 # about 3 minutes
    python benchmarks/archive/creep_engine.py --stages 3 --creep-switches 1e-7,1e-6 --name creep_switch_engine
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
    ap.add_argument("--stages", default="1,3")
    ap.add_argument("--realisations", type=int, default=4)
    ap.add_argument("--bumps", type=int, default=14)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--creep-switches", default=None,
                    help="comma-separated relax.creep_switch values (default: the scene's)")
    ap.add_argument("--name", default="creep_engine", help="results file name")
    args = ap.parse_args()

    import jaxdig
    from jaxdig._engine.driver import Engine
    base = preset(args.scene).replace({"stop.max_bumps": args.bumps})
    n = args.realisations
    packings = jaxdig.make_packings(base, indices=list(range(n)), seed=0)
    stages = [int(x) for x in args.stages.split(",")]
    switches = ([float(x) for x in args.creep_switches.split(",")] if args.creep_switches
                else [base.relax.creep_switch])
    scenes = {(st, cs): base.replace({"relax.creep_stages": st, "relax.creep_switch": cs})
              for st in stages for cs in switches}
    engines = {key: Engine(sc, list(range(n)), 0, strategy="map", packings=packings)
               for key, sc in scenes.items()}
    for engine in engines.values():
        engine_round(engine)   # compile
    rows = []
    for rep in range(args.repeats):
        for (st, cs), engine in engines.items():
            rows.append({"round": rep + 1, "creep_stages": st, "creep_switch": cs,
                         **engine_round(engine)[0]})
            print(rows[-1], flush=True)
    write_tables(args.name, rows, {"scene": args.scene, "realisations": n, **machine_info(),
                                        "command": "python benchmarks/archive/creep_engine.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
