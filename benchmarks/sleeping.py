"""Sleeping grains (``sleep.enabled``, docs/model.md §5.5): the cost per
push against the box's side with and without, and the accuracy against
the full integration from the same pre-bump states.

1. Cost. For square boxes of side L (phi 0.762, walls and periodic, the
   presets' drag 5/30 held fixed, the digger at 0.35 L), one realisation
   (its packing made once) runs to ``--first`` bumps and, in another
   process-warm call, to ``--last`` (each twice, the least time kept), with
   sleeping off and on in turn; the
   difference gives the wall time and the steps per bump of bumps
   ``first .. last`` (compile and set-up taken out), and the engine's
   bump kinds and relaxed digger positions of the two runs are compared.
2. Accuracy. Along a trajectory of the full integration (``--acc-bumps``
   bumps from ``--acc-realisations`` packings at side 30), every bumped
   (pre-relaxation) state is relaxed again with sleeping on: the one-bump
   error is the relaxed digger's distance from the full integration's, as
   ``accuracy_cost.py`` measures it.

    python benchmarks/sleeping.py
    python benchmarks/sleeping.py --sides 30,45 --last 16 --acc-bumps 10

Writes ``results/sleeping.{json,md}``, ``results/sleeping_accuracy.{json,md}``
and ``results/sleeping.png`` (ms per push against the box's side, off and on).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _relaxbench as rb  # noqa: E402
from _common import RESULTS, machine_info, timed_engine, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402


def scene_of(side: float, boundary: str, last: int, sleep: bool):
    row = "paper-0.762-pbc" if boundary == "periodic" else "paper-0.762"
    return preset(row).replace({"container.length": side, "container.width": side,
                                "stop.max_bumps": last, "sleep.enabled": sleep})


def timed_run(scene, packings, first):
    """One realisation in one engine, chunk by chunk (``numerics.chunk_steps``
    small): the wall time and steps from the first chunk that ends past
    bump ``first`` to the end (the compile and the first bumps left out;
    one engine, so its program compiles once), and the records."""
    from jaxdig._engine.driver import Engine

    engine = Engine(scene, [0], 0, strategy="map", packings=packings)
    wall, bumps, _, steps, before, rec = timed_engine(engine, first)
    return wall, bumps, steps, before, rec


def measure(side, boundary, first, last):
    from jaxdig.packing import make_packings

    base = scene_of(side, boundary, last, False)
    packings = make_packings(base, indices=[0], seed=0)
    out = {"side": side, "boundary": boundary, "grains": base.n_grains}
    recs = {}
    for sleep in (False, True):
        scene = scene_of(side, boundary, last, sleep).replace({"numerics.chunk_steps": 2000})
        wall, bumps, steps, before, rec = timed_run(scene, packings, first)
        tag = "on" if sleep else "off"
        recs[tag] = rec
        out.update({f"ms_per_bump_{tag}": 1e3 * wall / max(bumps, 1),
                    f"steps_per_bump_{tag}": steps / max(bumps, 1),
                    f"us_per_step_{tag}": 1e6 * wall / max(steps, 1),
                    f"bumps_timed_{tag}": bumps, f"set_up_s_{tag}": before})
    kinds = [np.asarray(recs[t]["bump_kind"][0]) for t in ("off", "on")]
    pos = [np.asarray(recs[t]["digger_position"][0]) for t in ("off", "on")]
    n = min(len(kinds[0]), len(kinds[1]))
    out["same_kinds"] = bool(np.array_equal(kinds[0][:n], kinds[1][:n]))
    out["digger_apart_max"] = float(np.max(np.hypot(*(pos[0][:n] - pos[1][:n]).T)))
    out["speedup"] = out["ms_per_bump_off"] / max(out["ms_per_bump_on"], 1e-9)
    return out


def accuracy(boundary, realisations, bumps, side):
    """One-bump digger errors of sleeping against the full integration,
    from the full integration's own bumped states."""
    from jaxdig.packing import make_packings

    full = scene_of(side, boundary, 10 ** 6, False)
    sleepy = scene_of(side, boundary, 10 ** 6, True)
    idx = list(range(realisations))
    pk = make_packings(full, indices=idx, seed=0)
    diam = np.asarray(pk.diameters)
    zeros = np.zeros_like(np.asarray(pk.positions))
    state, _, _, _ = rb.relax_batch(full, pk.positions, zeros, diam, pk.digger_position,
                                    np.zeros((realisations, 2)))
    keys = rb.push_keys(0, idx)
    n_push = np.zeros(realisations, int)
    errors, kinds_same, t_full, t_on, steps_full, steps_on = [], 0, 0.0, 0.0, 0, 0
    for k in range(bumps):
        pos, dpos, captured = rb.apply_bumps(full, state, diam, keys, n_push)
        ref, s_ref, st_ref, sec_ref = rb.relax_batch(full, pos, state.vel, diam, dpos, state.dvel)
        got, s_got, st_got, sec_got = rb.relax_batch(sleepy, pos, state.vel, diam, dpos, state.dvel)
        if k > 0:
            t_full, t_on = t_full + sec_ref, t_on + sec_got
            steps_full, steps_on = steps_full + int(s_ref.sum()), steps_on + int(s_got.sum())
        e = np.hypot(*(ref.dpos - got.dpos).T)
        errors.extend(e.tolist())
        # the next bump's kind from either relaxed state
        _, _, cap_ref = rb.apply_bumps(full, ref, diam, keys, n_push + ~captured)
        _, _, cap_got = rb.apply_bumps(full, got, diam, keys, n_push + ~captured)
        kinds_same += int(np.sum(cap_ref == cap_got))
        n_push = n_push + (~captured).astype(int)
        state = ref
    errors = np.asarray(errors)
    return {"boundary": boundary, "side": side, "bumps": len(errors),
            "digger_error_mean": float(errors.mean()), "digger_error_max": float(errors.max()),
            "next_kind_same": f"{kinds_same}/{len(errors)}",
            "steps_full": steps_full, "steps_on": steps_on,
            "s_full": t_full, "s_on": t_on}


def figure(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    for boundary, mark in (("walls", "o"), ("periodic", "s")):
        sel = [r for r in rows if r["boundary"] == boundary]
        side = [r["side"] for r in sel]
        ax.plot(side, [r["ms_per_bump_off"] for r in sel], mark + "-", label=f"{boundary}, every grain")
        ax.plot(side, [r["ms_per_bump_on"] for r in sel], mark + "--", label=f"{boundary}, sleeping")
    ax.set(xlabel="box side L (d_s)", ylabel="wall time per bump (ms)", yscale="log",
           title="phi 0.762, one realisation")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sides", default="30,45,60,90")
    ap.add_argument("--boundaries", default="periodic,walls")
    ap.add_argument("--first", type=int, default=6)
    ap.add_argument("--last", type=int, default=66)
    ap.add_argument("--acc-realisations", type=int, default=2)
    ap.add_argument("--acc-bumps", type=int, default=30)
    ap.add_argument("--acc-side", type=float, default=30.0)
    ap.add_argument("--skip-cost", action="store_true")
    ap.add_argument("--name", default="sleeping")
    args = ap.parse_args()
    command = "python benchmarks/sleeping.py " + " ".join(sys.argv[1:])
    if not args.skip_cost:
        rows = []
        for boundary in args.boundaries.split(","):
            for side in (float(s) for s in args.sides.split(",")):
                rows.append(measure(side, boundary, args.first, args.last))
                print(rows[-1], flush=True)
        write_tables(args.name, rows, {**machine_info(), "command": command})
        figure(rows, RESULTS / f"{args.name}.png")
    if args.acc_bumps > 0:
        acc = []
        for boundary in args.boundaries.split(","):
            acc.append(accuracy(boundary, args.acc_realisations, args.acc_bumps, args.acc_side))
            print(acc[-1], flush=True)
        write_tables(f"{args.name}_accuracy", acc, {**machine_info(), "command": command})


if __name__ == "__main__":
    main()
