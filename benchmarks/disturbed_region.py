"""How much of the box a push disturbs, against the box's side: the
measurement behind integrating only what is awake.

For square boxes of side L (phi 0.762, walls and periodic, the presets'
drag mu = 5/30 held fixed, the digger at 0.35 L), one realisation runs
to ``--first`` bumps and, in another process-warm call, to ``--last``; the
difference gives the wall time and the integration steps per bump of
bumps ``first .. last`` (compile and set-up taken out). Every relaxed
state of those bumps is kept (``numerics.frames_every = 1``), and per bump
the grains that moved more than ``--moved`` d_s since the bump before, or
that touch another body (grain, digger or wall) in the relaxed state,
are counted: the disturbed region (and apart, the grains that moved more
than 1e-3 d_s).

    python benchmarks/disturbed_region.py
    python benchmarks/disturbed_region.py --sides 30,45 --last 16

Writes ``results/disturbed_region.{json,md}`` and ``disturbed_region.png``
(the disturbed grains and the cost per bump against the box's side).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402


def scene_of(side: float, boundary: str, last: int):
    row = "paper-0.762-pbc" if boundary == "periodic" else "paper-0.762"
    return preset(row).replace({"container.length": side, "container.width": side,
                                "stop.max_bumps": last, "numerics.frames_every": 1})


def touching(scene, pos, diam, dpos) -> np.ndarray:
    """Per grain: whether it overlaps another grain, the digger (its full
    disk) or a wall in the relaxed state (a KD-tree over the grains)."""
    from scipy.spatial import cKDTree

    box = np.asarray(scene.box, float)
    periodic = scene.periodic
    p = np.mod(pos, box) if periodic else pos
    tree = cKDTree(p, boxsize=box if periodic else None)
    out = np.zeros(len(pos), bool)
    for i, j in tree.query_pairs(float(diam.max())):
        dr = p[i] - p[j]
        if periodic:
            dr -= box * np.round(dr / box)
        if np.hypot(*dr) < 0.5 * (diam[i] + diam[j]):
            out[i] = out[j] = True
    dd = pos - dpos
    if periodic:
        dd -= box * np.round(dd / box)
    out |= np.hypot(dd[:, 0], dd[:, 1]) < 0.5 * (scene.digger.diameter + diam)
    if not periodic:
        half = 0.5 * diam[:, None]
        out |= np.any((pos < half) | (pos > box - half), axis=1)
    return out


def measure(side, boundary, first, last, moved):
    import jaxdig

    scene = scene_of(side, boundary, last)
    short = scene.replace({"stop.max_bumps": first})
    jaxdig.run(short, [0], 0, workers=1)            # compiles
    t0 = time.perf_counter()
    jaxdig.run(short, [0], 0, workers=1)
    t_short = time.perf_counter() - t0
    t0 = time.perf_counter()
    ds = jaxdig.run(scene, [0], 0, workers=1)
    t_long = time.perf_counter() - t0
    n = int(ds.n_bumps.values[0])
    bumps = max(1, n - first)
    steps = float(ds.relax_steps.values[0, first:n].sum())
    frames = ds.frame_positions.values[0]
    fb = ds.frame_bump.values[0]
    dframes = ds.frame_digger_position.values[0]
    diam = ds.diameters.values[0]
    counts, moves, far = [], [], []
    for k in range(1, len(fb)):
        if fb[k] < first or fb[k] < 0:
            continue
        d = np.hypot(*(frames[k] - frames[k - 1]).T)
        hit = (d > moved) | touching(scene, frames[k], diam, dframes[k])
        counts.append(int(hit.sum()))
        moves.append(int((d > moved).sum()))
        far.append(int((d > 1e-3).sum()))
    wall = max(t_long - t_short, 0.0)
    return {"side": side, "boundary": boundary, "grains": scene.n_grains,
            "bumps": bumps, "steps_per_bump": steps / bumps,
            "ms_per_bump": 1e3 * wall / bumps,
            "us_per_step": 1e6 * wall / max(steps, 1),
            "disturbed_mean": float(np.mean(counts)) if counts else float("nan"),
            "disturbed_median": float(np.median(counts)) if counts else float("nan"),
            "disturbed_max": int(max(counts)) if counts else 0,
            "moved_mean": float(np.mean(moves)) if moves else float("nan"),
            "moved_1e-3_mean": float(np.mean(far)) if far else float("nan"),
            "disturbed_share": float(np.mean(counts)) / scene.n_grains if counts else float("nan")}


def figure(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    for boundary, mark in (("walls", "o-"), ("periodic", "s--")):
        sel = [r for r in rows if r["boundary"] == boundary]
        side = [r["side"] for r in sel]
        ax[0].plot(side, [r["disturbed_mean"] for r in sel], mark, label=f"{boundary}: disturbed")
        ax[0].plot(side, [r["grains"] for r in sel], mark, alpha=0.3, label=f"{boundary}: all grains")
        ax[1].plot(side, [r["ms_per_bump"] for r in sel], mark, label=boundary)
    ax[0].set(xlabel="box side L (d_s)", ylabel="grains per bump", yscale="log")
    ax[1].set(xlabel="box side L (d_s)", ylabel="wall time per bump (ms)")
    for a in ax:
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sides", default="30,45,60,90")
    ap.add_argument("--boundaries", default="walls,periodic")
    ap.add_argument("--first", type=int, default=6)
    ap.add_argument("--last", type=int, default=36)
    ap.add_argument("--moved", type=float, default=1e-6, help="d_s a disturbed grain moves")
    ap.add_argument("--name", default="disturbed_region")
    args = ap.parse_args()
    rows = []
    for boundary in args.boundaries.split(","):
        for side in (float(s) for s in args.sides.split(",")):
            rows.append(measure(side, boundary, args.first, args.last, args.moved))
            print(rows[-1], flush=True)
    write_tables(args.name, rows, {**machine_info(), "command": "python benchmarks/disturbed_region.py "
                                   + " ".join(sys.argv[1:])})
    figure(rows, RESULTS / f"{args.name}.png")


if __name__ == "__main__":
    main()
