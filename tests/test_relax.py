"""Relaxation (docs/model.md §5) against physics: energy conservation of undamped
Verlet, restitution of a damped head-on collision against the spring-dashpot
value, convergence and status codes of :func:`jaxdig.relax.relax`, and (slow)
bump 0 of the worked case (docs/model.md §9) for both schemes.

All in float64 on a few grains. The integrator tests step
:func:`jaxdig.relax.damped_verlet` directly under ``lax.scan`` /
``fori_loop`` with a fixed all-pairs neighbour list; ``dt`` and the damping
coefficients are traced parameters, so one compile serves several values.
What is traced and what static is the internal ``jaxdig._params``'s.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import jaxdig
from jaxdig import _backend  # noqa: F401  (x64 before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.physics import Bodies, make_model, params_from_scene, neighbors
from jaxdig.relax import damped_verlet, relax
from jaxdig.scene import Contact, Container, Digger, Grains, Relax, Scene
from jaxdig.status import Status
from jaxdig import worked_case

REFERENCE = worked_case.DEFAULT_PATH   # the worked case shipped in jaxdig/data

SCHEMES = ("reference", "one-eval")


_DEFAULT_FORMAT = make_model(Scene())


def all_pairs(n, model=None):
    """Every pair of n grains in ``model``'s list format (default: the
    default scene's)."""
    return neighbors.all_pairs(model or _DEFAULT_FORMAT, n)


def _f64(x):
    return jnp.asarray(np.asarray(x, float))


# --------------------------------------------------------------------------
# energy conservation without damping
# --------------------------------------------------------------------------
# A compressed triangular crystal of equal small grains in a periodic box,
# the digger (D = d_s, no recess, mass 1) sitting on one lattice site: every
# body is a small grain and every contact is the conservative elastic law.
# The thermal motion is far smaller than the overlap, so no contact opens or
# closes (contact events are not smooth and would cost Verlet its
# conservation); the test checks that this holds.

SPACING, NX, NY = 0.95, 6, 6
SITES = np.array([[(i + 0.5 * (j % 2)) * SPACING, j * SPACING * math.sqrt(3) / 2]
                  for j in range(NY) for i in range(NX)]) + 0.1
CRYSTAL = Scene(
    name="crystal",
    container=Container(NX * SPACING, NY * SPACING * math.sqrt(3) / 2, "periodic"),
    # grains.count only sizes packings, which this test does not make; the
    # overlapping crystal is denser than any packing a scene may ask for
    grains=Grains(count=1, size_ratio=1.0),
    digger=Digger(diameter=1.0, recess=0.0, start=tuple(SITES[0])),
    contact=Contact(b_n=0.0, b_t=0.0, mu=0.0))
N_STEPS = 10_000


@pytest.fixture(scope="module")
def crystal_run():
    """``run(scheme, dt) -> (E0, E(t) [N_STEPS], most contacts open at once)``
    for the crystal with fixed random thermal velocities."""
    model = make_model(CRYSTAL)
    p0 = params_from_scene(CRYSTAL)
    n = len(SITES) - 1
    idx = all_pairs(n)
    vel = np.random.default_rng(1).normal(0.0, 0.01, (n + 1, 2))
    vel -= vel.mean(axis=0)                                # no drift of the centre of mass
    b = Bodies(_f64(SITES[1:]), _f64(vel[1:]), jnp.ones(n), _f64(SITES[0]), _f64(vel[0]))
    bonds = np.array([(i, j) for i in range(n + 1) for j in range(i + 1, n + 1)
                      if np.linalg.norm(_min_image(SITES[i] - SITES[j])) < 1.0])

    def make(scheme):
        relaxer = damped_verlet(model, scheme)

        @jax.jit
        def run(dt):
            p = p0._replace(dt=dt)
            dyn0 = relaxer.init(b, idx, p)

            def body(dyn, _):
                dyn = relaxer.step(dyn, b.diam, idx, p)
                everyone = jnp.concatenate([dyn.dpos[None], dyn.pos])
                dr = everyone[bonds[:, 0]] - everyone[bonds[:, 1]]
                dr = dr - jnp.asarray(CRYSTAL.box) * jnp.round(dr / jnp.asarray(CRYSTAL.box))
                opened = jnp.sum(jnp.linalg.norm(dr, axis=1) >= 1.0)
                return dyn, ((dyn.pe + dyn.ke) * (n + 1), opened)

            _, (energy, opened) = jax.lax.scan(body, dyn0, None, length=N_STEPS)
            return (dyn0.pe + dyn0.ke) * (n + 1), energy, jnp.max(opened)
        return run

    runs = {s: make(s) for s in SCHEMES}

    def run(scheme, dt):
        return runs[scheme](jnp.asarray(dt, jnp.float64))
    return run, len(bonds)


def _min_image(dr):
    box = np.asarray(CRYSTAL.box)
    return dr - box * np.round(dr / box)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_undamped_verlet_conserves_energy(crystal_run, scheme):
    """Total KE + PE: no drift (window means at the start and the end of
    1e4 steps at the SPEC dt = 0.05 agree to 1e-6) and bounded O(dt^2)
    fluctuations (halving dt divides them by about 4)."""
    run, n_bonds = crystal_run
    assert n_bonds == 3 * len(SITES)                       # six contacts per body
    e0, energy, opened = run(scheme, 0.05)
    e0, energy = float(e0), np.asarray(energy)
    assert int(opened) == 0
    window = N_STEPS // 10
    drift = abs(energy[-window:].mean() - energy[:window].mean()) / e0
    assert drift < 1e-6
    wobble = np.max(np.abs(energy - e0)) / e0
    assert wobble < 1e-4

    e0_half, energy_half, opened = run(scheme, 0.025)   # new dt: same compile
    wobble_half = np.max(np.abs(np.asarray(energy_half) - float(e0_half))) / float(e0_half)
    assert int(opened) == 0
    assert 3.0 < wobble / wobble_half < 5.5


# --------------------------------------------------------------------------
# restitution of a damped head-on collision
# --------------------------------------------------------------------------
# Two small grains (m = 1, k = eps/d^2 = 1) meet head on; inside the contact
# the relative overlap obeys m_eff delta'' = -k delta - b_n delta' with
# m_eff = 1/2, a damped oscillator whose half period ends the contact:
# e = exp(-pi zeta / sqrt(1 - zeta^2)), zeta = b_n / (2 sqrt(k m_eff)),
# contact time pi / omega_d.

PAIR = Scene(
    name="pair", container=Container(20.0, 20.0, "periodic"), grains=Grains(count=2),
    digger=Digger(diameter=2.0, recess=0.0, start=(15.0, 15.0)),
    contact=Contact(eps=1.0, b_n=0.4, b_t=0.0, mu=0.0))


@pytest.fixture(scope="module")
def collide():
    """``collide(scheme, b_n, dt) -> (restitution, contact time)``."""
    model = make_model(PAIR)
    p0 = params_from_scene(PAIR)
    idx = all_pairs(2)
    v0 = 0.1
    # they touch at t = 0: the damping force switches on at a step boundary
    b = Bodies(_f64([[5.0, 10.0], [6.0, 10.0]]), _f64([[v0 / 2, 0.0], [-v0 / 2, 0.0]]),
               jnp.ones(2), _f64([15.0, 15.0]), jnp.zeros(2))

    def make(scheme):
        relaxer = damped_verlet(model, scheme)

        @jax.jit
        def run(b_n, dt, n_steps):
            p = p0._replace(b_n=b_n, dt=dt)

            def body(_, carry):
                dyn, touching = carry
                dyn = relaxer.step(dyn, b.diam, idx, p)
                return dyn, touching + (dyn.pe > 0)
            dyn, touching = jax.lax.fori_loop(0, n_steps, body, (relaxer.init(b, idx, p), 0))
            return (dyn.vel[1, 0] - dyn.vel[0, 0]) / v0, touching * dt
        return run

    runs = {s: make(s) for s in SCHEMES}

    def run(scheme, b_n, dt):
        e, t_c = runs[scheme](jnp.asarray(b_n, jnp.float64), jnp.asarray(dt, jnp.float64),
                              int(round(5.0 / dt)))
        return float(e), float(t_c)
    return run


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("b_n", [0.2, 0.4, 0.8])
def test_restitution_of_head_on_collision(collide, scheme, b_n):
    k, m_eff = 1.0, 0.5
    zeta = b_n / (2 * math.sqrt(k * m_eff))
    e_exact = math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))
    t_exact = math.pi / math.sqrt(k / m_eff * (1 - zeta ** 2))
    dt = 0.002
    e, t_c = collide(scheme, b_n, dt)
    assert abs(e - e_exact) < 1e-3
    assert abs(t_c - t_exact) <= 1.5 * dt
    # the contact's damping switches off mid-step: a first-order error that
    # shrinks with dt
    e_fine, _ = collide(scheme, b_n, dt / 2)
    assert abs(e_fine - e_exact) < abs(e - e_exact)


# --------------------------------------------------------------------------
# relax(): convergence and status codes
# --------------------------------------------------------------------------

SMALL_WALLED = Scene(
    name="small-walled", container=Container(12.0, 10.0, "walls"), grains=Grains(count=14),
    digger=Digger(diameter=4.0, recess=1.0, start=(5.0, 5.0)),
    relax=Relax(method="verlet", dt=0.05, max_steps=200_000))


@pytest.fixture(scope="module")
def overlapping():
    """14 grains thrown around the digger: overlapping each other, the
    digger and the walls, one in the recess."""
    rng = np.random.default_rng(5)
    pos = rng.uniform([0.5, 0.5], [11.5, 9.5], (13, 2))
    pos = np.concatenate([pos, [[5.0 + 2.0 - 0.6, 5.0]]])     # in the recess square
    diam = np.where(np.arange(14) % 2 == 0, 1.0, 1.6667)
    diam[-1] = 1.0
    return pos, diam


def _check_converged(scene, result, pos0, diam):
    n = len(diam)
    assert int(result.status) == Status.RUNNING
    assert 0 < int(result.steps) < scene.relax.max_steps
    assert float(result.dyn.pe) < scene.relax.tol_pe
    assert float(result.dyn.ke) < scene.relax.tol_ke
    # the carried PE is the model's energy of the final state
    pe = jaxdig.potential_energy(scene, result.dyn.pos, None, diam, result.dyn.dpos)
    assert float(pe) / (n + 1) == pytest.approx(float(result.dyn.pe), rel=1e-6, abs=1e-18)
    pe0 = jaxdig.potential_energy(scene, pos0, None, diam, scene.digger_start)
    assert float(pe0) / (n + 1) > 1e3 * scene.relax.tol_pe     # there was something to relax


def test_relax_converges(overlapping):
    pos, diam = overlapping
    result = relax(SMALL_WALLED, pos, diam, SMALL_WALLED.digger_start)
    _check_converged(SMALL_WALLED, result, pos, diam)


def test_fire_converges(overlapping):
    pos, diam = overlapping
    scene = SMALL_WALLED.replace({"relax.method": "fire"})
    result = relax(scene, pos, diam, scene.digger_start)
    _check_converged(scene, result, pos, diam)


@pytest.fixture(scope="module")
def verlet_relaxed(overlapping):
    pos, diam = overlapping
    return relax(SMALL_WALLED, pos, diam, SMALL_WALLED.digger_start)


@pytest.fixture(scope="module")
def exact_drag_relaxed(overlapping):
    pos, diam = overlapping
    scene = SMALL_WALLED.replace({"relax.scheme": "exact-drag"})
    return relax(scene, pos, diam, scene.digger_start)


@pytest.mark.parametrize("scheme", ["one-eval", "exact-drag"])
def test_hybrid_below_tolerance_is_the_damped_dynamics(overlapping, verlet_relaxed,
                                                        exact_drag_relaxed, scheme):
    """With switch levels the relaxation never reaches before converging
    (and no creep phase), the hybrid is step for step the damped Verlet of
    its scheme."""
    pos, diam = overlapping
    scene = SMALL_WALLED.replace({"relax.method": "hybrid", "relax.switch": 1e-30,
                                  "relax.creep_switch": 0.0, "relax.scheme": scheme})
    result = relax(scene, pos, diam, scene.digger_start)
    ref = verlet_relaxed if scheme == "one-eval" else exact_drag_relaxed
    assert int(result.steps) == int(ref.steps)
    assert int(result.dyn.phase) == 0
    np.testing.assert_allclose(result.dyn.pos, ref.dyn.pos, rtol=0, atol=1e-13)
    np.testing.assert_allclose(result.dyn.dpos, ref.dyn.dpos, rtol=0, atol=1e-13)


# --------------------------------------------------------------------------
# exact-drag scheme: base drag integrated exactly
# --------------------------------------------------------------------------
# One grain alone in a periodic box (no contact, the digger far away) feels
# only base drag: m v' = -mu v, so v(t) = v0 exp(-mu t / m). The explicit
# one-eval step multiplies v by (1 - h)/(1 + h)-like factors with
# h = mu dt / 2m and flips sign once mu dt / m > 2; the exact-drag step
# multiplies by exp(-mu dt / m) whatever dt.

LONE = Scene(
    name="lone", container=Container(30.0, 30.0, "periodic"), grains=Grains(count=1),
    digger=Digger(diameter=2.0, recess=0.0, start=(20.0, 20.0)),
    contact=Contact(eps=1.0, b_n=0.2, b_t=0.2, mu=5.0))


@pytest.fixture(scope="module")
def lone_grain():
    """``run(scheme, dt, n_steps) -> grain x-velocities after each step``."""
    model = make_model(LONE)
    p0 = params_from_scene(LONE)
    idx = jnp.zeros((1, 0), jnp.int32)
    b = Bodies(_f64([[5.0, 5.0]]), _f64([[1.0, 0.0]]), jnp.ones(1), _f64([20.0, 20.0]), jnp.zeros(2))

    def make(scheme):
        relaxer = damped_verlet(model, scheme)

        @jax.jit
        def run(dt):
            p = p0._replace(dt=dt)
            step = lambda dyn, _: (lambda d: (d, d.vel[0, 0]))(relaxer.step(dyn, b.diam, idx, p))
            return jax.lax.scan(step, relaxer.init(b, idx, p), None, length=20)[1]
        return run

    runs = {s: make(s) for s in ("one-eval", "exact-drag")}
    return lambda scheme, dt: np.asarray(runs[scheme](jnp.asarray(dt, jnp.float64)))


@pytest.mark.parametrize("dt", [0.05, 0.3, 0.45])
def test_exact_drag_decays_a_free_grain_exactly(lone_grain, dt):
    v = lone_grain("exact-drag", dt)
    t = dt * np.arange(1, 21)
    np.testing.assert_allclose(v, np.exp(-5.0 * t), rtol=1e-12, atol=0)


def test_explicit_drag_breaks_down_beyond_its_edge(lone_grain):
    """Below mu dt / m = 2 the one-eval step decays roughly like the drag
    (its drag lags half a step, so the factor per step is off by O(dt));
    beyond it the velocity flips sign every step and does not decay: the
    stability edge that exact-drag removes."""
    v = lone_grain("one-eval", 0.05)
    assert np.all(v > 0)
    np.testing.assert_allclose(v[1:] / v[:-1], math.exp(-5.0 * 0.05), atol=0.05)
    v = lone_grain("one-eval", 0.45)
    assert np.all(v[1:] * v[:-1] < 0)
    assert abs(v[-1]) > 0.5 * abs(v[0])


def test_exact_drag_converges_to_the_damped_dynamics(overlapping, verlet_relaxed, exact_drag_relaxed):
    """Both schemes integrate the same damped dynamics: exact-drag's relaxed
    digger approaches the one-eval scheme's at second order in dt (measured:
    1.1e-3, 2.6e-4, 5.4e-5 d_s from a dt = 0.0125 reference at dt = 0.05,
    0.025, 0.0125; one-eval at dt 0.05 is 6e-5 from it, so it stands in for
    the limit)."""
    pos, diam = overlapping
    scene = SMALL_WALLED.replace({"relax.scheme": "exact-drag"})
    _check_converged(scene, exact_drag_relaxed, pos, diam)
    finer = relax(scene.replace({"relax.dt": 0.025}), pos, diam, scene.digger_start)
    _check_converged(scene, finer, pos, diam)
    limit = np.asarray(verlet_relaxed.dyn.dpos)
    coarse_err = np.linalg.norm(np.asarray(exact_drag_relaxed.dyn.dpos) - limit)
    fine_err = np.linalg.norm(np.asarray(finer.dyn.dpos) - limit)
    assert coarse_err < 2e-3
    assert fine_err < coarse_err / 3


def test_exact_drag_is_stable_beyond_the_explicit_edge(overlapping):
    """dt = 0.45 puts mu dt / m = 2.25 for a small grain: the one-eval damped
    Verlet fails, exact-drag relaxes the same configuration."""
    pos, diam = overlapping
    explicit = SMALL_WALLED.replace({"relax.dt": 0.45, "relax.max_steps": 20_000})
    bad = relax(explicit, pos, diam, explicit.digger_start)
    assert int(bad.status) in (Status.DIVERGED, Status.NONFINITE, Status.STEP_LIMIT)
    scene = explicit.replace({"relax.scheme": "exact-drag"})
    result = relax(scene, pos, diam, scene.digger_start)
    _check_converged(scene, result, pos, diam)


def test_hybrid_approaches_the_damped_dynamics_as_the_switch_drops(overlapping, verlet_relaxed):
    """The hybrid hands over to FIRE once mean PE and KE per body are below
    ``switch``. Its relaxed digger then differs from the damped dynamics'
    by about the remaining contact overlap, which scales as sqrt(switch):
    the error stays within a few overlaps and falls as the switch drops,
    while the step count falls far below the damped dynamics'."""
    pos, diam = overlapping
    n_bodies = len(diam) + 1
    errors, steps = [], []
    for switch in (1e-6, 1e-8, 1e-10):
        scene = SMALL_WALLED.replace({"relax.method": "hybrid", "relax.switch": switch})
        result = relax(scene, pos, diam, scene.digger_start)
        _check_converged(scene, result, pos, diam)
        assert int(result.dyn.phase) == 1          # FIRE finished the descent
        err = float(np.linalg.norm(np.asarray(result.dyn.dpos) - np.asarray(verlet_relaxed.dyn.dpos)))
        overlap = math.sqrt(2 * switch * n_bodies)  # d_s, the overlap left at the switch
        assert err < overlap, (switch, err, overlap)
        errors.append(err)
        steps.append(int(result.steps))
    assert errors[0] > errors[-1]
    assert steps[0] < steps[-1] < int(verlet_relaxed.steps)
    assert steps[0] < 0.5 * int(verlet_relaxed.steps)


def test_hybrid_fire_phase_carries_the_kinetic_energy_of_its_velocities(overlapping):
    """In phase 1 the step computes the mixed velocities' kinetic energy from
    the sums FIRE reduces anyway (F.v, |v|^2, |F|^2); it must equal the unit-
    mass kinetic energy of the velocities it leaves, at every stop."""
    pos, diam = overlapping
    n_bodies = len(diam) + 1
    scene = SMALL_WALLED.replace({"relax.method": "hybrid", "relax.switch": 1e-6})
    full = relax(scene, pos, diam, scene.digger_start)
    for max_steps in (int(full.steps) - 20, int(full.steps) - 3, int(full.steps)):
        d = relax(scene.replace({"relax.max_steps": max_steps}), pos, diam, scene.digger_start).dyn
        assert int(d.phase) == 1
        direct = 0.5 * (np.sum(np.asarray(d.vel) ** 2) + np.sum(np.asarray(d.dvel) ** 2)) / n_bodies
        assert float(d.ke) == pytest.approx(direct, rel=1e-9, abs=1e-30)


# --------------------------------------------------------------------------
# the hybrid's overdamped creep phase
# --------------------------------------------------------------------------
# Two equal small grains overlapping by delta0 along x, nothing else touching
# (periodic box, digger far away, no contact damping). In the creep phase
# each grain moves with v = F / mu; the elastic force eps delta / d^2 pushes
# them apart symmetrically, so explicit Euler gives
# delta_{n+1} = delta_n (1 - 2 eps dt / (mu d^2)) exactly. A free digger
# keeps its inertia: m dV/dt = -mu V integrated exactly.

CREEP_PAIR = Scene(
    name="creep-pair", container=Container(30.0, 30.0, "periodic"), grains=Grains(count=2),
    digger=Digger(diameter=2.0, recess=0.0, start=(20.0, 20.0)),
    contact=Contact(eps=1.0, b_n=0.0, b_t=0.0, mu=5.0),
    relax=Relax(method="hybrid", creep_switch=1e-3, creep_dt=1.0, switch=1e-30))


def _creep_pair_runner(scene, stages=1):
    """``run(dt) -> (overlaps, digger x-velocities, digger x-positions,
    stages, phases)`` after each of 12 creep steps of the hybrid with
    ``stages``, from the pair of ``scene`` put in the creep phase."""
    from jaxdig.relax import PHASE_CREEP, hybrid

    model = make_model(scene)
    p0 = params_from_scene(scene)
    idx = jnp.asarray([[1], [0]], jnp.int32)
    b = Bodies(_f64([[5.0, 5.0], [5.9, 5.0]]), jnp.zeros((2, 2)), jnp.ones(2), _f64([20.0, 20.0]),
               _f64([0.3, 0.0]))
    relaxer = hybrid(model, creep=True, creep_stages=stages)

    @jax.jit
    def run(dt):
        p = p0._replace(creep_dt=dt)
        dyn = relaxer.init(b, idx, p)
        # the cached acceleration of the creep phase leaves out the drag
        # (and, as the handover does, so does the Chebyshev creep's last force)
        dacc = dyn.dacc + p.mu / p.digger_mass * b.dvel
        dyn = dyn._replace(phase=jnp.asarray(PHASE_CREEP, jnp.int32),
                           acc=dyn.acc + p.mu * b.vel, dacc=dacc, prev_dacc=dacc)

        def step(dyn, _):
            dyn = relaxer.step(dyn, b.diam, idx, p)
            return dyn, (1.0 - (dyn.pos[1, 0] - dyn.pos[0, 0]), dyn.dvel[0], dyn.dpos[0], dyn.stage,
                         dyn.phase)
        return jax.lax.scan(step, dyn, None, length=12)[1]

    return lambda dt: [np.asarray(a) for a in run(jnp.asarray(dt, jnp.float64))]


@pytest.fixture(scope="module")
def creeping_pair():
    """``run(dt) -> (overlaps, digger x-velocities, digger x-positions, phases)``
    after each of 12 Euler creep steps from a state put in the creep phase."""
    run = _creep_pair_runner(CREEP_PAIR)
    return lambda dt: (lambda out: [out[k] for k in (0, 1, 2, 4)])(run(dt))


@pytest.mark.parametrize("dt", [0.5, 1.0, 2.0])
def test_creep_relaxes_an_overlap_as_overdamped_euler(creeping_pair, dt):
    """Each creep step shrinks the pair's overlap by the explicit-Euler factor
    of the overdamped dynamics mu d(delta)/dt = -2 eps delta / d^2."""
    overlap, _, _, phase = creeping_pair(dt)
    assert np.all(phase == 2)
    factor = 1.0 - 2.0 * dt / 5.0
    np.testing.assert_allclose(overlap, 0.1 * factor ** np.arange(1, 13), rtol=1e-12, atol=1e-15)


def test_handover_to_creep_caches_the_forces_without_drag():
    """At the step that enters the creep phase, the cached acceleration must
    become the drag-free force over the mass at the new positions (the
    creep moves grains with F / mu and treats drag apart): the damped
    step's forces held -mu v, which the handover takes back out."""
    from jaxdig.relax import PHASE_CREEP, hybrid

    model = make_model(CREEP_PAIR)
    p = params_from_scene(CREEP_PAIR)._replace(dt=jnp.asarray(0.2))
    idx = jnp.asarray([[1], [0]], jnp.int32)
    b = Bodies(_f64([[5.0, 5.0], [5.95, 5.0]]), jnp.zeros((2, 2)), jnp.ones(2), _f64([20.0, 20.0]),
               _f64([0.01, 0.0]))
    relaxer = hybrid(model, creep=True)
    dyn0 = relaxer.init(b, idx, p)
    dyn = relaxer.step(dyn0, b.diam, idx, p)
    assert int(dyn.phase) == PHASE_CREEP          # mean PE ~2e-4 < creep_switch 1e-3
    half = dyn0.vel + 0.5 * dyn0.acc * p.dt       # the velocities the step's forces saw
    dhalf = dyn0.dvel + 0.5 * dyn0.dacc * p.dt
    f = model.forces(Bodies(dyn.pos, half, b.diam, dyn.dpos, dhalf), idx, p._replace(mu=jnp.zeros(())))
    np.testing.assert_allclose(np.asarray(dyn.acc), np.asarray(f.grain_force), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(dyn.dacc), np.asarray(f.digger_force) / float(p.digger_mass),
                               rtol=1e-12, atol=1e-15)
    assert float(np.abs(np.asarray(half)).max()) > 1e-3   # the drag was not negligible


@pytest.mark.parametrize("dt", [0.5, 2.0])
def test_creep_keeps_the_digger_inertia_exactly(creeping_pair, dt):
    """The free digger (mass 4, mu = 5) decays as V0 exp(-mu t / m) and
    coasts X0 + m V0 / mu (1 - exp(-mu t / m)), whatever the step."""
    _, dvel, dpos, _ = creeping_pair(dt)
    t = dt * np.arange(1, 13)
    np.testing.assert_allclose(dvel, 0.3 * np.exp(-5.0 * t / 4.0), rtol=1e-12)
    np.testing.assert_allclose(dpos, 20.0 + 4.0 * 0.3 / 5.0 * (1 - np.exp(-5.0 * t / 4.0)), rtol=1e-13)


def _chebyshev_polynomial(stages, z):
    """The RKC step's amplification of ``y' = lambda y`` at ``z = h lambda``,
    by running the stage recursion of :func:`chebyshev_creep`."""
    from jaxdig.relax import chebyshev_creep
    mu, nu, mut, _ = chebyshev_creep(stages)
    y, prev = np.ones_like(z), np.ones_like(z)
    for j in range(stages):
        y, prev = mu[j] * y + nu[j] * prev + mut[j] * z * y, y
    return y


@pytest.mark.parametrize("stages", [2, 4, 8])
def test_chebyshev_step_is_first_order_and_stable_on_s_squared_times_euler(stages):
    """The RKC1 recursion's stability polynomial: consistent to first order
    (P(0) = 1, P'(0) = 1), bounded by 1 on [-beta, 0] with beta ~ 0.97 x 2 s^2
    (explicit Euler: 2), and growing just past it."""
    from jaxdig.relax import chebyshev_creep
    gain = chebyshev_creep(stages)[3]
    beta = 2 * gain
    assert 0.96 * stages ** 2 < gain < stages ** 2
    z = np.linspace(-beta, 0.0, 4001)
    assert np.max(np.abs(_chebyshev_polynomial(stages, z))) <= 1 + 1e-12
    # damped inside: away from z = 0 the polynomial stays below 1 / T_s(w0)
    inner = z < -0.1 * beta
    assert np.max(np.abs(_chebyshev_polynomial(stages, z[inner]))) < 0.999
    eps = 1e-6
    slope = (_chebyshev_polynomial(stages, np.array([eps])) - _chebyshev_polynomial(stages, np.array([-eps]))) / (2 * eps)
    np.testing.assert_allclose(slope, 1.0, rtol=1e-8)
    assert abs(_chebyshev_polynomial(stages, np.array([-1.05 * beta]))[0]) > 1.0


@pytest.fixture(scope="module")
def chebyshev_creeping_pair():
    """Like ``creeping_pair`` with a 4-stage Chebyshev creep and a heavy
    digger (mass 400, m / mu = 80: the step is not cut): ``run(dt) ->
    (overlaps, digger x-velocities, stages, phases)`` after each of 12 stages."""
    run = _creep_pair_runner(CREEP_PAIR.replace({"digger.mass": 400.0}), stages=4)
    return lambda dt: (lambda out: [out[k] for k in (0, 1, 3, 4)])(run(dt))


def test_chebyshev_creep_steps_the_overdamped_flow_by_its_polynomial(chebyshev_creeping_pair):
    """Every 4 stages the pair's overlap (mu d(delta)/dt = -2 eps delta/d^2,
    lambda = -0.4) is multiplied by the 4-stage polynomial at h lambda,
    h = creep_dt x gain; the free digger's velocity decays exactly,
    V0 exp(-mu t / m), on the stages' clock (t = h (n + c_j)). The pair is
    checked at creep_dt 0.1, where no stage overshoots the contact (at
    creep_dt 1, h lambda = -6.2, three times explicit Euler's limit: the
    stiff pair's stages change sign, the contact opens and the force law
    is no longer linear; the digger is checked there too)."""
    from jaxdig.relax import chebyshev_advance, chebyshev_creep
    gain = chebyshev_creep(4)[3]
    clock = np.cumsum(np.tile(chebyshev_advance(4), 3))
    for dt in (0.1, 1.0):
        overlap, dvel, stage, phase = chebyshev_creeping_pair(dt)
        assert np.all(phase == 2)
        np.testing.assert_array_equal(stage, np.arange(1, 13) % 4)
        np.testing.assert_allclose(dvel, 0.3 * np.exp(-5.0 * gain * dt * clock / 400.0), rtol=1e-12)
        if dt == 0.1:
            pair = _chebyshev_polynomial(4, np.array([-0.4 * gain * dt]))[0]
            np.testing.assert_allclose(overlap[3::4], 0.1 * pair ** np.arange(1, 4), rtol=1e-10)
            assert np.all(overlap > 0) and abs(pair) < 1


@pytest.fixture(scope="module")
def digger_on_a_wall():
    """A heavy digger (D 2, mass 400, mu 5) pressed 0.1 d_s into the wall
    x = 0 of a walled box, its two grains far away: in the Chebyshev creep
    it is the damped oscillator m X'' = -k (X - 1) - mu X' with the wall's
    k = 2 eps / D^2 = 0.5 (omega = 0.035, drag rate mu / m = 0.0125). ``run(creep_dt,
    midpoint) -> (digger x after each stage, stage clock)``, 4 stages, 48
    stages from rest."""
    from jaxdig.relax import PHASE_CREEP, chebyshev_advance, chebyshev_creep, hybrid

    scene = CREEP_PAIR.replace({"container.boundary": "walls", "digger.mass": 400.0,
                                "digger.start": (15.0, 20.0)})
    model = make_model(scene)
    p0 = params_from_scene(scene)
    idx = neighbors.all_pairs(model, 2)
    b = Bodies(_f64([[10.0, 10.0], [12.0, 10.0]]), jnp.zeros((2, 2)), jnp.ones(2), _f64([0.9, 20.0]),
               jnp.zeros(2))
    runs = {}
    for midpoint in (False, True):
        relaxer = hybrid(model, creep=True, creep_stages=4, digger_midpoint=midpoint)

        def run(dt, relaxer=relaxer):
            p = p0._replace(creep_dt=dt)
            dyn = relaxer.init(b, idx, p)._replace(phase=jnp.asarray(PHASE_CREEP, jnp.int32))

            def step(dyn, _):
                dyn = relaxer.step(dyn, b.diam, idx, p)
                return dyn, dyn.dpos[0]
            return jax.lax.scan(step, dyn, None, length=48)[1]
        runs[midpoint] = jax.jit(run)
    gain = chebyshev_creep(4)[3]
    clock = np.cumsum(np.tile(chebyshev_advance(4), 12))
    return lambda dt, midpoint: (np.asarray(runs[midpoint](jnp.asarray(dt, jnp.float64))),
                                 gain * dt * clock)


def _damped_oscillator(t, x0=0.9, x_eq=1.0, k=0.5, m=400.0, mu=5.0):
    """X(t) of m X'' = -k (X - x_eq) - mu X' from rest at x0 (underdamped)."""
    g = mu / (2 * m)
    w = math.sqrt(k / m - g * g)
    return x_eq + (x0 - x_eq) * np.exp(-g * t) * (np.cos(w * t) + g / w * np.sin(w * t))


def test_chebyshev_creep_digger_takes_the_midpoint_force(digger_on_a_wall):
    """The creep's digger update integrates the drag exactly but holds the
    force over each stage (~4 time units at creep_dt 1, against the
    digger's period of ~180): held at its value at the stage's start it is
    first order in the stage length, at its midpoint value (extrapolated
    from the last two evaluations) second order. Against the analytic damped
    oscillator at a fixed time (6 steps of h = 7.7 at creep_dt 0.5, a
    quarter period), halving creep_dt divides the midpoint digger's error
    by about 4 (the lagged one's by about 2), and at creep_dt 0.25 the
    midpoint digger is 10x closer."""
    err = {}
    for midpoint in (False, True):
        for dt, stages in ((0.5, 24), (0.25, 48)):
            x, t = digger_on_a_wall(dt, midpoint)
            err[midpoint, dt] = abs(x[stages - 1] - _damped_oscillator(t[stages - 1]))
    lag_order = math.log2(err[False, 0.5] / err[False, 0.25])
    mid_order = math.log2(err[True, 0.5] / err[True, 0.25])
    assert 0.8 < lag_order < 1.3, err
    assert 1.7 < mid_order < 2.4, err
    assert err[True, 0.25] < 0.1 * err[False, 0.25], err


def test_chebyshev_creep_cuts_its_step_for_a_light_digger(overlapping, verlet_relaxed):
    """This scene's light digger (m_d / mu = 3.2) would be advanced by up to
    ~2 m_d / mu per stage at creep_dt 1 with 4 stages, and its update holds
    the force of the stage before fixed: the relaxation then ended 1.1 d_s
    from the damped dynamics' digger. With the step cut to keep every
    stage's advance within half of m_d / mu it ends within the overlap left
    at the FIRE switch, like the Euler creep."""
    pos, diam = overlapping
    tol = math.sqrt(2 * 1e-10 * (len(diam) + 1))
    scene = SMALL_WALLED.replace({"relax.method": "hybrid", "relax.switch": 1e-10,
                                  "relax.creep_switch": 1e-6, "relax.creep_dt": 1.0,
                                  "relax.creep_stages": 4})
    result = relax(scene, pos, diam, scene.digger_start)
    _check_converged(scene, result, pos, diam)
    assert float(np.linalg.norm(np.asarray(result.dyn.dpos) - np.asarray(verlet_relaxed.dyn.dpos))) < tol


@pytest.mark.slow  # CI time: the default suite stays under 10 minutes (README, Quick start)
def test_chebyshev_creep_halves_a_paper_push_and_lands_with_the_euler_creep():
    """On a paper-0.762 push (heavy digger, m_d / mu = 27; creep-dominated)
    the 4-stage Chebyshev creep relaxes in well under the Euler creep's
    force evaluations (measured 956 against 1,778) and its digger lands
    within 1e-4 d_s of the Euler creep's (measured 1.5e-5), a tenth of the
    accuracy target."""
    import jaxdig
    base = jaxdig.preset("paper-0.762").replace(jaxdig.SPEC_READING)   # mu = 5: the creep
    pk = jaxdig.make_packings(base, indices=[1], seed=0)
    start = pk.digger_position[0] + np.array([0.4, 0.05])
    euler = relax(base.replace({"relax.creep_stages": 1}), pk.positions[0], pk.diameters[0], start)
    rkc = relax(base.replace({"relax.creep_stages": 4}), pk.positions[0], pk.diameters[0], start)
    assert int(euler.status) == int(rkc.status) == Status.RUNNING
    assert int(rkc.steps) < 0.65 * int(euler.steps)
    assert float(np.linalg.norm(np.asarray(rkc.dyn.dpos) - np.asarray(euler.dyn.dpos))) < 1e-4
    assert float(np.max(np.abs(np.asarray(rkc.dyn.pos) - np.asarray(euler.dyn.pos)))) < 1e-3


@pytest.mark.parametrize("scheme,stages", [pytest.param("one-eval", 1, marks=pytest.mark.slow), ("one-eval", 3),
                                           pytest.param("exact-drag", 1, marks=pytest.mark.slow)])
def test_phase_steps_are_the_hybrid_step_bit_for_bit(overlapping, scheme, stages):
    """``Relaxer.phases[k]`` (the step compiled with its phase fixed, which
    the one-lane engine loop runs) gives what the general step gives for a
    state in phase k: in the middle of a phase, and on the steps that hand
    over to the creep and to FIRE (switch levels the state is below). Bit for
    bit in the damped and creep phases; to rounding in FIRE, whose sums over
    grains XLA reduces in another order once the other phases' row is gone.
    With a Chebyshev creep (``stages`` 3) the state is taken mid-step; its
    stage combination is contracted differently by the two programs, so it
    matches to rounding too."""
    from jaxdig.physics import allocate_neighbors
    from jaxdig.relax import PHASE_CREEP, PHASE_DAMPED, PHASE_FIRE, hybrid

    pos, diam = overlapping
    scene = SMALL_WALLED.replace({"relax.method": "hybrid", "relax.scheme": scheme})
    model = make_model(scene)
    relaxer = hybrid(model, scheme, creep=True, creep_stages=stages)
    assert len(relaxer.phases) == 3
    p = params_from_scene(scene)
    diam = jnp.asarray(diam)
    b = Bodies(jnp.asarray(pos), jnp.zeros((len(diam), 2)), diam, jnp.asarray(scene.digger_start),
               jnp.zeros(2))
    idx = allocate_neighbors(model, b.pos, model.capacity, b.diam).idx
    general = jax.jit(lambda d, p: relaxer.step(d, diam, idx, p))
    # a moving state: 40 damped steps from the thrown grains
    dyn = relaxer.init(b, idx, p)
    for _ in range(40):
        dyn = general(dyn, p)
    assert float(dyn.ke) > 1e-6
    # (the scene's dtype, not a weakly typed scalar: that would compile each
    # step function once more per level)
    big = jnp.asarray(1e9, p.switch.dtype)
    levels = {"within": p, "to creep": p._replace(creep_switch=big), "to FIRE": p._replace(switch=big)}
    for k in (PHASE_DAMPED, PHASE_CREEP, PHASE_FIRE):
        fixed = jax.jit(lambda d, p, k=k: relaxer.phases[k](d, diam, idx, p))
        state = dyn._replace(phase=jnp.asarray(k, jnp.int32))
        if stages > 1 and k == PHASE_CREEP:
            state = state._replace(stage=jnp.asarray(1, jnp.int32), prev_pos=dyn.pos - 1e-4,
                                   prev_dacc=0.5 * dyn.dacc)
        for what, q in levels.items():
            a, g = fixed(state, q), general(state, q)
            for name, x, y in zip(a._fields, a, g):
                if x is None:   # (a vibrating recess's clock; none here)
                    assert y is None, name
                elif k == PHASE_FIRE or (k == PHASE_CREEP and stages > 1):
                    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-13, atol=1e-16,
                                               err_msg=f"{k} {what} {name}")
                else:
                    assert np.array_equal(np.asarray(x), np.asarray(y)), (k, what, name)
    # the handovers happened where asked
    assert int(general(dyn, levels["to creep"]).phase) == PHASE_CREEP
    assert int(general(dyn, levels["to FIRE"]).phase) == PHASE_FIRE


def test_phase_steps_pass_through_only_what_their_phase_never_changes(overlapping):
    """The phase steps pass some fields through instead of writing the
    constants the general step writes (``relax.kept_by_phase``): outside
    FIRE, FIRE's alpha and positive-step count; in FIRE and in the damped
    phase, the Chebyshev stage; in FIRE, the phase code. That is the same
    only because every state of a relaxation already holds those values: a
    whole hybrid relaxation with the general step, through the damped
    phase, the creep and FIRE, never holds anything else there."""
    from jaxdig.physics import allocate_neighbors
    from jaxdig.relax import (FIRE_ALPHA_START, PHASE_CREEP, PHASE_DAMPED, PHASE_FIRE, kept_by_phase,
                              converged, hybrid)

    pos, diam = overlapping
    scene = SMALL_WALLED.replace({"relax.method": "hybrid", "relax.switch": 1e-9,
                                  "relax.creep_switch": 1e-5, "relax.creep_stages": 3,
                                  "relax.tol_pe": 1e-13, "relax.tol_ke": 1e-13})
    model = make_model(scene)
    relaxer = hybrid(model, "one-eval", creep=True, creep_stages=3)
    p = params_from_scene(scene)
    diam = jnp.asarray(diam)
    b = Bodies(jnp.asarray(pos), jnp.zeros((len(diam), 2)), diam, jnp.asarray(scene.digger_start),
               jnp.zeros(2))
    idx = allocate_neighbors(model, b.pos, model.capacity, b.diam).idx

    def run(dyn):
        def step(c):
            dyn, k, seen, bad = c
            dyn = relaxer.step(dyn, diam, idx, p)
            # what the phase step of this state's phase passes through
            ok = jnp.where(dyn.phase == PHASE_FIRE, dyn.stage == 0,
                           (dyn.fire_alpha == FIRE_ALPHA_START) & (dyn.fire_npos == 0)
                           & ((dyn.phase != PHASE_DAMPED) | (dyn.stage == 0)))
            return dyn, k + 1, seen.at[dyn.phase].set(True), bad + (~ok).astype(jnp.int32)
        return jax.lax.while_loop(lambda c: (c[1] < 20_000) & ~converged(c[0], p), step,
                                  (dyn, 0, jnp.zeros(3, bool), 0))

    dyn, steps, seen, bad = jax.jit(run)(relaxer.init(b, idx, p))
    assert bool(converged(dyn, p)), int(steps)
    assert [bool(v) for v in seen] == [True, True, True]  # damped, FIRE, creep all visited
    assert int(bad) == 0
    # the fields named are those
    dummy = relaxer.init(b, idx, p)
    assert set(kept_by_phase(PHASE_DAMPED, dummy)) == {"fire_alpha", "fire_npos", "stage"}
    assert set(kept_by_phase(PHASE_CREEP, dummy)) == {"fire_alpha", "fire_npos"}
    assert set(kept_by_phase(PHASE_FIRE, dummy)) == {"stage", "phase"}


def test_creep_is_left_out_without_base_drag(overlapping):
    """Without base drag there is no overdamped limit: a creep switch is
    ignored and the hybrid is exactly the one without a creep phase."""
    pos, diam = overlapping
    base = SMALL_WALLED.replace({"relax.method": "hybrid", "relax.switch": 1e-8, "contact.mu": 0.0,
                                 "contact.b_n": 1.0, "contact.b_t": 1.0})
    with_creep = relax(base.replace({"relax.creep_switch": 1e-4}), pos, diam, base.digger_start)
    without = relax(base.replace({"relax.creep_switch": 0.0}), pos, diam, base.digger_start)
    assert int(with_creep.steps) == int(without.steps)
    np.testing.assert_array_equal(np.asarray(with_creep.dyn.pos), np.asarray(without.dyn.pos))


def test_step_limit_is_reported(overlapping):
    pos, diam = overlapping
    scene = SMALL_WALLED.replace({"relax.max_steps": 5})
    result = relax(scene, pos, diam, scene.digger_start)
    assert int(result.status) == Status.STEP_LIMIT
    assert int(result.steps) == 5


# --------------------------------------------------------------------------
# the worked case, bump 0 (docs/model.md §9): ~1.2 million steps at tol 1e-20
# --------------------------------------------------------------------------

def _worked_bump0(scheme):
    case = json.loads(REFERENCE.read_text())
    c, dg, rx = case["contact"], case["digger"], case["relax"]
    scene = Scene(
        name="worked",
        container=Container(case["container"]["length"], case["container"]["width"],
                            case["container"]["boundary"]),
        grains=Grains(count=len(case["diameters"])),
        digger=Digger(diameter=dg["diameter"], recess=dg["recess"], start=tuple(dg["start"]),
                      heading=dg["heading_degrees"], mass=dg["mass"]),
        contact=Contact(eps=c["eps"], b_n=c["b_n"], b_t=c["b_t"], mu=c["mu"],
                        digger_damping=c["digger_damping"]),
        relax=Relax(method="verlet", scheme=scheme, dt=rx["dt"], tol_pe=rx["tol_pe"], tol_ke=rx["tol_ke"],
                    max_steps=5_000_000))
    result = relax(scene, case["initial_positions"], case["diameters"], dg["start"])
    key = "reference_scheme" if scheme == "reference" else "one_evaluation_scheme"
    expected = case["expected"][key][0]
    assert expected["bump"] == 0 and expected["captured"] == 0
    assert int(result.status) == Status.RUNNING
    np.testing.assert_allclose(np.asarray(result.dyn.dpos), expected["digger_position"],
                               rtol=0, atol=1e-8)


@pytest.mark.slow
def test_worked_case_bump0_reference_scheme():
    _worked_bump0("reference")


@pytest.mark.slow
def test_worked_case_bump0_one_eval_scheme():
    _worked_bump0("one-eval")


@pytest.mark.parametrize("relax", [
    {"relax.method": "verlet", "relax.scheme": "one-eval"},
    {"relax.method": "verlet", "relax.scheme": "reference"},
    {"relax.method": "verlet", "relax.scheme": "exact-drag"},
    {"relax.method": "fire"},
    {"relax.method": "hybrid", "relax.creep_switch": 0.0},
    {"relax.method": "hybrid", "relax.creep_stages": 1},
    {"relax.method": "hybrid", "relax.creep_stages": 3},
    {"relax.method": "hybrid", "relax.creep_stages": 3, "relax.scheme": "exact-drag"},
    {"relax.method": "verlet", "container.boundary": "periodic"},
    {"relax.method": "hybrid", "relax.creep_stages": 3, "container.boundary": "periodic"},
    {"relax.method": "verlet", "relax.scheme": "reference", "vibration.amplitude": 0.5},
    {"relax.method": "verlet", "relax.coast": True, "vibration.amplitude": 0.5},
    {"relax.method": "hybrid", "relax.creep_stages": 3, "vibration.amplitude": 0.5},
])
def test_a_float32_relaxer_step_stays_float32(relax):
    """Every relaxer's init, step and phase steps keep a float32 state in
    float32 under x64, on a scene with every force term (walls, drag,
    damping) and the pruned list's digger candidates, and on a periodic
    one: a strongly typed float64 constant in a step (a NumPy scalar, such
    as the Chebyshev creep's gain once was, or the periodic box's side in
    the displacement, as it once was) promotes the state, and the engine's
    loops then fail to trace. Shapes only (``jax.eval_shape``), nothing
    compiles. With a vibrating recess, its clock's time and offset too."""
    from jaxdig.physics.neighbors import allocate_neighbors
    from jaxdig.packing import make_packings
    from jaxdig.relax import make_relaxer

    scene = jaxdig.preset("tiny").replace({**relax, "numerics.dtype": "float32"})
    f32 = jnp.float32
    pk = make_packings(scene, 1)
    model = make_model(scene)
    relaxer = make_relaxer(scene, model, make_model(scene, conservative=True))
    pos, diam = jnp.asarray(pk.positions[0], f32), jnp.asarray(pk.diameters[0], f32)
    b = Bodies(pos, jnp.zeros_like(pos), diam, jnp.asarray(pk.digger_position[0], f32),
               jnp.zeros(2, f32))
    nbrs = allocate_neighbors(model, pos, model.capacity, diam, b.dpos)
    p = params_from_scene(scene, f32)
    dtypes = lambda tree: {jax.tree_util.keystr(k): v.dtype
                           for k, v in jax.tree_util.tree_flatten_with_path(tree)[0]}
    dyn = jax.eval_shape(relaxer.init, b, nbrs.idx, p)
    want = dtypes(dyn)
    assert want[".pos"] == f32 and want[".pe"] == f32 and want[".dacc"] == f32
    assert (".clock.until" in want) == ("vibration.amplitude" in relax)
    for step in (relaxer.step, *relaxer.phases):
        out = jax.eval_shape(step, dyn, diam, nbrs.idx, p)
        assert dtypes(out) == want


def test_the_hybrid_leaves_out_its_creep_where_the_grains_are_underdamped():
    """The creep phase integrates the overdamped limit v = F / mu; below the
    critical drag of a small grain on one contact (mu < 2 sqrt(eps)) that
    premise fails and its explicit step would blow up, so the hybrid goes
    from the damped dynamics straight to FIRE; SPEC's mu = 5 keeps it (the
    paper presets' 5/30 relax by damped Verlet). Changing mu across the edge
    changes the program's shape (its static part), not within one side of
    it."""
    from jaxdig._params import static_part
    from jaxdig.relax import make_relaxer

    paper = jaxdig.preset("paper-0.762").replace(jaxdig.SPEC_READING)
    low = paper.replace({"contact.mu": 1 / 6})
    assert paper.creep_applies and not low.creep_applies
    assert not paper.replace({"relax.method": "verlet"}).creep_applies
    assert len(make_relaxer(static_part(paper), make_model(static_part(paper))).phases) == 3
    assert len(make_relaxer(static_part(low), make_model(static_part(low))).phases) == 2
    assert static_part(low) != static_part(paper)
    assert static_part(paper.replace({"contact.mu": 3.0})) == static_part(paper)
    assert static_part(low) == static_part(paper.replace({"contact.mu": 1.0}))
    # and a low-drag hybrid relaxation converges (with the creep phase at
    # mu = 1/6 this state blows up: status diverged after ~400 steps)
    tiny = jaxdig.preset("tiny").replace({"relax.method": "hybrid", "contact.mu": 1 / 6,
                                          "relax.creep_switch": 1e-6, "relax.dt": 0.2,
                                          "relax.tol_pe": 1e-12, "relax.tol_ke": 1e-12})
    pk = jaxdig.make_packings(tiny, 1, seed=0)
    shaken = pk.positions[0] + np.random.default_rng(0).normal(0, 0.1, pk.positions[0].shape)
    res = relax(tiny, shaken, pk.diameters[0], pk.digger_position[0] + [0.4, 0.0])
    assert int(res.status) == 0 and int(res.steps) > 1000
    assert np.all(np.isfinite(np.asarray(res.dyn.pos)))
