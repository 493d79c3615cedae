"""`jaxdig run` end to end, in subprocesses, on the tiny scene: output,
refusals, one-line errors, and SIGKILL followed by --resume. (What
``--workers auto`` means comes from the internal ``jaxdig._groups``.)"""

import os
import subprocess
import sys

import numpy as np
import pytest

from jaxdig import results

# --- command line ---------------------------------------------------------

def _cli(*args, cwd, env=None):
    env = dict(os.environ) if env is None else env
    return subprocess.run([sys.executable, "-m", "jaxdig.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_cli_run_on_tiny(tmp_path):
    """A run, then refusals that leave its file as it was.

    The run uses the bounded persistent compilation cache it is pointed to by
    ``JAXDIG_COMPILE_CACHE`` (JAX's own setting taken away), a fresh folder of
    its own: the suite's folder is unbounded (tests/conftest.py), and JAX's
    eviction fails on every write ("Error writing persistent compilation cache
    entry ... -atime") when the other xdist worker adds an entry without an
    access stamp while the run is going (seen once in a `-n 2` run). The
    bound makes JAX stamp every entry it stores: the run's stamps must
    appear, and no cache warning."""
    import time

    out = tmp_path / "tiny.nc"
    cache = tmp_path / "xla-cache"
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE"))}
    env["JAXDIG_COMPILE_CACHE"] = str(cache)
    start = time.time() - 1.0
    p = _cli("run", "--realisations", "2", "--max-bumps", "3", "--out", str(out), "--quiet",
             cwd=tmp_path, env=env)
    assert p.returncode == 0, p.stderr
    assert "compilation cache" not in p.stderr, p.stderr
    fresh = [s for s in cache.glob("*-atime") if s.stat().st_mtime >= start]
    assert len(fresh) > 10
    ds = results.load(out)
    assert ds.sizes["realisation"] == 2 and np.all(ds.n_bumps.values == 3)
    assert not (tmp_path / "tiny.nc.ckpt").exists()
    before = out.read_bytes()
    again = _cli("run", "--realisations", "2", "--max-bumps", "3", "--out", str(out), cwd=tmp_path)
    assert again.returncode == 2 and "exists" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    other = _cli("run", "--scene", "paper-0.762", "--realisations", "2", "--out", str(out),
                 "--resume", cwd=tmp_path)
    assert other.returncode == 2 and "another scene" in other.stderr
    assert out.read_bytes() == before


@pytest.mark.slow
def test_cli_kill_9_and_resume_ends_identical(tmp_path):
    """SIGKILL a run of the default scene once it has checkpointed; --resume
    must finish with the results of an uninterrupted run. Slow (three runs of
    the default scene, ~145 s on 2 cores); the default suite kills a tiny run
    at a random moment instead (tests/test_faults.py)."""
    import signal
    import time

    args = ["run", "--realisations", "2", "--max-bumps", "5", "--quiet", "--checkpoint-every", "0"]
    straight = tmp_path / "straight.nc"
    assert _cli(*args, "--out", str(straight), cwd=tmp_path).returncode == 0
    out = tmp_path / "killed.nc"
    ckpt = tmp_path / "killed.nc.ckpt"
    proc = subprocess.Popen([sys.executable, "-m", "jaxdig.cli", *args, "--out", str(out)],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not ckpt.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    killed = proc.poll() is None
    if killed:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists() or not killed
    p = _cli(*args, "--out", str(out), "--resume", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    a, b = results.load(straight), results.load(out)
    for name in ("digger_position", "relax_steps", "final_positions", "n_push", "ke"):
        assert np.array_equal(a[name].values, b[name].values, equal_nan=True), name
    assert not ckpt.exists()


@pytest.mark.parametrize("args, needle", [
    (("--scene", "no-such-scene"), "no-such-scene"),
    (("--scene", "missing.toml"), "missing.toml"),
    (("--out", "/nonexistent-dir/x.nc"), "/nonexistent-dir"),
    (("--resume", "--out", "never.nc"), "no checkpoint"),
])
def test_cli_run_errors(tmp_path, args, needle):
    p = _cli("run", *args, cwd=tmp_path)
    assert p.returncode == 2
    assert needle in p.stderr
    assert "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_cli_run_says_which_realisation_failed(tmp_path, monkeypatch, capsys):
    """A task that fails in ``jaxdig run --workers``: the command shows the
    task's own traceback, then one line naming the realisation and the
    command that resumes the run from the checkpoints there are, or, if
    none was saved, that it must start again (exit code 1). A user error
    inside a task (here a checkpoint it could not read) is one line, exit
    code 2, no traceback. (The run itself stopping and keeping its records
    is tested in tests/test_engine.py.)"""
    from jaxdig import api, cli, results
    from jaxdig.errors import JaxdigError, RealisationError

    cause = {}

    def failing(*args, **kwargs):
        try:
            raise cause["error"]
        except Exception as exc:
            raise RealisationError("the whole message", index=1, finished=[0],
                                   headline=f"realisation 1 failed ({exc})") from exc

    monkeypatch.setattr(api, "run", failing)
    out = tmp_path / "run.nc"
    argv = ["run", "--realisations", "2", "--workers", "2", "--quiet", "--out", str(out)]

    cause["error"] = ValueError("boom")
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "ValueError: boom" in err
    assert err.strip().splitlines()[-1] == ("jaxdig: realisation 1 failed (boom); the run stopped "
                                            "before any checkpoint was saved; run the same "
                                            "command again")

    results.save_checkpoint(tmp_path / "run.nc.r0.ckpt", {"x": np.zeros(1)}, {})
    assert cli.main(argv + ["--force"]) == 1
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith(f"jaxdig: realisation 1 failed (boom); the run stopped; its progress "
                           f"is in {tmp_path / 'run.nc.r0.ckpt'}. Continue with: jaxdig run ")
    assert last.endswith(f"--out {out} --workers 2 --checkpoint-every 30 --quiet --resume")

    cause["error"] = JaxdigError("x.ckpt: corrupt or truncated checkpoint")
    assert cli.main(argv + ["--force"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip() == "jaxdig: error: realisation 1: x.ckpt: corrupt or truncated checkpoint"


def test_cli_peek_reads_a_runs_checkpoints(tmp_path, capsys):
    """``jaxdig peek RUN.nc`` reads the checkpoint a run keeps next to its
    results file (here one left by a finished run of two realisations in
    this process), prints a line per realisation with its bumps, ejections
    and pushes, and with --out writes them as a results file equal to the
    run's; it refuses to write over the run's own results file."""
    import jaxdig
    from jaxdig import cli

    scene = jaxdig.preset("tiny")
    run_out = tmp_path / "run.nc"
    ds = jaxdig.run(scene, 2, seed=0, max_bumps=3, checkpoint=tmp_path / "run.nc.ckpt")
    part = tmp_path / "part.nc"
    assert cli.main(["peek", str(run_out), "--out", str(part)]) == 0
    lines = capsys.readouterr().out.splitlines()
    for r in range(2):
        assert lines[r].startswith(f"realisation {r}: {int(ds.n_bumps[r])} bumps, "
                                   f"{int(ds.n_eject_total[r])} ejected, "
                                   f"{int(ds.n_push_total[r])} pushes")
    assert lines[2].startswith(f"2 realisations, {int(ds.n_bumps.sum())} bumps")
    peeked = results.load(part)
    for name in ("digger_position", "relax_steps", "final_positions", "n_push", "stop_reason"):
        assert np.array_equal(peeked[name].values, ds[name].values), name
    assert cli.main(["peek", str(run_out), "--out", str(run_out)]) == 2
    assert "is where the run writes its results" in capsys.readouterr().err


def test_cli_peek_at_a_run_that_just_finished(tmp_path, monkeypatch, capsys):
    """A checkpoint that is gone by the time ``jaxdig peek`` reads it (the
    run finished and removed it in between; simulated by listing a file
    that is not there): one line that says so and where the results go."""
    from jaxdig import cli, _groups as groups

    run_out = tmp_path / "run.nc"
    monkeypatch.setattr(groups, "checkpoints_of", lambda ckpt: [tmp_path / "run.nc.r0.ckpt"])
    assert cli.main(["peek", str(run_out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.endswith(f"the run may have just finished; its results go to {run_out})")
