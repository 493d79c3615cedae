"""What accuracy costs in time: every relaxer and setting, from the same
pre-bump states, against a tight reference (issue 4, benchmark 2).

1. A reference trajectory: ``--realisations`` packings of the scene, each
   relaxed and then bumped ``--bumps`` times (docs/model.md §5: capture and eject, or
   push with the realisation's own push stream), every relaxation by damped
   velocity Verlet at ``--ref-dt`` to mean PE and KE per body below
   ``--ref-tol``. This gives >= 200 (pre-bump state, bump) pairs and the
   reference's relaxed state after each.
2. Every setting in :data:`SETTINGS` relaxes all of those bumped states (a
   setting may take a subset, ``n`` in the table). One-bump errors: the
   relaxed digger's distance from the reference's, and the largest grain
   displacement from the reference's, mean and max over the bumps.
3. Time per push: the wall time of the batch (all host CPU devices, the
   engine's ``cores`` layout) over the bumps; compile time apart.

Writes ``results/accuracy_cost.{json,md}`` and the Pareto plot
``results/accuracy_cost.png`` (time per push against digger error).

    python benchmarks/accuracy_cost.py                    # paper-0.762, 10 x 20 bumps
    python benchmarks/accuracy_cost.py --scene tiny --realisations 4 --bumps 3   # smoke test
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _relaxbench as rb  # noqa: E402
from _common import RESULTS, machine_info, parse_sets, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)

import jaxdig  # noqa: E402
from jaxdig.packing import make_packings  # noqa: E402

#: engine cost per realisation-step (us) the Pareto plot's time axis uses:
#: step_throughput.py, default hybrid, `map` (one-lane loop), 10 realisations,
#: in the run whose numba loop measured 8.68 us
STEP_US = 31.7
SPEC_LABEL = "verlet dt=0.05 tol=1e-12 (SPEC)"
DEFAULT_LABEL = "hybrid dt=0.2 switch=1e-10 creep=1e-06 creep_dt=1.5 stages=3"

#: (label, scene changes, fraction of the bumps to run). The SPEC default
#: (verlet, dt 0.05, tol 1e-12) is the baseline of the step ratios.
SETTINGS = [
    ("verlet dt=0.05 tol=1e-12 (SPEC)", {"relax.method": "verlet", "relax.dt": 0.05}, 1.0),
    ("verlet dt=0.05 tol=1e-14", {"relax.method": "verlet", "relax.dt": 0.05, "relax.tol_pe": 1e-14, "relax.tol_ke": 1e-14}, 0.1),
    ("verlet dt=0.05 tol=1e-10", {"relax.method": "verlet", "relax.dt": 0.05, "relax.tol_pe": 1e-10, "relax.tol_ke": 1e-10}, 0.5),
    ("verlet dt=0.05 tol=1e-8", {"relax.method": "verlet", "relax.dt": 0.05, "relax.tol_pe": 1e-8, "relax.tol_ke": 1e-8}, 1.0),
    ("verlet dt=0.02 tol=1e-12", {"relax.method": "verlet", "relax.dt": 0.02}, 0.1),
    ("verlet dt=0.1 tol=1e-12", {"relax.method": "verlet", "relax.dt": 0.1}, 0.5),
    ("verlet dt=0.2 tol=1e-12", {"relax.method": "verlet", "relax.dt": 0.2}, 0.25),
    ("verlet dt=0.3 tol=1e-12", {"relax.method": "verlet", "relax.dt": 0.3}, 0.25),
    ("verlet dt=0.35 tol=1e-12 (edge)", {"relax.method": "verlet", "relax.dt": 0.35}, 0.1),
    ("fire (physical masses)", {"relax.method": "fire", "relax.dt": 0.05}, 0.5),
] + [
    (f"hybrid dt={dt} switch={sw:.0e}", {"relax.method": "hybrid", "relax.dt": dt, "relax.switch": sw,
                                          "relax.creep_switch": 0.0},
     1.0 if dt > 0.1 else 0.25)
    for dt in (0.05, 0.2) for sw in (1e-8, 1e-9, 1e-10, 1e-11) if dt > 0.1 or sw in (1e-9, 1e-10)
] + [
    ("hybrid dt=0.2 switch=1e-10 tol=1e-10", {"relax.method": "hybrid", "relax.dt": 0.2,
                                              "relax.switch": 1e-10, "relax.tol_pe": 1e-10,
                                              "relax.tol_ke": 1e-10, "relax.creep_switch": 0.0}, 1.0),
    # base drag integrated exactly (relax.scheme = exact-drag): stable past
    # the explicit schemes' edge, so the damped phase takes larger steps
    ("verlet exact-drag dt=0.05", {"relax.method": "verlet", "relax.scheme": "exact-drag",
                                   "relax.dt": 0.05}, 0.1),
] + [
    (f"verlet exact-drag dt={dt}", {"relax.method": "verlet", "relax.scheme": "exact-drag",
                                    "relax.dt": dt}, 0.25)
    for dt in (0.3, 0.5)
] + [
    (f"hybrid exact-drag dt={dt} switch={sw:.0e}",
     {"relax.method": "hybrid", "relax.scheme": "exact-drag", "relax.dt": dt, "relax.switch": sw,
      "relax.creep_switch": 0.0}, 1.0)
    for dt, sw in ((0.4, 1e-10),)
] + [
    # the hybrid's overdamped creep phase (relax.creep_switch, creep_dt)
    (f"hybrid dt=0.2 switch={sw:.0e} creep={cs:.0e} creep_dt={cdt}",
     {"relax.method": "hybrid", "relax.dt": 0.2, "relax.switch": sw, "relax.creep_switch": cs,
      "relax.creep_dt": cdt, "relax.creep_stages": 1}, 1.0)
    for sw, cs, cdt in ((1e-10, 1e-8, 1.0), (1e-10, 1e-8, 0.5), (1e-10, 1e-7, 1.0),
                        (1e-10, 1e-6, 1.0), (1e-10, 1e-5, 1.0), (1e-11, 1e-7, 1.0),
                        (1e-10, 1e-7, 1.5), (1e-10, 1e-7, 2.0), (1e-10, 1e-7, 3.0))
] + [
    # the creep by the s-stage Runge-Kutta-Chebyshev step (relax.creep_stages)
    (f"hybrid dt=0.2 switch={sw:.0e} creep={cs:.0e} creep_dt={cdt} stages={st}",
     {"relax.method": "hybrid", "relax.dt": 0.2, "relax.switch": sw, "relax.creep_switch": cs,
      "relax.creep_dt": cdt, "relax.creep_stages": st}, 1.0)
    for sw, cs, cdt, st in ((1e-10, 1e-7, 1.5, 2), (1e-10, 1e-7, 1.5, 3), (1e-10, 1e-7, 1.5, 4),
                            (1e-10, 1e-7, 1.5, 6), (1e-10, 1e-7, 2.0, 4), (1e-10, 1e-6, 1.5, 3),
                            (1e-10, 1e-6, 1.5, 4), (1e-10, 1e-5, 1.5, 3), (1e-10, 1e-4, 1.5, 3),
                            (1e-10, 1e-4, 1.0, 3), (1e-10, 1e-4, 0.5, 4), (1e-9, 1e-6, 1.5, 3))
] + [
    # float32 cannot relax paper-0.762 below a mean energy of ~6e-7
    # (Scene.float32_pe_floor), so it is compared at a tolerance it reaches
    ("verlet dt=0.2 tol=1e-6", {"relax.method": "verlet", "relax.dt": 0.2, "relax.tol_pe": 1e-6,
                                "relax.tol_ke": 1e-6}, 1.0),
    ("verlet dt=0.2 tol=1e-6 float32",
     {"relax.method": "verlet", "relax.dt": 0.2, "relax.tol_pe": 1e-6, "relax.tol_ke": 1e-6,
      "numerics.dtype": "float32", "relax.max_steps": 50_000}, 1.0),
] + [
    # low drag (the paper's mu ~ 5 d_s / L, docs/model.md §3): the dynamics is underdamped,
    # so the candidates are damped Verlet at larger steps and the damped phase
    # handing over to FIRE without the overdamped creep
    (f"verlet dt={dt} tol=1e-12", {"relax.method": "verlet", "relax.dt": dt}, 1.0)
    for dt in (0.4, 0.5)
] + [
    # the digger's free flights taken by their exact solution (relax.coast)
    (f"verlet dt={dt} tol=1e-12 coast", {"relax.method": "verlet", "relax.dt": dt, "relax.coast": True},
     1.0)
    for dt in (0.05, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 1.0)
] + [
    (f"hybrid dt={dt} switch={sw:.0e} no-creep",
     {"relax.method": "hybrid", "relax.dt": dt, "relax.switch": sw, "relax.creep_switch": 0.0}, 1.0)
    for dt in (0.3, 0.4) for sw in (1e-7, 1e-8, 1e-9, 1e-10)
]


def reference_trajectory(scene, ref, realisations, bumps, seed, cache: Path | None):
    """Pre-bump states, bumped configurations and the reference's relaxed
    states, flattened over (bump, realisation)."""
    if cache is not None and cache.exists():
        z = np.load(cache)
        print(f"reference trajectory from {cache}")
        return {k: z[k] for k in z.files}
    pk = make_packings(scene, realisations, seed=seed)
    diam = pk.diameters
    zeros = np.zeros_like(pk.positions)
    state, steps, status, sec = rb.relax_batch(ref, pk.positions, zeros, diam, pk.digger_position,
                                               np.zeros((realisations, 2)))
    keys = rb.push_keys(seed, range(realisations))
    n_push = np.zeros(realisations, int)
    out = {k: [] for k in ("pre_vel", "pre_dvel", "pos", "dpos", "captured", "ref_pos", "ref_dpos",
                           "ref_steps", "diam")}
    for k in range(bumps):
        t0 = time.perf_counter()
        pos, dpos, cap = rb.apply_bumps(scene, state, diam, keys, n_push)
        n_push += ~cap
        new, steps, status, sec = rb.relax_batch(ref, pos, state.vel, diam, dpos, state.dvel)
        if np.any(status != 0):
            raise RuntimeError(f"reference relaxation failed at bump {k + 1}: status {status}")
        for name, v in (("pre_vel", state.vel), ("pre_dvel", state.dvel), ("pos", pos),
                        ("dpos", dpos), ("captured", cap), ("ref_pos", new.pos),
                        ("ref_dpos", new.dpos), ("ref_steps", steps), ("diam", diam)):
            out[name].append(v)
        state = new
        print(f"reference bump {k + 1}/{bumps}: {steps.mean():.0f} steps mean, "
              f"{int(cap.sum())} captures, {time.perf_counter() - t0:.0f} s", flush=True)
    out = {k: np.concatenate(v) for k, v in out.items()}
    if cache is not None:
        np.savez(cache, **out)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--realisations", type=int, default=10)
    ap.add_argument("--bumps", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ref-dt", type=float, default=0.05)
    ap.add_argument("--ref-tol", type=float, default=1e-16)
    ap.add_argument("--reference", choices=("tight", "euler-creep"), default="tight",
                    help="tight: damped Verlet at --ref-dt, --ref-tol (the accuracy reference); "
                         "euler-creep: the hybrid with the Euler creep (creep_stages 1) at the "
                         "scene's other settings, to measure a setting against it cheaply "
                         "(writes accuracy_cost_vs_euler_creep)")
    ap.add_argument("--cache", type=Path, default=None,
                    help="npz file to keep (or reuse) the reference trajectory")
    ap.add_argument("--only", action="append", default=None,
                    help="run only settings whose label contains this (repeatable: any of them)")
    ap.add_argument("--rows", type=Path, default=None,
                    help="JSON-lines file: each finished row is appended, and rows already in it "
                         "are reused (an interrupted benchmark continues)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="change a scene field of every setting and the reference "
                         "(e.g. --set contact.mu=0.16667); repeatable")
    ap.add_argument("--name", default=None, help="results/accuracy_cost_NAME.{json,md,png}")
    args = ap.parse_args(argv)

    scene = preset(args.scene).replace(parse_sets(args.set))
    if args.reference == "tight":
        ref = scene.replace({"relax.method": "verlet", "relax.dt": args.ref_dt, "relax.tol_pe": args.ref_tol,
                             "relax.tol_ke": args.ref_tol, "relax.max_steps": 10_000_000})
        ref_text = f"damped Verlet one-eval, dt {args.ref_dt}, tol {args.ref_tol}"
    else:
        ref = scene.replace({"relax.method": "hybrid", "relax.creep_stages": 1})
        ref_text = (f"hybrid, Euler creep (dt {ref.relax.dt}, creep {ref.relax.creep_switch:g} "
                    f"at creep_dt {ref.relax.creep_dt}, switch {ref.relax.switch:g}, tol {ref.relax.tol_pe:g})")
    t0 = time.perf_counter()
    data = reference_trajectory(scene, ref, args.realisations, args.bumps, args.seed, args.cache)
    ref_seconds = time.perf_counter() - t0
    n_all = len(data["pos"])
    rows = []
    done = {}
    if args.rows is not None and args.rows.exists():
        done = {r["setting"]: r for r in map(json.loads, args.rows.read_text().splitlines()) if r}
    baseline_steps = None
    for label, change, frac in SETTINGS:
        if args.only and not any(o in label for o in args.only):
            continue
        if label in done:
            rows.append(done[label])
            if "(SPEC)" in label:
                baseline_steps = done[label]["steps_mean"]
            continue
        s = scene.replace(change)
        n = max(2, int(round(frac * n_all)))
        idx = np.arange(n)
        sub = lambda k: data[k][idx]
        # compile (a one-step run of the same batch shape), then time the batch
        tc = time.perf_counter()
        rb.relax_batch(s.replace({"relax.max_steps": 1}), sub("pos"), sub("pre_vel"), sub("diam"),
                       sub("dpos"), sub("pre_dvel"))
        compile_s = time.perf_counter() - tc
        state, steps, status, sec = rb.relax_batch(s, sub("pos"), sub("pre_vel"), sub("diam"),
                                                   sub("dpos"), sub("pre_dvel"))
        ok = status == 0
        derr = np.linalg.norm(state.dpos - sub("ref_dpos"), axis=-1)
        gerr = np.max(np.linalg.norm(state.pos - sub("ref_pos"), axis=-1), axis=-1)
        finite = np.isfinite(derr) & np.isfinite(gerr)
        mean_steps = float(np.mean(steps))
        if baseline_steps is None and "(SPEC)" in label:
            baseline_steps = mean_steps
        row = {
            "setting": label, "n": int(n), "ok": int(ok.sum()),
            "steps_mean": mean_steps, "steps_median": float(np.median(steps)),
            "steps_max": int(np.max(steps)),
            "step_ratio_vs_SPEC": (baseline_steps / mean_steps) if baseline_steps else float("nan"),
            "ms_per_push": 1e3 * sec / n, "us_per_step": 1e6 * sec / max(1, steps.sum()),
            "digger_err_mean": float(np.mean(derr[finite])) if finite.any() else float("nan"),
            "digger_err_max": float(np.max(derr[finite])) if finite.any() else float("nan"),
            "grain_err_mean": float(np.mean(gerr[finite])) if finite.any() else float("nan"),
            "grain_err_max": float(np.max(gerr[finite])) if finite.any() else float("nan"),
            "statuses": ",".join(f"{c}:{int(np.sum(status == c))}" for c in np.unique(status)),
            "compile_s": compile_s,
        }
        rows.append(row)
        if args.rows is not None:
            with open(args.rows, "a") as f:
                f.write(json.dumps(row) + "\n")
        print(" | ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()),
              flush=True)

    if baseline_steps:  # rows read back from --rows may predate the SPEC row
        for r in rows:
            r["step_ratio_vs_SPEC"] = baseline_steps / r["steps_mean"]
    meta = machine_info() | {
        "scene": args.scene, "realisations": args.realisations, "bumps": args.bumps,
        "pairs": n_all, "captures": int(np.sum(data["captured"])),
        "reference": ref_text, "changes": parse_sets(args.set),
        "reference_steps_mean": float(np.mean(data["ref_steps"])),
        "reference_seconds": ref_seconds,
        "command": "python benchmarks/accuracy_cost.py " + " ".join(argv or sys.argv[1:]),
    }
    name = "accuracy_cost" if args.scene == "paper-0.762" else f"accuracy_cost_{args.scene}"
    if args.name:
        name = f"accuracy_cost_{args.name}"
    if args.reference != "tight":
        name += "_vs_" + args.reference.replace("-", "_")
    write_tables(name, rows, meta)
    if args.reference == "tight":  # errors against a relaxer, not the reference, are no Pareto front
        pareto(rows, RESULTS / f"{name}.png", meta)


def pareto(rows, path: Path, meta, step_us: float = STEP_US) -> None:
    """Steps (and time) per push against the mean one-bump digger error,
    bars to the max; the Pareto front is drawn and labelled.

    The x axis is the mean step count per push, which does not depend on
    the machine's load; the top axis converts it to wall time per
    realisation-push at ``step_us`` microseconds per realisation-step
    (``step_throughput.py``'s engine figure). The measured wall times,
    taken beside other jobs, are in the table. Rows whose setting ends in
    ``lagged-digger`` (kept from the Chebyshev creep before its digger took
    the midpoint force) are drawn open and grey, off the front and
    unlabelled."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    done = [r for r in rows if np.isfinite(r["digger_err_mean"]) and r["ok"] == r["n"]]
    old = [r for r in done if r["setting"].endswith("lagged-digger")]
    ok = [r for r in done if not r["setting"].endswith("lagged-digger")]
    for r in old:
        lo = r["digger_err_mean"]
        ax.errorbar(r["steps_mean"], lo, yerr=[[0], [r["digger_err_max"] - lo]], fmt="D", mfc="none",
                    color="0.6", capsize=2, alpha=0.8)
    for r in ok:
        kind = r["setting"].split()[0]
        style = {"verlet": ("o", "C0"), "hybrid": ("s", "C1"), "fire": ("^", "C3")}[kind]
        if "creep" in r["setting"] and "no-creep" not in r["setting"]:
            style = ("D", "C4")
        if r["setting"].endswith(" coast"):
            style = ("v", "C5")
        if "float32" in r["setting"]:
            style = (style[0], "C2")
        lo = r["digger_err_mean"]
        ax.errorbar(r["steps_mean"], lo, yerr=[[0], [r["digger_err_max"] - lo]], fmt=style[0],
                    color=style[1], capsize=2, alpha=0.8)
    # Pareto front: no other setting has both fewer steps and a smaller mean error
    front = sorted((r for r in ok if not any(
        o["steps_mean"] < r["steps_mean"] and o["digger_err_mean"] < r["digger_err_mean"] for o in ok)),
        key=lambda r: r["steps_mean"])
    ax.plot([r["steps_mean"] for r in front], [r["digger_err_mean"] for r in front], "k-", lw=0.6,
            label="Pareto front")
    label = set(id(r) for r in front) | set(id(r) for r in ok if r["setting"] in (DEFAULT_LABEL, SPEC_LABEL))
    k = 0
    for r in sorted(ok, key=lambda r: r["steps_mean"]):
        if id(r) in label:
            text = (r["setting"].replace(" tol=1e-12", "").replace("hybrid dt=0.2 ", "hybrid ")
                    .replace("switch=1e-10 creep", "creep").replace("creep_dt=", "dt "))
            if r["setting"] == DEFAULT_LABEL:
                text = "DEFAULT: " + text
            ax.annotate(text, (r["steps_mean"], r["digger_err_mean"]), fontsize=6, rotation=-35,
                        xytext=(2, -6 - 14 * (k % 2)), textcoords="offset points")
            k += 1
    ax.axhline(1e-3, color="grey", ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("integration steps per push (mean)")
    ax.set_ylabel("one-bump digger error vs reference (d_s); bar to max")
    top = ax.secondary_xaxis("top", functions=(lambda n: n * step_us * 1e-3, lambda t: t / (step_us * 1e-3)))
    top.set_xlabel(f"wall time per realisation-push (ms) at {step_us:g} us per realisation-step",
                   fontsize=8)
    for marker, color, name in (("o", "C0", "damped Verlet"), ("s", "C1", "hybrid"),
                                ("D", "C4", "hybrid with creep"), ("^", "C3", "FIRE"),
                                ("v", "C5", "damped Verlet with coasting"),
                                ("o", "C2", "float32")):
        ax.plot([], [], marker, color=color, label=name)
    if old:
        ax.plot([], [], "D", mfc="none", color="0.6", label="Chebyshev creep, lagged digger force")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(f"{meta['scene']}: {meta['pairs']} bumps, reference {meta['reference']}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
