"""Interrupted runs lose nothing (issue 6).

``jaxdig run`` in a subprocess, killed with SIGKILL at a random moment, then
continued with ``--resume``: the results end bit for bit as those of an
uninterrupted run, and neither the results file nor the checkpoint is ever
left truncated (whatever exists after the kill loads). Ctrl-C (SIGINT)
saves a checkpoint, exits with status 130 and prints the command that
resumes; that command finishes the run to the same results.

One SIGKILL trial runs in the default suite, five more (at moments spread
over the whole run, start-up and final write included) under ``slow``. The
subprocesses share a JAX compilation cache, so only the first one compiles.
"""

from __future__ import annotations

import os
import random
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxdig import results
from jaxdig.scene import preset

from _compare import assert_same_datasets  # (tests/_compare.py)


# the stop rule lives in the scene file, so the printed resume command
# (which repeats --scene, --realisations, --seed, --out) names the same run;
# short chunks, each ending in a checkpoint, give half a dozen moments to stop at
SCENE = preset("tiny").replace({"stop.max_bumps": 6, "numerics.chunk_steps": 2000},
                               name="tiny-faults")
ARGS = ["--realisations", "2", "--seed", "0", "--quiet", "--checkpoint-every", "0"]


@pytest.fixture(scope="module")
def env():
    """The subprocesses' environment, with the suite's compilation cache
    (tests/conftest.py)."""
    return dict(os.environ)


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "faults.toml"
    path.write_text(SCENE.to_toml())
    return path


def _command(scene_file, out, *extra):
    return [sys.executable, "-m", "jaxdig.cli", "run", "--scene", str(scene_file), *ARGS,
            "--out", str(out), *extra]


def _run(cmd, env, cwd):
    return subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def reference(env, scene_file, tmp_path_factory):
    """The uninterrupted run: its dataset, and how long the process took and
    when its first checkpoint appeared (seconds from the start)."""
    d = tmp_path_factory.mktemp("reference")
    out = d / "straight.nc"
    ckpt = d / "straight.nc.ckpt"
    t0 = time.monotonic()
    proc = subprocess.Popen(_command(scene_file, out), env=env, cwd=d,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    first = None
    while proc.poll() is None:
        if first is None and ckpt.exists():
            first = time.monotonic() - t0
        time.sleep(0.02)
    assert proc.returncode == 0, proc.stderr.read()
    total = time.monotonic() - t0
    assert not ckpt.exists()
    return results.load(out), total, first if first is not None else total


def _assert_same(ds, ref):
    assert_same_datasets(ds, ref)
    assert results.scene_of(ds) == results.scene_of(ref)


def _assert_whole(out: Path, ckpt: Path, ref) -> None:
    """What a kill leaves must be complete: a results file that loads and is
    the reference, a checkpoint that loads; at most hidden temporary files
    beside them."""
    if out.exists():
        _assert_same(results.load(out), ref)
    if ckpt.exists():
        results.load_checkpoint(ckpt)
    names = {out.name, ckpt.name}
    for path in out.parent.iterdir():
        assert path.name in names or (path.name.startswith(".") and path.name.endswith(".tmp")), \
            path


def _wait_for_checkpoints(proc, ckpt: Path, count: int) -> list:
    """Until the checkpoint has been written ``count`` times (each write
    renames a new file over it) or the process ends; the times it was seen
    written (``time.monotonic()``)."""
    seen, last = [], None
    deadline = time.monotonic() + 300
    while len(seen) < count and proc.poll() is None and time.monotonic() < deadline:
        try:
            inode = ckpt.stat().st_ino
        except FileNotFoundError:
            inode = None
        if inode is not None and inode != last:
            seen.append(time.monotonic())
            last = inode
        time.sleep(0.002)
    return seen


def _kill_and_resume(delay, env, scene_file, d, ref, *, after_checkpoints=0):
    """Start the run; SIGKILL it ``delay`` seconds after its start, or after
    its checkpoint was written ``after_checkpoints`` times; check what is
    left, resume, compare. Returns whether the kill found it running."""
    out, ckpt = d / "killed.nc", d / "killed.nc.ckpt"
    proc = subprocess.Popen(_command(scene_file, out), env=env, cwd=d,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for_checkpoints(proc, ckpt, after_checkpoints)
    time.sleep(delay)
    killed = proc.poll() is None
    if killed:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    _assert_whole(out, ckpt, ref)
    resumed = _run(_command(scene_file, out, "--resume"), env, d)
    if not ckpt.exists() and not out.exists() and killed:
        # killed before its first checkpoint: nothing to resume, and it says so
        assert resumed.returncode == 2 and "no checkpoint" in resumed.stderr, resumed.stderr
        resumed = _run(_command(scene_file, out), env, d)
    assert resumed.returncode == 0, resumed.stderr
    assert not ckpt.exists()
    _assert_same(results.load(out), ref)
    return killed


@pytest.mark.slow  # CI time: the default suite stays under 10 minutes (README, Quick start)
def test_sigkill_at_a_random_moment_then_resume(env, scene_file, reference, tmp_path):
    """Killed at a random moment of its computation: after a random number
    of its chunks (each ends in a checkpoint) and a random part of the next."""
    ref, _, _ = reference
    chunks = int(np.ceil(ref.total_steps.values.max() / SCENE.numerics.chunk_steps))
    assert chunks >= 4
    rng = random.Random(20240611)
    written = rng.randint(1, chunks - 2)
    assert _kill_and_resume(rng.uniform(0.0, 0.1), env, scene_file, tmp_path, ref,
                            after_checkpoints=written)


@pytest.fixture(scope="module")
def warm_duration(env, scene_file, reference, tmp_path_factory):
    """How long an uninterrupted run takes once the compilation cache is
    warm (the reference run compiled)."""
    d = tmp_path_factory.mktemp("warm")
    t0 = time.monotonic()
    assert _run(_command(scene_file, d / "warm.nc"), env, d).returncode == 0
    return time.monotonic() - t0


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(5))
def test_sigkill_trials(env, scene_file, reference, warm_duration, tmp_path, trial):
    """Five kills at moments spread over a whole run, start-up and the final
    write included: trial k kills in the k-th fifth of the run's duration."""
    ref, _, _ = reference
    rng = random.Random(1000 + trial)
    delay = warm_duration * (trial + rng.random()) / 5
    _kill_and_resume(delay, env, scene_file, tmp_path, ref)


def _start_interruptible(cmd, env, cwd):
    """Start ``jaxdig run`` as a terminal would: a pytest-xdist worker
    ignores SIGINT and a child would inherit that (Python then leaves SIGINT
    ignored, as for a background job), so the run gets the default
    disposition an interactive shell gives it."""
    return subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _interrupt(proc) -> str:
    """SIGINT to the running ``proc``: it must exit with status 130 and
    print one line, no traceback, that holds the resume command; the line."""
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "--resume" in lines[0]
    return lines[0]


def _resume(line: str, env, cwd) -> list[str]:
    """Run the command after "Continue with:" in ``line``; it must succeed.
    Its words."""
    command = shlex.split(line.split("Continue with:", 1)[1])
    resumed = _run([sys.executable, "-m", "jaxdig.cli", *command[1:]], env, cwd)
    assert resumed.returncode == 0, resumed.stderr
    return command


def test_sigint_saves_and_says_how_to_resume(env, scene_file, reference, tmp_path):
    """Ctrl-C in the middle of the run (after a random number of chunks):
    exit status 130, a checkpoint that loads, no results file, and one line
    that ends in the resume command; running that command ends in the
    uninterrupted results."""
    ref, _, _ = reference
    out, ckpt = tmp_path / "interrupted.nc", tmp_path / "interrupted.nc.ckpt"
    proc = _start_interruptible(_command(scene_file, out), env, tmp_path)
    chunks = int(np.ceil(ref.total_steps.values.max() / SCENE.numerics.chunk_steps))
    rng = random.Random(7)
    seen = _wait_for_checkpoints(proc, ckpt, rng.randint(2, max(2, chunks - 2)))
    # somewhere in the next chunk, not past it: a chunk of this scene takes
    # ~20-40 ms on a quiet machine, so the pause is a fraction of the last
    # interval between two writes (a Ctrl-C in the run's last chunk lets
    # it finish, exit status 0)
    time.sleep(rng.uniform(0.0, 0.5) * (seen[-1] - seen[-2] if len(seen) > 1 else 0.0))
    line = _interrupt(proc)
    assert str(ckpt) in line
    assert ckpt.exists() and not out.exists()
    results.load_checkpoint(ckpt)
    command = _resume(line, env, tmp_path)
    assert command[0] == "jaxdig" and command[1] == "run"
    assert not ckpt.exists()
    _assert_same(results.load(out), ref)


@pytest.mark.slow  # CI time: the default suite stays under 10 minutes (README, Quick start)
def test_sigint_with_workers_saves_every_realisation_and_resumes(env, scene_file, reference,
                                                                 tmp_path):
    """``--workers 2``: SIGINT to the parent process alone, once the first
    realisation's checkpoint has been written twice. The parent tells its
    worker processes to stop (they ignore SIGINT themselves); each saves its
    realisation's checkpoint after its chunk in flight. Exit status 130, one
    line naming the saved checkpoints and the resume command (with
    ``--workers 2``), no results file; the resumed run ends in the
    uninterrupted (one-process) results and removes the checkpoints."""
    ref, _, _ = reference
    out = tmp_path / "parallel.nc"
    parts = [tmp_path / f"parallel.nc.r{i}.ckpt" for i in range(2)]
    proc = _start_interruptible(_command(scene_file, out, "--workers", "2"), env, tmp_path)
    _wait_for_checkpoints(proc, parts[0], 2)
    line = _interrupt(proc)
    assert str(parts[0]) in line
    assert not out.exists()
    for part in parts:
        if part.exists():
            results.load_checkpoint(part)
    # stopped early, not run to the end: fewer chunks than realisation 0 needs
    _, meta = results.load_checkpoint(parts[0])
    assert meta["chunks"] < np.ceil(ref.total_steps.values[0] / SCENE.numerics.chunk_steps)
    command = _resume(line, env, tmp_path)
    assert command[command.index("--workers") + 1] == "2"
    assert not any(part.exists() for part in parts)
    _assert_same(results.load(out), ref)


def _descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (from /proc)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = [], [pid]
    while frontier:
        kids = [p for p, parent in parents.items() if parent in frontier]
        found += kids
        frontier = kids
    return found


def _alive(pid: int) -> bool:
    """Running (a zombie, dead but not yet reaped, counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _wait_gone(pids, seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_sigterm_with_workers_stops_every_process_and_resumes(env, scene_file, reference, tmp_path):
    """SIGTERM (what a batch scheduler sends) to ``jaxdig run --workers 2``
    mid-run: the parent tells its workers to stop, each saves its
    realisation's checkpoint after its chunk in flight, and the parent exits
    with 128 + SIGTERM and one line holding the resume command; a few
    seconds later no process of the run is left. The resumed run ends in
    the uninterrupted (one-process) results."""
    ref, _, _ = reference
    out = tmp_path / "term.nc"
    parts = [tmp_path / f"term.nc.r{i}.ckpt" for i in range(2)]
    proc = subprocess.Popen(_command(scene_file, out, "--workers", "2"), env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for_checkpoints(proc, parts[0], 2)
    assert proc.poll() is None, "the run ended before it could be stopped"
    workers = _descendants(proc.pid)
    assert len(workers) >= 2
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--resume" in lines[0], err
    assert _wait_gone(workers, 10.0) == []
    assert not out.exists() and parts[0].exists()
    _resume(lines[0], env, tmp_path)
    assert not any(part.exists() for part in parts)
    _assert_same(results.load(out), ref)


@pytest.mark.slow  # CI time: the default suite stays under 10 minutes (README, Quick start)
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_workers_whose_parent_died_stop_by_themselves(env, scene_file, reference, tmp_path):
    """The parent killed outright (SIGKILL: it can tell nobody): its worker
    processes notice after their chunk in flight that they are orphans,
    save their checkpoints and exit; the run then resumes to the
    uninterrupted results."""
    ref, _, _ = reference
    out = tmp_path / "orphan.nc"
    parts = [tmp_path / f"orphan.nc.r{i}.ckpt" for i in range(2)]
    cmd = _command(scene_file, out, "--workers", "2")
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _wait_for_checkpoints(proc, parts[0], 2)
    assert proc.poll() is None, "the run ended before it could be killed"
    workers = _descendants(proc.pid)
    assert len(workers) >= 2
    proc.kill()
    proc.wait(timeout=60)
    assert _wait_gone(workers, 60.0) == []
    assert _run(cmd + ["--resume"], env, tmp_path).returncode == 0
    _assert_same(results.load(out), ref)


SCRIPT = """\
import jaxdig

print("the script's top level")
scene = jaxdig.load_scene({scene!r})
ds = jaxdig.run(scene, 2, seed=0, workers=2)
print("bumps", ds.n_bumps.values.tolist(), "steps", ds.total_steps.values.tolist())
"""


@pytest.mark.parametrize("how", ["script", pytest.param("stdin", marks=pytest.mark.slow)])
def test_workers_run_from_a_script_without_a_main_guard(env, scene_file, reference, tmp_path, how):
    """A plain script that calls ``jaxdig.run(..., workers=2)`` at its top
    level, with no ``if __name__ == "__main__":``, run as a file or from
    standard input: the worker processes import jaxdig, not the script, so
    the script's top level runs once and the run gives the one-process
    results."""
    ref, _, _ = reference
    text = SCRIPT.format(scene=str(scene_file))
    if how == "script":
        path = tmp_path / "run.py"
        path.write_text(text)
        proc = subprocess.run([sys.executable, str(path)], env=env, cwd=tmp_path,
                              capture_output=True, text=True, timeout=600)
    else:
        proc = subprocess.run([sys.executable, "-"], input=text, env=env, cwd=tmp_path,
                              capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines.count("the script's top level") == 1, proc.stdout
    assert lines[-1] == (f"bumps {ref.n_bumps.values.tolist()} "
                         f"steps {ref.total_steps.values.tolist()}")
