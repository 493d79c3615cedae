"""The digger's free flights taken by their exact solution (``relax.coast``):
they reduce to damped Verlet step for step wherever the digger is not
flying free, land where the drag's exact solution says, stop short of the
first grain in the way, and end relaxations where plain damped Verlet ends
them, in far fewer steps."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from jaxdig import _backend  # noqa: F401  (x64 before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.relax import relax as relax_one
from jaxdig.physics import Bodies, make_model, params_from_scene
from jaxdig.physics import neighbors
from jaxdig.relax import COAST_MARGIN, coasting, damped_verlet
from jaxdig.scene import Contact, Container, Digger, Grains, Relax, Scene, SceneError

R, S = 3.0, 2.0
MU = 0.2
BOX = (40.0, 30.0)

#: a light scene at low drag: a digger of radius 3 (mass 36, tau = m / mu
#: = 180) and a few grains, SPEC's tolerance
FLIGHT = Scene(
    name="flight", container=Container(*BOX, "walls"), grains=Grains(count=3),
    digger=Digger(diameter=2 * R, recess=S, start=(12.0, 15.0)),
    contact=Contact(mu=MU),
    relax=Relax(method="verlet", dt=0.2, tol_pe=1e-12, tol_ke=1e-12, max_steps=400_000))
COAST = FLIGHT.replace({"relax.coast": True})
TAU = (2 * R) ** 2 / MU


def _relax(scene, pos, diam, dpos, vel=None, dvel=None):
    res = relax_one(scene, np.asarray(pos, float), np.asarray(diam, float), np.asarray(dpos, float),
                    None if vel is None else np.asarray(vel, float),
                    None if dvel is None else np.asarray(dvel, float))
    assert int(res.status) == 0
    return res


def test_coast_needs_damped_verlet_and_a_bool():
    with pytest.raises(SceneError) as info:
        FLIGHT.replace({"relax.method": "hybrid", "relax.coast": True})
    text = str(info.value)
    assert "\n" not in text and text.startswith("relax.coast") and "verlet" in text
    with pytest.raises(SceneError) as info:
        FLIGHT.replace({"relax.coast": "yes"})
    assert str(info.value).startswith("relax.coast") and "true or false" in str(info.value)
    assert Scene().relax.coast is False


def test_without_coast_or_drag_the_relaxer_is_plain_damped_verlet():
    """relax.coast off (the default), or on without base drag (no flight
    under drag to take): the relaxer's step is damped Verlet's own."""
    from jaxdig.relax import make_relaxer

    for scene in (FLIGHT, COAST.replace({"contact.mu": 0.0})):
        model = make_model(scene)
        step = make_relaxer(scene, model).step
        assert step.__qualname__ == damped_verlet(model).step.__qualname__
    assert make_relaxer(COAST, make_model(COAST)).step.__qualname__.startswith("coasting")


def test_a_free_flight_lands_where_the_drag_solution_says():
    """The digger alone with a speed of 0.01 along (0.6, 0.8), grains far
    away: the exact drag solution carries it v0 tau along that line, less
    at most v_stop tau for stopping once the mean KE per body is at the
    tolerance. The coast lands there in a handful of steps; plain damped
    Verlet, in thousands of steps, within its own error on pure drag (the
    one-eval step's decay, ~v0 dt)."""
    pos = [[2.0, 2.0], [38.0, 2.0], [2.0, 28.0]]
    diam = [1.0, 1.0, 1.0]
    dpos = np.array([12.0, 15.0])
    v0 = 0.01
    u = np.array([0.6, 0.8])
    plain = _relax(FLIGHT, pos, diam, dpos, dvel=v0 * u)
    coast = _relax(COAST, pos, diam, dpos, dvel=v0 * u)
    assert int(plain.steps) > 5000 and int(coast.steps) < 20
    md = (2 * R) ** 2
    v_stop = math.sqrt(2 * 1e-12 * 4 / md)          # the tolerance on the mean over 4 bodies
    landing = dpos + v0 * TAU * u                     # where the flight would end without a stop
    for res, slack in ((coast, 1e-6), (plain, v0 * FLIGHT.relax.dt)):
        X = np.asarray(res.dyn.dpos)
        travelled = (X - dpos) @ u
        assert v0 * TAU - v_stop * TAU - slack < travelled < v0 * TAU + slack
        assert np.linalg.norm(X - dpos - travelled * u) < 1e-12
    assert np.linalg.norm(np.asarray(coast.dyn.dpos) - landing) < v_stop * TAU + 1e-6


def test_a_flight_stops_short_of_the_grain_in_its_way():
    """Flying at a grain: the coast lands COAST_MARGIN (along the flight)
    short of where the disk would meet it, and the damped steps take over (the digger then pushes the grain
    along). The whole relaxation ends at least as close to damped Verlet's
    small-step limit (dt 0.02) as plain damped Verlet at the same step."""
    dpos = np.array([12.0, 15.0])
    # beside the recess strip (|y'| > s/2: it meets the disk of radius R),
    # 1 d_s of flight along +x before it would touch
    side = S / 2 + 0.6
    grain = dpos + np.array([1.0 + math.sqrt((R + 0.5) ** 2 - side ** 2), side])
    pos = [grain, [2.0, 2.0], [38.0, 28.0]]
    diam = [1.0, 1.0, 1.0]
    dvel = np.array([0.03, 0.0])                       # would coast v tau = 5.4 d_s
    # one coasting step from the start: lands at the margin
    model, p = make_model(COAST), params_from_scene(COAST)
    relaxer = coasting(damped_verlet(model), model, scheme="one-eval", walls=BOX)
    idx = neighbors.all_pairs(model, 3)
    b = Bodies(*(jnp.asarray(a, float) for a in (pos, np.zeros((3, 2)), diam, dpos, dvel)))
    dyn = relaxer.step(relaxer.init(b, idx, p), b.diam, idx, p)
    touch_x = grain[0] - math.sqrt((R + 0.5) ** 2 - side ** 2)   # where the disk would meet it
    assert touch_x - float(dyn.dpos[0]) == pytest.approx(COAST_MARGIN, abs=1e-9)
    assert float(dyn.dpos[1]) == dpos[1]
    assert 0 < float(dyn.dvel[0]) < 0.03
    # and the whole relaxation
    plain = _relax(FLIGHT, pos, diam, dpos, dvel=dvel)
    coast = _relax(COAST, pos, diam, dpos, dvel=dvel)
    fine = _relax(FLIGHT.replace({"relax.dt": 0.02}), pos, diam, dpos, dvel=dvel)
    err = lambda res: max(np.max(np.abs(np.asarray(res.dyn.dpos) - np.asarray(fine.dyn.dpos))),
                          np.max(np.abs(np.asarray(res.dyn.pos) - np.asarray(fine.dyn.pos))))
    assert err(coast) <= err(plain) + 1e-6
    assert int(coast.steps) < int(plain.steps)


def test_no_flight_while_the_digger_touches_a_grain():
    """A digger pressed on a grain: the coasting step is damped Verlet's
    step bit for bit for as long as they touch; the first step that
    differs comes once the digger flies free (every grain beyond its reach
    plus the margin, in the plain run's state before that step)."""
    dpos = np.array([12.0, 15.0])
    pos = np.array([dpos + [-(R + 0.45), 0.0], [20.0, 20.0], [20.7, 20.5]])
    diam = np.array([1.0, 1.0, 1.0])
    model, p = make_model(COAST), params_from_scene(COAST)
    plain = damped_verlet(model)
    coast = coasting(plain, model, scheme="one-eval", walls=BOX)
    idx = neighbors.all_pairs(model, 3)
    b = Bodies(*(jnp.asarray(a, float) for a in (pos, np.zeros((3, 2)), diam, dpos, [0.001, 0.0])))

    @functools.partial(jax.jit, static_argnums=0)
    def run(step):
        def body(d, _):
            gap = jnp.min(jnp.linalg.norm(d.pos - d.dpos, axis=1) - (R + 0.5 * b.diam))
            d = step(d, b.diam, idx, p)
            return d, (d.dpos, gap)
        return jax.lax.scan(body, plain.init(b, idx, p), None, length=3000)[1]

    (xc, _), (xp, gap) = run(coast.step), run(plain.step)
    xc, xp, gap = np.asarray(xc), np.asarray(xp), np.asarray(gap)
    differ = np.flatnonzero(np.any(xc != xp, axis=1))
    assert len(differ) > 0, "no flight was taken"
    k = differ[0]
    touching = np.flatnonzero(gap < 0)
    assert len(touching) >= 10 and touching[0] == 0 and k > touching.max()
    assert gap[k] > COAST_MARGIN                      # the flight started free of every grain


def test_too_little_room_to_fly_is_a_damped_step():
    """A free, quiet digger (no grain in reach) flying at a grain whose
    reach is closer than COAST_MARGIN plus the minimum flight's travel
    along the way: the flight's pre-check finds no room, and the coasting
    step is damped Verlet's own, bit for bit. Farther from the grain, the
    same start flies (the check does not rule out flights that have room)."""
    from jaxdig.relax import COAST_MIN_STEPS

    model, p = make_model(COAST), params_from_scene(COAST)
    plain = damped_verlet(model)
    coast = coasting(plain, model, scheme="one-eval", walls=BOX)
    idx = neighbors.all_pairs(model, 3)
    dpos = np.array([12.0, 15.0])
    v = 0.001
    side = S / 2 + 0.6                 # beside the strip: it meets the disk of radius R
    reach_x = math.sqrt((R + 0.5) ** 2 - side ** 2)
    short = COAST_MARGIN + 0.5 * COAST_MIN_STEPS * v * COAST.relax.dt

    def one_step(gap):
        grain = dpos + np.array([gap + reach_x, side])
        pos = [grain, [2.0, 2.0], [38.0, 28.0]]
        b = Bodies(*(jnp.asarray(a, float) for a in (pos, np.zeros((3, 2)), [1.0] * 3, dpos, [v, 0.0])))
        start = plain.init(b, idx, p)
        return coast.step(start, b.diam, idx, p), plain.step(start, b.diam, idx, p)

    near_c, near_p = one_step(short)
    for a, b in zip(near_c, near_p):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    far_c, far_p = one_step(1.0)
    assert float(far_c.dpos[0]) - float(far_p.dpos[0]) > 0.1     # v tau = 0.18


def test_coast_at_a_wall_stops_short_of_it():
    """Flying at the wall x = L: the coast ends COAST_MARGIN before the
    digger's edge would reach it."""
    dpos = np.array([BOX[0] - R - 1.0, 15.0])
    pos = [[2.0, 2.0], [2.0, 28.0], [20.0, 2.0]]
    model, p = make_model(COAST), params_from_scene(COAST)
    relaxer = coasting(damped_verlet(model), model, scheme="one-eval", walls=BOX)
    idx = neighbors.all_pairs(model, 3)
    b = Bodies(*(jnp.asarray(a, float) for a in (pos, np.zeros((3, 2)), [1.0] * 3, dpos, [0.02, 0.0])))
    dyn = relaxer.step(relaxer.init(b, idx, p), b.diam, idx, p)
    assert BOX[0] - R - float(dyn.dpos[0]) == pytest.approx(COAST_MARGIN, abs=1e-9)


def test_no_flight_passes_through_a_contact():
    """Random grains around the recess mouth (in the carved strip, in the
    square, beside it) and random flight directions: wherever a flight is
    taken, the digger touches no grain anywhere along it (the contact
    forces at 64 points of the path are exact zeros), and the flights are
    not all trivially short."""
    model, p = make_model(COAST), params_from_scene(COAST)
    relaxer = coasting(damped_verlet(model), model, scheme="one-eval", walls=BOX)
    idx = neighbors.all_pairs(model, 3)
    rng = np.random.default_rng(11)
    n = 400
    dpos = np.array([15.0, 15.0])
    near = dpos + np.stack([rng.uniform(R - S - 0.5, R + 2.0, n), rng.uniform(-2.0, 2.0, n)], axis=1)
    angle = rng.uniform(0, 2 * np.pi, n)
    dvel = 0.02 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    diam = np.where(rng.random(n) < 0.5, 1.0, 1.6667)

    @jax.jit
    @jax.vmap
    def flight(g, d, v):
        pos = jnp.stack([g, jnp.array([2.0, 2.0]), jnp.array([38.0, 28.0])])
        dm = jnp.stack([d, 1.0, 1.0])
        b = Bodies(pos, jnp.zeros_like(pos), dm, jnp.asarray(dpos), v)
        end = relaxer.step(relaxer.init(b, idx, p), dm, idx, p).dpos
        path = jnp.asarray(dpos) + jnp.linspace(0.0, 1.0, 64)[:, None] * (end - jnp.asarray(dpos))
        rows = jax.vmap(lambda X: model.digger_contacts(b._replace(dpos=X), p)[0])(path)
        return end, jnp.max(jnp.abs(rows))

    end, touch = flight(jnp.asarray(near), jnp.asarray(diam), jnp.asarray(dvel))
    moved = np.linalg.norm(np.asarray(end) - dpos, axis=1)
    taken = moved > 3 * 0.02 * COAST.relax.dt
    assert taken.sum() > 50 and np.median(moved[taken]) > 0.1
    assert np.all(np.asarray(touch)[taken] == 0.0)


def test_a_periodic_flight_stops_short_of_a_grain_across_the_boundary():
    """In a periodic box the first grain in the way may lie across the
    boundary: the flight stops COAST_MARGIN short of where the disk would
    meet its nearest image."""
    box = (16.0, 14.0)
    scene = COAST.replace({"container.boundary": "periodic", "container.length": box[0],
                           "container.width": box[1], "digger.start": [4.0, 7.0]})
    model, p = make_model(scene), params_from_scene(scene)
    relaxer = coasting(damped_verlet(model), model, scheme="one-eval", walls=None)
    dpos = np.array([4.0, 7.0])
    side = S / 2 + 0.6                      # beside the strip: it meets the disk of radius R
    image = dpos + np.array([-(1.0 + math.sqrt((R + 0.5) ** 2 - side ** 2)), side])
    pos = [image + [box[0], 0.0], [10.0, 1.0], [10.0, 13.0]]   # stored across the boundary
    idx = neighbors.all_pairs(model, 3)
    b = Bodies(*(jnp.asarray(a, float) for a in (pos, np.zeros((3, 2)), [1.0] * 3, dpos, [-0.03, 0.0])))
    dyn = relaxer.step(relaxer.init(b, idx, p), b.diam, idx, p)
    touch_x = image[0] + math.sqrt((R + 0.5) ** 2 - side ** 2)
    assert float(dyn.dpos[0]) - touch_x == pytest.approx(COAST_MARGIN, abs=1e-9)
