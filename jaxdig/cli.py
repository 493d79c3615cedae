"""The ``jaxdig`` command line.

Subcommands::

    jaxdig scenes                      list the preset scenes
    jaxdig show-scene NAME|FILE.toml   print a scene as TOML
    jaxdig run [--scene ...] ...       run an ensemble of realisations
    jaxdig analyze RESULTS.nc          statistics and fits; prints Table I's row
    jaxdig plot RESULTS.nc --out DIR   the paper's figures of one run
    jaxdig table A.nc B.nc ...         Table I for several scenes
    jaxdig export-ic RESULTS.nc FILE   a state in the authors' initial-condition format
    jaxdig export-xyz RESULTS.nc FILE  a realisation's states as extended XYZ (OVITO, ASE)
    jaxdig sweep SWEEP.toml --out DIR  a parameter sweep on a Dask cluster (jaxdig.sweep)

``analyze`` and ``plot`` take a sweep's directory as well as a results file.

Listing and printing scenes never imports JAX: this module imports only
:mod:`jaxdig.scene` at the top, and the engine is imported when ``run`` is
called (``analyze``, ``plot`` and ``table`` never import it). A user error
(a bad scene value, a missing file, a
:class:`~jaxdig.errors.JaxdigError`) is reported as one line,
``jaxdig: error: <message>``, with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Sequence

from jaxdig.errors import JaxdigError
from jaxdig.scene import (PRESET_DESCRIPTIONS, Scene, SceneError, is_preset, load_scene, preset,
                          preset_names)

__all__ = ["main", "build_parser", "load_scene_arg"]

PROG = "jaxdig"
EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130
STRATEGIES = ("vmap", "map", "cores", "cores-vmap", "auto")

try:
    __version__ = version("jaxdig")
except PackageNotFoundError:
    __version__ = "0.1.0"


def load_scene_arg(text: str) -> Scene:
    """The scene named by a command-line argument.

    Args:
      text: a preset name (see ``jaxdig scenes``) or the path of a TOML scene
        file.

    Returns:
      The preset if ``text`` is a preset name, otherwise the scene read from
      the file.

    Raises:
      SceneError: the file is missing, unreadable, not TOML, or holds an
        invalid scene; the one-line message names the file.
    """
    if is_preset(text):
        return preset(text)
    path = Path(text)
    if not path.exists():
        raise SceneError(
            f"{text}: no such scene file, and not a preset (presets: {', '.join(preset_names())})")
    return load_scene(path)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def _workers(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        return _positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"{text!r} must be an integer >= 1 or auto") from None


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 0")
    return value


def _cmd_scenes(args: argparse.Namespace) -> int:
    """Print every preset name with its description."""
    names = preset_names()
    width = max(len(name) for name in names)
    for name in names:
        print(f"{name:<{width}}  {PRESET_DESCRIPTIONS.get(name, '')}".rstrip())
    return 0


def _cmd_show_scene(args: argparse.Namespace) -> int:
    """Print a preset or a scene file as TOML."""
    sys.stdout.write(load_scene_arg(args.scene).to_toml())
    return 0


def _checkpoint_every(args: argparse.Namespace) -> float:
    """``--checkpoint-every``, refused unless a finite number of seconds >= 0."""
    every = args.checkpoint_every
    if not every >= 0 or every == float("inf"):
        raise JaxdigError(f"--checkpoint-every = {every!r}: must be a finite number of "
                          f"seconds >= 0")
    return every


def _check_run_numbers(args: argparse.Namespace) -> None:
    """Refuse numbers argparse lets through but the run cannot use."""
    _checkpoint_every(args)
    from jaxdig._groups import INDEX_LIMIT, SEED_LIMIT

    if args.seed >= SEED_LIMIT:
        raise JaxdigError(f"--seed = {args.seed}: must be below 2**63")
    if args.realisations >= INDEX_LIMIT:
        raise JaxdigError(f"--realisations = {args.realisations}: must be below 2**31")


def _probe_writable(out: Path, directory: Path) -> None:
    """Refuse an output directory the run could not write (:func:`jaxdig._groups.unwritable`)."""
    from jaxdig._groups import unwritable

    reason = unwritable(directory, out.name)
    if reason is not None:
        raise JaxdigError(f"{out}: directory {directory} is not writable ({reason})")


def _check_checkpoint(ckpt: Path, scene: Scene, args: argparse.Namespace, indices: list) -> None:
    """Read a checkpoint ``--resume`` would continue (of realisations
    ``indices``), before anything runs: a corrupt, foreign or other run's
    checkpoint gives one line naming it."""
    from jaxdig import results

    [(_, _, meta)] = results.load_run_checkpoints([ckpt])
    if not scene.matches(meta["scene"]) or meta["seed"] != args.seed \
            or meta["indices"] != indices:
        raise JaxdigError(f"{ckpt}: checkpoint of another run (scene, seed or realisations "
                          f"differ); resume with the arguments it was started with, or pass "
                          f"--force without --resume to start again")


def _cmd_run(args: argparse.Namespace) -> int:
    """Run an ensemble. The scene, the output path and the resume request
    are checked first, so a bad argument fails in a fraction of a second and
    before anything is written; the engine (and JAX) is imported only then."""
    from pathlib import Path

    scene = load_scene_arg(args.scene)
    if args.max_bumps is not None:
        scene = scene.replace({"stop.max_bumps": args.max_bumps})
    if args.frames_every is not None:
        scene = scene.replace({"numerics.frames_every": args.frames_every})
    problem = scene.precision_problem()
    if problem:
        raise SceneError(problem)
    _check_run_numbers(args)
    out = Path(args.out)
    ckpt = out.with_name(out.name + ".ckpt")
    directory = out.parent if str(out.parent) else Path(".")
    if not directory.is_dir():
        raise JaxdigError(f"{out}: {directory} is not a directory" if directory.exists()
                          else f"{out}: directory {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise JaxdigError(f"{out}: directory {directory} is not writable")
    if out.is_dir():
        raise JaxdigError(f"{out}: is a directory")
    _probe_writable(out, directory)
    if out.exists() and not args.resume and not args.force:
        raise JaxdigError(f"{out}: exists; pass --force to overwrite it or choose another --out")
    from jaxdig import _compile_cache
    from jaxdig._groups import auto_workers, checkpoint_files

    _compile_cache.enable()  # before JAX starts (JAXDIG_COMPILE_CACHE=0 turns it off)
    if args.workers == "auto":
        args.workers = auto_workers(args.realisations, args.strategy)
    parts = checkpoint_files(ckpt, args.realisations, args.workers)
    for part, _ in parts:
        if part.is_dir():
            raise JaxdigError(f"{part}: is a directory, where the checkpoint of {out} goes")
        if part.exists() and not args.resume and not args.force:
            raise JaxdigError(f"{part}: checkpoint of an interrupted run; pass --resume to "
                              f"continue it or --force to start again")
    if args.resume and not any(part.exists() for part, _ in parts):
        if not out.exists():
            raise JaxdigError(f"{ckpt}: no checkpoint to resume from")
        from jaxdig import results

        done = results.load(out)
        try:
            same = results.scene_of(done) == scene
        except (SceneError, JaxdigError) as exc:
            raise JaxdigError(f"{out}: {exc}") from None
        if not same:
            raise JaxdigError(f"{out}: results of another scene; cannot resume it with "
                              f"scene {scene.name}")
        if done.attrs.get("seed") != args.seed or done.sizes.get("realisation") != args.realisations:
            raise JaxdigError(f"{out}: results of another run (seed or realisations differ); "
                              f"cannot resume it with --seed {args.seed} --realisations "
                              f"{args.realisations}")
        print(f"jaxdig: {out} is already complete", file=sys.stderr)
        return 0
    if args.resume:
        for part, indices in parts:
            if part.exists():
                _check_checkpoint(part, scene, args, indices)
    return run_ensemble(args, scene, out, ckpt)


def _cmd_peek(args: argparse.Namespace) -> int:
    """The results so far of a run that is running or was stopped, from its
    checkpoints: a line per realisation, and with ``--out`` a results file
    that ``analyze``, ``plot`` and ``table`` read."""
    run_out = Path(args.run)
    out = None
    if args.out is not None:
        out = _writable_file(args.out)
        if out.resolve() == run_out.resolve():
            raise JaxdigError(f"{out}: is where the run writes its results; choose another --out")
        if out.name.endswith(".ckpt"):
            raise JaxdigError(f"{out}: names a checkpoint file; choose another --out")
        if out.exists() and not args.force:
            raise JaxdigError(f"{out}: exists; pass --force to overwrite it or choose another --out")
    from jaxdig import results
    from jaxdig._groups import checkpoints_of

    ckpt = run_out.with_name(run_out.name + ".ckpt")
    files = checkpoints_of(ckpt)
    if not files:
        raise JaxdigError(f"{run_out}: no checkpoint next to it ({ckpt.name}, or "
                          f"{run_out.name}.r<i>.ckpt with --workers): the run has not saved one yet, "
                          f"or it has finished (its results are in {run_out.name})")
    try:
        loaded = results.load_run_checkpoints(files)  # a bad file: one line, before JAX starts
    except JaxdigError as exc:
        if any(not f.exists() for f in files):
            raise JaxdigError(f"{exc} (it was there a moment ago: the run may have just "
                              f"finished; its results go to {run_out})") from None
        raise
    from jaxdig import _compile_cache

    _compile_cache.enable()  # the run's compiled programs, if it left them there
    from jaxdig.api import peek

    ds = peek(ckpt, loaded=loaded)
    diameter = float(ds.attrs["scene.digger.diameter"])
    for r in range(ds.sizes["realisation"]):
        one = ds.isel(realisation=r)
        print(f"realisation {int(one.realisation)}: {int(one.n_bumps)} bumps, "
              f"{int(one.n_eject_total.sum())} ejected, {int(one.n_push_total.sum())} pushes, "
              f"travel {float(one.travel.min()) / diameter:.3f} D_d, {one.stop_reason.item()}")
    print(f"{ds.sizes['realisation']} realisations, {int(ds.n_bumps.sum())} bumps, "
          f"{int(ds.total_steps.sum())} steps, {float(ds.wall_time):.0f} s of compute "
          f"(the longest task)")
    if out is not None:
        results.save(ds, out)
        print(f"jaxdig: the results so far written to {out}", file=sys.stderr)
    return 0


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return value


def _open_netcdf_arg(text: str, *, want_results: bool = False):
    """A results or analysis file named on the command line (one-line errors
    name the file)."""
    from jaxdig import analysis

    ds = analysis.open_dataset(text)
    if want_results and ds.attrs.get("jaxdig_kind") != "results":
        raise JaxdigError(f"{text}: an analysis file; this command needs a results file "
                          f"(from jaxdig run)")
    return ds


def _analysis_options(args: argparse.Namespace) -> dict:
    return {"bins_per_decade": args.bins_per_decade, "n_boot": args.bootstrap,
            "seed": args.seed}


def _analyse_arg(text: str, ds, options: dict):
    """``analysis.analyze`` on a file's dataset; a file whose contents do not
    fit the results layout gives one line that names it."""
    from jaxdig import analysis

    if ds.attrs.get("jaxdig_kind") == "analysis":
        return ds
    try:
        return analysis.analyze(ds, **options)
    except JaxdigError as exc:
        raise JaxdigError(f"{text}: {exc}") from None
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise JaxdigError(f"{text}: cannot analyse this results file ({exc})") from None


def _writable_file(text: str) -> Path:
    out = Path(text)
    directory = out.parent if str(out.parent) else Path(".")
    if not directory.is_dir():
        raise JaxdigError(f"{out}: directory {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise JaxdigError(f"{out}: directory {directory} is not writable")
    if out.is_dir():
        raise JaxdigError(f"{out}: is a directory")
    return out


def _cmd_analyze(args: argparse.Namespace) -> int:
    """Analyse one results file: print its Table I row, write the analysis.
    A sweep's directory: print a row per point, write the sweep dataset."""
    from jaxdig import analysis

    source = Path(args.results)
    from jaxdig import sweeps as sweep

    if sweep.is_sweep_directory(source):

        out = _writable_file(args.out if args.out else str(source / "sweep.analysis.nc"))
        tab = sweep.sweep_table(source, **_analysis_options(args))
        print(analysis.render_table(tab, markdown=args.markdown, paper=False), end="")
        ds = sweep.load_sweep(source, **_analysis_options(args))
        from jaxdig import results
        from jaxdig._checkpoint_io import atomic_write

        atomic_write(out, "sweep analysis", lambda tmp: results.write_netcdf(ds, tmp))
        print(f"jaxdig: sweep dataset written to {out}", file=sys.stderr)
        return 0
    out = _writable_file(args.out if args.out else
                         str(source.with_name(source.stem + ".analysis.nc")))
    if out.exists() and source.exists() and out.resolve() == source.resolve():
        raise JaxdigError(f"{out}: is the input file; choose another --out")
    ds = _open_netcdf_arg(args.results, want_results=True)
    result = _analyse_arg(args.results, ds, _analysis_options(args))
    analysis.save(result, out)
    print(analysis.render_table(analysis.table([result]), markdown=args.markdown), end="")
    print(f"jaxdig: analysis written to {out}", file=sys.stderr)
    return 0


def _directory_arg(text: str) -> Path:
    """A directory to write into: it exists, or its parent does."""
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise JaxdigError(f"{out}: exists and is not a directory")
    parent = out.parent if str(out.parent) else Path(".")
    if not out.exists() and not parent.is_dir():
        raise JaxdigError(f"{out}: directory {parent} does not exist")
    return out


def _cmd_plot(args: argparse.Namespace) -> int:
    """Write the figures of one results file (or of a sweep's directory:
    the main statistics against each swept field) into a directory."""
    out = _directory_arg(args.out)
    from jaxdig import sweeps as sweep

    if sweep.is_sweep_directory(args.results):
        from jaxdig import plots

        ds = sweep.load_sweep(args.results, **_analysis_options(args))
        out.mkdir(exist_ok=True)
        for path in plots.plot_sweep(ds, out):
            print(path)
        return 0
    ds = _open_netcdf_arg(args.results, want_results=True)
    # (several diggers, docs/model.md §5.4: their tracks only, no analysis)
    result = (None if "digger" in ds.dims
              else _analyse_arg(args.results, ds, _analysis_options(args)))
    from jaxdig import plots

    out.mkdir(exist_ok=True)
    try:
        written = plots.plot_all(ds, out, analysed=result, realisation=args.realisation)
    except JaxdigError as exc:
        raise JaxdigError(f"{args.results}: {exc}") from None
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise JaxdigError(f"{args.results}: cannot plot this results file ({exc})") from None
    for path in written:
        print(path)
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    """Run a sweep file's missing points on a Dask cluster."""
    from jaxdig import sweeps as sweep

    spec = sweep.load_spec(args.sweep)
    every = _checkpoint_every(args)
    out = _directory_arg(args.out)
    n = len(spec.points())
    where = args.scheduler or f"a local cluster of {args.workers or os.cpu_count()} workers"
    print(f"jaxdig: sweep {spec.name}: {n} points x {spec.realisations} realisations on "
          f"{where} -> {out}", file=sys.stderr)
    from jaxdig import _compile_cache

    _compile_cache.enable()
    report = sweep.run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers,
                             progress=not args.quiet, checkpoint_every=every)
    resumed = f" ({len(report.resumed)} from a checkpoint)" if report.resumed else ""
    print(f"jaxdig: {len(report.computed)} points computed{resumed}, {len(report.reused)} found "
          f"done, {len(report.failed)} failed, in {report.wall_s:.1f} s", file=sys.stderr)
    if report.failed:
        print(f"jaxdig: run the same command again to retry the failed points", file=sys.stderr)
        return 1
    return 0


def _export_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments every export command takes."""
    parser.add_argument("results", metavar="RESULTS.nc")
    parser.add_argument("file", metavar="FILE")
    parser.add_argument("--realisation", type=_non_negative_int, default=0, metavar="I",
                        help="the realisation's index (default: %(default)s)")
    parser.add_argument("--force", action="store_true", help="overwrite an existing FILE")


def _export_target(args: argparse.Namespace) -> Path:
    out = _writable_file(args.file)
    if out.exists() and Path(args.results).exists() and \
            out.resolve() == Path(args.results).resolve():
        raise JaxdigError(f"{out}: is the input file; choose another FILE")
    if out.exists() and not args.force:
        raise JaxdigError(f"{out}: exists; pass --force to overwrite it")
    return out


def _cmd_export_ic(args: argparse.Namespace) -> int:
    """One state of a realisation in the authors' initial-condition format."""
    from jaxdig import exchange, results

    out = _export_target(args)
    ds = _open_netcdf_arg(args.results, want_results=True)
    try:
        state = exchange.configuration(ds, args.realisation, args.bump)
    except JaxdigError as exc:
        raise JaxdigError(f"{args.results}: {exc}") from None
    scene = results.scene_of(ds)
    one = ds.sel(realisation=args.realisation)
    where = "the packing as generated" if state.bump < 0 else f"after bump {state.bump}"
    exchange.write_ic(out, state.positions, one.diameters.values, state.digger_position, scene,
                      phi=float(one.packing_phi), unit=args.unit,
                      comment=f"jaxdig {Path(args.results).name}: scene {scene.name}, "
                              f"realisation {args.realisation}, {where}; lengths in "
                              f"{'container lengths' if args.unit == 'box' else 'd_s'}, "
                              f"relative to the container's centre")
    print(out)
    return 0


def _cmd_export_xyz(args: argparse.Namespace) -> int:
    """A realisation's kept states as extended XYZ."""
    from jaxdig import exchange

    out = _export_target(args)
    ds = _open_netcdf_arg(args.results, want_results=True)
    try:
        n = len(exchange.configurations(ds, args.realisation, args.every))
        exchange.write_xyz(ds, out, realisation=args.realisation, every=args.every)
    except JaxdigError as exc:
        raise JaxdigError(f"{args.results}: {exc}") from None
    print(f"jaxdig: {n} frames written to {out}", file=sys.stderr)
    print(out)
    return 0


def _cmd_table(args: argparse.Namespace) -> int:
    """Table I for several results (or analysis) files, one row per file."""
    from jaxdig import analysis

    options = _analysis_options(args)
    analysed = [_analyse_arg(text, _open_netcdf_arg(text), options) for text in args.files]
    text = analysis.render_table(analysis.table(analysed), markdown=args.markdown,
                                 paper=not args.no_paper)
    if args.out:
        out = _writable_file(args.out)
        out.write_text(text)
    print(text, end="")
    return 0


def _add_analysis_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bins-per-decade", type=_positive_float, default=4.0, metavar="B",
                        help="logarithmic bins per decade of the Delta L and Delta N "
                             "densities (default: %(default)s)")
    parser.add_argument("--bootstrap", type=_non_negative_int, default=500, metavar="N",
                        help="bootstrap resamples of the MLE confidence intervals "
                             "(default: %(default)s)")
    parser.add_argument("--seed", type=_non_negative_int, default=0,
                        help="seed of the bootstrap (default: %(default)s)")


def _add_analysis_parsers(sub) -> None:
    analyze = sub.add_parser("analyze", help="statistics and fits of a results file",
                             description="Analyse a results file (docs/model.md §6): Delta L, Delta N, "
                                         "the paper's slopes, MLE power-law exponents, "
                                         "resistance-force slopes. Prints the Table I row "
                                         "and writes the analysis as netCDF.")
    analyze.add_argument("results", metavar="RESULTS.nc", help="a results file from jaxdig run")
    analyze.add_argument("--out", default=None, metavar="FILE.nc",
                         help="analysis file to write (default: RESULTS.analysis.nc)")
    analyze.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    _add_analysis_options(analyze)
    analyze.set_defaults(handler=_cmd_analyze)

    plot = sub.add_parser("plot", help="the paper's figures of a results file",
                          description="Write the configuration, trajectory, caging, "
                                      "Delta L vs Delta N, density and resistance-force "
                                      "figures of a results file as PNG files.")
    plot.add_argument("results", metavar="RESULTS.nc", help="a results file from jaxdig run")
    plot.add_argument("--out", required=True, metavar="DIR",
                      help="directory for the figures (created if missing)")
    plot.add_argument("--realisation", type=_non_negative_int, default=None, metavar="R",
                      help="realisation of the configuration and trajectory figures "
                           "(default: the one that travelled furthest)")
    _add_analysis_options(plot)
    plot.set_defaults(handler=_cmd_plot)

    tab = sub.add_parser("table", help="Table I for several results files",
                         description="Table I (docs/model.md §7) for results or analysis files, one "
                                     "row per file, beside the paper's values.")
    tab.add_argument("files", nargs="+", metavar="FILE.nc", help="results or analysis files")
    tab.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    tab.add_argument("--no-paper", action="store_true", help="leave out the paper's rows")
    tab.add_argument("--out", default=None, metavar="FILE", help="also write the table here")
    _add_analysis_options(tab)
    tab.set_defaults(handler=_cmd_table)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser for ``jaxdig`` and its subcommands."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Simulate a mechanical digger in a two-dimensional granular packing "
                    "(Gao, Yang, Holcomb and Blawzdziewicz).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    scenes = sub.add_parser("scenes", help="list the preset scenes",
                            description="List the preset scenes with their descriptions.")
    scenes.set_defaults(handler=_cmd_scenes)

    show = sub.add_parser("show-scene", help="print a scene as TOML",
                          description="Print a preset or a scene file as TOML; the output "
                                      "is a valid scene file.")
    show.add_argument("scene", metavar="NAME|FILE.toml", help="a preset name or a TOML scene file")
    show.set_defaults(handler=_cmd_show_scene)

    run = sub.add_parser("run", help="run an ensemble of realisations",
                         description="Run independent realisations of a scene and write "
                                     "the results to a netCDF file.")
    run.add_argument("--scene", default="tiny", metavar="NAME|FILE.toml",
                     help="a preset name or a TOML scene file (default: %(default)s)")
    run.add_argument("--realisations", type=_positive_int, default=10, metavar="N",
                     help="number of realisations (default: %(default)s)")
    run.add_argument("--seed", type=_non_negative_int, default=0,
                     help="random seed of the ensemble (default: %(default)s)")
    run.add_argument("--out", default="jaxdig_run.nc", metavar="FILE.nc",
                     help="output netCDF file (default: %(default)s)")
    run.add_argument("--max-bumps", type=_positive_int, default=None, metavar="N",
                     help="override the scene's stop.max_bumps")
    run.add_argument("--frames-every", type=_non_negative_int, default=None, metavar="K",
                     help="keep the configuration after every K-th bump and every ejection "
                          "(numerics.frames_every; for export-xyz and export-ic)")
    run.add_argument("--resume", action="store_true",
                     help="continue from the checkpoint next to --out")
    run.add_argument("--strategy", choices=STRATEGIES, default="auto",
                     help="how realisations share the device (default: %(default)s)")
    run.add_argument("--workers", type=_workers, default="auto", metavar="W",
                     help="run the realisations on W processes at once, one task each; auto: "
                          "one per CPU core, at most one per realisation, 1 on a GPU "
                          "(default: %(default)s)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    run.add_argument("--checkpoint-every", type=float, default=30.0, metavar="SECONDS",
                     help="compute time between checkpoints (default: %(default)s)")
    run.set_defaults(handler=_cmd_run)

    look = sub.add_parser("peek", help="the results so far of a running or stopped run",
                          description="Read the checkpoints of a jaxdig run that is still "
                                      "running (or was stopped) and print each realisation's "
                                      "progress; with --out, write the results so far as a "
                                      "results file. The run is not disturbed.")
    look.add_argument("run", metavar="RUN.nc", help="the --out of the run")
    look.add_argument("--out", default=None, metavar="FILE.nc",
                      help="write the results so far here")
    look.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    look.set_defaults(handler=_cmd_peek)

    sw = sub.add_parser("sweep", help="a parameter sweep on a Dask cluster",
                        description="Run every point of a sweep file (a base scene, the "
                                    "fields to vary, realisations per point, a seed) as one "
                                    "task on a dask.distributed cluster; one results file per "
                                    "point in DIR. Run again, it computes only the missing "
                                    "points (jaxdig.sweep).")
    sw.add_argument("sweep", metavar="SWEEP.toml")
    sw.add_argument("--out", required=True, metavar="DIR", help="the sweep's directory")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a running Dask scheduler (default: a local cluster)")
    sw.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                    help="worker processes of the local cluster (default: one per core)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.add_argument("--checkpoint-every", type=float, default=30.0, metavar="SECONDS",
                    help="compute time between a point's checkpoints, what a lost worker "
                         "costs at most (default: %(default)s)")
    sw.set_defaults(handler=_cmd_sweep)

    ic = sub.add_parser("export-ic", help="a state in the authors' initial-condition format",
                        description="Write one state of a realisation (the packing as "
                                    "generated, the final state, or a kept frame) in the "
                                    "plain-text initial-condition format of the authors' "
                                    "program (jaxdig.exchange).")
    _export_arguments(ic)
    ic.add_argument("--bump", default="final", metavar="K",
                    help="initial, final, or the bump of a kept frame (default: %(default)s)")
    ic.add_argument("--unit", choices=("box", "d_s"), default="box",
                    help="lengths in container lengths (the authors' program) or in d_s "
                         "(default: %(default)s)")
    ic.set_defaults(handler=_cmd_export_ic)

    xyz = sub.add_parser("export-xyz", help="a realisation's states as extended XYZ",
                         description="Write the kept states of a realisation (every K-th "
                                     "bump and every ejection, with --frames-every at run "
                                     "time; else the initial and the final state) as "
                                     "extended XYZ, which OVITO and ASE read.")
    _export_arguments(xyz)
    xyz.add_argument("--every", type=_positive_int, default=None, metavar="K",
                     help="every K-th bump (a multiple of the run's --frames-every; "
                          "default: every kept frame)")
    xyz.set_defaults(handler=_cmd_export_xyz)
    _add_analysis_parsers(sub)
    return parser


def _error(message: object) -> int:
    text = " ".join(str(message).split()) or type(message).__name__
    print(f"{PROG}: error: {text}", file=sys.stderr)
    return EXIT_USER_ERROR


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Args:
      argv: the arguments after the program name; ``sys.argv[1:]`` if None.

    Returns:
      The exit status: 0 on success, 2 on a user error.
    """
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except (SceneError, JaxdigError) as exc:
        return _error(exc)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        return _error(f"{where}{exc.strerror or exc}")
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def run_ensemble(args, scene, out: Path, ckpt: Path) -> int:
    """``jaxdig run`` after :mod:`jaxdig.cli` has checked its arguments: run
    the ensemble and write the results to ``out``.

    The results file is written once, atomically, at the end; progress is
    checkpointed to ``ckpt`` so that ``--resume`` continues an interrupted run
    (Ctrl-C or kill -9) to the same result. The checkpoint is removed once
    the results are written.
    """
    from jaxdig import results
    from jaxdig.api import run
    from jaxdig._engine.progress import Interrupted
    from jaxdig.errors import RealisationError
    from jaxdig._groups import checkpoint_files

    if not args.quiet:
        print(f"jaxdig: {scene.name}, {args.realisations} realisations, seed {args.seed}, "
              f"{scene.n_grains} grains -> {out}", file=sys.stderr)
    workers = getattr(args, "workers", 1)
    saved = [path for path, _ in checkpoint_files(ckpt, args.realisations, workers)]
    try:
        ds = run(scene, args.realisations, args.seed, strategy=args.strategy,
                 progress=not args.quiet, checkpoint=ckpt, resume=args.resume,
                 checkpoint_every=args.checkpoint_every, workers=workers)
    except RealisationError as err:
        return _failed_run(err, args, out, saved)
    except KeyboardInterrupt as exc:
        # 128 + the signal, as a shell reports a process it ended
        status = 128 + (exc.signum if isinstance(exc, Interrupted) else 2)
        if not any(path.exists() for path in saved):
            print("jaxdig: interrupted before the first chunk finished; nothing to resume "
                  "(run the same command again)", file=sys.stderr)
            return status
        where = ckpt if workers == 1 else ", ".join(str(p) for p in saved if p.exists())
        print(f"jaxdig: interrupted; progress saved to {where}. Continue with: "
              f"{resume_command(args, out)}", file=sys.stderr)
        return status
    results.save(ds, out)
    for path in saved:
        path.unlink(missing_ok=True)
    if not args.quiet:
        _summary(ds)
    return 0


def _failed_run(err, args, out: Path, saved: list) -> int:
    """``jaxdig run``'s report of a run stopped by a failed task
    (:class:`jaxdig.errors.RealisationError`). A user error raised inside a
    task (a file it could not read or write, a checkpoint that does not fit
    the scene) is one line, exit code 2, as if raised here; anything else
    shows the task's traceback, then one line with what is kept and how to
    go on, exit code 1."""
    import traceback

    from jaxdig.errors import JaxdigError
    from jaxdig.scene import SceneError

    cause = err.__cause__
    where = "" if err.index is None else f"realisation {err.index}: "
    if isinstance(cause, (JaxdigError, SceneError)):
        raise JaxdigError(f"{where}{cause}") from None
    if isinstance(cause, OSError):
        name = f"{cause.filename}: " if cause.filename else ""
        raise JaxdigError(f"{where}{name}{cause.strerror or cause}") from None
    # the task's own traceback (a worker's comes with its remote one)
    traceback.print_exception(cause, file=sys.stderr)
    kept = [str(path) for path in saved if path.exists()]
    if kept:
        tail = (f"the run stopped; its progress is in {', '.join(kept)}. Continue with: "
                f"{resume_command(args, out)}")
    else:
        tail = "the run stopped before any checkpoint was saved; run the same command again"
    print(f"jaxdig: {err.headline}; {tail}", file=sys.stderr)
    return 1


def resume_command(args, out: Path) -> str:
    """The ``jaxdig run`` command that continues an interrupted run: every
    argument that decides the run (scene, realisations, seed, bump limit,
    strategy), shell-quoted."""
    import shlex
    words = ["jaxdig", "run", "--scene", str(args.scene), "--realisations", str(args.realisations),
             "--seed", str(args.seed), "--out", str(out)]
    if getattr(args, "max_bumps", None) is not None:
        words += ["--max-bumps", str(args.max_bumps)]
    if getattr(args, "frames_every", None) is not None:
        words += ["--frames-every", str(args.frames_every)]
    if getattr(args, "strategy", "auto") != "auto":
        words += ["--strategy", args.strategy]
    if getattr(args, "workers", 1) != 1:
        words += ["--workers", str(args.workers)]
    if getattr(args, "checkpoint_every", None) is not None:
        words += ["--checkpoint-every", f"{args.checkpoint_every:g}"]
    if getattr(args, "quiet", False):
        words.append("--quiet")
    return " ".join(shlex.quote(w) for w in words + ["--resume"])


def _summary(ds) -> None:
    """One line per realisation; with several diggers (docs/model.md §5.4)
    the pushes and ejections of all of them and the least travel."""
    from jaxdig.status import STOP_REASONS

    print(f"{'realisation':>11} {'bumps':>6} {'pushes':>7} {'ejected':>7} {'travel/D_d':>10}  stop",
          file=sys.stderr)
    d = float(ds.attrs.get("scene.digger.diameter", 1.0))
    for r in range(ds.sizes["realisation"]):
        print(f"{int(ds.realisation[r]):>11} {int(ds.n_bumps[r]):>6} "
              f"{int(ds.n_push_total[r].sum()):>7} {int(ds.n_eject_total[r].sum()):>7} "
              f"{float(ds.travel[r].min()) / d:>10.3f}  "
              f"{STOP_REASONS.get(int(ds.status[r]), '?')}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
