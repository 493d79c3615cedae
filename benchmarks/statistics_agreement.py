"""Do the digging statistics depend on the relaxer? (issue 4, benchmark 2,
fixed-budget part).

Runs the same realisations (same packings, same push streams) with the
docs/model.md §5 damped Verlet (``relax.method = verlet``, dt 0.05) and with each
relaxer setting in ``--settings``, on a fixed budget of realisations x bumps,
and compares with two-sample Kolmogorov-Smirnov tests:

- the digger's advance along the heading per push (relaxed position after
  the push minus before it), every push of every realisation;
- Delta N_push, the pushes between consecutive ejection events (docs/model.md §6);
- ejections per 1,000 pushes (reported, with its Poisson error).

Each KS test is reported twice: on the pooled samples (which treats every
push as independent), and with whole realisations permuted between the two
runs (:func:`jaxdig.analysis.compare.permutation_ks`), which allows for the pushes of one
realisation being correlated.

Trajectories of different relaxers drift apart after a few bumps (the
protocol amplifies small differences), so only distributions can agree.

    python benchmarks/statistics_agreement.py                          # tiny at tol 1e-12
    python benchmarks/statistics_agreement.py --scene paper-0.762 --bumps 100

The SPEC baseline at the issue's budget (10 x 2,000 paper bumps, ~10^5 steps
a push) takes hours; it can run as a resumable ``jaxdig run`` instead, over
as many sittings as it needs, and be read back:

    python benchmarks/statistics_agreement.py --scene paper-0.762 --bumps 2000 \
        --baseline-scene-out base.toml        # writes the scene, prints the command
    jaxdig run --scene base.toml ... --out base.nc   # (--resume after a stop)
    python benchmarks/statistics_agreement.py --scene paper-0.762 --bumps 2000 \
        --baseline-run base.nc --strategy map --workers 2

or with ``--run-dir RUNS``, which keeps every run of the comparison (SPEC's
or a ``--baseline`` setting's) as ``RUNS/<label>.nc`` and checkpoints it
while it runs, so the same command resumes after a stop. While it runs (or
between sittings), ``--partial`` with the same arguments compares on what
the SPEC run has done so far: each realisation's first B bumps, B the fewest
any has, read from its checkpoints (:func:`jaxdig.peek`), against the other
settings run to B bumps; a realisation's first B bumps are those of a run to
B bumps, so this is the comparison at a budget of B bumps.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, parse_sets, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)

from jaxdig.analysis.compare import permutation_ks, push_samples as observables  # noqa: E402

SETTINGS = {
    "hybrid dt=0.2 switch=1e-9": {"relax.method": "hybrid", "relax.dt": 0.2, "relax.switch": 1e-9,
                                  "relax.creep_switch": 0.0},
    "hybrid dt=0.2 switch=1e-10": {"relax.method": "hybrid", "relax.dt": 0.2, "relax.switch": 1e-10,
                                   "relax.creep_switch": 0.0},
    "hybrid dt=0.2 switch=1e-10 creep=1e-7 creep_dt=1.5": {
        "relax.method": "hybrid", "relax.dt": 0.2, "relax.switch": 1e-10, "relax.creep_switch": 1e-7,
        "relax.creep_dt": 1.5, "relax.creep_stages": 1},
    "hybrid dt=0.2 switch=1e-10 creep=1e-7 creep_dt=1.5 stages=3": {
        "relax.method": "hybrid", "relax.dt": 0.2, "relax.switch": 1e-10, "relax.creep_switch": 1e-7,
        "relax.creep_dt": 1.5, "relax.creep_stages": 3},
    "hybrid dt=0.2 switch=1e-10 creep=1e-6 creep_dt=1.5 stages=3": {
        "relax.method": "hybrid", "relax.dt": 0.2, "relax.switch": 1e-10, "relax.creep_switch": 1e-6,
        "relax.creep_dt": 1.5, "relax.creep_stages": 3},
    # a tight comparator: as close to the tight reference on the mean as
    # SPEC's own settings (accuracy_cost: 3.5e-5 d_s mean, 4.6e-4 max, 3,740
    # steps a push), ~25x cheaper than SPEC's relaxation
    "hybrid dt=0.2 switch=1e-11 creep=1e-7 creep_dt=1.0": {
        "relax.method": "hybrid", "relax.dt": 0.2, "relax.switch": 1e-11, "relax.creep_switch": 1e-7,
        "relax.creep_dt": 1.0, "relax.creep_stages": 1},
    "verlet dt=0.2": {"relax.method": "verlet", "relax.dt": 0.2},
    # low drag (--set contact.mu=...): the digger's free flights taken exactly
    "verlet dt=0.4 coast": {"relax.method": "verlet", "relax.dt": 0.4, "relax.coast": True},
    # the paper presets' relaxer (dt 0.6) against the same flights at dt 0.2
    "verlet dt=0.2 coast": {"relax.method": "verlet", "relax.dt": 0.2, "relax.coast": True},
    "verlet dt=0.6 coast": {"relax.method": "verlet", "relax.dt": 0.6, "relax.coast": True},
}


def _summary(ds, seconds: float, bumps: int | None = None):
    """A run's entry in the comparison: its observables, wall time, mean
    steps per push and stop reasons (of its first ``bumps`` bumps, if
    given: ``running`` for a run read part-way)."""
    cut = ds if bumps is None else ds.isel(bump=slice(0, bumps))
    return (observables(ds, bumps), seconds,
            float(cut.relax_steps.where(cut.bump_kind == 0).mean()),
            " ".join(sorted(set(str(v) for v in ds.stop_reason.values))))


def _saved_run(path: Path, scene, realisations: int, bumps: int, option: str = "--baseline-run"):
    """The saved run at ``path``; refused (SystemExit, one line naming
    ``option``) unless it is this comparison's: ``scene`` (to its name) with
    ``stop.max_bumps`` = ``bumps``, seed 0, realisations ``0 .. R-1``."""
    import jaxdig
    from jaxdig.results import scene_of

    ds = jaxdig.load(path)
    key = lambda sc: sc.replace({"name": "baseline"}).to_dict()
    if key(scene_of(ds)) != key(scene.replace({"stop.max_bumps": bumps})):
        raise SystemExit(f"{option} {path}: computed for another scene or --bumps than "
                         f"this comparison's")
    if int(ds.attrs.get("seed", -1)) != 0 or ds.realisation.values.tolist() != list(range(realisations)):
        raise SystemExit(f"{option} {path}: must be realisations 0..{realisations - 1} of seed 0")
    return ds


def slug(label: str) -> str:
    """A file name for a run's label."""
    return re.sub(r"[^A-Za-z0-9.=-]+", "_", label).strip("_")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="tiny")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="change a scene field of every run (e.g. --set contact.mu=0.16666666666666666)")
    ap.add_argument("--realisations", type=int, default=10)
    ap.add_argument("--bumps", type=int, default=300)
    ap.add_argument("--tol", type=float, default=1e-12)
    ap.add_argument("--settings", default=",".join(SETTINGS))
    ap.add_argument("--max-steps", type=int, default=1_000_000,
                    help="step limit of one relaxation (tiny's preset 100,000 stops the SPEC baseline)")
    ap.add_argument("--strategy", default="vmap",
                    help="engine strategy (vmap is the fastest on 2 CPU cores; a distribution "
                         "comparison does not need per-lane bit-identity)")
    ap.add_argument("--workers", type=int, default=1,
                    help="worker processes (jaxdig.run(workers=...)): one per core; the "
                         "strategy inside each is --strategy")
    ap.add_argument("--baseline", default="spec",
                    help="spec (SPEC's damped Verlet, the default) or a --settings label to compare "
                         "the others with instead (e.g. the Euler creep against the Chebyshev creep; "
                         "the table's name then carries _vs_ and the label)")
    ap.add_argument("--baseline-run", type=Path, default=None,
                    help="a saved run (netCDF) of the SPEC baseline, as --baseline-scene-out "
                         "prints, to read instead of running it; its scene, seed (0) and "
                         "realisations must be this comparison's, run to --bumps bumps")
    ap.add_argument("--baseline-scene-out", type=Path, default=None,
                    help="write the SPEC baseline's scene to this TOML file, print the jaxdig run "
                         "command that computes the baseline, and stop")
    ap.add_argument("--baseline-cache", type=Path, default=None,
                    help="npz file to keep (or reuse) the SPEC baseline's observables; it is "
                         "reused only if scene, realisations, bumps, tol and max-steps match")
    ap.add_argument("--run-dir", type=Path, default=None,
                    help="keep every run here: DIR/<label>.nc once done (read back, not rerun, "
                         "if it is this comparison's run), DIR/<label>.nc.ckpt while running "
                         "(resumed after a stop), so a comparison at the issue's budget can span "
                         "sittings; wall_s then counts the last sitting only")
    ap.add_argument("--partial", action="store_true",
                    help="compare on what the SPEC run in --run-dir has done so far (read from its "
                         "checkpoints by jaxdig.peek, the run undisturbed): every realisation's "
                         "first B bumps, B the fewest any has; the other settings run to B bumps "
                         "(not kept in --run-dir); the table's name ends in _partial")
    ap.add_argument("--name", default=None,
                    help="the results' file name (results/NAME.{json,md}) instead of the one "
                         "made from --scene, --baseline and --partial")
    args = ap.parse_args()
    if args.partial and (args.run_dir is None or args.baseline != "spec"):
        raise SystemExit("--partial: needs --run-dir (where the SPEC run checkpoints) and the "
                         "SPEC baseline")

    from scipy.stats import ks_2samp

    import jaxdig
    from jaxdig.results import save

    base = preset(args.scene).replace(parse_sets(args.set)).replace({
        "relax.method": "verlet", "relax.dt": 0.05, "relax.tol_pe": args.tol, "relax.tol_ke": args.tol,
        "stop.max_ejections": 10 ** 6, "stop.max_travel": 100.0, "relax.max_steps": args.max_steps})
    if args.baseline_scene_out is not None:
        args.baseline_scene_out.write_text(base.to_toml())
        print(f"jaxdig run --scene {args.baseline_scene_out} --realisations {args.realisations} "
              f"--seed 0 --max-bumps {args.bumps} --strategy map --workers 2 "
              f"--out {args.baseline_scene_out.with_suffix('.nc')}")
        return
    packings = jaxdig.make_packings(base, args.realisations, seed=0)
    runs = {}
    key = np.asarray([args.scene, args.realisations, args.bumps, args.tol, args.max_steps,
                      repr(sorted(parse_sets(args.set).items()))], str)
    first = "SPEC damped Verlet dt=0.05" if args.baseline == "spec" else args.baseline
    if first != "SPEC damped Verlet dt=0.05" and first not in SETTINGS:
        raise SystemExit(f"--baseline {first!r}: must be spec or one of {sorted(SETTINGS)}")

    def read_back(label, path, scene, option):
        ds = _saved_run(path, scene, args.realisations, args.bumps, option)
        print(label, "from", path, flush=True)
        return _summary(ds, float(ds.wall_time))

    bumps = args.bumps
    if args.partial:
        from jaxdig.results import scene_of

        done = args.run_dir / f"{slug(first)}.nc"
        if done.exists():
            raise SystemExit(f"--partial: {done} is finished; run without --partial")
        ds = jaxdig.peek(done.with_name(done.name + ".ckpt"))
        key = lambda sc: sc.replace({"name": "baseline"}).to_dict()
        if key(scene_of(ds)) != key(base.replace({"stop.max_bumps": args.bumps})) \
                or int(ds.attrs.get("seed", -1)) != 0:
            raise SystemExit(f"--partial: the run in {args.run_dir} is not this comparison's "
                             f"(scene, --bumps or seed 0)")
        absent = sorted(set(range(args.realisations)) - set(ds.realisation.values.tolist()))
        if absent or ds.sizes["realisation"] != args.realisations:
            raise SystemExit(f"--partial: realisations {absent or ds.realisation.values.tolist()} "
                             f"of the run in {args.run_dir}: need a checkpoint of each of "
                             f"0..{args.realisations - 1}, and no other")
        bumps = int(ds.n_bumps.min())
        if bumps < 2:
            raise SystemExit(f"--partial: a realisation has {bumps} bump(s) so far; wait for more")
        # (its compute time for the first B bumps is not known: NaN)
        runs[first] = _summary(ds, float("nan"), bumps)
        print(f"{first}: the first {bumps} bumps of every realisation, from its checkpoints "
              f"({int(ds.n_bumps.sum())} bumps so far)", flush=True)

    for label in [first] + [x for x in args.settings.split(",") if x != first]:
        if label in runs:
            continue
        scene = base if label.startswith("SPEC") else base.replace(SETTINGS[label])
        cache = args.baseline_cache if label.startswith("SPEC") else None
        if label.startswith("SPEC") and args.baseline_run is not None:
            runs[label] = read_back(label, args.baseline_run, scene, "--baseline-run")
            continue
        if cache is not None and cache.exists():
            z = np.load(cache)
            if np.array_equal(z["key"], key):
                split = lambda v, n: np.split(v, np.cumsum(n)[:-1]) if len(n) else []
                runs[label] = ((split(z["adv"], z["adv_n"]) if "adv_n" in z else [z["adv"]],
                                split(z["dn"], z["dn_n"]) if "dn_n" in z else [z["dn"]],
                                int(z["ej"]), int(z["pu"])), float(z["sec"]),
                               float(z["steps"]), str(z["status"]))
                print(label, "from", cache, flush=True)
                continue
            print(f"{cache}: made for other arguments ({' '.join(z['key'])}), running the baseline",
                  flush=True)
        saved = None if args.run_dir is None or args.partial else args.run_dir / f"{slug(label)}.nc"
        if saved is not None and saved.exists():
            runs[label] = read_back(label, saved, scene, "--run-dir")
            continue
        t0 = time.perf_counter()
        keep = {} if saved is None else {"checkpoint": saved.with_name(saved.name + ".ckpt"),
                                         "resume": True, "checkpoint_every": 120.0}
        ds = jaxdig.run(scene, args.realisations, seed=0, max_bumps=bumps, packings=packings,
                        strategy=args.strategy, workers=args.workers, **keep)
        runs[label] = _summary(ds, time.perf_counter() - t0)
        if saved is not None:
            save(ds, saved)
        print(label, "done", f"{runs[label][1]:.0f} s", flush=True)
        if cache is not None:
            (adv, dn, ej, pu), sec, steps, status = runs[label]
            np.savez(cache, key=key, adv=np.concatenate(adv), dn=np.concatenate(dn), ej=ej, pu=pu,
                     sec=sec, steps=steps, status=status, adv_n=[x.size for x in adv],
                     dn_n=[x.size for x in dn])
    (adv0, dn0, ej0, pu0), _, _, _ = runs[first]
    rows = []
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)
    a0, d0 = cat(adv0), cat(dn0)
    for label, ((adv_r, dn_r, ej, pu), sec, steps, status) in runs.items():
        adv, dn = cat(adv_r), cat(dn_r)
        rows.append({
            "relaxer": label, "wall_s": sec, "final_status": status, "steps_per_push_mean": steps,
            "pushes": pu, "ejections": ej,
            "ejections_per_1000_pushes": 1e3 * ej / max(pu, 1),
            "poisson_err": 1e3 * np.sqrt(ej) / max(pu, 1),
            "advance_mean": float(np.mean(adv)),
            "KS_p_advance": float(ks_2samp(adv, a0).pvalue),
            # realisations kept whole (permutation_ks): NaN where the two
            # runs' realisations do not pair up (a cache without them)
            "KS_perm_p_advance": permutation_ks(adv_r, adv0),
            "delta_N_samples": int(dn.size),
            "KS_p_delta_N": float(ks_2samp(dn, d0).pvalue) if dn.size and d0.size else float("nan"),
            "KS_perm_p_delta_N": permutation_ks(dn_r, dn0),
        })
        print(rows[-1], flush=True)
    name = "statistics_agreement" + ("" if args.scene == "tiny" else f"_{args.scene}")
    if args.baseline != "spec":
        name += "_vs_" + re.sub(r"[^A-Za-z0-9.]+", "_", args.baseline).strip("_")
    partial = {}
    if args.partial:
        name += "_partial"
        partial = {"partial": f"the first {bumps} bumps of each realisation of a {args.bumps}-bump "
                              f"SPEC run still running"}
    if args.name:
        name = args.name
    write_tables(name, rows, {"scene": args.scene, "changes": parse_sets(args.set), "tol": args.tol, "realisations": args.realisations,
                              "bumps": bumps, **partial, **machine_info(),
                              "command": "python benchmarks/statistics_agreement.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
