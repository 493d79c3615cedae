"""Localised vibration of the recess (``vibration.*``, docs/model.md §5.2).

The fields are validated like the others and travel with the scene (TOML,
results, checkpoints); at amplitude 0 nothing of the vibration is in the
traced program and a run is the plain scene's bit for bit; with it, the
recess walls move as A sin(2 pi f t) in the relaxation's own time, a grain
held against the recess bottom feels a force of period 1/f, the
relaxation cannot end (nor the hybrid leave its damped phase, nor coasting
take a flight) before the vibration does, and the relaxed states after it
meet the stop rule.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import jaxdig
from jaxdig import _backend  # noqa: F401  (x64 before JAX starts)
import jax
import jax.extend
import jax.numpy as jnp

from jaxdig import results
from jaxdig._engine.driver import Engine
from jaxdig._engine.program import make_program
from jaxdig._params import params_from_scene, static_part
from jaxdig.api import run
from jaxdig.physics import Bodies, make_model, neighbors
from jaxdig.relax import Clock, make_relaxer, relax as relax_one, vibrated
from jaxdig.scene import Contact, Container, Digger, Grains, Relax, Scene, SceneError, load_scene
from jaxdig.status import BumpKind

from _scopes import scope_counts  # (tests/_scopes.py)

# --------------------------------------------------------------------------
# a large grain held between the recess bottom and the container wall at
# x = L, in front of a digger too heavy to move (mass 1e8: over the test it
# drifts by ~1e-9 d_s): the vibrating bottom squeezes it with period 1/f
# --------------------------------------------------------------------------

L, W = 30.0, 24.0
R, S = 3.0, 1.5
LARGE = 1.6667
X0 = np.array([L - R - 0.05, W / 2])       # the mouth 0.05 short of the wall
A, F, DT = 0.1, 0.1, 0.125                  # dt exact in binary: t = n dt exactly
DURATION = 40.0                             # 4 periods, 320 steps
HELD = Scene(
    name="held", container=Container(L, W, "walls"), grains=Grains(count=2),
    digger=Digger(diameter=2 * R, recess=S, start=tuple(X0), mass=1e8),
    contact=Contact(b_n=0.0, b_t=0.0, mu=4.0),
    relax=Relax(method="verlet", dt=DT, tol_pe=1e-12, tol_ke=1e-12, max_steps=100_000))
SHAKEN = HELD.replace({"vibration.amplitude": A, "vibration.frequency": F,
                       "vibration.duration": DURATION})
# the grain midway between the bottom (x = X + R - s) and the wall; a second
# grain far from everything
POS = np.array([[0.5 * (X0[0] + R - S + L), W / 2], [5.0, 5.0]])
DIAM = np.array([LARGE, 1.0])

TINY = jaxdig.preset("tiny")
BUMPS = 4
VIB = {"vibration.amplitude": 0.5, "vibration.frequency": 0.1, "vibration.duration": 30.0}


def _in_scope(closed, name: str) -> bool:
    """Whether an equation of a traced program (its sub-programs included)
    lies in a named scope ``name``."""
    def walk(jp):
        for eqn in jp.eqns:
            if name in str(eqn.source_info.name_stack).split("/"):
                return True
            for v in eqn.params.values():
                for sub in (v if isinstance(v, (list, tuple)) else [v]):
                    if isinstance(sub, jax.extend.core.ClosedJaxpr) and walk(sub.jaxpr):
                        return True
                    if isinstance(sub, jax.extend.core.Jaxpr) and walk(sub):
                        return True
        return False
    return walk(closed.jaxpr)


def _one_line(exc, field):
    text = str(exc)
    assert "\n" not in text and text.startswith(field), text
    return text


def _state(scene):
    model = make_model(scene)
    idx = neighbors.all_pairs(model, len(POS))
    b = Bodies(jnp.asarray(POS), jnp.zeros((len(POS), 2)), jnp.asarray(DIAM), jnp.asarray(X0),
               jnp.zeros(2))
    return model, idx, b


def _trajectory(scene, steps):
    """The digger's force (the grains' reaction on the recess; its drag is
    ~1e-9) and the phase after each of ``steps`` steps from ``POS`` at rest."""
    model, idx, b = _state(scene)
    relaxer = make_relaxer(scene, model)
    p = params_from_scene(scene)

    @jax.jit
    def go(b, p):
        def one(dyn, _):
            dyn = relaxer.step(dyn, b.diam, idx, p)
            return dyn, (dyn.dacc * p.digger_mass, dyn.phase)
        return jax.lax.scan(one, relaxer.init(b, idx, p), None, length=steps)

    last, (force, phase) = go(b, p)
    return last, np.asarray(force), np.asarray(phase)


@pytest.fixture(scope="module")
def shaken():
    """The held grain under the vibration, and 120 steps past its end."""
    return _trajectory(SHAKEN, int(DURATION / DT) + 120)


# --------------------------------------------------------------------------
# the fields
# --------------------------------------------------------------------------

def test_off_by_default_and_the_fields_are_the_scenes():
    v = Scene().vibration
    assert (v.amplitude, v.on) == (0.0, False) and v.frequency > 0 and v.duration > 0
    assert not Scene().effects().vibration and SHAKEN.effects().vibration
    # a zero duration is no vibration either
    assert not SHAKEN.replace({"vibration.duration": 0.0}).effects().vibration
    assert SHAKEN.vibration.amplitude == A and SHAKEN.flat()["vibration.frequency"] == F


@pytest.mark.parametrize("change, field, words", [
    ({"vibration.amplitude": -0.1}, "vibration.amplitude", ">= 0"),
    ({"vibration.amplitude": 1.5}, "vibration.amplitude", "< digger.recess (1.5)"),
    ({"vibration.amplitude": math.inf}, "vibration.amplitude", "finite"),
    ({"vibration.amplitude": "big"}, "vibration.amplitude", "a number"),
    ({"vibration.amplitude": 0.1, "digger.recess": 0.0}, "vibration.amplitude",
     "without a recess"),
    ({"vibration.frequency": 0.0}, "vibration.frequency", "> 0"),
    ({"vibration.frequency": -1.0}, "vibration.frequency", "> 0"),
    ({"vibration.frequency": math.nan}, "vibration.frequency", "finite"),
    ({"vibration.frequency": 4.0}, "vibration.frequency", "< 1 / (2 relax.dt) = 4"),
    ({"vibration.duration": -1.0}, "vibration.duration", ">= 0"),
    ({"vibration.duration": math.inf}, "vibration.duration", "finite"),
    ({"relax.method": "fire"}, "vibration.amplitude", "FIRE has no physical time"),
])
def test_a_bad_value_is_one_line_naming_the_field_and_its_range(change, field, words):
    with pytest.raises(SceneError) as info:
        SHAKEN.replace(change)
    assert words in _one_line(info.value, field)


def test_a_still_recess_takes_any_frequency_and_method():
    """The bounds that other fields set bind only a vibrating recess."""
    still = HELD.replace({"vibration.frequency": 100.0, "relax.method": "fire"})
    assert not still.effects().vibration


def test_toml_round_trip_and_a_bad_file(tmp_path):
    path = tmp_path / "shaken.toml"
    text = SHAKEN.to_toml()
    assert "[vibration]" in text and "must be < digger.recess" in text
    path.write_text(text)
    assert load_scene(path) == SHAKEN
    # a file without the table is a still recess; a bad value names file and field
    path.write_text("")
    assert load_scene(path).vibration == Scene().vibration
    path.write_text("[digger]\nrecess = 1.0\n[vibration]\namplitude = 2.0\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and "vibration.amplitude" in message
    # a saved run's scene from before the section still matches a still scene
    old = HELD.to_dict()
    del old["vibration"]
    assert HELD.matches(old) and not SHAKEN.matches(old)


# --------------------------------------------------------------------------
# compiled only when asked for
# --------------------------------------------------------------------------

def test_at_amplitude_zero_nothing_of_it_is_traced():
    """Amplitude 0 (whatever the other two fields): the static part is the
    plain scene's, so the very same program (engine and relaxation); no
    traced parameter, no clock in the state, and the forces' and the
    step's programs are the plain scene's, equation for equation. With an
    amplitude: the vibration's scope (in the digger's contacts and the
    step's clock) and a sine in the step."""
    off = HELD.replace({"vibration.frequency": 0.3, "vibration.duration": 7.0})
    assert static_part(off) == static_part(HELD)
    assert make_program(off) is make_program(HELD)
    assert params_from_scene(off).vibration is None
    # (no leaves from the vibration, nor from sleeping, off too)
    assert len(jax.tree_util.tree_leaves(params_from_scene(off))) == \
        len(params_from_scene(off)._fields) - 3   # (nor the automated protocol's, nor sleep's)

    def traced(scene):
        model, idx, b = _state(scene)
        relaxer = make_relaxer(scene, model)
        p = params_from_scene(scene)
        dyn = relaxer.init(b, idx, p)
        step = jax.make_jaxpr(lambda d: relaxer.step(d, b.diam, idx, p))(dyn)
        return dyn, step, scope_counts(model, scene)

    dyn_off, step_off, scopes_off = traced(off)
    dyn_plain, step_plain, scopes_plain = traced(HELD)
    assert dyn_off.clock is None
    assert str(step_off) == str(step_plain) and scopes_off == scopes_plain
    prims = lambda jaxpr: {str(e.primitive) for e in jaxpr.jaxpr.eqns}
    assert "sin" not in prims(step_off)
    dyn_on, step_on, scopes_on = traced(SHAKEN)
    assert isinstance(dyn_on.clock, Clock)
    assert set(scopes_on) == set(scopes_off)
    assert "sin" in prims(step_on)
    # the displaced recess's own scope, inside the digger's contacts
    assert _in_scope(step_on, "vibration") and not _in_scope(step_off, "vibration")


@pytest.fixture(scope="module")
def tiny_runs():
    """The tiny scene, one realisation of a few bumps: plain, at amplitude
    0 with other frequency and duration, and vibrating."""
    plain = run(TINY, 1, seed=0, max_bumps=BUMPS)
    off = run(TINY.replace({"vibration.frequency": 0.2, "vibration.duration": 3.0}), 1, seed=0,
              max_bumps=BUMPS)
    on = run(TINY.replace(VIB), 1, seed=0, max_bumps=BUMPS)
    return plain, off, on


def test_amplitude_zero_runs_the_plain_scene_bit_for_bit(tiny_runs):
    plain, off, _ = tiny_runs
    for name in ("digger_position", "final_positions", "relax_steps", "pe", "ke"):
        assert np.array_equal(off[name].values, plain[name].values, equal_nan=True), name


def test_vibration_changes_the_run_and_waits_out_its_duration(tiny_runs):
    """With the recess vibrating the trajectory parts from the plain one;
    every relaxation after a push lasts at least the duration and ends on
    the stop rule; bump 0, which relaxes the packing, does not vibrate (the
    packing is already relaxed: it takes a step)."""
    plain, _, on = tiny_runs
    assert not np.array_equal(on.digger_position.values, plain.digger_position.values,
                              equal_nan=True)
    scene = results.scene_of(on)
    assert scene.vibration == TINY.replace(VIB).vibration
    kind = on.bump_kind.values
    steps = on.relax_steps.values
    pushed = kind == int(BumpKind.PUSH)
    assert pushed.sum() > 0
    assert np.all(steps[pushed] * scene.relax.dt >= scene.vibration.duration)
    assert np.all(steps[:, 0] < scene.vibration.duration / scene.relax.dt)
    done = steps >= 0
    assert np.all(on.pe.values[done] < scene.relax.tol_pe)
    assert np.all(on.ke.values[done] < scene.relax.tol_ke)


def test_a_resumed_vibrating_run_is_the_uninterrupted_one(tiny_runs, tmp_path):
    """Stopped mid-relaxation (and mid-vibration: its clock is in the
    checkpointed state), saved and resumed: the run is the uninterrupted
    one bit for bit."""
    _, _, on = tiny_runs
    scene = TINY.replace({**VIB, "stop.max_bumps": BUMPS, "numerics.chunk_steps": 100})
    engine = Engine(scene, [0], seed=0)
    state = engine.initial_state()
    assert isinstance(state.lanes.dyn.clock, Clock)
    for _ in range(2):
        state = engine.advance(state)
    # stopped in bump 1, the recess still vibrating
    clock = state.lanes.dyn.clock
    assert int(state.lanes.bump[0]) == 1
    assert 0 < int(clock.steps[0]) * scene.relax.dt < float(clock.until[0]) == 30.0
    ckpt = tmp_path / "run.ckpt"
    arrays, meta = engine.checkpoint_arrays(state)
    assert meta["scene"]["vibration"]["amplitude"] == VIB["vibration.amplitude"]
    results.save_checkpoint(ckpt, arrays, meta)
    resumed = run(scene, 1, seed=0, checkpoint=ckpt, resume=True)
    for name in ("digger_position", "relax_steps", "final_positions", "n_push", "pe"):
        assert np.array_equal(resumed[name].values, on[name].values, equal_nan=True), name


# --------------------------------------------------------------------------
# the physics
# --------------------------------------------------------------------------

def _on_grain(x_rel, offset, d):
    """The force along the heading on a grain on the axis at ``x' =
    x_rel``: from the recess bottom at ``R - s + offset``, from the carved
    surface of radius ``R - s + offset`` (docs/model.md §4) and from the
    container wall at x = L (§3); the side walls' cancel."""
    bottom = R - S + offset
    h = x_rel - bottom
    wall = max(d - 2 * h, 0.0) / d ** 2
    d_c = 0.5 * d + bottom
    disk = max(d_c - x_rel, 0.0) / d_c ** 2
    h_box = L - (X0[0] + x_rel)
    return wall + disk - max(d - 2 * h_box, 0.0) / d ** 2


def test_the_recess_bottom_and_strip_move_with_the_offset():
    """The force on the held grain at the times t = k / (8 f): the bottom
    wall and the carved surface at the offset A sin(2 pi f t), as a direct
    computation gives them, period 1/f, and back at rest (offset 0, the
    scene's own parameters) from the duration on."""
    model, idx, b = _state(SHAKEN)
    p = params_from_scene(SHAKEN)
    assert float(p.vibration.offset) == 0.0
    clock = Clock(jnp.asarray(0, jnp.int32), jnp.asarray(DURATION))
    forces = jax.jit(lambda p: model.forces(b, idx, p).grain_force[0])
    x_rel = POS[0, 0] - X0[0]
    per_period = round(1 / (F * DT))   # 80 steps
    for k in range(9):
        n = k * per_period // 8
        offset = A * math.sin(2 * math.pi * F * n * DT)
        got = np.asarray(forces(vibrated(p, clock._replace(steps=jnp.asarray(n, jnp.int32)))))
        np.testing.assert_allclose(got, [_on_grain(x_rel, offset, LARGE), 0.0],
                                   rtol=0, atol=1e-13)
    # the two ends of the test's range: still recess, and the force of a
    # recess moved in by A is smaller than that of one moved out by A
    at_rest = np.asarray(forces(p))
    later = np.asarray(forces(vibrated(p, clock._replace(steps=jnp.asarray(400, jnp.int32)))))
    assert np.array_equal(later, at_rest)
    assert _on_grain(x_rel, -A, LARGE) < at_rest[0] < _on_grain(x_rel, A, LARGE)


def test_a_held_grain_feels_a_force_of_period_one_over_f(shaken):
    """The grain between the vibrating bottom and the wall: over the last
    two periods of the vibration (the start's transient decayed) the
    recess's force repeats after 1/f, not after half of it, and swings by
    much more than it repeats; after the vibration it settles (no recess
    motion left to follow)."""
    _, force, phase = shaken
    fx = force[:, 0]
    per = round(1 / (F * DT))
    end = int(DURATION / DT)
    late, before = fx[end - per:end], fx[end - 2 * per:end - per]
    swing = late.max() - late.min()
    assert swing > 0.02
    assert np.max(np.abs(late - before)) < 1e-4 * swing
    half = fx[end - per - per // 2:end - per // 2]
    assert np.max(np.abs(late - half)) > 0.5 * swing
    # a still recess: the force does not swing
    _, still, _ = _trajectory(HELD, 2 * per)
    assert np.ptp(still[per:, 0]) < 1e-3 * swing
    # after the vibration, offset 0: the force settles
    assert np.ptp(fx[end + 80:]) < 1e-2 * swing
    assert np.all(phase == 0)


def test_the_relaxation_waits_for_the_vibration_and_then_meets_the_stop_rule():
    """A small grain at the recess bottom, free to leave: still, it is
    pushed off and the relaxation ends in a few hundred steps; vibrating,
    not before the duration; either way it ends on the stop rule, on the
    still recess (its energy is the still recess's for its state)."""
    scene = HELD.replace({"digger.mass": 0.0, "relax.tol_pe": 1e-10,
                          "relax.tol_ke": 1e-10})
    pos = np.array([[X0[0] + R - S + 0.3, W / 2], [5.0, 5.0]])
    diam = np.array([1.0, 1.0])
    long = 3 * DURATION
    shaken = scene.replace({"vibration.amplitude": 0.3, "vibration.frequency": F,
                            "vibration.duration": long})
    still = relax_one(scene, pos, diam, X0)
    res = relax_one(shaken, pos, diam, X0)
    for r in (still, res):
        assert int(r.status) == 0
        assert float(r.dyn.pe) < 1e-10 and float(r.dyn.ke) < 1e-10
    assert int(still.steps) * DT < long <= int(res.steps) * DT
    assert int(res.dyn.clock.steps) == int(res.steps)
    model = make_model(scene)
    b = Bodies(res.dyn.pos, res.dyn.vel, jnp.asarray(diam), res.dyn.dpos, res.dyn.dvel)
    rest = model.forces(b, neighbors.all_pairs(model, 2), params_from_scene(scene))
    np.testing.assert_allclose(float(rest.stop_energy), float(res.dyn.pe), rtol=1e-12, atol=0)
    assert not np.allclose(np.asarray(res.dyn.dpos), np.asarray(still.dyn.dpos), rtol=0,
                           atol=1e-9)


def test_the_hybrid_stays_damped_while_the_recess_vibrates():
    """With a switch to FIRE that the held grain's state is below at
    once, the still recess's hybrid switches on its first step; the
    vibrating one stays in its damped phase up to the duration's end and
    switches right after."""
    hybrid = {"relax.method": "hybrid", "relax.switch": 0.5, "relax.creep_switch": 0.0}
    short = 5.0                                  # 40 steps
    _, _, still = _trajectory(HELD.replace(hybrid), 3)
    assert still[0] == 1
    scene = SHAKEN.replace({**hybrid, "vibration.duration": short})
    _, _, phase = _trajectory(scene, 45)
    n = int(short / DT)
    assert np.all(phase[:n - 1] == 0) and np.all(phase[n - 1:] == 1)


def test_coasting_takes_no_flight_while_the_recess_vibrates():
    """A digger flying free at low drag: with coasting it flies at once; with
    the recess vibrating its steps are the damped ones bit for bit for the
    duration, and the flight comes after."""
    free = Scene(
        name="free", container=Container(40.0, 30.0, "walls"), grains=Grains(count=2),
        digger=Digger(diameter=2 * R, recess=S, start=(12.0, 15.0)),
        contact=Contact(mu=0.2),
        relax=Relax(method="verlet", dt=0.25, tol_pe=1e-12, tol_ke=1e-12, coast=True))
    vib = {"vibration.amplitude": 0.5, "vibration.frequency": 0.1, "vibration.duration": 5.0}
    n = 20                                       # the duration's steps (dt exact in binary)
    pos = jnp.asarray([[2.0, 2.0], [38.0, 28.0]])
    diam = jnp.ones(2)

    def positions(scene, steps):
        model = make_model(scene)
        relaxer = make_relaxer(scene, model)
        idx = neighbors.all_pairs(model, 2)
        p = params_from_scene(scene)
        b = Bodies(pos, jnp.zeros_like(pos), diam, jnp.asarray(scene.digger_start),
                   jnp.asarray([0.006, 0.008]))

        @jax.jit
        def go(b):
            def one(dyn, _):
                dyn = relaxer.step(dyn, diam, idx, p)
                return dyn, dyn.dpos
            return jax.lax.scan(one, relaxer.init(b, idx, p), None, length=steps)[1]
        return np.asarray(go(b))

    coast = positions(free, 2)
    damped = positions(free.replace({**vib, "relax.coast": False}), n + 2)
    shaken = positions(free.replace(vib), n + 2)
    step = np.linalg.norm(damped[1] - damped[0])
    assert np.linalg.norm(coast[0] - damped[0]) > 100 * step     # a flight at once
    # the n-th step ends at the duration: its state is still, and it flies
    assert np.array_equal(shaken[:n - 1], damped[:n - 1])
    assert np.linalg.norm(shaken[n - 1] - damped[n - 1]) > 100 * step
