"""Reproduce the simulation rows of the paper's Table I and its figures.

Runs the four paper scenes (paper-0.762, paper-0.762-pbc, paper-0.686,
paper-0.610) with R realisations each, analyses them with
:func:`jaxdig.analysis.analyze` and writes, into ``--out``:

- ``<scene>.nc`` (results, in the archive form of
  :func:`jaxdig.results.compact`: the per-bump digger tracks and what the
  analysis reads, a few MB a row) and ``<scene>.analysis.nc`` for every
  scene;
- ``table1.md``: Table I, each scene's row beside the paper's, with the
  command that made it, and the fidelity table
  (:func:`jaxdig.analysis.paper_comparison`: every column against the
  paper's in combined standard errors, which lie within its error bars)
  with each row's wall time;
- ``figures/``: the scene comparisons (caging curves against N_push /
  N_push^tot and against N_push with the paper's N_push^tot marked, the
  Delta L and Delta N densities, Delta L vs Delta N, the f_R densities)
  and, per scene, ``figures/<scene>/`` with all of
  :func:`jaxdig.plots.plot_all` (the trajectory figure is the paper's
  Fig. 8a, b: the relaxed positions after every push and the trajectory
  after each ejection).

A results file already in ``--out`` for a scene is reused when it holds the
same scene, realisations and bump limit (pass ``--rerun`` to run it again), so
an interrupted job continues where it stopped (each run checkpoints beside
its results file) and the table is remade from saved runs: the committed
rows in ``benchmarks/runs/table1`` rebuild it with
``python scripts/reproduce_table1.py --out benchmarks/runs/table1``.
``--realisations 2 --max-bumps 200`` gives a short real run. ``--reading
spec`` runs the same rows at SPEC's reading (``jaxdig.SPEC_READING``: mu =
5, the 30 x 20.556 box, the default hybrid relaxer); the committed ones
rebuild with ``--reading spec --out benchmarks/runs/table1_spec``.

    python scripts/reproduce_table1.py --realisations 10 --workers 2 --out table1
    python scripts/reproduce_table1.py --realisations 2 --max-bumps 200 --out short
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

PAPER_SCENES = ("paper-0.762", "paper-0.762-pbc", "paper-0.686", "paper-0.610")


def _integer(lowest: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"{text!r} must be at least {lowest}")
        return value
    return parse


def parse_args(argv=None) -> argparse.Namespace:
    from jaxdig.scene import preset_names

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--realisations", type=_integer(1), default=10, metavar="R",
                   help="realisations per scene (default: %(default)s, as in the paper)")
    p.add_argument("--max-bumps", type=_integer(1), default=None, metavar="N",
                   help="stop each realisation after N bumps (default: the scene's limit)")
    p.add_argument("--out", default="table1", metavar="DIR",
                   help="output directory (default: %(default)s)")
    p.add_argument("--scenes", nargs="+", default=list(PAPER_SCENES), metavar="SCENE",
                   choices=preset_names(), help="presets to run (default: the paper's four)")
    p.add_argument("--seed", type=_integer(0), default=0,
                   help="random seed of every ensemble (default: %(default)s)")
    p.add_argument("--bootstrap", type=_integer(0), default=1000, metavar="N",
                   help="bootstrap resamples of the MLE intervals (default: %(default)s)")
    p.add_argument("--bins-per-decade", type=float, default=4.0, metavar="B",
                   help="logarithmic bins per decade of the densities (default: %(default)s)")
    p.add_argument("--strategy", default="auto", choices=("vmap", "map", "cores", "auto"),
                   help="how realisations share the device (default: %(default)s)")
    p.add_argument("--workers", type=_integer(1), default=1, metavar="W",
                   help="processes running realisations at once (default: %(default)s)")
    p.add_argument("--reading", default="paper", choices=("paper", "spec"),
                   help="the presets as they are, the authors' program's reading (paper), or "
                        "SPEC's reading of the same rows (spec: jaxdig.SPEC_READING applied; "
                        "default: %(default)s)")
    p.add_argument("--rerun", action="store_true", help="run scenes even if results exist")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    args = p.parse_args(argv)
    if not args.bins_per_decade > 0:
        p.error(f"--bins-per-decade: {args.bins_per_decade} must be > 0")
    return args


def scene_for(name: str, reading: str = "paper", max_bumps: int | None = None):
    """The scene of one row: the preset, at SPEC's reading with ``reading =
    "spec"``, with its bump limit replaced by ``max_bumps`` if given."""
    import jaxdig
    from jaxdig.scene import SPEC_SUFFIX

    scene = jaxdig.preset(name + SPEC_SUFFIX if reading == "spec" else name)
    if max_bumps is not None:
        scene = scene.replace({"stop.max_bumps": max_bumps})
    return scene


def _results_for(name: str, args, out: Path):
    """The results of one scene: reused from ``out`` when they match, else run."""
    import jaxdig
    from jaxdig import results

    scene = scene_for(name, args.reading, args.max_bumps)
    path = out / f"{name}.nc"
    if path.exists() and not args.rerun:
        ds = results.load(path)
        if (results.scene_of(ds) == scene and ds.sizes["realisation"] == args.realisations
                and int(ds.attrs.get("seed", -1)) == args.seed):
            print(f"{name}: reusing {path}", file=sys.stderr)
            return ds
        print(f"{name}: {path} holds another run; running again", file=sys.stderr)
    start = time.perf_counter()
    ds = jaxdig.run(scene, realisations=args.realisations, seed=args.seed,
                    strategy=args.strategy, progress=not args.quiet, workers=args.workers,
                    checkpoint=out / f"{name}.nc.ckpt", resume=True, checkpoint_every=60.0)
    ds.attrs["row_wall_s"] = time.perf_counter() - start
    ds = results.compact(ds)
    results.save(ds, path)
    print(f"{name}: {args.realisations} realisations in {time.perf_counter() - start:.0f} s "
          f"-> {path}", file=sys.stderr)
    return ds


def wall_times(runs) -> str:
    lines = ["| scene | realisations | bumps | wall time |", "|---|---|---|---|"]
    pooled = None
    for name, ds in runs.items():
        wall = ds.attrs.get("row_wall_s", ds.attrs.get("fidelity_wall_s"))
        text = "-" if wall is None else f"{float(wall) / 60:.1f} min"
        if wall is None and "table_wall_s" in ds.attrs:
            # a row run beside the others on one pool (table_row.py --together)
            text = f"done after {float(ds.attrs['together_row_end_s']) / 60:.1f} min of the table"
            pooled = float(ds.attrs["table_wall_s"])
        lines.append(f"| {name} | {ds.sizes['realisation']} | {int(ds.n_bumps.sum())} | {text} |")
    if pooled is not None:
        lines.append(f"\nThe rows ran together, every realisation a task on one pool of worker "
                     f"processes (`python benchmarks/table_row.py --scene all --together`): "
                     f"{pooled / 60:.1f} min for the table.")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from jaxdig import analysis, plots

    runs, analysed = {}, {}
    for name in args.scenes:
        runs[name] = _results_for(name, args, out)
        analysed[name] = analysis.analyze(runs[name], bins_per_decade=args.bins_per_decade,
                                          n_boot=args.bootstrap, seed=args.seed)
        analysis.save(analysed[name], out / f"{name}.analysis.nc")

    tab = analysis.table(analysed)
    command = " ".join(shlex.quote(a) for a in
                       ["python", "scripts/reproduce_table1.py", *(sys.argv[1:] if argv is None
                                                                   else argv)])
    bumps = ("each scene's stop rule" if args.max_bumps is None
             else f"at most {args.max_bumps} bumps per realisation")
    text = "\n".join([
        "# Table I: jaxdig beside the paper",
        "",
        f"Made with `{command}`: {args.realisations} realisations per scene, seed "
        f"{args.seed}, {bumps}, "
        + ("the presets (the authors' program's reading)" if args.reading == "paper"
           else "SPEC's reading of the presets (jaxdig.SPEC_READING)")
        + ". Mean ± sample sd over realisations; the paper's pooled "
        "slope (the realisations with the smallest and largest slopes fitted together) in "
        "parentheses; α are maximum-likelihood exponents of truncated power laws on all "
        f"realisations pooled, with {args.bootstrap}-resample bootstrap 95 % intervals "
        "(the paper's m corresponds to -α).",
        "",
        analysis.render_table(tab),
        "",
        "## Fidelity: each column against the paper's",
        "",
        "Ours / the paper's (mean ± sd over realisations), and z, the difference in units of "
        "the combined standard error of the two means (bold: our mean lies within the "
        "paper's error bar); the pooled slopes, which have no error bars, as both values. "
        "Wall time: the row's run, from the call to its results (packings and compiles "
        "included), where the results file records it.",
        "",
        analysis.render_comparison(analysis.paper_comparison(tab)),
        wall_times(runs),
    ])
    (out / "table1.md").write_text(text)
    tab.to_netcdf(out / "table1.nc")

    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    scenes = list(analysed.values())
    plots.caging(list(runs.values()), path=figures / "caging.png")
    plots.caging(list(runs.values()), normalise=False, paper=True,
                 path=figures / "caging_pushes.png")
    plots.densities(scenes, path=figures / "densities.png")
    plots.delta_scatter(scenes, path=figures / "delta_L_vs_delta_N.png")
    plots.force_densities(scenes, path=figures / "force_densities.png")
    for name in args.scenes:
        (figures / name).mkdir(exist_ok=True)
        plots.plot_all(runs[name], figures / name, analysed=analysed[name])
    print(text)
    print(f"tables and figures in {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
