"""Hard cases stay numerically stable (issue 6).

Each case ends with no NaN or Inf anywhere in its results (padding and the
documented no-push NaNs aside) and with the status it should have:

- packing fractions 0.30 and 0.762 relax; 0.84 and 0.88 are jammed in the
  tiny box, so their relaxations stop on the step limit;
- coincident grains, a grain at the digger's centre, grains beyond the walls,
  the digger pushed into a wall and into a corner;
- a periodic scene crossed many times, its digger trajectory continuous;
- the time step below the stability edge (results converge as it shrinks)
  and beyond it (the lane stops as ``diverged``, the others and every bump
  already recorded are kept, bit for bit);
- a neighbour list overflowing mid-run (identical results after recovery);
- float32 against float64 (the drift is printed) and the float32 floor.

Every engine case runs the tiny scene (``BASE``, changed only in traced
values) with two lanes, so they share one compiled program; the periodic,
float32 and small-capacity cases compile one more each. The phi cases use
:func:`jaxdig.relax.relax` on hand-made or FIRE-grown states, which compiles
far faster than the engine. The paper-scene versions are marked ``slow``.
The neighbour-overflow case drives the internal engine (``jaxdig._engine``)
chunk by chunk, which ``jaxdig.run`` does not expose.

Run with ``-s`` to see the lines marked ``MATRIX``: case, values, status.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import jaxdig
from jaxdig import results
import jax
from jaxdig.api import run
from jaxdig._engine.driver import Engine
from jaxdig.packing import Packings, make_packings
from jaxdig.physics import overflowed
from jaxdig.physics.neighbors import grow_capacity
from jaxdig.relax import relax
from jaxdig.status import STOP_REASONS, Status

from _compare import assert_same_datasets  # (tests/_compare.py)

TINY = jaxdig.preset("tiny")
LANES = 2
BUMPS = 6
BASE = TINY.replace({"stop.max_bumps": BUMPS})
L, W = TINY.box
R = TINY.digger.diameter / 2
OK = (Status.MAX_EJECTIONS, Status.MAX_TRAVEL, Status.MAX_BUMPS)
# float variables that are NaN by design on bumps that made no push
NO_PUSH_NAN = ("resistance_force", "resistance_abs")


def _matrix(case: str, values: str, status) -> None:
    """One row of the hard-case matrix (printed once the case has passed
    its checks, so with no NaN or Inf)."""
    names = status if isinstance(status, str) else ", ".join(
        sorted({STOP_REASONS.get(int(s), str(int(s))) if int(s) else "converged"
                for s in np.ravel(status)}))
    print(f"\nMATRIX | {case} | {values} | {names} | NaN/Inf: none")


# --------------------------------------------------------------------------
# states and checks
# --------------------------------------------------------------------------

def _placement(scene, seed, n=None):
    """Grain centres drawn uniformly in the box outside the digger, overlaps
    allowed (small grains first, as make_packings lists them)."""
    rng = np.random.default_rng(seed)
    n = scene.n_grains if n is None else n
    diam = np.where(np.arange(n) < int(round(scene.grains.small_fraction * n)), 1.0,
                    scene.grains.size_ratio)
    (lx, ly), x0 = scene.box, np.asarray(scene.digger_start)
    pos = np.empty((n, 2))
    for i, d in enumerate(diam):
        while True:
            p = rng.uniform([d / 2, d / 2], [lx - d / 2, ly - d / 2])
            if np.linalg.norm(p - x0) > scene.digger.diameter / 2 + d / 2:
                break
        pos[i] = p
    return pos, diam


def _max_overlap(scene, pos, diam, dpos, carved=False):
    """Largest overlap [lanes] over grain pairs, grain-wall and grain-digger
    contacts (docs/model.md §3-4), minimum image if periodic. The digger is its full
    disk (as in Packings.max_overlap), or with ``carved`` what the relaxed
    forces see: contact radius R - s in the strip in front, and the mirror
    walls inside the recess square."""
    box = np.asarray(scene.box)
    e = np.asarray(scene.heading_vector)
    s = scene.digger.recess
    out = []
    for p, d, x in zip(pos, diam, dpos):
        dr = p[:, None] - p[None]
        rel = p - x
        if scene.periodic:
            dr -= box * np.round(dr / box)
            rel -= box * np.round(rel / box)
        gap = 0.5 * (d[:, None] + d[None]) - np.linalg.norm(dr, axis=-1)
        np.fill_diagonal(gap, -np.inf)
        worst = [gap.max()]
        if not scene.periodic:
            worst.append(np.max(d[:, None] / 2 - np.minimum(p, box - p)))
        radius = np.full(len(d), R)
        if carved:
            xp, yp = rel @ e, rel @ np.array([-e[1], e[0]])
            strip = (xp >= R - s) & (np.abs(yp) <= s / 2)
            radius = np.where(strip, R - s, R)
            square = strip & (xp <= R)
            for h in (xp - (R - s), s / 2 - yp, yp + s / 2):
                worst.append(np.max(np.where(square, d / 2 - h, 0.0)))
        worst.append(np.max(radius + d / 2 - np.linalg.norm(rel, axis=-1)))
        out.append(max(0.0, *worst))
    return np.array(out)


def _packings(pos, diam, dpos, scene=TINY):
    pos, diam, dpos = (np.asarray(a, np.float64) for a in (pos, diam, dpos))
    pk = Packings.from_arrays(pos, diam, dpos, scene)
    return pk._replace(max_overlap=_max_overlap(scene, pos, diam, dpos))


def assert_clean(ds):
    """No NaN or Inf anywhere except padding (bumps beyond n_bumps) and the
    resistance force of bumps that made no push; every code a known one."""
    valid = (ds.bump < ds.n_bumps).transpose("realisation", "bump").values
    pushed = valid & (ds.bump_kind.values == results.BUMP_PUSH)
    for name, var in ds.data_vars.items():
        a = var.values
        if var.dtype.kind != "f":
            continue
        if var.dims[:2] == ("realisation", "bump"):
            a = a[pushed] if name in NO_PUSH_NAN else a[valid]
        assert np.all(np.isfinite(a)), f"{name} holds NaN or Inf"
    assert set(np.unique(ds.status.values)) <= set(STOP_REASONS)
    assert set(np.unique(ds.relax_status.values[valid])) <= set(STOP_REASONS)
    assert not np.any(ds.status.values == Status.RUNNING)


def _overlap_bound(scene):
    """The largest overlap a relaxed state can keep: each contact's energy
    eps/2 (delta/d)^2 is at most the total, (N + 1) tol_pe, with d at most
    the digger's contact diameter."""
    n = scene.n_grains + 1
    return (R + scene.grains.size_ratio / 2) * math.sqrt(2 * n * scene.relax.tol_pe)


# --------------------------------------------------------------------------
# shared states
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def base():
    """Two relaxed tiny packings (random placements relaxed to 1e-12):
    positions [2, N, 2], diameters [2, N], digger positions [2, 2]."""
    scene = TINY.replace({"relax.tol_pe": 1e-12, "relax.tol_ke": 1e-12,
                          "relax.max_steps": 400_000})
    pos, diam, dpos = [], [], []
    for seed in range(LANES):
        p, d = _placement(TINY, seed)
        r = relax(scene, p, d, TINY.digger_start)
        assert int(r.status) == Status.RUNNING, "the base packing did not relax"
        pos.append(np.asarray(r.dyn.pos))
        diam.append(d)
        dpos.append(np.asarray(r.dyn.dpos))
    return np.stack(pos), np.stack(diam), np.stack(dpos)


@pytest.fixture(scope="module")
def reference(base):
    """The base packings run for BUMPS bumps: what the other cases compare to."""
    ds = run(BASE, LANES, packings=_packings(*base))
    assert_clean(ds)
    assert np.all(ds.status.values == Status.MAX_BUMPS)
    return ds


# --------------------------------------------------------------------------
# packing fraction
# --------------------------------------------------------------------------

def _relax_case(scene, pos, diam, dpos):
    r = relax(scene, pos, diam, dpos)
    for name in ("pos", "vel", "dpos", "dvel", "pe", "ke"):
        assert np.all(np.isfinite(np.asarray(getattr(r.dyn, name)))), name
    return r


PHI_CASES = [
    # phi, max_steps, how the state is made, expected status of the
    # relaxation of the packing and of the one after a push
    pytest.param(0.30, 20_000, "placed", Status.RUNNING, id="phi0.3"),
    pytest.param(0.762, 20_000, "grown", Status.RUNNING, id="phi0.762"),
    # (each phi is its own grain count, so its own compiles; 0.88 is the
    # jammed case by default: CI time)
    pytest.param(0.84, 2_000, "placed", Status.STEP_LIMIT, marks=pytest.mark.slow, id="phi0.84"),
    pytest.param(0.88, 2_000, "placed", Status.STEP_LIMIT, id="phi0.88"),
]


@pytest.mark.parametrize("phi, max_steps, made, expected", PHI_CASES)
def test_packing_fraction(phi, max_steps, made, expected):
    """Relax a packing at phi, push the digger by 0.5 d_s, relax again.
    Below jamming both relaxations converge; at 0.84 and 0.88 the tiny box
    is jammed, overlaps cannot vanish, and both stop on ``relax.max_steps``
    (status step_limit) with the mean energy above tolerance, finite."""
    scene = TINY.replace({"grains.phi": phi, "relax.max_steps": max_steps})
    if made == "grown":
        pk = make_packings(scene.replace({"grains.minimizer": "fire"}), indices=[0])
        pos, diam, dpos = pk.positions[0], pk.diameters[0], pk.digger_position[0]
    else:
        pos, diam = _placement(scene, 0)
        dpos = np.asarray(scene.digger_start)
    first = _relax_case(scene, pos, diam, dpos)
    pushed = np.asarray(first.dyn.dpos) + 0.5 * np.asarray(scene.heading_vector)
    second = _relax_case(scene, np.asarray(first.dyn.pos), diam, pushed)
    for r in (first, second):
        assert int(r.status) == expected
        if expected == Status.STEP_LIMIT:
            assert int(r.steps) == max_steps
            assert float(r.dyn.pe) > scene.relax.tol_pe
        else:
            assert float(r.dyn.pe) < scene.relax.tol_pe and float(r.dyn.ke) < scene.relax.tol_ke
    assert int(second.steps) > 0
    _matrix(f"phi {phi}", f"tiny box, N = {scene.n_grains}, {made}, max_steps {max_steps}",
            [int(first.status), int(second.status)])


# --------------------------------------------------------------------------
# awkward placements
# --------------------------------------------------------------------------

def _final_overlaps_small(ds, scene):
    pos, diam, dpos = (ds[n].values for n in ("final_positions", "diameters",
                                              "final_digger_position"))
    assert np.all(_max_overlap(scene, pos, diam, dpos, carved=True) < _overlap_bound(scene))


def test_coincident_grains(base):
    """Two grains on exactly the same spot (lane 0), three (lane 1): the
    fallback normal separates them, nothing becomes NaN."""
    pos, diam, dpos = (a.copy() for a in base)
    pos[0, 1] = pos[0, 0]
    n_small = int(np.sum(diam[1] == 1.0))
    pos[1, n_small] = pos[1, 0]
    pos[1, n_small + 1] = pos[1, 0]
    ds = run(BASE, LANES, packings=_packings(pos, diam, dpos))
    assert_clean(ds)
    assert np.all(ds.status.values == Status.MAX_BUMPS)
    _final_overlaps_small(ds, BASE)
    _matrix("coincident grains", "2 grains (lane 0), 3 grains (lane 1) on one spot", ds.status)


def test_grain_at_the_digger_centre(base):
    """A small (lane 0) and a large (lane 1) grain at the digger's centre are
    pushed out along the heading and the run goes on."""
    pos, diam, dpos = (a.copy() for a in base)
    pos[0, 0] = dpos[0]
    pos[1, -1] = dpos[1]
    ds = run(BASE, LANES, packings=_packings(pos, diam, dpos))
    assert_clean(ds)
    assert np.all(ds.status.values == Status.MAX_BUMPS)
    _final_overlaps_small(ds, BASE)
    _matrix("grain at the digger centre", "small (lane 0) and large (lane 1) grain", ds.status)


def test_grains_beyond_the_walls(base):
    """Grain centres outside the box, overlapping a wall by more than their
    radius (up to 3 d_s beyond it): the walls push them back inside."""
    pos, diam, dpos = (a.copy() for a in base)
    pos[0, :4] = [[-0.3, 5.0], [L + 0.2, 3.0], [4.0, -0.4], [-0.2, W + 0.3]]
    pos[1, 0], pos[1, -1] = [-3.0, 5.0], [10.0, W + 2.5]
    ds = run(BASE, LANES, packings=_packings(pos, diam, dpos))
    assert_clean(ds)
    assert np.all(ds.status.values == Status.MAX_BUMPS)
    _final_overlaps_small(ds, BASE)
    _matrix("grains beyond the walls", "centres up to 3 d_s outside the box", ds.status)


@pytest.mark.parametrize("where, heading", [("wall", 180.0), ("corner", -135.0)])
def test_digger_pushed_into_a_wall(base, where, heading):
    """Heading at the left wall (or the lower left corner), large pushes and
    no stop but the bump count: the digger clears the grains in its way,
    reaches the wall and is held there by it, never through it."""
    scene = BASE.replace({"digger.heading": heading, "protocol.sigma": 0.05,
                          "stop.max_bumps": 24, "stop.max_ejections": 10 ** 6,
                          "stop.max_travel": 100.0})
    ds = run(scene, LANES, packings=_packings(*base))
    assert_clean(ds)
    assert np.all(ds.status.values == Status.MAX_BUMPS)
    valid = (ds.bump < ds.n_bumps).transpose("realisation", "bump").values
    track = ds.digger_position.values[valid]
    slack = _overlap_bound(scene)
    assert track[:, 0].min() >= R - slack
    assert track[:, 1].min() >= R - slack
    final = ds.final_digger_position.values
    assert np.all(final[:, 0] < R + 0.05), "the digger did not reach the wall"
    if where == "corner":
        assert np.any(final[:, 1] < R + 0.05), "no digger reached the corner"
    _final_overlaps_small(ds, scene)
    _matrix(f"digger pushed into a {where}", f"heading {heading:g}, sigma 0.05, 24 bumps",
            ds.status)


# --------------------------------------------------------------------------
# the paper's drag read in its program's units: underdamped, coasting
# --------------------------------------------------------------------------

def test_hard_cases_at_the_papers_drag(base):
    """At mu = 5/30 (underdamped: the digger rebounds and flies) with the
    paper presets' relaxer (``PAPER_PROGRAM``'s relax fields: damped Verlet
    at dt 0.6, the flights taken exactly, ``relax.coast``): two
    coincident grains and a grain at the digger's centre (first run), grains
    up to 3 d_s beyond the walls (second), and the digger pushed into the
    left wall (third) all end at the bump limit with no NaN, the grains
    pushed apart, the digger reaching the wall and never through it. The three runs differ in
    traced values only: one program."""
    presets_relaxer = {k: v for k, v in jaxdig.PAPER_PROGRAM.items() if k.startswith("relax.")}
    assert presets_relaxer["relax.coast"] and presets_relaxer["relax.method"] == "verlet"
    low = BASE.replace({"contact.mu": 1 / 6, **presets_relaxer,
                        "relax.tol_pe": 1e-10, "relax.tol_ke": 1e-10,
                        "relax.max_steps": 400_000})
    pos, diam, dpos = (a.copy() for a in base)
    pos[0, 1] = pos[0, 0]
    pos[1, -1] = dpos[1]
    first = run(low, LANES, packings=_packings(pos, diam, dpos))
    pos, diam, dpos = (a.copy() for a in base)
    pos[0, :4] = [[-0.3, 5.0], [L + 0.2, 3.0], [4.0, -0.4], [-0.2, W + 0.3]]
    pos[1, 0], pos[1, -1] = [-3.0, 5.0], [10.0, W + 2.5]
    second = run(low, LANES, packings=_packings(pos, diam, dpos))
    wall = low.replace({"digger.heading": 180.0, "protocol.sigma": 0.05, "stop.max_bumps": 24,
                        "stop.max_ejections": 10 ** 6, "stop.max_travel": 100.0})
    third = run(wall, LANES, packings=_packings(*base))
    for ds, scene in ((first, low), (second, low), (third, wall)):
        assert_clean(ds)
        assert np.all(ds.status.values == Status.MAX_BUMPS)
        _final_overlaps_small(ds, scene)
    valid = (third.bump < third.n_bumps).transpose("realisation", "bump").values
    track = third.digger_position.values[valid][:, 0]
    # it reaches the wall and never passes it (at this drag it bounces off)
    assert R - _overlap_bound(wall) <= track.min() < R + 0.05
    _matrix("mu 5/30, coasting", "coincident grains, a grain at the centre, grains beyond "
            "the walls, the digger into the wall", np.concatenate(
                [ds.status.values for ds in (first, second, third)]))


# --------------------------------------------------------------------------
# periodic boundaries
# --------------------------------------------------------------------------

def test_periodic_scene_crossed_many_times():
    """A loose periodic scene (30 grains) with large pushes at 20 degrees:
    the digger crosses the boundaries at least five times, in x and in y,
    grains cross too; the unwrapped trajectory has no jump, and the travel
    is its heading component."""
    scene = TINY.replace({"container.boundary": "periodic", "grains.count": 30,
                          "protocol.sigma": 0.08, "digger.heading": 20.0,
                          "stop.max_bumps": 60, "stop.max_ejections": 10 ** 6,
                          "stop.max_travel": 1000.0})
    placed = [_placement(scene, 10 + k) for k in range(LANES)]
    pk = _packings([p for p, _ in placed], [d for _, d in placed],
                   np.tile(scene.digger_start, (LANES, 1)), scene)
    ds = run(scene, LANES, packings=pk)
    assert_clean(ds)
    assert np.all(ds.status.values == Status.MAX_BUMPS)
    track = ds.digger_position.values                        # [R, B, 2], unwrapped
    steps = np.diff(track, axis=1)
    # every step is its own minimum image: nothing was wrapped
    assert np.all(np.abs(steps) < np.asarray(scene.box) / 2)
    # and it is the push (lab frame) plus a recoil of a few d_s at most
    e = np.asarray(scene.heading_vector)
    push = ds.push_displacement.values[:, 1:]
    lab = push[..., :1] * e + push[..., 1:] * np.array([-e[1], e[0]])
    assert np.linalg.norm(steps - lab, axis=-1).max() < 5.0
    images = np.floor(track / np.asarray(scene.box))
    crossings = np.abs(np.diff(images, axis=1)).sum(axis=1)  # [R, 2]
    assert np.all(crossings >= 1) and np.all(crossings.sum(axis=1) >= 5), crossings
    moved = ds.final_digger_position.values - ds.initial_digger_position.values
    np.testing.assert_allclose(ds.travel.values, moved @ np.asarray(scene.heading_vector),
                               rtol=1e-12)
    grain_images = np.floor(ds.final_positions.values / np.asarray(scene.box))
    assert np.all(np.sum(np.any(grain_images != 0, axis=-1), axis=-1) >= 5)
    _final_overlaps_small(ds, scene)
    _matrix("periodic, many crossings",
            f"30 grains, sigma 0.08, heading 20, 60 bumps; digger crossings x/y "
            f"{crossings[:, 0].tolist()}/{crossings[:, 1].tolist()}", ds.status)


# --------------------------------------------------------------------------
# the time step
# --------------------------------------------------------------------------

#: The explicit base drag -mu v on a small grain (mass 1) is stable only for
#: dt < 2 m_s / mu (one-eval Verlet: the half-step velocity is multiplied by
#: 1 - mu dt / m each step). With the model's mu = 5 that is dt = 0.4, below
#: the contact limit (~1.4 for eps = 1).
DT_EDGE = 2.0 / TINY.contact.mu


def test_results_converge_as_dt_shrinks(base):
    """Bump 0 and one push, relaxed to 1e-12 at dt = 0.35 (just below the
    edge), 0.2, 0.1 and 0.05: all converge, and the relaxed digger positions
    approach each other as dt halves."""
    pos, diam, dpos = base
    pk = _packings(pos[[0, 0]], diam[[0, 0]], dpos[[0, 0]])   # two pushes of one packing
    tracks = {}
    for dt in (0.35, 0.2, 0.1, 0.05):
        assert dt < DT_EDGE
        scene = BASE.replace({"relax.dt": dt, "relax.tol_pe": 1e-12, "relax.tol_ke": 1e-12,
                              "stop.max_bumps": 2})
        assert scene.stability_problem() is None
        ds = run(scene, LANES, packings=pk)
        assert_clean(ds)
        assert np.all(ds.status.values == Status.MAX_BUMPS)
        assert np.all(ds.bump_kind.values[:, 1] == results.BUMP_PUSH)
        tracks[dt] = ds.digger_position.values[:, 1]
    diffs = [np.abs(tracks[a] - tracks[b]).max() for a, b in ((0.2, 0.1), (0.1, 0.05))]
    print(f"\ndt convergence: |x(0.2) - x(0.1)| = {diffs[0]:.2e}, "
          f"|x(0.1) - x(0.05)| = {diffs[1]:.2e} d_s")
    assert diffs[1] < diffs[0] and diffs[1] < 1e-3
    _matrix("dt below the edge", "dt 0.35, 0.2, 0.1, 0.05 (edge 0.4)", "max_bumps")


@pytest.mark.parametrize("bad_dt", [0.45, 10.0])
def test_dt_beyond_the_edge_stops_only_that_lane(base, reference, bad_dt):
    """After one chunk at the tiny preset's dt, lane 1 alone gets a time
    step beyond the edge (a traced value): its energy blows up, the engine
    stops it as ``diverged`` with every value finite, keeps the bumps it had
    recorded, and lane 0 ends bit for bit as in the reference run."""
    engine = Engine(BASE, list(range(LANES)), packings=_packings(*base))
    state = engine.advance(engine.initial_state())
    kept = len(np.concatenate(state.records["bump"][1]))
    assert kept >= 1 and int(state.lanes.status[1]) == Status.RUNNING
    engine.params = engine.params._replace(dt=engine.params.dt.at[1].set(bad_dt))
    while engine.running(state):
        state = engine.advance(state)
    ds = results.to_dataset(engine.record(state), BASE, seed=0)
    assert_clean(ds)
    assert int(ds.status[1]) == Status.DIVERGED
    assert int(ds.relax_status[1, int(ds.n_bumps[1]) - 1]) == Status.DIVERGED
    assert_same_datasets(ds.isel(realisation=[0]), reference.isel(realisation=[0]))
    before = {n: ds[n].values[1, :kept] for n in ("digger_position", "relax_steps", "pe", "n_push")}
    for name, values in before.items():
        assert np.array_equal(values, reference[name].values[1, :kept], equal_nan=True), name
    _matrix("dt beyond the edge", f"lane 1 switched to dt {bad_dt:g} (edge 0.4), lane 0 at 0.1",
            ds.status)


def test_whole_ensemble_beyond_the_edge(base):
    """Every lane at dt = 0.5 from the start: bump 0 (already relaxed)
    converges, the first push diverges; status diverged, all finite."""
    # the run warns up front that the step is past the edge (Scene.stability_problem)
    with pytest.warns(RuntimeWarning, match=r"relax.dt = 0.5 with contact.mu = 5: .* 2.5"):
        ds = run(BASE.replace({"relax.dt": 0.5}), LANES, packings=_packings(*base))
    assert_clean(ds)
    assert np.all(ds.status.values == Status.DIVERGED)
    assert np.all(ds.relax_status.values[:, 0] == Status.RUNNING)
    _matrix("dt beyond the edge, all lanes", "dt 0.5 (edge 0.4)", ds.status)


# --------------------------------------------------------------------------
# neighbour lists
# --------------------------------------------------------------------------

def test_neighbour_overflow_mid_run_recovers_identically(base, reference):
    """After one chunk the lanes' lists are rebuilt with two thirds of the
    default capacity, fewer slots than the packing needs: the next chunk
    overflows, the engine grows the lists (by half, back to about the
    default), repeats the chunk, and the run ends bit for bit as the one
    that always had room, but for the potential energy: the pruned list's
    slots are grown too, to another count than the default's, and its
    energy, a sum over those slots, is reduced in another order (to
    rounding; the forces, a scatter in the list's order, bit for bit)."""
    engine = Engine(BASE, list(range(LANES)), packings=_packings(*base))
    default = engine.capacity
    state = engine.advance(engine.initial_state())
    assert state.capacity == default
    small_capacity = (default - 1) * 2 // 3          # 10 -> 6 for a dense list
    small = engine.with_capacity(state.lanes, small_capacity)
    assert bool(np.any(jax.vmap(overflowed)(small.nbrs)))   # too few slots
    state = state._replace(lanes=small, capacity=small_capacity)
    while engine.running(state):
        state = engine.advance(state)
    assert state.capacity == grow_capacity(small_capacity)
    ds = results.to_dataset(engine.record(state), BASE, seed=0)
    assert_clean(ds)
    assert_same_datasets(ds, reference, skip=("wall_time", "pe"))
    np.testing.assert_allclose(ds.pe.values, reference.pe.values, rtol=1e-13, atol=0)
    _matrix("neighbour overflow mid-run", "lists cut to 6 slots, grown back to 10", ds.status)


# --------------------------------------------------------------------------
# float32
# --------------------------------------------------------------------------

def _push_table(ds):
    """Each lane's pushes in the order they were drawn, [R, P, 2] in the
    heading frame: the ``push_table`` that replays them."""
    kinds = ds.bump_kind.values
    rows = [ds.push_displacement.values[r][kinds[r] == results.BUMP_PUSH] for r in range(len(kinds))]
    table = np.zeros((len(rows), max(len(x) for x in rows), 2))
    for r, x in enumerate(rows):
        table[r, :len(x)] = x
    return table


F32 = BASE.replace({"numerics.dtype": "float32"})


def test_float32_against_float64(base, reference):
    """The reference run replayed in float32 (the same packings and the same
    pushes, through ``push_table``: float32 draws of the random stream are
    other numbers). Both are finite and end on the stop rule; the digger
    positions agree after the first push to within what the tolerance
    leaves open (~5e-3 d_s; measured 2e-4 and 2e-3) and drift apart bump by
    bump (printed). float32 reaches tiny's tolerance 1e-7."""
    ds = run(F32, LANES, packings=_packings(*base), push_table=_push_table(reference))
    assert_clean(ds)
    assert np.all(ds.status.values == Status.MAX_BUMPS)
    drift = np.abs(ds.digger_position.values - reference.digger_position.values).max(axis=-1)
    same = np.cumprod(ds.bump_kind.values == reference.bump_kind.values, axis=1) > 0
    print("\nfloat32 - float64 relaxed digger position per bump (d_s; * = bump kinds differ "
          "from here on):")
    for r in range(LANES):
        print(f"  lane {r}: " + " ".join(f"{x:.1e}{'' if ok else '*'}"
                                         for x, ok in zip(drift[r], same[r])))
    assert np.all(same[:, :2])
    # a relaxation stops once KE < tol_ke, the digger still creeping at
    # v ~ sqrt(2 (N + 1) tol_ke / m_d): it would go on by about v m_d / mu,
    # so two correct runs may stop that far apart
    n, m_d = BASE.n_grains + 1, BASE.digger_mass
    open_by_tolerance = math.sqrt(2 * n * BASE.relax.tol_ke * m_d) / BASE.contact.mu
    assert drift[:, 0].max() < 1e-5
    assert drift[:, 1].max() < open_by_tolerance
    _matrix("float32 vs float64", f"same pushes; drift after bump 1: {drift[:, 1].max():.1e} d_s, "
            f"after bump {BUMPS - 1}: {drift[:, -1].max():.1e} d_s", ds.status)


def test_float32_tolerance_floor(base, reference):
    """Below Scene.float32_pe_floor (1.4e-8 on tiny) a float32 relaxation
    stalls and stops on the step limit, which is why ``jaxdig run`` refuses
    such a scene; the same tolerance in float64 converges."""
    low = {"relax.tol_pe": 1e-10, "relax.tol_ke": 1e-10, "stop.max_bumps": 2}
    scene = F32.replace({**low, "relax.max_steps": 20_000})
    assert scene.float32_pe_floor() > 1e-10
    assert "relax.tol_pe" in scene.precision_problem()
    ds = run(scene, LANES, packings=_packings(*base), push_table=_push_table(reference))
    assert_clean(ds)
    assert np.all(ds.status.values == Status.STEP_LIMIT)
    f64 = run(BASE.replace({**low, "relax.max_steps": 400_000}), LANES, packings=_packings(*base))
    assert np.all(f64.status.values == Status.MAX_BUMPS)
    _matrix("float32 below its floor", "tol_pe 1e-10 < floor 1.4e-8, max_steps 20000", ds.status)


# --------------------------------------------------------------------------
# the paper's scenes (slow)
# --------------------------------------------------------------------------

# SPEC's reading of the paper's scene (mu = 5, the 30 x 20.556 box, the
# hybrid), where these cases' edges (dt 0.4: 2 m_s / mu) were set
PAPER = jaxdig.preset("paper-0.762").replace(jaxdig.SPEC_READING)
# looser than the paper's 1e-12 so that a bump takes seconds, not minutes
QUICK = {"relax.tol_pe": 1e-9, "relax.tol_ke": 1e-9, "relax.max_steps": 100_000}


def _paper_run(scene, realisations=LANES, **kwargs):
    ds = run(scene, realisations, seed=0, **kwargs)
    assert_clean(ds)
    return ds


@pytest.mark.slow
@pytest.mark.parametrize("phi, expected", [
    (0.30, OK), (0.762, OK), (0.84, OK + (Status.STEP_LIMIT,)), (0.88, (Status.STEP_LIMIT,))])
def test_paper_packing_fraction(phi, expected):
    """The paper's box at each phi, packed by make_packings (its default
    L-BFGS growth), three bumps through the engine."""
    scene = PAPER.replace({**QUICK, "grains.phi": phi, "stop.max_bumps": 3})
    ds = _paper_run(scene)
    assert set(ds.status.values.tolist()) <= set(expected)
    _matrix(f"paper phi {phi}", f"N = {scene.n_grains}, 3 bumps, tol 1e-9, max_steps 100000",
            ds.status)


@pytest.mark.slow
def test_paper_periodic_crossing():
    """paper-0.762-pbc with the digger starting by the corner of the box: it
    crosses both boundaries; the unwrapped trajectory has no jump."""
    base_pbc = jaxdig.preset("paper-0.762-pbc")
    lx, ly = base_pbc.box
    scene = base_pbc.replace({**QUICK, "digger.start": [lx - 0.05, ly - 0.05],
                              "digger.heading": 30.0, "protocol.sigma": 0.02,
                              "stop.max_bumps": 12, "stop.max_ejections": 10 ** 6,
                              "stop.max_travel": 100.0})
    ds = _paper_run(scene)
    track = ds.digger_position.values
    assert not np.any(np.abs(np.diff(track, axis=1)) >= np.asarray(scene.box) / 2)  # NaN: padding
    furthest = np.nanmax(track, axis=1)
    assert np.all(furthest[:, 0] > lx) and np.all(furthest[:, 1] > ly), furthest
    _matrix("paper pbc crossing", "start by the corner, heading 30, sigma 0.02, 12 bumps",
            ds.status)


@pytest.mark.slow
def test_paper_dt_beyond_the_edge():
    ds = _paper_run(PAPER.replace({"relax.dt": 0.45, "stop.max_bumps": 3}))
    assert np.all(ds.status.values == Status.DIVERGED)
    _matrix("paper dt beyond the edge", "dt 0.45 (edge 0.4)", ds.status)


@pytest.fixture(scope="module")
def paper_reference():
    return _paper_run(PAPER.replace({**QUICK, "stop.max_bumps": 3}))


@pytest.mark.slow
def test_paper_neighbour_overflow(paper_reference):
    ds = _paper_run(PAPER.replace({**QUICK, "stop.max_bumps": 3}), capacity=2)
    assert_same_datasets(ds, paper_reference)
    _matrix("paper neighbour overflow", "capacity 2 (default 10)", ds.status)


@pytest.mark.slow
def test_paper_float32_against_float64(paper_reference):
    scene = PAPER.replace({**QUICK, "relax.tol_pe": 1e-6, "relax.tol_ke": 1e-6,
                           "stop.max_bumps": 3, "numerics.dtype": "float32"})
    assert scene.precision_problem() is None
    f64 = _paper_run(scene.replace({"numerics.dtype": "float64"}))
    ds = _paper_run(scene, packings=make_packings(scene, LANES), push_table=_push_table(f64))
    drift = np.abs(ds.digger_position.values - f64.digger_position.values).max(axis=-1)
    print("\npaper float32 - float64 drift per bump:", drift)
    assert np.all(np.isfinite(drift))
    _matrix("paper float32 vs float64", f"tol 1e-6, drift per bump {np.round(drift.max(0), 5)}",
            ds.status)
