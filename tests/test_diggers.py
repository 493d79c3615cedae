"""Several diggers (``digger.others``, docs/model.md §5.4).

What is asserted: the field is validated data (one-line errors naming it,
TOML, ``show-scene``), and a one-digger scene compiles nothing of it; the
digger-digger contact is the elastic law of two disks of diameter D_d,
equal and opposite; on runs: a digger far from the other behaves as it
does alone (the same captures and pushes, the same track to the
relaxation's precision), two diggers pushed into each other are held
apart, each digger stops on its own limits and the run once all have (or
at ``max_bumps``); batches, checkpoints and worker processes give the same
realisations as for one digger; ``plot`` draws one track per digger and
``export-xyz`` writes every digger.
"""

from __future__ import annotations

import numpy as np
import pytest

import jaxdig
from jaxdig import _backend  # noqa: F401  (x64 before JAX starts)
import jax.numpy as jnp

from jaxdig import results
from jaxdig._engine.driver import Engine
from jaxdig._engine.program import make_program
from jaxdig._params import params_from_scene, static_part
from jaxdig.api import run
from jaxdig.packing import Packings, make_packings
from jaxdig.physics.compose import make_model
from jaxdig.physics.neighbors import all_pairs
from jaxdig.physics.terms import Bodies
from jaxdig.scene import Scene, SceneError, load_scene, preset
from jaxdig.status import BumpKind, Status

from _compare import assert_same_datasets, one_line  # (tests/_compare.py)

TINY = preset("tiny")
#: the tiny scene in a box twice as long, its digger on the left
LONG = TINY.replace({"container.length": 32.0})
#: a second digger on the right, heading -x, each with its own grains
TWO = LONG.replace({"digger.others": [[26.0, 6.0, 180.0]]})
BUMPS = 30


# --------------------------------------------------------------------------
# the field
# --------------------------------------------------------------------------

def test_one_digger_by_default_and_the_presets():
    assert Scene().digger.others == () and Scene().n_diggers == 1
    assert TINY.effects().diggers == 1 and TWO.effects().diggers == 2
    assert TWO.digger_starts == ((5.6, 6.0), (26.0, 6.0))
    assert TWO.digger_headings == (0.0, 180.0)
    pair = preset("two-diggers")
    assert pair.n_diggers == 2 and set(pair.digger_headings) == {0.0}
    (x0, y0), (x1, y1) = pair.digger_starts
    assert x0 == x1 and abs(y1 - y0) > pair.digger.diameter       # side by side
    chain = preset("digger-chain")
    assert chain.n_diggers == 3 and set(chain.digger_headings) == {0.0}
    xs = [x for x, _ in chain.digger_starts]
    ys = {y for _, y in chain.digger_starts}
    assert len(ys) == 1 and xs == sorted(xs, reverse=True)        # in file, the lead first
    # phi leaves every digger's area out
    assert chain.free_area == pytest.approx(55 * 25 - 3 * np.pi * chain.digger.diameter ** 2 / 4)


@pytest.mark.parametrize("others, words", [
    (5, "must be a list of [x, y, heading]"),
    ([[20.0, 6.0]], "must be [x, y, heading]"),
    ([[20.0, 6.0, "x"]], "must be a number"),
    ([[20.0, 6.0, 400.0]], ">= -360 and <= 360"),
    ([[20.0, 6.0, 0.0]] * 16, "at most 15"),
    ([[40.0, 6.0, 0.0]], "inside the container"),
    ([[8.0, 6.0, 0.0]], "must be >= digger.diameter (6) apart"),
])
def test_a_bad_value_is_one_line_naming_the_field_and_its_range(others, words):
    with pytest.raises(SceneError) as info:
        LONG.replace({"digger.others": others})
    assert words in one_line(info.value, "digger.others")


@pytest.mark.parametrize("change, words", [
    ({"protocol.kind": "automated"}, "automated"),
    ({"protocol.capture_check": "pushed"}, "capture_check"),
    ({"relax.coast": True}, "relax.coast"),
    ({"relax.stop_rule": "authors"}, "stop_rule"),
])
def test_what_several_diggers_do_not_run_is_refused(change, words):
    with pytest.raises(SceneError) as info:
        TWO.replace(change)
    assert words in one_line(info.value, "digger.others")


def test_toml_round_trip_show_scene_and_old_files(tmp_path, capsys):
    path = tmp_path / "two.toml"
    text = TWO.to_toml()
    assert "others = [[26.0, 6.0, 180.0]]" in text and "more diggers (§5.4) [d_s, d_s, deg]" in text
    assert "others = []" in TINY.to_toml()
    path.write_text(text)
    assert load_scene(path) == TWO
    assert Scene.from_toml(TINY.to_toml()) == TINY
    old = TINY.to_dict()
    del old["digger"]["others"]               # a saved run from before the field
    assert TINY.matches(old) and not TWO.matches(old)
    assert jaxdig.cli.main(["show-scene", "digger-chain"]) == 0
    out = capsys.readouterr().out
    assert "others = [[24.0, 12.5, 0.0], [10.0, 12.5, 0.0]]" in out and "§5.4" in out


def test_one_digger_compiles_nothing_of_it():
    """A one-digger scene has no digger-digger term, [2] digger arrays in
    its parameters and no per-digger stop codes in its lanes; several
    diggers have all three, and their headings are traced (one program
    whatever they are)."""
    assert "digger_pairs" not in make_model(TINY).term_names
    assert "digger_pairs" in make_model(TWO).term_names
    assert params_from_scene(TINY).heading.shape == (2,)
    assert params_from_scene(TWO).heading.shape == (2, 2)
    lane = Engine(TINY, [0]).initial_state().lanes
    assert lane.digger_status is None and lane.dyn.dpos.shape == (1, 2)
    turned = TWO.replace({"digger.others": [[26.0, 6.0, 150.0]]})
    assert static_part(turned) == static_part(TWO)
    assert make_program(turned) is make_program(TWO)
    assert make_program(TWO) is not make_program(LONG)


# --------------------------------------------------------------------------
# the digger-digger contact
# --------------------------------------------------------------------------

def test_two_overlapping_diggers_push_apart_with_the_elastic_law():
    """Two diggers of diameter D overlapping by delta, no grain near: each
    feels eps delta / D^2 along the line of centres, equal and opposite,
    and the energy is eps/2 (delta / D)^2 (docs/model.md §3, §5.4)."""
    scene = TWO.replace({"contact.mu": 0.0})
    model = make_model(scene)
    p = params_from_scene(scene)
    d = scene.digger.diameter
    delta = 0.3
    centres = jnp.array([[12.0, 4.0], [12.0 + (d - delta) * 0.8, 4.0 + (d - delta) * 0.6]])
    pos = jnp.array([[1.0, 1.0], [30.0, 11.0]])
    b = Bodies(pos, jnp.zeros_like(pos), jnp.ones(2), centres, jnp.zeros_like(centres))
    f = model.forces(b, all_pairs(model, 2), p)
    normal = np.array([-0.8, -0.6])
    np.testing.assert_allclose(f.digger_force[0], delta / d ** 2 * normal, rtol=1e-12)
    np.testing.assert_allclose(f.digger_force[1], -f.digger_force[0], rtol=1e-14)
    assert float(f.energy) == pytest.approx(0.5 * (delta / d) ** 2, rel=1e-12)
    apart = b._replace(dpos=centres.at[1].add(jnp.array([0.4, 0.3])))
    assert float(jnp.max(jnp.abs(model.forces(apart, all_pairs(model, 2), p).digger_force))) == 0


def test_two_diggers_pushed_into_each_other_are_held_apart():
    """Facing each other with a gap of 0.2 d_s, both pushed towards each
    other at every bump: their pushes add up to far more than the gap, but
    the relaxed centres never come closer than D_d less a small fraction of
    a grain (the elastic law holds them apart)."""
    scene = TINY.replace({"container.length": 24.0, "digger.start": [8.0, 6.0],
                          "digger.others": [[14.2, 6.0, 180.0]], "protocol.alpha_y": 0.0,
                          "stop.max_bumps": 12})
    ds = run(scene, 1, seed=0, workers=1, strategy="map")
    n = int(ds.n_bumps[0])
    pos = ds.digger_position.values[0, :n]
    gap = np.hypot(*(pos[:, 1] - pos[:, 0]).T)
    pushed = ds.push_displacement.values[0, :n, :, 0].sum()
    assert pushed > 3 * 0.2
    d = scene.digger.diameter
    assert gap.min() > d - 0.05, gap.min()


# --------------------------------------------------------------------------
# runs
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def far_runs():
    """The left digger with its grains alone, and with a second digger on
    the right, far beyond those grains: the same packing (no grain near the
    second digger), damped Verlet to tolerances of 1e-12, to max_bumps."""
    base = LONG.replace({"relax.tol_pe": 1e-12, "relax.tol_ke": 1e-12,
                         "relax.max_steps": 10 ** 6, "stop.max_ejections": 1000,
                         "stop.max_travel": 100.0, "stop.max_bumps": BUMPS,
                         "grains.count": TINY.n_grains})
    two = base.replace({"digger.others": [[26.0, 6.0, 0.0]]})
    pk = make_packings(TINY, indices=[0], seed=0)
    alone = run(base, [0], seed=0, workers=1, strategy="map",
                packings=Packings.from_arrays(pk.positions, pk.diameters, pk.digger_position,
                                              base))
    both = run(two, [0], seed=0, workers=1, strategy="map",
               packings=Packings.from_arrays(
                   pk.positions, pk.diameters,
                   np.stack([pk.digger_position, np.full_like(pk.digger_position, 0)
                             + np.array([26.0, 6.0])], axis=1), two))
    return alone, both


def test_a_digger_far_from_the_other_behaves_as_alone(far_runs):
    """The same pushes and captures, bump by bump, and the same track to
    the precision the stopping rule resolves: its means run over one body
    more (the far digger, whose own pushes also ring down), so each
    relaxation stops a few steps apart, where the bodies creep at speeds
    below sqrt(tolerance) (measured: at most 2.3e-5 d_s apart over 30
    bumps, not growing)."""
    alone, both = far_runs
    n = int(alone.n_bumps[0])
    assert int(both.n_bumps[0]) == n == BUMPS
    for name in ("bump_kind", "n_ejected", "n_push"):
        assert np.array_equal(both[name].values[0, :, 0], alone[name].values[0]), name
    assert int(alone.n_eject_total[0]) > 0        # the comparison includes ejections
    np.testing.assert_array_equal(both.push_displacement.values[0, :, 0],
                                  alone.push_displacement.values[0])
    np.testing.assert_allclose(both.digger_position.values[0, :, 0],
                               alone.digger_position.values[0], atol=1e-4)
    np.testing.assert_allclose(both.final_positions.values, alone.final_positions.values,
                               atol=1e-4)
    # the other digger dug on its own, from its own stream
    assert int(both.n_push_total[0, 1]) > 0
    assert not np.array_equal(both.push_displacement.values[0, 1:, 1],
                              both.push_displacement.values[0, 1:, 0])


def test_each_digger_stops_on_its_own_and_the_run_when_all_have():
    """A travel limit of 0.1 D_d: each digger, once past it, is held (its
    bumps HELD, no more pushes); the run ends when the last one stops, with
    its reason; with a bump limit first, the run ends there and the
    diggers still digging are left running."""
    scene = TWO.replace({"stop.max_travel": 0.1, "stop.max_bumps": 60})
    ds = run(scene, 1, seed=0, workers=1, strategy="map")
    n = int(ds.n_bumps[0])
    d = scene.digger.diameter
    heading = np.array(scene.heading_vectors)
    travel = np.sum((ds.digger_position.values[0, :n] - np.array(scene.digger_starts))
                    * heading, axis=-1)
    stopped_at = []
    for k in range(2):
        reached = np.nonzero(travel[:, k] >= 0.1 * d)[0]
        assert reached.size, k
        first = int(reached[0])
        stopped_at.append(first)
        kinds = ds.bump_kind.values[0, first + 1:n, k]
        assert np.all(kinds == BumpKind.HELD), (k, kinds)
        assert np.all(ds.n_push.values[0, first:n, k] == ds.n_push.values[0, first, k])
        assert int(ds.digger_status[0, k]) == Status.MAX_TRAVEL
    assert n == max(stopped_at) + 1
    assert str(ds.stop_reason.values[0]) == "max_travel"
    short = run(scene.replace({"stop.max_bumps": min(stopped_at)}), 1, seed=0, workers=1,
                strategy="map")
    assert str(short.stop_reason.values[0]) == "max_bumps"
    assert list(short.digger_status.values[0]) == [Status.RUNNING] * 2


@pytest.fixture(scope="module")
def two_runs():
    ens = run(TWO, 2, seed=0, max_bumps=BUMPS, strategy="vmap", workers=1)
    alone = run(TWO, [1], seed=0, max_bumps=BUMPS, strategy="map", workers=1)
    return ens, alone


def test_the_results_have_a_digger_dimension(two_runs, tmp_path):
    ens, _ = two_runs
    assert ens.sizes["digger"] == 2
    for name in ("digger_position", "bump_kind", "n_push", "ejected_grains", "travel",
                 "n_eject_total", "initial_digger_position"):
        assert "digger" in ens[name].dims, name
    assert "digger" not in ens.pe.dims and "digger" not in ens.relax_steps.dims
    np.testing.assert_array_equal(ens.initial_digger_position.values[0],
                                  np.array(TWO.digger_starts))
    # the grains each digger ejected are counted per grain and per digger
    assert int(ens.eject_count.sum()) == int(ens.n_eject_total.sum())
    path = results.save(ens, tmp_path / "two.nc")
    assert_same_datasets(results.load(path), ens)
    assert results.scene_of(results.load(path)) == TWO.replace({"stop.max_bumps": BUMPS})


def test_member_i_equals_a_run_of_index_i_alone(two_runs):
    ens, alone = two_runs
    member = ens.sel(realisation=[1])
    n = int(alone.n_bumps[0])
    assert int(member.n_bumps[0]) == n
    for name in ("n_push", "n_ejected", "bump_kind", "relax_steps"):
        assert np.array_equal(member[name].values[:, :n], alone[name].values[:, :n]), name
    np.testing.assert_allclose(member.digger_position.values[:, :n],
                               alone.digger_position.values[:, :n], atol=1e-9)


def test_a_resumed_run_is_the_uninterrupted_one(two_runs, tmp_path):
    _, alone = two_runs
    scene = TWO.replace({"stop.max_bumps": BUMPS, "numerics.chunk_steps": 300})
    engine = Engine(scene, [1], seed=0, strategy="map")
    state = engine.initial_state()
    for _ in range(3):
        state = engine.advance(state)
    assert 0 < int(state.lanes.bump[0]) < BUMPS
    ckpt = tmp_path / "run.ckpt"
    results.save_checkpoint(ckpt, *engine.checkpoint_arrays(state))
    peeked = jaxdig.peek(ckpt)
    assert peeked.sizes["digger"] == 2
    resumed = run(scene, [1], seed=0, checkpoint=ckpt, resume=True, strategy="map", workers=1)
    uninterrupted = run(scene, [1], seed=0, strategy="map", workers=1)
    assert_same_datasets(resumed, uninterrupted)
    for name in ("digger_position", "relax_steps", "digger_status"):
        assert np.array_equal(uninterrupted[name].values, alone[name].values, equal_nan=True), name


@pytest.mark.slow
def test_workers_give_the_ensemble_of_one_process():
    two = run(TWO, 2, seed=0, max_bumps=BUMPS, strategy="map", workers=2)
    one = run(TWO, 2, seed=0, max_bumps=BUMPS, strategy="map", workers=1)
    assert_same_datasets(two, one)


def test_a_push_table_is_refused():
    from jaxdig.errors import ArgumentError
    with pytest.raises(ArgumentError, match="push_table"):
        run(TWO, 1, push_table=np.zeros((1, 3, 2)), workers=1)


def test_the_trajectory_shows_one_track_per_digger(two_runs, tmp_path):
    from jaxdig import plots
    ens, _ = two_runs
    fig = plots.trajectory(ens, 0, path=tmp_path / "t.png")
    assert (tmp_path / "t.png").stat().st_size > 0
    xy = fig.axes[0]
    n = int(ens.n_bumps[0])
    for k in range(2):
        dots = xy.lines[4 * k]   # per digger: every bump, the track, its ejections, its start
        np.testing.assert_array_equal(dots.get_xdata(), ens.digger_position.values[0, :n, k, 0])
    colours = {xy.lines[4 * k].get_color() for k in range(2)}
    assert len(colours) == 2
    assert jaxdig.cli.main(["plot", str(results.save(ens, tmp_path / "r.nc")), "--out",
                            str(tmp_path / "fig")]) == 0
    assert (tmp_path / "fig" / "trajectory.png").exists()


def test_export_xyz_writes_every_digger(two_runs, tmp_path):
    ens, _ = two_runs
    path = jaxdig.write_xyz(ens, tmp_path / "two.xyz", realisation=0)
    lines = path.read_text().splitlines()
    n_grains = ens.sizes["grain"]
    assert int(lines[0]) == n_grains + 2
    frames = len(lines) // (n_grains + 4)
    assert len(lines) == frames * (n_grains + 4) and frames == 2
    last = lines[-2:]
    assert all(line.startswith("X ") for line in last)
    got = np.array([[float(v) for v in line.split()[1:3]] for line in last])
    np.testing.assert_allclose(got, ens.final_digger_position.values[0], atol=1e-9)
    assert "kind=" in lines[frames * 0 + 1]


def test_the_analysis_refuses_several_diggers_in_one_line(two_runs):
    from jaxdig import analysis
    from jaxdig.errors import JaxdigError
    ens, _ = two_runs
    with pytest.raises(JaxdigError) as info:
        analysis.analyze(ens)
    assert "2 diggers" in one_line(info.value, "digger.others")


def test_jaxdig_run_and_export_xyz_on_the_command_line(tmp_path, capsys):
    """``jaxdig run`` of a several-digger scene file (its summary sums the
    diggers' pushes and ejections) and ``export-xyz`` of its results."""
    scene = tmp_path / "two.toml"
    scene.write_text(TWO.to_toml())
    out = tmp_path / "run.nc"
    assert jaxdig.cli.main(["run", "--scene", str(scene), "--realisations", "1",
                            "--max-bumps", "6", "--workers", "1", "--strategy", "map",
                            "--quiet", "--out", str(out)]) == 0
    ds = results.load(out)
    assert ds.sizes["digger"] == 2 and int(ds.n_bumps[0]) == 6
    xyz = tmp_path / "two.xyz"
    assert jaxdig.cli.main(["export-xyz", str(out), str(xyz)]) == 0
    assert int(xyz.read_text().splitlines()[0]) == ds.sizes["grain"] + 2
