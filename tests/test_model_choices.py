"""The model's open choices as scene fields (the fidelity study): the wall
law (``contact.wall_law``), what the relaxation's stopping test measures
(``relax.stop_rule``) and how the stop rule measures travel
(``stop.travel``).

Each field is validated like the others, is absent from the compiled
program at its default (SPEC's reading), and has a physics check against
a direct computation on a hand-made state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import jaxdig
from jaxdig import _backend  # noqa: F401  (x64 before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.physics import Bodies, make_model, params_from_scene
from jaxdig.physics import neighbors
from jaxdig.protocol import travel
from jaxdig.relax import relax as relax_one
from jaxdig.scene import Contact, Container, Digger, Grains, Relax, Scene, SceneError, Stop, load_scene

from _scopes import scope_counts  # (tests/_scopes.py)

SMALL, LARGE = 1.0, 1.6667
EPS = 2.5
R, S = 3.0, 2.0
X0 = np.array([20.0, 12.0])
TIGHT = dict(rtol=0, atol=1e-12)

ELASTIC = Scene(
    name="elastic", container=Container(30.0, 24.0, "walls"), grains=Grains(count=2),
    digger=Digger(diameter=2 * R, recess=S, start=tuple(X0)),
    contact=Contact(eps=EPS, b_n=0.0, b_t=0.0, mu=0.0))
RADIUS_WALLS = ELASTIC.replace({"contact.wall_law": "radius"})


def _one_line(exc, field):
    text = str(exc)
    assert "\n" not in text and text.startswith(field), text


# --------------------------------------------------------------------------
# validation and defaults
# --------------------------------------------------------------------------

FIELDS = [("contact.wall_law", "mirror", ("mirror", "radius")),
          ("relax.stop_rule", "mean", ("mean", "authors")),
          ("stop.travel", "heading", ("heading", "distance"))]


@pytest.mark.parametrize("key,default,choices", FIELDS, ids=[f[0] for f in FIELDS])
def test_default_is_specs_reading_and_bad_values_name_the_field(key, default, choices, tmp_path):
    sec, name = key.split(".")
    assert getattr(getattr(Scene(), sec), name) == default
    for value in choices:
        assert getattr(getattr(Scene().replace({key: value}), sec), name) == value
    for bad in ("sideways", 3, None):
        with pytest.raises(SceneError) as info:
            Scene().replace({key: bad})
        _one_line(info.value, key)
        assert all(c in str(info.value) for c in choices)
    path = tmp_path / "bad.toml"
    path.write_text(f'[{sec}]\n{name} = "nope"\n')
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert "\n" not in str(info.value) and key in str(info.value)
    # and a good value round-trips through TOML
    scene = Scene().replace({key: choices[-1]})
    path.write_text(scene.to_toml())
    assert load_scene(path) == scene


# --------------------------------------------------------------------------
# only what the scene calls for is compiled
# --------------------------------------------------------------------------

def _scope_counts(scene):
    return scope_counts(make_model(scene), scene)


def test_spec_wall_law_carries_no_factor():
    """The mirror law (default) has no multiplication by a factor in the
    program; the radius law multiplies the stiffness, in the container walls
    and in the recess walls alike."""
    mirror, radius = _scope_counts(ELASTIC), _scope_counts(RADIUS_WALLS)
    assert mirror["container_walls"] < radius["container_walls"]
    assert mirror["digger_elastic"] < radius["digger_elastic"]


def test_authors_stop_energy_is_traced_only_when_asked_for():
    assert "authors_stop_energy" not in _scope_counts(ELASTIC)
    assert "authors_stop_energy" in _scope_counts(ELASTIC.replace({"relax.stop_rule": "authors"}))


def test_heading_travel_takes_no_square_root():
    p = params_from_scene(ELASTIC)
    prims = lambda measure: {str(e.primitive) for e in jax.make_jaxpr(
        lambda d, s: travel(d, s, p, measure))(jnp.zeros(2), jnp.ones(2)).jaxpr.eqns}
    assert "sqrt" not in prims("heading")
    assert "sqrt" in prims("distance")


# --------------------------------------------------------------------------
# the wall law read the other way (contact.wall_law = "radius")
# --------------------------------------------------------------------------

def _forces(scene, pos, diam, dpos=X0):
    pos = np.atleast_2d(np.asarray(pos, float))
    gf, df = jaxdig.evaluate_forces(scene, pos, None, diam, dpos, None)
    pe = jaxdig.potential_energy(scene, pos, None, diam, dpos)
    return np.asarray(gf), np.asarray(df), float(pe)


@pytest.mark.parametrize("centre,normal", [((0.6, 10.0), (1.0, 0.0)), ((8.0, 24.0 - 0.6), (0.0, -1.0))],
                         ids=["x=0", "y=W"])
def test_radius_wall_is_four_times_stiffer(centre, normal):
    """eps^W = 2 eps with d_ij the grain's radius r against its overlap
    r - h with the wall: force 2 eps (r - h) / r^2 = 4 eps (d - 2h) / d^2,
    energy eps (1 - h/r)^2."""
    h, d = 0.6, LARGE
    r = d / 2
    gf, df, pe = _forces(RADIUS_WALLS, [centre], [d])
    np.testing.assert_allclose(gf[0], 2 * EPS * (r - h) / r ** 2 * np.asarray(normal), **TIGHT)
    np.testing.assert_allclose(gf[0], 4 * EPS * (d - 2 * h) / d ** 2 * np.asarray(normal), **TIGHT)
    assert pe == pytest.approx(EPS * (1 - h / r) ** 2, rel=1e-12)
    mirror, _, mirror_pe = _forces(ELASTIC, [centre], [d])
    np.testing.assert_allclose(gf[0], 4 * mirror[0], **TIGHT)
    assert pe == pytest.approx(2 * mirror_pe, rel=1e-12)


def test_radius_law_on_the_recess_walls_and_the_digger():
    """A small grain against the recess's side wall y' = +s/2 only: four
    times SPEC's wall force, the digger feeling the reaction; the digger
    against a container wall with the same law."""
    h, d = 0.3, SMALL
    pos = X0 + np.array([R - S + 0.8, S / 2 - h])
    gf, df, pe = _forces(RADIUS_WALLS, [pos], [d])
    expected = 4 * EPS * (d - 2 * h) / d ** 2 * np.array([0.0, -1.0])
    np.testing.assert_allclose(gf[0], expected, **TIGHT)
    np.testing.assert_allclose(df, -expected, **TIGHT)
    assert pe == pytest.approx(EPS * (1 - 2 * h / d) ** 2, rel=1e-12)
    hd, D = R - 0.4, 2 * R
    _, df, _ = _forces(RADIUS_WALLS, [(8.0, 8.0)], [SMALL], dpos=(hd, 12.0))
    np.testing.assert_allclose(df, [4 * EPS * (D - 2 * hd) / D ** 2, 0.0], **TIGHT)


def test_radius_wall_force_is_minus_its_energy_gradient():
    """Unlike SPEC's mirror law (force half the energy's gradient), the
    radius law's force is the gradient of its energy, at a container wall
    and at a recess wall."""
    model, p = make_model(RADIUS_WALLS), params_from_scene(RADIUS_WALLS)
    pos = jnp.asarray([[0.6, 10.0], X0 + np.array([R - S + 0.3, 0.2])])
    diam = jnp.asarray([LARGE, SMALL])
    b = Bodies(pos, jnp.zeros_like(pos), diam, jnp.asarray(X0), jnp.zeros(2))
    idx = neighbors.all_pairs(model, 2)
    energy = lambda x, X: model.forces(b._replace(pos=x, dpos=X), idx, p).energy
    gpos, gdpos = jax.grad(energy, argnums=(0, 1))(b.pos, b.dpos)
    f = model.forces(b, idx, p)
    assert np.all(np.linalg.norm(np.asarray(f.grain_force), axis=1) > 0.01)
    np.testing.assert_allclose(np.asarray(f.grain_force), -np.asarray(gpos), **TIGHT)
    np.testing.assert_allclose(np.asarray(f.digger_force), -np.asarray(gdpos), **TIGHT)


# --------------------------------------------------------------------------
# the authors' stopping measures (relax.stop_rule = "authors")
# --------------------------------------------------------------------------

AUTHORS = Scene(
    name="authors", container=Container(30.0, 24.0, "walls"), grains=Grains(count=6),
    digger=Digger(diameter=2 * R, recess=S, start=tuple(X0)),
    contact=Contact(eps=EPS, b_n=0.2, b_t=0.2, mu=0.3),
    relax=Relax(method="verlet", dt=0.05, tol_pe=1e-6, tol_ke=1e-6, stop_rule="authors",
                max_steps=200_000))


def _hand_made_state():
    """Six grains: an overlapping small-large pair, a large grain against
    the wall x = 0, a small grain in the recess touching its bottom wall, a
    small grain pressed on the digger's disk and one far from everything."""
    pos = np.array([
        [6.0, 8.0], [6.0 + 1.2, 8.0],            # pair, overlap 0.1333
        [0.6, 15.0],                             # wall x = 0, h = 0.6
        X0 + [R - S + 0.3, 0.2],                 # recess bottom wall, h = 0.3
        X0 + [-(R + 0.4), 0.0],                  # disk, overlap 0.1
        [14.0, 3.0],                             # alone
    ])
    diam = np.array([SMALL, LARGE, LARGE, SMALL, SMALL, SMALL])
    rng = np.random.default_rng(7)
    vel = rng.normal(0, 0.01, (6, 2))
    return pos, diam, vel, np.array([0.004, -0.002])


def _authors_measures(pos, vel, diam, dpos, dvel):
    """The authors' program's stopping quantities, straight from docs/model.md §3-4:
    the grain-grain energy summed over pairs, plus the container- and
    recess-wall energies per grain (digger disk contacts left out); the
    kinetic energy per grain plus the digger's own."""
    n = len(pos)
    pairs = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            d_ij = 0.5 * (diam[i] + diam[j])
            r = np.linalg.norm(pos[i] - pos[j])
            if r < d_ij:
                pairs += 0.5 * EPS * (1 - r / d_ij) ** 2
    walls = 0.0
    L, W = AUTHORS.box
    for x, d in zip(pos, diam):
        for h in (x[0], L - x[0], x[1], W - x[1]):
            if 2 * h < d:
                walls += 0.5 * EPS * (1 - 2 * h / d) ** 2
    for h in (dpos[0], L - dpos[0], dpos[1], W - dpos[1]):
        if 2 * h < 2 * R:
            walls += 0.5 * EPS * (1 - h / R) ** 2
    recess = 0.0
    for x, d in zip(pos, diam):
        xp, yp = x - dpos
        if R - S <= xp <= R and abs(yp) <= S / 2:
            for h in (xp - (R - S), S / 2 - yp, yp + S / 2):
                if 2 * h < d:
                    recess += 0.5 * EPS * (1 - 2 * h / d) ** 2
    pe = pairs + (walls + recess) / n
    ke = 0.5 * np.sum(diam ** 2 * np.sum(vel ** 2, axis=1)) / n + 0.5 * (2 * R) ** 2 * np.sum(dvel ** 2)
    return pe, ke


def test_authors_stop_energy_is_their_sum():
    """On the hand-made state: the model's stopping energy is the pair sum
    plus the wall and recess-wall energies per grain, without the disk
    contact that the total energy has."""
    pos, diam, vel, dvel = _hand_made_state()
    model, p = make_model(AUTHORS), params_from_scene(AUTHORS)
    b = Bodies(*(jnp.asarray(a) for a in (pos, vel, diam, X0, dvel)))
    f = model.forces(b, neighbors.all_pairs(model, len(pos)), p)
    pe, _ = _authors_measures(pos, vel, diam, X0, dvel)
    assert float(f.stop_energy) == pytest.approx(pe, rel=1e-12)
    disk = 0.5 * EPS * (0.1 / (R + 0.5)) ** 2
    assert float(f.energy) > float(f.stop_energy) + 0.9 * disk   # the disk is in the total only
    spec = make_model(AUTHORS.replace({"relax.stop_rule": "mean"})).forces(
        b, neighbors.all_pairs(model, len(pos)), p)
    assert float(spec.stop_energy) == pytest.approx(float(spec.energy) / 7, rel=1e-14)


def test_authors_rule_stops_where_their_sums_first_fall_below_tolerance():
    """Relaxed with the authors' rule, the hand-made state stops at step k:
    the direct computation of their sums on the state after k steps is below
    both tolerances, on the state after k - 1 steps it is not."""
    pos, diam, vel, dvel = _hand_made_state()
    res = relax_one(AUTHORS, pos, diam, X0, vel, dvel)
    k = int(res.steps)
    assert int(res.status) == 0 and k > 100
    d = res.dyn
    pe, ke = _authors_measures(*(np.asarray(a) for a in (d.pos, d.vel)), diam,
                               *(np.asarray(a) for a in (d.dpos, d.dvel)))
    assert pe < 1e-6 and ke < 1e-6
    assert float(d.pe) == pytest.approx(pe, rel=1e-9) and float(d.ke) == pytest.approx(ke, rel=1e-9)
    before = relax_one(AUTHORS.replace({"relax.max_steps": k - 1}), pos, diam, X0, vel, dvel)
    assert int(before.steps) == k - 1
    b = before.dyn
    pe1, ke1 = _authors_measures(*(np.asarray(a) for a in (b.pos, b.vel)), diam,
                                 *(np.asarray(a) for a in (b.dpos, b.dvel)))
    assert not (pe1 < 1e-6 and ke1 < 1e-6)
    # SPEC's mean per body stops elsewhere on the same state
    mean = relax_one(AUTHORS.replace({"relax.stop_rule": "mean"}), pos, diam, X0, vel, dvel)
    assert int(mean.steps) != k


# --------------------------------------------------------------------------
# the digger's room: a square box at the paper's phi
# --------------------------------------------------------------------------

def test_square_box_of_side_20556_holds_the_expected_grains():
    """A square container of side 20.556 d_s at phi_2D 0.762: N = phi
    (L^2 - pi D_d^2 / 4) / (pi/4 (d_s^2 + d_L^2) / 2) = 162 grains, and the
    prepared packing has that phi with no overlap to speak of."""
    scene = jaxdig.preset("paper-0.762").replace(
        {"container.length": 20.556, "container.width": 20.556, "stop.max_bumps": 1})
    free = 20.556 ** 2 - math.pi * 11.667 ** 2 / 4
    expected = round(0.762 * free / (math.pi / 4 * (1 + 1.6667 ** 2) / 2))
    assert expected == 162 and scene.n_grains == expected
    assert scene.digger_start == pytest.approx((0.35 * 20.556, 20.556 / 2))
    pk = jaxdig.make_packings(scene, 1, seed=0)
    d = pk.diameters[0]
    assert len(d) == 162 and int(np.sum(d == 1.0)) == 81
    phi = np.sum(np.pi * d ** 2 / 4) / free
    assert phi == pytest.approx(0.762, abs=2e-3)
    assert pk.max_overlap[0] < 1e-3


# --------------------------------------------------------------------------
# the stop rule's travel (stop.travel = "distance")
# --------------------------------------------------------------------------

def test_distance_travel_stops_a_digger_pushed_sideways():
    """Pushes straight across the heading (a push table of (0, 0.5)): the
    digger's travel along the heading stays ~0, so SPEC's rule runs to
    the bump limit; measured as the straight-line distance it passes
    max_travel and the realisation stops there."""
    tiny = jaxdig.preset("tiny")
    scene = tiny.replace({"grains.count": 2, "stop.max_bumps": 12, "stop.max_travel": 0.25})
    x0 = np.array(scene.digger_start)
    pos = np.array([[1.0, 1.0], [15.0, 11.0]])
    pk = jaxdig.Packings.from_arrays(pos[None], np.ones((1, 2)), x0[None], scene)
    table = np.zeros((1, 16, 2))
    table[0, :, 1] = 0.5
    along = jaxdig.run(scene, 1, packings=pk, push_table=table, workers=1)
    assert str(along.stop_reason.values[0]) == "max_bumps"
    dist = jaxdig.run(scene.replace({"stop.travel": "distance"}), 1, packings=pk, push_table=table,
                      workers=1)
    assert str(dist.stop_reason.values[0]) == "max_travel"
    n = int(dist.n_bumps.values[0])
    track = dist.digger_position.values[0, :n]
    moved = np.linalg.norm(track - x0, axis=1)
    limit = 0.25 * scene.digger.diameter
    # it stops at the first relaxed bump beyond the limit
    assert moved[-1] >= limit and np.all(moved[:-1] < limit)
    assert abs(float(dist.travel.values[0])) < 0.1 * limit   # along the heading, as ever
