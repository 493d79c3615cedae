"""Which vibration of the recess helps the digger most: captures and pace
against the vibration's frequency and amplitude.

The paper vibrated the recess in its experiments and left the best
frequency to future work. Here the recess of the walled 0.762 preset
oscillates along the heading by A sin(2 pi f t) during the first 100 time
units of each relaxation after a push (docs/model.md §5.2), over a grid of
A (d_s) and f (inverse model time units); every point is a fidelity-screen
point (4 realisations x 4,000 bumps, seed 11; amplitude 0 is the preset's
own point, ``walls-recess`` at recess 2), so the same measures apply:
grains ejected per 1,000 pushes and pushes per 0.1 D_d over the first 0.5
D_d (a bound from below where the digger travelled less).

    python scripts/fidelity_screen.py run walls-vibration --workers 2
    python scripts/fidelity_screen.py table
    python benchmarks/vibration.py

Reads ``results/fidelity_screen.json``; writes ``results/vibration.md``
and ``results/vibration.png``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS  # noqa: E402

LEVER = "walls-vibration"
#: the preset's own screen point: amplitude 0
BASELINE = ("walls-recess", "digger.recess=2")


def points(data: dict) -> tuple[dict, list[dict]]:
    """The amplitude-0 point and the vibration points of the screen's results."""
    rows = data["points"]
    base = next(p for p in rows if (p["lever"], p["point"]) == BASELINE)
    vib = [p for p in rows if p["lever"] == LEVER]
    if not vib:
        raise SystemExit(f"vibration: no {LEVER} points in results/fidelity_screen.json; "
                         f"run `python scripts/fidelity_screen.py run {LEVER}` and `table` first")
    return base, vib


def table(base: dict, vib: list[dict]) -> str:
    lines = ["# Vibration of the recess", "",
             "Made by `python benchmarks/vibration.py` from the fidelity screen's points "
             f"(`benchmarks/sweeps/screen/{LEVER}.toml`, walled 0.762 preset, 4 realisations x "
             "4,000 bumps, seed 11; the recess vibrates for the first 100 time units of each "
             "relaxation after a push). Ejected: grains per 1,000 pushes (pooled, ± sd over "
             "realisations). Pace: pushes per 0.1 D_d over the first 0.5 D_d (≥: the digger "
             "travelled less; the pace over its run). Eaten: grains ejected per 0.1 D_d of "
             "travel. The paper: 3.19 ejected per 1,000 pushes, pace at least 1,742.", "",
             "| A (d_s) | f | ejected / 1,000 pushes | x still | pace | x still | eaten | "
             "travel (D_d) | steps / bump |",
             "|---|---|---|---|---|---|---|---|---|"]

    def row(a, f, p):
        ge = "" if p["pace_reached"] else "≥ "
        return (f"| {a:g} | {f} | {p['eject_rate']:.2f} ± {p['eject_rate_sd']:.2f} | "
                f"{p['eject_rate'] / base['eject_rate']:.2f} | {ge}{p['pace']:.0f} ± "
                f"{p['pace_sd']:.0f} | {p['pace'] / base['pace']:.2f} | {p['eaten']:.2f} | "
                f"{p['travel']:.2f} | {p['steps_per_bump']:.0f} |")

    lines.append(row(0.0, "-", base))
    for p in sorted(vib, key=lambda p: (p["values"]["vibration.amplitude"],
                                        p["values"]["vibration.frequency"])):
        lines.append(row(p["values"]["vibration.amplitude"],
                         f"{p['values']['vibration.frequency']:g}", p))
    best = max(vib, key=lambda p: p["eaten"])
    v = best["values"]
    lines += ["", f"Most grains eaten per 0.1 D_d: A = {v['vibration.amplitude']:g}, "
              f"f = {v['vibration.frequency']:g} ({best['eaten']:.2f} against "
              f"{base['eaten']:.2f} still)."]
    return "\n".join(lines) + "\n"


def figure(base: dict, vib: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    amps = sorted({p["values"]["vibration.amplitude"] for p in vib})
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    for key, ax, label, paper in (("eject_rate", axes[0], "ejected per 1,000 pushes", 3.19),
                                  ("pace", axes[1], "pushes per 0.1 $D_d$", 1742)):
        for a in amps:
            pts = sorted((p for p in vib if p["values"]["vibration.amplitude"] == a),
                         key=lambda p: p["values"]["vibration.frequency"])
            f = np.array([p["values"]["vibration.frequency"] for p in pts])
            y = np.array([p[key] for p in pts])
            s = np.array([p[key + "_sd"] for p in pts])
            ax.errorbar(f, y, yerr=s, marker="o", capsize=2, label=f"A = {a:g} $d_s$")
        ax.axhline(base[key], color="k", lw=1, ls="--", label="still recess")
        ax.axhline(paper, color="tab:red", lw=1, ls=":", label="paper" if key == "eject_rate"
                   else "paper (at least)")
        ax.set_xscale("log")
        ax.set_xlabel("frequency f (1 / time unit)")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    fig.suptitle("Vibrating recess, walled 0.762 preset (4 realisations x 4,000 bumps a point)",
                 fontsize=10)
    fig.savefig(path, dpi=120)


def main() -> int:
    data = json.loads((RESULTS / "fidelity_screen.json").read_text())
    base, vib = points(data)
    md = table(base, vib)
    (RESULTS / "vibration.md").write_text(md)
    figure(base, vib, RESULTS / "vibration.png")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
