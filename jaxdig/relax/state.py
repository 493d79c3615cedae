"""The state every relaxer carries and the pieces they share: masses by
the area rule, the kinetic measure of the stopping rule (docs/model.md §5), the
accelerations of one force evaluation, ``init``, the base drag's exact
half-step decay, and the clock of a vibrating recess (docs/model.md §5.2)."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.physics.compose import Model
from jaxdig.physics.terms import Bodies, Params

#: FIRE's initial mixing (Bitzek et al. 2006), which ``init`` writes into
#: ``Dynamics.fire_alpha``
FIRE_ALPHA_START = 0.1

# A mean kinetic energy per body above this (eps) means the integration blew
# up: no push of the model comes anywhere near it.
DIVERGENCE_KE = 1e3


class Dynamics(NamedTuple):
    """Per-realisation integration state.

    Attributes:
      pos, vel: grains [N, 2]; dpos, dvel: digger [2].
      acc, dacc: accelerations of the last force evaluation (the one-eval
        scheme's cached ``a``; the digger's in ``dacc``).
      pe, ke: the potential and kinetic energy the stopping rule measures
        (``relax.stop_rule``; docs/model.md §5: the means per body, eps).
      fire_dt, fire_alpha, fire_npos: FIRE's adaptive step, mixing and count of
        steps with positive power (unused by Verlet).
      phase: the hybrid relaxer's phase, 0 damped dynamics, 2 overdamped
        creep, 1 FIRE; the sleeping relaxer's region size class
        (:mod:`jaxdig.relax.sleeping`); always 0 for the other relaxers.
      stage, prev_pos, prev_dacc: the hybrid's Chebyshev creep
        (``relax.creep_stages`` > 1): the stage reached in the current step,
        the grains' positions one stage back and the digger's acceleration
        of the force evaluation before ``dacc`` (unused otherwise).
      clock: a vibrating recess's :class:`Clock` (docs/model.md §5.2), or
        None (no leaves) where the recess does not vibrate
        (``Model.vibration``).
      sleep: the sleeping relaxer's bookkeeping
        (:class:`jaxdig.relax.sleeping.SleepState`: which grains are awake,
        the region it integrates), or None (no leaves) where every grain is
        integrated (``Scene.effects().sleeping``).
    """
    pos: jax.Array
    vel: jax.Array
    dpos: jax.Array
    dvel: jax.Array
    acc: jax.Array
    dacc: jax.Array
    pe: jax.Array
    ke: jax.Array
    fire_dt: jax.Array
    fire_alpha: jax.Array
    fire_npos: jax.Array
    phase: jax.Array
    stage: jax.Array
    prev_pos: jax.Array
    prev_dacc: jax.Array
    clock: "Clock | None" = None
    sleep: "Any | None" = None


class Clock(NamedTuple):
    """The relaxation's own time, for a vibrating recess (docs/model.md §5.2).

    Attributes:
      steps: steps taken since the relaxation began (int32); its time is
        ``t = steps * params.dt`` (``relax.dt``: the damped dynamics' step,
        the only phase a relaxation is in while the recess vibrates).
      until: the time the vibration ends: ``vibration.duration`` for a
        relaxation after a push (and for one started by ``init`` alone,
        :func:`jaxdig.relax.relax`), 0 where it does not vibrate (the
        engine's bump 0 and ejection events, :func:`vibrate_if`).
    """
    steps: jax.Array
    until: jax.Array


def clock_time(clock: Clock, p: Params, ahead: int = 0):
    """The time ``ahead`` steps after the clock's: ``(steps + ahead) dt``."""
    return (clock.steps + ahead).astype(p.dt.dtype) * p.dt


def vibrated(p: Params, clock: Clock, ahead: int = 0) -> Params:
    """``p`` with the recess's offset at the time ``ahead`` steps after the
    clock's (docs/model.md §5.2): ``A sin(omega t)`` while ``t < until``,
    0 from then on (exactly 0 at ``t = 0`` too)."""
    v = p.vibration
    with jax.named_scope("vibration"):
        t = clock_time(clock, p, ahead)
        offset = jnp.where(t < clock.until, v.amplitude * jnp.sin(v.omega * t), 0.0)
    return p._replace(vibration=v._replace(offset=offset.astype(v.offset.dtype)))


def vibrating(dyn: Dynamics, p: Params, ahead: int = 0) -> jax.Array:
    """Whether the recess is still vibrating ``ahead`` steps after the
    state's time (False where the model has no vibration): the relaxation
    cannot end then, the hybrid stays in its damped phase and no coast is
    taken."""
    if dyn.clock is None:
        return jnp.zeros((), bool)
    return clock_time(dyn.clock, p, ahead) < dyn.clock.until


def tick(dyn: Dynamics, clock: Clock | None) -> Dynamics:
    """``dyn`` with ``clock`` one step on (no change without a clock)."""
    if clock is None:
        return dyn
    return dyn._replace(clock=clock._replace(steps=clock.steps + 1))


def vibrate_if(dyn: Dynamics, flag, p: Params) -> Dynamics:
    """A just-initialised relaxation that vibrates only where ``flag``
    (the engine: after a push, not at bump 0 or after an ejection). The
    first force evaluation was at ``t = 0``, where the offset is 0 either
    way, so only the clock's end changes."""
    if dyn.clock is None:
        return dyn
    until = jnp.where(flag, p.vibration.duration, jnp.zeros_like(p.vibration.duration))
    return dyn._replace(clock=dyn.clock._replace(until=until))


class Relaxer(NamedTuple):
    """``init`` and ``step`` of a relaxer (module docstring).

    ``phases``: for a relaxer with phases (the hybrid), one step function per
    phase code (``Dynamics.phase``), each compiled with its phase fixed, so
    that it carries only that phase's arithmetic. Each gives what ``step``
    gives for a state in that phase (bit for bit in the damped and Euler creep
    phases, to rounding in FIRE, where XLA orders a sum over grains
    differently, and in the Chebyshev creep, whose stage combination the
    two programs contract differently; tests/test_relax.py); a driver that knows a lane's
    phase (one lane at a time: one loop per phase, each run while the lane
    is in its phase) runs these instead of
    ``step``, which evaluates every phase's arithmetic and selects (under
    ``vmap`` the lanes are in different phases, so a branch on the phase
    would become a select anyway). Empty for single-phase relaxers.

    ``prepare``: ``(dyn, diam, nbr_idx, params) -> dyn``, what ``step``
    does before it steps that ``phases`` leave out, for a driver that runs
    ``phases`` to call before its stepping loops and after every exit from
    them (the sleeping relaxer's bookkeeping, :mod:`jaxdig.relax.sleeping`;
    the phases are then its region's size classes); None for the others.
    """
    init: Callable
    step: Callable
    phases: tuple = ()
    prepare: Callable | None = None


def masses(diam, p: Params):
    return diam ** 2, p.digger_mass


def kinetic_energy(vel, dvel, diam, p: Params, rule: str = "mean"):
    """The kinetic energy the stopping rule measures (``relax.stop_rule``):
    ``mean`` (docs/model.md §5), the mean per body, digger included; ``authors``, the
    grains' mean per grain plus the digger's own."""
    m, md = masses(diam, p)
    if rule == "authors":
        n = diam.shape[0]
        return 0.5 * jnp.sum(m[:, None] * vel ** 2) / n + 0.5 * md * jnp.sum(dvel ** 2)
    total = 0.5 * jnp.sum(m[:, None] * vel ** 2) + 0.5 * md * jnp.sum(dvel ** 2)
    return total / (diam.shape[0] + n_diggers(dvel))


def bodies(dyn: Dynamics, diam) -> Bodies:
    return Bodies(dyn.pos, dyn.vel, diam, dyn.dpos, dyn.dvel)


def accelerations(model: Model, b: Bodies, nbr_idx, p: Params):
    f = model.forces(b, nbr_idx, p)
    m, md = masses(b.diam, p)
    return f.grain_force / m[:, None], f.digger_force / md, f.stop_energy


def make_init(model: Model):
    """``init``: the forces evaluated once; a vibrating recess's clock
    (:class:`Clock`) starts at 0, vibrating until ``vibration.duration``."""
    def init(b: Bodies, nbr_idx, p: Params) -> Dynamics:
        clock = None
        if model.vibration:
            clock = Clock(steps=jnp.zeros_like(p.max_steps), until=p.vibration.duration)
            p = vibrated(p, clock)
        acc, dacc, pe = accelerations(model, b, nbr_idx, p)
        # derived from the lane's data, not constants, so that inside
        # shard_map they vary over the lanes like the step's outputs
        zero = jnp.zeros_like(p.dt)
        izero = jnp.zeros_like(p.max_steps)
        return Dynamics(pos=b.pos, vel=b.vel, dpos=b.dpos, dvel=b.dvel, acc=acc, dacc=dacc, pe=pe,
                        ke=kinetic_energy(b.vel, b.dvel, b.diam, p, model.stop_rule),
                        fire_dt=p.dt, fire_alpha=zero + FIRE_ALPHA_START, fire_npos=izero,
                        phase=izero, stage=izero, prev_pos=b.pos, prev_dacc=dacc, clock=clock)
    return init


def without_drag(p: Params) -> Params:
    return p._replace(mu=jnp.zeros_like(p.mu))


def drag_factors(diam, p: Params, dt):
    """``exp(-mu dt / 2m)`` for every grain [N, 1] and the digger []: the
    exact effect of base drag over half a step."""
    m, md = masses(diam, p)
    return jnp.exp(-0.5 * p.mu * dt / m)[:, None], jnp.exp(-0.5 * p.mu * dt / md)


def make_init_exact_drag(model: Model):
    """``init`` of the exact-drag scheme: its cached acceleration leaves out
    the drag, which the scheme applies on its own."""
    base = make_init(model)

    def init(b: Bodies, nbr_idx, p: Params) -> Dynamics:
        return base(b, nbr_idx, without_drag(p))
    return init


def n_diggers(dvel) -> int:
    """How many diggers a state holds (static): 1 for one digger's [2]
    arrays, K for several diggers' [K, 2] (docs/model.md §5.4)."""
    return 1 if dvel.ndim == 1 else dvel.shape[0]


def digger_total(x):
    """A per-digger quantity (a :func:`dot` of digger vectors) summed over
    the diggers: one digger's scalar as it is, several diggers' [K] summed."""
    return x if x.ndim == 0 else jnp.sum(x)


def dot(a, b):
    """Per-body dot product of [..., 2] vectors, components added explicitly
    (a sum over an axis of 2 is an XLA CPU kernel of its own)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]
