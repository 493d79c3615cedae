"""Kept configurations (numerics.frames_every) and the files other tools
read: the authors' initial-condition format and extended XYZ (ASE). The
frames' checkpoint round trip drives the internal engine
(``jaxdig._engine``, ``jaxdig._checkpoint_io``) chunk by chunk."""

from __future__ import annotations

import ase.io
import numpy as np
import pytest

import jaxdig
from jaxdig import cli, exchange
from jaxdig._engine.driver import Engine, drive
from jaxdig.errors import ArgumentError, JaxdigError
from jaxdig.scene import SceneError
from jaxdig.status import BumpKind

TINY = jaxdig.preset("tiny")
EVERY = 5
BUMPS = 40
FRAMED = TINY.replace({"numerics.frames_every": EVERY})


@pytest.fixture(scope="module")
def framed():
    return jaxdig.run(FRAMED, 2, seed=3, max_bumps=BUMPS, workers=1, progress=False)


@pytest.fixture(scope="module")
def results_file(framed, tmp_path_factory):
    path = tmp_path_factory.mktemp("exchange") / "framed.nc"
    jaxdig.results.save(framed, path)
    return path


def test_the_field_is_validated_like_the_others():
    with pytest.raises(SceneError, match=r"numerics\.frames_every = -1: out of range, must be >= 0"):
        TINY.replace({"numerics.frames_every": -1})
    with pytest.raises(SceneError, match=r"numerics\.frames_every"):
        TINY.replace({"numerics.frames_every": 2.5})


def test_no_frames_means_no_frame_state_in_the_lanes():
    """Off (the default), the frames take no leaf of the compiled state: the
    program and its checkpoints are those of a scene without the field."""
    import jax

    off = Engine(TINY, [0], seed=3).initial_state()
    on = Engine(FRAMED, [0], seed=3).initial_state()
    assert off.lanes.frames is None and off.frames is None
    assert len(jax.tree_util.tree_leaves(on.lanes)) == len(jax.tree_util.tree_leaves(off.lanes)) + 4


def test_frames_leave_the_run_unchanged(framed):
    plain = jaxdig.run(TINY, 2, seed=3, max_bumps=BUMPS, workers=1, progress=False)
    for name in ("digger_position", "n_push", "bump_kind", "final_positions", "relax_steps"):
        assert np.array_equal(plain[name].values, framed[name].values, equal_nan=True), name


def test_frames_are_every_kth_bump_and_every_ejection(framed):
    kinds = framed.bump_kind.values
    for r in range(framed.sizes["realisation"]):
        n = int(framed.n_bumps[r])
        want = [b for b in range(n) if b % EVERY == 0 or kinds[r, b] == BumpKind.EJECTION]
        got = [int(b) for b in framed.frame_bump.values[r] if b >= 0]
        assert got == want
        assert any(kinds[r, b] == BumpKind.EJECTION for b in got)  # (the tiny scene captures)
        # each frame's digger is the relaxed digger recorded for its bump
        for f, b in enumerate(got):
            np.testing.assert_array_equal(framed.frame_digger_position.values[r, f],
                                          framed.digger_position.values[r, b])
        last = n - 1
        if last in got:
            np.testing.assert_array_equal(framed.frame_positions.values[r, got.index(last)],
                                          framed.final_positions.values[r])


def test_frames_survive_a_checkpoint_and_many_chunks(tmp_path):
    """More frames than a chunk's buffer holds (a full buffer ends the
    chunk), in short chunks: stopped after one chunk, saved, restored and
    driven on, the frames are those of the run that never stopped. (The
    framed scene's program: bumps and chunk budget are traced.)"""
    from jaxdig._engine.program import FRAME_CAPACITY

    scene = FRAMED.replace({"stop.max_bumps": 50, "numerics.chunk_steps": 2000})
    eng = Engine(scene, [0, 1], seed=5)
    whole = eng.record(drive(eng, eng.initial_state()))
    from jaxdig._checkpoint_io import load_checkpoint, save_checkpoint

    first = eng.advance(eng.initial_state())
    path = save_checkpoint(tmp_path / "framed.ckpt", *eng.checkpoint_arrays(first))
    again = eng.record(drive(eng, eng.restore(*load_checkpoint(path))))
    assert np.all(np.sum(whole["frame_bump"] >= 0, axis=1) > FRAME_CAPACITY)
    for name in ("frame_bump", "frame_positions", "frame_digger_position"):
        np.testing.assert_array_equal(again[name], whole[name])
    for r in range(2):
        bumps = whole["frame_bump"][r][whole["frame_bump"][r] >= 0]
        np.testing.assert_array_equal(whole["frame_digger_position"][r, : len(bumps)],
                                      whole["digger_position"][r, bumps])


def test_frames_round_trip_through_netcdf(framed, results_file):
    back = jaxdig.load(results_file)
    for name in ("frame_bump", "frame_positions", "frame_digger_position"):
        np.testing.assert_array_equal(back[name].values, framed[name].values)


def test_configurations_select_by_every_and_keep_the_final_state(framed):
    states = exchange.configurations(framed, 0, every=2 * EVERY)
    kinds = framed.bump_kind.values[0]
    assert all(c.bump % (2 * EVERY) == 0 or c.kind == "ejection" for c in states[:-1])
    assert states[-1].bump == int(framed.n_bumps[0]) - 1
    for c in states:   # the ejected flags are the captures up to that bump
        ids = framed.ejected_grains.values[0, : c.bump + 1][kinds[: c.bump + 1] == BumpKind.EJECTION]
        assert set(np.nonzero(c.ejected)[0]) == set(ids[ids >= 0])
    with pytest.raises(ArgumentError, match=r"every = 7.*multiple.*frames_every = 5"):
        exchange.configurations(framed, 0, every=7)
    with pytest.raises(ArgumentError, match=r"realisation = 9.*0 to 1"):
        exchange.configurations(framed, 9)


# --- the authors' initial-condition format --------------------------------

@pytest.mark.parametrize("unit", ["box", "d_s"])
def test_initial_conditions_round_trip(framed, tmp_path, unit):
    one = framed.sel(realisation=1)
    state = exchange.configuration(framed, 1, "initial")
    path = exchange.write_ic(tmp_path / "ic.dat", state.positions, one.diameters.values,
                             state.digger_position, TINY, unit=unit)
    lines = path.read_text().splitlines()
    n_small = int(np.sum(one.diameters.values == one.diameters.values.min()))
    head = lines[1].split()
    assert (int(head[0]), int(head[1]), int(head[2])) == (n_small, TINY.n_grains - n_small, 1)
    assert len(lines) == 2 + TINY.n_grains + 1
    # coordinates relative to the centre, in the chosen unit
    scale = 1.0 / TINY.container.length if unit == "box" else 1.0
    x, y, vx, vy, rad = (float(v) for v in lines[2].split())
    centre = np.array([TINY.container.length, TINY.container.width]) / 2
    np.testing.assert_allclose([x, y], (state.positions[0] - centre) * scale, rtol=1e-14)
    assert rad == pytest.approx(one.diameters.values[0] / 2 * scale, rel=1e-15)
    assert (vx, vy) == (0.0, 0.0)
    dig = [float(v) for v in lines[-1].split()]
    assert dig[4] == pytest.approx(TINY.digger.diameter / 2 * scale, rel=1e-15)

    pk = jaxdig.read_ic(path, TINY, indices=[1])
    np.testing.assert_allclose(pk.positions[0], state.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pk.diameters[0], one.diameters.values, rtol=1e-14)
    np.testing.assert_allclose(pk.digger_position[0], state.digger_position, rtol=0, atol=1e-12)
    assert pk.phi[0] == pytest.approx(float(one.packing_phi), rel=1e-12)


def test_a_run_from_read_initial_conditions_is_the_original_run(framed, tmp_path):
    """The packing handed out and read back in (in d_s, 17 digits: read back
    to the last bit but for the centring) runs the same realisation."""
    state = exchange.configuration(framed, 0, "initial")
    one = framed.sel(realisation=0)
    path = exchange.write_ic(tmp_path / "ic.dat", state.positions, one.diameters.values,
                             state.digger_position, TINY, unit="d_s")
    pk = jaxdig.read_ic(path, TINY, indices=[0])
    again = jaxdig.run(FRAMED, [0], seed=3, max_bumps=BUMPS, packings=pk, workers=1,
                       progress=False)
    np.testing.assert_allclose(again.digger_position.values[0, :10],
                               one.digger_position.values[:10], rtol=0, atol=1e-9)


def _ic(tmp_path, text):
    path = tmp_path / "bad.dat"
    path.write_text(text)
    return path


def test_bad_initial_condition_files_are_one_line(tmp_path, framed):
    state = exchange.configuration(framed, 0, "final")
    good = exchange.write_ic(tmp_path / "good.dat", state.positions,
                             framed.diameters.values[0], state.digger_position, TINY)
    lines = good.read_text().splitlines()
    with pytest.raises(JaxdigError, match=r"bad\.dat:2: expected 'n_small n_large"):
        jaxdig.read_ic(_ic(tmp_path, "# c\n3 x 1 0.7\n"), TINY)
    with pytest.raises(JaxdigError, match=r"n_diggers = 2"):
        jaxdig.read_ic(_ic(tmp_path, "# c\n1 0 2 0.7\n"), TINY)
    broken = lines[:5] + ["0.1 0.2 zero 0 0.01"] + lines[6:]
    with pytest.raises(JaxdigError, match=r"bad\.dat:6: expected five numbers"):
        jaxdig.read_ic(_ic(tmp_path, "\n".join(broken)), TINY)
    with pytest.raises(JaxdigError, match=r"body lines"):
        jaxdig.read_ic(_ic(tmp_path, "\n".join(lines[:-3])), TINY)
    other = TINY.replace({"grains.size_ratio": 1.4})
    with pytest.raises(JaxdigError, match=r"size_ratio"):
        jaxdig.read_ic(good, other)
    smaller = TINY.replace({"digger.diameter": TINY.digger.diameter * 0.9,
                            "grains.count": TINY.n_grains})
    with pytest.raises(JaxdigError, match=r"digger diameter .* the scene's digger\.diameter"):
        jaxdig.read_ic(good, smaller)
    denser = TINY.replace({"grains.phi": TINY.grains.phi + 0.02})
    with pytest.raises(JaxdigError, match=rf"{TINY.n_grains} grains, the scene 'tiny' has "
                                          rf"{denser.n_grains} \(grains.count\)"):
        jaxdig.read_ic(good, denser)
    with pytest.raises(JaxdigError, match=r"no such initial-condition file"):
        jaxdig.read_ic(tmp_path / "none.dat", TINY)
    # lengths in another unit than the radii's: the grains land outside the box
    moved = lines[:2] + [" ".join([str(float(v) * 3) if k < 2 else v
                                   for k, v in enumerate(line.split())]) for line in lines[2:]]
    with pytest.raises(JaxdigError, match=r"outside the scene's 16 x 12 container"):
        jaxdig.read_ic(_ic(tmp_path, "\n".join(moved)), TINY)
    (tmp_path / "binary.dat").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(JaxdigError, match=r"not a text file"):
        jaxdig.read_ic(tmp_path / "binary.dat", TINY)


def test_export_ic_command(results_file, tmp_path, capsys):
    out = tmp_path / "state.dat"
    assert cli.main(["export-ic", str(results_file), str(out), "--realisation", "1",
                     "--bump", str(EVERY)]) == 0
    ds = jaxdig.load(results_file)
    want = exchange.configuration(ds, 1, EVERY)
    pk = jaxdig.read_ic(out, TINY)
    np.testing.assert_allclose(pk.positions[0], want.positions, rtol=0, atol=1e-12)
    assert "after bump 5" in out.read_text().splitlines()[0]
    capsys.readouterr()
    assert cli.main(["export-ic", str(results_file), str(results_file), "--force"]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert cli.main(["export-ic", str(results_file), str(out), "--bump", "3"]) == 2
    assert "exists" in capsys.readouterr().err
    assert cli.main(["export-ic", str(results_file), str(out), "--bump", "3", "--force"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bump = 3: the results hold no state after it" in err


# --- extended XYZ -----------------------------------------------------------

def test_extended_xyz_reads_back_in_ase(results_file, tmp_path, capsys):
    out = tmp_path / "track.xyz"
    assert cli.main(["export-xyz", str(results_file), str(out), "--realisation", "1",
                     "--every", str(2 * EVERY)]) == 0
    ds = jaxdig.load(results_file)
    states = exchange.configurations(ds, 1, 2 * EVERY)
    frames = ase.io.read(out, index=":", format="extxyz")
    assert len(frames) == len(states)
    diam = ds.diameters.values[1]
    for atoms, c in zip(frames, states):
        assert atoms.info["bump"] == c.bump and atoms.info["kind"] == c.kind
        np.testing.assert_allclose(atoms.positions[:-1, :2], c.positions, rtol=0, atol=1e-9)
        np.testing.assert_allclose(atoms.positions[-1, :2], c.digger_position, rtol=0, atol=1e-9)
        assert atoms.get_chemical_symbols()[-1] == "X"
        np.testing.assert_allclose(atoms.arrays["diameter"][:-1], diam, atol=1e-6)
        np.testing.assert_array_equal(atoms.arrays["ejected"][:-1], c.ejected.astype(int))
        np.testing.assert_allclose(np.diag(atoms.cell.array)[:2],
                                   [TINY.container.length, TINY.container.width])
    assert frames[-1].arrays["ejected"].sum() > 0
    capsys.readouterr()
    assert cli.main(["export-xyz", str(results_file), str(out), "--every", "3", "--force"]) == 2
    assert "every = 3" in capsys.readouterr().err


def test_results_without_frames_export_the_first_and_last_state(tmp_path):
    ds = jaxdig.run(TINY, 1, seed=3, max_bumps=4, workers=1, progress=False)
    states = exchange.configurations(ds, 0)
    assert [c.bump for c in states] == [-1, 3]   # the packing, and after bumps 0-3
    path = jaxdig.write_xyz(ds, tmp_path / "two.xyz")
    assert len(ase.io.read(path, index=":", format="extxyz")) == 2
    with pytest.raises(ArgumentError, match="kept no frames"):
        exchange.configurations(ds, 0, every=2)


@pytest.mark.slow   # (compiles the batched program, ~20 s)
def test_the_batched_loop_keeps_the_same_frames(framed):
    vm = jaxdig.run(FRAMED, 2, seed=3, max_bumps=BUMPS, workers=1, strategy="vmap",
                    progress=False)
    np.testing.assert_array_equal(vm.frame_bump.values, framed.frame_bump.values)
    np.testing.assert_allclose(vm.frame_positions.values, framed.frame_positions.values,
                               rtol=0, atol=1e-8)


def test_a_realisation_still_running_has_no_final_state(framed):
    """In the results so far (``jaxdig peek``) a running realisation's final
    positions belong to a bump still relaxing: no state is made of them."""
    from jaxdig.status import Status

    peeked = framed.copy(deep=True)
    peeked["status"].values[0] = Status.RUNNING
    states = exchange.configurations(peeked, 0)
    assert [c.bump for c in states] == [int(b) for b in framed.frame_bump.values[0] if b >= 0]
    with pytest.raises(ArgumentError, match=r"still running"):
        exchange.configuration(peeked, 0, "final")


def test_periodic_frames_are_written_wrapped(framed, tmp_path):
    import json

    periodic = framed.copy(deep=True)
    scene = FRAMED.replace({"container.boundary": "periodic"})
    periodic.attrs["scene_json"] = json.dumps(scene.to_dict())
    periodic["frame_positions"].values[0, 0, 0, 0] += TINY.container.length   # unwrapped in x
    periodic["frame_digger_position"].values[0, 0, 0] += 2 * TINY.container.length
    path = jaxdig.write_xyz(periodic, tmp_path / "p.xyz", realisation=0)
    first = ase.io.read(path, index=0, format="extxyz")
    assert first.pbc[0] and first.pbc[1] and not first.pbc[2]
    np.testing.assert_allclose(first.positions[0, :2], framed.frame_positions.values[0, 0, 0],
                               atol=1e-9)
    np.testing.assert_allclose(first.positions[-1, :2], framed.frame_digger_position.values[0, 0],
                               atol=1e-9)
    unwrapped = first.info["digger_unwrapped"]
    unwrapped = (np.array(unwrapped.split(), float) if isinstance(unwrapped, str)
                 else np.asarray(unwrapped, float))
    np.testing.assert_allclose(unwrapped, periodic.frame_digger_position.values[0, 0], atol=1e-9)
