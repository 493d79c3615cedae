"""The fidelity study: the model's open choices against the paper's Table I.

Each *variant* is SPEC's reading of a paper row (``jaxdig.SPEC_READING``
applied to its preset) with some scene fields changed (the base
drag mu first, then the digger's room, the recess, where the capture check
looks, the authors' stopping rule, the wall law, the stop rule's travel),
run to docs/model.md §5's stop rule with R realisations. ``run`` runs variants (each
resumable from its checkpoints: run it again after an interruption);
``table`` summarises every finished variant into
``benchmarks/results/fidelity_study.{md,json}``: N_eject^tot, N_push^tot,
travel at stop, pushes per ejection, where along the box the digger
slows, Table I's other columns, steps per bump and wall time, beside the
paper's row.

    python scripts/fidelity_study.py list
    python scripts/fidelity_study.py run walls-mu0.167 pbc-mu0.167 --workers 2
    python scripts/fidelity_study.py table
    python scripts/fidelity_study.py promote walls-mu5=paper-0.762   # a Table I row, kept
    python scripts/fidelity_study.py compare walls-sq30 pbc-sq30 t686-sq30 t610-sq30 --name sq30

Runs are kept in ``--runs`` (default ``benchmarks/runs/fidelity``, not in
git: one results file per variant, a few MB each); the table is made from
them and committed, and ``table`` keeps the committed row of a variant
whose run is not on this machine.

At low drag (mu below 1) the dynamics is underdamped and the default
hybrid's overdamped creep does not describe it, so those variants relax
with damped velocity Verlet (``relax.method = "verlet"``) at dt 0.4 with
the digger's free flights taken exactly (``relax.coast``); from the same
pre-bump states it lands the digger as close to a tight damped-Verlet
reference as SPEC's own dt 0.05 does
(``benchmarks/results/accuracy_cost_lowdrag.md``).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "benchmarks" / "runs" / "fidelity"
RESULTS = ROOT / "benchmarks" / "results"

#: the paper's drag read in its program's box units: mu = 5 d_s / L for a box
#: of side L (docs/model.md §3)
MU_BOX = 5.0 / 30.0
#: the low-drag relaxer of the study (module docstring)
LOW_DRAG_RELAX = {"relax.method": "verlet", "relax.dt": 0.4, "relax.coast": True}
#: the bump limit of the screening variants: the paper's realisations end
#: after 15,674 +- 5,450 pushes at most (walled 0.762), so a variant still
#: going at 40,000 is far from it whatever it does next; such a row reads
#: "40,000 (the cap)" and its N_push^tot is a lower bound
SCREEN_BUMPS = 40_000
#: the cap of the screens that are likely to cage (low drag in SPEC's box, a
#: start with less than D_d of room ahead): the paper's walled realisations
#: end within 15,674 + 5,450 pushes (mean + sd), so one still going at
#: 25,000 bumps is past the paper's row whatever it does next
CAGED_SCREEN_BUMPS = 25_000


def _low(mu: float) -> dict:
    return {"contact.mu": mu, **LOW_DRAG_RELAX}


def _variants() -> dict[str, dict]:
    """name -> {base, changes, realisations, what}."""
    v: dict[str, dict] = {}

    def add(name, base, changes, realisations, what, bumps=SCREEN_BUMPS):
        if realisations < 10:   # a screening variant (see SCREEN_BUMPS)
            changes = {**changes, "stop.max_bumps": bumps}
            what += f", at most {bumps:,} bumps"
        v[name] = {"base": base, "changes": changes, "realisations": realisations, "what": what}

    for boundary, base in (("walls", "paper-0.762"), ("pbc", "paper-0.762-pbc")):
        add(f"{boundary}-mu5", base, {}, 10, "SPEC's mu = 5, the default hybrid relaxer")
        for mu in (1.0, 0.5, 0.24):
            add(f"{boundary}-mu{mu:.3g}", base, _low(mu), 4,
                f"mu = {mu:.3g}, damped Verlet dt 0.4 with coasting",
                bumps=CAGED_SCREEN_BUMPS if boundary == "walls" and mu < 1 else SCREEN_BUMPS)
        add(f"{boundary}-mu0.167", base, _low(MU_BOX), 10,
            "mu = 5/30, damped Verlet dt 0.4 with coasting")
    for tag, base in (("t686", "paper-0.686"), ("t610", "paper-0.610")):
        add(f"{tag}-mu5", base, {}, 10, "SPEC's mu = 5, the default hybrid relaxer")
        add(f"{tag}-mu0.167", base, _low(MU_BOX), 10,
            "mu = 5/30, damped Verlet dt 0.4 with coasting")
    low = _low(MU_BOX)
    for start in (0.25,):
        add(f"walls-start{start}", "paper-0.762",
            {**low, "digger.start": [start * 30.0, 20.556 / 2]}, 4,
            f"mu = 5/30, digger start at {start} L_c")
    for side in (30.0, 20.556):
        add(f"walls-square{side:g}", "paper-0.762",
            {**_low(5.0 / side), "container.length": side, "container.width": side}, 4,
            f"square box of side {side:g} at phi 0.762, mu = 5/{side:g}",
            # (side 20.556: 0.64 D_d of room ahead of the digger's start)
            bumps=SCREEN_BUMPS if side >= 30 else CAGED_SCREEN_BUMPS)
    # the other open choices, each on the square box of the authors' program
    # at its drag (the reading closest to the paper so far): in SPEC's
    # 30 x 20.556 box at mu = 5/30 the digger cages near the far wall and a
    # screen only reaches its bump cap (walls-mu0.167, walls-start0.25)
    sq = {**low, "container.length": 30.0, "container.width": 30.0}
    for s_ in (1.5, 2.5, 3.0):
        add(f"walls-sq30-recess{s_:g}", "paper-0.762", {**sq, "digger.recess": s_}, 4,
            f"square box of side 30, mu = 5/30, recess side {s_:g} d_s")
    for offset in (1.0, 5.0):
        add(f"walls-sq30-eject{offset:g}", "paper-0.762", {**sq, "protocol.eject_offset": offset},
            4, f"square box of side 30, mu = 5/30, a captured grain moved back by "
            f"D_d/2 + {offset:g} d_s (the authors' program reads it as an input)")
    add("walls-sq30-recess3-eject5", "paper-0.762",
        {**sq, "digger.recess": 3.0, "protocol.eject_offset": 5.0}, 4,
        "square box of side 30, mu = 5/30, recess side 3 d_s, a captured grain moved back "
        "by D_d/2 + 5 d_s")
    # a larger recess (the paper's capture rate per push) with less room
    # ahead, so that the far wall, not the travel limit, ends the advance
    # (the paper: the confined digger reaches at most ~0.9 D_d after 50
    # ejections)
    add("walls-sq30-recess3-start0.4", "paper-0.762",
        {**sq, "digger.recess": 3.0, "digger.start": [12.0, 15.0]}, 4,
        "square box of side 30, mu = 5/30, recess side 3 d_s, digger start at 0.4 L_c",
        bumps=CAGED_SCREEN_BUMPS)
    add("walls-sq30-radius-wall", "paper-0.762", {**sq, "contact.wall_law": "radius"}, 4,
        "square box of side 30, mu = 5/30, walls four times stiffer (the paper's eps^W "
        "read on the radius)")
    add("walls-sq30-distance", "paper-0.762", {**sq, "stop.travel": "distance"}, 4,
        "square box of side 30, mu = 5/30, travel measured as the straight-line distance")
    add("walls-sq30-mass13.6", "paper-0.762", {**sq, "digger.mass": 13.6}, 4,
        "square box of side 30, mu = 5/30, a digger ten times lighter than the area "
        "rule's 136 (inertia at low drag)")
    for start in (0.25, 0.5):
        add(f"walls-sq30-start{start}", "paper-0.762",
            {**sq, "digger.start": [start * 30.0, 15.0]}, 4,
            f"square box of side 30, mu = 5/30, digger start at {start} L_c",
            bumps=CAGED_SCREEN_BUMPS if start > 0.35 else SCREEN_BUMPS)
    # the authors' program's box (square, side 1 in its units) with its drag
    # read in those units, on all four rows: the combination the screening
    # found closest (README, "Fidelity to the paper")
    for tag, base in (("walls", "paper-0.762"), ("pbc", "paper-0.762-pbc"),
                      ("t686", "paper-0.686"), ("t610", "paper-0.610")):
        add(f"{tag}-sq30", base,
            {**low, "container.length": 30.0, "container.width": 30.0}, 10,
            "square box of side 30 at the row's phi, mu = 5/30")
        add(f"{tag}-sq30-pushed", base,
            {**low, "container.length": 30.0, "container.width": 30.0,
             "protocol.capture_check": "pushed"}, 10,
            "square box of side 30 at the row's phi, mu = 5/30, capture check right after "
            "the push")
    add("walls-authors-program", "paper-0.762",
        {**low, "container.length": 30.0, "container.width": 30.0, "relax.stop_rule": "authors"}, 4,
        "the authors' program as far as it is known: a square box of side 30 (mu = 5/30), "
        "their stopping measures at SPEC's tolerances")
    return v


VARIANTS = _variants()


def scene_of(name: str):
    import jaxdig
    from jaxdig.scene import SPEC_SUFFIX

    v = VARIANTS[name]
    # each variant's changes are from SPEC's reading of its row (the paper
    # presets are the authors' program's: the *-sq30 variants)
    return jaxdig.preset(v["base"] + SPEC_SUFFIX).replace(v["changes"])


def run_variant(name: str, runs: Path, workers: int, realisations: int | None, seed: int) -> Path:
    """Run one variant to the stop rule (resuming its checkpoints); return
    its results file."""
    import jaxdig
    from jaxdig import results

    v = VARIANTS[name]
    r = realisations or v["realisations"]
    runs.mkdir(parents=True, exist_ok=True)
    out = runs / f"{name}.nc"
    if out.exists():
        ds = jaxdig.load(out)
        if ds.sizes["realisation"] >= r:
            print(f"{name}: done already ({out})")
            return out
    scene = scene_of(name)
    t0 = time.perf_counter()
    ds = jaxdig.run(scene, r, seed, workers=workers, strategy="map", progress=True,
                    checkpoint=runs / f"{name}.nc.ckpt", resume=True, checkpoint_every=60.0)
    ds.attrs["fidelity_variant"] = name
    ds.attrs["fidelity_wall_s"] = time.perf_counter() - t0
    ds.attrs["fidelity_command"] = "python scripts/fidelity_study.py run " + name
    results.save(ds, out)
    print(f"{name}: {time.perf_counter() - t0:.0f} s -> {out}")
    return out


def summarise(name: str, path: Path, *, partial: bool = False) -> dict:
    """One row of the study's table from a finished run (``path``), or with
    ``partial`` from the checkpoints of one still going (``peek``)."""
    import numpy as np

    import jaxdig
    from jaxdig import analysis, results
    from jaxdig.analysis import compare

    ds = jaxdig.peek(path) if partial else jaxdig.load(path)
    scene = results.scene_of(ds)
    a = analysis.analyze(ds, n_boot=0)
    tab = analysis.table([a])
    d_d = scene.digger.diameter
    n_push = ds.n_push_total.values.astype(float)
    n_ej = ds.n_eject_total.values.astype(float)
    travel = ds.travel.values / d_d
    steps = float(ds.total_steps.sum()) / max(1, int(ds.n_bumps.sum()))
    per, slow_at = compare.pace(ds)
    per = [p.tolist() for p in per]
    ms = lambda x: (float(np.mean(x)), float(np.std(x, ddof=1)) if len(x) > 1 else math.nan)
    reasons = {str(k): int(np.sum(ds.stop_reason.values == k)) for k in np.unique(ds.stop_reason.values)}
    first3 = [np.mean(p[:3]) for p in per if len(p) >= 3]
    last3 = [np.mean(p[-3:]) for p in per if len(p) >= 6]
    row = {
        "variant": name, "what": VARIANTS[name]["what"] if name in VARIANTS else "",
        "scene": ds.attrs.get("scene_name", scene.name), "mu": scene.contact.mu,
        "realisations": int(ds.sizes["realisation"]),
        "n_eject_total": ms(n_ej), "n_push_total": ms(n_push), "travel_D_d": ms(travel),
        "pushes_per_ejection": ms(n_push / np.maximum(n_ej, 1)),
        "delta_L_max_D_d": (float(tab.delta_L_max_mean[0]), float(tab.delta_L_max_sd[0])),
        "delta_N_max": (float(tab.delta_N_max_mean[0]), float(tab.delta_N_max_sd[0])),
        "m_delta_L": (float(tab.m_delta_L_mean[0]), float(tab.m_delta_L_sd[0]),
                      float(tab.m_delta_L_pooled[0])),
        "m_delta_N": (float(tab.m_delta_N_mean[0]), float(tab.m_delta_N_sd[0]),
                      float(tab.m_delta_N_pooled[0])),
        "pushes_per_0.1D_d_first3": float(np.mean(first3)) if first3 else math.nan,
        "pushes_per_0.1D_d_last3": float(np.mean(last3)) if last3 else math.nan,
        "slows_at_D_d": [None if math.isnan(s) else float(s) for s in slow_at],
        "stop_reasons": reasons, "steps_per_bump": steps,
        "realisation_steps": int(ds.total_steps.sum()), "bumps": int(ds.n_bumps.sum()),
        "wall_s": float(ds.attrs.get("fidelity_wall_s", math.nan)),
        "command": ds.attrs.get("fidelity_command", f"python scripts/fidelity_study.py run {name}"),
        "partial": partial,
    }
    return row


def _cell(v, digits=1):
    if v is None:
        return "-"
    if isinstance(v, (list, tuple)):
        if len(v) == 3:
            return f"{v[0]:.2f} ± {v[1]:.2f} ({v[2]:.2f})"
        mean, sd = v
        if math.isnan(sd):
            return f"{mean:.{digits}f}"
        return f"{mean:.{digits}f} ± {sd:.{digits}f}"
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.{digits}f}"
    return str(v)


def write_table(runs: Path, names=None, *, partial: bool = False) -> None:
    from jaxdig import _groups as groups
    from jaxdig.analysis import PAPER_TABLE_I

    # the committed rows stand for the variants whose runs are not on this
    # machine (the runs themselves are not kept: results/fidelity_study.json
    # is the study's record); a variant run here replaces its row
    kept = {}
    if (RESULTS / "fidelity_study.json").exists():
        kept = {r["variant"]: r for r in
                json.loads((RESULTS / "fidelity_study.json").read_text())["rows"]}
    rows = []
    for name in names or VARIANTS:
        path = runs / f"{name}.nc"
        if path.exists():
            rows.append(summarise(name, path))
            print(f"{name}: summarised", flush=True)
        elif partial and groups.checkpoints_of(runs / f"{name}.nc.ckpt"):
            rows.append(summarise(name, runs / f"{name}.nc.ckpt", partial=True))
            print(f"{name}: summarised from its checkpoints (still going)", flush=True)
        elif name in kept and not kept[name].get("partial"):
            rows.append(kept[name])
            print(f"{name}: kept from {RESULTS / 'fidelity_study.json'}", flush=True)
    if not rows:
        raise SystemExit(f"no finished variant in {runs}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "fidelity_study.json").write_text(json.dumps({"rows": rows}, indent=2))
    head = ("| variant | R | N_eject^tot | N_push^tot | travel (D_d) | pushes / ejection | "
            "Delta L^max (D_d) | Delta N^max | m_DeltaL | m_DeltaN | pushes per 0.1 D_d, "
            "first 0.3 / last 0.3 | slows at (D_d) | stop reasons | steps / bump |")
    lines = ["# The fidelity study", "",
             "Each variant: a paper preset with the fields of its description changed, run to "
             "docs/model.md §5's stop rule; made by `python scripts/fidelity_study.py table` from the runs "
             "of `python scripts/fidelity_study.py run VARIANT`. Mean ± sample sd over the "
             "realisations; slopes: mean ± sd (pooled). 'slows at': per realisation, the travel "
             "at which its pushes per 0.1 D_d first exceed twice those of its first 0.3 D_d "
             "(jaxdig.analysis.compare.pace). A screening variant stops at 40,000 bumps (max_bumps; "
             "25,000 for those likely to cage, as its description says): "
             "its N_push^tot is then a lower bound. A variant marked part-way is still running: "
             "its realisations so far, read from their checkpoints (stop reason 'running'), "
             "with `table --partial`. Each variant's realisation-steps and wall time are in "
             "fidelity_study.json.", "",
             head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        slows = [s for s in r["slows_at_D_d"] if s is not None]
        slow_txt = (f"{len(slows)}/{r['realisations']}: " + ", ".join(f"{s:.1f}" for s in slows)
                    if slows else f"0/{r['realisations']}")
        lines.append(" | ".join([
            f"| {r['variant']}" + (" (part-way)" if r.get("partial") else ""), str(r["realisations"]), _cell(r["n_eject_total"]),
            _cell(r["n_push_total"], 0), _cell(r["travel_D_d"], 2), _cell(r["pushes_per_ejection"], 0),
            _cell(r["delta_L_max_D_d"], 2), _cell(r["delta_N_max"], 0), _cell(r["m_delta_L"]),
            _cell(r["m_delta_N"]),
            f"{_cell(r['pushes_per_0.1D_d_first3'], 0)} / {_cell(r['pushes_per_0.1D_d_last3'], 0)}",
            slow_txt, ", ".join(f"{k} {v}" for k, v in r["stop_reasons"].items()),
            _cell(r["steps_per_bump"], 0)]) + " |")
    lines += ["", "The paper's Table I, for comparison:", "",
              "| scene | N_eject^tot | N_push^tot | Delta L^max (D_d) | Delta N^max | m_DeltaL | m_DeltaN |",
              "|---|---|---|---|---|---|---|"]
    for key, p in PAPER_TABLE_I.items():
        f = lambda v, d=1: f"{v[0]:.{d}f}" + ("" if v[1] is None else f" ± {v[1]:.{d}f}")
        lines.append(f"| {p['label']} | {f(p['n_eject_total'])} | {f(p['n_push_total'])} | "
                     f"{f(p['delta_L_max'], 2)} | {f(p['delta_N_max'])} | "
                     f"{p['m_delta_L'][0]:.2f} ± {p['m_delta_L'][1]:.2f} ({p['m_delta_L'][2]:.2f}) | "
                     f"{p['m_delta_N'][0]:.2f} ± {p['m_delta_N'][1]:.2f} ({p['m_delta_N'][2]:.2f}) |")
    (RESULTS / "fidelity_study.md").write_text("\n".join(lines) + "\n")
    write_digest(rows)
    print(f"wrote {RESULTS / 'fidelity_study.md'}, .json and fidelity_digest.md")


def write_digest(rows: list[dict]) -> None:
    """``results/fidelity_digest.md``: the study's headline columns, one line
    per variant with what it changes (the README's table of open choices)."""
    lines = ["| variant | what it changes | R | N_eject^tot | N_push^tot | travel (D_d) | "
             "stopped by |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        what = r["what"].replace(", damped Verlet dt 0.4 with coasting", "")
        stops = ", ".join(f"{k.replace('max_', '')} {v}" for k, v in r["stop_reasons"].items())
        lines.append(f"| {r['variant']}{' (part-way)' if r.get('partial') else ''} | {what} | "
                     f"{r['realisations']} | {_cell(r['n_eject_total'])} | "
                     f"{_cell(r['n_push_total'], 0)} | {_cell(r['travel_D_d'], 2)} | {stops} |")
    (RESULTS / "fidelity_digest.md").write_text(
        "# The fidelity study at a glance\n\nMade by `python scripts/fidelity_study.py table` "
        "(all columns: fidelity_study.md). Mean ± sample sd over the realisations.\n\n"
        + "\n".join(lines) + "\n")


def promote(name: str, preset_name: str, runs: Path, out: Path) -> Path:
    """Keep a finished variant as a Table I row: its results in the compact
    archive form at ``out/<preset>.nc``, where ``scripts/reproduce_table1.py
    --out <out>`` reuses it. The variant must be the preset as it is now
    (the same scene), with the seed the script uses."""
    import jaxdig
    from jaxdig import results

    ds = jaxdig.load(runs / f"{name}.nc")
    want = jaxdig.preset(preset_name)
    if results.scene_of(ds) != want:
        raise SystemExit(f"{name}: its scene is not the preset {preset_name!r} as it is now")
    out.mkdir(parents=True, exist_ok=True)
    ds.attrs["row_wall_s"] = ds.attrs.get("fidelity_wall_s", float("nan"))
    path = results.save(results.compact(ds), out / f"{preset_name}.nc")
    print(f"{name} -> {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return path


def compare(variants: list[str], runs: Path, name: str) -> Path:
    """The fidelity table of a set of variants, one per Table I row (each
    keeps its row's preset name): every column against the paper's, z in
    combined standard errors, whether it lies within the paper's error bar
    (:func:`jaxdig.analysis.paper_comparison`), and each variant's wall
    time; written to ``benchmarks/results/fidelity_compare_<name>.md``."""
    import jaxdig
    from jaxdig import analysis

    analyses, walls = [], []
    for v in variants:
        ds = jaxdig.load(runs / f"{v}.nc")
        analyses.append(analysis.analyze(ds, n_boot=0))
        walls.append((v, int(ds.sizes["realisation"]), int(ds.n_bumps.sum()),
                      float(ds.attrs.get("fidelity_wall_s", math.nan))))
    cmp = analysis.paper_comparison(analysis.table(analyses))
    text = [f"# Fidelity table: {', '.join(variants)}", "",
            "Ours / the paper's, mean ± sd, and z, the difference in combined standard errors of "
            "the two means; bold: within the paper's error bar. Made by `python "
            f"scripts/fidelity_study.py compare {' '.join(variants)} --name {name}` from the "
            "variants' runs.", "", analysis.render_comparison(cmp), "",
            "| variant | realisations | bumps | wall time of its last call (two workers; a resumed run's "
            "earlier calls not included) |",
            "|---|---|---|---|"]
    text += [f"| {v} | {r} | {b:,} | {w / 60:.1f} min |" for v, r, b, w in walls]
    path = RESULTS / f"fidelity_compare_{name}.md"
    path.write_text("\n".join(text) + "\n")
    print("\n".join(text))
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="the variants")
    pr = sub.add_parser("run", help="run variants to the stop rule (resumable)")
    pr.add_argument("variants", nargs="+", metavar="VARIANT")
    pr.add_argument("--workers", type=int, default=2)
    pr.add_argument("--realisations", type=int, default=None,
                    help="override the variant's realisations")
    pr.add_argument("--seed", type=int, default=0)
    pr.add_argument("--runs", type=Path, default=RUNS)
    pp = sub.add_parser("promote", help="keep finished variants as the Table I rows")
    pp.add_argument("pairs", nargs="+", metavar="VARIANT=PRESET")
    pp.add_argument("--runs", type=Path, default=RUNS)
    pp.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "runs" / "table1")
    pc = sub.add_parser("compare", help="the fidelity table of one variant per Table I row")
    pc.add_argument("variants", nargs="+", metavar="VARIANT")
    pc.add_argument("--name", required=True, help="results/fidelity_compare_NAME.md")
    pc.add_argument("--runs", type=Path, default=RUNS)
    pt = sub.add_parser("table", help="summarise the finished variants")
    pt.add_argument("--runs", type=Path, default=RUNS)
    pt.add_argument("variants", nargs="*", metavar="VARIANT")
    pt.add_argument("--partial", action="store_true",
                    help="also variants still running, from their checkpoints")
    args = p.parse_args(argv)
    if args.cmd == "list":
        for name, v in VARIANTS.items():
            print(f"{name:24s} {v['base']:16s} R={v['realisations']}  {v['what']}")
        return
    if args.cmd == "run":
        unknown = [n for n in args.variants if n not in VARIANTS]
        if unknown:
            raise SystemExit(f"unknown variant {unknown[0]!r}; see 'list'")
        for name in args.variants:
            run_variant(name, args.runs, args.workers, args.realisations, args.seed)
        return
    if args.cmd == "compare":
        compare(args.variants, args.runs, args.name)
        return
    if args.cmd == "promote":
        for pair in args.pairs:
            name, _, preset_name = pair.partition("=")
            promote(name, preset_name, args.runs, args.out)
        return
    write_table(args.runs, args.variants or None, partial=args.partial)


if __name__ == "__main__":
    main()
