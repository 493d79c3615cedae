"""The fidelity screen: short runs that rank the inputs the paper does not
state by what they do to Table I's rows.

Each *lever* is a sweep file in ``benchmarks/sweeps/screen/`` (run by
:func:`jaxdig.sweep` on a Dask ``LocalCluster``): the walled or periodic
0.762 preset with one unstated input varied (the recess side, the
relaxation tolerances on the authors' measures, the square box's side with
the drag 5 d_s / L tied to it, the eject offset and the capture check, the
packing's preparation, the grain count's rounding, the start), or with two
or three of them together (``combo-*``); ``validate-*`` are points that
the fidelity study ran to the stop rule, against which the screen is
checked. Every point is 4 realisations x 4,000 bumps (seed 11), a minute
or two on two cores, and gives three measures that settle within that
length:

- ``eject_rate``: grains ejected per 1,000 pushes (pooled over the
  realisations, and its sd over them);
- ``pace``: pushes per 0.1 D_d of travel along the heading over the first
  0.5 D_d (the pushes at the first passage of 0.5 D_d, over 5), or over the
  whole run where it travelled less (then marked, a bound from below on
  the pace of the first 0.5 D_d wherever the digger is slowing);
- ``mean_delta_L``: the mean distance between consecutive ejection events
  (d_s);
- ``eaten``: grains ejected per 0.1 D_d of travel along the heading (the
  product of the two rates above, over the whole run): how much of what
  lies in its way the digger swallows rather than pushes aside.

``run`` runs levers (missing points only; rerun after an interruption);
``table`` summarises every point with results into
``benchmarks/results/fidelity_screen.json`` (kept in git; a point whose run
is not on this machine keeps its committed row) and writes
``fidelity_screen.md``: every point beside the preset, each lever's range
(also written between markers in docs/fidelity.md), and the check of
the screen against the full rows (Spearman's rank correlation of each
measure with its full-row counterpart over the validation points).

    python scripts/fidelity_screen.py list
    python scripts/fidelity_screen.py run walls-recess pbc-recess --workers 2
    python scripts/fidelity_screen.py run all
    python scripts/fidelity_screen.py table
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _pages import write_between  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LEVERS = ROOT / "benchmarks" / "sweeps" / "screen"
RUNS = ROOT / "benchmarks" / "runs" / "screen"
RESULTS = ROOT / "benchmarks" / "results"
STUDY = RESULTS / "fidelity_study.json"

#: what the paper's rows give for the screen's measures: grains ejected per
#: 1,000 pushes (N_eject^tot / N_push^tot), and for the periodic row pushes
#: per 0.1 D_d (N_push^tot over its D_d of travel; the walled row's runs
#: end at 50 ejections short of D_d, so only a bound: 15,674 pushes for at
#: most 0.9 D_d)
PAPER = {"walls": {"eject_rate": 1000 * 50 / 15674.2, "pace_at_least": 15674.2 / 9,
                   "eaten_at_least": 50 / 9},
         "pbc": {"eject_rate": 1000 * 23.7 / 7796.7, "pace": 7796.7 / 10, "eaten": 23.7 / 10},
         "t686": {"eject_rate": 1000 * 26.4 / 8693.8, "eaten": 26.4 / 10},
         "t610": {"eject_rate": 1000 * 20.1 / 4446.8, "eaten": 20.1 / 10}}

#: screen point (lever, point name) -> the fidelity study's variant run to
#: the stop rule with the same model (benchmarks/results/fidelity_study.json;
#: the study's low-drag runs relax at dt 0.4, the presets at dt 0.6, which
#: has the same statistics)
VALIDATION = {
    ("walls-recess", "digger.recess=2"): "walls-sq30",
    ("walls-recess", "digger.recess=2.5"): "walls-sq30-recess2.5",
    ("walls-recess", "digger.recess=3"): "walls-sq30-recess3",
    ("walls-protocol", "protocol.eject_offset=1,protocol.capture_check=relaxed"):
        "walls-sq30-eject1",
    ("walls-protocol", "protocol.eject_offset=5,protocol.capture_check=relaxed"):
        "walls-sq30-eject5",
    ("walls-tol", "relax.tol_pe=1e-12"): "walls-authors-program",
    ("validate-walls-mass", "digger.mass=13.6"): "walls-sq30-mass13.6",
    ("validate-walls-radius", "contact.wall_law=radius"): "walls-sq30-radius-wall",
    ("validate-walls-mu", "contact.mu=0.5"): "walls-mu0.5",
    ("validate-walls-mu", "contact.mu=1"): "walls-mu1",
    ("validate-walls-spec", "contact.mu=5"): "walls-mu5",
    ("pbc-recess", "digger.recess=2"): "pbc-sq30",
    ("validate-pbc-mu", "contact.mu=0.5"): "pbc-mu0.5",
    ("validate-pbc-mu", "contact.mu=1"): "pbc-mu1",
    ("validate-pbc-spec", "contact.mu=5"): "pbc-mu5",
}

#: the preset's own point in each row's levers (the reference of the table)
PRESET_POINT = {"walls": ("walls-recess", "digger.recess=2"),
                "pbc": ("pbc-recess", "digger.recess=2"),
                "t686": ("t686-prep", "grains.thin_fraction=0.1"),
                "t610": ("t610-prep", "grains.thin_fraction=0.2")}


def lever_names() -> list[str]:
    return sorted(p.stem for p in LEVERS.glob("*.toml"))


def row_of(lever: str) -> str:
    """The Table I row a lever belongs to (walls, pbc, t686, t610)."""
    head = lever.split("-")[1] if lever.startswith(("validate-", "combo-")) else lever.split("-")[0]
    return head


# --------------------------------------------------------------------------
# measures
# --------------------------------------------------------------------------

def measures(ds) -> dict:
    """The screen's measures of one point's results (module docstring), per
    realisation and pooled."""
    from jaxdig import results

    scene = results.scene_of(ds)
    d_d = scene.digger.diameter
    e = np.asarray(scene.heading_vector)
    start = ds["initial_digger_position"].values
    per = {"pushes": [], "ejected": [], "travel": [], "pace": [], "pace_reached": [],
           "mean_delta_L": [], "events": [], "steps_per_bump": [], "status": [], "eaten": []}
    for r in range(ds.sizes["realisation"]):
        n = int(ds["n_bumps"].values[r])
        kind = ds["bump_kind"].values[r, :n]
        pos = ds["digger_position"].values[r, :n].astype(np.float64)
        x = (pos - start[r]) @ e / d_d
        pushes = ds["n_push"].values[r, :n].astype(np.int64)
        total_push = int(ds["n_push_total"].values[r])
        reached = bool(np.any(x >= 0.5 - 1e-9))
        if reached:
            pace = pushes[int(np.argmax(x >= 0.5 - 1e-9))] / 5.0
        else:
            pace = total_push / max(x[-1], 1e-9) * 0.1
        ev = pos[kind == results.BUMP_EJECTION]
        step = np.linalg.norm(np.diff(ev, axis=0), axis=1) if len(ev) > 1 else np.zeros(0)
        per["pushes"].append(total_push)
        per["ejected"].append(int(ds["n_eject_total"].values[r]))
        per["travel"].append(float(x[-1]))
        per["pace"].append(float(pace))
        per["pace_reached"].append(reached)
        per["mean_delta_L"].append(float(step.mean()) if step.size else math.nan)
        per["eaten"].append(0.1 * float(ds["n_eject_total"].values[r]) / max(float(x[-1]), 1e-3))
        per["events"].append(int(len(ev)))
        per["steps_per_bump"].append(float(ds["total_steps"].values[r]) / max(n, 1))
        per["status"].append(str(ds["stop_reason"].values[r]))
    pushes, ejected = np.asarray(per["pushes"], float), np.asarray(per["ejected"], float)
    rates = 1000 * ejected / np.maximum(pushes, 1)
    sd = lambda v: float(np.std(v, ddof=1)) if len(v) > 1 else math.nan
    dl = np.asarray(per["mean_delta_L"], float)
    return {
        "per_realisation": per,
        "eject_rate": float(1000 * ejected.sum() / max(pushes.sum(), 1)),
        "eject_rate_sd": sd(rates),
        "pace": float(np.mean(per["pace"])), "pace_sd": sd(per["pace"]),
        "pace_reached": all(per["pace_reached"]),
        "mean_delta_L": float(np.nanmean(dl)) if np.any(np.isfinite(dl)) else math.nan,
        "eaten": float(0.1 * ejected.sum() / max(float(np.sum(per["travel"])), 1e-3)),
        "eaten_sd": sd(per["eaten"]),
        "travel": float(np.mean(per["travel"])),
        "steps_per_bump": float(np.mean(per["steps_per_bump"])),
        "bumps": int(ds["n_bumps"].values.sum()),
    }


# --------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------

def run(levers: list[str], workers: int) -> None:
    """Every missing point of ``levers`` on one LocalCluster of ``workers``
    single-threaded processes, the levers' sweeps fed to it together."""
    from distributed import Client, LocalCluster

    from jaxdig import sweeps

    specs = [(name, sweeps.load_spec(LEVERS / f"{name}.toml")) for name in levers]
    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        def one(item):
            name, spec = item
            report = sweeps.run_sweep(spec, RUNS / name, client=client, progress=False)
            print(f"{name}: {len(report.computed)} computed, {len(report.reused)} found, "
                  f"{len(report.failed)} failed, {time.perf_counter() - t0:.0f} s into the run",
                  flush=True)
            for point, why in report.failed.items():
                print(f"  {point}: {why}", flush=True)
            return report

        with ThreadPoolExecutor(max_workers=max(1, len(specs))) as pool:
            reports = list(pool.map(one, specs))
    failed = sum(len(r.failed) for r in reports)
    print(f"screen: {len(specs)} levers in {time.perf_counter() - t0:.0f} s, {failed} points failed")


# --------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------

def _spearman(a, b) -> float:
    from scipy.stats import spearmanr

    ok = np.isfinite(a) & np.isfinite(b)
    return float(spearmanr(np.asarray(a)[ok], np.asarray(b)[ok]).statistic) if ok.sum() > 2 else math.nan


def collect() -> dict:
    """Every point with results on this machine, measured; the committed
    rows of points whose runs are not here are kept."""
    import jaxdig
    from jaxdig import sweeps

    old = {}
    path = RESULTS / "fidelity_screen.json"
    if path.exists():
        old = {(p["lever"], p["point"]): p for p in json.loads(path.read_text())["points"]}
    points = []
    for lever in lever_names():
        spec = sweeps.load_spec(LEVERS / f"{lever}.toml")
        for values in spec.points():
            name = sweeps.point_name(values)
            file = RUNS / lever / f"{name}.nc"
            if file.exists():
                ds = jaxdig.load(file)
                row = {"lever": lever, "point": name, "values": values, "row": row_of(lever),
                       "realisations": int(ds.sizes["realisation"]), "seed": int(ds.attrs["seed"]),
                       **measures(ds)}
                scene = spec.scene_at(values)
                row["changes"] = {k: v for k, v in scene.flat().items()
                                  if v != spec.base.flat().get(k) and k != "name"}
                row["wall_s"] = float(ds["wall_time"].values) if "wall_time" in ds else math.nan
                points.append(row)
            elif (lever, name) in old:
                points.append(old[(lever, name)])
    return {"points": points}


def _full_rows() -> dict:
    """The fidelity study's full rows by variant: ejections per 1,000
    pushes, pushes per 0.1 D_d over the first 0.3 D_d, mean Delta L^max."""
    rows = json.loads(STUDY.read_text())["rows"]
    out = {}
    for r in rows:
        out[r["variant"]] = {
            "eject_rate": 1000 * r["n_eject_total"][0] / r["n_push_total"][0],
            "pace": r.get("pushes_per_0.1D_d_first3", math.nan),
            "push_per_D_d": r["n_push_total"][0] / max(r["travel_D_d"][0], 1e-9),
            "eaten": 0.1 * r["n_eject_total"][0] / max(r["travel_D_d"][0], 1e-9),
            "realisations": r["realisations"]}
    return out


def write_tables(data: dict) -> str:
    by_key = {(p["lever"], p["point"]): p for p in data["points"]}
    lines = ["# The fidelity screen", "",
             "Made by `python scripts/fidelity_screen.py table` from the runs of "
             "`python scripts/fidelity_screen.py run all` (sweep files in "
             "`benchmarks/sweeps/screen/`): every point 4 realisations x 4,000 bumps, seed 11. "
             "Ejected: grains per 1,000 pushes (pooled; ± sd over realisations). Pace: pushes per "
             "0.1 D_d over the first 0.5 D_d (≥: the digger travelled less in 4,000 bumps, the "
             "pace over its whole run). Mean ΔL: between consecutive ejection events, d_s. "
             "Eaten: grains ejected per 0.1 D_d of travel. Travel: at the end, D_d. The "
             "paper: ejected 3.19 (walls), 3.04 (periodic), 3.04 (0.686), 4.52 (0.610) per "
             "1,000 pushes; the periodic pace 780 pushes per 0.1 D_d, the walled at least "
             "1,742 (15,674 pushes for at most 0.9 D_d); eaten at least 5.6 (walls), 2.37 "
             "(periodic), 2.64 (0.686), 2.01 (0.610).", ""]
    for row in ("walls", "pbc", "t686", "t610"):
        pts = [p for p in data["points"] if p["row"] == row]
        if not pts:
            continue
        ref = by_key.get(PRESET_POINT[row])
        lines += [f"## {row}", "",
                  "| lever | point | ejected / 1,000 pushes | x preset | pace | x preset | "
                  "eaten | x preset | mean ΔL | travel | steps / bump | stopped |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for p in pts:
            rel = lambda k: (f"{p[k] / ref[k]:.2f}" if ref and ref[k] else "-")
            stops = {}
            for s in p["per_realisation"]["status"]:
                stops[s] = stops.get(s, 0) + 1
            pace = ("" if p["pace_reached"] else "≥ ") + f"{p['pace']:.0f} ± {p['pace_sd']:.0f}"
            lines.append(
                f"| {p['lever']} | {p['point']} | {p['eject_rate']:.2f} ± {p['eject_rate_sd']:.2f} "
                f"| {rel('eject_rate')} | {pace} | {rel('pace')} | "
                f"{p['eaten']:.2f} ± {p['eaten_sd']:.2f} | {rel('eaten')} | {p['mean_delta_L']:.2f} | "
                f"{p['travel']:.2f} | {p['steps_per_bump']:.0f} | "
                f"{', '.join(f'{k} {v}' for k, v in sorted(stops.items()))} |")
        lines.append("")
    if STUDY.exists():
        full = _full_rows()
        lines += ["## The screen against the full rows", "",
                  "Points the fidelity study ran to the stop rule (its variant named), the screen's "
                  "measures beside the full row's: grains ejected per 1,000 pushes (N_eject^tot / "
                  "N_push^tot), and the pushes per 0.1 D_d over the first 0.3 D_d (`pace`, the "
                  "study's first three tenths) and per D_d over the whole run.", "",
                  "| screen point | study variant (R) | ejected: screen / full | pace: screen / "
                  "full (first 0.3 D_d) / full per D_d | eaten: screen / full |",
                  "|---|---|---|---|---|"]
        pairs = []
        for key, variant in VALIDATION.items():
            if key not in by_key or variant not in full:
                continue
            p, f = by_key[key], full[variant]
            pairs.append((row_of(key[0]), p, f))
            lines.append(f"| {key[0]}: {key[1]} | {variant} ({f['realisations']}) | "
                         f"{p['eject_rate']:.2f} / {f['eject_rate']:.2f} | "
                         f"{('' if p['pace_reached'] else '≥ ')}{p['pace']:.0f} / {f['pace']:.0f} / "
                         f"{f['push_per_D_d']:.0f} | {p['eaten']:.2f} / {f['eaten']:.2f} |")
        lines.append("")
        for row in ("walls", "pbc", "all"):
            sel = [(p, f) for r, p, f in pairs if row == "all" or r == row]
            if len(sel) < 3:
                continue
            rho_e = _spearman([p["eject_rate"] for p, f in sel], [f["eject_rate"] for p, f in sel])
            rho_p = _spearman([p["pace"] for p, f in sel], [f["pace"] for p, f in sel])
            rho_d = _spearman([p["pace"] for p, f in sel], [f["push_per_D_d"] for p, f in sel])
            rho_g = _spearman([p["eaten"] for p, f in sel], [f["eaten"] for p, f in sel])
            lines.append(f"- {row} ({len(sel)} points): Spearman's rho, ejected {rho_e:+.2f}; "
                         f"pace against the full first 0.3 D_d {rho_p:+.2f}, against pushes per "
                         f"D_d {rho_d:+.2f}; eaten {rho_g:+.2f}")
        lines.append("")
    lines += ["## By lever", "", "Each lever's points against the preset's own point "
              "(the range over its points).", "", lever_block(data), ""]
    text = "\n".join(lines) + "\n"
    (RESULTS / "fidelity_screen.md").write_text(text)
    return text


#: the page whose block between these markers ``table`` rewrites with
#: :func:`lever_block` (the screen's summary is never typed by hand)
SUMMARY_FILE = ROOT / "docs" / "fidelity.md"
MARK_BEGIN = "<!-- fidelity-screen: written by scripts/fidelity_screen.py table -->"
MARK_END = "<!-- /fidelity-screen -->"


def lever_block(data: dict) -> str:
    """Per lever (the validation points aside): how many points and the
    range over them of each measure against the preset's own point."""
    by_key = {(p["lever"], p["point"]): p for p in data["points"]}
    lines = ["| row | lever | points | ejected, x preset | pace, x preset | eaten, x preset |",
             "|---|---|---|---|---|---|"]
    for row in ("walls", "pbc", "t686", "t610"):
        ref = by_key.get(PRESET_POINT[row])
        if ref is None:
            continue
        for lever in lever_names():
            if lever.startswith("validate-") or row_of(lever) != row:
                continue
            pts = [p for p in data["points"] if p["lever"] == lever]
            if not pts:
                continue
            rng = []
            for k in ("eject_rate", "pace", "eaten"):
                v = [p[k] / ref[k] for p in pts if ref[k]]
                rng.append(f"{min(v):.2f}-{max(v):.2f}" if len(v) > 1 else f"{v[0]:.2f}")
            lines.append(f"| {row} | {lever} | {len(pts)} | " + " | ".join(rng) + " |")
    return "\n".join(lines)


def write_summary(data: dict) -> None:
    write_between(SUMMARY_FILE, MARK_BEGIN, MARK_END, lever_block(data))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="the levers")
    r = sub.add_parser("run", help="run levers (all: every one)")
    r.add_argument("levers", nargs="+")
    r.add_argument("--workers", type=int, default=2)
    sub.add_parser("table", help="summarise into benchmarks/results/fidelity_screen.{json,md}")
    args = ap.parse_args(argv)
    if args.cmd == "list":
        from jaxdig import sweeps

        for name in lever_names():
            spec = sweeps.load_spec(LEVERS / f"{name}.toml")
            print(f"{name}: {len(spec.points())} points")
        return 0
    if args.cmd == "run":
        names = lever_names() if args.levers == ["all"] else args.levers
        unknown = sorted(set(names) - set(lever_names()))
        if unknown:
            print(f"fidelity_screen: unknown lever {unknown[0]}, see `list`", file=sys.stderr)
            return 2
        run(names, args.workers)
        return 0
    data = collect()
    (RESULTS / "fidelity_screen.json").write_text(json.dumps(data, indent=1, default=float))
    print(write_tables(data))
    write_summary(data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
