"""What an automated attempt costs against a numerical push, and what the
forward move's sub-moves change (docs/model.md §5.3).

Each row runs ``R`` realisations of a scene (the same packings for every
row, made once) in one engine (``strategy=map``, one process) to ``B``
bumps, and times it from the first chunk in which every realisation has
passed bump ``--first`` to the end, so compiling and making packings are
left out; the rows run in turn ``--repeats`` times and each keeps its least
time, so a change of load between rows does not decide their ratio. It
reports the wall time per push (numerical) or per attempt (automated: a
forward move and a retreat, two relaxations), relaxation steps per push or
attempt and per bump by move, µs per step, ejections per 1,000 pushes or
attempts and the advance per push or attempt (straight line, d_s). Rows:
``paper-0.762`` (numerical, the presets' drag), ``automated-0.762`` with
``protocol.forward_moves`` 1 (the default) and 3.

    python benchmarks/automated.py                 # R 4, B 2,000
    python benchmarks/automated.py --realisations 2 --bumps 300 --name automated_short

Writes ``results/automated[_NAME].{json,md}``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info, timed_engine, write_tables  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=4)
    ap.add_argument("--bumps", type=int, default=2000)
    ap.add_argument("--first", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)

    from jaxdig._engine.driver import Engine
    from jaxdig.packing import make_packings
    from jaxdig.scene import preset
    from jaxdig.status import BumpKind, MovePhase

    rows_in = [("paper-0.762", preset("paper-0.762")),
               ("automated-0.762", preset("automated-0.762")),
               ("automated-0.762, forward_moves 3",
                preset("automated-0.762").replace({"protocol.forward_moves": 3}))]
    indices = list(range(args.realisations))
    packings = make_packings(rows_in[0][1], indices=indices, seed=args.seed)
    best = {}
    for _ in range(args.repeats):
        for label, scene in rows_in:
            scene = scene.replace({"stop.max_bumps": args.bumps, "numerics.chunk_steps": 2000})
            engine = Engine(scene, indices, args.seed, strategy="map", packings=packings)
            wall, bumps, pushes, steps, _, rec = timed_engine(engine, args.first)
            got = (wall, bumps, pushes, steps, rec)
            print(label, "wall", round(got[0], 2), "bumps", got[1], "pushes", got[2], flush=True)
            if label not in best or got[0] < best[label][0]:
                best[label] = got
    rows = []
    for label, _ in rows_in:
        wall, bumps, pushes, steps, rec = best[label]
        kind, nsteps = np.asarray(rec["bump_kind"]), np.asarray(rec["relax_steps"])
        eject = np.asarray(rec["n_eject_total"]).sum()
        all_pushes = np.asarray(rec["n_push_total"]).sum()
        row = {"scene": label, "realisations": args.realisations, "bumps": args.bumps,
               "timed_s": round(wall, 2), "timed_bumps": int(bumps),
               "timed_pushes_or_attempts": int(pushes),
               "ms_per_push_or_attempt": round(1e3 * wall / max(pushes, 1), 2),
               "steps_per_push_or_attempt": round(steps / max(pushes, 1), 1),
               "us_per_step": round(1e6 * wall / max(steps, 1), 2),
               "ejected_per_1000": round(1e3 * float(eject) / max(all_pushes, 1), 2)}
        moved = np.asarray(rec["final_digger_position"]) - np.asarray(rec["initial_digger_position"])
        row["advance_per_push_or_attempt_d_s"] = round(
            float(np.linalg.norm(moved, axis=-1).sum()) / max(all_pushes, 1), 4)
        if "bump_phase" in rec:
            phase = np.asarray(rec["bump_phase"])
            row["steps_forward"] = round(float(nsteps[phase == MovePhase.FORWARD].mean()), 1)
            row["steps_retreat"] = round(float(nsteps[phase == MovePhase.RETREAT].mean()), 1)
        else:
            row["steps_forward"] = round(float(nsteps[kind == BumpKind.PUSH].mean()), 1)
            row["steps_retreat"] = "-"
        rows.append(row)
        print(row, flush=True)
    base = rows[0]
    for row in rows:
        row["cost_vs_push"] = round(row["ms_per_push_or_attempt"] / base["ms_per_push_or_attempt"], 2)
        row["steps_vs_push"] = round(row["steps_per_push_or_attempt"]
                                     / base["steps_per_push_or_attempt"], 2)
    name = "automated" + (f"_{args.name}" if args.name else "")
    write_tables(name, rows, {**machine_info(), "command": "python benchmarks/automated.py "
                              + " ".join(argv if argv is not None else sys.argv[1:])})


if __name__ == "__main__":
    main()
