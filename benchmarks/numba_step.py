"""A hand-written, single-core numba version of jaxdig's damped dynamics:
the yardstick of ``step_throughput.py`` (issue 4).

The same model (docs/model.md §3-4: linear elastic grain contacts with normal and
tangential damping, the digger disk with its recess strip and recess walls,
mirror-image container walls on grains and digger, base drag; no
grain-digger damping, the SPEC default) and the same one-eval kick-drift-kick
step as ``jaxdig.relax.damped_verlet``, over a half Verlet list (each pair
once, radius max d_ij + skin, rebuilt when a grain has moved skin/2), as a
careful C or Fortran program would do it. ``check_forces`` proves it computes
jaxdig's forces.

Walled scenes only (the paper's default).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def build_pairs(pos, diam, cutoff_extra):
    n = pos.shape[0]
    cap = n * 8
    pi = np.empty(cap, np.int64)
    pj = np.empty(cap, np.int64)
    k = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = pos[i, 0] - pos[j, 0]
            dy = pos[i, 1] - pos[j, 1]
            rc = 0.5 * (diam[i] + diam[j]) + cutoff_extra
            if dx * dx + dy * dy < rc * rc:
                if k == cap:
                    cap *= 2
                    pi2 = np.empty(cap, np.int64)
                    pj2 = np.empty(cap, np.int64)
                    pi2[:k] = pi[:k]
                    pj2[:k] = pj[:k]
                    pi, pj = pi2, pj2
                pi[k] = i
                pj[k] = j
                k += 1
    return pi[:k].copy(), pj[:k].copy()


@numba.njit(cache=True)
def forces(pos, vel, diam, dpos, dvel, pi, pj, box, c, fg, fd):
    """Forces into fg [N, 2], fd [2]; returns the total elastic energy.

    ``c`` = (eps, b_n, b_t, mu, R, s, ex, ey)."""
    eps, b_n, b_t, mu, R, s, ex, ey = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    n = pos.shape[0]
    energy = 0.0
    for i in range(n):
        fg[i, 0] = -mu * vel[i, 0]
        fg[i, 1] = -mu * vel[i, 1]
    fd[0] = -mu * dvel[0]
    fd[1] = -mu * dvel[1]
    # grain-grain
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        dx = pos[i, 0] - pos[j, 0]
        dy = pos[i, 1] - pos[j, 1]
        dij = 0.5 * (diam[i] + diam[j])
        r2 = dx * dx + dy * dy
        if r2 >= dij * dij:
            continue
        r = np.sqrt(r2)
        if r > 0:
            nx = dx / r
            ny = dy / r
        else:
            nx = 1.0 if i > j else -1.0
            ny = 0.0
        delta = dij - r
        mag = eps * delta / (dij * dij)
        energy += 0.5 * eps * (delta / dij) ** 2
        dvx = vel[i, 0] - vel[j, 0]
        dvy = vel[i, 1] - vel[j, 1]
        vn = b_n * (dvx * nx + dvy * ny)
        vt = b_t * (dvy * nx - dvx * ny)
        fx = mag * nx - vn * nx + vt * ny
        fy = mag * ny - vn * ny - vt * nx
        fg[i, 0] += fx
        fg[i, 1] += fy
        fg[j, 0] -= fx
        fg[j, 1] -= fy
    # grain-digger: disk (carved strip) and recess walls
    px, py = -ey, ex
    for i in range(n):
        dx = pos[i, 0] - dpos[0]
        dy = pos[i, 1] - dpos[1]
        r = np.sqrt(dx * dx + dy * dy)
        if r > 0:
            nx = dx / r
            ny = dy / r
        else:
            nx = ex
            ny = ey
        xp = dx * ex + dy * ey
        yp = dx * px + dy * py
        strip = (xp >= R - s) and (abs(yp) <= 0.5 * s)
        rc = R - s if strip else R
        dc = 0.5 * diam[i] + rc
        delta = dc - r
        if delta > 0:
            mag = eps * delta / (dc * dc)
            energy += 0.5 * eps * (delta / dc) ** 2
            fg[i, 0] += mag * nx
            fg[i, 1] += mag * ny
            fd[0] -= mag * nx
            fd[1] -= mag * ny
        if strip and xp <= R:
            d2 = diam[i] * diam[i]
            for w in range(3):
                if w == 0:
                    h = xp - (R - s)
                    wx, wy = ex, ey
                elif w == 1:
                    h = 0.5 * s - yp
                    wx, wy = -px, -py
                else:
                    h = yp + 0.5 * s
                    wx, wy = px, py
                gap = diam[i] - 2.0 * h
                if gap > 0:
                    energy += 0.5 * eps * gap * gap / d2
                    fg[i, 0] += eps * gap / d2 * wx
                    fg[i, 1] += eps * gap / d2 * wy
                    fd[0] -= eps * gap / d2 * wx
                    fd[1] -= eps * gap / d2 * wy
    # container walls (force = eps (d - 2h)/d^2, docs/model.md §3)
    for i in range(n + 1):
        if i < n:
            x, y, d = pos[i, 0], pos[i, 1], diam[i]
        else:
            x, y, d = dpos[0], dpos[1], 2.0 * R
        d2 = d * d
        for a in range(2):
            q = x if a == 0 else y
            lo = max(d - 2.0 * q, 0.0)
            hi = max(d - 2.0 * (box[a] - q), 0.0)
            energy += 0.5 * eps * (lo * lo + hi * hi) / d2
            f = eps * (lo - hi) / d2
            if i < n:
                fg[i, a] += f
            else:
                fd[a] += f
    return energy


@numba.njit(cache=True)
def relax(pos, vel, diam, dpos, dvel, box, c, md, dt, tol_pe, tol_ke, max_steps, skin):
    """Damped dynamics (one-eval kick-drift-kick) until mean PE and KE per
    body are below tolerance; updates the arrays in place, returns steps."""
    n = pos.shape[0]
    m = diam * diam
    fg = np.zeros((n, 2))
    fd = np.zeros(2)
    acc = np.zeros((n, 2))
    dacc = np.zeros(2)
    half = np.zeros((n, 2))
    dhalf = np.zeros(2)
    pi, pj = build_pairs(pos, diam, skin)
    ref = pos.copy()
    forces(pos, vel, diam, dpos, dvel, pi, pj, box, c, fg, fd)
    for i in range(n):
        acc[i, 0] = fg[i, 0] / m[i]
        acc[i, 1] = fg[i, 1] / m[i]
    dacc[0] = fd[0] / md
    dacc[1] = fd[1] / md
    steps = 0
    while steps < max_steps:
        moved = 0.0
        for i in range(n):
            for a in range(2):
                half[i, a] = vel[i, a] + 0.5 * acc[i, a] * dt
                pos[i, a] += half[i, a] * dt
            ddx = pos[i, 0] - ref[i, 0]
            ddy = pos[i, 1] - ref[i, 1]
            moved = max(moved, ddx * ddx + ddy * ddy)
        for a in range(2):
            dhalf[a] = dvel[a] + 0.5 * dacc[a] * dt
            dpos[a] += dhalf[a] * dt
        if moved > (0.5 * skin) ** 2:
            pi, pj = build_pairs(pos, diam, skin)
            ref[:, :] = pos
        pe = forces(pos, half, diam, dpos, dhalf, pi, pj, box, c, fg, fd)
        ke = 0.0
        for i in range(n):
            for a in range(2):
                acc[i, a] = fg[i, a] / m[i]
                vel[i, a] = half[i, a] + 0.5 * acc[i, a] * dt
                ke += 0.5 * m[i] * vel[i, a] ** 2
        for a in range(2):
            dacc[a] = fd[a] / md
            dvel[a] = dhalf[a] + 0.5 * dacc[a] * dt
            ke += 0.5 * md * dvel[a] ** 2
        steps += 1
        if pe / (n + 1) < tol_pe and ke / (n + 1) < tol_ke:
            break
    return steps


def coefficients(scene) -> tuple[np.ndarray, np.ndarray, float]:
    """(coefficients c, box, digger mass) of a walled scene without
    grain-digger damping."""
    if scene.container.boundary != "walls" or scene.contact.digger_damping:
        raise ValueError("numba_step covers walled scenes without digger damping")
    e = scene.heading_vector
    c = np.array([scene.contact.eps, scene.contact.b_n, scene.contact.b_t, scene.contact.mu,
                  scene.digger.diameter / 2, scene.digger.recess, e[0], e[1]], float)
    box = np.array([scene.container.length, scene.container.width], float)
    return c, box, float(scene.digger_mass)


def check_forces(scene, pos, vel, diam, dpos, dvel) -> float:
    """Largest difference between these forces and jaxdig's at one state."""
    from jaxdig.physics.api import evaluate_forces
    c, box, _ = coefficients(scene)
    pi, pj = build_pairs(pos, diam, scene.numerics.skin)
    fg, fd = np.zeros_like(pos), np.zeros(2)
    forces(pos, vel, diam, dpos, dvel, pi, pj, box, c, fg, fd)
    jg, jd = evaluate_forces(scene, pos, vel, diam, dpos, dvel)
    return float(max(np.max(np.abs(fg - np.asarray(jg))), np.max(np.abs(fd - np.asarray(jd)))))
