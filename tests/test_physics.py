"""The force model (docs/model.md §3-4) against physics: analytic contact, wall, recess,
damping and drag forces; the worked case (docs/model.md §9); Newton's third law; forces
as minus the energy gradient; the neighbour list against all pairs; only the
effects a scene calls for in the traced program; no recompilation.

Everything runs in float64 on a handful of grains. Scenes are module
constants, so each compiles once (``physics.api`` caches per scene).
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest

import jaxdig
from jaxdig import _backend  # noqa: F401  (x64 before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.physics import (Bodies, allocate_neighbors, make_model, overflowed,
                            params_from_scene)
from jaxdig import worked_case
from jaxdig.physics import api, compose, neighbors, terms
from jaxdig.scene import Contact, Container, Digger, Grains, Scene

from _scopes import scope_counts  # (tests/_scopes.py)

REFERENCE = worked_case.DEFAULT_PATH   # the worked case shipped in jaxdig/data

SMALL, LARGE = 1.0, 1.6667
TIGHT = dict(rtol=0, atol=1e-12)

# --------------------------------------------------------------------------
# scenes (module constants: one compile each)
# --------------------------------------------------------------------------

EPS = 2.5          # not 1, so a missing eps factor shows
R, S = 3.0, 2.0    # digger radius and recess side of the walled scenes
X0 = np.array([20.0, 12.0])

ELASTIC = Scene(
    name="elastic", container=Container(30.0, 24.0, "walls"), grains=Grains(count=2),
    digger=Digger(diameter=2 * R, recess=S, start=tuple(X0)),
    contact=Contact(eps=EPS, b_n=0.0, b_t=0.0, mu=0.0))

B_N, B_T, MU = 0.3, 0.7, 1.7
DAMPED = ELASTIC.replace({"contact.b_n": B_N, "contact.b_t": B_T})
DAMPED_DIGGER = DAMPED.replace({"contact.digger_damping": True})
DRAG = ELASTIC.replace({"contact.mu": MU})

# periodic, rotated, with a recess wide enough (s = 2.5 > d_s) for a small
# grain to sit inside the square touching none of its walls
PBC_R, PBC_S = 3.0, 2.5
PBC = Scene(
    name="pbc", container=Container(12.0, 11.0, "periodic"), grains=Grains(count=40),
    digger=Digger(diameter=2 * PBC_R, recess=PBC_S, start=(6.0, 5.5), heading=30.0),
    contact=Contact(eps=1.3, b_n=B_N, b_t=B_T, mu=0.0, digger_damping=True))


def _frame(heading_deg):
    a = math.radians(heading_deg)
    e = np.array([math.cos(a), math.sin(a)])
    return e, np.array([-e[1], e[0]])


def _in_frame(X, heading_deg, xp, yp):
    """Lab position of the point (x', y') of the digger frame."""
    e, ep = _frame(heading_deg)
    return np.asarray(X) + xp * e + yp * ep


def _forces(scene, pos, diam, dpos=X0, vel=None, dvel=None):
    """Public API, as numpy: grain forces, digger force, potential energy."""
    pos = np.atleast_2d(np.asarray(pos, float))
    gf, df = jaxdig.evaluate_forces(scene, pos, vel, diam, dpos, dvel)
    pe = jaxdig.potential_energy(scene, pos, None, diam, dpos)
    return np.asarray(gf), np.asarray(df), float(pe)


_DEFAULT_FORMAT = make_model(Scene())


def all_pairs(n, model=None):
    """Every pair of n grains as a neighbour list in ``model``'s format
    (default: the default scene's, the half list)."""
    return neighbors.all_pairs(model or _DEFAULT_FORMAT, n)


def _random_config(scene, n, seed, margin=0.0):
    rng = np.random.default_rng(seed)
    L, W = scene.box
    pos = rng.uniform([margin, margin], [L - margin, W - margin], (n, 2))
    diam = np.where(rng.random(n) < 0.5, SMALL, LARGE)
    vel = rng.normal(0.0, 0.3, (n, 2))
    return pos, diam, vel


# --------------------------------------------------------------------------
# 1. analytic forces
# --------------------------------------------------------------------------

def test_pair_force_is_linear_in_overlap_and_equal_and_opposite():
    """Small-large pair: f = eps delta / d_ij^2 n_ij, energy eps/2 (delta/d_ij)^2."""
    d_ij = 0.5 * (SMALL + LARGE)
    r = 1.21
    n = np.array([math.cos(0.7), math.sin(0.7)])     # from grain 1 (large) to grain 0
    p1 = np.array([6.0, 8.0])
    pos = np.stack([p1 + r * n, p1])
    gf, df, pe = _forces(ELASTIC, pos, [SMALL, LARGE])
    delta = d_ij - r
    expected = EPS * delta / d_ij ** 2 * n
    np.testing.assert_allclose(gf[0], expected, **TIGHT)
    np.testing.assert_allclose(gf[1], -expected, **TIGHT)
    np.testing.assert_allclose(df, 0.0, **TIGHT)
    assert pe == pytest.approx(0.5 * EPS * (delta / d_ij) ** 2, rel=1e-12)


def test_separated_pair_feels_nothing():
    pos = np.array([[6.0, 8.0], [6.0 + 0.5 * (SMALL + LARGE) + 1e-9, 8.0]])
    gf, df, pe = _forces(ELASTIC, pos, [SMALL, LARGE])
    assert np.all(gf == 0) and np.all(df == 0) and pe == 0


WALLS = [  # (centre, inward normal), h = 0.6 from the wall
    ((0.6, 10.0), (1.0, 0.0)),
    ((30.0 - 0.6, 10.0), (-1.0, 0.0)),
    ((8.0, 0.6), (0.0, 1.0)),
    ((8.0, 24.0 - 0.6), (0.0, -1.0)),
]


@pytest.mark.parametrize("centre,normal", WALLS, ids=["x=0", "x=L", "y=0", "y=W"])
def test_grain_against_each_wall(centre, normal):
    """Mirror-image wall: eps (d - 2h)/d^2 along the inward normal,
    energy eps/2 (1 - 2h/d)^2 (docs/model.md §3)."""
    h, d = 0.6, LARGE
    gf, df, pe = _forces(ELASTIC, [centre], [d])
    np.testing.assert_allclose(gf[0], EPS * (d - 2 * h) / d ** 2 * np.asarray(normal), **TIGHT)
    np.testing.assert_allclose(df, 0.0, **TIGHT)
    assert pe == pytest.approx(0.5 * EPS * (1 - 2 * h / d) ** 2, rel=1e-12)


def test_walls_superpose_in_a_corner():
    h1, h2, d = 0.5, 0.7, LARGE
    gf, _, pe = _forces(ELASTIC, [(30.0 - h1, h2)], [d])
    np.testing.assert_allclose(gf[0], EPS / d ** 2 * np.array([-(d - 2 * h1), d - 2 * h2]), **TIGHT)
    expected_pe = 0.5 * EPS * ((1 - 2 * h1 / d) ** 2 + (1 - 2 * h2 / d) ** 2)
    assert pe == pytest.approx(expected_pe, rel=1e-12)


def test_grain_just_off_the_wall_feels_nothing():
    gf, _, pe = _forces(ELASTIC, [(0.5 * SMALL + 1e-9, 10.0)], [SMALL])
    assert np.all(gf == 0) and pe == 0


def test_digger_against_a_wall():
    """The digger feels the wall law like any disk (docs/model.md §3 [choice])."""
    h, D = R - 0.4, 2 * R
    _, df, pe = _forces(ELASTIC, [(8.0, 8.0)], [SMALL], dpos=(h, 12.0))
    np.testing.assert_allclose(df, [EPS * (D - 2 * h) / D ** 2, 0.0], **TIGHT)
    assert pe == pytest.approx(0.5 * EPS * (1 - 2 * h / D) ** 2, rel=1e-12)


def _disk(xp, yp, d, radius):
    """Local-frame elastic force of a disk of contact radius ``radius``."""
    r = math.hypot(xp, yp)
    d_c = d / 2 + radius
    delta = max(d_c - r, 0.0)
    return EPS * delta / d_c ** 2 * np.array([xp, yp]) / r, 0.5 * EPS * (delta / d_c) ** 2


def _wall(h, d, normal):
    gap = max(d - 2 * h, 0.0)
    return EPS * gap / d ** 2 * np.asarray(normal, float), 0.5 * EPS * (gap / d) ** 2


def _digger_case(name):
    """(x', y', d, expected local force, expected energy) of one grain
    against the digger (R = 3, s = 2), from docs/model.md §4 alone."""
    if name == "side, radius R":          # well away from the recess
        d = LARGE
        xp, yp = (R + d / 2 - 0.2) * math.cos(2.2), (R + d / 2 - 0.2) * math.sin(2.2)
        f, u = _disk(xp, yp, d, R)
    elif name == "behind, |y'|<s/2":      # |y'| <= s/2 but x' < R - s: not carved
        xp, yp, d = -(R + 0.4), 0.3, SMALL
        f, u = _disk(xp, yp, d, R)
    elif name == "below strip":           # x' just below R - s: the full radius R
        xp, yp, d = R - S - 0.05, 0.3, SMALL
        f, u = _disk(xp, yp, d, R)
    elif name == "just outside strip":    # |y'| just above s/2: full radius, big overlap
        xp, yp, d = R - 0.3, S / 2 + 0.05, SMALL
        f, u = _disk(xp, yp, d, R)
    elif name == "strip, beyond mouth":   # x' > R in the strip: the carved surface R - s is far
        xp, yp, d = R + 0.1, S / 2 - 0.3, SMALL
        f, u = np.zeros(2), 0.0
        assert _disk(xp, yp, d, R)[1] > 0  # an uncarved disk would push it
    elif name == "square, empty middle":  # inside the square, touching nothing
        xp, yp, d = R - 0.2, 0.0, SMALL
        f, u = np.zeros(2), 0.0
    elif name == "square, bottom":        # bottom wall + carved disk (radius R - s)
        xp, yp, d = R - S + 0.3, 0.2, SMALL
        f1, u1 = _disk(xp, yp, d, R - S)
        f2, u2 = _wall(0.3, d, (1.0, 0.0))
        assert u1 > 0 and u2 > 0
        f, u = f1 + f2, u1 + u2
    elif name == "above strip edge":      # x' just above R - s: carved, and the bottom pushes
        xp, yp, d = R - S + 0.05, -0.4, SMALL
        f1, u1 = _disk(xp, yp, d, R - S)
        f2, u2 = _wall(0.05, d, (1.0, 0.0))
        f, u = f1 + f2, u1 + u2
    elif name == "square, side +":        # side wall y' = +s/2 only
        xp, yp, d = R - S + 0.8, S / 2 - 0.3, SMALL
        f, u = _wall(0.3, d, (0.0, -1.0))
        assert _disk(xp, yp, d, R - S)[1] == 0
    elif name == "square, side -":        # side wall y' = -s/2 only
        xp, yp, d = R - S + 0.8, -(S / 2 - 0.3), SMALL
        f, u = _wall(0.3, d, (0.0, 1.0))
    elif name == "square, corner":        # bottom and side at once
        xp, yp, d = R - S + 0.3, S / 2 - 0.2, SMALL
        f1, u1 = _wall(0.3, d, (1.0, 0.0))
        f2, u2 = _wall(0.2, d, (0.0, -1.0))
        f3, u3 = _disk(xp, yp, d, R - S)
        f, u = f1 + f2 + f3, u1 + u2 + u3
    else:
        raise KeyError(name)
    return xp, yp, d, f, u


DIGGER_CASES = ["side, radius R", "behind, |y'|<s/2", "below strip", "just outside strip",
                "strip, beyond mouth", "square, empty middle", "square, bottom",
                "above strip edge", "square, side +", "square, side -", "square, corner"]
HEADED = {0.0: ELASTIC, 90.0: ELASTIC.replace({"digger.heading": 90.0}),
          30.0: ELASTIC.replace({"digger.heading": 30.0})}


@pytest.mark.parametrize("heading", sorted(HEADED))
@pytest.mark.parametrize("case", DIGGER_CASES)
def test_grain_against_digger_and_recess(case, heading):
    """docs/model.md §4: contact radius R, or R - s in the strip x' >= R - s, |y'| <= s/2;
    inside the square the recess walls push with the wall law; the digger
    feels the reaction. Checked in the lab frame for rotated headings."""
    xp, yp, d, f_local, u = _digger_case(case)
    e, ep = _frame(heading)
    gf, df, pe = _forces(HEADED[heading], [_in_frame(X0, heading, xp, yp)], [d])
    expected = f_local[0] * e + f_local[1] * ep
    np.testing.assert_allclose(gf[0], expected, **TIGHT)
    np.testing.assert_allclose(df, -expected, **TIGHT)
    assert pe == pytest.approx(u, rel=1e-12, abs=1e-15)


def test_pair_damping_separates_normal_and_tangential_parts():
    """docs/model.md §3: -b_n (v_ij.n) n - b_t (v_ij.t) t on touching grains, with
    b_n != b_t so the two parts cannot be confused."""
    d_ij, r = 0.5 * (SMALL + LARGE), 1.2
    n = np.array([math.cos(-0.4), math.sin(-0.4)])
    t = np.array([-n[1], n[0]])
    pos = np.stack([np.array([7.0, 9.0]) + r * n, [7.0, 9.0]])
    vel = np.array([[0.3, -0.2], [-0.1, 0.5]])
    v_ij = vel[0] - vel[1]
    gf, df, _ = _forces(DAMPED, pos, [SMALL, LARGE], vel=vel)
    damping = gf[0] - EPS * (d_ij - r) / d_ij ** 2 * n
    assert damping @ n == pytest.approx(-B_N * (v_ij @ n), rel=1e-12)
    assert damping @ t == pytest.approx(-B_T * (v_ij @ t), rel=1e-12)
    np.testing.assert_allclose(gf[1], -gf[0], **TIGHT)
    np.testing.assert_allclose(df, 0.0, **TIGHT)


def test_no_damping_without_contact():
    pos = np.array([[7.0, 9.0], [7.0 + 0.5 * (SMALL + LARGE) + 0.01, 9.0]])
    gf, _, _ = _forces(DAMPED, pos, [SMALL, LARGE], vel=np.array([[1.0, 0.3], [-1.0, 0.2]]))
    assert np.all(gf == 0)


def test_base_drag_on_grain_and_digger():
    """-mu v on every body, whatever its mass (docs/model.md §3)."""
    v, V = np.array([[0.4, -0.9]]), np.array([0.25, 0.1])
    gf, df, _ = _forces(DRAG, [(8.0, 8.0)], [LARGE], vel=v, dvel=V)
    np.testing.assert_allclose(gf, -MU * v, **TIGHT)
    np.testing.assert_allclose(df, -MU * V, **TIGHT)


def _digger_contact_with_velocity(scene):
    xp, yp, d = (R + 0.3) * math.cos(2.0), (R + 0.3) * math.sin(2.0), SMALL
    pos = [_in_frame(X0, 0.0, xp, yp)]
    v, V = np.array([[0.3, -0.4]]), np.array([-0.2, 0.15])
    gf, df, _ = _forces(scene, pos, [d], vel=v, dvel=V)
    f_el, _ = _disk(xp, yp, d, R)
    n = np.array([xp, yp]) / math.hypot(xp, yp)
    return gf[0], df, f_el, n, v[0] - V


def test_digger_contacts_are_undamped_by_default():
    """docs/model.md §3 [choice]: no damping on grain-digger contacts unless asked."""
    gf, df, f_el, _, _ = _digger_contact_with_velocity(DAMPED)
    np.testing.assert_allclose(gf, f_el, **TIGHT)
    np.testing.assert_allclose(df, -f_el, **TIGHT)


def test_digger_damping_when_switched_on():
    gf, df, f_el, n, v_rel = _digger_contact_with_velocity(DAMPED_DIGGER)
    t = np.array([-n[1], n[0]])
    damping = gf - f_el
    assert damping @ n == pytest.approx(-B_N * (v_rel @ n), rel=1e-12)
    assert damping @ t == pytest.approx(-B_T * (v_rel @ t), rel=1e-12)
    np.testing.assert_allclose(df, -gf, **TIGHT)


# --------------------------------------------------------------------------
# 2. the worked case (docs/model.md §9)
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def worked():
    return json.loads(REFERENCE.read_text())


def worked_scene(case, boundary):
    c, dg = case["contact"], case["digger"]
    return Scene(
        name="worked", container=Container(case["container"]["length"], case["container"]["width"],
                                           boundary),
        grains=Grains(count=len(case["diameters"])),
        digger=Digger(diameter=dg["diameter"], recess=dg["recess"], start=tuple(dg["start"]),
                      heading=dg["heading_degrees"], mass=dg["mass"]),
        contact=Contact(eps=c["eps"], b_n=c["b_n"], b_t=c["b_t"], mu=c["mu"],
                        digger_damping=c["digger_damping"]))


@pytest.mark.parametrize("boundary", ["walls", "periodic"])
def test_worked_case_forces_at_initial_state(worked, boundary):
    scene = worked_scene(worked, boundary)
    state = worked["forces_at_initial_state"]
    expected = state[boundary]
    gf, df = jaxdig.evaluate_forces(scene, worked["initial_positions"], state["velocities"],
                                    worked["diameters"], worked["digger"]["start"],
                                    state["digger_velocity"])
    pe = jaxdig.potential_energy(scene, worked["initial_positions"], state["velocities"],
                                 worked["diameters"], worked["digger"]["start"])
    np.testing.assert_allclose(np.asarray(gf), expected["grain_forces"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(df), expected["digger_force"], rtol=0, atol=1e-10)
    assert float(pe) == pytest.approx(expected["potential_energy"], rel=0, abs=1e-10)


# --------------------------------------------------------------------------
# 3-5. invariants on random overlapping configurations
# --------------------------------------------------------------------------

def _recess_grains(scene):
    """Grains placed in the recess square: against the bottom, against a
    side, and (with s = 2.5) in its middle touching nothing."""
    R_, s = scene.digger.diameter / 2, scene.digger.recess
    X = scene.digger_start
    pts = [(R_ - s + 0.3, 0.1), (R_ - s + 0.9, s / 2 - 0.3), (R_ - 0.9, 0.0)]
    return np.array([_in_frame(X, scene.digger.heading, x, y) for x, y in pts]), np.full(3, SMALL)


@pytest.fixture(scope="module")
def pbc_config():
    pos, diam, vel = _random_config(PBC, 37, seed=3)
    rpos, rdiam = _recess_grains(PBC)
    pos, diam = np.concatenate([pos, rpos]), np.concatenate([diam, rdiam])
    vel = np.random.default_rng(4).normal(0.0, 0.3, pos.shape)
    return pos, diam, vel


def _bodies(pos, vel, diam, dpos, dvel=(0.0, 0.0)):
    a = lambda x: jnp.asarray(np.asarray(x, float))
    return Bodies(a(pos), a(vel), a(diam), a(dpos), a(dvel))


@pytest.mark.parametrize("digger_damping", [False, True])
def test_newtons_third_law(pbc_config, digger_damping):
    """Without drag and walls the internal forces sum to zero, damping,
    digger contacts and recess walls included."""
    pos, diam, vel = pbc_config
    scene = PBC.replace({"contact.digger_damping": digger_damping})
    model, evaluate = api.compiled_forces(scene)
    f = evaluate(_bodies(pos, vel, diam, PBC.digger_start, (0.2, -0.1)),
                 all_pairs(len(pos)), params_from_scene(scene))
    total = np.sum(np.asarray(f.grain_force), axis=0) + np.asarray(f.digger_force)
    assert np.max(np.abs(f.grain_force)) > 0.1          # the configuration is loaded
    np.testing.assert_allclose(total, 0.0, **TIGHT)


def test_a_term_left_out_is_exactly_its_contribution_missing(pbc_config):
    """``make_model(leave_out=)`` (for the step-cost benchmark) drops just
    the named term: without ``digger_elastic`` the grains lose the digger's
    contact forces (``model.digger_contacts``) and the digger their
    reaction; without ``grain_damping`` the velocities stop mattering. Names
    that are not the scene's terms, or the elastic contacts, are refused."""
    pos, diam, vel = pbc_config
    scene = PBC.replace({"contact.digger_damping": False})
    p = params_from_scene(scene)
    b = _bodies(pos, vel, diam, PBC.digger_start, (0.2, -0.1))
    idx = all_pairs(len(pos))
    full = make_model(scene).forces(b, idx, p)
    no_digger = make_model(scene, leave_out=("digger_elastic",))
    rows, energy = make_model(scene).digger_contacts(b, p)
    on_grains = np.sum(np.asarray(rows), axis=0)
    assert np.max(np.abs(on_grains)) > 0.1                # the digger is loaded
    part = no_digger.forces(b, idx, p)
    np.testing.assert_allclose(np.asarray(full.grain_force) - np.asarray(part.grain_force), on_grains,
                               **TIGHT)
    np.testing.assert_allclose(np.asarray(full.digger_force) - np.asarray(part.digger_force),
                               -on_grains.sum(axis=0), **TIGHT)
    np.testing.assert_allclose(float(full.energy) - float(part.energy), float(np.sum(energy)), **TIGHT)
    undamped = make_model(scene, leave_out=("grain_damping",))
    plain = scene.replace({"contact.b_n": 0.0, "contact.b_t": 0.0})   # the scene's own switch
    np.testing.assert_allclose(np.asarray(undamped.forces(b, idx, p).grain_force),
                               np.asarray(make_model(plain).forces(b, idx, params_from_scene(plain))
                                          .grain_force), **TIGHT)
    assert not np.allclose(np.asarray(undamped.forces(b, idx, p).grain_force),
                           np.asarray(full.grain_force), rtol=0, atol=1e-6)
    assert "grain_damping" not in undamped.term_names and "grain_damping" in make_model(scene).term_names
    for bad in (("grain_elastic",), ("container_walls",), ("nonsense",)):
        with pytest.raises(ValueError, match=f"leave_out: {bad[0]} cannot be left out.*grain_damping"):
            make_model(scene, leave_out=bad)
    for bad in ("grain_damping", None):
        with pytest.raises(ValueError, match="leave_out = .*: must be a tuple of term names"):
            make_model(scene, leave_out=bad)


def _touches_recess_wall(pos, diam, scene):
    R_, s = scene.digger.diameter / 2, scene.digger.recess
    e, ep = _frame(scene.digger.heading)
    dr = pos - np.asarray(scene.digger_start)
    dr = dr - np.asarray(scene.box) * np.round(dr / np.asarray(scene.box))
    x, y = dr @ e, dr @ ep
    inside = (x >= R_ - s) & (x <= R_) & (np.abs(y) <= s / 2)
    h = np.minimum(np.minimum(x - (R_ - s), s / 2 - y), y + s / 2)
    return inside & (2 * h < diam)


def _energy_grad(model, p):
    """(forces, -grad E) of ``model`` with a fixed neighbour list, jitted."""
    @jax.jit
    def run(b, idx):
        energy = lambda pos, dpos: model.forces(b._replace(pos=pos, dpos=dpos), idx, p).energy
        gpos, gdpos = jax.grad(energy, argnums=(0, 1))(b.pos, b.dpos)
        f = model.forces(b, idx, p)
        return f.grain_force, f.digger_force, -gpos, -gdpos
    return run


@pytest.fixture(scope="module")
def energy_grad():
    """The periodic scene's conservative model (damping and drag left out)."""
    return _energy_grad(make_model(PBC, conservative=True), params_from_scene(PBC))


def test_forces_are_minus_energy_gradient(pbc_config, energy_grad):
    """F = -grad E for grains and digger, recess carving included, where no
    grain touches a recess wall (those follow the wall law, next test)."""
    pos, diam, vel = pbc_config
    keep = ~_touches_recess_wall(pos, diam, PBC)
    pos, diam, vel = pos[keep], diam[keep], vel[keep]
    assert keep.sum() >= 30 and (~keep).sum() >= 2
    dpos = PBC.digger_start
    gf, df, mgp, mgd = energy_grad(_bodies(pos, vel, diam, dpos), all_pairs(len(pos)))
    assert np.linalg.norm(np.asarray(df)) > 0.01 and np.max(np.abs(gf)) > 0.1
    np.testing.assert_allclose(np.asarray(gf), np.asarray(mgp), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(df), np.asarray(mgd), rtol=0, atol=1e-12)


def test_wall_force_is_half_the_wall_energy_gradient(energy_grad):
    """docs/model.md §3's wall: force eps (d - 2h)/d^2 but energy eps/2 (1 - 2h/d)^2,
    whose gradient is twice that force. Checked on a recess side wall (the
    same law) in the periodic scene: -grad E = 2 F there."""
    R_, s, d = PBC_R, PBC_S, SMALL
    pos = np.array([_in_frame(PBC.digger_start, PBC.digger.heading, R_ - s + 0.9, s / 2 - 0.3)])
    assert _touches_recess_wall(pos, np.array([d]), PBC).all()
    gf, df, mgp, mgd = energy_grad(_bodies(pos, np.zeros((1, 2)), [d], PBC.digger_start),
                                   all_pairs(1))
    e, ep = _frame(PBC.digger.heading)
    wall = PBC.contact.eps * (d - 2 * 0.3) / d ** 2 * -ep
    np.testing.assert_allclose(np.asarray(gf)[0], wall, **TIGHT)
    np.testing.assert_allclose(np.asarray(mgp)[0], 2 * wall, **TIGHT)
    np.testing.assert_allclose(np.asarray(mgd), -2 * wall, **TIGHT)


def test_container_wall_factor_two():
    """The same factor 2 at a container wall, against the stated energy."""
    h, d = 0.6, LARGE
    run = _energy_grad(make_model(ELASTIC), params_from_scene(ELASTIC))
    gf, _, mgp, _ = run(_bodies([(h, 10.0)], np.zeros((1, 2)), [d], X0), all_pairs(1))
    np.testing.assert_allclose(np.asarray(gf)[0], [EPS * (d - 2 * h) / d ** 2, 0], **TIGHT)
    np.testing.assert_allclose(np.asarray(mgp), 2 * np.asarray(gf), **TIGHT)


NL_SCENES = {"walls": DAMPED_DIGGER.replace({"container.length": 14.0, "container.width": 12.0,
                                             "digger.start": [7.0, 6.0], "grains.count": 50}),
             "periodic": PBC}


@functools.lru_cache(maxsize=None)
def _nl_setup(name):
    # the half list as built: the tests below compare the formats with it
    scene = NL_SCENES[name].replace({"numerics.neighbor_format": "half"})
    pos, diam, vel = _random_config(scene, 50, seed=7, margin=0.3)
    if not scene.periodic:
        # a grain pressed past the wall still finds its neighbour
        pos[:2], diam[:2] = [[-0.2, 4.0], [0.6, 4.3]], [LARGE, SMALL]
    model, evaluate = api.compiled_forces(scene)
    b = _bodies(pos, vel, diam, scene.digger_start, (0.1, 0.2))
    return scene, model, evaluate, b


@pytest.fixture(scope="module", params=sorted(NL_SCENES))
def nl_case(request):
    return _nl_setup(request.param)


def test_neighbour_list_equals_all_pairs(nl_case):
    scene, model, evaluate, b = nl_case
    p = params_from_scene(scene)
    nbrs = allocate_neighbors(model, b.pos, model.capacity)
    assert not bool(overflowed(nbrs))
    f_nl = evaluate(b, nbrs.idx, p)
    f_all = evaluate(b, all_pairs(b.pos.shape[0]), p)
    assert np.max(np.abs(f_all.grain_force)) > 0.1
    for a, c in zip(f_nl, f_all):
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), **TIGHT)


def test_half_and_dense_lists_give_the_same_forces(nl_case):
    """numerics.neighbor_format: the half list holds every pair of the dense
    list once (j < i), and the forces, energy and digger force agree with
    the dense list's to rounding, walls and periodic images included."""
    scene, model, evaluate, b = nl_case
    assert model.half
    dense_scene = scene.replace({"numerics.neighbor_format": "dense"})
    dense_model, dense_evaluate = api.compiled_forces(dense_scene)
    assert not dense_model.half
    n = b.pos.shape[0]
    half_idx = np.asarray(allocate_neighbors(model, b.pos, model.capacity).idx)
    dense_idx = np.asarray(allocate_neighbors(dense_model, b.pos, dense_model.capacity).idx)
    real = half_idx[1] < n
    assert half_idx.shape[0] == 2 and np.all(half_idx[0, real] < half_idx[1, real])
    half_pairs = set(zip(half_idx[0, real], half_idx[1, real]))
    dense_pairs = {(min(i, j), max(i, j)) for i in range(n) for j in dense_idx[i] if j < n}
    assert len(half_pairs) == real.sum() and half_pairs == dense_pairs
    p = params_from_scene(scene)
    f_half = evaluate(b, jnp.asarray(half_idx), p)
    f_dense = dense_evaluate(b, jnp.asarray(dense_idx), p)
    assert np.max(np.abs(f_half.grain_force)) > 0.1
    for a, c in zip(f_half, f_dense):
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), **TIGHT)


def test_complex_and_real_pair_updates_give_the_same_forces(nl_case, monkeypatch):
    """The half list scatters its pair forces as one complex array on the
    CPU (``complex_update``, the CPU default) and as [P, 2] reals
    elsewhere: the same sums in the same order, so the forces, energy and
    digger force agree to rounding (XLA may contract a * b + c into an FMA
    in one form's fusions and not the other's), walls, padding entries and
    periodic images included."""
    from jaxdig.physics import terms as T

    scene, model, evaluate, b = nl_case
    idx = allocate_neighbors(model, b.pos, model.capacity).idx
    assert bool(np.any(np.asarray(idx)[1] == b.pos.shape[0]))  # padding entries present
    p = params_from_scene(scene)
    # the scene's own model (the backend's default form) scatters complex on the CPU
    default_hlo = jax.jit(model.forces).lower(b, idx, p).as_text()
    assert ("complex<" in default_hlo) == (jax.default_backend() == "cpu")
    original = T.pair_geometry
    out = {}
    for form in (True, False):
        monkeypatch.setattr(T, "pair_geometry", functools.partial(original, complex_update=form))
        forces = jax.jit(compose.make_model(scene).forces)
        assert ("complex<" in forces.lower(b, idx, p).as_text()) == form
        out[form] = forces(b, idx, p)
    assert np.max(np.abs(out[True].grain_force)) > 0.1
    for a, c in zip(out[True], out[False]):
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), **TIGHT)


def _reach_pairs(scene, b, idx):
    """The pairs of a half ``idx`` within their own contact distance plus
    the skin, in the list's order (numpy, minimum images)."""
    pos, diam, n = np.asarray(b.pos), np.asarray(b.diam), b.pos.shape[0]
    out = []
    for j, i in zip(*np.asarray(idx)):
        if i < n and j < n:
            d = pos[i] - pos[j]
            if scene.periodic:
                d -= np.asarray(scene.box) * np.round(d / np.asarray(scene.box))
            if np.hypot(*d) < 0.5 * (diam[i] + diam[j]) + scene.numerics.skin:
                out.append((j, i))
    return out


def test_pruned_half_list_keeps_the_pairs_in_reach_and_the_same_forces(nl_case):
    """``half-pruned``: of the half list's pairs it keeps exactly those
    within their own contact distance plus the skin, in the half list's
    order, in fewer slots (``prune_ratio``); the grain and digger forces
    are the half list's bit for bit (a dropped pair's force is an exact
    zero, and the scatter keeps the order), the energy to rounding (a sum
    over fewer slots), walls and periodic images included. Moved past skin/2 it
    is pruned again from jax-md's rebuilt list; too few slots overflow."""
    scene, model, evaluate, b = nl_case
    pscene = scene.replace({"numerics.neighbor_format": "half-pruned"})
    pmodel = compose.make_model(pscene)
    assert pmodel.half and pmodel.pruned and 0.5 < pmodel.prune_ratio < 1
    p = params_from_scene(scene)
    half = allocate_neighbors(model, b.pos, model.capacity)
    pruned = allocate_neighbors(pmodel, b.pos, pmodel.capacity, b.diam)
    assert not bool(overflowed(pruned))
    assert pruned.pairs.shape == (2, neighbors.pruned_slots(pmodel, pmodel.capacity))
    assert pruned.pairs.shape[1] < half.idx.shape[1]
    n = b.pos.shape[0]
    # allocated without the digger's position: every grain its candidate
    assert not pruned.tracks_digger and np.array_equal(np.asarray(pruned.near), np.arange(n))
    kept = [(j, i) for j, i in zip(*np.asarray(pruned.pairs)) if i < n]
    assert kept == _reach_pairs(scene, b, half.idx)
    assert 0 < len(kept) < int(np.sum(np.asarray(half.idx)[1] < n))
    f_half, f_pruned = evaluate(b, half.idx, p), evaluate(b, pruned.idx, p)
    assert np.max(np.abs(f_half.grain_force)) > 0.1
    np.testing.assert_array_equal(np.asarray(f_pruned.grain_force), np.asarray(f_half.grain_force))
    np.testing.assert_array_equal(np.asarray(f_pruned.digger_force),
                                  np.asarray(f_half.digger_force))
    np.testing.assert_allclose(float(f_pruned.energy), float(f_half.energy), rtol=1e-14)
    # a small move keeps the list; one past skin/2 rebuilds and prunes again
    small = neighbors.update_neighbors(pmodel, pruned, b.pos + 0.1 * pscene.numerics.skin)
    np.testing.assert_array_equal(np.asarray(small.pairs), np.asarray(pruned.pairs))
    shift = np.zeros_like(np.asarray(b.pos))
    shift[0] = [0.6 * pscene.numerics.skin, 0.0]
    moved = b._replace(pos=b.pos + shift)
    again = neighbors.update_neighbors(pmodel, pruned, moved.pos)
    fresh = allocate_neighbors(pmodel, moved.pos, pmodel.capacity, b.diam)
    np.testing.assert_array_equal(np.asarray(again.pairs), np.asarray(fresh.pairs))
    np.testing.assert_array_equal(np.asarray(again.reference_position),
                                  np.asarray(pmodel.to_cells(moved.pos)))
    # too few slots: the overflow flag the engine grows the lists on
    _, full = neighbors.prune_pairs(pmodel, half.idx, b.pos, b.diam, len(kept))
    _, short = neighbors.prune_pairs(pmodel, half.idx, b.pos, b.diam, len(kept) - 1)
    assert not bool(full) and bool(short)
    assert bool(overflowed(pruned._replace(error=short)))
    with pytest.raises(ValueError, match="diameters"):
        allocate_neighbors(pmodel, b.pos, pmodel.capacity)


def test_pruned_list_tracks_the_grains_that_can_touch_the_digger(nl_case):
    """A pruned list allocated with the digger's position lists, in index
    order, exactly the grains within ``max(R + d_i/2, hypot(R, s/2)) + 2.5
    skin`` of its centre (``near``, ``digger_slots`` slots); the forces over it are those over
    every grain (the digger's contacts evaluated on ``near`` only). Then,
    for random moves of every grain and of the digger by up to one skin
    each (what the rebuild rules allow between two listings: a grain moves
    up to skin/2 from jax-md's reference on either side of a listing that
    the digger triggered), every
    grain left out still feels an exact zero from the digger (disk and
    recess), while the listed ones include grains that touch it. The
    digger moving past one skin makes the list stale (``needs_rebuild``)
    and ``update_neighbors`` lists the candidates again around it, as a
    fresh allocation does; below one skin it keeps them. Too few slots
    overflow; a list that tracks the digger refuses updates without its
    position."""
    scene, model, evaluate, b = nl_case
    pscene = scene.replace({"numerics.neighbor_format": "half-pruned"})
    pmodel = compose.make_model(pscene)
    p = params_from_scene(scene)
    n = b.pos.shape[0]
    skin = pscene.numerics.skin
    # grains against the digger: two at its surface, one in the recess
    pos = np.asarray(b.pos).copy()
    e = np.asarray(scene.heading_vector)
    x0 = np.asarray(b.dpos)
    pos[5] = x0 + (R + 0.3) * np.array([-e[1], e[0]])
    pos[6] = x0 - (R + 0.4) * e
    pos[7] = x0 + (R - 0.5 * S) * e
    b = b._replace(pos=jnp.asarray(pos))
    nbrs = allocate_neighbors(pmodel, b.pos, pmodel.capacity, b.diam, b.dpos)
    assert nbrs.tracks_digger and not bool(overflowed(nbrs))
    assert nbrs.near.shape == (neighbors.digger_slots(pmodel, pmodel.capacity, n),)
    dr = np.asarray(jax.vmap(pmodel.displacement, (0, None))(b.pos, b.dpos))
    reach = np.maximum(R + 0.5 * np.asarray(b.diam), np.hypot(R, 0.5 * S)) + 2.5 * skin
    listed = [int(i) for i in np.asarray(nbrs.near) if i < n]
    assert listed == [i for i in range(n) if np.hypot(*dr[i]) < reach[i]]
    assert {5, 6, 7} <= set(listed) and len(listed) < n
    np.testing.assert_array_equal(np.asarray(nbrs.near_ref), np.asarray(b.dpos))
    f_all = evaluate(b, nbrs.pairs, p)
    f_near = evaluate(b, nbrs.idx, p)
    for a, c in zip(f_near, f_all):
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-14, atol=1e-15)
    left_out = np.setdiff1d(np.arange(n), listed)
    rng = np.random.default_rng(3)
    contacts = jax.jit(lambda b: terms.sum_rows(pmodel.digger_contacts(b, p)[0]))
    touching = 0
    for _ in range(20):
        step = rng.normal(size=(n, 2))
        step *= (skin * rng.random(n) / np.hypot(*step.T))[:, None]
        dstep = rng.normal(size=2)
        dstep *= skin * rng.random() / np.hypot(*dstep)
        moved = b._replace(pos=b.pos + step, dpos=b.dpos + dstep)
        on = np.asarray(contacts(moved))
        assert np.all(on[left_out] == 0.0)
        touching += int(np.sum(np.any(on[listed] != 0.0, axis=1)))
    assert touching > 0
    # the worst case: the nearest grain left out moved one skin straight at
    # the digger, and the digger one skin straight at it
    k = left_out[np.argmin(np.hypot(*dr[left_out].T) - reach[left_out])]
    u = dr[k] / np.hypot(*dr[k])
    worst = b._replace(pos=b.pos.at[k].add(-skin * u), dpos=b.dpos + skin * u)
    assert np.all(np.asarray(contacts(worst))[k] == 0.0)
    # a grain moved past skin/2 (jax-md rebuilds): listed again where the
    # digger is, here taking in the grain just out of reach
    inward = b._replace(pos=b.pos.at[k].add(-0.6 * skin * u))
    again = neighbors.update_neighbors(pmodel, nbrs, inward.pos, b.dpos)
    fresh = allocate_neighbors(pmodel, inward.pos, pmodel.capacity, b.diam, b.dpos)
    np.testing.assert_array_equal(np.asarray(again.near), np.asarray(fresh.near))
    assert k in np.asarray(again.near) and k not in np.asarray(nbrs.near)
    # the digger past one skin: stale, and listed again around it
    check = jax.jit(lambda x, X: neighbors.needs_rebuild(pmodel, nbrs, x, dpos=X))
    for frac, stale in ((0.9, False), (1.1, True)):
        dpos = b.dpos + frac * skin * jnp.asarray(e)
        assert bool(check(b.pos, dpos)) == stale
        again = neighbors.update_neighbors(pmodel, nbrs, b.pos, dpos)
        if stale:
            fresh = allocate_neighbors(pmodel, b.pos, pmodel.capacity, b.diam, dpos)
            np.testing.assert_array_equal(np.asarray(again.near), np.asarray(fresh.near))
            np.testing.assert_array_equal(np.asarray(again.near_ref), np.asarray(dpos))
        else:
            np.testing.assert_array_equal(np.asarray(again.near), np.asarray(nbrs.near))
            np.testing.assert_array_equal(np.asarray(again.near_ref), np.asarray(b.dpos))
        np.testing.assert_array_equal(np.asarray(again.pairs), np.asarray(nbrs.pairs))
    # too few slots: the overflow flag the engine grows the lists on
    _, full = neighbors.list_near(pmodel, b.pos, b.diam, b.dpos, len(listed))
    _, short = neighbors.list_near(pmodel, b.pos, b.diam, b.dpos, len(listed) - 1)
    assert not bool(full) and bool(short)
    assert bool(overflowed(nbrs._replace(near_error=short)))
    # the flags are sticky: listing again (the digger moved, or a grain)
    # does not clear them; only a new allocation does
    flagged = nbrs._replace(near_error=jnp.asarray(True), error=jnp.asarray(True))
    for x, X in ((b.pos, b.dpos + 1.1 * skin * jnp.asarray(e)), (inward.pos, b.dpos)):
        kept = neighbors.update_neighbors(pmodel, flagged, x, X)
        assert bool(kept.near_error) and bool(kept.error)
    with pytest.raises(ValueError, match="digger"):
        neighbors.needs_rebuild(pmodel, nbrs, b.pos)
    with pytest.raises(ValueError, match="digger"):
        neighbors.update_neighbors(pmodel, nbrs, b.pos)


def test_digger_candidates_reach_the_corners_of_a_wide_recess():
    """A recess wider than ``2 sqrt(R d + d^2/4)`` puts the corners of its
    mouth farther than ``R + d/2`` from the digger's centre: a grain resting
    just inside a corner feels the side wall, and the pruned list must list
    it (``max(R + d_i/2, hypot(R, s/2))``), so that the forces over the
    candidates are those over every grain."""
    scene = NL_SCENES["walls"].replace({"digger.diameter": 40.0, "digger.recess": 19.5,
                                        "container.length": 60.0, "container.width": 50.0,
                                        "digger.start": [30.0, 25.0],
                                        "numerics.neighbor_format": "half-pruned"})
    model = compose.make_model(scene)
    radius, s = 20.0, 19.5
    model_half, evaluate = api.compiled_forces(scene.replace({"numerics.neighbor_format": "half"}))
    x0 = np.asarray(scene.digger_start)
    e = np.asarray(scene.heading_vector)
    side = np.array([-e[1], e[0]])
    pos = np.array([x0 + (radius - 0.1) * e + (s / 2 - 0.2) * side, [2.0, 2.0], [57.0, 47.0]])
    # beyond R + d/2 plus the whole margin: a disk-only rule would miss it
    assert np.hypot(*(pos[0] - x0)) > radius + SMALL / 2 + neighbors.DIGGER_MARGIN * 0.3
    diam = np.array([SMALL, SMALL, LARGE])
    b = _bodies(pos, np.zeros_like(pos), diam, x0, (0.0, 0.0))
    p = params_from_scene(scene)
    nbrs = allocate_neighbors(model, b.pos, model.capacity, b.diam, b.dpos)
    # (three grains are fewer than the list's slots, so it lists them all;
    # the rule itself, into two slots:)
    near, overflow = neighbors.list_near(model, b.pos, b.diam, b.dpos, 2)
    assert near.tolist() == [0, 3] and not bool(overflow)
    f_all = evaluate(b, nbrs.pairs, p)
    f_near = evaluate(b, neighbors.PairIndex(nbrs.pairs, near), p)
    assert abs(float(f_all.grain_force[0, 1])) > 0.1  # the side wall pushes it
    for a, c in zip(f_near, f_all):
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-14, atol=1e-15)


def test_skin_check_sequenced_after_the_step_keeps_its_answer(nl_case):
    """``needs_rebuild(..., after=pe)`` (the engine's form, which orders the
    check after the force evaluation) answers as the plain check: False for
    moves below skin/2, True once one grain has moved past it, whatever the
    finite energy it waits for; a NaN energy (a blown-up state, which the
    health check stops) reads as no rebuild."""
    scene, model, evaluate, b = nl_case
    nbrs = allocate_neighbors(model, b.pos, model.capacity)
    skin = scene.numerics.skin
    shift = np.zeros_like(np.asarray(b.pos))
    shift[3] = [0.0, 0.45 * skin]
    near, far = b.pos + shift, b.pos + 0.6 / 0.45 * shift
    check = jax.jit(lambda x, e: (neighbors.needs_rebuild(model, nbrs, x),
                                  neighbors.needs_rebuild(model, nbrs, x, after=e)))
    for e in (0.0, 3.7e-13, 2.5e4):
        assert [bool(v) for v in check(near, e)] == [False, False]
        assert [bool(v) for v in check(far, e)] == [True, True]
    assert not bool(check(far, float("nan"))[1])


def test_sequenced_after_keeps_every_bit():
    """``sequenced_after(x, e)`` is ``x`` bit for bit for any finite ``e``:
    signed zeros, tiny and huge values and NaN entries of ``x`` included,
    in float64 and float32; a NaN or infinite ``e`` makes it NaN (the
    health check then stops the loop). (Subnormals are flushed to zero, as
    by every arithmetic kernel of XLA's CPU backend.)"""
    x64 = np.array([0.0, -0.0, 2.3e-308, -1.2e-38, 1e308, -3.25, np.nan, np.inf])
    f = jax.jit(neighbors.sequenced_after)
    for x in (x64, x64.astype(np.float32)):
        for e in (0.0, -0.0, 3.7e-13, -2.5e4, float(np.finfo(x.dtype).max)):
            y = np.asarray(f(jnp.asarray(x), jnp.asarray(e, x.dtype)))
            assert y.dtype == x.dtype
            assert np.array_equal(y.view(np.uint8), x.view(np.uint8)), (x.dtype, e)
        for e in (np.nan, np.inf):
            assert np.isnan(np.asarray(f(jnp.asarray(x), jnp.asarray(e, x.dtype)))).all()


def test_periodic_forces_ignore_unwrapping():
    """Positions are stored unwrapped: whole-box shifts change nothing."""
    scene, model, evaluate, b = _nl_setup("periodic")
    p = params_from_scene(scene)
    shift = np.random.default_rng(0).integers(-3, 4, b.pos.shape) * np.asarray(scene.box)
    moved = b._replace(pos=b.pos + shift, dpos=b.dpos + 2 * np.asarray(scene.box))
    f0 = evaluate(b, allocate_neighbors(model, b.pos, model.capacity).idx, p)
    f1 = evaluate(moved, allocate_neighbors(model, moved.pos, model.capacity).idx, p)
    for a, c in zip(f0, f1):
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), **TIGHT)


def test_small_neighbour_list_reports_overflow(nl_case):
    scene, model, _, b = nl_case
    assert bool(overflowed(allocate_neighbors(model, b.pos, 2)))


# --------------------------------------------------------------------------
# 6. only the effects a scene calls for are traced
# --------------------------------------------------------------------------

def _scopes(scene, *, conservative=False):
    """Equation count per top-level named scope of the traced force function."""
    model = make_model(scene, conservative=conservative)
    return model, scope_counts(model, scene)


def test_default_scene_traces_every_effect_but_digger_damping():
    model, scopes = _scopes(DAMPED.replace({"contact.mu": MU}))
    assert model.term_names == ("grain_elastic", "grain_damping", "digger_elastic",
                                "container_walls", "base_drag")
    assert set(model.term_names) <= set(scopes)
    assert "digger_damping" not in scopes


def test_digger_damping_traced_when_switched_on():
    model, scopes = _scopes(DAMPED_DIGGER)
    assert "digger_damping" in scopes and "digger_damping" in model.term_names
    # asked for, but without any damping coefficient it has nothing to do
    model, scopes = _scopes(ELASTIC.replace({"contact.digger_damping": True}))
    assert "digger_damping" not in scopes and "digger_damping" not in model.term_names


def test_periodic_scene_has_no_walls():
    model, scopes = _scopes(PBC)
    assert "container_walls" not in scopes and "container_walls" not in model.term_names


def test_undamped_undragged_scene_has_only_elastic_terms():
    model, scopes = _scopes(ELASTIC)
    assert model.term_names == ("grain_elastic", "digger_elastic", "container_walls")
    assert not {"grain_damping", "digger_damping", "base_drag"} & set(scopes)


def test_conservative_model_drops_velocity_terms():
    scene = DAMPED_DIGGER.replace({"contact.mu": MU})
    model, scopes = _scopes(scene, conservative=True)
    assert model.term_names == ("grain_elastic", "digger_elastic", "container_walls")
    assert not {"grain_damping", "digger_damping", "base_drag"} & set(scopes)


def test_absent_tangential_and_recess_parts_shrink_the_program():
    _, both = _scopes(DAMPED)
    _, normal_only = _scopes(DAMPED.replace({"contact.b_t": 0.0}))
    _, tangential_only = _scopes(DAMPED.replace({"contact.b_n": 0.0}))
    assert normal_only["grain_damping"] < both["grain_damping"]
    assert tangential_only["grain_damping"] < both["grain_damping"]
    _, no_recess = _scopes(ELASTIC.replace({"digger.recess": 0.0}))
    _, recess = _scopes(ELASTIC)
    assert no_recess["digger_elastic"] < recess["digger_elastic"]


# --------------------------------------------------------------------------
# 8. no recompilation on a second call
# --------------------------------------------------------------------------

def test_new_values_do_not_recompile(pbc_config):
    pos, diam, vel = pbc_config
    model, evaluate = api.compiled_forces(PBC)
    idx = all_pairs(len(pos))
    p = params_from_scene(PBC)
    f1 = evaluate(_bodies(pos, vel, diam, PBC.digger_start), idx, p)
    size = evaluate._cache_size()
    # new coefficients, as a changed scene gives them: same shapes and dtypes
    p2 = params_from_scene(PBC.replace({"contact.eps": 2.0, "contact.b_n": 0.1,
                                        "digger.diameter": 5.5, "digger.heading": 90.0}))
    f2 = evaluate(_bodies(pos + 0.1, -vel, diam, (5.0, 5.0)), idx, p2)
    assert evaluate._cache_size() == size
    assert not np.allclose(np.asarray(f1.grain_force), np.asarray(f2.grain_force))
    # an equal scene, built anew, finds the same compiled function
    assert api.compiled_forces(Scene.from_dict(PBC.to_dict()))[1] is evaluate


def test_params_are_traced_not_baked_in(pbc_config):
    """A trace counter: new coefficient values reuse the one trace."""
    pos, diam, vel = pbc_config
    model = make_model(PBC)
    traces = []

    @jax.jit
    def evaluate(b, idx, p):
        traces.append(1)
        return model.forces(b, idx, p)

    idx = all_pairs(len(pos))
    p = params_from_scene(PBC)
    b = _bodies(pos, vel, diam, PBC.digger_start)
    evaluate(b, idx, p)
    for eps in (0.5, 3.0):
        evaluate(b._replace(pos=b.pos * 1.01), idx, p._replace(eps=jnp.asarray(eps, jnp.float64)))
    assert len(traces) == 1 and evaluate._cache_size() == 1


@pytest.mark.parametrize("change, message", [
    ({"pos": np.zeros((3,))}, r"positions has shape \[3\]: must be \[N, 2\]"),
    ({"diam": np.ones(2)}, r"diameters has shape \[2\]: must be \[N\] = \[3\], as positions"),
    ({"vel": np.zeros((3, 3))}, r"velocities has shape \[3, 3\]: must be \[N, 2\] = \[3, 2\]"),
    ({"dpos": np.zeros((1, 2))}, r"digger_position has shape \[1, 2\]: must be \[2\]"),
    ({"dvel": [np.inf, 0.0]}, r"digger_velocity: must be finite"),
    ({"scene": "tiny"}, r"scene: must be a jaxdig Scene, not str"),
])
def test_evaluate_forces_names_a_bad_argument(change, message):
    """A wrong shape (was numpy's broadcast error or a silent reshape) or a
    non-finite value (NaN forces) is one ArgumentError naming the argument,
    before anything is compiled."""
    from jaxdig.errors import ArgumentError

    args = {"scene": ELASTIC, "pos": np.array([[1.0, 1.0], [3.0, 1.0], [5.0, 1.0]]),
            "vel": None, "diam": np.ones(3), "dpos": X0, "dvel": None}
    args.update(change)
    with pytest.raises(ArgumentError, match=message):
        jaxdig.evaluate_forces(args["scene"], args["pos"], args["vel"], args["diam"],
                               args["dpos"], args["dvel"])


def test_forces_against_the_gradient_of_the_energy_through_the_public_api():
    """jax.grad goes through potential_energy (its array checks pass a
    tracer on). On the elastic scene (no damping, no friction): a grain's
    force from other grains and the digger's disk is minus the gradient of
    the energy; from mirror-image walls (here the recess's) it is half of it,
    as docs/model.md §3 gives the wall law (force eps (d - 2h)/d^2, energy
    eps/2 (1 - 2h/d)^2; README, "Deviations and choices"). So the digger's
    gradient counts the recess walls' reaction twice: -F_d + F_0."""
    pos = np.array([[X0[0] + R - S + 0.4, X0[1] + S / 2 - 0.4],  # in the recess's corner
                    [X0[0] - R - 0.3, X0[1] + 0.1],        # on the disk's back
                    [X0[0] - R - 1.1, X0[1] + 0.3],        # touching the grain before it
                    [5.0, 5.0]])                            # alone
    diam = np.ones(4)
    energy = lambda p, X: jaxdig.potential_energy(ELASTIC, p, None, diam, X)
    g_pos, g_dig = (np.asarray(g) for g in
                    jax.grad(energy, argnums=(0, 1))(jnp.asarray(pos), jnp.asarray(X0)))
    gf, df = (np.asarray(f) for f in jaxdig.evaluate_forces(ELASTIC, pos, None, diam, X0, None))
    # (every grain but the lone one is pushed)
    assert np.all(np.linalg.norm(gf[:3], axis=1) > 0.1) and np.all(gf[3] == 0.0)
    np.testing.assert_allclose(g_pos[1:], -gf[1:], **TIGHT)
    np.testing.assert_allclose(g_pos[0], -2.0 * gf[0], **TIGHT)
    np.testing.assert_allclose(g_dig, -df + gf[0], **TIGHT)


# -- the cell grid of big packings (jaxdig.physics.neighbors.CellGrid) --------

def _big(boundary):
    base = "paper-0.762-pbc" if boundary == "periodic" else "paper-0.762"
    return jaxdig.preset(base).replace({"container.length": 40.0, "container.width": 40.0,
                                        "digger.start": [14.0, 20.0]})


def _lattice(scene, spacing, seed, count=None):
    """Centres on a triangular lattice of ``spacing`` (jittered, shifted
    at random) filling the box: ``count`` of them at random (all: None),
    the scene's grain count by default."""
    rng = np.random.default_rng(seed)
    L, W = scene.box
    rows = np.arange(0.0, W, spacing * math.sqrt(3) / 2)
    pts = np.array([[(i % 2) * spacing / 2 + x, y] for i, y in enumerate(rows)
                    for x in np.arange(0.0, L - spacing / 2, spacing)])
    pts = (pts + rng.uniform(0, spacing, 2)) % np.asarray(scene.box)
    pts = pts[rng.permutation(len(pts))[:scene.n_grains if count is None else count]]
    return jnp.asarray(pts + rng.normal(0, 1e-3, pts.shape) * (count is None))


@pytest.mark.parametrize("boundary", ["periodic", "walls"])
def test_big_packings_share_one_cell_grid_sized_from_the_scene(boundary):
    """Above CELL_LIST_MIN_GRAINS every list of a model is built on one cell
    grid: lists allocated from different positions have the same static
    structure (one compiled chunk for every run and every grown list) and
    the scene's cell capacity; they hold the same pairs as the all-pairs
    rule (centres within the list radius plus the skin)."""
    scene = _big(boundary)
    assert scene.n_grains >= neighbors.CELL_LIST_MIN_GRAINS
    model = make_model(scene)
    assert model.cells is not None
    n = scene.n_grains
    diam = jnp.asarray(np.where(np.arange(n) % 2, scene.grains.size_ratio, 1.0))
    lists = []
    for seed in (0, 1):
        pos = _lattice(scene, 1.35, seed)
        nbrs = allocate_neighbors(model, pos, model.capacity, diam)
        assert not bool(overflowed(nbrs))
        assert nbrs.inner.cell_list_capacity == model.cells.capacity
        assert nbrs.inner.cell_list_fn is model.cells.fns
        lists.append(nbrs)
        # the kept pairs: every pair within its contact distance plus the skin
        p = np.asarray(pos)
        d = np.asarray(jax.vmap(jax.vmap(model.displacement, (None, 0)), (0, None))(pos, pos))
        r = np.hypot(d[..., 0], d[..., 1])
        reach = 0.5 * (np.asarray(diam)[:, None] + np.asarray(diam)[None, :]) + scene.numerics.skin
        want = {(i, j) for i, j in zip(*np.nonzero(np.triu(r < reach, 1)))}
        kept = np.asarray(nbrs.pairs)
        got = {tuple(sorted(c)) for c in kept.T if c[0] < n and c[1] < n}
        assert got == want and len(p) == n
    t0, t1 = (jax.tree_util.tree_structure(nb) for nb in lists)
    assert t0 == t1


def test_the_cell_capacity_bounds_the_densest_packing():
    """No cell of the grid can hold more centres than its capacity while
    they keep CELL_MIN_SPACING apart: a triangular lattice at that spacing
    (the densest), at several offsets, never overflows the grid."""
    scene = _big("periodic")
    model = make_model(scene)
    grid = model.cells
    for seed in range(4):
        pos = _lattice(scene, neighbors.CELL_MIN_SPACING, seed, count=10 ** 6)
        assert pos.shape[0] > 2000
        cl = grid.fns.update(model.to_cells(pos), grid.capacity)
        assert not bool(cl.did_buffer_overflow)


def test_lanes_of_a_batch_share_one_structure_even_when_one_is_crowded():
    """The engine's lanes are stacked, so their lists must share one static
    structure: a lane whose positions crowd a cell past the scene's slots
    gives every lane its slots (neighbors.allocate_lanes)."""
    scene = _big("periodic")
    model = make_model(scene)
    calm = _lattice(scene, 1.35, 4)
    crowded = np.array(_lattice(scene, 1.35, 5))
    crowded[:40] = np.asarray(scene.digger_start) + 0.01 * np.arange(40)[:, None]
    diam = jnp.ones(scene.n_grains)
    lists = neighbors.allocate_lanes(model, [calm, jnp.asarray(crowded)], 4 * model.capacity,
                                     [diam, diam], [None, None])
    slots = [neighbors.cell_slots(nb) for nb in lists]
    assert slots[0] == slots[1] > model.cells.capacity
    assert len({jax.tree_util.tree_structure(nb) for nb in lists}) == 1
    assert not any(bool(overflowed(nb)) for nb in lists)
    # a calm batch keeps the scene's slots
    calm_lists = neighbors.allocate_lanes(model, [calm, calm], model.capacity, [diam, diam],
                                          [None, None])
    assert {neighbors.cell_slots(nb) for nb in calm_lists} == {model.cells.capacity}


def test_crowded_positions_get_the_room_they_need():
    """Positions crowding a cell past the scene's capacity (a first random
    placement) are listed with jax-md's estimate from them, without
    overflow; small packings keep the all-pairs build."""
    scene = _big("periodic")
    model = make_model(scene)
    pos = np.array(_lattice(scene, 1.35, 3))
    pos[:40] = np.asarray(scene.digger_start) + 0.01 * np.arange(40)[:, None]
    nbrs = allocate_neighbors(model, jnp.asarray(pos), 4 * model.capacity,
                              jnp.ones(scene.n_grains))
    assert nbrs.inner.cell_list_capacity > model.cells.capacity
    assert not bool(overflowed(nbrs))
    assert make_model(jaxdig.preset("paper-0.762")).cells is None
