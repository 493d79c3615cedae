"""The command line: subcommands, one-line errors, and no JAX for ``--help``.

The subprocess tests run ``python -m jaxdig.cli`` as a user would; the
in-process tests call :func:`jaxdig.cli.main` with a stand-in engine so that
``run`` is checked without simulating anything; ``jaxdig._groups`` (internal)
says what ``--workers auto`` means, which the tests compare with.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
import tomllib
import types
from pathlib import Path

import pytest

from jaxdig import cli
from jaxdig.errors import JaxdigError
from jaxdig.scene import PRESET_DESCRIPTIONS, Scene, SceneError, preset, preset_names

REPO = Path(__file__).resolve().parents[1]


def jaxdig(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "jaxdig.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def _assert_user_error(result: subprocess.CompletedProcess, *needles: str) -> None:
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("jaxdig: error: ")
    assert "Traceback" not in result.stderr
    for needle in needles:
        assert needle in lines[0]


# --------------------------------------------------------------------------
# subprocess: what a user sees
# --------------------------------------------------------------------------

def test_help():
    result = jaxdig("--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage: jaxdig")
    for command in ("scenes", "show-scene", "run"):
        assert command in result.stdout


def test_run_help_lists_options():
    result = jaxdig("run", "--help")
    assert result.returncode == 0, result.stderr
    for option in ("--scene", "--realisations", "--seed", "--out", "--max-bumps",
                   "--resume", "--strategy", "--quiet", "vmap", "cores"):
        assert option in result.stdout


def test_version():
    result = jaxdig("--version")
    assert result.returncode == 0
    assert result.stdout.strip() == f"jaxdig {cli.__version__}"


def test_no_command_is_a_usage_error():
    result = jaxdig()
    assert result.returncode == 2
    assert "Traceback" not in result.stderr


def test_scenes_lists_every_preset():
    result = jaxdig("scenes")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == len(preset_names())
    for line, name in zip(lines, preset_names()):
        assert line.split()[0] == name
        assert PRESET_DESCRIPTIONS[name] in line


@pytest.mark.parametrize("name", ["tiny", "paper-0.762-pbc"])
def test_show_scene_preset_is_valid_toml(name):
    result = jaxdig("show-scene", name)
    assert result.returncode == 0, result.stderr
    assert Scene.from_dict(tomllib.loads(result.stdout)) == preset(name)
    assert result.stdout == preset(name).to_toml()


def test_show_scene_file(tmp_path):
    scene = preset("tiny").replace({"relax.dt": 0.02}, name="mine")
    path = tmp_path / "mine.toml"
    path.write_text(scene.to_toml())
    result = jaxdig("show-scene", str(path))
    assert result.returncode == 0, result.stderr
    assert Scene.from_dict(tomllib.loads(result.stdout)) == scene


def test_show_scene_unknown_name():
    _assert_user_error(jaxdig("show-scene", "nosuch"), "nosuch", "tiny")


def test_show_scene_bad_value(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[relax]\ndt = -1.0\n")
    _assert_user_error(jaxdig("show-scene", str(path)), "relax.dt")


def test_show_scene_not_toml(tmp_path):
    path = tmp_path / "garbage.toml"
    path.write_text("this = = is not toml\n")
    _assert_user_error(jaxdig("show-scene", str(path)), "garbage.toml")


def test_show_scene_missing_file(tmp_path):
    _assert_user_error(jaxdig("show-scene", str(tmp_path / "gone.toml")), "gone.toml")


def test_listing_and_help_do_not_import_jax():
    code = textwrap.dedent("""
        import sys
        sys.argv = ["jaxdig", "--help"]
        import jaxdig.cli as c
        for argv in (["--help"], ["run", "--help"]):
            try:
                c.main(argv)
            except SystemExit:
                pass
        assert c.main(["scenes"]) == 0
        assert c.main(["show-scene", "tiny"]) == 0
        heavy = sorted(m for m in ("jax", "jaxlib", "jax_md", "xarray", "matplotlib")
                       if m in sys.modules)
        print("HEAVY", heavy)
    """)
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "HEAVY []" in result.stdout.splitlines()


def test_console_script_installed():
    script = shutil.which("jaxdig", path=str(Path(sys.executable).parent))
    if script is None:
        pytest.skip("the jaxdig console script is not installed (pip install -e .)")
    result = subprocess.run([script, "scenes"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "paper-0.762" in result.stdout


# --------------------------------------------------------------------------
# in process: load_scene_arg, the run parser and error handling
# --------------------------------------------------------------------------

@pytest.mark.parametrize("name", preset_names())
def test_load_scene_arg_preset(name):
    assert cli.load_scene_arg(name) == preset(name)


def test_load_scene_arg_file(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('name = "from-file"\n[stop]\nmax_bumps = 7\n')
    scene = cli.load_scene_arg(str(path))
    assert scene.name == "from-file" and scene.stop.max_bumps == 7


def test_load_scene_arg_missing_file(tmp_path):
    missing = str(tmp_path / "nothere.toml")
    with pytest.raises(SceneError) as info:
        cli.load_scene_arg(missing)
    message = str(info.value)
    assert "\n" not in message
    assert missing in message


def test_run_defaults():
    args = cli.build_parser().parse_args(["run"])
    assert args.scene == "tiny"
    assert args.realisations == 10
    assert args.seed == 0
    assert args.out == "jaxdig_run.nc"
    assert args.max_bumps is None
    assert args.resume is False
    assert args.strategy == "auto"
    assert args.quiet is False


@pytest.mark.parametrize("argv", [
    ["run", "--realisations", "0"],
    ["run", "--realisations", "many"],
    ["run", "--seed", "-1"],
    ["run", "--max-bumps", "0"],
    ["run", "--strategy", "threads"],
    ["run", "--workers", "0"],
    ["run", "--workers", "two"],
    ["nosuch"],
])
def test_run_bad_arguments(argv, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: jaxdig")
    assert "error:" in err and "Traceback" not in err


@pytest.fixture
def fake_engine(monkeypatch, tmp_path):
    """Replace the run itself (``cli.run_ensemble``, what ``jaxdig run``
    calls once its arguments are checked) by one that records its arguments
    and then does whatever ``engine.behaviour`` says (in a fresh working
    directory, so the default --out does not exist)."""
    monkeypatch.chdir(tmp_path)
    engine = types.SimpleNamespace(calls=[], behaviour=lambda args: 0)

    def run_ensemble(args, scene, out, ckpt):
        engine.calls.append(args)
        engine.checked = (scene, out, ckpt)
        return engine.behaviour(args)

    monkeypatch.setattr(cli, "run_ensemble", run_ensemble)
    return engine


def test_run_calls_engine(fake_engine):
    fake_engine.behaviour = lambda args: 3
    status = cli.main(["run", "--scene", "paper-0.610", "--realisations", "4", "--seed", "9",
                       "--out", "x.nc", "--max-bumps", "12", "--strategy", "vmap",
                       "--quiet"])
    assert status == 3
    (args,) = fake_engine.calls
    assert (args.scene, args.realisations, args.seed, args.out, args.max_bumps) == (
        "paper-0.610", 4, 9, "x.nc", 12)
    assert not args.resume and args.quiet and args.strategy == "vmap"
    scene, out, ckpt = fake_engine.checked
    assert scene.name == "paper-0.610" and scene.stop.max_bumps == 12
    assert str(out) == "x.nc" and str(ckpt) == "x.nc.ckpt"
    # --workers auto (the default) reaches the run resolved: vmap lays the
    # lanes out itself, one process
    assert args.workers == 1


def test_run_workers_auto_is_one_per_core(fake_engine, monkeypatch):
    """``--workers auto`` (the default) on the CPU with the default
    strategy: one process per core this process may use, at most one per
    realisation; ``JAXDIG_WORKERS`` replaces the core count; a strategy
    that lays the lanes out itself gets one process."""
    import os

    from jaxdig.errors import ArgumentError
    from jaxdig._groups import auto_workers

    monkeypatch.delenv("JAXDIG_WORKERS", raising=False)
    cores = len(os.sched_getaffinity(0))
    assert auto_workers(1000) == cores
    assert auto_workers(1) == 1 and auto_workers(10, "cores") == 1
    cli.main(["run", "--realisations", "1000", "--quiet"])
    assert fake_engine.calls[-1].workers == cores
    monkeypatch.setenv("JAXDIG_WORKERS", "3")
    assert auto_workers(10) == 3 and auto_workers(2) == 2
    cli.main(["run", "--realisations", "5", "--quiet", "--force"])
    assert fake_engine.calls[-1].workers == 3
    cli.main(["run", "--realisations", "5", "--quiet", "--force", "--workers", "1"])
    assert fake_engine.calls[-1].workers == 1
    monkeypatch.setenv("JAXDIG_WORKERS", "many")
    with pytest.raises(ArgumentError, match="JAXDIG_WORKERS = 'many'"):
        auto_workers(10)


def _raise(exc):
    def behaviour(args):
        raise exc
    return behaviour


@pytest.mark.parametrize("exc,needle", [
    (JaxdigError("checkpoint x.ckpt belongs to another scene"), "another scene"),
    (SceneError("stop.max_bumps = 0: out of range"), "stop.max_bumps"),
    (FileNotFoundError(2, "No such file or directory", "out/dir/x.nc"), "out/dir/x.nc"),
    (PermissionError(13, "Permission denied", "/x.nc"), "Permission denied"),
    (JaxdigError("two\nlines"), "two lines"),
])
def test_run_user_errors_are_one_line(fake_engine, capsys, exc, needle):
    fake_engine.behaviour = _raise(exc)
    assert cli.main(["run"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxdig: error: ")
    assert needle in lines[0]


def test_run_interrupted(fake_engine, capsys):
    fake_engine.behaviour = _raise(KeyboardInterrupt())
    assert cli.main(["run"]) == 130
    assert "interrupted" in capsys.readouterr().err


def test_run_other_errors_propagate(fake_engine):
    fake_engine.behaviour = _raise(RuntimeError("a bug"))
    with pytest.raises(RuntimeError):
        cli.main(["run"])


def test_resume_command_repeats_every_argument_that_decides_the_run():
    """The command printed after Ctrl-C continues the same run: scene,
    realisations, seed, bump limit, strategy and output, shell-quoted."""
    import shlex
    from pathlib import Path

    from jaxdig.cli import build_parser
    from jaxdig.cli import resume_command

    parser = build_parser()
    args = parser.parse_args(["run", "--scene", "my scene.toml", "--realisations", "3", "--seed", "7",
                              "--max-bumps", "6", "--strategy", "map", "--out", "a b.nc", "--quiet",
                              "--workers", "2"])
    words = shlex.split(resume_command(args, Path(args.out)))
    assert words[:2] == ["jaxdig", "run"]
    again = parser.parse_args(words[1:])
    for field in ("scene", "realisations", "seed", "max_bumps", "strategy", "out", "quiet",
                  "checkpoint_every", "workers"):
        assert getattr(again, field) == getattr(args, field), field
    assert again.resume and not args.resume


# --- the persistent compilation cache of `jaxdig run` ----------------------

_PROBE = ("import os, sys; from jaxdig import _compile_cache as c; "
          "folder = c.enable(bounded=sys.argv[1] == 'bounded'); "
          "print(folder); print(os.environ.get('JAX_COMPILATION_CACHE_DIR')); "
          "print(os.environ.get('JAX_COMPILATION_CACHE_MAX_SIZE')); print('jax' in sys.modules)")


def _cache_probe(tmp_path, bounded=True, **env):
    """``_compile_cache.enable(bounded)`` in a fresh process with only ``env`` (plus
    PATH and HOME) for the cache's settings: (returned folder, JAX's cache
    folder, JAX's size bound) as strings, and whether JAX got imported."""
    import os

    base = {k: v for k, v in os.environ.items()
            if not k.startswith(("JAX_COMPILATION", "JAX_PERSISTENT", "JAXDIG_COMPILE",
                                 "XDG_CACHE"))}
    base["HOME"] = str(tmp_path / "home")
    base.update(env)
    out = subprocess.run([sys.executable, "-c", _PROBE, "bounded" if bounded else "unbounded"],
                         env=base, capture_output=True,
                         text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    returned, jax_dir, bound, imported = out.stdout.splitlines()
    return returned, jax_dir, bound, imported


def test_compile_cache_goes_to_the_user_cache_folder(tmp_path):
    returned, jax_dir, bound, imported = _cache_probe(tmp_path)
    expected = tmp_path / "home" / ".cache" / "jaxdig" / "xla"
    assert returned == jax_dir == str(expected) and expected.is_dir()
    assert int(bound) == 1 << 30  # bounded, with filelock's locking between processes
    assert imported == "False"  # set through the environment, before JAX starts
    returned, jax_dir, _, _ = _cache_probe(tmp_path, XDG_CACHE_HOME=str(tmp_path / "xdg"))
    assert returned == jax_dir == str(tmp_path / "xdg" / "jaxdig" / "xla")
    # unbounded (the test suite's temporary folder): the same folder, no eviction
    returned, jax_dir, bound, _ = _cache_probe(tmp_path, bounded=False)
    assert returned == jax_dir == str(expected) and bound == "None"


def test_compile_cache_settings(tmp_path):
    chosen = tmp_path / "chosen"
    assert _cache_probe(tmp_path, JAXDIG_COMPILE_CACHE=str(chosen))[:2] == (str(chosen),) * 2
    for off in ("0", "off", "OFF", "false"):
        assert _cache_probe(tmp_path, JAXDIG_COMPILE_CACHE=off)[:2] == ("None", "None")
    # JAX's own setting wins, untouched
    theirs = str(tmp_path / "theirs")
    returned, jax_dir, bound, _ = _cache_probe(tmp_path, JAX_COMPILATION_CACHE_DIR=theirs,
                                               JAXDIG_COMPILE_CACHE=str(chosen))
    assert returned == jax_dir == theirs and bound == "None"
    # entries of an unbounded cache get the access stamps JAX's eviction needs
    (chosen / "jit_f-0123-cache").write_bytes(b"x")
    (chosen / "jit_g-4567-cache").write_bytes(b"y")
    (chosen / "jit_g-4567-atime").write_bytes(b"kept")
    _cache_probe(tmp_path, JAXDIG_COMPILE_CACHE=str(chosen))
    assert len((chosen / "jit_f-0123-atime").read_bytes()) == 8
    assert (chosen / "jit_g-4567-atime").read_bytes() == b"kept"
    # a folder that cannot be made: no cache, no error
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert _cache_probe(tmp_path, JAXDIG_COMPILE_CACHE=str(blocker / "xla"))[:2] == ("None",
                                                                                     "None")
