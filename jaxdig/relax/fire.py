"""FIRE energy minimisation with physical masses (Bitzek et al., PRL 97,
170201 (2006)): a velocity-Verlet move, then the velocities mixed towards
the force, the step grown downhill and cut uphill."""

from __future__ import annotations

import jax.numpy as jnp

from jaxdig.physics.compose import Model
from jaxdig.physics.terms import Bodies, Params
from jaxdig.relax.state import (FIRE_ALPHA_START, Dynamics, Relaxer, accelerations,
                                digger_total, dot, kinetic_energy, make_init, masses)

# FIRE constants (Bitzek et al. 2006); dt_start is the scene's relax.dt.
FIRE_N_MIN = 5
FIRE_F_INC = 1.1
FIRE_F_DEC = 0.5
FIRE_F_ALPHA = 0.99
FIRE_DT_MAX_FACTOR = 10.0


def fire_mix(dyn: Dynamics, dt, dt_max, vel, dvel, f, fd, sums=None):
    """FIRE's velocity mixing and step control after a Verlet move (Bitzek
    et al. 2006): ``v <- (1 - alpha) v + alpha |v| F/|F|`` over all bodies;
    uphill (``F.v < 0``) zeroes the velocities, halves the step and resets
    alpha; after ``FIRE_N_MIN`` downhill steps the step grows to at most
    ``dt_max``.

    ``sums``: the grains' ``(F.v, |v|^2, |F|^2)`` summed over grains, if the
    caller reduced them already (digger terms are added here).

    Returns (vel, dvel, new_dt, alpha, npos, |v_mixed|^2 summed over bodies).
    """
    if sums is None:
        sums = jnp.sum(jnp.stack([dot(f, vel), dot(vel, vel), dot(f, f)]), axis=1)
    power = sums[0] + digger_total(dot(fd, dvel))
    vv = sums[1] + digger_total(dot(dvel, dvel))
    ff = sums[2] + digger_total(dot(fd, fd))
    a = 1 - dyn.fire_alpha
    scale = dyn.fire_alpha * jnp.sqrt(vv) / jnp.where(ff > 0, jnp.sqrt(ff), 1.0)
    uphill = power < 0
    mix = lambda v, g: jnp.where(uphill, 0.0, a * v + scale * g)
    # |a v + scale F|^2 from the sums: every term is >= 0 when not uphill
    mixed_sq = jnp.where(uphill, 0.0, a * a * vv + 2 * a * scale * power + scale * scale * ff)
    grow = (~uphill) & (dyn.fire_npos >= FIRE_N_MIN)
    new_dt = jnp.where(uphill, dt * FIRE_F_DEC, jnp.where(grow, jnp.minimum(dt * FIRE_F_INC, dt_max), dt))
    alpha = jnp.where(uphill, FIRE_ALPHA_START,
                      jnp.where(grow, dyn.fire_alpha * FIRE_F_ALPHA, dyn.fire_alpha))
    npos = jnp.where(uphill, 0, dyn.fire_npos + 1)
    return mix(vel, f), mix(dvel, fd), new_dt, alpha, npos, mixed_sq


def fire(model: Model) -> Relaxer:
    """FIRE minimisation with physical masses on ``model``'s forces (build it
    with ``make_model(scene, conservative=True)``).

    Each step: a velocity-Verlet move with the adaptive ``fire_dt``, then the
    FIRE mixing ``v <- (1 - alpha) v + alpha |v| F/|F|`` over all bodies; on
    uphill motion (power ``F.v < 0``) the velocities are zeroed, the step
    halved and ``alpha`` reset. ``fire_dt`` never exceeds
    ``FIRE_DT_MAX_FACTOR * relax.dt``.
    """
    def step(dyn: Dynamics, diam, nbr_idx, p: Params) -> Dynamics:
        dt = dyn.fire_dt
        m, md = masses(diam, p)
        pos = dyn.pos + dyn.vel * dt + 0.5 * dyn.acc * dt ** 2
        dpos = dyn.dpos + dyn.dvel * dt + 0.5 * dyn.dacc * dt ** 2
        acc2, dacc2, pe = accelerations(model, Bodies(pos, dyn.vel, diam, dpos, dyn.dvel), nbr_idx, p)
        vel = dyn.vel + 0.5 * (dyn.acc + acc2) * dt
        dvel = dyn.dvel + 0.5 * (dyn.dacc + dacc2) * dt
        vel, dvel, new_dt, alpha, npos, _ = fire_mix(
            dyn, dt, FIRE_DT_MAX_FACTOR * p.dt, vel, dvel, acc2 * m[:, None], dacc2 * md)
        return dyn._replace(pos=pos, vel=vel, dpos=dpos, dvel=dvel, acc=acc2, dacc=dacc2,
                            pe=pe, ke=kinetic_energy(vel, dvel, diam, p, model.stop_rule),
                            fire_dt=new_dt.astype(dt.dtype), fire_alpha=alpha.astype(dt.dtype),
                            fire_npos=npos.astype(jnp.int32))

    return Relaxer(make_init(model), step)
