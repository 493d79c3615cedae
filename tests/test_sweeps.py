"""Sweeps on Dask (jaxdig.sweeps): the sweep file, its points, a tiny sweep
on a two-worker LocalCluster against the same points run one by one,
recomputing only what is missing, and the dataset with the swept fields as
dimensions."""

from __future__ import annotations

import json

import numpy as np
import pytest

import jaxdig
from jaxdig import cli, results
from jaxdig.sweeps import Sweep, SweepError, from_dict, load_spec, point_name

distributed = pytest.importorskip("distributed")

TINY = jaxdig.preset("tiny")
#: traced fields only: every point shares one compiled program
SPEC = {"name": "t", "base": "tiny", "realisations": 2, "seed": 4,
        "vary": {"protocol.alpha_x": [4.0, 6.0], "protocol.alpha_y": {"start": 1.0, "stop": 3.0,
                                                                       "count": 2}},
        "set": {"stop.max_bumps": 12}}
COMPARED = ("digger_position", "relax_steps", "final_positions", "n_push", "bump_kind",
            "n_bumps", "status", "n_push_total", "n_eject_total")


def test_points_in_product_and_zip_order():
    s = from_dict(SPEC)
    assert s.points() == [{"protocol.alpha_x": 4.0, "protocol.alpha_y": 1.0},
                          {"protocol.alpha_x": 4.0, "protocol.alpha_y": 3.0},
                          {"protocol.alpha_x": 6.0, "protocol.alpha_y": 1.0},
                          {"protocol.alpha_x": 6.0, "protocol.alpha_y": 3.0}]
    z = from_dict({**SPEC, "mode": "zip"})
    assert z.points() == [{"protocol.alpha_x": 4.0, "protocol.alpha_y": 1.0},
                          {"protocol.alpha_x": 6.0, "protocol.alpha_y": 3.0}]
    scene = s.scene_at(s.points()[1])
    assert (scene.protocol.alpha_x, scene.protocol.alpha_y, scene.stop.max_bumps) == (4.0, 3.0, 12)
    assert point_name(s.points()[1]) == "protocol.alpha_x=4,protocol.alpha_y=3"


def test_derived_fields_follow_each_point():
    """The authors' drag in units of their box: a sweep over the square
    box's side ties mu = 5 / L and the width to it; the point's name keeps
    the varied field only."""
    s = from_dict({"base": "paper-0.762", "realisations": 1,
                   "vary": {"container.length": [24.0, 36.0]},
                   "derive": {"container.width": "container.length",
                              "contact.mu": "5 / container.length",
                              "stop.max_bumps": "max(100, 10 * container.length)",
                              "digger.start": ["0.4 * container.length",
                                               "container.width / 2"]}})
    for p, side in zip(s.points(), (24.0, 36.0)):
        scene = s.scene_at(p)
        assert scene.container.width == side
        assert scene.contact.mu == pytest.approx(5.0 / side, rel=1e-15)
        assert scene.stop.max_bumps == int(10 * side)
        assert scene.digger_start == pytest.approx((0.4 * side, 0.5 * side))
    assert point_name(s.points()[0]) == "container.length=24"
    assert s.to_dict()["derive"]["contact.mu"] == "5 / container.length"


@pytest.mark.parametrize("derive, message", [
    ({"contact.mu": "5 / container.nope"}, r"derive\.contact\.mu = .*container\.nope is not a "
                                           r"numeric scene field"),
    ({"contact.mu": "__import__('os')"}, r"derive\.contact\.mu = .*only numbers"),
    ({"contact.mu": "5 /"}, r"derive\.contact\.mu = '5 /': not an arithmetic expression"),
    ({"contact.mu": 5.0}, r"derive\.contact\.mu: must be an expression in a string"),
    ({"protocol.alpha_x": "2"}, r"derive\.protocol\.alpha_x: also varied"),
    ({"contact.mu": "1 / (container.length - 16)"}, r"derive\.contact\.mu = .*division by zero"),
    ({"contact.mu": "10 ** 10 ** 10"}, r"derive\.contact\.mu = .*out of range"),
    ({"contact.mu": "container.boundary"}, r"container\.boundary is not a numeric scene field"),
    ({"digger.start": "3"}, r"derive\.digger\.start: a point is derived from two expressions"),
    ({"relax.method": "2"}, r"derive\.relax\.method: not a numeric field"),
])
def test_a_bad_derived_field_is_one_line(derive, message):
    with pytest.raises(SweepError, match=message):
        from_dict({**SPEC, "derive": derive})


@pytest.mark.parametrize("change, message", [
    ({"vary": {"grains.nope": [1]}}, r"vary\.grains\.nope: unknown scene field"),
    ({"vary": {"grains.phi": []}}, r"vary\.grains\.phi: empty list of values"),
    ({"vary": {"grains.phi": [0.7, 1.5]}}, r"point grains\.phi=1\.5: grains\.phi = 1\.5"),
    ({"vary": {"grains.phi": {"start": 0.6, "stop": 0.7}}}, r"a range is \{start, stop, count\}"),
    ({"mode": "zip", "vary": {"grains.phi": [0.6, 0.7], "digger.recess": [1.0]}},
     r"mode = 'zip' needs as many values"),
    ({"mode": "grid"}, r"mode = 'grid': must be one of product, zip"),
    ({"realisations": 0}, r"realisations = 0: must be an integer >= 1"),
    ({"base": "nowhere"}, r"base = 'nowhere': neither a preset"),
    ({"extra": 1}, r"extra: unknown entry"),
    ({"set": {"protocol.alpha_x": 3.0}}, r"set\.protocol\.alpha_x: also varied"),
    ({"vary": {"digger.start": [[5.0, 6.0], [6.0, 6.0]]}}, r"vary\.digger\.start: a value must "
                                                            r"be a number"),
    ({"vary": {"protocol.alpha_x": [4, 4.0]}}, r"vary\.protocol\.alpha_x: repeats a value"),
])
def test_a_bad_sweep_is_one_line_naming_the_entry(change, message):
    with pytest.raises(SweepError, match=message):
        from_dict({**SPEC, **change})


def test_a_bad_sweep_file_exits_2_before_anything_runs(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('base = "tiny"\n[vary]\n"digger.recess" = [1.0, -2.0]\n')
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "point digger.recess=-2: digger.recess = -2" in err
    assert not out.exists()
    path.write_text("base = [\n")
    assert cli.main(["sweep", str(path), "--out", str(out)]) == 2
    assert "not a TOML sweep file" in capsys.readouterr().err


def _toml(path, spec):
    lines = [f'name = "{spec["name"]}"', f'base = "{spec["base"]}"',
             f'realisations = {spec["realisations"]}', f'seed = {spec["seed"]}', "[vary]"]
    for k, v in spec["vary"].items():
        if isinstance(v, dict):
            v = "{ " + ", ".join(f"{a} = {b}" for a, b in v.items()) + " }"
        lines.append(f'"{k}" = {v}')
    lines.append("[set]")
    lines += [f'"{k}" = {v}' for k, v in spec["set"].items()]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c, distributed.Client(c) as client:
        yield client


@pytest.fixture(scope="module")
def swept(cluster, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "out"
    spec = load_spec(_toml(out.parent / "sweep.toml", SPEC))
    report = jaxdig.sweep(spec, out, client=cluster, progress=False)
    return spec, out, report


def test_a_sweep_on_a_local_cluster_gives_the_points_run_one_by_one(swept):
    spec, out, report = swept
    assert sorted(report.computed) == sorted(point_name(p) for p in spec.points())
    assert report.failed == {} and report.reused == []
    for p in spec.points():
        alone = jaxdig.run(spec.scene_at(p), spec.realisations, spec.seed, workers=1,
                           progress=False)
        ds = results.load(out / f"{point_name(p)}.nc")
        for name in COMPARED:
            assert np.array_equal(ds[name].values, alone[name].values, equal_nan=True), name
        assert ds.attrs["seed"] == spec.seed and results.scene_of(ds) == spec.scene_at(p)
    assert not list(out.glob("*.ckpt"))


def test_a_rerun_computes_only_the_missing_point(swept, cluster):
    spec, out, _ = swept
    gone = point_name(spec.points()[2])
    kept = {p.name: p.stat().st_mtime_ns for p in out.glob("*.nc") if p.stem != gone}
    before = results.load(out / f"{gone}.nc")
    (out / f"{gone}.nc").unlink()
    # through a running scheduler's address, as `jaxdig sweep --scheduler` does
    report = jaxdig.sweep(spec, out, scheduler=cluster.scheduler.address, progress=False)
    assert report.computed == [gone] and len(report.reused) == 3
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.nc") if p.stem != gone} == kept
    again = results.load(out / f"{gone}.nc")
    for name in COMPARED:
        assert np.array_equal(again[name].values, before[name].values, equal_nan=True), name


def test_a_failed_point_is_reported_and_the_others_run(cluster, tmp_path):
    spec = from_dict({**SPEC, "vary": {"protocol.alpha_x": [4.0, 6.0]}})
    out = tmp_path / "out"
    out.mkdir()
    # a directory where one point's results go: that point cannot be written
    (out / f"{point_name(spec.points()[0])}.nc").mkdir()
    with pytest.raises(jaxdig.errors.JaxdigError, match="is a directory"):
        jaxdig.sweep(spec, out, client=cluster, progress=False)
    (out / f"{point_name(spec.points()[0])}.nc").rmdir()
    (out / f"{point_name(spec.points()[0])}.nc.ckpt").mkdir()
    report = jaxdig.sweep(spec, out, client=cluster, progress=False)
    assert list(report.failed) == [point_name(spec.points()[0])]
    assert report.computed == [point_name(spec.points()[1])]
    # one varied field (product mode): its values are the one dimension
    ds = jaxdig.load_sweep(out, n_boot=0)
    assert ds["n_push_total_mean"].dims == ("protocol.alpha_x",)
    assert list(ds.complete.values) == [False, True]


def test_another_sweep_into_a_sweep_directory_is_refused_before_anything(swept):
    spec, out, _ = swept
    manifest = (out / "sweep.json").read_text()
    other = from_dict({**SPEC, "seed": SPEC["seed"] + 1})
    with pytest.raises(SweepError, match=r"results of another scene, seed or number"):
        jaxdig.sweep(other, out, progress=False)
    assert (out / "sweep.json").read_text() == manifest


def test_load_sweep_has_the_swept_fields_as_dimensions(swept, tmp_path):
    spec, out, _ = swept
    ds = jaxdig.load_sweep(out, n_boot=0)
    assert ds["n_push_total_mean"].dims == ("protocol.alpha_x", "protocol.alpha_y")
    assert list(ds["protocol.alpha_y"].values) == [1.0, 3.0]
    for p in spec.points():
        one = results.load(out / f"{point_name(p)}.nc")
        cell = ds.sel(p)
        np.testing.assert_array_equal(cell.n_push_total.values, one.n_push_total.values)
        assert float(cell.n_push_total_mean) == pytest.approx(one.n_push_total.values.mean())
        assert bool(cell.complete)
    assert json.loads(ds.attrs["sweep_json"])["seed"] == spec.seed
    # a point without results is NaN and marked incomplete
    part = tmp_path / "part"
    part.mkdir()
    for f in out.iterdir():
        if f.name != f"{point_name(spec.points()[3])}.nc":
            (part / f.name).write_bytes(f.read_bytes())
    ds = jaxdig.load_sweep(part, n_boot=0)
    last = ds.sel(spec.points()[3])
    assert not bool(last.complete) and np.isnan(float(last.n_push_total_mean))


def test_analyze_and_plot_a_sweep_directory(swept, tmp_path, capsys):
    spec, out, _ = swept
    assert cli.main(["analyze", str(out), "--bootstrap", "0",
                     "--out", str(tmp_path / "a.nc")]) == 0
    table = capsys.readouterr().out
    assert all(point_name(p) in table for p in spec.points())
    assert cli.main(["plot", str(out), "--out", str(tmp_path / "figs"), "--bootstrap", "0"]) == 0
    written = capsys.readouterr().out.split()
    assert sorted(written) == sorted(str(tmp_path / "figs" / f"sweep_{f}.png") for f in spec.vary)


@pytest.mark.slow
def test_a_worker_killed_mid_point_leaves_the_others_running_and_the_point_resumes(tmp_path):
    """Two points on two worker processes. Once one point has saved a
    checkpoint, its worker is killed (SIGKILL, as a lost machine): the
    other point runs on, Dask runs the lost point again on a worker (its
    nanny restarts the dead one), the point goes on from its checkpoint
    (the report says it resumed), and both points' results are those of
    runs that were never interrupted, bit for bit."""
    import os
    import signal
    import threading
    import time

    spec = from_dict({"name": "kill", "base": "tiny", "realisations": 1, "seed": 2,
                      "vary": {"protocol.alpha_x": [4.0, 6.0]},
                      "set": {"stop.max_bumps": 150, "numerics.chunk_steps": 400}})
    out = tmp_path / "out"
    names = [point_name(p) for p in spec.points()]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c, distributed.Client(c) as client:
        box = {}
        worker = threading.Thread(target=lambda: box.setdefault("report", jaxdig.sweep(
            spec, out, client=client, progress=False, checkpoint_every=0.0)))
        worker.start()
        victim, deadline = None, time.monotonic() + 300
        while victim is None and time.monotonic() < deadline and worker.is_alive():
            for name in names:
                if (out / f"{name}.nc.ckpt").exists() and not (out / f"{name}.nc").exists():
                    for address, keys in client.processing().items():
                        if any(name in str(k) for k in keys):
                            victim = (name, address)
            time.sleep(0.02)
        assert victim is not None, "no point was caught mid-run"
        pid = client.run(os.getpid, workers=[victim[1]])[victim[1]]
        os.kill(pid, signal.SIGKILL)
        worker.join(timeout=600)
        report = box["report"]
    assert report.failed == {} and sorted(report.computed) == sorted(names)
    assert report.resumed == [victim[0]]
    assert not list(out.glob("*.ckpt"))
    for p in spec.points():
        alone = jaxdig.run(spec.scene_at(p), 1, spec.seed, workers=1, progress=False)
        ds = results.load(out / f"{point_name(p)}.nc")
        for name in COMPARED:
            assert np.array_equal(ds[name].values, alone[name].values, equal_nan=True), name
