"""Sleeping grains (``sleep.*``, docs/model.md §5.5).

The fields are validated like the others and travel with the scene (TOML,
checkpoints); off, nothing of sleeping is in the traced program. On: a
grain with no contact and no velocity stays bit for bit where it is; a
resting grain is woken by an awake one before the awake one has closed the
skin, and moves as in the full integration; relaxations end within the
issue's accuracy of the full integration (walls, periodic crossings, low
and high phi); a checkpointed run resumes bit for bit and an ensemble
member is the run of its realisation alone.
"""

from __future__ import annotations

import numpy as np
import pytest

import jaxdig
from jaxdig import _backend  # noqa: F401  (x64 before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig import results
from jaxdig._engine.driver import Engine
from jaxdig._engine.program import make_program
from jaxdig._params import params_from_scene, static_part
from jaxdig.api import run
from jaxdig.physics import make_model
from jaxdig.relax import make_relaxer, relax as relax_one
from jaxdig.scene import Scene, SceneError

ON = {"sleep.enabled": True}
# the tiny scene in a box big enough for the region's buffers (64 grains
# and up) to be smaller than the packing: ~150 grains
BIG = jaxdig.preset("tiny").replace({"container.length": 24.0, "container.width": 20.0,
                                     "digger.start": (8.0, 10.0), "relax.tol_pe": 1e-10,
                                     "relax.tol_ke": 1e-10})
BUMPS = 8


def _one_line(exc, field):
    text = str(exc)
    assert "\n" not in text and text.startswith(field), text
    return text


# --------------------------------------------------------------------------
# the fields
# --------------------------------------------------------------------------

def test_off_by_default_and_a_field_of_the_scene(tmp_path):
    scene = Scene()
    assert not scene.sleep.enabled and not scene.effects().sleeping
    on = jaxdig.preset("paper-0.762").replace(ON)
    assert on.effects().sleeping
    assert Scene.from_toml(on.to_toml()) == on
    assert "[sleep]" in on.to_toml()
    assert on.to_dict()["sleep"]["enabled"] is True


@pytest.mark.parametrize("change, field", [
    ({"sleep.speed": -1.0}, "sleep.speed"),
    ({"sleep.interval": 0}, "sleep.interval"),
    ({**ON, "relax.method": "hybrid", "relax.coast": False}, "sleep.enabled"),
    ({**ON, "relax.stop_rule": "authors"}, "sleep.enabled"),
    ({**ON, "numerics.neighbor_format": "dense"}, "sleep.enabled"),
])
def test_a_bad_value_is_one_line_naming_the_field(change, field):
    with pytest.raises(SceneError) as err:
        jaxdig.preset("paper-0.762").replace(change)
    _one_line(err.value, field)


def test_off_nothing_of_it_is_traced():
    """Off (whatever its thresholds): the plain scene's static part and
    program, no traced parameter, no bookkeeping in the state, and the
    relaxer's step is the plain one equation for equation."""
    plain = BIG
    off = BIG.replace({"sleep.speed": 1e-3, "sleep.interval": 5})
    assert static_part(off) == static_part(plain)
    assert make_program(off) is make_program(plain)
    assert params_from_scene(off).sleep is None

    def traced(scene):
        from jaxdig.physics import Bodies, neighbors
        model = make_model(scene)
        relaxer = make_relaxer(scene, model)
        pos = jnp.asarray([[3.0, 3.0], [6.0, 3.0]])
        b = Bodies(pos, jnp.zeros_like(pos), jnp.ones(2), jnp.asarray([15.0, 10.0]), jnp.zeros(2))
        idx = neighbors.all_pairs(model, 2)
        p = params_from_scene(scene)
        dyn = relaxer.init(b, idx, p)
        return relaxer, dyn, str(jax.make_jaxpr(lambda d: relaxer.step(d, b.diam, idx, p))(dyn))

    r_off, dyn_off, step_off = traced(off)
    r_plain, _, step_plain = traced(plain)
    assert dyn_off.sleep is None and r_off.prepare is None
    assert step_off == step_plain
    assert make_relaxer(BIG.replace(ON), make_model(BIG.replace(ON))).prepare is not None


# --------------------------------------------------------------------------
# the physics, on a few grains
# --------------------------------------------------------------------------

def _box(n_far=120):
    """A walled box: a grain pressed into the digger, one coming at a
    resting grain, and ``n_far`` grains at rest on a lattice far from both
    (none touching: the region's buffers are then smaller than the box)."""
    L = 60.0
    scene = BIG.replace({"container.length": L, "container.width": L, "grains.count": n_far + 3,
                         "digger.start": (12.0, 30.0), "relax.max_steps": 200_000,
                         "relax.tol_pe": 1e-14, "relax.tol_ke": 1e-14})
    xs, ys = np.meshgrid(np.arange(n_far // 10) * 2.5 + 28.0, np.arange(10) * 2.5 + 4.0)
    far = np.stack([xs.ravel(), ys.ravel()], -1)[:n_far]
    pos = np.concatenate([[[15.4, 30.0], [12.0, 50.0], [13.3, 50.0]], far])
    diam = np.ones(len(pos))
    vel = np.zeros_like(pos)
    vel[1] = [2.5, 0.0]           # towards the resting grain 2, 0.3 d_s away (drag mu = 5
    #                               stops it within 0.5 d_s)
    return scene, pos, diam, vel


def test_a_grain_with_no_contact_and_no_velocity_stays_bit_for_bit():
    scene, pos, diam, vel = _box()
    out = relax_one(scene.replace(ON), pos, diam, scene.digger_start, velocities=vel)
    assert int(out.status) == 0
    far = np.asarray(out.dyn.pos)[3:]
    assert np.array_equal(far, pos[3:])
    assert np.all(np.asarray(out.dyn.vel)[3:] == 0.0)
    # the region was small: most grains slept
    assert int(out.dyn.sleep.n_awake) < len(pos) // 2


def test_a_resting_grain_is_woken_and_pushed_as_in_the_full_integration():
    """Grain 1 flies at the resting grain 2: grain 2 wakes before grain 1
    has closed the skin (its region takes it in while the gap is still
    open) and both end where the full integration puts them."""
    scene, pos, diam, vel = _box()
    full = relax_one(scene, pos, diam, scene.digger_start, velocities=vel)
    sleepy = relax_one(scene.replace(ON), pos, diam, scene.digger_start, velocities=vel)
    a, b = np.asarray(full.dyn.pos), np.asarray(sleepy.dyn.pos)
    assert np.linalg.norm(a[2] - pos[2]) > 1e-2          # it was pushed
    assert np.max(np.abs(a - b)) < 1e-6
    assert np.linalg.norm(np.asarray(full.dyn.dpos) - np.asarray(sleepy.dyn.dpos)) < 1e-6


# --------------------------------------------------------------------------
# runs: accuracy against the full integration, resume, batches
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, change in (("walls", {}), ("periodic", {"container.boundary": "periodic"})):
        scene = BIG.replace(change)
        out[name] = (run(scene, 2, seed=0, max_bumps=BUMPS),
                     run(scene.replace(ON), 2, seed=0, max_bumps=BUMPS))
    return out


@pytest.mark.parametrize("name", ["walls", "periodic"])
def test_a_run_keeps_the_full_integrations_bumps(runs, name):
    """The same bump kinds, and the relaxed digger within 1e-3 d_s of the
    full integration's after every bump (the issue's bound is on one bump
    from the same state; along a short run the two stay closer still)."""
    full, sleepy = runs[name]
    assert np.array_equal(full.bump_kind.values, sleepy.bump_kind.values)
    d = full.digger_position.values - sleepy.digger_position.values
    apart = np.hypot(d[..., 0], d[..., 1])
    assert np.nanmax(apart) < 1e-3, apart
    assert results.scene_of(sleepy).sleep.enabled


@pytest.mark.parametrize("phi", [0.30, 0.84])
def test_low_and_jammed_packings_end_as_the_full_integration(phi):
    scene = BIG.replace({"grains.phi": phi})
    full = run(scene, 1, seed=1, max_bumps=4)
    sleepy = run(scene.replace(ON), 1, seed=1, max_bumps=4)
    assert np.array_equal(full.status.values, sleepy.status.values)
    d = full.digger_position.values - sleepy.digger_position.values
    assert np.nanmax(np.hypot(d[..., 0], d[..., 1])) < 1e-3


def test_a_member_is_its_realisation_alone_and_a_resumed_run_the_whole(runs, tmp_path):
    _, sleepy = runs["walls"]
    scene = BIG.replace({**ON, "stop.max_bumps": BUMPS})
    alone = run(scene, [1], seed=0)
    for name in ("digger_position", "relax_steps", "final_positions"):
        assert np.array_equal(alone[name].values[0], sleepy[name].values[1], equal_nan=True), name
    chunked = scene.replace({"numerics.chunk_steps": 300})
    engine = Engine(chunked, [0, 1], seed=0)
    state = engine.initial_state()
    for _ in range(3):
        state = engine.advance(state)
    assert state.lanes.dyn.sleep is not None
    ckpt = tmp_path / "run.ckpt"
    arrays, meta = engine.checkpoint_arrays(state)
    results.save_checkpoint(ckpt, arrays, meta)
    resumed = run(chunked, 2, seed=0, checkpoint=ckpt, resume=True)
    whole = run(chunked, 2, seed=0)
    for name in ("digger_position", "relax_steps", "final_positions"):
        assert np.array_equal(resumed[name].values, whole[name].values, equal_nan=True), name
