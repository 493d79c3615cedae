"""The first-order Runge-Kutta-Chebyshev step (RKC1) of the hybrid's
overdamped creep: its coefficients and the time each stage advances."""

from __future__ import annotations

import numpy as np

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
    _, w1, t, d = _chebyshev_values(stages, damping)
    return np.diff(np.array([w1 * dj / tj for tj, dj in zip(t, d)]))
