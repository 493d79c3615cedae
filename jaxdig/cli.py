"""The ``jaxdig`` command line.

Subcommands::

    jaxdig scenes                      list the preset scenes
    jaxdig show-scene NAME|FILE.toml   print a scene as TOML
    jaxdig run [--scene ...] ...       run an ensemble of realisations

Listing and printing scenes never imports JAX: this module imports only
:mod:`jaxdig.scene` at the top, and the engine is imported when ``run`` is
called. A user error (a bad scene value, a missing file, a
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
from jaxdig.scene import PRESET_DESCRIPTIONS, Scene, SceneError, load_scene, preset, preset_names

__all__ = ["main", "build_parser", "load_scene_arg"]

PROG = "jaxdig"
EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130
STRATEGIES = ("vmap", "map", "cores", "auto")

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
    if text in preset_names():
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


def _cmd_run(args: argparse.Namespace) -> int:
    """Run an ensemble. The scene, the output path and the resume request
    are checked first, so a bad argument fails in a fraction of a second and
    before anything is written; the engine (and JAX) is imported only then."""
    from pathlib import Path

    scene = load_scene_arg(args.scene)
    if args.max_bumps is not None:
        scene = scene.replace({"stop.max_bumps": args.max_bumps})
    out = Path(args.out)
    ckpt = out.with_name(out.name + ".ckpt")
    directory = out.parent if str(out.parent) else Path(".")
    if not directory.is_dir():
        raise JaxdigError(f"{out}: directory {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise JaxdigError(f"{out}: directory {directory} is not writable")
    if out.is_dir():
        raise JaxdigError(f"{out}: is a directory")
    if out.exists() and not args.resume and not args.force:
        raise JaxdigError(f"{out}: exists; pass --force to overwrite it or choose another --out")
    if args.resume and not ckpt.exists():
        if not out.exists():
            raise JaxdigError(f"{ckpt}: no checkpoint to resume from")
        from jaxdig import results

        if results.scene_of(results.load(out)) != scene:
            raise JaxdigError(f"{out}: results of another scene; cannot resume it with "
                              f"scene {scene.name}")
        print(f"jaxdig: {out} is already complete", file=sys.stderr)
        return 0
    from jaxdig.engine import run_cli

    return run_cli(args, scene, out, ckpt)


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
    run.add_argument("--resume", action="store_true",
                     help="continue from the checkpoint next to --out")
    run.add_argument("--strategy", choices=STRATEGIES, default="auto",
                     help="how realisations share the device (default: %(default)s)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    run.add_argument("--checkpoint-every", type=float, default=30.0, metavar="SECONDS",
                     help="compute time between checkpoints (default: %(default)s)")
    run.set_defaults(handler=_cmd_run)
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


if __name__ == "__main__":
    sys.exit(main())
