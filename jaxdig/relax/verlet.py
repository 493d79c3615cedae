"""Damped velocity Verlet (docs/model.md §5) in three schemes: the authors' two
evaluations a step (``reference``), kick-drift-kick (``one-eval``), and
kick-drift-kick with the base drag integrated exactly (``exact-drag``);
:mod:`jaxdig.relax` says how they differ."""

from __future__ import annotations

from jaxdig.physics.compose import Model
from jaxdig.physics.terms import Bodies, Params
from jaxdig.relax.state import (Dynamics, Relaxer, accelerations, bodies, drag_factors,
                                kinetic_energy, make_init, make_init_exact_drag, tick, vibrated,
                                without_drag)


def damped_verlet(model: Model, scheme: str = "one-eval") -> Relaxer:
    """Velocity Verlet for Newton's equations with the full (damped) forces.

    Args:
      model: the scene's force model (:func:`jaxdig.physics.make_model`).
      scheme: ``"reference"`` (two evaluations per step), ``"one-eval"`` or
        ``"exact-drag"`` (see the module docstring).

    With a vibrating recess (``model.vibration``, docs/model.md §5.2) each
    force evaluation takes the recess's offset at its own time: the one at
    the end of the step at ``(n + 1) dt``, the reference scheme's first at
    ``n dt``, for the state's clock at step n (``Dynamics.clock``), which
    the step moves on.
    """
    if scheme not in ("reference", "one-eval", "exact-drag"):
        raise ValueError(f"relax.scheme = {scheme!r}: must be reference, one-eval or exact-drag")

    def step(dyn: Dynamics, diam, nbr_idx, p: Params) -> Dynamics:
        dt = p.dt
        start = p
        if dyn.clock is not None:
            if scheme == "reference":
                start = vibrated(p, dyn.clock)
            p = vibrated(p, dyn.clock, 1)
        if scheme == "reference":
            acc, dacc, _ = accelerations(model, bodies(dyn, diam), nbr_idx, start)
            pos = dyn.pos + dyn.vel * dt + 0.5 * acc * dt ** 2
            dpos = dyn.dpos + dyn.dvel * dt + 0.5 * dacc * dt ** 2
            acc2, dacc2, pe = accelerations(model, Bodies(pos, dyn.vel, diam, dpos, dyn.dvel),
                                             nbr_idx, p)
            vel = dyn.vel + 0.5 * (acc + acc2) * dt
            dvel = dyn.dvel + 0.5 * (dacc + dacc2) * dt
        else:
            # kick-drift-kick; exact-drag wraps it in the drag's exact decay
            # and leaves the drag out of the forces (c = 1 for one-eval)
            if scheme == "exact-drag":
                c, cd = drag_factors(diam, p, dt)
                q = without_drag(p)
            else:
                c, cd, q = 1.0, 1.0, p
            half = c * dyn.vel + 0.5 * dyn.acc * dt
            dhalf = cd * dyn.dvel + 0.5 * dyn.dacc * dt
            pos = dyn.pos + half * dt
            dpos = dyn.dpos + dhalf * dt
            acc2, dacc2, pe = accelerations(model, Bodies(pos, half, diam, dpos, dhalf), nbr_idx, q)
            vel = c * (half + 0.5 * acc2 * dt)
            dvel = cd * (dhalf + 0.5 * dacc2 * dt)
        out = dyn._replace(pos=pos, vel=vel, dpos=dpos, dvel=dvel, acc=acc2, dacc=dacc2,
                           pe=pe, ke=kinetic_energy(vel, dvel, diam, p, model.stop_rule))
        return tick(out, dyn.clock)

    return Relaxer(make_init_exact_drag(model) if scheme == "exact-drag" else make_init(model), step)
