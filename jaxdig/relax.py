"""Relaxation after a bump (SPEC 5): damped velocity Verlet and FIRE.

A relaxer is an ``(init, step)`` pair of pure per-realisation functions
(as in jax-md's ``simulate`` and ``minimize``):

- ``init(bodies, nbr_idx, params) -> Dynamics`` prepares the state after the
  configuration changed (a push or a capture): it evaluates the forces once.
- ``step(dyn, diam, nbr_idx, params) -> Dynamics`` advances one step and
  carries the mean potential and kinetic energy per body (grains and digger)
  that the stopping rule reads.

The engine interleaves these steps with the bump protocol; :func:`relax` runs
them to convergence on their own (tests, notebooks).

Masses follow the area rule: a grain of diameter d has mass (d/d_s)^2, the
digger ``params.digger_mass``.

Schemes of the damped dynamics (``relax.scheme``):

- ``reference``: the authors' step. ``a = F(x, v)/m``;
  ``x <- x + v dt + a dt^2/2``; ``a' = F(x_new, v)/m`` (velocity-dependent
  terms use the start-of-step velocity); ``v <- v + (a + a') dt/2``. Two force
  evaluations per step.
- ``one-eval`` (default): kick-drift-kick velocity Verlet,
  ``v_h = v + a dt/2``; ``x <- x + v_h dt``; ``a' = F(x_new, v_h)/m``
  (velocity-dependent terms use the half-step velocity);
  ``v <- v_h + a' dt/2``, with ``a'`` kept for the next step. One evaluation
  per step (one more after each push or capture), second order. This is the
  scheme of the worked case's ``one_evaluation_scheme`` rows (SPEC 9), which
  the tests reproduce; its relaxed digger positions differ from the reference
  scheme's by up to ~4e-5 d_s.
- ``exact-drag``: the same kick-drift-kick step for every force but the
  base-plate drag ``-mu v``, which is integrated exactly: a half step of
  ``v <- v exp(-mu dt / 2m)`` before the first kick and after the second
  (the O-B-A-B-O splitting of Langevin integrators, without noise). One
  evaluation per step, second order. The explicit schemes go unstable once
  ``mu dt / m`` nears 2 (dt ~ 0.35 for a small grain at mu = 5); this one is
  bounded only by the stiffest contact (``omega dt < 2``), so the
  overdamped creep that dominates a relaxation can take larger steps. Its
  error constant is larger, though: with ``mu dt / m`` = 0.25 its relaxed
  digger is ~1e-3 d_s from the dt -> 0 limit where one-eval's is ~6e-5
  (tests/test_relax.py), and ``benchmarks/accuracy_cost.py`` finds it less
  accurate than one-eval at every step count tried, so it is not a default.

The hybrid (``relax.method = "hybrid"``, the default) runs the damped
dynamics, then its overdamped limit (``relax.creep_switch``), then FIRE on
unit masses (``relax.switch``); see :func:`hybrid`.

FIRE (``relax.method = "fire"``) is energy minimisation with physical masses
(Bitzek et al., PRL 97, 170201 (2006)) on the elastic forces only; it follows
a different path to a minimum than the damped dynamics, so the digger keeps a
different share of each push (SPEC 5).
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

from jaxdig import _backend  # x64 and XLA flags before JAX starts
import jax
import jax.numpy as jnp

from jaxdig.physics.compose import Model
from jaxdig.physics.terms import Bodies, Params
from jaxdig.status import Status

# FIRE constants (Bitzek et al. 2006); dt_start is the scene's relax.dt.
FIRE_N_MIN = 5
FIRE_F_INC = 1.1
FIRE_F_DEC = 0.5
FIRE_ALPHA_START = 0.1
FIRE_F_ALPHA = 0.99
FIRE_DT_MAX_FACTOR = 10.0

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
        (``relax.stop_rule``; SPEC 5: the means per body, eps).
      fire_dt, fire_alpha, fire_npos: FIRE's adaptive step, mixing and count of
        steps with positive power (unused by Verlet).
      phase: the hybrid relaxer's phase, 0 damped dynamics, 2 overdamped
        creep, 1 FIRE (always 0 for the other relaxers).
      stage, prev_pos, prev_dacc: the hybrid's Chebyshev creep
        (``relax.creep_stages`` > 1): the stage reached in the current step,
        the grains' positions one stage back and the digger's acceleration
        of the force evaluation before ``dacc`` (unused otherwise).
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
    """
    init: Callable
    step: Callable
    phases: tuple = ()


def _masses(diam, p: Params):
    return diam ** 2, p.digger_mass


def kinetic_energy(vel, dvel, diam, p: Params, rule: str = "mean"):
    """The kinetic energy the stopping rule measures (``relax.stop_rule``):
    ``mean`` (SPEC 5), the mean per body, digger included; ``authors``, the
    grains' mean per grain plus the digger's own."""
    m, md = _masses(diam, p)
    if rule == "authors":
        n = diam.shape[0]
        return 0.5 * jnp.sum(m[:, None] * vel ** 2) / n + 0.5 * md * jnp.sum(dvel ** 2)
    total = 0.5 * jnp.sum(m[:, None] * vel ** 2) + 0.5 * md * jnp.sum(dvel ** 2)
    return total / (diam.shape[0] + 1)




def _bodies(dyn: Dynamics, diam) -> Bodies:
    return Bodies(dyn.pos, dyn.vel, diam, dyn.dpos, dyn.dvel)


def _accelerations(model: Model, b: Bodies, nbr_idx, p: Params):
    f = model.forces(b, nbr_idx, p)
    m, md = _masses(b.diam, p)
    return f.grain_force / m[:, None], f.digger_force / md, f.stop_energy


def _init(model: Model):
    def init(b: Bodies, nbr_idx, p: Params) -> Dynamics:
        acc, dacc, pe = _accelerations(model, b, nbr_idx, p)
        # derived from the lane's data, not constants, so that inside
        # shard_map they vary over the lanes like the step's outputs
        zero = jnp.zeros_like(p.dt)
        izero = jnp.zeros_like(p.max_steps)
        return Dynamics(b.pos, b.vel, b.dpos, b.dvel, acc, dacc, pe,
                        kinetic_energy(b.vel, b.dvel, b.diam, p, model.stop_rule),
                        p.dt, zero + FIRE_ALPHA_START, izero, izero, izero, b.pos, dacc)
    return init


def _no_drag(p: Params) -> Params:
    return p._replace(mu=jnp.zeros_like(p.mu))


def _drag_factors(diam, p: Params, dt):
    """``exp(-mu dt / 2m)`` for every grain [N, 1] and the digger []: the
    exact effect of base drag over half a step."""
    m, md = _masses(diam, p)
    return jnp.exp(-0.5 * p.mu * dt / m)[:, None], jnp.exp(-0.5 * p.mu * dt / md)


def _init_exact_drag(model: Model):
    """``init`` of the exact-drag scheme: its cached acceleration leaves out
    the drag, which the scheme applies on its own."""
    base = _init(model)

    def init(b: Bodies, nbr_idx, p: Params) -> Dynamics:
        return base(b, nbr_idx, _no_drag(p))
    return init


def damped_verlet(model: Model, scheme: str = "one-eval") -> Relaxer:
    """Velocity Verlet for Newton's equations with the full (damped) forces.

    Args:
      model: the scene's force model (:func:`jaxdig.physics.make_model`).
      scheme: ``"reference"`` (two evaluations per step), ``"one-eval"`` or
        ``"exact-drag"`` (see the module docstring).
    """
    if scheme not in ("reference", "one-eval", "exact-drag"):
        raise ValueError(f"relax.scheme = {scheme!r}: must be reference, one-eval or exact-drag")

    def step(dyn: Dynamics, diam, nbr_idx, p: Params) -> Dynamics:
        dt = p.dt
        if scheme == "reference":
            acc, dacc, _ = _accelerations(model, _bodies(dyn, diam), nbr_idx, p)
            pos = dyn.pos + dyn.vel * dt + 0.5 * acc * dt ** 2
            dpos = dyn.dpos + dyn.dvel * dt + 0.5 * dacc * dt ** 2
            acc2, dacc2, pe = _accelerations(model, Bodies(pos, dyn.vel, diam, dpos, dyn.dvel),
                                             nbr_idx, p)
            vel = dyn.vel + 0.5 * (acc + acc2) * dt
            dvel = dyn.dvel + 0.5 * (dacc + dacc2) * dt
        else:
            # kick-drift-kick; exact-drag wraps it in the drag's exact decay
            # and leaves the drag out of the forces (c = 1 for one-eval)
            if scheme == "exact-drag":
                c, cd = _drag_factors(diam, p, dt)
                q = _no_drag(p)
            else:
                c, cd, q = 1.0, 1.0, p
            half = c * dyn.vel + 0.5 * dyn.acc * dt
            dhalf = cd * dyn.dvel + 0.5 * dyn.dacc * dt
            pos = dyn.pos + half * dt
            dpos = dyn.dpos + dhalf * dt
            acc2, dacc2, pe = _accelerations(model, Bodies(pos, half, diam, dpos, dhalf), nbr_idx, q)
            vel = c * (half + 0.5 * acc2 * dt)
            dvel = cd * (dhalf + 0.5 * dacc2 * dt)
        return dyn._replace(pos=pos, vel=vel, dpos=dpos, dvel=dvel, acc=acc2, dacc=dacc2,
                            pe=pe, ke=kinetic_energy(vel, dvel, diam, p, model.stop_rule))

    return Relaxer(_init_exact_drag(model) if scheme == "exact-drag" else _init(model), step)


def _dot(a, b):
    """Per-body dot product of [..., 2] vectors, components added explicitly
    (a sum over an axis of 2 is an XLA CPU kernel of its own)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _fire_mix(dyn: Dynamics, dt, dt_max, vel, dvel, f, fd, sums=None):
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
        sums = jnp.sum(jnp.stack([_dot(f, vel), _dot(vel, vel), _dot(f, f)]), axis=1)
    power = sums[0] + _dot(fd, dvel)
    vv = sums[1] + _dot(dvel, dvel)
    ff = sums[2] + _dot(fd, fd)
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
        m, md = _masses(diam, p)
        pos = dyn.pos + dyn.vel * dt + 0.5 * dyn.acc * dt ** 2
        dpos = dyn.dpos + dyn.dvel * dt + 0.5 * dyn.dacc * dt ** 2
        acc2, dacc2, pe = _accelerations(model, Bodies(pos, dyn.vel, diam, dpos, dyn.dvel), nbr_idx, p)
        vel = dyn.vel + 0.5 * (dyn.acc + acc2) * dt
        dvel = dyn.dvel + 0.5 * (dyn.dacc + dacc2) * dt
        vel, dvel, new_dt, alpha, npos, _ = _fire_mix(
            dyn, dt, FIRE_DT_MAX_FACTOR * p.dt, vel, dvel, acc2 * m[:, None], dacc2 * md)
        return dyn._replace(pos=pos, vel=vel, dpos=dpos, dvel=dvel, acc=acc2, dacc=dacc2,
                            pe=pe, ke=kinetic_energy(vel, dvel, diam, p, model.stop_rule),
                            fire_dt=new_dt.astype(dt.dtype), fire_alpha=alpha.astype(dt.dtype),
                            fire_npos=npos.astype(jnp.int32))

    return Relaxer(_init(model), step)


#: the hybrid's FIRE phase never steps beyond this (time units at eps = 1):
#: with unit masses the stiffest contact (two small grains, k = eps/d_s^2)
#: in a cage of about six has omega ~ 2.5, so Verlet is stable below ~0.8.
HYBRID_FIRE_DT_MAX = 0.5


#: the hybrid's phases (``Dynamics.phase``)
PHASE_DAMPED, PHASE_FIRE, PHASE_CREEP = 0, 1, 2
#: the order a relaxation passes through them (it never goes back)
PHASE_ORDER = (PHASE_DAMPED, PHASE_CREEP, PHASE_FIRE)


#: damping of the Chebyshev creep's stability polynomial (Verwer et al.'s
#: first-order RKC): shrinks the real stability interval by ~2 % and keeps
#: |P| <= 1 / T_s(1 + eps/s^2) < 1 inside it, so that no mode sits on |P| = 1
CHEBYSHEV_DAMPING = 0.05
#: the longest time one Chebyshev creep stage may advance the digger, as a
#: fraction of its drag time m_d / mu (tests/test_relax.py: a light digger
#: with stages of ~2 m_d / mu ended 0.02 d_s away from the damped outcome)
CHEBYSHEV_DIGGER_FRACTION = 0.5


def _chebyshev_values(stages: int, damping: float):
    """``(w0, w1, T, dT)`` of the s-stage RKC1 step: ``w0 = 1 + damping/s^2``,
    the Chebyshev polynomials ``T_j(w0)`` and derivatives ``T_j'(w0)`` for
    j = 0..s (three-term recurrences), and ``w1 = T_s(w0) / T_s'(w0)``."""
    s = int(stages)
    w0 = 1.0 + damping / s ** 2
    t, d = [1.0, w0], [0.0, 1.0]
    for _ in range(2, s + 1):
        t.append(2 * w0 * t[-1] - t[-2])
        d.append(2 * t[-2] + 2 * w0 * d[-1] - d[-2])
    return w0, t[s] / d[s], t, d


def chebyshev_creep(stages: int, damping: float = CHEBYSHEV_DAMPING):
    """Coefficients of the first-order Runge-Kutta-Chebyshev step (RKC1:
    van der Houwen & Sommeijer 1980; Verwer, Hundsdorfer & Sommeijer 1990)
    with ``stages`` force evaluations, for ``y' = f(y)``:

    ``Y_0 = y_n``, ``Y_j = mu_j Y_{j-1} + nu_j Y_{j-2} + mut_j h f(Y_{j-1})``
    (j = 1..s, ``Y_{-1}`` unused: mu_1 = 1, nu_1 = 0), ``y_{n+1} = Y_s``.
    With ``w0 = 1 + damping/s^2``, ``w1 = T_s(w0) / T_s'(w0)`` and
    ``b_j = 1 / T_j(w0)`` (Chebyshev polynomials T_j): ``mu_j = 2 w0 b_j /
    b_{j-1}``, ``nu_j = -b_j / b_{j-2}``, ``mut_j = 2 w1 b_j / b_{j-1}``,
    ``mut_1 = w1 / w0``. The step's stability polynomial is
    ``T_s(w0 + w1 z) / T_s(w0)``: stable for ``h lambda`` in ``[-beta, 0]``,
    ``beta = (1 + w0) / w1 ~ (2 - 4 damping / 3) s^2``, where explicit
    Euler's interval is ``[-2, 0]``. Every stage is itself a stable
    first-order approximation (internal stability).

    Returns ``(mu, nu, mut, gain)``: the per-stage coefficients (numpy
    arrays of length ``stages``) and ``gain = beta / 2``, the step ``h`` as
    a multiple of the explicit Euler step with the same stability margin.
    """
    import numpy as np
    w0, w1, t, _ = _chebyshev_values(stages, damping)
    b = [1.0 / x for x in t]
    mu, nu, mut = [1.0], [0.0], [w1 / w0]
    for j in range(2, int(stages) + 1):
        mu.append(2 * w0 * b[j] / b[j - 1])
        nu.append(-b[j] / b[j - 2])
        mut.append(2 * w1 * b[j] / b[j - 1])
    beta = (1.0 + w0) / w1
    return np.array(mu), np.array(nu), np.array(mut), beta / 2


def chebyshev_advance(stages: int, damping: float = CHEBYSHEV_DAMPING):
    """How far in time (in units of the step h) each stage of
    :func:`chebyshev_creep` advances: ``c_j - c_{j-1}`` with the stage
    abscissae ``c_j = w1 T_j'(w0) / T_j(w0)`` (``c_0 = 0``, ``c_s = 1``), at
    which stage j approximates the solution to first order."""
    import numpy as np
    _, w1, t, d = _chebyshev_values(stages, damping)
    return np.diff(np.array([w1 * dj / tj for tj, dj in zip(t, d)]))


def _kept_by_phase(phase: int, dyn: Dynamics) -> dict:
    """The fields a phase step passes through unchanged, as the state it got.

    The hybrid's ``step`` writes constants there: outside FIRE, FIRE's
    ``fire_alpha = FIRE_ALPHA_START`` and ``fire_npos = 0``; in FIRE the
    phase code itself and ``stage = 0``; in the damped phase ``stage = 0``.
    Every state in that phase already holds them (``init`` sets them, the
    damped phase only leaves for creep or FIRE, the creep only for FIRE,
    which the relaxation never leaves, and each switch writes them), so
    passing the input through gives the same numbers. It matters for speed
    on the CPU: a constant written into a loop-carried buffer is one more
    copy at the top of the step loop's body, ready at once beside the other
    loop-carried copies, and more than 8 ready at once make XLA's runtime
    hand half of them to its thread pool (benchmarks/README.md, "Thread hand-offs").
    """
    keep = {}
    if phase != PHASE_FIRE:
        keep.update(fire_alpha=dyn.fire_alpha, fire_npos=dyn.fire_npos)
    if phase in (PHASE_FIRE, PHASE_DAMPED):
        keep.update(stage=dyn.stage)
    if phase == PHASE_FIRE:
        keep.update(phase=dyn.phase)
    return keep


def hybrid(model: Model, scheme: str = "one-eval", creep: bool = False,
           creep_stages: int = 1, digger_midpoint: bool = True) -> Relaxer:
    """Damped dynamics until the outcome is decided, then FIRE to finish.

    Phase 0 is the damped velocity Verlet of :func:`damped_verlet` (the
    physics of SPEC 5) with ``scheme`` ``"one-eval"`` or ``"exact-drag"``. Once mean PE and mean KE per body are both below
    ``params.switch`` the motion has become slow, overdamped creep along soft
    modes: the positions are within a small fraction of a contact overlap of
    where the damped dynamics would end, but the damped dynamics needs tens of
    thousands of steps to get there (its tail decays by e every ~2,600 steps
    at dt = 0.05 on paper-0.762). Phase 1 finishes that descent with FIRE
    (Bitzek et al. 2006) on the elastic forces only.

    In phase 1 every body has unit mass. Base drag, the dominant damping of
    the model, is the same ``mu`` on every body, so the damped dynamics' slow
    tail is gradient flow ``mu dx/dt = F`` in which the heavy digger moves as
    readily as a grain; FIRE with physical masses would instead hold the
    digger (mass (D_d/d_s)^2) almost still while the grains give way, and keep
    most of each push. Unit masses follow the gradient flow's direction.

    The switch zeroes the velocities and the cached acceleration, so the first
    FIRE step leaves the positions where they are and evaluates the elastic
    forces there (one evaluation per step throughout). The stopping rule is
    unchanged (SPEC 5: mean PE and KE below tolerance; in phase 1 KE is that
    of the unit-mass FIRE velocities). The FIRE step grows to at most
    ``min(10 dt, HYBRID_FIRE_DT_MAX / sqrt(eps))``.

    ``creep`` (``relax.creep_switch > 0``): between the two, once mean PE and
    KE per body are below ``params.creep_switch``, phase 2 integrates the
    overdamped limit of the same dynamics, in which a grain's inertia
    (``m / mu`` = 0.2-0.4 time units) is negligible against the creep's
    time scale (~130): every grain moves with ``v = F / mu`` (explicit
    Euler, step ``params.creep_dt``; ``F`` holds the elastic and contact
    damping forces, the latter from the previous step's velocities), stable
    while ``creep_dt`` stays below ``2 mu / lambda_max`` of the contact
    stiffness. The digger keeps its inertia (``m / mu`` = 27 at the paper's D_d =
    11.667 d_s is not small against the creep): ``m dV/dt = F - mu V`` is
    integrated exactly for the force at the start of the step. The damped
    phase's step is limited by ``mu dt / m < 2`` for a small grain (dt <
    0.4 at mu = 5); the creep's only by the contacts.

    ``creep_stages`` s > 1 (``relax.creep_stages``): the creep integrates the
    same overdamped equations (grains ``dx/dt = F / mu``; digger ``dX/dt =
    V``, ``m dV/dt = F - mu V``) with the s-stage Runge-Kutta-Chebyshev step
    of :func:`chebyshev_creep` instead of explicit Euler. Its real stability
    interval grows as s^2, so a step of s force evaluations covers
    ``h = creep_dt * beta_s / 2 ~ 0.98 s^2 creep_dt`` of time with the
    stability margin Euler has at ``creep_dt``: s times fewer evaluations
    per unit of creep time than Euler. Each step() call is one stage (one
    force evaluation), so step counts stay counts of evaluations. The
    contact damping uses the grain velocities ``F / mu`` of the previous
    stage, as Euler's uses the previous step's. The digger keeps the Euler
    creep's exact drag over the time each stage advances
    (:func:`chebyshev_advance`), for a force held at its value in the
    middle of the stage, extrapolated linearly from the last two force
    evaluations (``digger_midpoint``; False holds the force of the stage
    before, which is first order in the stage's advance of ~4 time units:
    starting the creep at 1e-6 instead of 1e-7 then put a paper-0.762
    digger up to 2.3e-3 d_s from the tight reference, against 6.5e-4 with
    the midpoint force, ``benchmarks/accuracy_cost.py``; a step cut for a
    light digger, below, keeps the lagged force: on a digger of m_d / mu
    = 3.2 the midpoint force ended 4-40x farther from the damped outcome,
    1.6e-5 to 8.4e-5 d_s against 4e-7 to 3.4e-5); the step is cut so
    that no stage advances it by more than ``CHEBYSHEV_DIGGER_FRACTION``
    of its drag time ``m_d / mu`` (the paper's digger, 27: no cut at
    creep_dt 1.5 and 4 stages; a light digger gets little from the
    Chebyshev step). Two alternatives were tried and dropped: the digger
    in the Chebyshev recursion as a second-order ODE (its oscillation
    against the grains has complex eigenvalues, outside the step's
    stability region near the real axis: a light digger ended 1.1 d_s
    off), and an overdamped digger ``V = F / mu`` (its lost inertia put a
    paper-0.762 digger 8e-4 to 1.5e-2 d_s off the Euler creep's).
    Internal stages overshoot stiff modes (the stability polynomial
    changes sign there), so a contact may open transiently inside a step;
    the step as a whole stays stable and the stiff modes decay.
    """
    if scheme not in ("one-eval", "exact-drag"):
        raise ValueError(f"relax.scheme = {scheme!r}: the hybrid takes one-eval or exact-drag")
    exact = scheme == "exact-drag"
    chebyshev = creep and creep_stages > 1
    if chebyshev:
        c_mu, c_nu, c_mut, gain = chebyshev_creep(creep_stages)
        c_adv = chebyshev_advance(creep_stages)
        # Python floats, weakly typed: a NumPy float64 scalar would promote
        # a float32 run's state to float64
        gain, adv_max = float(gain), float(max(c_adv))

    def step(dyn: Dynamics, diam, nbr_idx, p: Params, phase: int | None = None) -> Dynamics:
        # phase None: read from the state; a phase code: fixed at trace time,
        # the flags become constants and XLA folds the other phases' selects
        # (and the arithmetic only they used) away
        n_bodies = diam.shape[0] + 1
        phase_code, given = phase, dyn
        if phase is None:
            fire_on = dyn.phase == PHASE_FIRE
            creep_on = (dyn.phase == PHASE_CREEP) if creep else jnp.zeros((), bool)
            damped_on = dyn.phase == PHASE_DAMPED
        else:
            fire_on = jnp.asarray(phase == PHASE_FIRE)
            creep_on = jnp.asarray(creep and phase == PHASE_CREEP)
            damped_on = jnp.asarray(phase == PHASE_DAMPED)
        dt = jnp.where(fire_on, dyn.fire_dt, jnp.where(creep_on, p.creep_dt, p.dt))
        off = lambda c: jnp.where(fire_on, jnp.zeros_like(c), c)
        # drag enters the forces only in the explicit damped phase
        no_mu = fire_on | creep_on
        q = p._replace(b_n=off(p.b_n), b_t=off(p.b_t),
                       mu=jnp.zeros_like(p.mu) if exact else jnp.where(no_mu, 0.0, p.mu))
        m0, md0 = _masses(diam, p)
        if exact:  # drag applied exactly in phase 0, none in phase 1
            c, cd = _drag_factors(diam, p._replace(mu=jnp.where(no_mu, 0.0, p.mu)), dt)
        else:
            c, cd = 1.0, 1.0
        m = jnp.where(fire_on, jnp.ones_like(m0), m0)
        md = jnp.where(fire_on, jnp.ones_like(md0), md0)
        half = c * dyn.vel + 0.5 * dyn.acc * dt
        dhalf = cd * dyn.dvel + 0.5 * dyn.dacc * dt
        dmove = dhalf * dt
        if creep:
            # grains: v = F / mu from the cached force (acc holds F / m)
            half = jnp.where(creep_on, dyn.acc * (m0 / p.mu)[:, None], half)
            if chebyshev:
                # one stage of the RKC step: its step h has creep_dt's
                # stability margin, but no stage may advance the digger by
                # more than half its drag time m / mu (its update holds one
                # force fixed over the stage); the digger's advance
                # is the stage's share (c_j - c_{j-1}) h
                stage = dyn.stage
                h_max = CHEBYSHEV_DIGGER_FRACTION * md0 / p.mu / adv_max
                h = jnp.minimum(gain * p.creep_dt, h_max)
                adv = jnp.asarray(c_adv, dt.dtype)
                tau = adv[stage] * h
                if digger_midpoint:
                    # the digger's force at the middle of the stage, extrapolated
                    # from the last two evaluations (tau_prev apart; equal on
                    # the first creep stage, which is then first order); only
                    # where the step is not cut for a light digger, whose
                    # force changes within a stage (there the lagged force was
                    # measured closer to the damped outcome)
                    tau_prev = adv[(stage - 1) % creep_stages] * h
                    slope = jnp.where(gain * p.creep_dt <= h_max, 0.5 * tau / tau_prev, 0.0)
                    f_d = dyn.dacc + slope * (dyn.dacc - dyn.prev_dacc)
                else:
                    f_d = dyn.dacc
            else:
                tau = dt
                f_d = dyn.dacc
            # digger: exact drag for the (cached or midpoint) force F_d over tau
            u = f_d * md0 / p.mu
            decay = jnp.exp(-p.mu * tau / md0)
            creep_dvel = u + (dyn.dvel - u) * decay
            creep_move = u * tau + (dyn.dvel - u) * (md0 / p.mu) * (1.0 - decay)
            dhalf = jnp.where(creep_on, creep_dvel, dhalf)
            dmove = jnp.where(creep_on, creep_move, dmove)
        pos = dyn.pos + half * dt
        dpos = dyn.dpos + dmove
        if chebyshev:
            # the grains' RKC stage (dx/dt = F/mu, which ``half`` holds)
            cm = jnp.asarray(c_mu, dt.dtype)[stage]
            cn = jnp.asarray(c_nu, dt.dtype)[stage]
            ch = jnp.asarray(c_mut, dt.dtype)[stage] * h
            pos = jnp.where(creep_on, cm * dyn.pos + cn * dyn.prev_pos + ch * half, pos)
        f = model.forces(Bodies(pos, half, diam, dpos, dhalf), nbr_idx, q)
        acc, dacc = f.grain_force / m[:, None], f.digger_force / md
        pe = f.stop_energy
        vel = c * (half + 0.5 * acc * dt)
        dvel = cd * (dhalf + 0.5 * dacc * dt)
        if creep:
            vel = jnp.where(creep_on, half, vel)
            dvel = jnp.where(creep_on, dhalf, dvel)

        # every sum over grains of this step in one reduction: FIRE's power,
        # |v|^2 and |F|^2 (phase 1; unit masses, so acceleration = force) and
        # the kinetic energy with physical masses (phases 0 and 2)
        vv = _dot(vel, vel)
        sums = jnp.sum(jnp.stack([_dot(acc, vel), vv, _dot(acc, acc), diam ** 2 * vv]), axis=1)
        dt_max = jnp.minimum(FIRE_DT_MAX_FACTOR * p.dt, HYBRID_FIRE_DT_MAX / jnp.sqrt(p.eps))
        mixed, dmixed, new_dt, alpha, npos, mixed_sq = _fire_mix(dyn, dt, dt_max, vel, dvel, acc, dacc,
                                                                 sums[:3])
        if model.stop_rule == "authors":
            n = diam.shape[0]
            ke_damped = 0.5 * sums[3] / n + 0.5 * p.digger_mass * _dot(dvel, dvel)
            ke_fire = (0.5 * jnp.maximum(mixed_sq - _dot(dmixed, dmixed), 0.0) / n
                       + 0.5 * _dot(dmixed, dmixed))
        else:
            ke_damped = 0.5 * (sums[3] + p.digger_mass * _dot(dvel, dvel)) / n_bodies
            ke_fire = 0.5 * mixed_sq / n_bodies
        vel = jnp.where(fire_on, mixed, vel)
        dvel = jnp.where(fire_on, dmixed, dvel)
        ke = jnp.where(fire_on, ke_fire, ke_damped)

        # hand over once the damped dynamics has become slow creep
        switch = ~fire_on & (pe < p.switch) & (ke < p.switch)
        phase = jnp.where(switch | fire_on, PHASE_FIRE, dyn.phase)
        if creep:
            to_creep = damped_on & ~switch & (pe < p.creep_switch) & (ke < p.creep_switch)
            phase = jnp.where(to_creep, PHASE_CREEP, phase)
            if not exact:
                # the creep caches the forces without drag: put back the
                # drag the damped step's forces held (-mu at velocity half)
                acc = jnp.where(to_creep, acc + (p.mu / m0)[:, None] * half, acc)
                dacc = jnp.where(to_creep, dacc + p.mu / md0 * dhalf, dacc)
        zero = lambda x: jnp.where(switch, jnp.zeros_like(x), x)
        if chebyshev:
            dyn = dyn._replace(
                stage=jnp.where(creep_on & ~switch, (dyn.stage + 1) % creep_stages, 0).astype(jnp.int32),
                prev_pos=jnp.where(creep_on, dyn.pos, dyn.prev_pos),
                prev_dacc=jnp.where(creep_on, dyn.dacc, jnp.where(to_creep, dacc, dyn.prev_dacc)))
        out = dyn._replace(
            pos=pos, vel=zero(vel), dpos=dpos, dvel=zero(dvel), acc=zero(acc), dacc=zero(dacc),
            pe=pe, ke=zero(ke),
            fire_dt=jnp.where(switch, p.dt, jnp.where(fire_on, new_dt, dyn.fire_dt)).astype(dt.dtype),
            fire_alpha=jnp.where(fire_on, alpha, FIRE_ALPHA_START).astype(dt.dtype),
            fire_npos=jnp.where(fire_on, npos, 0).astype(jnp.int32),
            phase=phase.astype(jnp.int32))
        if phase_code is not None:
            out = out._replace(**_kept_by_phase(phase_code, given))
        return out

    codes = (PHASE_DAMPED, PHASE_FIRE) + ((PHASE_CREEP,) if creep else ())
    phases = tuple(functools.partial(step, phase=k) for k in sorted(codes))
    return Relaxer(_init_exact_drag(model) if exact else _init(model), step, phases)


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
    m, _ = _masses(diam, p)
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

    The first contact it could make, per grain (SPEC 4's geometry in the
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
        m, md = _masses(diam, p)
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
        # a flight needs room for COAST_MIN_STEPS steps whatever its end
        # speed: only then is the rest (the grains' kinetic energy, the
        # flight's length and time, the new state) computed
        limit = jnp.minimum(room - COAST_MARGIN, COAST_MAX_FRACTION * p.radius)
        could = free & (speed > 0) & (limit > COAST_MIN_STEPS * speed * p.dt)
        return jax.lax.cond(could, lambda d: fly(d, diam, p, limit, speed, u), lambda d: d, dyn)

    def step(dyn: Dynamics, diam, nbr_idx, p: Params) -> Dynamics:
        dyn = relaxer.step(dyn, diam, nbr_idx, p)
        return jax.lax.cond(coast_quiet(dyn, diam, p, rule), lambda d: jump(d, diam, p),
                            lambda d: d, dyn)

    return Relaxer(relaxer.init, step)


def make_relaxer(scene, model: Model, conservative_model: Model | None = None) -> Relaxer:
    """The relaxer a scene asks for (``relax.method``, ``relax.scheme``)."""
    if scene.relax.method == "hybrid":
        # the hybrid's damped phase is one-eval unless exact-drag is asked for
        return hybrid(model, "exact-drag" if scene.relax.scheme == "exact-drag" else "one-eval",
                      creep=scene.creep_applies,
                      creep_stages=scene.relax.creep_stages)
    if scene.relax.method == "fire":
        if conservative_model is None:
            raise ValueError("FIRE needs the conservative model (make_model(scene, conservative=True))")
        return fire(conservative_model)
    damped = damped_verlet(model, scene.relax.scheme)
    if scene.relax.coast and scene.contact.mu > 0:
        return coasting(damped, model, scheme=scene.relax.scheme,
                        walls=None if scene.periodic else scene.box,
                        recess=scene.digger.recess > 0, rule=scene.relax.stop_rule)
    return damped


def converged(dyn: Dynamics, p: Params) -> jax.Array:
    """The stopping rule: the potential and kinetic measures of
    ``relax.stop_rule`` (SPEC 5: mean PE and mean KE per body) both below
    their tolerances."""
    return (dyn.pe < p.tol_pe) & (dyn.ke < p.tol_ke)


def health(dyn: Dynamics) -> jax.Array:
    """Status code of a state: RUNNING, NONFINITE or DIVERGED."""
    finite = (jnp.all(jnp.isfinite(dyn.pos)) & jnp.all(jnp.isfinite(dyn.vel))
              & jnp.all(jnp.isfinite(dyn.dpos)) & jnp.isfinite(dyn.pe) & jnp.isfinite(dyn.ke))
    return jnp.where(~finite, Status.NONFINITE,
                     jnp.where(dyn.ke > DIVERGENCE_KE, Status.DIVERGED, Status.RUNNING)).astype(jnp.int32)


def outcome(dyn: Dynamics, steps, p: Params) -> jax.Array:
    """How a relaxation stands after ``steps`` steps: NONFINITE or DIVERGED
    if the state is unhealthy, STEP_LIMIT if ``p.max_steps`` steps did not
    meet the tolerances, RUNNING otherwise (converged or still going)."""
    h = health(dyn)
    limit = ~converged(dyn, p) & (steps >= p.max_steps)
    return jnp.where(h != Status.RUNNING, h,
                     jnp.where(limit, Status.STEP_LIMIT, Status.RUNNING)).astype(jnp.int32)


class RelaxResult(NamedTuple):
    """Outcome of :func:`relax`: the final state, the steps taken and a
    status (RUNNING means converged; STEP_LIMIT, NONFINITE or DIVERGED)."""
    dyn: Dynamics
    steps: jax.Array
    status: jax.Array


def relax_loop(relaxer: Relaxer, model: Model):
    """A jit-able loop ``(bodies, nbrs, params) -> (RelaxResult, nbrs)`` that
    steps until converged, failed or ``params.max_steps``, keeping the
    neighbour list current (jax-md's skin rule)."""
    from jaxdig.physics.compose import overflowed, update_neighbors

    def run(b: Bodies, nbrs, p: Params):
        dyn = relaxer.init(b, nbrs.idx, p)

        def cond(c):
            dyn, nbrs, steps, status = c
            return (status == Status.RUNNING) & ~converged(dyn, p) & ~overflowed(nbrs)

        def body(c):
            dyn, nbrs, steps, _ = c
            dyn = relaxer.step(dyn, b.diam, nbrs.idx, p)
            nbrs = update_neighbors(model, nbrs, dyn.pos, dyn.dpos)
            return dyn, nbrs, steps + 1, outcome(dyn, steps + 1, p)

        steps0 = jnp.zeros((), jnp.int32)
        dyn, nbrs, steps, status = jax.lax.while_loop(
            cond, body, (dyn, nbrs, steps0, outcome(dyn, steps0, p)))
        status = jnp.where(overflowed(nbrs), Status.NEIGHBOR_OVERFLOW, status)
        return RelaxResult(dyn, steps, status.astype(jnp.int32)), nbrs

    return run


def relax(scene, positions, diameters, digger_position, velocities=None, digger_velocity=None):
    """Relax one configuration with the scene's relaxer until the SPEC 5
    tolerances hold (or ``relax.max_steps``); returns a :class:`RelaxResult`.

    Args:
      scene: the scene (physics, relaxer, tolerances).
      positions: grain centres [N, 2]; diameters: [N]; digger_position: [2].
      velocities, digger_velocity: starting velocities (zero if None).
    """
    from jaxdig.params import params_from_scene, static_part
    from jaxdig.physics.compose import allocate_neighbors, grow_capacity

    dtype = _backend.real_dtype(scene)
    # keyed on the scene's static part: tolerances, dt, coefficients and the
    # step limit are traced, so changing them does not recompile
    model, run = _compiled_relax(static_part(scene))
    pos = jnp.asarray(positions, dtype)
    vel = jnp.zeros_like(pos) if velocities is None else jnp.asarray(velocities, dtype)
    dvel = jnp.zeros(2, dtype) if digger_velocity is None else jnp.asarray(digger_velocity, dtype)
    b = Bodies(pos, vel, jnp.asarray(diameters, dtype), jnp.asarray(digger_position, dtype), dvel)
    capacity = model.capacity
    while True:
        nbrs = allocate_neighbors(model, pos, capacity, b.diam, b.dpos)
        result, nbrs = run(b, nbrs, params_from_scene(scene, dtype))
        if int(result.status) != Status.NEIGHBOR_OVERFLOW:
            return result
        capacity = grow_capacity(capacity)


@functools.lru_cache(maxsize=16)
def _compiled_relax(scene):
    """The scene's model and jitted relaxation loop (compiled once per static
    scene, :func:`jaxdig.params.static_part`)."""
    from jaxdig.physics.compose import make_model

    model = make_model(scene)
    cons = make_model(scene, conservative=True) if scene.relax.method == "fire" else None
    return model, jax.jit(relax_loop(make_relaxer(scene, model, cons), model))
