"""Relaxation after a bump (docs/model.md §5): damped velocity Verlet, FIRE, the
hybrid and coasting, one integrator a module.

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
  scheme of the worked case's ``one_evaluation_scheme`` rows (docs/model.md §9), which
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

A vibrating recess (``vibration.amplitude > 0``, docs/model.md §5.2) moves
with the relaxation's own time, steps x ``relax.dt`` (``Dynamics.clock``):
each force evaluation of damped Verlet and of the hybrid's damped phase
takes the recess's offset at its time, the relaxation cannot end while it
vibrates, the hybrid stays in its damped phase and coasting takes no
flight then. FIRE, without physical time, is refused.

The hybrid (``relax.method = "hybrid"``, the default) runs the damped
dynamics, then its overdamped limit (``relax.creep_switch``), then FIRE on
unit masses (``relax.switch``); see :func:`hybrid`.

FIRE (``relax.method = "fire"``) is energy minimisation with physical masses
(Bitzek et al., PRL 97, 170201 (2006)) on the elastic forces only; it follows
a different path to a minimum than the damped dynamics, so the digger keeps a
different share of each push (docs/model.md §5).

The modules: :mod:`~jaxdig.relax.state` (the state and what the relaxers
share), :mod:`~jaxdig.relax.verlet`, :mod:`~jaxdig.relax.fire`,
:mod:`~jaxdig.relax.chebyshev` (the creep's Runge-Kutta-Chebyshev step),
:mod:`~jaxdig.relax.hybrid`, :mod:`~jaxdig.relax.coasting`, and
:mod:`~jaxdig.relax.loop` (a scene's relaxer, the stopping rule, status
codes and :func:`relax`).
"""

from jaxdig.relax.chebyshev import (CHEBYSHEV_DAMPING, CHEBYSHEV_DIGGER_FRACTION,
                                    chebyshev_advance, chebyshev_creep)
from jaxdig.relax.coasting import (COAST_MARGIN, COAST_MAX_FRACTION, COAST_MIN_STEPS, COAST_QUIET,
                                   coast_quiet, coasting)
from jaxdig.relax.fire import (FIRE_DT_MAX_FACTOR, FIRE_F_ALPHA, FIRE_F_DEC, FIRE_F_INC,
                               FIRE_N_MIN, fire)
from jaxdig.relax.hybrid import (HYBRID_FIRE_DT_MAX, PHASE_CREEP, PHASE_DAMPED, PHASE_FIRE,
                                 PHASE_ORDER, hybrid, kept_by_phase)
from jaxdig.relax.loop import (RelaxResult, converged, health, make_relaxer, outcome, relax,
                               relax_loop)
from jaxdig.relax.state import (DIVERGENCE_KE, FIRE_ALPHA_START, Clock, Dynamics, Relaxer,
                                kinetic_energy, vibrate_if, vibrated, vibrating)
from jaxdig.relax.verlet import damped_verlet

__all__ = [
    "Dynamics",
    "Clock",
    "Relaxer",
    "RelaxResult",
    "damped_verlet",
    "fire",
    "hybrid",
    "coasting",
    "coast_quiet",
    "chebyshev_creep",
    "chebyshev_advance",
    "make_relaxer",
    "relax",
    "relax_loop",
    "converged",
    "health",
    "outcome",
    "kinetic_energy",
    "vibrated",
    "vibrating",
    "vibrate_if",
    "kept_by_phase",
    "DIVERGENCE_KE",
    "FIRE_N_MIN",
    "FIRE_F_INC",
    "FIRE_F_DEC",
    "FIRE_ALPHA_START",
    "FIRE_F_ALPHA",
    "FIRE_DT_MAX_FACTOR",
    "HYBRID_FIRE_DT_MAX",
    "PHASE_DAMPED",
    "PHASE_FIRE",
    "PHASE_CREEP",
    "PHASE_ORDER",
    "CHEBYSHEV_DAMPING",
    "CHEBYSHEV_DIGGER_FRACTION",
    "COAST_QUIET",
    "COAST_MARGIN",
    "COAST_MIN_STEPS",
    "COAST_MAX_FRACTION",
]
