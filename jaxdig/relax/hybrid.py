"""The hybrid relaxer (``relax.method = "hybrid"``, the default at SPEC's
drag): the damped dynamics, then its overdamped creep, then FIRE. It shares
the state, FIRE's mixing and the Chebyshev coefficients with the other
relaxers; its step is one function of the phase (selected per lane under
``vmap``, or fixed at trace time per phase), not a call of their steps, so
that a step evaluates the forces once whatever the phase. Its damped phase
is damped Verlet's one-eval step in positions and velocities bit for bit;
its kinetic measure is reduced in one kernel with FIRE's sums, so it
differs from damped Verlet's in the last bit, and calling that step there
measured no faster (``benchmarks/archive/hybrid_composition.py``)."""

from __future__ import annotations

import functools

import jax.numpy as jnp

from jaxdig.physics.compose import Model
from jaxdig.physics.terms import Bodies, Params
from jaxdig.relax.chebyshev import (CHEBYSHEV_DIGGER_FRACTION, chebyshev_advance,
                                    chebyshev_creep)
from jaxdig.relax.fire import FIRE_DT_MAX_FACTOR, fire_mix
from jaxdig.relax.state import (FIRE_ALPHA_START, Dynamics, Relaxer, digger_total, dot,
                                drag_factors, make_init, make_init_exact_drag, masses,
                                n_diggers, tick, vibrated, vibrating)

#: the hybrid's FIRE phase never steps beyond this (time units at eps = 1):
#: with unit masses the stiffest contact (two small grains, k = eps/d_s^2)
#: in a cage of about six has omega ~ 2.5, so Verlet is stable below ~0.8.
HYBRID_FIRE_DT_MAX = 0.5


#: the hybrid's phases (``Dynamics.phase``)
PHASE_DAMPED, PHASE_FIRE, PHASE_CREEP = 0, 1, 2
#: the order a relaxation passes through them (it never goes back)
PHASE_ORDER = (PHASE_DAMPED, PHASE_CREEP, PHASE_FIRE)


def kept_by_phase(phase: int, dyn: Dynamics) -> dict:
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
    hand half of them to its thread pool (benchmarks/archive/thunk_handoffs.py).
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
    physics of docs/model.md §5) with ``scheme`` ``"one-eval"`` or ``"exact-drag"``. Once mean PE and mean KE per body are both below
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
    unchanged (docs/model.md §5: mean PE and KE below tolerance; in phase 1 KE is that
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

    A vibrating recess (``model.vibration``, docs/model.md §5.2) vibrates in
    the damped dynamics' time, steps x ``relax.dt``: while it does, the
    relaxation stays in the damped phase (neither switch is taken), whose
    force evaluation takes the offset at the end of the step, as damped
    Verlet's does; the creep and FIRE, which have no such time, come only
    after it.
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
        n_bodies = diam.shape[0] + n_diggers(dyn.dvel)
        phase_code, given = phase, dyn
        shaking = None
        if dyn.clock is not None:
            # the offset at the end of the step, and whether the recess
            # still vibrates there (then no phase switch)
            shaking = vibrating(dyn, p, 1)
            p = vibrated(p, dyn.clock, 1)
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
        m0, md0 = masses(diam, p)
        if exact:  # drag applied exactly in phase 0, none in phase 1
            c, cd = drag_factors(diam, p._replace(mu=jnp.where(no_mu, 0.0, p.mu)), dt)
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
        vv = dot(vel, vel)
        sums = jnp.sum(jnp.stack([dot(acc, vel), vv, dot(acc, acc), diam ** 2 * vv]), axis=1)
        dt_max = jnp.minimum(FIRE_DT_MAX_FACTOR * p.dt, HYBRID_FIRE_DT_MAX / jnp.sqrt(p.eps))
        mixed, dmixed, new_dt, alpha, npos, mixed_sq = fire_mix(dyn, dt, dt_max, vel, dvel, acc, dacc,
                                                                 sums[:3])
        if model.stop_rule == "authors":
            n = diam.shape[0]
            ke_damped = 0.5 * sums[3] / n + 0.5 * p.digger_mass * digger_total(dot(dvel, dvel))
            d_sq = digger_total(dot(dmixed, dmixed))
            ke_fire = 0.5 * jnp.maximum(mixed_sq - d_sq, 0.0) / n + 0.5 * d_sq
        else:
            ke_damped = 0.5 * (sums[3] + p.digger_mass * digger_total(dot(dvel, dvel))) / n_bodies
            ke_fire = 0.5 * mixed_sq / n_bodies
        vel = jnp.where(fire_on, mixed, vel)
        dvel = jnp.where(fire_on, dmixed, dvel)
        ke = jnp.where(fire_on, ke_fire, ke_damped)

        # hand over once the damped dynamics has become slow creep
        switch = ~fire_on & (pe < p.switch) & (ke < p.switch)
        if shaking is not None:
            switch = switch & ~shaking
        phase = jnp.where(switch | fire_on, PHASE_FIRE, dyn.phase)
        if creep:
            to_creep = damped_on & ~switch & (pe < p.creep_switch) & (ke < p.creep_switch)
            if shaking is not None:
                to_creep = to_creep & ~shaking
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
            out = out._replace(**kept_by_phase(phase_code, given))
        return tick(out, given.clock)

    codes = (PHASE_DAMPED, PHASE_FIRE) + ((PHASE_CREEP,) if creep else ())
    phases = tuple(functools.partial(step, phase=k) for k in sorted(codes))
    return Relaxer(make_init_exact_drag(model) if exact else make_init(model), step, phases)
