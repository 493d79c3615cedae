"""Malformed input through the command line (issue 6).

Every case below must exit with status 2, print exactly one line on stderr
(``jaxdig: error: ...``) that names the offending field or file, print no
traceback, and leave every file that was already there untouched (bytes and
mtime) without writing any new one.

The cases run in process through :func:`jaxdig.cli.main`: all of them are
refused before a simulation would start, and the engine is replaced by a stub
that fails the test if a case ever reaches it. A few run again as
subprocesses, to see what a user's shell sees. (The stub replaces the
internal ``jaxdig._engine.api``.)
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import types
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np
import pytest
import xarray as xr

import jaxdig
from jaxdig import cli, results
from jaxdig.scene import preset, preset_names
from jaxdig.status import Status

TINY = preset("tiny")
RUN = ["run", "--scene", "tiny", "--realisations", "2", "--seed", "0", "--quiet"]


# --------------------------------------------------------------------------
# files the cases are made of
# --------------------------------------------------------------------------

def _record(realisations: int = 2, bumps: int = 3, grains: int = 4) -> dict:
    """A minimal engine record of the right layout (zeros), for results files
    that load but belong to some run."""
    sizes = {"realisation": realisations, "bump": bumps, "grain": grains, "slot": 1, "xy": 2}
    record = {"realisation": np.arange(realisations)}
    for name, (dims, dtype, *_rest) in results.VARIABLES.items():
        record[name] = np.zeros([sizes[d] for d in dims], dtype)
    record["n_bumps"][:] = bumps
    record["status"][:] = Status.MAX_BUMPS
    return record


def _results_file(path: Path, scene=TINY, seed: int = 0, realisations: int = 2, **attrs) -> None:
    ds = results.to_dataset(_record(realisations), scene, seed=seed)
    ds.attrs.update(attrs)
    results.save(ds, path)


def _foreign_netcdf(path: Path) -> None:
    xr.Dataset({"t": ("x", np.arange(3.0))}, attrs={"title": "not jaxdig"}).to_netcdf(
        path, engine="netcdf4")


def _checkpoint(path: Path, scene=TINY, seed: int = 0, realisations: int = 2, **meta) -> None:
    body = {"scene": scene.to_dict(), "seed": seed, "indices": list(range(realisations)),
            "capacity": 10, "chunks": 1, "wall_time": 1.0, "push_table": False}
    body.update(meta)
    results.save_checkpoint(path, {"lane_000": np.zeros(64)}, body)


def _npz(path: Path, **arrays) -> None:
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


OUT = "out.nc"
CKPT = "out.nc.ckpt"


def _write(name: str, content: str | bytes) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        target = d / name
        if isinstance(content, bytes):
            target.write_bytes(content)
        else:
            target.write_text(content)
    return make


def _scene_file(text: str) -> Callable[[Path], None]:
    return _write("bad.toml", text + "\n")


def _both(*makers: Callable[[Path], None]) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        for m in makers:
            m(d)
    return make


def _ckpt_then(change: Callable[[Path], None]) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        _checkpoint(d / CKPT)
        change(d / CKPT)
    return make


def _out_results(**kwargs) -> Callable[[Path], None]:
    return lambda d: _results_file(d / OUT, **kwargs)


# --------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------

class Case(NamedTuple):
    id: str
    argv: list          # "{d}" is replaced by the case's directory
    setup: Callable[[Path], None] | None
    needle: str         # must appear in the one line (a field or a file name)


SCENE_RUN = ["run", "--scene", "{d}/bad.toml", "--out", "{d}/out.nc", "--force", "--quiet"]


def _scene_case(id_, text, field):
    return Case(id_, SCENE_RUN, _scene_file(text), field)


CASES = [
    # --- numeric scene fields: negative, zero, NaN, infinite, absurdly large
    _scene_case("length-negative", "[container]\nlength = -5.0", "container.length"),
    _scene_case("width-zero", "[container]\nwidth = 0.0", "container.width"),
    _scene_case("dt-nan", "[relax]\ndt = nan", "relax.dt"),
    _scene_case("capture-check-unknown", "[protocol]\ncapture_check = \"sideways\"",
                "protocol.capture_check"),
    _scene_case("dt-inf", "[relax]\ndt = inf", "relax.dt"),
    _scene_case("dt-negative", "[relax]\ndt = -0.05", "relax.dt"),
    _scene_case("eps-minus-inf", "[contact]\neps = -inf", "contact.eps"),
    _scene_case("mu-nan", "[contact]\nmu = nan", "contact.mu"),
    _scene_case("phi-huge", "[grains]\nphi = 1e300", "grains.phi"),
    _scene_case("phi-zero", "[grains]\nphi = 0.0", "grains.phi"),
    _scene_case("max-steps-huge", "[relax]\nmax_steps = 1000000000000", "relax.max_steps"),
    _scene_case("chunk-steps-zero", "[numerics]\nchunk_steps = 0", "numerics.chunk_steps"),
    _scene_case("sigma-negative", "[protocol]\nsigma = -0.01", "protocol.sigma"),
    _scene_case("max-travel-zero", "[stop]\nmax_travel = 0.0", "stop.max_travel"),
    _scene_case("diameter-huge", "[digger]\ndiameter = 1e9", "digger.diameter"),
    _scene_case("count-negative", "[grains]\ncount = -3", "grains.count"),
    _scene_case("tol-ke-zero", "[relax]\ntol_ke = 0.0", "relax.tol_ke"),
    _scene_case("start-inf", "[digger]\nstart = [inf, 6.0]", "digger.start"),
    _scene_case("vibration-beyond-recess", "[vibration]\namplitude = 2.0", "vibration.amplitude"),
    _scene_case("vibration-frequency-nan", "[vibration]\nfrequency = nan", "vibration.frequency"),
    # --- wrong types
    _scene_case("dt-string", '[relax]\ndt = "0.05"', "relax.dt"),
    _scene_case("max-bumps-fraction", "[stop]\nmax_bumps = 2.5", "stop.max_bumps"),
    _scene_case("boundary-number", "[container]\nboundary = 1", "container.boundary"),
    _scene_case("start-string", '[digger]\nstart = "centre"', "digger.start"),
    _scene_case("damping-flag-string", '[contact]\ndigger_damping = "yes"',
                "contact.digger_damping"),
    _scene_case("dt-date", "[relax]\ndt = 1979-05-27", "relax.dt"),
    _scene_case("section-not-a-table", "relax = 5", "relax"),
    # --- unknown keys, missing sections
    _scene_case("unknown-key", "[relax]\nstep = 0.1", "relax.step"),
    _scene_case("unknown-section", "[walls]\nstiffness = 1.0", "walls"),
    _scene_case("unknown-top-level-key", "phi = 0.7", "phi"),
    # a missing section takes its defaults, which must fit what is given
    _scene_case("missing-digger-section", "[container]\nlength = 8.0\nwidth = 8.0",
                "digger.diameter"),
    _scene_case("missing-relax-section-float32", '[numerics]\ndtype = "float32"',
                "relax.tol_pe"),
    _scene_case("float32-tolerance-out-of-reach",
                'name = "t"\n[container]\nlength = 16.0\nwidth = 12.0\n'
                '[digger]\ndiameter = 6.0\nstart = [5.6, 6.0]\n'
                '[relax]\ndt = 0.1\ntol_pe = 1e-10\n[numerics]\ndtype = "float32"',
                "relax.tol_pe"),
    # --- files that are not scenes
    Case("scene-not-toml", SCENE_RUN, _scene_file("this = = is not toml"), "bad.toml"),
    Case("scene-not-utf8", SCENE_RUN, _write("bad.toml", b"\xff\xfe\x00\x01 binary"), "bad.toml"),
    Case("scene-missing", ["run", "--scene", "{d}/nowhere.toml", "--quiet"], None, "nowhere.toml"),
    Case("scene-is-a-directory", ["run", "--scene", "{d}", "--quiet"], None, "{d}"),
    Case("scene-is-a-netcdf", ["run", "--scene", "{d}/out.nc", "--out", "{d}/new.nc"],
         _out_results(), "out.nc"),
    # --- run arguments argparse lets through
    Case("max-bumps-beyond-range", [*RUN, "--max-bumps", "1000000000", "--out", "{d}/n.nc"],
         None, "stop.max_bumps"),
    Case("checkpoint-every-nan", [*RUN, "--checkpoint-every", "nan", "--out", "{d}/n.nc"],
         None, "--checkpoint-every"),
    Case("checkpoint-every-negative", [*RUN, "--checkpoint-every", "-1", "--out", "{d}/n.nc"],
         None, "--checkpoint-every"),
    Case("seed-beyond-64-bits", ["run", "--seed", str(2 ** 64), "--out", "{d}/n.nc"],
         None, "--seed"),
    # --- output paths that cannot be written
    Case("out-directory-missing", [*RUN, "--out", "{d}/no/such/dir/x.nc"], None, "no/such/dir"),
    Case("out-is-a-directory", [*RUN, "--out", "{d}"], None, "{d}"),
    Case("out-parent-is-a-file", [*RUN, "--out", "{d}/out.nc/x.nc"], _out_results(), "out.nc"),
    Case("out-exists", [*RUN, "--out", "{d}/out.nc"], _out_results(), "out.nc"),
    Case("checkpoint-path-is-a-directory", [*RUN, "--out", "{d}/out.nc"],
         lambda d: (d / CKPT).mkdir(), CKPT),
    Case("stale-checkpoint-without-resume", [*RUN, "--out", "{d}/out.nc"],
         lambda d: _checkpoint(d / CKPT), CKPT),
    # --- --resume with corrupt or foreign checkpoints
    Case("resume-nothing", [*RUN, "--out", "{d}/out.nc", "--resume"], None, CKPT),
    Case("resume-checkpoint-truncated", [*RUN, "--out", "{d}/out.nc", "--resume"],
         _ckpt_then(_truncate), CKPT),
    Case("resume-checkpoint-empty", [*RUN, "--out", "{d}/out.nc", "--resume"],
         _write(CKPT, b""), CKPT),
    Case("resume-checkpoint-text", [*RUN, "--out", "{d}/out.nc", "--resume"],
         _write(CKPT, "lane_000 = 1\n"), CKPT),
    Case("resume-checkpoint-foreign-npz", [*RUN, "--out", "{d}/out.nc", "--resume"],
         lambda d: _npz(d / CKPT, x=np.arange(3)), CKPT),
    Case("resume-checkpoint-newer-version", [*RUN, "--out", "{d}/out.nc", "--resume"],
         lambda d: _npz(d / CKPT, __jaxdig_checkpoint__=np.array(json.dumps(
             {"jaxdig_kind": "checkpoint", "version": 99, "meta": {}}))), CKPT),
    Case("resume-checkpoint-meta-not-a-table", [*RUN, "--out", "{d}/out.nc", "--resume"],
         lambda d: _npz(d / CKPT, __jaxdig_checkpoint__=np.array(json.dumps(
             {"jaxdig_kind": "checkpoint", "version": results.CHECKPOINT_VERSION,
              "meta": [1, 2]}))), CKPT),
    Case("resume-checkpoint-of-no-run", [*RUN, "--out", "{d}/out.nc", "--resume"],
         lambda d: results.save_checkpoint(d / CKPT, {"x": np.zeros(2)}, {"what": "else"}), CKPT),
    Case("resume-checkpoint-other-scene", [*RUN, "--out", "{d}/out.nc", "--resume"],
         lambda d: _checkpoint(d / CKPT, scene=TINY.replace({"relax.dt": 0.05})), CKPT),
    Case("resume-checkpoint-other-seed", [*RUN, "--out", "{d}/out.nc", "--resume"],
         lambda d: _checkpoint(d / CKPT, seed=7), CKPT),
    # --- with --workers, each realisation's checkpoint is checked
    Case("stale-realisation-checkpoint-without-resume", [*RUN, "--workers", "2", "--out", "{d}/out.nc"],
         lambda d: _checkpoint(d / "out.nc.r1.ckpt", realisations=1), "out.nc.r1.ckpt"),
    Case("resume-realisation-checkpoint-of-other-indices",
         [*RUN, "--workers", "2", "--out", "{d}/out.nc", "--resume"],
         # realisation 0's checkpoint holds realisation 0 alone, not 0 and 1
         lambda d: _checkpoint(d / "out.nc.r0.ckpt", realisations=2), "out.nc.r0.ckpt"),
    Case("resume-checkpoint-is-netcdf", [*RUN, "--out", "{d}/out.nc", "--resume"],
         lambda d: _results_file(d / CKPT), CKPT),
    # --- --resume of a finished run whose results file is corrupt or foreign
    Case("resume-results-truncated", [*RUN, "--out", "{d}/out.nc", "--resume"],
         lambda d: (_results_file(d / OUT), _truncate(d / OUT)), OUT),
    Case("resume-results-text", [*RUN, "--out", "{d}/out.nc", "--resume"],
         _write(OUT, "not netcdf\n"), OUT),
    Case("resume-results-foreign-netcdf", [*RUN, "--out", "{d}/out.nc", "--resume"],
         lambda d: _foreign_netcdf(d / OUT), OUT),
    Case("resume-results-other-scene", [*RUN, "--out", "{d}/out.nc", "--resume"],
         _out_results(scene=preset("paper-0.762")), OUT),
    Case("resume-results-other-seed", [*RUN, "--out", "{d}/out.nc", "--resume"],
         _out_results(seed=3), OUT),
    Case("resume-results-scene-json-corrupt", [*RUN, "--out", "{d}/out.nc", "--resume"],
         _out_results(scene_json="{not json"), OUT),
    # --- peek at a run's checkpoints
    Case("peek-no-checkpoint", ["peek", "{d}/out.nc"], None, "out.nc"),
    Case("peek-checkpoint-truncated", ["peek", "{d}/out.nc"], _ckpt_then(_truncate), CKPT),
    Case("peek-checkpoint-of-no-run", ["peek", "{d}/out.nc"],
         lambda d: results.save_checkpoint(d / CKPT, {"x": np.zeros(2)}, {"what": "else"}), CKPT),
    Case("peek-realisation-checkpoints-of-two-runs", ["peek", "{d}/out.nc"],
         lambda d: (_checkpoint(d / "out.nc.r0.ckpt", realisations=1),
                    _checkpoint(d / "out.nc.r1.ckpt", realisations=1, seed=7)), "out.nc.r1.ckpt"),
    Case("peek-one-process-beside-realisation-checkpoints", ["peek", "{d}/out.nc"],
         lambda d: (_checkpoint(d / CKPT), _checkpoint(d / "out.nc.r0.ckpt", realisations=1)),
         CKPT),
    Case("peek-out-exists", ["peek", "{d}/out.nc", "--out", "{d}/old.nc"],
         _both(lambda d: _checkpoint(d / CKPT), lambda d: _results_file(d / "old.nc")), "old.nc"),
    Case("peek-out-is-the-checkpoint", ["peek", "{d}/out.nc", "--out", "{d}/out.nc.ckpt"],
         lambda d: _checkpoint(d / CKPT), CKPT),
    Case("peek-out-directory-missing", ["peek", "{d}/out.nc", "--out", "{d}/no/such/x.nc"],
         lambda d: _checkpoint(d / CKPT), "no/such"),
    # --- show-scene
    Case("show-scene-bad-value", ["show-scene", "{d}/bad.toml"],
         _scene_file("[relax]\ndt = -1.0"), "relax.dt"),
    Case("show-scene-not-toml", ["show-scene", "{d}/bad.toml"],
         _scene_file("[container\nlength = 1"), "bad.toml"),
    Case("show-scene-missing", ["show-scene", "{d}/gone.toml"], None, "gone.toml"),
    Case("show-scene-directory", ["show-scene", "{d}"], None, "{d}"),
]

# read-only output directory: as root permissions do not stop writes, so use
# a kernel directory where nothing can be created
if hasattr(os, "geteuid") and os.geteuid() == 0:
    if os.path.isdir("/sys") and not os.access("/sys/jaxdig-probe", os.F_OK):
        CASES.append(Case("out-directory-read-only", [*RUN, "--out", "/sys/jaxdig_run.nc"],
                          None, "/sys"))
else:
    CASES.append(Case("out-directory-read-only", [*RUN, "--out", "{d}/ro/x.nc"],
                      lambda d: ((d / "ro").mkdir(), (d / "ro").chmod(0o555)), "ro"))


def _analysis_commands() -> bool:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return {"analyze", "plot", "table"} <= set(sub.choices)


if _analysis_commands():
    for cmd, extra in (("analyze", ["--bootstrap", "0"]), ("plot", ["--out", "{d}/figs"]),
                       ("table", [])):
        CASES += [
            Case(f"{cmd}-missing-file", [cmd, "{d}/gone.nc", *extra], None, "gone.nc"),
            Case(f"{cmd}-text-file", [cmd, "{d}/out.nc", *extra], _write(OUT, "no\n"), OUT),
            Case(f"{cmd}-truncated-netcdf", [cmd, "{d}/out.nc", *extra],
                 lambda d: (_results_file(d / OUT), _truncate(d / OUT)), OUT),
            Case(f"{cmd}-foreign-netcdf", [cmd, "{d}/out.nc", *extra],
                 lambda d: _foreign_netcdf(d / OUT), OUT),
            Case(f"{cmd}-checkpoint", [cmd, "{d}/out.nc.ckpt", *extra],
                 lambda d: _checkpoint(d / CKPT), CKPT),
            Case(f"{cmd}-scene-json-corrupt", [cmd, "{d}/out.nc", *extra],
                 _out_results(scene_json="{not json"), OUT),
        ]


def test_enough_cases():
    assert len(CASES) >= 30
    assert len({c.id for c in CASES}) == len(CASES)


# --------------------------------------------------------------------------
# running a case
# --------------------------------------------------------------------------

def _snapshot(root: Path) -> dict:
    """Every file and directory under ``root``: bytes and mtime of files."""
    out = {}
    for path in sorted(root.rglob("*")):
        if path.is_dir():
            out[str(path)] = "dir"
        else:
            out[str(path)] = (path.read_bytes(), path.stat().st_mtime_ns)
    return out


@pytest.fixture
def no_engine(monkeypatch):
    """The run replaced by a stub (``cli.run_ensemble``, what ``jaxdig run``
    calls once its arguments are checked): a case that gets as far as
    running anything fails the test instead of simulating."""
    from jaxdig import cli

    def run_ensemble(*args, **kwargs):
        raise AssertionError("the command got past its checks and started a run")

    monkeypatch.setattr(cli, "run_ensemble", run_ensemble)
    return run_ensemble


def _argv(case: Case, d: Path) -> list[str]:
    return [a.replace("{d}", str(d)) for a in case.argv]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_line_and_touches_nothing(case, tmp_path, monkeypatch, capsys, no_engine):
    d = tmp_path / "case"
    d.mkdir()
    monkeypatch.chdir(d)
    if case.setup is not None:
        case.setup(d)
    before = _snapshot(d)
    capsys.readouterr()
    try:
        status = cli.main(_argv(case, d))
    finally:
        for ro in d.rglob("ro"):
            ro.chmod(0o755)
    captured = capsys.readouterr()
    assert status == 2, captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("jaxdig: error: "), lines[0]
    assert case.needle.replace("{d}", str(d)) in lines[0], lines[0]
    assert "Traceback" not in captured.err
    assert captured.out == ""
    assert _snapshot(d) == before


# --------------------------------------------------------------------------
# the same through a real process
# --------------------------------------------------------------------------

SUBPROCESS_CASES = ["dt-nan", "resume-checkpoint-truncated", "resume-results-foreign-netcdf",
                    "stale-checkpoint-without-resume"]


@pytest.mark.parametrize("case_id", SUBPROCESS_CASES)
def test_bad_input_in_a_subprocess(case_id, tmp_path):
    case = next(c for c in CASES if c.id == case_id)
    if case.setup is not None:
        case.setup(tmp_path)
    before = _snapshot(tmp_path)
    p = subprocess.run([sys.executable, "-m", "jaxdig.cli", *_argv(case, tmp_path)],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxdig: error: "), p.stderr
    assert case.needle in lines[0]
    assert "Traceback" not in p.stderr and p.stdout == ""
    assert _snapshot(tmp_path) == before


def test_resume_of_a_finished_run_is_accepted(tmp_path, capsys, no_engine):
    """The control case: a complete results file of the same run resumes to
    'already complete' without touching it."""
    _results_file(tmp_path / OUT, scene=TINY, seed=0, realisations=2)
    before = _snapshot(tmp_path)
    assert cli.main([*RUN, "--out", str(tmp_path / OUT), "--resume"]) == 0
    assert "already complete" in capsys.readouterr().err
    assert _snapshot(tmp_path) == before


def test_stability_check_names_the_step_and_the_drag():
    """The explicit damped step's drag edge, mu dt / m_s = 2: every preset
    is inside it, a paper preset given SPEC's mu = 5 alone (its dt 0.6 made
    for mu = 5/30) is past it, with one line naming both fields and the
    largest stable step; the exact-drag scheme, FIRE and SPEC's reading
    are not flagged."""
    for name in preset_names():
        assert preset(name).stability_problem() is None, name
    paper = preset("paper-0.762")
    message = paper.replace({"contact.mu": 5.0}).stability_problem()
    assert message is not None and "\n" not in message
    assert message.startswith("relax.dt = 0.6 with contact.mu = 5")
    assert "relax.dt < 0.4" in message and "SPEC_READING" in message
    assert paper.replace({"contact.mu": 5.0, "relax.scheme": "exact-drag"}).stability_problem() is None
    assert paper.replace(jaxdig.SPEC_READING).stability_problem() is None
    edge = TINY.replace({"relax.dt": 2.0 / TINY.contact.mu})
    assert edge.stability_problem() is not None
    assert edge.replace({"relax.method": "fire"}).stability_problem() is None


def test_cli_warns_of_a_step_past_the_drag_edge(tmp_path, monkeypatch):
    """``jaxdig run`` on a scene past the edge warns, once, in one line
    naming the fields, before the run starts (here a stub): the warning of
    ``jaxdig.run``, which the command calls."""
    from jaxdig._engine import api

    def run_here(*args, **kwargs):
        raise AssertionError("the command got past its checks and started a run")

    monkeypatch.setattr(api, "run_here", run_here)
    scene = tmp_path / "edge.toml"
    scene.write_text(TINY.replace({"relax.dt": 0.5}).to_toml())
    monkeypatch.chdir(tmp_path)
    with pytest.warns(RuntimeWarning) as caught, pytest.raises(AssertionError, match="started a run"):
        cli.main(["run", "--scene", str(scene), "--realisations", "2", "--workers", "1", "--quiet"])
    lines = [str(w.message) for w in caught if "relax.dt" in str(w.message)]
    assert len(lines) == 1 and "\n" not in lines[0]
    assert lines[0].startswith("jaxdig: relax.dt = 0.5 with contact.mu = 5")


def test_float32_tolerance_check_matches_the_preset():
    """The float32 floor: the tiny preset's tolerance is within reach, the
    paper's 1e-12 is not (see Scene.float32_pe_floor)."""
    f32 = {"numerics.dtype": "float32"}
    assert TINY.replace(f32).precision_problem() is None
    message = preset("paper-0.762").replace(f32).precision_problem()
    assert message is not None and "relax.tol_pe" in message and "\n" not in message
    assert preset("paper-0.762").precision_problem() is None
    floor = TINY.float32_pe_floor()
    assert 1e-9 < floor < TINY.relax.tol_pe
    assert not math.isnan(floor)
