"""How the neighbour list of a big packing is built: all pairs, jax-md's
cell list as it allocates it, or the model's one cell grid
(:class:`jaxdig.physics.neighbors.CellGrid`).

For square periodic boxes of side L (phi 0.762, the presets' drag 5/30,
the digger at 0.35 L), one realisation runs to ``--last`` bumps twice in
one process, each build in a process of its own. The first run gives the
wall time and steps per bump of bumps ``--first .. --last`` (compile and
set-up left out, as ``sleeping.py`` measures them); the second run's
set-up, the time before its first timed bump, is what a new run in a warm
process pays: with jax-md's own cell list each allocation makes a new
cell-list function, a static field of the list, so each run (and each grown
list) compiles its chunk again.

    python benchmarks/cell_list.py
    python benchmarks/cell_list.py --sides 45,60 --last 40

Writes ``results/cell_list.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _common import machine_info, write_tables  # noqa: E402

BUILDS = ("all-pairs", "jax-md cells", "cell grid")


def one(side: float, build: str, first: int, last: int) -> dict:
    """(in the child process) the two runs of one build."""
    import jaxdig.physics.neighbors as nb
    import sleeping as sb
    from jaxdig.packing import make_packings

    if build == "all-pairs":
        nb.CELL_LIST_MIN_GRAINS = 10 ** 9
    else:
        nb.CELL_LIST_MIN_GRAINS = 0
        if build == "jax-md cells":
            nb.make_cell_list = lambda scene, cell_box: None
    base = sb.scene_of(side, "periodic", last, False)
    packings = make_packings(base, indices=[0], seed=0)
    scene = base.replace({"numerics.chunk_steps": 2000})
    out = {"side": side, "grains": base.n_grains, "build": build}
    for run in (1, 2):
        wall, bumps, steps, before, _ = sb.timed_run(scene, packings, first)
        if run == 1:
            out.update(ms_per_bump=1e3 * wall / max(bumps, 1), steps_per_bump=steps / max(bumps, 1),
                       us_per_step=1e6 * wall / max(steps, 1), bumps_timed=bumps)
        else:
            out["second_run_set_up_s"] = before
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sides", default="30,45,60,90")
    ap.add_argument("--first", type=int, default=6)
    ap.add_argument("--last", type=int, default=36)
    ap.add_argument("--name", default="cell_list")
    ap.add_argument("--child", nargs=2, metavar=("SIDE", "BUILD"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(one(float(args.child[0]), args.child[1], args.first, args.last)))
        return
    command = "python benchmarks/cell_list.py " + " ".join(sys.argv[1:])
    rows = []
    for side in args.sides.split(","):
        for build in BUILDS:
            res = subprocess.run([sys.executable, __file__, "--child", side, build,
                                  "--first", str(args.first), "--last", str(args.last)],
                                 capture_output=True, text=True, check=True)
            rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
            print(rows[-1], flush=True)
    write_tables(args.name, rows, {**machine_info(), "command": command})


if __name__ == "__main__":
    main()
