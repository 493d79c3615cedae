"""What an automated attempt costs against a numerical push, and what the
forward move's sub-moves change (docs/model.md §5.3).

Each row runs ``R`` realisations of a scene for ``B`` bumps in one process
(``strategy=map``, one worker, after a warm-up run that compiles), and
reports the wall time per push (numerical) or per attempt (automated: a
forward move and a retreat, two relaxations), the relaxation steps per
bump by move, ejections per 1,000 pushes or attempts and the advance per
push or attempt (straight line, d_s). Rows: ``paper-0.762`` (numerical, the
presets' drag), ``automated-0.762`` with ``protocol.forward_moves`` 1 (the
default) and 3.

    python benchmarks/automated.py                 # R 4, B 2,000: ~10 min
    python benchmarks/automated.py --realisations 2 --bumps 300 --name automated_short

Writes ``results/automated[_NAME].{json,md}``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info, write_tables  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=4)
    ap.add_argument("--bumps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)

    import jaxdig
    from jaxdig.scene import preset
    from jaxdig.status import BumpKind, MovePhase

    rows_in = [("paper-0.762", preset("paper-0.762")),
               ("automated-0.762", preset("automated-0.762")),
               ("automated-0.762, forward_moves 3",
                preset("automated-0.762").replace({"protocol.forward_moves": 3}))]
    rows = []
    for label, scene in rows_in:
        jaxdig.run(scene, 1, seed=args.seed + 99, strategy="map", workers=1, max_bumps=5)
        t0 = time.perf_counter()
        ds = jaxdig.run(scene, args.realisations, seed=args.seed, strategy="map", workers=1,
                        max_bumps=args.bumps)
        wall = time.perf_counter() - t0
        pushes = int(ds.n_push_total.values.sum())
        kind = ds.bump_kind.values
        steps = ds.relax_steps.values
        row = {"scene": label, "realisations": args.realisations, "bumps": args.bumps,
               "wall_s": round(wall, 1), "pushes_or_attempts": pushes,
               "ms_per_push_or_attempt": round(1e3 * wall / max(pushes, 1), 2),
               "ejected_per_1000": round(1e3 * float(ds.n_eject_total.values.sum())
                                         / max(pushes, 1), 2)}
        moved = ds.final_digger_position.values - ds.initial_digger_position.values
        row["advance_per_push_or_attempt_d_s"] = round(
            float(np.linalg.norm(moved, axis=-1).sum()) / max(pushes, 1), 4)
        if "bump_phase" in ds:
            phase = ds.bump_phase.values
            row["steps_forward"] = round(float(steps[phase == MovePhase.FORWARD].mean()), 1)
            row["steps_retreat"] = round(float(steps[phase == MovePhase.RETREAT].mean()), 1)
        else:
            row["steps_forward"] = round(float(steps[kind == BumpKind.PUSH].mean()), 1)
            row["steps_retreat"] = "-"
        rows.append(row)
        print(row, flush=True)
    base = rows[0]["ms_per_push_or_attempt"]
    for row in rows:
        row["cost_vs_push"] = round(row["ms_per_push_or_attempt"] / base, 2)
    name = "automated" + (f"_{args.name}" if args.name else "")
    write_tables(name, rows, {**machine_info(), "command": "python benchmarks/automated.py "
                              + " ".join(argv if argv is not None else sys.argv[1:])})


if __name__ == "__main__":
    main()
