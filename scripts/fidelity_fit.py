"""The fidelity fit: candidates for the inputs the paper does not state,
fitted on part of Table I and tested on the rest.

A *candidate* is a set of scene changes applied alike to every row's
preset (the recess side, the relaxation tolerances on the authors'
measures, the box's side with the drag 5 d_s / L tied to it, ...), chosen
from the fidelity screen (``scripts/fidelity_screen.py``). Each is run on
the two 0.762 rows, walled and periodic, with 10 realisations to the stop
rule (the *fit*), and scored by

    S = sum over the fitted rows and the six columns of Table I of z^2,

z the difference from the paper's value in combined standard errors of
the two means (:func:`jaxdig.analysis.paper_comparison`). The best one to
three are then run, unchanged, on the 0.686 and 0.610 rows (the *test*),
whose z's and columns within the paper's error bars are reported apart.

``run`` runs (candidate, row) pairs, each resumable from its checkpoint;
``table`` writes ``benchmarks/results/fidelity_fit.{json,md}`` (and the
summary block between markers in README.md and docs/fidelity.md) from the
runs on this machine (the committed rows of runs that are not here are
kept): per candidate and row the six columns against the paper's, the
count within its error bars, S on the fitted rows, the resistance force's
log-linear slopes (the paper's -3.25 along x, -3.46 along y after ~49
relocations at 0.762), and the paper's other observations (where the
walled digger slows, how far it gets, the periodic digger's pushes per
D_d against the walled one's). ``keep`` copies a candidate's runs, in
the archive form, to ``benchmarks/runs/fit/<candidate>/`` for git.

    python scripts/fidelity_fit.py list
    python scripts/fidelity_fit.py run recess3 --rows fit
    python scripts/fidelity_fit.py run recess3 --rows test
    python scripts/fidelity_fit.py table
    python scripts/fidelity_fit.py keep recess3
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _pages import write_between  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "benchmarks" / "runs" / "fit_work"
KEPT = ROOT / "benchmarks" / "runs" / "fit"
RESULTS = ROOT / "benchmarks" / "results"

#: candidates whose rows are kept runs elsewhere (the presets' Table I)
ELSEWHERE = {"presets": ROOT / "benchmarks" / "runs" / "table1"}

FIT_ROWS = ("paper-0.762", "paper-0.762-pbc")
TEST_ROWS = ("paper-0.686", "paper-0.610")
#: the resistance force's densities are read from the pushes before this
#: many relocations, (D_d / d_L)^2 ~ 49, as the paper's Fig. 7
FORCE_UNTIL = 49
#: the paper's log-linear slopes of P(f_R / f_R^max) along x and y (Fig. 7,
#: phi 0.762 with walls)
PAPER_FORCE_SLOPES = (-3.25, -3.46)


def _box(side: float) -> dict:
    """A square box of side ``side`` d_s with the authors' drag 5 d_s / L."""
    return {"container.length": side, "container.width": side, "contact.mu": 5.0 / side}


def _tol(value: float) -> dict:
    """The authors' stopping measures at ``value`` for both energies."""
    return {"relax.stop_rule": "authors", "relax.tol_pe": value, "relax.tol_ke": value}


#: a realisation still going after this many bumps is far past the paper's
#: rows (the walled 0.762 row ends within 15,674 + 5,450 pushes): the fit
#: stops it there, and its N_push^tot is then a bound from below
FIT_BUMPS = 40_000

#: name -> (what, changes from each row's preset); every candidate but the
#: presets themselves stops at FIT_BUMPS
CANDIDATES: dict[str, tuple[str, dict]] = {
    "presets": ("the paper presets as they are (benchmarks/runs/table1)", {}),
    "tol1e-5": ("the authors' stopping measures at 1e-5", _tol(1e-5)),
    "tol3e-6": ("the authors' stopping measures at 3e-6 (the screen's walled point nearest "
                "the paper's captures at its pace)", _tol(3e-6)),
    "recess3.5": ("recess side 3.5 d_s", {"digger.recess": 3.5}),
    "L25": ("a square box of side 25 d_s (mu = 5/25): 0.9 D_d of room ahead of the start",
            _box(25.0)),
    "L25-tol1e-5": ("the box of side 25 and the authors' measures at 1e-5",
                    {**_box(25.0), **_tol(1e-5)}),
    "L25-tol3e-6": ("the box of side 25 and the authors' measures at 3e-6",
                    {**_box(25.0), **_tol(3e-6)}),
    "L25-recess3": ("the box of side 25 and recess side 3 d_s",
                    {**_box(25.0), "digger.recess": 3.0}),
    "L27-recess3": ("the box of side 27 and recess side 3 d_s",
                    {**_box(27.0), "digger.recess": 3.0}),
    "L27-tol1e-5": ("a square box of side 27 (mu = 5/27: 1.0 D_d of room) and the authors' "
                    "measures at 1e-5", {**_box(27.0), **_tol(1e-5)}),
    "L28-tol1e-5": ("a square box of side 28 (mu = 5/28: 1.06 D_d of room) and the authors' "
                    "measures at 1e-5", {**_box(28.0), **_tol(1e-5)}),
}


def scene_of(candidate: str, row: str):
    import jaxdig

    changes = CANDIDATES[candidate][1]
    if candidate in ELSEWHERE:
        return jaxdig.preset(row).replace(changes)
    return jaxdig.preset(row).replace({"stop.max_bumps": FIT_BUMPS, **changes})


def run(candidates, rows, realisations: int, workers: int, seed: int) -> None:
    import jaxdig
    from jaxdig import results

    for cand in candidates:
        for row in rows:
            out = ELSEWHERE.get(cand, RUNS / cand) / f"{row}.nc"
            if out.exists():
                print(f"{cand} {row}: done ({out})", flush=True)
                continue
            out.parent.mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            ds = jaxdig.run(scene_of(cand, row), realisations, seed, workers=workers,
                            strategy="map", progress=False,
                            checkpoint=out.with_name(out.name + ".ckpt"), resume=True)
            ds.attrs["fit_candidate"] = cand
            ds.attrs["fit_wall_s"] = time.perf_counter() - t0
            ds.attrs["fit_command"] = f"python scripts/fidelity_fit.py run {cand} --rows {row}"
            results.save(ds, out)
            for f in [*out.parent.glob(f"{row}.nc.ckpt*"), *out.parent.glob(f"{row}.nc.r*.ckpt")]:
                f.unlink()
            print(f"{cand} {row}: {time.perf_counter() - t0:.0f} s", flush=True)


def _observations(ds, row: str) -> dict:
    """The paper's other observations of one row's run: the travel (D_d)
    where the digger first slows to twice its early pace, the furthest
    travel, the travel at the 50th ejection, and pushes per D_d."""
    from jaxdig import results
    from jaxdig.analysis.compare import pace

    scene = results.scene_of(ds)
    _, slows = pace(ds)
    travel = ds["travel"].values / scene.digger.diameter
    n_push = ds["n_push_total"].values.astype(float)
    return {"slows_at_D_d": [None if not np.isfinite(s) else float(s) for s in slows],
            "travel_D_d": [float(t) for t in travel],
            "pushes_per_D_d": float(np.sum(n_push) / max(np.sum(travel), 1e-9)),
            "stop_reasons": {str(k): int(np.sum(ds["stop_reason"].values == k))
                             for k in np.unique(ds["stop_reason"].values)}}


def summarise(cand: str, row: str, path: Path) -> dict:
    import jaxdig
    from jaxdig import analysis

    ds = jaxdig.load(path)
    a = analysis.analyze(ds, n_boot=0, force_until_ejections=FORCE_UNTIL)
    tab = analysis.table({row: a})
    cmp = analysis.paper_comparison(tab)
    cols = [str(c) for c in cmp["column"].values]
    out = {"candidate": cand, "row": row, "realisations": int(ds.sizes["realisation"]),
           "columns": {c: {"ours": float(cmp["ours_mean"].values[0, k]),
                           "ours_sd": float(cmp["ours_sd"].values[0, k]),
                           "paper": float(cmp["paper_mean"].values[0, k]),
                           "paper_sd": float(cmp["paper_sd"].values[0, k]),
                           "z": float(cmp["z"].values[0, k]),
                           "within": bool(cmp["within"].values[0, k])}
                       for k, c in enumerate(cols)},
           "within": int(cmp["within_count"].values[0]),
           "pooled": {k: float(cmp[f"m_delta_{k}_pooled"].values[0]) for k in ("L", "N")},
           "force_slopes": [float(v) for v in a["slope_force_pooled"].values],
           "wall_s": float(ds.attrs.get("fit_wall_s", math.nan)),
           "bumps": int(ds["n_bumps"].values.sum()),
           "realisation_steps": int(ds["total_steps"].values.sum())}
    out["z2"] = float(sum(v["z"] ** 2 for v in out["columns"].values() if math.isfinite(v["z"])))
    out.update(_observations(ds, row))
    return out


def collect() -> dict:
    old = {}
    path = RESULTS / "fidelity_fit.json"
    if path.exists():
        old = {(r["candidate"], r["row"]): r for r in json.loads(path.read_text())["rows"]}
    rows = []
    for cand in CANDIDATES:
        for row in FIT_ROWS + TEST_ROWS:
            file = ELSEWHERE.get(cand, RUNS / cand) / f"{row}.nc"
            if file.exists():
                rows.append(summarise(cand, row, file))
            elif (cand, row) in old:
                rows.append(old[(cand, row)])
    return {"rows": rows, "candidates": {k: {"what": w, "changes": c}
                                         for k, (w, c) in CANDIDATES.items()}}


def _cell(c: dict, digits: int) -> str:
    z = c["z"]
    zt = "-" if not math.isfinite(z) else f"{z:+.1f}"
    zt = f"**{zt}**" if c["within"] else zt
    sd = "" if not math.isfinite(c["ours_sd"]) else f" ± {c['ours_sd']:.{digits}f}"
    return f"{c['ours']:.{digits}f}{sd} (z {zt})"


def write_tables(data: dict) -> str:
    digits = {"n_eject_total": 1, "n_push_total": 0, "delta_L_max": 2, "delta_N_max": 0,
              "m_delta_L": 2, "m_delta_N": 2}
    by = {(r["candidate"], r["row"]): r for r in data["rows"]}
    lines = ["# The fidelity fit", "",
             "Made by `python scripts/fidelity_fit.py table` from the runs of `python "
             "scripts/fidelity_fit.py run CANDIDATE --rows fit|test` (10 realisations a row "
             "to the stop rule, seed 0). Fitted on the two 0.762 rows, tested on 0.686 and "
             "0.610. Each cell: our mean ± sd (z, the difference from the paper's in combined "
             "standard errors; bold: within the paper's error bar). S: the sum of z^2 over the "
             "six columns of the fitted rows. f_R: the pooled log-linear slopes of P(f_R / "
             "f_R^max) along x and y before 49 relocations (the paper's -3.25, -3.46 at 0.762 "
             "with walls).", "",
             "## Candidates", "", "| candidate | what | S (fitted rows) | within, fitted rows | "
             "within, test rows |", "|---|---|---|---|---|"]
    scored = []
    for cand, info in data["candidates"].items():
        fit = [by.get((cand, r)) for r in FIT_ROWS]
        test = [by.get((cand, r)) for r in TEST_ROWS]
        s = sum(r["z2"] for r in fit) if all(fit) else math.nan
        wf = " + ".join(str(r["within"]) if r else "-" for r in fit)
        wt = " + ".join(str(r["within"]) if r else "-" for r in test)
        scored.append((s if math.isfinite(s) else math.inf, cand))
        st = f"{s:.0f}" if math.isfinite(s) else ("not run" if not any(fit) else "partial")
        lines.append(f"| {cand} | {info['what']} | {st} | {wf} | {wt} |")
    lines += ["", "## Before and after", "",
              "Per row, the columns within the paper's error bars at the presets and with each "
              "candidate run on all four rows (fit: fitted on; test: held out), and the row's "
              "wall time on two workers (min; a row resumed from checkpoints counts its last "
              "leg only).", "",
              "| candidate | row | role | within, presets | within, candidate | z^2 | wall (min) |",
              "|---|---|---|---|---|---|---|"]
    for cand in data["candidates"]:
        rows = [by.get((cand, r)) for r in FIT_ROWS + TEST_ROWS]
        if cand == "presets" or not all(rows):
            continue
        for row, r in zip(FIT_ROWS + TEST_ROWS, rows):
            base = by.get(("presets", row))
            role = "fit" if row in FIT_ROWS else "test"
            lines.append(f"| {cand} | {row} | {role} | {base['within'] if base else '-'} of 6 | "
                         f"{r['within']} of 6 | {r['z2']:.0f} | {r['wall_s'] / 60:.1f} |")
    lines += ["", "## Rows", "",
              "| candidate | row | N_eject^tot | N_push^tot | ΔL^max (D_d) | ΔN_push^max | m_ΔL | "
              "m_ΔN | within | f_R x, y | slows at (D_d, median) | furthest (D_d) | pushes / D_d "
              "| stopped |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, cand in sorted(scored):
        for row in FIT_ROWS + TEST_ROWS:
            r = by.get((cand, row))
            if r is None:
                continue
            cells = [_cell(r["columns"][k], d) for k, d in digits.items()]
            slows = [s for s in r["slows_at_D_d"] if s is not None]
            slow = f"{np.median(slows):.1f} ({len(slows)} of {r['realisations']})" if slows else "-"
            stops = ", ".join(f"{k} {v}" for k, v in sorted(r["stop_reasons"].items()))
            tag = "fit" if row in FIT_ROWS else "test"
            lines.append(f"| {cand} | {row} ({tag}) | " + " | ".join(cells)
                         + f" | {r['within']} of 6 | {r['force_slopes'][0]:.2f}, "
                           f"{r['force_slopes'][1]:.2f} | {slow} | {max(r['travel_D_d']):.2f} | "
                           f"{r['pushes_per_D_d']:.0f} | {stops} |")
    text = "\n".join(lines) + "\n"
    (RESULTS / "fidelity_fit.md").write_text(text)
    return text


#: the files whose block between these markers ``table`` rewrites with
#: :func:`summary_block` (the fit's summary is never typed by hand)
SUMMARY_FILES = (ROOT / "README.md", ROOT / "docs" / "fidelity.md")
MARK_BEGIN = "<!-- fidelity-fit: written by scripts/fidelity_fit.py table -->"
MARK_END = "<!-- /fidelity-fit -->"


def summary_block(data: dict) -> str:
    """Per candidate that has run: S on the fitted rows and, row by row,
    the columns within the paper's error bars, the fitted and the held-out
    rows apart."""
    by = {(r["candidate"], r["row"]): r for r in data["rows"]}
    head = ["candidate", "S (fitted)"] + [f"{r} (fit)" for r in FIT_ROWS] \
        + [f"{r} (held out)" for r in TEST_ROWS] + ["S (held out)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    order = []
    for cand in data["candidates"]:
        fit = [by.get((cand, r)) for r in FIT_ROWS]
        if all(fit):
            order.append((sum(r["z2"] for r in fit), cand))
    for s, cand in sorted(order, key=lambda t: (t[1] != "presets", t[0])):
        cells = [str(by[(cand, r)]["within"]) if (cand, r) in by else "-"
                 for r in FIT_ROWS + TEST_ROWS]
        test = [by.get((cand, r)) for r in TEST_ROWS]
        cells.append(f"{sum(r['z2'] for r in test):.0f}" if all(test) else "-")
        lines.append(f"| {cand} | {s:.0f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_summaries(data: dict) -> None:
    block = summary_block(data)
    for path in SUMMARY_FILES:
        write_between(path, MARK_BEGIN, MARK_END, block)


def keep(cand: str) -> None:
    """The candidate's runs in the archive form (``results.compact``) in
    ``benchmarks/runs/fit/<candidate>/``, with the figure of its digger's
    advance against the pushes (``caging_pushes.png``)."""
    import jaxdig
    from jaxdig import results

    kept = []
    for row in FIT_ROWS + TEST_ROWS:
        src, dst = RUNS / cand / f"{row}.nc", KEPT / cand / f"{row}.nc"
        if src.exists():
            dst.parent.mkdir(parents=True, exist_ok=True)
            kept.append(results.compact(jaxdig.load(src)))
            results.save(kept[-1], dst)
            print(f"kept {dst}")
        elif dst.exists():  # kept before, its working run gone
            kept.append(jaxdig.load(dst))
    if kept:
        # the paper's Fig. 8c against pushes: the stepwise, caged advance of
        # the nearest and furthest realisation of each row, the paper's
        # N_push^tot marked
        from jaxdig import plots

        plots.caging(kept, normalise=False, paper=True, path=KEPT / cand / "caging_pushes.png")
        print(f"wrote {KEPT / cand / 'caging_pushes.png'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list")
    r = sub.add_parser("run")
    r.add_argument("candidates", nargs="+")
    r.add_argument("--rows", default="fit", help="fit, test, all, or a row's preset name")
    r.add_argument("--realisations", type=int, default=10)
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--seed", type=int, default=0)
    sub.add_parser("table")
    k = sub.add_parser("keep")
    k.add_argument("candidates", nargs="+")
    args = ap.parse_args(argv)
    if args.cmd == "list":
        for name, (what, changes) in CANDIDATES.items():
            print(f"{name}: {what} {changes}")
        return 0
    if args.cmd in ("run", "keep"):
        unknown = sorted(set(args.candidates) - set(CANDIDATES))
        if unknown:
            print(f"fidelity_fit: unknown candidate {unknown[0]}, see `list`", file=sys.stderr)
            return 2
    if args.cmd == "run":
        rows = {"fit": FIT_ROWS, "test": TEST_ROWS, "all": FIT_ROWS + TEST_ROWS}.get(
            args.rows, (args.rows,))
        run(args.candidates, rows, args.realisations, args.workers, args.seed)
        return 0
    if args.cmd == "keep":
        for cand in args.candidates:
            keep(cand)
        return 0
    data = collect()
    (RESULTS / "fidelity_fit.json").write_text(json.dumps(data, indent=1, default=float))
    print(write_tables(data))
    write_summaries(data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
