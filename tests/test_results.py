"""Results: dataset schema, netCDF round trip, atomic writes, one-line errors,
and checkpoints. Everything runs on a synthetic record; nothing is simulated.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from jaxdig import results
from jaxdig.errors import JaxdigError
from jaxdig.scene import Scene, preset
from jaxdig.status import STOP_REASONS, Status

R, B, N, M = 3, 6, 7, 2
N_BUMPS = np.array([6, 4, 1])


def make_record(seed: int = 0) -> dict[str, np.ndarray]:
    """A record shaped like the engine's: 3 realisations with 6, 4 and 1 bumps."""
    rng = np.random.default_rng(seed)
    rec: dict[str, np.ndarray] = {
        "realisation": np.arange(R) + 10,
        "status": np.array([Status.MAX_EJECTIONS, Status.MAX_TRAVEL, Status.STEP_LIMIT]),
        "n_bumps": N_BUMPS.copy(),
        "digger_position": np.full((R, B, 2), np.nan),
        "bump_kind": np.full((R, B), -1, np.int8),
        "n_ejected": np.full((R, B), -1),
        "ejected_grains": np.full((R, B, M), -1),
        "n_push": np.full((R, B), -1),
        "relax_steps": np.full((R, B), -1),
        "pe": np.full((R, B), np.nan),
        "ke": np.full((R, B), np.nan),
        "resistance_force": np.full((R, B, 2), np.nan),
        "resistance_abs": np.full((R, B, 2), np.nan),
        "push_displacement": np.full((R, B, 2), np.nan),
        "relax_status": np.full((R, B), -1),
        "initial_positions": rng.uniform(0, 16, (R, N, 2)),
        "initial_digger_position": np.tile([5.6, 6.0], (R, 1)),
        "diameters": np.tile(np.where(np.arange(N) % 2, 1.6667, 1.0), (R, 1)),
        "final_positions": rng.uniform(0, 16, (R, N, 2)),
        "final_digger_position": rng.uniform(5, 8, (R, 2)),
        "eject_count": np.zeros((R, N), np.int64),
        "n_push_total": np.zeros(R, np.int64),
        "n_eject_total": np.zeros(R, np.int64),
        "travel": rng.uniform(0, 6, R),
        "total_steps": rng.integers(0, 10**6, R),
        "packing_phi": np.full(R, 0.70),
        "packing_max_overlap": np.full(R, 1e-9),
        "wall_time": np.float64(12.5),
    }
    for r, nb in enumerate(N_BUMPS):
        kinds = np.where(np.arange(nb) % 3 == 2, results.BUMP_EJECTION, results.BUMP_PUSH)
        kinds[0] = results.BUMP_INITIAL
        rec["bump_kind"][r, :nb] = kinds
        pushes = kinds == results.BUMP_PUSH
        rec["n_push"][r, :nb] = np.cumsum(pushes)
        rec["n_ejected"][r, :nb] = np.where(kinds == results.BUMP_EJECTION, 1, 0)
        for b in np.flatnonzero(kinds == results.BUMP_EJECTION):
            rec["ejected_grains"][r, b, 0] = (r + b) % N
            rec["eject_count"][r, (r + b) % N] += 1
        rec["digger_position"][r, :nb] = 5.6 + rng.uniform(0, 0.1, (nb, 2))
        rec["relax_steps"][r, :nb] = rng.integers(10, 1000, nb)
        rec["pe"][r, :nb] = rng.uniform(0, 1e-12, nb)
        rec["ke"][r, :nb] = rng.uniform(0, 1e-12, nb)
        rec["resistance_force"][r, :nb][pushes] = rng.normal(size=(pushes.sum(), 2))
        rec["resistance_abs"][r, :nb][pushes] = rng.uniform(0, 3, (pushes.sum(), 2))
        rec["push_displacement"][r, :nb] = 0.0
        rec["push_displacement"][r, :nb][pushes] = rng.normal(size=(pushes.sum(), 2))
        rec["relax_status"][r, :nb] = 0
        rec["n_push_total"][r] = pushes.sum()
        rec["n_eject_total"][r] = rec["n_ejected"][r, :nb].sum()
    rec["relax_status"][2, 0] = Status.STEP_LIMIT
    return rec


@pytest.fixture
def scene() -> Scene:
    return preset("tiny")


@pytest.fixture
def ds(scene) -> xr.Dataset:
    return results.to_dataset(make_record(), scene, seed=7, extra_attrs={"strategy": "vmap"})


def _one_line(exc: pytest.ExceptionInfo, *needles: str) -> None:
    text = str(exc.value)
    assert "\n" not in text
    for needle in needles:
        assert needle in text, text


# --------------------------------------------------------------------------
# schema
# --------------------------------------------------------------------------

def test_dims_and_coords(ds):
    assert dict(ds.sizes) == {"realisation": R, "bump": B, "grain": N, "slot": M,
                              "xy": 2}
    np.testing.assert_array_equal(ds.realisation, [10, 11, 12])
    np.testing.assert_array_equal(ds.bump, np.arange(B))
    assert list(ds.xy.values) == ["x", "y"]
    for name in ds.coords:
        assert ds[name].attrs["long_name"], name


def test_variable_names_dims_and_dtypes(ds):
    assert set(ds.data_vars) == set(results.VARIABLES) | {"stop_reason"}
    for name, (dims, dtype, *_rest) in results.VARIABLES.items():
        assert ds[name].dims == dims, name
        assert ds[name].dtype == np.dtype(dtype), name
    assert ds.digger_position.dims == ("realisation", "bump", "xy")
    assert ds.push_displacement.dims == ("realisation", "bump", "xy")
    assert ds.ejected_grains.dims == ("realisation", "bump", "slot")
    assert ds.wall_time.dims == () and float(ds.wall_time) == 12.5


def test_every_variable_has_units_and_long_name(ds):
    for name, var in ds.data_vars.items():
        assert isinstance(var.attrs.get("units"), str) and var.attrs["units"], name
        assert isinstance(var.attrs.get("long_name"), str) and var.attrs["long_name"], name
    units = {name: ds[name].attrs["units"] for name in ds.data_vars}
    assert units["digger_position"] == "d_s"
    assert units["resistance_force"] == "eps/d_s"
    assert units["pe"] == "eps"
    assert units["relax_steps"] == "steps"
    assert units["wall_time"] == "s"
    assert units["packing_phi"] == "1"


def test_flags_and_fill_values(ds):
    kind = ds.bump_kind.attrs
    assert kind["_FillValue"] == -1 and kind["_FillValue"].dtype == np.int8
    np.testing.assert_array_equal(kind["flag_values"], [0, 1, 2])
    assert kind["flag_meanings"].split() == ["push", "ejection", "initial_relaxation"]
    status = ds.status.attrs
    assert "_FillValue" not in status
    meanings = dict(zip(status["flag_values"].tolist(), status["flag_meanings"].split()))
    assert meanings == STOP_REASONS
    assert ds.relax_status.attrs["_FillValue"] == -1
    assert ds.relax_status.attrs["flag_meanings"].split()[0] == "ok"
    assert np.isnan(ds.pe.attrs["_FillValue"])
    assert "_FillValue" not in ds.initial_positions.attrs
    assert list(ds.stop_reason.values) == ["max_ejections", "max_travel", "step_limit"]


def test_padding(ds):
    valid = results.valid_bumps(ds)
    assert valid.dims == ("realisation", "bump")
    np.testing.assert_array_equal(valid.sum("bump"), N_BUMPS)
    pad = ~valid
    assert (ds.bump_kind.where(pad) == -1).sum() == pad.sum()
    assert np.all(ds.n_push.values[pad.values] == -1)
    assert np.all(ds.ejected_grains.values[pad.values] == -1)
    assert np.all(np.isnan(ds.digger_position.values[pad.values]))
    assert np.all(np.isnan(ds.push_displacement.values[pad.values]))
    assert np.all(np.isfinite(ds.digger_position.values[valid.values]))
    assert (ds.bump_kind.isel(bump=0) == results.BUMP_INITIAL).all()
    assert "padded" in ds.attrs["padding"]


def test_global_attrs(ds, scene):
    a = ds.attrs
    assert a["Conventions"] == "CF-1.10"
    assert a["jaxdig_kind"] == "results"
    assert a["jaxdig_format"] == results.FORMAT_VERSION
    assert a["seed"] == 7
    assert a["strategy"] == "vmap"
    assert "tiny" in a["title"]
    assert dt.datetime.fromisoformat(a["created"]).tzinfo is not None
    for key in ("jaxdig_version", "jax_version", "jax_md_version", "numpy_version",
                "xarray_version", "netcdf4_version"):
        assert isinstance(a[key], str) and a[key], key
    assert json.loads(a["scene_json"]) == scene.to_dict()
    assert a["scene.name"] == "tiny"
    assert a["scene.relax.dt"] == scene.relax.dt
    assert a["scene.contact.digger_damping"] == 0
    assert not isinstance(a["scene.contact.digger_damping"], bool)
    np.testing.assert_array_equal(a["scene.digger.start"], [5.6, 6.0])
    for key, value in a.items():
        assert not isinstance(value, (bool, np.bool_, dict, type(None))), key


def test_default_start_and_bools_become_netcdf_types():
    scene = Scene().replace({"contact.digger_damping": True})
    ds = results.to_dataset(make_record(), scene, seed=0)
    assert ds.attrs["scene.digger.start"] == "[]"
    assert ds.attrs["scene.contact.digger_damping"] == 1


def test_record_validation(scene):
    rec = make_record()
    del rec["travel"]
    with pytest.raises(ValueError, match="missing travel"):
        results.to_dataset(rec, scene, seed=0)
    rec = make_record()
    rec["surprise"] = np.zeros(R)
    with pytest.raises(ValueError, match="unknown entries surprise"):
        results.to_dataset(rec, scene, seed=0)
    rec = make_record()
    rec["pe"] = rec["pe"][:, :-1]
    with pytest.raises(ValueError, match="'pe'"):
        results.to_dataset(rec, scene, seed=0)
    rec = make_record()
    rec["n_push"] = rec["n_push"] + 0.5
    with pytest.raises(ValueError, match="non-integer"):
        results.to_dataset(rec, scene, seed=0)
    with pytest.raises(ValueError, match="reserved"):
        results.to_dataset(make_record(), scene, seed=0, extra_attrs={"jaxdig_kind": "x"})


def test_results_does_not_import_jax():
    code = "import sys, jaxdig.results; assert 'jax' not in sys.modules, 'jax imported'"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# --------------------------------------------------------------------------
# netCDF round trip
# --------------------------------------------------------------------------

def test_round_trip_identical(ds, tmp_path):
    path = results.save(ds, tmp_path / "run.nc")
    back = results.load(path)
    xr.testing.assert_identical(back, ds)
    for name in ds.variables:
        assert back[name].dtype == ds[name].dtype, name
    assert back.attrs["scene_json"] == ds.attrs["scene_json"]
    # a loaded dataset, and a slice of it, save again unchanged
    results.save(back, tmp_path / "again.nc")
    xr.testing.assert_identical(results.load(tmp_path / "again.nc"), ds)
    part = back.isel(realisation=[1], bump=slice(0, 2))
    results.save(part, tmp_path / "part.nc")
    xr.testing.assert_identical(results.load(tmp_path / "part.nc"), part)


def test_threads_saving_and_loading_at_once_get_their_own_data(ds, tmp_path):
    """HDF5 is not safe for threads: without jaxdig's netCDF lock, threads
    of one process saving and loading results at once (a sweep's points run
    from a thread pool) crash the interpreter, as this test did."""
    from concurrent.futures import ThreadPoolExecutor

    def work(i):
        out = []
        for k in range(12):
            part = ds.isel(realisation=[(i + k) % ds.sizes["realisation"]])
            path = results.save(part, tmp_path / f"{i}_{k}.nc")
            out.append(bool(results.load(path).identical(part)))
        return all(out)

    with ThreadPoolExecutor(8) as pool:
        assert all(pool.map(work, range(8)))


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs /proc/self/fd")
def test_load_closes_the_file(ds, tmp_path):
    path = results.save(ds, tmp_path / "run.nc")
    back = results.load(path)
    open_files = {os.path.realpath(f"/proc/self/fd/{fd}") for fd in os.listdir("/proc/self/fd")}
    assert str(path.resolve()) not in open_files
    assert float(back.travel.sum()) == pytest.approx(float(ds.travel.sum()))  # data in memory


def test_bool_and_string_variables(ds, tmp_path):
    extra = ds.assign(
        converged=(("realisation",), np.array([True, False, True]), {"units": "1"}),
        note=(("realisation",), np.array(["a", "bc", "def"], dtype=object), {"units": "1"}),
    )
    extra.attrs["flag"] = True
    extra.attrs["maybe"] = None
    back = results.load(results.save(extra, tmp_path / "extra.nc"))
    assert back.converged.dtype == bool
    np.testing.assert_array_equal(back.converged, [True, False, True])
    assert list(back.note.values) == ["a", "bc", "def"]
    assert back.attrs["flag"] == 1 and back.attrs["maybe"] == "null"


def test_object_variable_that_is_not_strings_is_refused(ds, tmp_path):
    bad = ds.assign(junk=(("realisation",), np.array([1, "a", None], dtype=object)))
    with pytest.raises(JaxdigError) as exc:
        results.save(bad, tmp_path / "bad.nc")
    _one_line(exc, "bad.nc", "junk")
    assert list(tmp_path.iterdir()) == []


def test_failed_save_leaves_old_file_untouched(ds, tmp_path, monkeypatch):
    path = tmp_path / "run.nc"
    results.save(ds, path)
    before = path.read_bytes()

    def broken(self, target, *args, **kwargs):
        with open(target, "wb") as f:
            f.write(b"half a file")
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        results.save(ds, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.nc"]


def test_os_error_while_writing_is_one_line(ds, tmp_path, monkeypatch):
    def full(self, target, *args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", full)
    with pytest.raises(JaxdigError) as exc:
        results.save(ds, tmp_path / "run.nc")
    _one_line(exc, "run.nc", "No space left")
    assert list(tmp_path.iterdir()) == []


def test_unwritable_directory(ds, tmp_path):
    missing = tmp_path / "nowhere" / "run.nc"
    with pytest.raises(JaxdigError) as exc:
        results.save(ds, missing)
    _one_line(exc, str(missing), "not writable")
    a_file = tmp_path / "plain"
    a_file.write_text("x")
    with pytest.raises(JaxdigError) as exc:
        results.save(ds, a_file / "run.nc")
    _one_line(exc, str(a_file / "run.nc"))


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root may write to a read-only directory")
def test_read_only_directory(ds, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(JaxdigError) as exc:
            results.save(ds, locked / "run.nc")
        _one_line(exc, str(locked / "run.nc"), "not writable")
    finally:
        locked.chmod(0o700)


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(JaxdigError) as exc:
        results.load(tmp_path / "absent.nc")
    _one_line(exc, "absent.nc", "no such")

    text = tmp_path / "notes.nc"
    text.write_text("not netCDF at all\n")
    with pytest.raises(JaxdigError) as exc:
        results.load(text)
    _one_line(exc, "notes.nc", "not a readable netCDF")

    foreign = tmp_path / "foreign.nc"
    xr.Dataset({"t": (("x",), np.arange(3.0))}, attrs={"title": "someone else"}).to_netcdf(
        foreign, engine="netcdf4")
    with pytest.raises(JaxdigError) as exc:
        results.load(foreign)
    _one_line(exc, "foreign.nc", "not a jaxdig results file")

    with pytest.raises(JaxdigError) as exc:
        results.load(tmp_path)
    _one_line(exc, str(tmp_path), "directory")


def test_newer_format_is_refused(ds, tmp_path):
    newer = ds.copy()
    newer.attrs["jaxdig_format"] = results.FORMAT_VERSION + 1
    newer.to_netcdf(tmp_path / "newer.nc", engine="netcdf4")
    with pytest.raises(JaxdigError) as exc:
        results.load(tmp_path / "newer.nc")
    _one_line(exc, "newer.nc", "format")


# --------------------------------------------------------------------------
# scene
# --------------------------------------------------------------------------

@pytest.mark.parametrize("scene", [
    preset("tiny"),
    preset("paper-0.686"),
    Scene().replace({"contact.digger_damping": True, "digger.heading": 12.5}),
])
def test_scene_of_round_trip(scene, tmp_path):
    ds = results.to_dataset(make_record(), scene, seed=1)
    assert results.scene_of(ds) == scene
    back = results.load(results.save(ds, tmp_path / "run.nc"))
    assert results.scene_of(back) == scene


def test_scene_of_without_scene(ds):
    bare = ds.copy()
    del bare.attrs["scene_json"]
    with pytest.raises(JaxdigError, match="scene_json"):
        results.scene_of(bare)
    bare.attrs["scene_json"] = "{not json"
    with pytest.raises(JaxdigError, match="scene_json"):
        results.scene_of(bare)


# --------------------------------------------------------------------------
# checkpoints
# --------------------------------------------------------------------------

def _state():
    rng = np.random.default_rng(3)
    arrays = {
        "positions": rng.normal(size=(3, 7, 2)),
        "keys": rng.integers(0, 2**32, (3, 2), dtype=np.uint32),
        "status": np.array([0, 10, 21], np.int32),
        "done": np.array([False, True, True]),
        "bump": np.int64(41),
        "empty": np.zeros((3, 0)),
        "label": np.array("walls"),
    }
    meta = {"scene": preset("tiny").to_dict(), "seed": 7, "bumps_done": [41, 12, 3],
            "note": None, "progress": 0.25}
    return arrays, meta


def test_checkpoint_round_trip(tmp_path):
    arrays, meta = _state()
    path = tmp_path / "run.ckpt"
    assert results.save_checkpoint(path, arrays, meta) == path
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.ckpt"]  # no .npz added, no tmp
    got, got_meta = results.load_checkpoint(path)
    assert got_meta == meta
    assert set(got) == set(arrays)
    for name, value in arrays.items():
        assert got[name].dtype == np.asarray(value).dtype, name
        np.testing.assert_array_equal(got[name], value)
    # a second save replaces the first
    arrays["bump"] = np.int64(42)
    results.save_checkpoint(path, arrays, {**meta, "progress": 0.5})
    got, got_meta = results.load_checkpoint(path)
    assert int(got["bump"]) == 42 and got_meta["progress"] == 0.5


def test_checkpoint_refuses_pickles_and_bad_names(tmp_path):
    with pytest.raises(ValueError, match="object"):
        results.save_checkpoint(tmp_path / "c", {"x": np.array([1, None], dtype=object)}, {})
    with pytest.raises(ValueError, match="name"):
        results.save_checkpoint(tmp_path / "c", {"__meta": np.zeros(1)}, {})
    with pytest.raises(ValueError, match="JSON"):
        results.save_checkpoint(tmp_path / "c", {}, {"x": object()})
    assert list(tmp_path.iterdir()) == []


def test_failed_checkpoint_leaves_old_one(tmp_path, monkeypatch):
    arrays, meta = _state()
    path = tmp_path / "run.ckpt"
    results.save_checkpoint(path, arrays, meta)
    before = path.read_bytes()

    def broken(file, **kwargs):
        file.write(b"PK\x03\x04 partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(results.np, "savez", broken)
    with pytest.raises(JaxdigError) as exc:
        results.save_checkpoint(path, arrays, meta)
    _one_line(exc, "run.ckpt", "No space left")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.ckpt"]


def test_checkpoint_unwritable_directory(tmp_path):
    with pytest.raises(JaxdigError) as exc:
        results.save_checkpoint(tmp_path / "nowhere" / "run.ckpt", {}, {})
    _one_line(exc, "run.ckpt", "not writable")


def _corruptions(good: bytes):
    flipped = bytearray(good)
    for i in range(200, 260):
        flipped[i] ^= 0xFF
    return {
        "truncated": good[: len(good) // 2],
        "truncated-tail": good[:-10],
        "flipped": bytes(flipped),
        "empty": b"",
        "text": b"hello, not a checkpoint\n",
    }


@pytest.mark.parametrize("kind", ["truncated", "truncated-tail", "flipped", "empty", "text"])
def test_corrupt_checkpoint_is_one_line(tmp_path, kind):
    arrays, meta = _state()
    good = results.save_checkpoint(tmp_path / "good.ckpt", arrays, meta).read_bytes()
    path = tmp_path / f"{kind}.ckpt"
    path.write_bytes(_corruptions(good)[kind])
    with pytest.raises(JaxdigError) as exc:
        results.load_checkpoint(path)
    _one_line(exc, f"{kind}.ckpt")


def test_foreign_checkpoints(tmp_path):
    with pytest.raises(JaxdigError) as exc:
        results.load_checkpoint(tmp_path / "absent.ckpt")
    _one_line(exc, "absent.ckpt", "no such")

    np.save(tmp_path / "single.npy", np.zeros(3))
    with pytest.raises(JaxdigError) as exc:
        results.load_checkpoint(tmp_path / "single.npy")
    _one_line(exc, "single.npy", "not a jaxdig checkpoint")

    np.savez(tmp_path / "plain.npz", x=np.zeros(3))
    with pytest.raises(JaxdigError) as exc:
        results.load_checkpoint(tmp_path / "plain.npz")
    _one_line(exc, "plain.npz", "not a jaxdig checkpoint")

    np.savez(tmp_path / "pickled.npz", x=np.array([None], dtype=object))
    with pytest.raises(JaxdigError) as exc:
        results.load_checkpoint(tmp_path / "pickled.npz")
    _one_line(exc, "pickled.npz")


def test_the_submodules_are_reachable_from_a_bare_import_jaxdig():
    """The README's ``jaxdig.results.save(ds, path)`` works after a bare
    ``import jaxdig`` (a fresh interpreter, so no other import has loaded the
    submodule first), and an unknown attribute still raises AttributeError."""
    code = ("import jaxdig, sys\n"
            "assert 'jaxdig.results' not in sys.modules\n"
            "assert callable(jaxdig.results.save) and callable(jaxdig.analysis.analyze)\n"
            "assert 'results' in dir(jaxdig)\n"
            "try:\n    jaxdig.nosuch\nexcept AttributeError as e:\n    print('AE', e)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "AE module 'jaxdig' has no attribute 'nosuch'" in p.stdout
