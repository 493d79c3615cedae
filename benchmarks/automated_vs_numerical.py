"""The automated digger's rows against the paper's experimental rows and
against the numerical digger on the same scenes (docs/model.md §5.3).

Reads the kept runs ``benchmarks/runs/automated/automated-PHI.nc`` (each a
``jaxdig run --scene automated-PHI --realisations 10`` to the stop rule)
and ``benchmarks/runs/table1/paper-PHI.nc`` (the numerical rows at the
presets), and writes ``results/automated_rows.{json,md}`` and
``results/automated_vs_numerical.png``:

- Table I's columns of each automated row beside the paper's experimental
  row (``jaxdig table``), with the columns within its error bars;
- what the protocol changes, per scene, automated against numerical:
  captures per 1,000 pushes (attempts), pushes per D_d of travel, the
  spread of the relocated grains (the sd of their final positions across
  the reference direction, d_s), the trajectory's scatter (the sd across
  the reference direction of the digger's positions at its ejections,
  d_s) and tortuosity (the path through those positions over the
  straight line from start to end), and how stepwise the advance is (the
  share of the travel made in the largest 10 % of the intervals between
  ejections);
- the figure: one realisation of each, automated and numerical, per scene
  (trajectory after each ejection, relocated grains).

    python benchmarks/automated_vs_numerical.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import RESULTS, machine_info, write_tables  # noqa: E402

ROOT = Path(__file__).resolve().parent
PHIS = ("0.762", "0.686", "0.610")


def _changes(ds, a) -> dict:
    """What the protocol changes, from a results dataset and its analysis."""
    from jaxdig import results

    scene = results.scene_of(ds)
    d_d = scene.digger.diameter
    e = np.asarray(scene.heading_vector)
    across = np.array([-e[1], e[0]])
    pushes = ds.n_push_total.values.astype(float)
    moved = ds.final_digger_position.values - ds.initial_digger_position.values
    dist = np.linalg.norm(moved, axis=-1) / d_d
    relocated = ds.eject_count.values > 0
    spread = [float(np.std(ds.final_positions.values[r][relocated[r]] @ across))
              for r in range(ds.sizes["realisation"]) if relocated[r].sum() > 1]
    ev = a.event_position.values
    scatter, tort, step = [], [], []
    for r in range(ev.shape[0]):
        p = ev[r][np.all(np.isfinite(ev[r]), axis=-1)]
        p = np.vstack([ds.initial_digger_position.values[r], p])
        if len(p) < 3:
            continue
        scatter.append(float(np.std(p @ across)))
        net = np.linalg.norm(p[-1] - p[0])
        if net > 0:
            tort.append(float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=-1)) / net))
        dl = np.sort(np.linalg.norm(np.diff(p, axis=0), axis=-1))[::-1]
        k = max(1, int(round(0.1 * len(dl))))
        step.append(float(dl[:k].sum() / dl.sum()))
    return {"captures_per_1000": 1e3 * float(ds.n_eject_total.values.sum() / pushes.sum()),
            "pushes_per_D_d": float(np.mean(pushes / np.maximum(dist, 1e-9))),
            "relocated_spread_d_s": float(np.mean(spread)),
            "track_scatter_d_s": float(np.mean(scatter)),
            "tortuosity": float(np.mean(tort)),
            "top10pc_share_of_travel": float(np.mean(step))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--auto-dir", default=str(ROOT / "runs" / "automated"))
    ap.add_argument("--numerical-dir", default=str(ROOT / "runs" / "table1"))
    args = ap.parse_args(argv)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jaxdig
    from jaxdig import analysis

    auto = {p: jaxdig.load(Path(args.auto_dir) / f"automated-{p}.nc") for p in PHIS
            if (Path(args.auto_dir) / f"automated-{p}.nc").exists()}
    num = {p: jaxdig.load(Path(args.numerical_dir) / f"paper-{p}.nc") for p in auto}
    analysed = {k: analysis.analyze(ds) for k, ds in auto.items()}
    analysed_num = {k: analysis.analyze(ds) for k, ds in num.items()}
    tab = analysis.table(list(analysed.values()))
    cmp = analysis.paper_comparison(tab)
    table_md = analysis.render_table(tab)
    rows = []
    for i, phi in enumerate(auto):
        row = {"phi": phi, "row": f"automated-{phi}",
               "within_experiment_error_bars": f"{int(cmp.within_count.values[i])} of 6",
               "wall_s_10_realisations": round(float(auto[phi].wall_time), 0)}
        for key, ds, a in (("automated", auto[phi], analysed[phi]),
                           ("numerical", num[phi], analysed_num[phi])):
            for name, value in _changes(ds, a).items():
                row[f"{name} ({key})"] = round(value, 3)
        rows.append(row)
        print(row, flush=True)

    fig, axes = plt.subplots(2, len(auto), figsize=(4.6 * len(auto), 8.4), squeeze=False,
                             constrained_layout=True)
    for j, phi in enumerate(auto):
        for i, (key, ds, a) in enumerate((("automated", auto[phi], analysed[phi]),
                                          ("numerical", num[phi], analysed_num[phi]))):
            ax = axes[i, j]
            r = int(np.argmax(ds.n_eject_total.values))
            fin = ds.final_positions.values[r]
            hit = ds.eject_count.values[r] > 0
            ax.plot(fin[~hit, 0], fin[~hit, 1], ".", color="0.85", markersize=3)
            ax.plot(fin[hit, 0], fin[hit, 1], "o", color="tab:orange", markersize=3,
                    label="relocated grains")
            p = a.event_position.values[r]
            p = np.vstack([ds.initial_digger_position.values[r],
                           p[np.all(np.isfinite(p), axis=-1)]])
            ax.plot(p[:, 0], p[:, 1], "-o", color="black", markersize=2.5, linewidth=1,
                    label="digger after each ejection")
            ax.set_aspect("equal")
            ax.set_title(f"{key} digger, phi {phi} (r={int(ds.realisation.values[r])})",
                         fontsize=9)
            if i == 0 and j == 0:
                ax.legend(fontsize=7, loc="lower left")
    RESULTS.mkdir(exist_ok=True)
    fig.savefig(RESULTS / "automated_vs_numerical.png", dpi=110)
    meta = {**machine_info(), "command": "python benchmarks/automated_vs_numerical.py",
            "table": table_md.replace("\n", " ")}
    write_tables("automated_rows", rows, meta)
    (RESULTS / "automated_rows.md").write_text(
        (RESULTS / "automated_rows.md").read_text() + "\n## Table I beside the experiment\n\n"
        + table_md + "\n" + analysis.render_comparison(cmp))


if __name__ == "__main__":
    main()
