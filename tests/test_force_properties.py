"""Property-based tests (hypothesis) of the force terms (docs/model.md §3-4, issue 6).

Over random configurations of a few grains around the digger: every term is
zero beyond contact; grain pairs push equal and opposite and the internal
forces sum to zero; the forces do not change when the whole scene is
translated, and rotate with it when it is rotated together with the heading.

Each scene's force function is compiled once for a fixed number of grains
(``N``) with an all-pairs neighbour list; hypothesis varies only the values
(positions, velocities, sizes, heading), which are traced.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from jaxdig import _backend  # noqa: F401  (x64 before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.physics import Bodies, all_pairs, make_model, params_from_scene
from jaxdig.scene import Contact, Container, Digger, Grains, Scene

N = 6
SMALL, LARGE = 1.0, 1.6667
R, S = 3.0, 2.0          # digger radius and recess side
MU = 1.3
# every term of the model is on: damping on grain-grain and grain-digger
# contacts, drag, the recess; walls in one scene, periodic in the other
CONTACT = Contact(eps=1.7, b_n=0.3, b_t=0.45, mu=MU, digger_damping=True)
WALLED = Scene(name="walled", container=Container(24.0, 24.0, "walls"), grains=Grains(count=N),
               digger=Digger(diameter=2 * R, recess=S, start=(12.0, 12.0)), contact=CONTACT)
# no drag and no walls: the forces are internal, so they sum to zero
PERIODIC = WALLED.replace({"name": "periodic", "container.boundary": "periodic",
                           "contact.mu": 0.0})
CENTRE = np.array(WALLED.digger_start)
SCENES = {"walled": WALLED, "periodic": PERIODIC}
PROPERTY = settings(max_examples=30, deadline=None, derandomize=True)


@functools.lru_cache(maxsize=None)
def _compiled(name: str):
    scene = SCENES[name]
    model = make_model(scene)
    idx = all_pairs(model, N)
    forces = jax.jit(lambda b, p: model.forces(b, idx, p))
    return scene, forces, params_from_scene(scene)


def _evaluate(name, pos, vel, diam, dpos, dvel, heading_deg=0.0):
    """Grain forces [N, 2], digger force [2] and energy, as numpy."""
    scene, forces, p = _compiled(name)
    a = math.radians(heading_deg)
    p = p._replace(heading=jnp.asarray([math.cos(a), math.sin(a)]))
    f = forces(Bodies(*(jnp.asarray(np.asarray(x, float)) for x in (pos, vel, diam, dpos, dvel))), p)
    return np.asarray(f.grain_force), np.asarray(f.digger_force), float(f.energy)


def _rot(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


# --------------------------------------------------------------------------
# configurations
# --------------------------------------------------------------------------

unit = st.floats(0.0, 1.0, allow_nan=False, allow_subnormal=False)
signed = st.floats(-1.0, 1.0, allow_nan=False, allow_subnormal=False)
vec = st.tuples(signed, signed)


@st.composite
def clusters(draw):
    """N grains crowded round the digger: grain 0 in the recess square, the
    others on a ring that overlaps the digger's surface and each other."""
    heading = draw(st.floats(-180.0, 180.0, allow_nan=False))
    e = _rot(heading) @ np.array([1.0, 0.0])
    e_perp = np.array([-e[1], e[0]])
    large = draw(st.lists(st.booleans(), min_size=N, max_size=N))
    diam = np.where(large, LARGE, SMALL)
    pos = np.empty((N, 2))
    x, y = draw(unit), draw(signed)
    pos[0] = CENTRE + (R - S + S * x) * e + 0.5 * S * y * e_perp
    for i in range(1, N):
        rho = R - 1.0 + 3.0 * draw(unit)
        phi = 2 * math.pi * (i + 0.8 * draw(signed)) / (N - 1)
        pos[i] = CENTRE + rho * np.array([math.cos(phi), math.sin(phi)])
    vel = np.array([draw(vec) for _ in range(N)])
    dvel = np.array(draw(vec))
    return pos, vel, diam, CENTRE.copy(), dvel, heading


EDGE = 1e-7


def _clear_of_edges(pos, diam, dpos, heading):
    """True if no grain sits within EDGE of a place where a force jumps (a
    contact just closing, where damping switches on, or a recess edge):
    there rounding may land a transformed copy on the other side."""
    dr = pos[:, None, :] - pos[None, :, :]
    r = np.linalg.norm(dr, axis=-1)
    d_ij = 0.5 * (diam[:, None] + diam[None, :])
    off = ~np.eye(len(pos), dtype=bool)
    if np.any(np.abs(r - d_ij)[off] < EDGE) or np.any(r[off] < EDGE):
        return False
    e = _rot(heading) @ np.array([1.0, 0.0])
    rel = pos - dpos
    xp, yp = rel @ e, rel @ np.array([-e[1], e[0]])
    strip = (xp >= R - S) & (np.abs(yp) <= S / 2)
    rc = np.where(strip, R - S, R)
    dist = np.linalg.norm(rel, axis=-1)
    edges = [dist - (rc + diam / 2), xp - (R - S), np.abs(yp) - S / 2, xp - R, dist]
    for wall_h in (xp - (R - S), S / 2 - yp, yp + S / 2):
        edges.append(np.where(strip & (xp <= R), 2 * wall_h - diam, 1.0))
    return all(np.all(np.abs(x) > EDGE) for x in edges)


# --------------------------------------------------------------------------
# zero beyond contact
# --------------------------------------------------------------------------

@PROPERTY
@given(gaps=st.tuples(*[st.floats(1e-9, 1.0, allow_nan=False)] * 3),
       angles=st.tuples(*[st.floats(-math.pi, math.pi, allow_nan=False)] * 2),
       wall=st.integers(0, 3), sizes=st.tuples(st.booleans(), st.booleans(), st.booleans()),
       vel=st.lists(vec, min_size=N + 1, max_size=N + 1), heading=st.floats(-180.0, 180.0))
def test_every_term_is_zero_beyond_contact(gaps, angles, wall, sizes, vel, heading):
    """A pair, a grain and the digger, a grain and a wall, each apart by a gap
    from 1e-9 to 1 d_s: no elastic force, no damping, no energy; only the
    drag -mu v is left, on every body."""
    diam = np.full(N, SMALL)
    diam[:3] = np.where(sizes, LARGE, SMALL)
    # grain 1 lies within 2.7 of grain 0, grain 2 within 4.9 of the digger,
    # grain 3 at a wall: the three groups and grains 4, 5 are far apart
    pos = np.array([[4.0, 20.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [20.0, 20.0], [12.0, 3.0]])
    g_pair, g_digger, g_wall = gaps
    n = np.array([math.cos(angles[0]), math.sin(angles[0])])
    pos[1] = pos[0] + (0.5 * (diam[0] + diam[1]) + g_pair) * n
    m = np.array([math.cos(angles[1]), math.sin(angles[1])])
    pos[2] = CENTRE + (R + 0.5 * diam[2] + g_digger) * m
    h = 0.5 * diam[3] + g_wall
    pos[3] = [(h, 7.0), (24.0 - h, 7.0), (18.0, h), (18.0, 24.0 - h)][wall]
    v = np.array(vel)
    gf, df, pe = _evaluate("walled", pos, v[:N], diam, CENTRE, v[N], heading)
    np.testing.assert_array_equal(gf, -MU * v[:N])
    np.testing.assert_array_equal(df, -MU * v[N])
    assert pe == 0.0


# --------------------------------------------------------------------------
# action and reaction
# --------------------------------------------------------------------------

@PROPERTY
@given(overlap=st.floats(0.0, 0.99, allow_nan=False), angle=st.floats(-math.pi, math.pi),
       sizes=st.tuples(st.booleans(), st.booleans()), vel=st.lists(vec, min_size=2, max_size=2),
       coincide=st.booleans())
def test_a_pair_pushes_equal_and_opposite(overlap, angle, sizes, vel, coincide):
    """Elastic and damping forces of one pair, coincident centres included:
    exactly opposite (bit for bit), and along the normal/tangent as docs/model.md §3
    says: the elastic part eps delta / d_ij^2 on the line of centres."""
    diam = np.full(N, SMALL)
    diam[:2] = np.where(sizes, LARGE, SMALL)
    far = [[20.0, 3.0], [20.0, 6.0], [20.0, 9.0], [3.0, 20.0]]
    pos = np.array([[4.0, 4.0], [0.0, 0.0], *far])
    d_ij = 0.5 * (diam[0] + diam[1])
    n = np.array([math.cos(angle), math.sin(angle)])
    r = 0.0 if coincide else d_ij * (1.0 - overlap)
    pos[1] = pos[0] - r * n
    v = np.zeros((N, 2))
    v[:2] = vel
    gf, df, _ = _evaluate("periodic", pos, v, diam, CENTRE, np.zeros(2))
    np.testing.assert_array_equal(gf[0], -gf[1])
    assert np.all(gf[2:] == 0.0) and np.all(df == 0.0)
    assert np.all(np.isfinite(gf))
    if not coincide and overlap > 1e-6:
        # the part along n: elastic minus normal damping
        dv = np.asarray(vel[0]) - np.asarray(vel[1])
        along = gf[0] @ n
        expected = 1.7 * (d_ij - r) / d_ij ** 2 - 0.3 * (dv @ n)
        assert along == pytest.approx(expected, rel=1e-9, abs=1e-12)


@PROPERTY
@given(clusters())
def test_internal_forces_sum_to_zero(config):
    """Without drag or walls every force is internal: grain-grain, grain-
    digger (disk and recess walls, damped too), so they sum to zero."""
    pos, vel, diam, dpos, dvel, heading = config
    gf, df, _ = _evaluate("periodic", pos, vel, diam, dpos, dvel, heading)
    assert np.max(np.abs(gf)) > 0
    np.testing.assert_allclose(gf.sum(axis=0) + df, 0.0, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------
# invariance
# --------------------------------------------------------------------------

@PROPERTY
@given(config=clusters(), shift=vec, scene=st.sampled_from(sorted(SCENES)))
def test_translation_changes_nothing(config, shift, scene):
    """Shifting every body by up to 3 d_s (clear of the walls): the same
    forces and energy, to rounding."""
    pos, vel, diam, dpos, dvel, heading = config
    t = 3.0 * np.asarray(shift)
    assume(_clear_of_edges(pos, diam, dpos, heading))
    assume(_clear_of_edges(pos + t, diam, dpos + t, heading))
    a = _evaluate(scene, pos, vel, diam, dpos, dvel, heading)
    b = _evaluate(scene, pos + t, vel, diam, dpos + t, dvel, heading)
    for x, y in zip(a[:2], b[:2]):
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-11)
    assert b[2] == pytest.approx(a[2], rel=1e-9, abs=1e-14)


@PROPERTY
@given(config=clusters(), turn=st.floats(-180.0, 180.0, allow_nan=False))
def test_rotating_scene_and_heading_rotates_the_forces(config, turn):
    """Rotating positions and velocities about the digger together with the
    heading rotates every force by the same angle (the recess turns with
    the heading); the energy is unchanged."""
    pos, vel, diam, dpos, dvel, heading = config
    rot = _rot(turn)
    pos2 = dpos + (pos - dpos) @ rot.T
    assume(_clear_of_edges(pos, diam, dpos, heading))
    assume(_clear_of_edges(pos2, diam, dpos, heading + turn))
    gf, df, pe = _evaluate("periodic", pos, vel, diam, dpos, dvel, heading)
    gf2, df2, pe2 = _evaluate("periodic", pos2, vel @ rot.T, diam, dpos, dvel @ rot.T,
                              heading + turn)
    assert np.max(np.abs(gf)) > 0
    np.testing.assert_allclose(gf2, gf @ rot.T, rtol=0, atol=1e-11)
    np.testing.assert_allclose(df2, df @ rot.T, rtol=0, atol=1e-11)
    assert pe2 == pytest.approx(pe, rel=1e-9, abs=1e-14)
