"""The bump protocol and the ensemble engine (docs/model.md §5-6) on the tiny scene.

Runs are short (a few bumps); compiled programs are shared through the
engine's caches, so the scene objects here are module-level constants.
The engine below :func:`jaxdig.run` (its compiled program, strategies,
chunk loop and pool) is internal, ``jaxdig._engine``: these tests are its
own and import it; what a user sees is tested through ``jaxdig.run``.
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdig
from jaxdig import results
from jaxdig.api import run
from jaxdig._engine.driver import Engine
from jaxdig.physics import make_model, params_from_scene
from jaxdig.physics.terms import Bodies, digger_geometry
from jaxdig.protocol import capture, draw_push, push_digger, stop_status
from jaxdig.status import Status

from _compare import assert_same_datasets  # (tests/_compare.py)

TINY = jaxdig.preset("tiny")
BUMPS = 5


@pytest.fixture(scope="module")
def ensemble():
    """Four realisations of the tiny scene, a few bumps each (the default
    strategy, ``map`` on CPU)."""
    return run(TINY, 4, seed=0, max_bumps=BUMPS)


# --- protocol -------------------------------------------------------------

def _digger_bodies(scene, grain_xy, heading_deg=0.0):
    scene = scene.replace({"digger.heading": heading_deg})
    p = params_from_scene(scene)
    model = make_model(scene)
    x0 = jnp.asarray(scene.digger_start)
    e = np.array(scene.heading_vector)
    e_perp = np.array([-e[1], e[0]])
    pos = jnp.asarray([x0 + gx * e + gy * e_perp for gx, gy in grain_xy])
    b = Bodies(pos, jnp.zeros_like(pos), jnp.ones(len(grain_xy)), x0, jnp.zeros(2))
    return scene, model, p, b


@pytest.mark.parametrize("heading", [0.0, 90.0, 37.0])
def test_capture_moves_exactly_back_along_heading(heading):
    r, s = TINY.digger.diameter / 2, TINY.digger.recess
    # on the edges (boundaries count as inside); rotated frames round, so
    # there the edge points sit 1e-9 inside
    tiny = 0.0 if heading == 0.0 else 1e-9
    inside = [(r - s / 2, 0.0), (r - s + tiny, s / 2 - tiny), (r - tiny, -s / 2 + tiny)]
    outside = [(r - s - 1e-6, 0.0), (r - s / 2, s / 2 + 1e-6), (r + 1e-6, 0.0), (-r + s / 2, 0.0)]
    scene, model, p, b = _digger_bodies(TINY, inside + outside, heading)
    cap = capture(digger_geometry(model.displacement, recess=True), 8)(b, p)
    assert cap.mask.tolist() == [True] * 3 + [False] * 4
    assert int(cap.count) == 3
    assert sorted(int(i) for i in cap.ids if i >= 0) == [0, 1, 2]
    shift = np.asarray(cap.pos - b.pos)
    expected = -(scene.digger.diameter / 2 + scene.protocol.eject_offset) * np.array(scene.heading_vector)
    np.testing.assert_allclose(shift[:3], np.broadcast_to(expected, (3, 2)), atol=1e-12)
    assert np.all(shift[3:] == 0.0)


def test_push_draws_have_the_specified_distribution():
    p = params_from_scene(TINY)
    keys = jax.random.split(jax.random.PRNGKey(3), 40_000)
    d = np.asarray(jax.vmap(lambda k: draw_push(k, p))(keys))
    sigma = TINY.protocol.sigma * TINY.digger.diameter
    sx, sy = TINY.protocol.alpha_x * sigma, TINY.protocol.alpha_y * sigma
    n = len(d)
    assert np.all(d[:, 0] >= 0)
    # half-normal mean and normal spread, within 4 standard errors
    mean_x = sx * math.sqrt(2 / math.pi)
    assert abs(d[:, 0].mean() - mean_x) < 4 * sx * math.sqrt(1 - 2 / math.pi) / math.sqrt(n)
    assert abs(d[:, 1].mean()) < 4 * sy / math.sqrt(n)
    assert abs(d[:, 1].std() - sy) < 4 * sy / math.sqrt(2 * n)
    moved = push_digger(jnp.zeros(2), jnp.asarray([1.0, 2.0]), p._replace(heading=jnp.asarray([0.0, 1.0])))
    np.testing.assert_allclose(moved, [-2.0, 1.0], atol=1e-15)


def test_stop_rule_order():
    d = TINY.digger.diameter
    s = TINY.stop
    p = params_from_scene(TINY)
    assert int(stop_status(s.max_ejections, 0.0, 1, p)) == Status.MAX_EJECTIONS
    assert int(stop_status(0, s.max_travel * d, 1, p)) == Status.MAX_TRAVEL
    assert int(stop_status(0, 0.0, s.max_bumps, p)) == Status.MAX_BUMPS
    assert int(stop_status(s.max_ejections - 1, s.max_travel * d * 0.99, s.max_bumps - 1, p)) \
        == Status.RUNNING
    # ejections take precedence when several fire at once
    assert int(stop_status(s.max_ejections, s.max_travel * d, s.max_bumps, p)) == Status.MAX_EJECTIONS


def test_traced_values_do_not_recompile():
    from jaxdig._engine.program import make_program
    a = make_program(TINY)
    b = make_program(TINY.replace({"stop.max_bumps": 7, "relax.dt": 0.07, "contact.b_n": 0.3,
                                   "protocol.sigma": 0.03, "numerics.chunk_steps": 1234,
                                   "name": "other"}))
    assert a is b
    assert make_program(TINY.replace({"contact.b_t": 0.0})) is not a


def test_a_grain_in_the_recess_is_ejected_and_that_bump_makes_no_push():
    scene = TINY.replace({"grains.count": 2, "stop.max_bumps": 3})
    r, s = scene.digger.diameter / 2, scene.digger.recess
    x0 = np.array(scene.digger_start)
    pos = np.array([[x0[0] + r - s / 2, x0[1]], [1.0, 1.0]])
    pk = jaxdig.Packings.from_arrays(pos[None], np.ones((1, 2)), x0[None], scene)
    ds = run(scene, 1, packings=pk)
    assert ds.bump_kind.values[0, :3].tolist() == [2, 1, 0]
    assert ds.n_ejected.values[0, :3].tolist() == [0, 1, 0]
    assert ds.ejected_grains.values[0, 1, 0] == 0
    assert ds.n_push.values[0, :3].tolist() == [0, 0, 1]
    assert np.all(ds.push_displacement.values[0, 1] == 0.0)
    assert np.all(np.isnan(ds.resistance_force.values[0, :2]))
    assert np.all(np.isfinite(ds.resistance_force.values[0, 2]))
    assert int(ds.eject_count.values[0, 0]) == 1
    # the ejected grain ends behind the digger's centre
    final = ds.final_positions.values[0, 0]
    assert final[0] < float(ds.digger_position.values[0, 2, 0])


@pytest.mark.parametrize("check", ["relaxed", "pushed"])
def test_where_the_capture_check_looks(check):
    """A grain 0.3 d_s ahead of the recess mouth, on the axis (so it meets
    the carved radius R - s and does not touch the digger), and a first
    push of 0.6 d_s straight ahead that brings its centre into the recess.
    docs/model.md §5 (``relaxed``): bump 1 pushes (nothing was in the recess), bump 2
    captures and makes no push. ``pushed`` (the paper's wording, not SPEC):
    bump 1 pushes, finds the grain in the recess at once and ejects it, one
    bump that both pushed (its draw and resistance force recorded) and
    captured."""
    scene = TINY.replace({"grains.count": 2, "stop.max_bumps": 4,
                          "protocol.capture_check": check})
    r = scene.digger.diameter / 2
    x0 = np.array(scene.digger_start)
    pos = np.array([[x0[0] + r + 0.3, x0[1]], [1.0, 1.0]])
    pk = jaxdig.Packings.from_arrays(pos[None], np.ones((1, 2)), x0[None], scene)
    table = np.zeros((1, 8, 2))
    table[0, :, 0] = [0.6] + [0.01] * 7
    ds = run(scene, 1, packings=pk, push_table=table)
    kind, n_push = ds.bump_kind.values[0, :3].tolist(), ds.n_push.values[0, :3].tolist()
    if check == "relaxed":
        assert kind == [2, 0, 1] and n_push == [0, 1, 1]
        assert np.all(np.isnan(ds.resistance_force.values[0, 2]))
        assert ds.push_displacement.values[0, 1].tolist() == [0.6, 0.0]
    else:
        assert kind == [2, 1, 0] and n_push == [0, 1, 2]
        assert ds.push_displacement.values[0, 1].tolist() == [0.6, 0.0]
        assert np.all(np.isfinite(ds.resistance_force.values[0, 1:3]))
    event = kind.index(1)
    assert ds.n_ejected.values[0, event] == 1 and ds.ejected_grains.values[0, event, 0] == 0
    assert int(ds.n_eject_total.values[0]) == 1


# --- the ensemble ---------------------------------------------------------

def test_dataset_schema_and_bookkeeping(ensemble):
    ds = ensemble
    assert ds.sizes["realisation"] == 4
    for name, dims in {
        "digger_position": ("realisation", "bump", "xy"), "bump_kind": ("realisation", "bump"),
        "n_ejected": ("realisation", "bump"), "n_push": ("realisation", "bump"),
        "relax_steps": ("realisation", "bump"), "resistance_force": ("realisation", "bump", "xy"),
        "status": ("realisation",), "n_bumps": ("realisation",),
        "initial_positions": ("realisation", "grain", "xy"), "diameters": ("realisation", "grain"),
        "final_positions": ("realisation", "grain", "xy"),
        "initial_digger_position": ("realisation", "xy"),
    }.items():
        assert ds[name].dims == dims, name
    assert np.all(ds.n_bumps.values == BUMPS)
    assert np.all(ds.status.values == Status.MAX_BUMPS)
    kinds = ds.bump_kind.values
    assert np.all(kinds[:, 0] == 2)
    pushes = np.cumsum(kinds == 0, axis=1)
    assert np.array_equal(ds.n_push.values, pushes)
    assert np.array_equal(ds.n_push_total.values, pushes[:, -1])
    assert np.array_equal(ds.n_eject_total.values, ds.n_ejected.values.sum(1))
    # relaxed states meet the tolerances
    assert np.all(ds.pe.values < TINY.relax.tol_pe) and np.all(ds.ke.values < TINY.relax.tol_ke)
    assert np.all(ds.relax_steps.values > 0)
    # travel is the heading component of the final displacement
    moved = ds.digger_position.values[:, -1] - ds.initial_digger_position.values
    np.testing.assert_allclose(ds.travel.values, moved[:, 0])
    # pushes are forward
    push = ds.push_displacement.values[kinds == 0]
    assert np.all(push[:, 0] >= 0)
    assert ds.attrs["jaxdig_kind"] == "results"
    assert json.loads(ds.attrs["scene_json"])["name"] == "tiny"


@pytest.mark.parametrize("index", [pytest.param(1, marks=pytest.mark.slow), 3])
def test_member_i_equals_a_run_of_index_i_alone(ensemble, index):
    alone = run(TINY, [index], seed=0, max_bumps=BUMPS)
    member = ensemble.sel(realisation=[index])
    for name in ("digger_position", "relax_steps", "pe", "ke", "resistance_force",
                 "final_positions", "initial_positions", "n_push", "n_ejected"):
        assert np.array_equal(member[name].values, alone[name].values, equal_nan=True), name


def test_map_compiles_one_program_for_every_ensemble_size(ensemble):
    """``map`` hands each lane in turn to one compiled one-lane chunk: an
    ensemble of another size runs on the program the four-lane ensemble
    compiled (no new compile), and its members are those realisations'."""
    from jaxdig._engine.program import make_program
    from jaxdig._engine.strategies import one_lane

    one = one_lane(make_program(TINY))
    compiled = one._cache_size()
    assert compiled >= 1
    three = run(TINY, [0, 1, 2], seed=0, max_bumps=BUMPS, strategy="map")
    assert one._cache_size() == compiled
    for name in ("final_positions", "total_steps", "n_bumps", "status"):
        assert np.array_equal(three[name].values, ensemble[name].values[:3]), name


# slow, both: each compiles a batched program of its own (~17 s); the
# hybrid check below compares vmap with map through every phase by default
@pytest.mark.parametrize("strategy", [pytest.param("vmap", marks=pytest.mark.slow),
                                      pytest.param("cores-vmap", marks=pytest.mark.slow)])
def test_strategies_agree(ensemble, strategy):
    """Batched strategies agree with the default (``map``, per-lane maps)
    to rounding: XLA may fuse a batched step differently."""
    assert ensemble.attrs["strategy"] == "map"
    vm = run(TINY, 4, seed=0, max_bumps=BUMPS, strategy=strategy)
    assert np.array_equal(vm.n_push.values, ensemble.n_push.values)
    np.testing.assert_allclose(vm.digger_position.values, ensemble.digger_position.values,
                               rtol=0, atol=1e-8)


#: the hybrid through all three of its phases (damped, creep below 1e-6,
#: FIRE below 1e-10) to tolerances of 1e-12
TINY_HYBRID = TINY.replace({"relax.method": "hybrid", "relax.dt": 0.2,
                            "relax.tol_pe": 1e-12, "relax.tol_ke": 1e-12})


def test_one_lane_loop_follows_the_batched_loop_through_every_phase():
    """``map`` runs each lane in the one-lane loop, with one step function
    per hybrid phase, each in a loop of its own; ``vmap`` runs the batched
    loop, whose step evaluates every phase and selects. Same steps per
    bump and the same digger to rounding: the one-lane loop leaves a phase's
    step function the step the phase changes (without that, a lane goes on
    with the damped step after the handover, and this fails)."""
    one = run(TINY_HYBRID, 2, seed=0, max_bumps=3, strategy="map")
    batched = run(TINY_HYBRID, 2, seed=0, max_bumps=3, strategy="vmap")
    steps = one.relax_steps.values
    assert np.all(steps[:, 1:] > 500)  # real relaxations, not the first bump's one step
    assert np.array_equal(steps, batched.relax_steps.values)
    assert np.array_equal(one.n_push.values, batched.n_push.values)
    np.testing.assert_allclose(one.digger_position.values, batched.digger_position.values,
                               rtol=0, atol=1e-12)


def test_one_lane_loop_is_the_same_whatever_the_chunk_budget():
    """The one-lane loop's phase loops carry what is due from one to the
    next and stop at the chunk's step budget wherever it falls: mid-phase,
    on the step a phase changes, mid-creep or mid-FIRE at the next chunk's
    start. Cut into chunks of 37 steps instead of 4,000 (``chunk_steps`` is
    traced: no recompile), the hybrid's records are bit for bit the same."""
    whole = run(TINY_HYBRID, 2, seed=0, max_bumps=3, strategy="map")
    cut = run(TINY_HYBRID.replace({"numerics.chunk_steps": 37}), 2, seed=0, max_bumps=3, strategy="map")
    assert int(whole.relax_steps.values[:, 1:].min()) > 500
    for name in whole.data_vars:
        if name != "wall_time":
            a, b = whole[name].values, cut[name].values
            assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), name


def test_cores_equals_map_bit_for_bit(ensemble):
    """``cores`` runs the same per-lane program as the default ``map``, split
    over the host devices: every member is bit-identical."""
    cores = run(TINY, 4, seed=0, max_bumps=BUMPS, strategy="cores")
    assert cores.attrs["strategy"] == "cores"
    # one compile for the whole run: every chunk's lanes have one input type
    from jaxdig._engine.program import make_program
    from jaxdig._engine.strategies import compiled_chunk

    assert compiled_chunk(make_program(TINY), "cores", 4, False)._cache_size() == 1
    for name in ("digger_position", "relax_steps", "pe", "final_positions", "n_push"):
        assert np.array_equal(cores[name].values, ensemble[name].values, equal_nan=True), name


#: the records of a run that are counts, kinds and indices (exact whatever
#: the rounding of the forces), and those that are real numbers
DISCRETE = ("bump_kind", "n_ejected", "ejected_grains", "n_push", "relax_steps", "relax_status",
            "n_bumps", "n_push_total", "n_eject_total", "eject_count", "total_steps",
            "stop_reason", "status")


def test_pruned_neighbour_list_gives_the_ensemble(ensemble):
    """``numerics.neighbor_format = "half-pruned"`` (the default): the force
    loop runs over the pairs within their own reach only, re-pruned at
    every rebuild of jax-md's list (captures and pushes included), and the
    digger's contacts over the grains that can reach it
    (``neighbors.PrunedNeighbors.near``). Every count, kind and step number
    is that of the half list as built, exactly; the positions, forces and
    energies to rounding: the pair forces are the half list's bit for bit,
    but the digger's reaction and energy are sums over fewer grains (7e-15
    d_s apart after 5 bumps)."""
    assert TINY.numerics.neighbor_format == "half-pruned"
    half = run(TINY.replace({"numerics.neighbor_format": "half"}), 4, seed=0, max_bumps=BUMPS)
    assert_same_datasets(ensemble, half, names=DISCRETE)
    for name in ("digger_position", "final_positions", "final_digger_position", "travel",
                 "resistance_force", "resistance_abs"):
        np.testing.assert_allclose(ensemble[name].values, half[name].values, rtol=0, atol=1e-12,
                                   err_msg=name)
    np.testing.assert_allclose(ensemble.pe.values, half.pe.values, rtol=1e-9, atol=0)


def test_an_overflow_of_the_digger_candidates_grows_the_lists(ensemble):
    """Lanes whose digger-candidate list is cut to fewer slots than there
    are grains in reach (and flagged so, as ``_near`` does) overflow; the
    engine grows every list by half, repeats the chunk from its start, and
    the run is the ensemble's: every count, kind and step exactly, the rest
    to rounding (the sums over the candidates run over other slot counts)."""
    from jaxdig.physics.neighbors import grow_capacity, overflowed

    scene = TINY.replace({"stop.max_bumps": BUMPS})
    engine = Engine(scene, [0, 1, 2, 3], seed=0)
    state = engine.initial_state()
    nbrs = state.lanes.nbrs
    n = TINY.n_grains
    in_reach = int(np.max(np.sum(np.asarray(nbrs.near) < n, axis=1)))
    assert nbrs.tracks_digger and in_reach > 4
    cut = nbrs._replace(near=nbrs.near[:, :4], near_error=jnp.ones_like(nbrs.near_error))
    assert bool(np.all(jax.vmap(overflowed)(cut)))
    state = state._replace(lanes=state.lanes._replace(nbrs=cut))
    while engine.running(state):
        state = engine.advance(state)
    assert state.capacity == grow_capacity(engine.capacity)
    assert state.lanes.nbrs.near.shape[1] > nbrs.near.shape[1]
    ds = results.to_dataset(engine.record(state), scene, seed=0)
    assert_same_datasets(ds, ensemble, names=DISCRETE)
    for name in ("digger_position", "final_positions", "resistance_force"):
        np.testing.assert_allclose(ds[name].values, ensemble[name].values, rtol=0, atol=1e-12,
                                   err_msg=name)


@pytest.mark.slow  # ~1.5 min on the paper scene; the tiny check above runs by default
def test_pruned_neighbour_list_over_a_long_paper_run():
    """The pruned list on paper-0.762 over 4 x 150 bumps (~585,000 steps,
    many list rebuilds, digger relistings, captures and an ejection among
    them) against the half list as built. The digger's contacts run over
    its candidates only, so its reaction sums over fewer grains and the
    forces differ at rounding; relaxations that stop at a tolerance turn a
    rounding difference into a stop a few steps earlier or later, and from
    there the runs differ at the relaxer's accuracy (measured: the first
    step count differs at bump 47-90, relax_steps by
    up to 13% in one bump, total steps by 0.06%, digger 4.5e-4 d_s apart at
    most). What must hold is the physics: every event the same (kinds,
    pushes, ejections and which grain), the positions within the default
    relaxer's one-bump accuracy bound (1e-3 d_s, issue 4), the energies
    within the stopping tolerance, the step totals within 1%."""
    # SPEC's reading, where the measurements below were made
    scene = jaxdig.preset("paper-0.762").replace(jaxdig.SPEC_READING)
    assert scene.numerics.neighbor_format == "half-pruned"
    pruned = run(scene, 4, seed=3, max_bumps=150)
    half = run(scene.replace({"numerics.neighbor_format": "half"}), 4, seed=3, max_bumps=150)
    assert np.all(pruned.n_bumps.values == 150)
    events = [n for n in DISCRETE if n not in ("relax_steps", "total_steps")]
    assert_same_datasets(pruned, half, names=events)
    assert int((half.bump_kind.values == results.BUMP_EJECTION).sum()) >= 1  # the case is covered
    d_s = 1.0  # lengths are in units of the small grain diameter
    for name in ("digger_position", "final_positions"):
        np.testing.assert_allclose(pruned[name].values, half[name].values, rtol=0, atol=1e-3 * d_s,
                                   err_msg=name)
    tol = scene.relax.tol_pe
    assert np.nanmax(np.abs(pruned.pe.values - half.pe.values)) <= tol
    np.testing.assert_allclose(pruned.total_steps.values, half.total_steps.values, rtol=0.01)


def test_workers_give_the_ensemble_of_one_process(ensemble, tmp_path, capsys):
    """``workers=2`` runs the four realisations as tasks on two spawned
    processes at once: every member and record is bit-identical to the
    one-process run (the bump records padded to the longest), and each
    realisation checkpoints to its own file. With progress on, this process
    shows one bar for the whole ensemble (fed by the workers' board), which
    ends at the ensemble's bumps, pushes and steps, and writes a line per
    realisation as it ends."""
    ckpt = tmp_path / "run.ckpt"
    two = run(TINY, 4, seed=0, max_bumps=BUMPS, workers=2, checkpoint=ckpt, progress=True)
    assert two.realisation.values.tolist() == [0, 1, 2, 3]
    assert_same_datasets(two, ensemble)
    assert float(two.wall_time) > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"run.r{i}.ckpt" for i in range(4)]
    # what the finished run's checkpoints hold, read back: the run's results
    peeked = jaxdig.peek(ckpt)
    assert_same_datasets(peeked, ensemble)
    assert peeked.attrs["peeked_from"].count(".ckpt") == 4
    err = capsys.readouterr().err
    assert sum(" done: " in line for line in err.splitlines()) == 4
    # tqdm redraws with carriage returns; the last state is the bar's end
    last = [part for part in err.replace("\r", "\n").splitlines() if part.startswith("tiny x4")][-1]
    assert (f"ejected={int(ensemble.n_eject_total.sum())}, bumps={int(ensemble.n_bumps.sum())}, "
            f"pushes={int(ensemble.n_push_total.sum())}, "
            f"steps={int(ensemble.total_steps.sum())}") in last
    # every realisation stopped (here at max_bumps, far from the ejections)
    assert last.startswith("tiny x4: 100%")


def test_tasks_go_to_any_executor(ensemble):
    """``executor=``: the per-realisation tasks go to a given
    ``concurrent.futures`` executor (here threads of this process, as a
    Dask ``Client.get_executor()`` would take them to a cluster); the
    members are those of the one-process run."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        ds = run(TINY, 4, seed=0, max_bumps=BUMPS, workers=2, executor=pool)
    for name in ("digger_position", "relax_steps", "final_positions", "n_push"):
        assert np.array_equal(ds[name].values, ensemble[name].values, equal_nan=True), name


def test_a_failed_task_stops_the_run_at_once_and_keeps_the_finished(ensemble, monkeypatch):
    """A realisation whose task fails stops the run as soon as it fails, not
    after the tasks submitted before it end: on three threads, realisation 0
    is still running (held on an event), 2 has finished and 3 has taken its
    thread (held too) when 1 fails. The error comes while 0 is held (none
    of the held tasks waits out its timeout), names 1 and its cause, and
    keeps 2's records (those of the one-process run) as ``.partial``; it
    survives pickling (an outer pool or Dask carries it back). 1's thread
    may take 4 before the run cancels the queue; 5, left queued behind it,
    is never run."""
    import pickle
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from jaxdig._engine import pool
    from jaxdig.errors import RealisationError

    real_job = pool.group_job
    release, two_done, started, timed_out = threading.Event(), threading.Event(), [], []

    class Pool(ThreadPoolExecutor):
        def submit(self, fn, *args, **kwargs):
            future = super().submit(fn, *args, **kwargs)
            if args[1] == [2]:  # set once 2's future holds its result
                future.add_done_callback(lambda _: two_done.set())
            return future

    def job(scene_dict, indices, seed, kwargs):
        started.append(indices[0])
        if indices == [1]:
            two_done.wait(120)
            raise ValueError("boom")
        if indices == [2]:
            return real_job(scene_dict, indices, seed, kwargs)
        if not release.wait(120):
            timed_out.append(indices[0])

    monkeypatch.setattr(pool, "group_job", job)
    with Pool(3) as pool:
        try:
            with pytest.raises(RealisationError) as info:
                run(TINY, 6, seed=0, max_bumps=BUMPS, workers=3, executor=pool)
        finally:
            release.set()
    assert timed_out == []
    err = info.value
    assert err.index == 1 and err.finished == [2]
    assert isinstance(err.__cause__, ValueError)
    assert str(err).startswith("realisation 1 failed (ValueError: boom); the run stopped: "
                               "realisation 2 had finished")
    assert "tasks already running on the executor were not stopped" in str(err)
    assert {0, 1, 2, 3} <= set(started) and 5 not in started
    assert err.partial.realisation.values.tolist() == [2]
    for name in ("digger_position", "relax_steps", "final_positions", "n_push", "n_bumps"):
        assert np.array_equal(err.partial[name].values, ensemble[name].values[2:3],
                              equal_nan=True), name
    back = pickle.loads(pickle.dumps(err))
    assert (str(back), back.index, back.finished, back.headline) == (
        str(err), 1, [2], "realisation 1 failed (ValueError: boom)")
    assert np.array_equal(back.partial.n_push.values, err.partial.n_push.values)


def test_a_failed_worker_stops_the_others_and_they_save(ensemble, tmp_path):
    """On run_groups' own pool of processes, a task that fails (realisation
    1's checkpoint path is a directory, so resuming it fails at once; 2's
    too, should its worker take it before the stop) stops the others
    through the pool's event: realisation 0, set to run 100,000 bumps,
    saves its checkpoint after its chunk in flight and stops there, far
    short of its stop rule; 3, which the pool had already handed on and
    could not cancel, starts after the stop and leaves without building or
    saving anything. The error says what was kept."""
    from jaxdig import results
    from jaxdig.errors import JaxdigError, RealisationError

    ckpt = tmp_path / "run.ckpt"
    (tmp_path / "run.r1.ckpt").mkdir()
    (tmp_path / "run.r2.ckpt").mkdir()
    with pytest.raises(RealisationError) as info:
        run(TINY, 4, seed=0, max_bumps=100_000, workers=2, checkpoint=ckpt, resume=True,
            checkpoint_every=0.0)
    err = info.value
    assert err.index == 1 and err.finished == [] and err.partial is None
    assert isinstance(err.__cause__, JaxdigError) and "run.r1.ckpt" in str(err.__cause__)
    assert "the running realisations saved their checkpoints and stopped" in str(err)
    assert not (tmp_path / "run.r3.ckpt").exists()
    arrays, meta = results.load_checkpoint(tmp_path / "run.r0.ckpt")
    assert meta["indices"] == [0]
    assert 0 < arrays["rec_bump_0"].size < 100_000
    # the stopped run's results so far (jaxdig.peek): realisation 0, still
    # running, its bumps those of any run of it (here the module's
    # ensemble, up to the bumps both have)
    so_far = jaxdig.peek(ckpt)
    assert so_far.realisation.values.tolist() == [0]
    assert so_far.stop_reason.values.tolist() == ["running"]
    n = int(so_far.n_bumps[0])
    assert n == arrays["rec_bump_0"].size
    assert int(so_far.n_push_total[0]) == int(np.sum(so_far.bump_kind.values[0, :n] == 0))
    for name in ("digger_position", "relax_steps", "bump_kind", "n_push", "pe"):
        assert np.array_equal(so_far[name].values[:1, :min(n, BUMPS)],
                              ensemble[name].values[:1, :min(n, BUMPS)], equal_nan=True), name


def test_a_running_lane_is_read_as_a_run_to_its_recorded_bumps(ensemble):
    """``peek`` gives a realisation still running the counters of a run to
    the bumps it has recorded (``records.to_recorded_bumps``: pushes, ejections,
    per-grain ejection counts and steps summed over the records, the digger
    and travel after the last one). On finished realisations, marked as
    running, those sums give back the engine's own counters exactly."""
    from jaxdig._engine.records import to_recorded_bumps

    names = ("status", "n_bumps", "bump_kind", "n_ejected", "n_push", "ejected_grains", "relax_steps",
             "digger_position", "initial_digger_position", "n_push_total", "n_eject_total",
             "eject_count", "total_steps", "final_digger_position", "travel")
    record = {name: ensemble[name].values for name in names if name != "status"}
    record["status"] = np.full(ensemble.sizes["realisation"], int(Status.RUNNING))
    again = to_recorded_bumps(record, TINY.heading_vector)
    for name in ("n_push_total", "n_eject_total", "eject_count", "total_steps",
                 "final_digger_position"):
        assert np.array_equal(again[name], record[name]), name
    np.testing.assert_allclose(again["travel"], record["travel"], rtol=0, atol=1e-12)
    # a finished realisation is left as it is
    record["status"][:] = int(Status.MAX_BUMPS)
    record["n_push_total"] = record["n_push_total"] + 1
    assert np.array_equal(to_recorded_bumps(record, TINY.heading_vector)["n_push_total"], record["n_push_total"])


def test_workers_report_each_realisation_as_it_ends(ensemble, capsys):
    """With a progress bar and tasks, the bar is the first task's only, so
    every realisation's end is reported on stderr, with its bumps and
    ejections (those of the one-process run) and how many are done."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        run(TINY, 4, seed=0, max_bumps=BUMPS, workers=2, executor=pool, progress=True)
    lines = [line for line in capsys.readouterr().err.splitlines() if " done: " in line]
    assert len(lines) == 4
    assert sorted(int(line.split("realisation ")[1].split()[0]) for line in lines) == [0, 1, 2, 3]
    assert [line.split("(")[-1].split(" realisations")[0] for line in lines] == [f"{k}/4" for k in range(1, 5)]
    for line in lines:
        r = int(line.split("realisation ")[1].split()[0])
        assert f"{int(ensemble.n_bumps[r])} bumps, {int(ensemble.n_eject_total[r])} ejected" in line


def test_a_task_posts_its_counts_and_the_estimate_to_the_board():
    """The workers' side of the progress board: a task's row holds its
    realisation's ejections, bumps, pushes, steps, travel along the heading
    and whether it has stopped, after each chunk and at its end; the first
    task's estimate goes after the rows, its time last."""
    from jaxdig._engine.driver import run_here
    from jaxdig._engine.pool import ProgressBoard
    from jaxdig._engine.progress import COUNTS, Estimate

    scene = TINY.replace({"stop.max_bumps": 2})
    eng = Engine(scene, [0], seed=0)
    state = eng.advance(eng.initial_state())
    lanes = jax.device_get(state.lanes)
    board = ProgressBoard(np.zeros(ProgressBoard.size(3)), 3)
    board.post(1, eng.counts(state)[0])
    rows = board.counts()
    assert rows.shape == (3, len(COUNTS))
    assert rows[0].tolist() == [0.0] * len(COUNTS) and rows[2].tolist() == [0.0] * len(COUNTS)
    moved = (np.asarray(lanes.dyn.dpos) - np.asarray(lanes.start)) @ np.asarray(TINY.heading_vector)
    assert rows[1].tolist() == [float(lanes.n_eject[0]), float(lanes.bump[0]), float(lanes.n_push[0]),
                                float(lanes.total_steps[0]), float(moved[0]),
                                float(lanes.status[0] != Status.RUNNING)]
    assert rows[1, 1] >= 1 and rows[1, 3] > 0                        # a bump relaxed
    assert board.estimate() is None                                  # no time posted yet
    board.post_estimate(Estimate(500, 900.0, 20.0, 60.0))
    assert board.estimate() == Estimate(500, 900.0, 20.0, 60.0)
    # a whole run posts its row; at the end, the record's counts and "stopped"
    record, _ = run_here(scene, [0], 0, strategy="auto", progress=False, push_table=None,
                         packings=None, checkpoint=None, resume=False, checkpoint_every=30.0,
                         capacity=None, board=board, board_row=2)
    final = board.counts()[2]
    assert final[[0, 2, 3]].tolist() == [float(record["n_eject_total"][0]),
                                         float(record["n_push_total"][0]),
                                         float(record["total_steps"][0])]
    assert final[5] == 1.0 and final[1] == record["n_bumps"][0] - 1


class _Bar:
    """A stand-in for the tqdm bar: what is shown on it."""

    def __init__(self):
        self.n, self.postfix, self.lines = 0.0, [], []

    def set_postfix(self, ordered_dict, refresh=False):
        self.postfix.append(dict(ordered_dict))

    def update(self, delta):
        self.n += delta

    def write(self, line, file=None):
        self.lines.append(line)

    def close(self):
        pass


def test_ensemble_bar_reads_the_board_and_prints_the_estimate():
    """The parent's side of the progress board: live counts from the board
    until a task ends, its record's after; the first task's estimate printed
    once, above the bar, as soon as its time is on the board; the bar at
    the end of the run is full (every realisation stopped)."""
    import threading
    import time as _time
    from concurrent.futures import Future

    from jaxdig._engine.pool import ProgressBoard, report_done
    from jaxdig._engine.progress import COUNTS, Estimate

    board = ProgressBoard(np.zeros(ProgressBoard.size(2)), 2)
    board.post(0, [3, 40, 37, 90_000, 0.5, 0])                       # task 0, still running
    board.post_estimate(Estimate(1000, 950.0, 12.5, 1800.0))
    running, ended = Future(), Future()
    stopped = np.array([int(Status.MAX_BUMPS)])
    record = {"n_bumps": np.array([25]), "n_eject_total": np.array([2]), "n_push_total": np.array([23]),
              "total_steps": np.array([50_000]), "travel": np.array([1.5]), "status": stopped}
    ended.set_result((record, "map"))

    def finish_later():
        # task 0 ends after a few polls, with its record (not the board's counts)
        _time.sleep(0.3)
        running.set_result(({"n_bumps": np.array([41]), "n_eject_total": np.array([3]),
                             "n_push_total": np.array([38]), "total_steps": np.array([91_000]),
                             "travel": np.array([2.0]), "status": stopped}, "map"))

    bar = _Bar()
    threading.Thread(target=finish_later).start()
    report_done([running, ended], [0, 1], 0.0, TINY, board, poll=0.05, bar=bar)
    shown = [p["bumps"] for p in bar.postfix]
    # the live row (40 bumps) beside the ended task's record (25), then the records
    assert 65 in shown and shown[-1] == 66
    assert bar.postfix[-1] == {"ejected": 5, "bumps": 66, "pushes": 61, "steps": 141000}
    assert bar.n == pytest.approx(2.0)                               # both stopped: 100 %
    assert sum("jaxdig: estimate 30 min" in line for line in bar.lines) == 1
    assert [line.split(" done:")[0] for line in bar.lines if " done: " in line] == [
        "jaxdig: realisation 1", "jaxdig: realisation 0"]


def test_the_bar_follows_the_stop_rule_that_binds():
    """Each realisation's share of the bar is the largest of its fractions
    of the three limits: bumps when ``max_bumps`` is nearer (the tiny
    scene's main job stops at 40 bumps, far from 50 ejections), ejections
    or travel otherwise; 1 once it has stopped, so a run ends at 100 %."""
    from jaxdig._engine.progress import stop_fraction

    s = TINY.replace({"stop.max_bumps": 40, "stop.max_ejections": 50, "stop.max_travel": 1.0})
    d = s.digger.diameter
    f = stop_fraction(s, n_eject=[23, 25, 0, 2], bumps=[20, 10, 10, 40],
                      travel=[0.0, 0.1 * d, 0.75 * d, 0.0], stopped=[0, 0, 0, 1])
    np.testing.assert_allclose(f, [0.5, 0.5, 0.75, 1.0])
    assert stop_fraction(s, [0], [10 ** 6], [0.0], [0]).tolist() == [1.0]   # clipped


def test_an_interruption_crosses_a_process_boundary_with_its_signal():
    """A worker stopped by a signal ends its task with ``Interrupted``, which
    the pool carries back pickled: it must arrive as itself, a
    KeyboardInterrupt with the same signal, so the parent reports an
    interruption (exit 128 + the signal), not a failed realisation."""
    import pickle
    import signal

    from jaxdig._engine.progress import Interrupted

    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        back = pickle.loads(pickle.dumps(Interrupted(signum)))
        assert type(back) is Interrupted and isinstance(back, KeyboardInterrupt)
        assert back.signum == signum and str(back) == signal.Signals(signum).name


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_bad_worker_count_is_refused(workers):
    with pytest.raises(ValueError, match="workers"):
        run(TINY, 2, seed=0, max_bumps=1, workers=workers)


def test_seeds_differ(ensemble):
    other = run(TINY, 4, seed=1, max_bumps=2)
    assert not np.allclose(other.initial_positions.values, ensemble.initial_positions.values)


def test_netcdf_round_trip(ensemble, tmp_path):
    path = results.save(ensemble, tmp_path / "run.nc")
    back = results.load(path)
    for name in ensemble.data_vars:
        assert np.array_equal(back[name].values, ensemble[name].values,
                              equal_nan=back[name].dtype.kind == "f"), name
    assert results.scene_of(back) == TINY.replace({"stop.max_bumps": BUMPS})


def test_resume_equals_uninterrupted(ensemble, tmp_path):
    scene = TINY.replace({"stop.max_bumps": BUMPS, "numerics.chunk_steps": 1000})
    engine = Engine(scene, [0, 1, 2, 3], seed=0)
    state = engine.initial_state()
    for _ in range(3):
        state = engine.advance(state)
    ckpt = tmp_path / "run.ckpt"
    results.save_checkpoint(ckpt, *engine.checkpoint_arrays(state))
    resumed = run(scene, 4, seed=0, checkpoint=ckpt, resume=True)
    straight = run(scene, 4, seed=0)
    for name in ("digger_position", "relax_steps", "final_positions", "n_push", "pe"):
        assert np.array_equal(resumed[name].values, straight[name].values, equal_nan=True), name
    # a smaller chunk does not change the physics
    np.testing.assert_array_equal(straight.digger_position.values, ensemble.digger_position.values)


def test_a_checkpoint_of_another_state_layout_is_refused(tmp_path):
    """A checkpoint whose lane arrays are not this version's state (one
    missing, one too many, one of another shape: written by another jaxdig,
    e.g. before the neighbour list tracked the digger) is refused with one
    line that says so; a matching one restores."""
    from jaxdig.errors import JaxdigError

    engine = Engine(TINY, [0, 1], seed=0)
    arrays, meta = engine.checkpoint_arrays(engine.initial_state())
    lanes = sorted(k for k in arrays if k.startswith("lane_"))
    assert engine.restore(dict(arrays), meta).capacity == meta["capacity"]
    fewer = {k: v for k, v in arrays.items() if k != lanes[3]}
    more = {**arrays, f"lane_{len(lanes):03d}": np.zeros(2)}
    other = {**arrays, lanes[0]: np.zeros(np.shape(arrays[lanes[0]]) + (3,))}
    for bad in (fewer, more, other):
        with pytest.raises(JaxdigError, match="state layout") as info:
            engine.restore(bad, meta)
        assert "\n" not in str(info.value)


def test_a_chunk_takes_the_scenes_step_budget_without_recompiling():
    """``numerics.chunk_steps`` is traced: two budgets, one program (the
    traced-values test), and each chunk stops at its own budget."""
    from jaxdig._engine.program import make_program

    done = {}
    for budget in (300, 700):
        scene = TINY.replace({"numerics.chunk_steps": budget})
        assert make_program(scene) is make_program(TINY)
        engine = Engine(scene, [0, 1], seed=0)
        lanes = engine.advance(engine.initial_state()).lanes
        done[budget] = np.asarray(lanes.total_steps)
        assert np.all(done[budget] <= budget) and np.all(done[budget] > budget // 2), done
    assert np.all(done[700] > done[300])


def test_resume_refuses_a_checkpoint_of_another_run(tmp_path):
    scene = TINY.replace({"stop.max_bumps": 2})
    ckpt = tmp_path / "a.ckpt"
    run(scene, 1, checkpoint=ckpt)
    with pytest.raises(jaxdig.errors.JaxdigError, match="another run"):
        run(scene, 1, seed=5, checkpoint=ckpt, resume=True)


@pytest.mark.slow  # CI time: the default suite stays under 10 minutes (README, Quick start)
def test_neighbour_overflow_recovers_to_the_same_result(ensemble):
    ds = run(TINY, 4, seed=0, max_bumps=BUMPS, capacity=2)
    assert np.all(ds.status.values == Status.MAX_BUMPS)
    assert np.array_equal(ds.n_push.values, ensemble.n_push.values)
    np.testing.assert_allclose(ds.digger_position.values, ensemble.digger_position.values,
                               rtol=0, atol=1e-9)


# --- the hybrid relaxer inside the engine ----------------------------------

def test_engine_with_hybrid_relaxer_matches_damped_dynamics_and_saves_steps():
    """The engine runs the hybrid relaxer (damped dynamics, then FIRE below
    ``relax.switch``) lane by lane: the first push relaxes to the damped
    dynamics' digger position within the overlap left at the switch, with
    far fewer steps. (Later bumps drift apart: the protocol amplifies small
    differences, which is why benchmarks/accuracy_cost.py compares one-bump
    errors from common pre-bump states.)"""
    base = TINY.replace({"relax.tol_pe": 1e-11, "relax.tol_ke": 1e-11})
    verlet = run(base, 2, seed=3, max_bumps=2)
    switch = 1e-8
    hybrid = run(base.replace({"relax.method": "hybrid", "relax.switch": switch}), 2, seed=3,
                 max_bumps=2)
    for ds in (verlet, hybrid):
        assert np.all(np.isfinite(ds.digger_position.isel(bump=slice(0, 2)).values))
        assert np.all(ds.relax_status.isel(bump=slice(0, 2)).values == Status.RUNNING)
    err = np.linalg.norm((hybrid.digger_position - verlet.digger_position).isel(bump=1).values, axis=-1)
    assert np.all(err < math.sqrt(2 * switch * (TINY.n_grains + 1)))
    steps_v = verlet.relax_steps.isel(bump=1).values
    steps_h = hybrid.relax_steps.isel(bump=1).values
    assert np.all(steps_h < 0.7 * steps_v)


def test_run_time_estimate_from_a_timed_chunk():
    """The estimate ``jaxdig run`` prints after its first timed chunk:
    expected bumps (Table I's count for a paper preset's name, else the stop
    rule's max_bumps) x steps per bump so far x the chunk's wall time per
    realisation-step x realisations."""
    from jaxdig._engine.progress import EXPECTED_BUMPS, estimate

    scene = TINY.replace({"stop.max_bumps": 50})   # traced: shares TINY's program
    engine = Engine(scene, [0, 1], seed=0)
    s1 = engine.advance(engine.initial_state())
    s2 = engine.advance(s1)
    args = (np.asarray(s1.lanes.total_steps), np.asarray(s2.lanes.total_steps),
            np.asarray(s2.lanes.bump), s2.wall_time - s1.wall_time, 2)
    e = estimate(scene, *args)
    steps = float(np.sum(s2.lanes.total_steps) - np.sum(s1.lanes.total_steps))
    assert steps > 0
    assert e.us_per_step * 1e-6 * steps == pytest.approx(s2.wall_time - s1.wall_time, rel=1e-9)
    assert e.bumps == 50
    assert e.steps_per_bump == pytest.approx(float(np.sum(s2.lanes.total_steps))
                                             / float(np.sum(s2.lanes.bump)))
    assert e.seconds == pytest.approx(50 * e.steps_per_bump * e.us_per_step * 1e-6 * 2)
    assert "estimate" in str(e) and "per realisation-step" in str(e)
    paper = scene.replace({"name": "paper-0.762", "stop.max_bumps": 10 ** 6})
    assert estimate(paper, *args).bumps == EXPECTED_BUMPS["paper-0.762"]
