"""The finite-size study: does the digger's criticality depend on the box?

Reads the sweep ``benchmarks/sweeps/finite_size.toml`` (periodic phi
0.762, square boxes of side 30, 45, 60 and 90 d_s, the presets' drag 5/30
held fixed, 10 realisations a side, each to D_d of travel or 50
ejections), run with

    jaxdig sweep benchmarks/sweeps/finite_size.toml --out benchmarks/runs/finite_size

and writes, for the sides whose results exist, ``results/finite_size.{json,md,png}``:
per side the grains, N_push^tot, N_eject^tot, ΔL^max (D_d), ΔN_push^max,
the paper's slopes m_ΔL, m_ΔN (mean ± sd over realisations, pooled), the
maximum-likelihood exponents on all realisations with their bootstrap
intervals, and the collapse: the pooled densities of ΔL / ΔL^max and
ΔN / ΔN^max of every side on the same logarithmic bins, with a two-sample
Kolmogorov-Smirnov test of each side's pooled values against side 30's.

    python benchmarks/finite_size.py [--dir benchmarks/runs/finite_size] [--boot 500]
        [--full benchmarks/runs/table1/paper-0.762-pbc.nc]

The sweep's grains sleep (``sleep.enabled``). ``--full``, a run of the
smallest side's scene with every grain integrated (the Table I run of the
periodic preset: the same packings and seed), is set beside that side's
point: Table I's columns of both and two-sample KS tests of the pooled ΔL
and ΔN_push, written to ``results/finite_size_sleep_vs_full.{json,md}``
and drawn in the figure's last panel.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import RESULTS, machine_info, write_tables  # noqa: E402

ROOT = Path(__file__).resolve().parent


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=str(ROOT / "runs" / "finite_size"))
    ap.add_argument("--boot", type=int, default=500, help="bootstrap resamples of the MLE")
    ap.add_argument("--name", default="finite_size")
    ap.add_argument("--full", default=str(ROOT / "runs" / "table1" / "paper-0.762-pbc.nc"),
                    help="the smallest side's scene run with every grain integrated ('': none)")
    args = ap.parse_args(argv)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    from jaxdig import analysis, results
    from jaxdig.analysis import log_binned_density
    from jaxdig.sweeps import sweep_table

    directory = Path(args.dir)
    tab = sweep_table(directory, n_boot=args.boot)
    sides = tab["container.length"].values.astype(float)
    order = np.argsort(sides)
    rows, pooled = [], {}
    for i in order:
        name = str(tab.scene.values[i])
        ds = results.load(directory / f"{name}.nc")
        a = analysis.analyze(ds, n_boot=args.boot)
        v = {k: tab[k].values[i] for k in tab.data_vars}
        side = float(sides[i])
        pooled[side] = {
            "L": (a["delta_L"] / a["delta_L_max"]).values.ravel(),
            "N": (a["delta_N_push"] / a["delta_N_max"]).values.ravel(),
            "raw": (ds, a)}
        pm = lambda m, s, d=2: f"{m:.{d}f} ± {s:.{d}f}"
        ci = lambda key: (f"{float(v[f'alpha_delta_{key}']):.2f} "
                          f"[{float(v[f'alpha_delta_{key}_low']):.2f}, "
                          f"{float(v[f'alpha_delta_{key}_high']):.2f}]")
        rows.append({
            "side_d_s": side, "grains": int(ds.sizes["grain"]),
            "realisations": int(v["realisations"]),
            "stopped": ", ".join(sorted(set(str(s) for s in ds.stop_reason.values))),
            "N_push_tot": pm(v["n_push_total_mean"], v["n_push_total_sd"], 0),
            "N_eject_tot": pm(v["n_eject_total_mean"], v["n_eject_total_sd"], 1),
            "dL_max_D_d": pm(v["delta_L_max_mean"], v["delta_L_max_sd"]),
            "dN_max": pm(v["delta_N_max_mean"], v["delta_N_max_sd"], 0),
            "m_dL": pm(v["m_delta_L_mean"], v["m_delta_L_sd"])
                    + f" ({float(v['m_delta_L_pooled']):.2f})",
            "m_dN": pm(v["m_delta_N_mean"], v["m_delta_N_sd"])
                    + f" ({float(v['m_delta_N_pooled']):.2f})",
            "alpha_dL_MLE": ci("L"), "alpha_dN_MLE": ci("N"),
            "wall_s": round(float(ds.wall_time), 1),
            "_values": {k: float(v[k]) for k in (
                "delta_L_max_mean", "delta_L_max_sd", "delta_N_max_mean", "delta_N_max_sd",
                "alpha_delta_L", "alpha_delta_L_low", "alpha_delta_L_high", "alpha_delta_N",
                "alpha_delta_N_low", "alpha_delta_N_high", "m_delta_L_mean", "m_delta_L_sd",
                "m_delta_N_mean", "m_delta_N_sd")}})
    base = min(pooled)
    for row in rows:
        for key in ("L", "N"):
            x = pooled[row["side_d_s"]][key]
            y = pooled[base][key]
            x, y = x[np.isfinite(x) & (x > 0)], y[np.isfinite(y) & (y > 0)]
            p = stats.ks_2samp(x, y).pvalue if row["side_d_s"] != base else float("nan")
            row[f"KS_p_d{key}_vs_side_{base:g}"] = "-" if not np.isfinite(p) else f"{p:.2f}"

    fig, axes = plt.subplots(2, 3, figsize=(14, 8), constrained_layout=True)
    s = np.array([r["side_d_s"] for r in rows])
    val = lambda k: np.array([r["_values"][k] for r in rows])
    ax = axes[0, 0]
    ax.errorbar(s, val("delta_L_max_mean"), val("delta_L_max_sd"), fmt="o-", capsize=3)
    ax.set(xlabel="box side L [d_s]", ylabel="ΔL^max [D_d]", title="cut-off of ΔL")
    ax = axes[0, 1]
    ax.errorbar(s, val("delta_N_max_mean"), val("delta_N_max_sd"), fmt="o-", capsize=3)
    ax.set(xlabel="box side L [d_s]", ylabel="ΔN_push^max", title="cut-off of ΔN_push")
    ax = axes[0, 2]
    for key, c in (("L", "tab:blue"), ("N", "tab:orange")):
        a, lo, hi = val(f"alpha_delta_{key}"), val(f"alpha_delta_{key}_low"), \
            val(f"alpha_delta_{key}_high")
        ax.errorbar(s + (0.6 if key == "N" else 0), a, [a - lo, hi - a], fmt="o-", capsize=3,
                    color=c, label=f"α_Δ{key} (MLE, 95 % bootstrap)")
        m, sd = val(f"m_delta_{key}_mean"), val(f"m_delta_{key}_sd")
        ax.errorbar(s + (0.6 if key == "N" else 0), -m, sd, fmt="s--", capsize=3, color=c,
                    alpha=0.5, label=f"-m_Δ{key} (the paper's slope)")
    ax.set(xlabel="box side L [d_s]", ylabel="exponent", title="exponents")
    ax.legend(fontsize=7)
    for ax, key, label in ((axes[1, 0], "L", "ΔL / ΔL^max"), (axes[1, 1], "N", "ΔN / ΔN^max")):
        for side in sorted(pooled):
            x = pooled[side][key]
            d = log_binned_density(x[None, :], bins_per_decade=4.0)
            ax.plot(d["centre"], d["density"][0], "o-", markersize=4, label=f"L = {side:g}")
        ax.set(xscale="log", yscale="log", xlabel=label, ylabel="P", title=f"collapse of {label}")
        ax.legend(fontsize=7)
    compared = against_full(args, pooled[base]["raw"], base, axes[1, 2]) if args.full else None
    if compared is None:
        axes[1, 2].axis("off")
    fig.suptitle("periodic phi 0.762, mu 5/30 held fixed: the digger against the box side")
    RESULTS.mkdir(exist_ok=True)
    fig.savefig(RESULTS / f"{args.name}.png", dpi=120)
    for row in rows:
        row.pop("_values")
    meta = {**machine_info(), "sweep": shown(directory),
            "command": "python benchmarks/finite_size.py "
            + " ".join(argv if argv is not None else sys.argv[1:])}
    write_tables(args.name, rows, meta)
    if compared is not None:
        write_tables(f"{args.name}_sleep_vs_full", compared, {**meta, "full": shown(args.full)})


def shown(path) -> str:
    """``path`` relative to the repository where it lies inside it."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(ROOT.parent))
    except ValueError:
        return str(path)


def against_full(args, point, side, ax):
    """The smallest side's point (sleeping) beside ``args.full`` (every
    grain integrated): Table I's columns and KS tests of the pooled ΔL and
    ΔN_push; their densities drawn on ``ax``. None if the file is absent."""
    from scipy import stats

    from jaxdig import analysis, results
    from jaxdig.analysis import log_binned_density

    path = Path(args.full)
    if not path.exists():
        print(f"no {path}: the comparison with the full integration is left out")
        return None
    full = results.load(path)
    runs = {"sleeping": point, "every grain": (full, analysis.analyze(full, n_boot=args.boot))}
    out, pooled = [], {}
    for label, (ds, a) in runs.items():
        d_d = float(a.attrs["digger_diameter"])
        dl, dn = a["delta_L"].values.ravel(), a["delta_N_push"].values.ravel()
        norm = (a["delta_N_push"] / a["delta_N_max"]).values.ravel()
        pooled[label] = (dl[np.isfinite(dl) & (dl > 0)], dn[np.isfinite(dn) & (dn > 0)],
                         norm[np.isfinite(norm) & (norm > 0)])
        out.append({"side_d_s": side, "integration": label, "realisations": int(ds.sizes["realisation"]),
                    "N_push_tot": f"{float(ds.n_push_total.mean()):.0f} ± {float(ds.n_push_total.std()):.0f}",
                    "N_eject_tot": f"{float(ds.n_eject_total.mean()):.1f} ± {float(ds.n_eject_total.std()):.1f}",
                    "dL_max_D_d": f"{float(a['delta_L_max'].mean()) / d_d:.2f} ± "
                                  f"{float(a['delta_L_max'].std()) / d_d:.2f}",
                    "dN_max": f"{float(a['delta_N_max'].mean()):.0f} ± {float(a['delta_N_max'].std()):.0f}",
                    "wall_s": round(float(ds.wall_time), 1)})
    (l0, n0, _), (l1, n1, _) = pooled["sleeping"], pooled["every grain"]
    out[0]["KS_p_dL"] = out[1]["KS_p_dL"] = f"{stats.ks_2samp(l0, l1).pvalue:.2f}"
    out[0]["KS_p_dN"] = out[1]["KS_p_dN"] = f"{stats.ks_2samp(n0, n1).pvalue:.2f}"
    for label, (_, _, norm) in pooled.items():
        d = log_binned_density(norm[None, :], bins_per_decade=4.0)
        ax.plot(d["centre"], d["density"][0], "o-", markersize=4, label=label)
    ax.set(xscale="log", yscale="log", xlabel="ΔN / ΔN^max", ylabel="P",
           title=f"L = {side:g}: sleeping against every grain (KS p {out[0]['KS_p_dN']})")
    ax.legend(fontsize=7)
    return out


if __name__ == "__main__":
    main()
