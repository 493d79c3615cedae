"""Coasting: the digger's free flights under base drag taken in one exact
step (``relax.coast``), wrapped around the damped dynamics."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxdig.physics.compose import Model
from jaxdig.physics.terms import Params
from jaxdig.relax.state import Dynamics, Relaxer, kinetic_energy, masses, vibrating

#: the grains count as at rest for a coast once the potential measure and
#: their kinetic measure are below this fraction of the tolerances
COAST_QUIET = 1e-2
#: a coast ends this far (d_s) short of the first contact it would reach
COAST_MARGIN = 0.01
#: a coast is taken only if it covers at least this many steps' travel
COAST_MIN_STEPS = 4.0
#: no coast is longer than this fraction of the digger's radius (periodic
#: scenes: minimum images stay unique along the way)
COAST_MAX_FRACTION = 0.5


def coast_quiet(dyn: Dynamics, diam, p: Params, rule: str = "mean") -> jax.Array:
    """Where the coasting relaxer looks for a free flight (:func:`coasting`):
    the potential measure and the grains' kinetic measure (``rule``, the
    ``relax.stop_rule``; the digger's own left out) both below
    ``COAST_QUIET`` times their tolerances."""
    n = diam.shape[0]
    m, _ = masses(diam, p)
    ke_g = 0.5 * jnp.sum(m[:, None] * dyn.vel ** 2) / (n if rule == "authors" else n + 1)
    return (dyn.pe < COAST_QUIET * p.tol_pe) & (ke_g < COAST_QUIET * p.tol_ke)


def coasting(relaxer: Relaxer, model: Model, *, scheme: str, walls, recess: bool = True,
             rule: str = "mean") -> Relaxer:
    """Damped dynamics whose free flights of the digger are taken in one step
    (``relax.coast``): the exact solution of the same equations there.

    At low drag a pushed digger rebounds and flies: out of contact, every
    grain at rest, its only force is the base drag, ``m dV/dt = -mu V``,
    whose solution moves it along a straight line, ``X(t) = X_0 + V_0 tau
    (1 - exp(-t / tau))``, ``tau = m / mu`` (816 time units at the paper's
    drag of 5 d_s / L, where such flights take much of a relaxation's
    ~10,000 steps). After each damped step where the potential measure and
    the grains' kinetic measure are below ``COAST_QUIET`` times the
    tolerances and the digger touches nothing, it is moved along its flight
    at once: to where its kinetic measure would be half the tolerance, or
    ``COAST_MARGIN`` short of the first contact it could make, whichever
    is first, and never more than ``COAST_MAX_FRACTION R``.

    The first contact it could make, per grain (docs/model.md §4's geometry in the
    digger's frame ``x', y'``): a grain outside the carved strip (``x' >= R
    - s``, ``|y'| <= s/2``) can touch the digger only within ``reach =
    max(R + d/2, hypot(R, s/2))`` of its centre (the disk, or the recess
    square, whose walls act only on grains inside it), found by a ray
    along the flight; a grain in the strip meets the carved surface at
    ``R - s + d/2``, and, wherever the digger goes, cannot touch before it
    has moved that far less its distance, nor (once it leaves the strip,
    after ``min(s/2 - |y'|, x' - (R - s))``, or ``r - reach`` if that is
    larger) the disk, nor a recess wall (``h - d/2`` for the nearest wall,
    once inside the square: beyond the mouth, not before ``x' - R``). A container wall is reached where the digger's edge would
    be. Its velocity becomes ``V_0 - s / tau`` for a flight of length s;
    the grains take the exact drag decay over the same time (their
    velocities are ~1e-7 then), and the cached accelerations of the
    schemes that cache the drag get the drag of the new velocities. A
    flight shorter than ``COAST_MIN_STEPS`` steps' travel is left to the
    damped steps; the room alone settles that first, so the flight itself
    (the grains' kinetic energy, its length and time, the new state) is
    computed only where it can be taken. The integration's step count does
    not count the flight.

    While a vibrating recess vibrates (docs/model.md §5.2: ``t <
    vibration.duration``) no flight is taken, and the damped steps go on:
    the room above assumes the recess at rest, and a flight's time is not
    counted in steps, so the relaxation's clock (steps x dt) would lose it.
    From the vibration's end on the recess is still and every flight is
    the exact one above; the relaxation cannot end before then anyway.

    Under the sleeping relaxer (docs/model.md §5.5) ``dyn`` holds the
    integrated region only; the grains asleep beyond it are kept out of
    the flight's way by ``params.sleep.room``, the distance the digger can
    move before it could reach one.

    The states where a flight is taken are those of the damped dynamics,
    so the relaxed state differs from plain damped Verlet's by what the
    integrator would have made of the flight (its own error on pure drag,
    ~V_0 dt per flight, which the flight does not have) and by the forces
    among grains at rest, below ``COAST_QUIET`` times the tolerance.

    Args:
      relaxer: the damped relaxer whose step is wrapped.
      model: the scene's force model (its displacement: free or periodic).
      scheme: the damped scheme (``exact-drag`` caches forces without drag).
      walls: the container's box ``(L, W)`` or None (periodic).
      recess: whether the digger has a recess (``digger.recess > 0``).
      rule: ``relax.stop_rule``, which the flight's end is aimed at.
    """
    disp = jax.vmap(model.displacement, (0, None))
    drag_cached = scheme != "exact-drag"

    def clearance(dyn: Dynamics, diam, p: Params):
        """``(free, room, speed, u)``: whether the digger touches nothing,
        how far it can fly along its heading of flight ``u`` before it could
        touch a grain or a wall, and its speed. The per-grain bounds are
        reduced in one kernel (two minima at once; a reduction is a kernel
        of its own on the CPU): ``free`` is ``min(bound) > 0``."""
        dr = disp(dyn.pos, dyn.dpos)
        reach = jnp.maximum(p.radius + 0.5 * diam, jnp.sqrt(p.radius ** 2 + 0.25 * p.recess ** 2))
        r2 = dr[:, 0] ** 2 + dr[:, 1] ** 2
        r = jnp.sqrt(r2)
        speed = jnp.sqrt(dyn.dvel[0] ** 2 + dyn.dvel[1] ** 2)
        u = dyn.dvel / jnp.where(speed > 0, speed, 1.0)
        inf = jnp.asarray(jnp.inf, dr.dtype)
        # outside the carved strip: a ray along u against each grain's reach
        b = dr[:, 0] * u[0] + dr[:, 1] * u[1]
        perp2 = r2 - b * b
        hits = (b > 0) & (perp2 < reach ** 2)
        entry = jnp.where(hits, b - jnp.sqrt(jnp.where(hits, reach ** 2 - perp2, 0.0)), inf)
        outside = r - reach          # > 0: out of reach
        if recess:
            e = p.heading
            x = dr[:, 0] * e[0] + dr[:, 1] * e[1]
            y = dr[:, 1] * e[0] - dr[:, 0] * e[1]
            half = 0.5 * p.recess
            strip = (x >= p.radius - p.recess) & (jnp.abs(y) <= half)
            carved = r - (p.radius - p.recess + 0.5 * diam)
            leave = jnp.maximum(jnp.minimum(half - jnp.abs(y), x - (p.radius - p.recess)), r - reach)
            walls_h = jnp.minimum(x - (p.radius - p.recess), half - jnp.abs(y)) - 0.5 * diam
            # in the square, or (beyond the mouth) once it would enter it
            safe = jnp.minimum(jnp.minimum(carved, leave), jnp.maximum(x - p.radius, walls_h))
            bound, ahead = jnp.where(strip, safe, outside), jnp.where(strip, safe, entry)
        else:
            bound, ahead = outside, entry
        least, room = jax.lax.reduce(
            (bound, ahead), (inf, inf),
            lambda s, t: (jnp.minimum(s[0], t[0]), jnp.minimum(s[1], t[1])), (0,))
        free = least > 0
        if walls is not None:
            box = jnp.asarray(walls, dr.dtype)
            lo, hi = dyn.dpos - p.radius, box - p.radius - dyn.dpos
            free = free & jnp.all(lo > 0) & jnp.all(hi > 0)
            to_wall = jnp.where(u > 0, hi / jnp.where(u > 0, u, 1.0),
                                jnp.where(u < 0, lo / jnp.where(u < 0, -u, 1.0), inf))
            room = jnp.minimum(room, jnp.min(to_wall))
        return free, room, speed, u

    def fly(dyn: Dynamics, diam, p: Params, limit, speed, u) -> Dynamics:
        """The flight of a free digger (``clearance``'s ``speed`` and ``u``;
        ``limit``, the longest flight its room allows): its length to the
        stop or the limit, and the state at its end; ``dyn`` itself where
        it would be too short."""
        n = diam.shape[0]
        m, md = masses(diam, p)
        tau = md / p.mu
        ke_g = 0.5 * jnp.sum(m[:, None] * dyn.vel ** 2)
        # the digger's kinetic energy at which the measure is half the tolerance
        target = (0.5 * p.tol_ke - ke_g / n if rule == "authors"
                  else 0.5 * p.tol_ke * (n + 1) - ke_g)
        v_end = jnp.sqrt(jnp.maximum(2.0 * target / md, 0.0))
        s = jnp.minimum(jnp.maximum(speed - v_end, 0.0) * tau, limit)
        # (free, and speed > 0: the caller's condition)
        take = s > COAST_MIN_STEPS * speed * p.dt
        s = jnp.where(take, s, 0.0)
        new_speed = speed - s / tau
        t = jnp.where(take, tau * jnp.log(speed / jnp.where(take, new_speed, 1.0)), 0.0)
        decay = jnp.exp(-p.mu * t / m)[:, None]
        vel = dyn.vel * decay
        pos = dyn.pos + dyn.vel * (m / p.mu)[:, None] * (1.0 - decay)
        dvel = new_speed * u
        acc, dacc = dyn.acc, dyn.dacc
        if drag_cached:
            acc = acc + (p.mu / m)[:, None] * (dyn.vel - vel)
            dacc = dacc + p.mu / md * (dyn.dvel - dvel)
        out = dyn._replace(pos=pos, vel=vel, dpos=dyn.dpos + s * u, dvel=dvel, acc=acc, dacc=dacc,
                           ke=kinetic_energy(vel, dvel, diam, p, rule))
        return jax.tree_util.tree_map(lambda a, b: jnp.where(take, a, b), out, dyn)

    def jump(dyn: Dynamics, diam, p: Params) -> Dynamics:
        """A quiet state's flight, if the digger is free and has room."""
        free, room, speed, u = clearance(dyn, diam, p)
        if p.sleep is not None:
            # sleeping grains outside the integrated region (not in ``dyn``)
            room = jnp.minimum(room, p.sleep.room)
        # a flight needs room for COAST_MIN_STEPS steps whatever its end
        # speed: only then is the rest (the grains' kinetic energy, the
        # flight's length and time, the new state) computed
        limit = jnp.minimum(room - COAST_MARGIN, COAST_MAX_FRACTION * p.radius)
        could = free & (speed > 0) & (limit > COAST_MIN_STEPS * speed * p.dt)
        return jax.lax.cond(could, lambda d: fly(d, diam, p, limit, speed, u), lambda d: d, dyn)

    def step(dyn: Dynamics, diam, nbr_idx, p: Params) -> Dynamics:
        dyn = relaxer.step(dyn, diam, nbr_idx, p)
        quiet = coast_quiet(dyn, diam, p, rule)
        if dyn.clock is not None:
            quiet = quiet & ~vibrating(dyn, p)
        return jax.lax.cond(quiet, lambda d: jump(d, diam, p), lambda d: d, dyn)

    return Relaxer(relaxer.init, step)
