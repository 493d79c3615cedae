"""Statistics of digger runs: the paper's observables and fits, better
power-law fits, and Table I (SPEC sections 6 and 7).

Everything here works on the :class:`xarray.Dataset` that :func:`jaxdig.run`
returns or :func:`jaxdig.load` reads, vectorised over realisations with
numpy and xarray. The module imports numpy, scipy, xarray and the pure-Python
parts of jaxdig, never JAX, so the command line analyses files quickly.

Observables (per realisation, SPEC 6)
-------------------------------------
An *ejection event* is a recorded bump of kind ``ejection`` (one event however
many grains it captured). Its position is the relaxed digger centre after that
bump. Between consecutive events k and k+1:

- ``delta_L``: the distance between the two relaxed positions (d_s; the
  positions are unwrapped under periodic boundaries);
- ``delta_L_heading``: the same displacement projected on the heading;
- ``delta_N_push``: the pushes made in between (``n_push`` at event k+1 minus
  ``n_push`` at event k). It is 0 when two ejections follow each other.

With ``include_start=True`` the initial relaxed position (bump 0) counts as
an event too, so the distance walked before the first ejection is one more
interval. The default leaves it out, as the paper does.

The paper's fits ("log-binned density fits")
--------------------------------------------
For each realisation, x = Delta L / Delta L^max (and Delta N / Delta N^max)
lies in (0, 1]. Bin j of the logarithmic bins holds

    10**(-(j+1)/b) <= x < 10**(-j/b)        (j = 0, 1, ...; x = 1 goes in bin 0)

with ``b = bins_per_decade`` (default 4), the binning parameter. The density
in a bin is ``count / (n * width)``, with n the realisation's positive values.
Bins with fewer than ``min_count`` values (default 1) are left out; zeros
(Delta N = 0) have no logarithm and are left out too (``n_zero_delta_N``
counts them). A least-squares line ``log10 P = c + m log10 x_c`` through the
bins' geometric centres x_c gives the slope m (``slope_delta_L``,
``slope_delta_N``) and its standard error ``sqrt(SSR / (k - 2) / Sxx)``
(k fitted bins: the slope needs k >= 2, its error k >= 3; otherwise NaN).

The parenthesised value of Table I, ``slope_*_pooled``: take the
realisations with the smallest and the largest slope and fit one line
through the binned points of both (the realisation itself when only one has a
slope).

With ~50 intervals per realisation this fit is biased where the values span
little range: on samples of x**-0.8 over 1.4 decades it gives m = -0.57 +- 0.19
(400 synthetic realisations of 49 values), over 3 decades -0.80 +- 0.07, and on
counts 1..5000 -0.84 +- 0.05; the maximum-likelihood exponents below give
0.80 +- 0.16, 0.81 +- 0.08 and 0.79 +- 0.06 on the same samples.

Maximum-likelihood exponents (better than the paper's fits)
-----------------------------------------------------------
A power law truncated to the observed range, p(x) proportional to x**-alpha
on [x_min, x_max] (x_min, x_max the sample's smallest and largest value, their
maximum-likelihood estimates), for any real alpha:

- continuous for Delta L (d_s): in y = ln x it is a truncated exponential,
  and the likelihood equation mean(ln x) = E_alpha[ln X] has a closed-form
  right-hand side, solved by bisection;
- discrete for Delta N (integers k >= 1, the zeros left out): the
  normaliser is the finite sum over k_min..k_max, and mean(ln k) =
  E_alpha[ln K] is solved by safeguarded Newton iterations.

Both are exponential families in ln x, so the log-likelihood is concave in
alpha and the root is its maximum. The standard error is the Fisher one,
``1 / sqrt(n Var_alpha[ln X])``; the confidence interval is the percentile
bootstrap (``n_boot`` resamples with replacement, x_min and x_max refitted in
each; ``level`` default 0.95). Fits are made per realisation and on the
values of all realisations pooled (raw values in d_s or pushes, not
normalised, so the pooled Delta N stay integers): ``alpha_*_all``. The paper's
slope m corresponds to -alpha.

Likelihood-ratio tests (Vuong's test, as in Clauset, Shalizi and Newman,
SIAM Rev. 51, 661 (2009)) compare the power law with an exponential and with
a lognormal, each truncated to the same range (discrete versions on the same
integer support for Delta N) and fitted by maximum likelihood: with l_i the
difference of the log-likelihoods of observation i, ``llr = sum(l_i)``
(positive favours the power law) and the two-sided p-value
``erfc(|z| / sqrt 2)``, ``z = llr / (sqrt(n) sd(l))``. A small p says the sign
of llr is significant; a large one that the data cannot tell the two apart.

Resistance force (SPEC 5.4, 6)
------------------------------
f_R along x and y is, by default, the sum over contacts of the absolute
component of the grains' force on the digger right after each push
(``resistance_abs``); ``force="net"`` uses the absolute net force components
instead. Normalised by the realisation's largest value, it is binned on
``force_bins`` equal bins on [0, 1] and ``ln P = c + m f / f^max`` is fitted
by least squares (``slope_force``; the paper's -3.25 in x and -3.46 in y),
per realisation and with all realisations' normalised values pooled.
``force_until_ejections`` keeps only the pushes made before that many grains
were ejected (the paper's (D_d / d_L)^2 ~ 49).

Table I
-------
:func:`table` reduces analyses to Table I's columns, mean +- sample standard
deviation (ddof 1) over realisations, with the pooled slopes and the pooled
MLE exponents, and :func:`render_table` shows it beside the paper's values.
"""

from __future__ import annotations

import math
import os
import warnings
from numbers import Integral, Real
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import xarray as xr
from scipy import optimize, special

from jaxdig import results
from jaxdig.errors import JaxdigError
from jaxdig.scene import SceneError

__all__ = [
    "ANALYSIS_FORMAT", "PAPER_TABLE_I", "analyze", "table", "render_table",
    "paper_comparison", "render_comparison", "pace",
    "log_binned_density", "line_fit", "pooled_extreme_fit", "fit_power_law",
    "fit_power_laws", "events", "save", "load", "open_dataset", "milestones", "push_samples",
    "permutation_ks",
]

#: Version of the analysis dataset layout.
ANALYSIS_FORMAT = 1

#: Variables of a results dataset that :func:`analyze` reads.
REQUIRED = ("n_bumps", "digger_position", "bump_kind", "n_push", "n_ejected",
            "n_push_total", "n_eject_total", "resistance_force", "resistance_abs")

#: The simulation rows of the paper's Table I (SPEC 7): (mean, sd) pairs and
#: (mean, sd, pooled) for the slopes; sd None where the paper gives none.
PAPER_TABLE_I: dict[str, dict[str, Any]] = {
    "paper-0.762": {"label": "0.762 walls", "n_eject_total": (50.0, None),
                    "n_push_total": (15674.2, 5450.0), "delta_L_max": (0.10, 0.01),
                    "delta_N_max": (2668.7, 2058.1), "m_delta_L": (-0.81, 0.19, -0.77),
                    "m_delta_N": (-0.86, 0.11, -0.88)},
    "paper-0.762-pbc": {"label": "0.762 PBC", "n_eject_total": (23.7, 3.0),
                        "n_push_total": (7796.7, 1152.8), "delta_L_max": (0.17, 0.04),
                        "delta_N_max": (1341.1, 701.2), "m_delta_L": (-0.85, 0.16, -0.78),
                        "m_delta_N": (-0.73, 0.20, -0.93)},
    "paper-0.686": {"label": "0.686 walls", "n_eject_total": (26.4, 2.8),
                    "n_push_total": (8693.8, 869.4), "delta_L_max": (0.25, 0.03),
                    "delta_N_max": (1261.5, 438.6), "m_delta_L": (-0.87, 0.17, -0.73),
                    "m_delta_N": (-0.75, 0.10, -0.81)},
    "paper-0.610": {"label": "0.610 walls", "n_eject_total": (20.1, 2.5),
                    "n_push_total": (4446.8, 802.2), "delta_L_max": (0.24, 0.02),
                    "delta_N_max": (754.4, 249.5), "m_delta_L": (-0.88, 0.09, -0.91),
                    "m_delta_N": (-0.79, 0.09, -0.84)},
}
PAPER_REALISATIONS = 10

_ALPHA_BOUND = 30.0  # |alpha| of the discrete fit is searched within this bound
_CHUNK = 2_000_000   # elements per block in the discrete-support sums
# the lognormal alternatives' two-parameter fits (a simplex: no gradients needed)
_SIMPLEX = {"xatol": 1e-7, "fatol": 1e-9, "maxiter": 2000}


# ==========================================================================
# checking inputs
# ==========================================================================

def _check(name: str, value: Any, lo: float, hi: float = math.inf, *, integer: bool = False,
           lo_open: bool = False, hi_open: bool = False):
    """``value`` if it is a number in the range, else a one-line JaxdigError."""
    kind = Integral if integer else Real
    if isinstance(value, bool) or not isinstance(value, kind):
        raise JaxdigError(f"{name} = {value!r}: must be {'an integer' if integer else 'a number'}")
    bad_lo = value <= lo if lo_open else value < lo
    bad_hi = value >= hi if hi_open else value > hi
    if bad_lo or bad_hi or (not integer and not math.isfinite(value)):
        left = "(" if lo_open else "["
        right = ")" if hi_open or hi == math.inf else "]"
        top = "inf" if hi == math.inf else f"{hi:g}"
        raise JaxdigError(f"{name} = {value!r}: must lie in {left}{lo:g}, {top}{right}")
    return value


def _require(ds: xr.Dataset, names: Sequence[str]) -> None:
    missing = [n for n in names if n not in ds.variables]
    if missing:
        raise JaxdigError(f"dataset lacks {', '.join(missing)}: not a jaxdig results dataset")


# ==========================================================================
# events
# ==========================================================================

def events(ds: xr.Dataset, *, include_start: bool = False) -> xr.Dataset:
    """The ejection events of every realisation, packed at the front.

    Args:
      ds: a results dataset (:mod:`jaxdig.results` layout).
      include_start: count bump 0 (the initial relaxation) as an event.

    Returns:
      A dataset over ``(realisation, ejection)``: ``event_bump`` (-1 padding),
      ``event_n_push`` (pushes so far, NaN padding), ``event_n_ejected``
      (grains captured, 0 for bump 0, -1 padding), ``event_position``
      (``xy``, NaN padding), and ``n_events`` per realisation.
    """
    _require(ds, ("n_bumps", "digger_position", "bump_kind", "n_push", "n_ejected"))
    valid = results.valid_bumps(ds).values
    kind = ds["bump_kind"].transpose("realisation", "bump").values
    is_event = valid & (kind == results.BUMP_EJECTION)
    if include_start:
        is_event[:, 0] |= valid[:, 0]
    n_events = is_event.sum(axis=1)
    size = int(n_events.max(initial=0))
    rank = np.cumsum(is_event, axis=1) - 1
    r, b = np.nonzero(is_event)
    k = rank[r, b]
    n_real = is_event.shape[0]

    bump = np.full((n_real, size), -1, np.int32)
    bump[r, k] = b
    n_push = np.full((n_real, size), np.nan)
    n_push[r, k] = ds["n_push"].transpose("realisation", "bump").values[r, b]
    n_ejected = np.full((n_real, size), -1, np.int32)
    n_ejected[r, k] = ds["n_ejected"].transpose("realisation", "bump").values[r, b]
    if include_start:
        n_ejected[:, 0] = np.where(is_event[:, 0], 0, n_ejected[:, 0])
    position = np.full((n_real, size, 2), np.nan)
    position[r, k] = ds["digger_position"].transpose("realisation", "bump", "xy").values[r, b]

    dims = ("realisation", "ejection")
    return xr.Dataset(
        {"event_bump": (dims, bump, {"units": "1", "long_name": "bump of the ejection event",
                                     "_FillValue": np.int32(-1)}),
         "event_n_push": (dims, n_push, {"units": "1",
                                         "long_name": "pushes made up to the ejection event"}),
         "event_n_ejected": (dims, n_ejected, {"units": "1", "_FillValue": np.int32(-1),
                                               "long_name": "grains captured at the event"}),
         "event_position": ((*dims, "xy"), position,
                            {"units": "d_s", "long_name": "relaxed digger centre after the "
                                                          "ejection event (the trajectory "
                                                          "after each ejection)"}),
         "n_events": (("realisation",), n_events.astype(np.int32),
                      {"units": "1", "long_name": "ejection events"})},
        coords={"realisation": ds["realisation"].values,
                "ejection": np.arange(size, dtype=np.int32), "xy": ["x", "y"]})


# ==========================================================================
# least squares and the paper's log-binned densities
# ==========================================================================

def line_fit(x: np.ndarray, y: np.ndarray, mask: np.ndarray) -> dict[str, np.ndarray]:
    """Least-squares lines ``y = intercept + slope x`` along the last axis.

    Only entries where ``mask`` is true enter each row's fit.

    Returns:
      ``slope``, ``intercept``, ``se`` (standard error of the slope,
      ``sqrt(SSR / (k - 2) / Sxx)``) and ``n`` (points fitted), each with the
      leading shape; slope and intercept NaN for k < 2 (or all x equal), se
      NaN for k < 3.
    """
    mask = np.asarray(mask, bool) & np.isfinite(x) & np.isfinite(y)
    w = mask.astype(float)
    x = np.where(mask, x, 0.0)
    y = np.where(mask, y, 0.0)
    n = w.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        xm = (w * x).sum(axis=-1) / n
        ym = (w * y).sum(axis=-1) / n
        dx = np.where(mask, x - xm[..., None], 0.0)
        dy = np.where(mask, y - ym[..., None], 0.0)
        sxx = (dx * dx).sum(axis=-1)
        slope = (dx * dy).sum(axis=-1) / sxx
        intercept = ym - slope * xm
        ssr = (np.where(mask, dy - slope[..., None] * dx, 0.0) ** 2).sum(axis=-1)
        se = np.sqrt(ssr / (n - 2) / sxx)
    ok = (n >= 2) & (sxx > 0)
    return {"slope": np.where(ok, slope, np.nan), "intercept": np.where(ok, intercept, np.nan),
            "se": np.where(ok & (n >= 3), se, np.nan), "n": n.astype(np.int64)}


def log_binned_density(x: np.ndarray, *, bins_per_decade: float = 4.0,
                       min_count: int = 1) -> dict[str, np.ndarray]:
    """Densities of values in (0, 1] on logarithmic bins anchored at 1.

    Bin j holds ``10**(-(j+1)/b) <= x < 10**(-j/b)`` (``b`` =
    ``bins_per_decade``; x = 1 goes in bin 0; a value above 1 is refused). All rows share the bins, so
    the last bin reaches the smallest value of any row.

    Args:
      x: [G, n] values in (0, 1]; NaN, zeros and negatives are ignored.
      bins_per_decade: bins per factor 10 (> 0).
      min_count: bins with fewer values are reported as NaN densities.

    Returns:
      ``centre`` [K] (geometric centres), ``width`` [K], ``count`` [G, K],
      ``density`` [G, K] (``count / (n_g width)``, NaN below ``min_count``)
      and ``n`` [G].
    """
    _check("bins_per_decade", bins_per_decade, 0.0, lo_open=True)
    _check("min_count", min_count, 1, integer=True)
    x = np.atleast_2d(np.asarray(x, float))
    if x.ndim != 2:
        raise JaxdigError(f"x has shape {x.shape}: must be [groups, values]")
    ok = np.isfinite(x) & (x > 0)
    # (values are normalised by their largest: one above 1 is a caller's bug,
    # which bin 0 would otherwise hide)
    above = ok & (x > 1.0 + 1e-12)
    if above.any():
        raise JaxdigError(f"x holds {int(above.sum())} value(s) above 1 (largest "
                          f"{x[above].max():.6g}): must lie in (0, 1]; divide by the largest first")
    with np.errstate(divide="ignore", invalid="ignore"):
        j = np.floor(-bins_per_decade * np.log10(np.where(ok, x, 1.0)) + 1e-12)
    j = np.where(ok, np.maximum(j, 0), -1).astype(np.int64)
    n_bins = int(j.max(initial=-1)) + 1 or 1
    groups = x.shape[0]
    flat = (np.arange(groups)[:, None] * n_bins + j)[ok]
    count = np.bincount(flat, minlength=groups * n_bins).reshape(groups, n_bins)
    k = np.arange(n_bins)
    upper = 10.0 ** (-k / bins_per_decade)
    width = upper * (1.0 - 10.0 ** (-1.0 / bins_per_decade))
    centre = 10.0 ** (-(k + 0.5) / bins_per_decade)
    n = ok.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        density = count / (n[:, None] * width)
    density = np.where(count >= min_count, density, np.nan)
    return {"centre": centre, "width": width, "count": count, "density": density, "n": n}


def pooled_extreme_fit(x: np.ndarray, y: np.ndarray, mask: np.ndarray,
                       slopes: np.ndarray) -> dict[str, Any]:
    """The paper's pooled slope: one line through the points of the two rows
    with the smallest and the largest individual slope.

    Args:
      x, y, mask: [G, K] points of each row (as for :func:`line_fit`).
      slopes: [G] the rows' own slopes (NaN rows are skipped).

    Returns:
      :func:`line_fit`'s entries for the pooled points, plus ``rows``, the
      (smallest, largest) row indices (-1, -1 when no row has a slope; the
      same row twice when only one has).
    """
    slopes = np.asarray(slopes, float)
    if not np.isfinite(slopes).any():
        return {"slope": np.nan, "intercept": np.nan, "se": np.nan, "n": 0, "rows": (-1, -1)}
    lo, hi = int(np.nanargmin(slopes)), int(np.nanargmax(slopes))
    rows = [lo] if lo == hi else [lo, hi]
    fit = line_fit(np.concatenate([x[r] for r in rows]), np.concatenate([y[r] for r in rows]),
                   np.concatenate([mask[r] for r in rows]))
    out = {key: value[()] for key, value in fit.items()}
    out["rows"] = (lo, hi)
    return out


# ==========================================================================
# maximum-likelihood power laws
# ==========================================================================

def _mean_frac(u):
    """Mean of s for the density proportional to exp(u s) on [0, 1]."""
    u = np.asarray(u, float)
    small = np.abs(u) < 1e-4
    us = np.where(small, 1.0, u)
    with np.errstate(over="ignore", divide="ignore"):
        big = 1.0 / -np.expm1(-us) - 1.0 / us
    return np.where(small, 0.5 + u / 12.0, big)


def _var_frac(u):
    """Variance of s for the density proportional to exp(u s) on [0, 1]."""
    u = np.asarray(u, float)
    small = np.abs(u) < 1e-2
    us = np.where(small, 1.0, u)
    with np.errstate(over="ignore"):
        big = 1.0 / us ** 2 - 1.0 / (4.0 * np.sinh(us / 2.0) ** 2)
    return np.where(small, 1.0 / 12.0 - u * u / 240.0, big)


def _log_norm_frac(u):
    """ln of the integral of exp(u s) over [0, 1], i.e. ln((e**u - 1) / u)."""
    u = np.asarray(u, float)
    small = np.abs(u) < 1e-6
    au = np.where(small, 1.0, np.abs(u))
    big = np.where(u > 0, au, 0.0) + np.log(-np.expm1(-au)) - np.log(au)
    return np.where(small, u / 2.0 + u * u / 24.0, big)


def _solve_rate(q):
    """The u with mean(s) = q for exp(u s) on [0, 1], 0 < q < 1, by bisection.

    Since 1/(-u) bounds the mean from above for u < 0 (and by the symmetry
    q -> 1 - q), the root lies in [-1/q - 1, 1/(1-q) + 1].
    """
    q = np.asarray(q, float)
    ok = (q > 0) & (q < 1)
    qs = np.where(ok, q, 0.5)
    lo, hi = -1.0 / qs - 1.0, 1.0 / (1.0 - qs) + 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        above = _mean_frac(mid) > qs
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
        if np.all(hi - lo <= 1e-13 * np.maximum(1.0, np.abs(mid))):
            break
    return np.where(ok, 0.5 * (lo + hi), np.nan)


def _finite_moments(phi, theta, first, last):
    """Moments of p_j proportional to exp(theta_p phi_j) for j in
    [first_p, last_p]: the mean, the variance and ln of the normaliser, each
    [P]. Computed in blocks so that no array exceeds _CHUNK elements."""
    theta = np.asarray(theta, float)
    mean, var, log_z = (np.empty_like(theta) for _ in range(3))
    first = np.broadcast_to(first, theta.shape)
    last = np.broadcast_to(last, theta.shape)
    block = max(1, _CHUNK // max(phi.size, 1))
    for s in range(0, theta.size, block):
        sl = slice(s, s + block)
        # only the part of phi that some support in this block covers
        a = max(int(first[sl].min(initial=0)), 0)
        b = min(int(last[sl].max(initial=-1)), phi.size - 1)
        part = phi[a:b + 1] if b >= a else phi[:1]
        idx = np.arange(a, a + part.size)
        inside = (idx >= first[sl, None]) & (idx <= last[sl, None])
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            e = np.where(inside, theta[sl, None] * part, -np.inf)
            top = e.max(axis=1, keepdims=True)
            top = np.where(np.isfinite(top), top, 0.0)
            w = np.exp(e - top)
            z = w.sum(axis=1)
            m = (w * part).sum(axis=1) / z
            mean[sl] = m
            var[sl] = np.maximum((w * (part - m[:, None]) ** 2).sum(axis=1) / z, 0.0)
            log_z[sl] = top[:, 0] + np.log(z)
    return mean, var, log_z


def _solve_finite(phi, first, last, target, start, bound):
    """theta_p with E_theta[phi] = target_p on the support [first_p, last_p]
    by Newton steps kept inside a shrinking bisection bracket [-bound, bound];
    the moments are recomputed only for the problems not yet converged.
    Returns NaN where the support holds one point or the root is not inside
    the bracket."""
    target = np.asarray(target, float)
    first = np.broadcast_to(first, target.shape)
    last = np.broadcast_to(last, target.shape)
    lo = -np.broadcast_to(bound, target.shape).astype(float)
    hi = np.broadcast_to(bound, target.shape).astype(float)
    theta = np.clip(np.where(np.isfinite(start), start, 0.0), lo, hi)
    ok = (last > first) & np.isfinite(target)
    ok &= _finite_moments(phi, lo, first, last)[0] < target
    ok &= _finite_moments(phi, hi, first, last)[0] > target
    active = np.flatnonzero(ok)
    for _ in range(200):
        if active.size == 0:
            break
        t = theta[active]
        mean, var, _ = _finite_moments(phi, t, first[active], last[active])
        gap = mean - target[active]
        lo[active] = np.where(gap < 0, t, lo[active])
        hi[active] = np.where(gap > 0, t, hi[active])
        with np.errstate(divide="ignore", invalid="ignore"):
            step = t - gap / var
        inside = np.isfinite(step) & (step > lo[active]) & (step < hi[active])
        new = np.where(inside, step, 0.5 * (lo[active] + hi[active]))
        theta[active] = new
        done = ((np.abs(new - t) <= 1e-12 * np.maximum(1.0, np.abs(t)))
                | (hi[active] - lo[active] <= 1e-14 * np.maximum(1.0, np.abs(t))))
        active = active[~done]
    return np.where(ok, theta, np.nan)


def _compact(samples):
    """Rows of valid (finite, > 0) values moved to the front; [G, n] and [G]."""
    samples = np.atleast_2d(np.asarray(samples, float))
    if samples.shape[1] == 0:
        samples = np.full((samples.shape[0], 1), np.nan)
    ok = np.isfinite(samples) & (samples > 0)
    order = np.argsort(~ok, axis=1, kind="stable")
    packed = np.take_along_axis(np.where(ok, samples, np.nan), order, axis=1)
    n = ok.sum(axis=1)
    width = int(n.max(initial=0))
    return packed[:, :max(width, 1)], n


def _bootstrap_stats(packed, n, n_boot, rng):
    """Resamples with replacement of each row: the [G, B, n] values and mask."""
    groups, width = packed.shape
    u = rng.random((groups, n_boot, width))
    pick = np.minimum((u * n[:, None, None]).astype(np.int64), np.maximum(n[:, None, None] - 1, 0))
    values = packed[np.arange(groups)[:, None, None], pick]
    mask = np.arange(width)[None, None, :] < n[:, None, None]
    return values, mask


def _masked_stats(logx, mask):
    with np.errstate(invalid="ignore", divide="ignore"):
        n = mask.sum(axis=-1)
        mean = np.where(mask, logx, 0.0).sum(axis=-1) / n
        lo = np.where(mask, logx, np.inf).min(axis=-1)
        hi = np.where(mask, logx, -np.inf).max(axis=-1)
    return mean, lo, hi


def _alpha_continuous(mean_log, log_min, log_max):
    """Continuous truncated power-law exponent from mean(ln x), ln x_min,
    ln x_max; also u = (1 - alpha) ln(x_max / x_min)."""
    t = log_max - log_min
    with np.errstate(invalid="ignore", divide="ignore"):
        q = (mean_log - log_min) / t
    u = _solve_rate(np.where(t > 0, q, np.nan))
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha = 1.0 - u / t
    return alpha, u


def _alpha_discrete(phi, mean_log, k_min, k_max, start):
    """Discrete truncated power-law exponent from mean(ln k), k_min, k_max;
    ``phi`` holds ln k for k = 1, 2, ... up to at least every k_max."""
    first = np.where(np.isfinite(k_min), k_min - 1, 0).astype(np.int64)
    last = np.where(np.isfinite(k_max), k_max - 1, -1).astype(np.int64)
    theta = _solve_finite(phi, first.ravel(), last.ravel(), np.ravel(mean_log),
                          -np.ravel(start), _ALPHA_BOUND)
    return -theta.reshape(np.shape(mean_log))


def _vuong(diff, mask):
    """Vuong's normalised log-likelihood ratio: (sum, two-sided p) per row."""
    n = mask.sum(axis=-1)
    d = np.where(mask, diff, 0.0)
    total = d.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.sqrt(np.where(mask, (diff - (total / n)[..., None]) ** 2, 0.0).sum(axis=-1) / n)
        z = total / (np.sqrt(n) * sd)
    p = special.erfc(np.abs(z) / math.sqrt(2.0))
    p = np.where(sd > 0, p, np.where(n >= 2, 1.0, np.nan))
    return np.where(n >= 2, total, np.nan), p


def _lognormal_continuous(logx):
    """MLE of a lognormal truncated to [min x, max x]; per-observation log-likelihoods."""
    a, b = logx.min(), logx.max()
    span = b - a

    def nll(params):
        mu, log_sigma = params
        sigma = math.exp(log_sigma)
        za, zb = (a - mu) / sigma, (b - mu) / sigma
        z = (logx - mu) / sigma
        return -(-0.5 * z * z - log_sigma).sum() + logx.size * _log_phi_diff(za, zb)

    x0 = [logx.mean(), math.log(max(logx.std(), 1e-3 * span))]
    bounds = [(a - 20 * span - 10, b + 20 * span + 10),
              (math.log(span) - 12, math.log(span) + 6)]
    best = optimize.minimize(nll, x0, method="Nelder-Mead", options=_SIMPLEX, bounds=bounds)
    mu, log_sigma = best.x
    sigma = math.exp(log_sigma)
    z = (logx - mu) / sigma
    norm = _log_phi_diff((a - mu) / sigma, (b - mu) / sigma)
    return -0.5 * z * z - log_sigma - 0.5 * math.log(2 * math.pi) - logx - norm


def _log_phi_diff(za, zb):
    """ln(Phi(zb) - Phi(za)) for za < zb, stable in both tails."""
    if za > 0:
        za, zb = -zb, -za
    lb, la = special.log_ndtr(zb), special.log_ndtr(za)
    return lb + math.log1p(-math.exp(min(la - lb, 0.0))) if la < lb else -np.inf


def _lognormal_discrete(k, phi_all):
    """MLE of a discrete lognormal, p(k) proportional to exp(-(ln k - mu)**2 /
    (2 sigma**2)) / k on k_min..k_max; per-observation log-likelihoods."""
    k_min, k_max = int(k.min()), int(k.max())
    logj = phi_all[k_min - 1:k_max]
    logk = np.log(k)
    span = max(logj[-1] - logj[0], 1e-9)

    def log_p(params, at):
        mu, log_sigma = params
        s2 = 2.0 * math.exp(2.0 * log_sigma)
        e = -(logj - mu) ** 2 / s2 - logj
        log_z = special.logsumexp(e)
        return -(at - mu) ** 2 / s2 - at - log_z

    x0 = [logk.mean(), math.log(max(logk.std(), 1e-3 * span))]
    bounds = [(logj[0] - 20 * span - 10, logj[-1] + 20 * span + 10),
              (math.log(span) - 12, math.log(span) + 6)]
    best = optimize.minimize(lambda p: -log_p(p, logk).sum(), x0, method="Nelder-Mead",
                             options=_SIMPLEX, bounds=bounds)
    return log_p(best.x, logk)


def _loglik_rows(packed, n, alpha, u, discrete, phi):
    """Per-observation log-likelihoods [G, n] of the fitted power law and of
    the fitted exponential and lognormal alternatives (NaN beyond n)."""
    groups, width = packed.shape
    mask = np.arange(width)[None, :] < n[:, None]
    logx = np.log(np.where(mask, packed, 1.0))
    pl, expo, logn = (np.full((groups, width), np.nan) for _ in range(3))
    if discrete:
        x = np.where(mask, packed, 1.0)
        k_min = np.where(n > 0, np.where(mask, x, np.inf).min(axis=1), 1).astype(np.int64)
        k_max = np.where(n > 0, np.where(mask, x, -np.inf).max(axis=1), 1).astype(np.int64)
        _, _, log_z = _finite_moments(phi, -np.nan_to_num(alpha), k_min - 1, k_max - 1)
        pl = np.where(mask, -alpha[:, None] * logx - log_z[:, None], np.nan)
        j = np.arange(1, phi.size + 1, dtype=float)
        mean_k = np.where(mask, x, 0.0).sum(axis=1) / np.maximum(n, 1)
        # the rate lies within about (n + 2) / (k_max - k_min), as in the continuous case
        bound = (4.0 * (n + 2) + 50.0) / np.maximum(k_max - k_min, 1)
        theta = _solve_finite(j, k_min - 1, k_max - 1, mean_k, np.zeros(groups), bound)
        _, _, log_ze = _finite_moments(j, np.nan_to_num(theta), k_min - 1, k_max - 1)
        expo = np.where(mask, theta[:, None] * x - log_ze[:, None], np.nan)
    else:
        log_min = np.where(mask, logx, np.inf).min(axis=1)
        log_max = np.where(mask, logx, -np.inf).max(axis=1)
        t = log_max - log_min
        with np.errstate(invalid="ignore", divide="ignore"):
            s = (logx - log_min[:, None]) / t[:, None]
            pl = u[:, None] * s - logx - np.log(t)[:, None] - _log_norm_frac(u)[:, None]
            x = np.where(mask, packed, np.nan)
            x_min = np.where(mask, packed, np.inf).min(axis=1)
            span = np.where(mask, packed, -np.inf).max(axis=1) - x_min
            q = (np.where(mask, packed, 0.0).sum(axis=1) / n - x_min) / span
            v = _solve_rate(q)
            sx = (x - x_min[:, None]) / span[:, None]
            expo = v[:, None] * sx - np.log(span)[:, None] - _log_norm_frac(v)[:, None]
        pl = np.where(mask, pl, np.nan)
        expo = np.where(mask, expo, np.nan)
    for g in range(groups):  # a two-parameter optimisation per row (scipy)
        if n[g] < 2 or not np.isfinite(alpha[g]):
            continue
        row = packed[g, :n[g]]
        logn[g, :n[g]] = (_lognormal_discrete(row, phi) if discrete
                          else _lognormal_continuous(np.log(row)))
    return mask, pl, expo, logn


def fit_power_laws(samples: np.ndarray, *, discrete: bool = False, n_boot: int = 500,
                   level: float = 0.95, seed: int = 0) -> dict[str, np.ndarray]:
    """Truncated power-law MLE of each row of ``samples`` (module docstring).

    Args:
      samples: [G, n] values, NaN padding; values <= 0 are left out. For
        ``discrete`` the values must be integers (pushes).
      discrete: fit the discrete power law on k_min..k_max.
      n_boot: bootstrap resamples for the confidence interval (0: none).
      level: confidence level of the percentile interval, in (0, 1).
      seed: seed of the bootstrap's random generator.

    Returns:
      Arrays [G]: ``alpha``, ``se`` (Fisher), ``ci_low``, ``ci_high``,
      ``x_min``, ``x_max``, ``n``, ``loglik`` (at the maximum),
      ``llr_exponential``, ``p_exponential``, ``llr_lognormal``,
      ``p_lognormal``. NaN where a row has fewer than two distinct values.
    """
    _check("n_boot", n_boot, 0, integer=True)
    _check("level", level, 0.0, 1.0, lo_open=True, hi_open=True)
    _check("seed", seed, 0, 2 ** 63 - 1, integer=True)
    packed, n = _compact(samples)
    if discrete and np.any(np.isfinite(packed) & (packed != np.round(packed))):
        raise JaxdigError("fit_power_laws: discrete samples must be integers")
    groups, width = packed.shape
    mask = np.arange(width)[None, :] < n[:, None]
    logx = np.log(np.where(mask, packed, 1.0))
    mean_log, log_min, log_max = _masked_stats(logx, mask)
    x_min = np.where(mask, packed, np.inf).min(axis=1)
    x_max = np.where(mask, packed, -np.inf).max(axis=1)
    degenerate = ~(log_max > log_min)
    phi = None
    if discrete:
        top = int(x_max[n > 0].max(initial=1.0))
        phi = np.log(np.arange(1, top + 1, dtype=float))
        k_min = np.where(degenerate, np.nan, np.round(x_min))
        k_max = np.where(degenerate, np.nan, np.round(x_max))
        alpha = _alpha_discrete(phi, mean_log, k_min, k_max, np.ones(groups))
        _, var, _ = _finite_moments(phi, -np.nan_to_num(alpha),
                                    np.nan_to_num(k_min, nan=1).astype(np.int64) - 1,
                                    np.nan_to_num(k_max, nan=1).astype(np.int64) - 1)
        u = np.full(groups, np.nan)
    else:
        alpha, u = _alpha_continuous(mean_log, log_min, log_max)
        var = (log_max - log_min) ** 2 * _var_frac(u)
    with np.errstate(invalid="ignore", divide="ignore"):
        se = 1.0 / np.sqrt(n * var)
    alpha = np.where(degenerate, np.nan, alpha)
    se = np.where(np.isfinite(alpha), se, np.nan)

    ci_low = np.full(groups, np.nan)
    ci_high = np.full(groups, np.nan)
    if n_boot > 0 and np.isfinite(alpha).any():
        rng = np.random.default_rng(seed)
        values, bmask = _bootstrap_stats(np.where(mask, packed, 1.0), n, n_boot, rng)
        b_mean, b_lo, b_hi = _masked_stats(np.log(values), bmask)
        if discrete:
            flat_deg = ~(b_hi > b_lo)
            kb_min = np.where(flat_deg, np.nan, np.round(np.exp(b_lo)))
            kb_max = np.where(flat_deg, np.nan, np.round(np.exp(b_hi)))
            boot = _alpha_discrete(phi, b_mean, kb_min, kb_max,
                                   np.broadcast_to(np.nan_to_num(alpha, nan=1.0)[:, None],
                                                   b_mean.shape))
        else:
            boot, _ = _alpha_continuous(b_mean, b_lo, b_hi)
        tail = 50.0 * (1.0 - level)
        with warnings.catch_warnings():  # rows whose every resample is degenerate
            warnings.simplefilter("ignore", RuntimeWarning)
            ci_low, ci_high = np.nanpercentile(boot, [tail, 100.0 - tail], axis=1)
        ci_low = np.where(np.isfinite(alpha), ci_low, np.nan)
        ci_high = np.where(np.isfinite(alpha), ci_high, np.nan)

    mask_l, pl, expo, logn = _loglik_rows(np.where(mask, packed, np.nan), n, alpha, u,
                                         discrete, phi)
    ok_rows = np.isfinite(alpha)
    loglik = np.where(ok_rows, np.where(mask_l, pl, 0.0).sum(axis=1), np.nan)
    llr_e, p_e = _vuong(pl - expo, mask_l & np.isfinite(expo))
    llr_l, p_l = _vuong(pl - logn, mask_l & np.isfinite(logn))
    tests = {"llr_exponential": llr_e, "p_exponential": p_e,
             "llr_lognormal": llr_l, "p_lognormal": p_l}
    return {"alpha": alpha, "se": se, "ci_low": ci_low, "ci_high": ci_high,
            "x_min": np.where(n > 0, x_min, np.nan), "x_max": np.where(n > 0, x_max, np.nan),
            "n": n, "loglik": loglik,
            **{key: np.where(ok_rows, value, np.nan) for key, value in tests.items()}}


def fit_power_law(sample: np.ndarray, *, discrete: bool = False, n_boot: int = 500,
                  level: float = 0.95, seed: int = 0) -> dict[str, float]:
    """:func:`fit_power_laws` for one 1-D sample; the entries as scalars."""
    row = np.asarray(sample, float).reshape(1, -1)
    return {key: value[0].item() for key, value in
            fit_power_laws(row, discrete=discrete, n_boot=n_boot, level=level, seed=seed).items()}


# ==========================================================================
# analyze
# ==========================================================================

def _scene_facts(ds: xr.Dataset) -> dict[str, Any]:
    scene = results.scene_of(ds)
    heading = np.array(scene.heading_vector)
    return {"name": scene.name, "diameter": scene.digger.diameter, "heading": heading,
            "periodic": scene.periodic, "scene_json": ds.attrs["scene_json"],
            "push_scale": scene.protocol.alpha_x * scene.protocol.sigma * scene.digger.diameter}


def _intervals(ev: xr.Dataset, heading: np.ndarray):
    """delta_L, delta_L_heading and delta_N_push [R, E-1] from the events."""
    pos = ev["event_position"].values
    n_push = ev["event_n_push"].values
    step = pos[:, 1:] - pos[:, :-1]
    delta_l = np.hypot(step[..., 0], step[..., 1])
    along = step @ heading
    delta_n = n_push[:, 1:] - n_push[:, :-1]
    return delta_l, along, delta_n


def _force_values(ds: xr.Dataset, force: str, until: int | None) -> np.ndarray:
    """f_R along x and y on the push bumps, [R, B, 2], NaN elsewhere."""
    valid = results.valid_bumps(ds).values
    kind = ds["bump_kind"].transpose("realisation", "bump").values
    if force == "abs":
        f = ds["resistance_abs"].transpose("realisation", "bump", "xy").values.astype(float)
    else:
        f = np.abs(ds["resistance_force"].transpose("realisation", "bump", "xy").values
                   .astype(float))
    keep = valid & (kind == results.BUMP_PUSH)
    if until is not None:
        ejected = np.where(valid, ds["n_ejected"].transpose("realisation", "bump").values, 0)
        before = np.cumsum(ejected, axis=1) - ejected
        keep &= before < until
    return np.where(keep[..., None], f, np.nan)


def _linear_binned(x: np.ndarray, n_bins: int, min_count: int):
    """Densities of values in [0, 1] on ``n_bins`` equal bins, rows [G, n]."""
    ok = np.isfinite(x) & (x >= 0)
    j = np.minimum(np.floor(np.where(ok, x, 0.0) * n_bins), n_bins - 1).astype(np.int64)
    groups = x.shape[0]
    flat = (np.arange(groups)[:, None] * n_bins + j)[ok]
    count = np.bincount(flat, minlength=groups * n_bins).reshape(groups, n_bins)
    n = ok.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        density = count * n_bins / n[:, None]
    centre = (np.arange(n_bins) + 0.5) / n_bins
    return centre, count, np.where(count >= min_count, density, np.nan)


def _row_max(x: np.ndarray) -> np.ndarray:
    """Largest finite value along the last axis; NaN for rows without one."""
    top = np.max(np.where(np.isfinite(x), x, -np.inf), axis=-1, initial=-np.inf)
    return np.where(np.isfinite(top), top, np.nan)


def _normalise_rows(x: np.ndarray) -> np.ndarray:
    """Each row divided by its largest value; negative and missing values
    become NaN, and so does a row whose largest value is 0."""
    top = _row_max(x)[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where((x >= 0) & (top > 0), x / top, np.nan)


def analyze(ds: xr.Dataset, *, bins_per_decade: float = 4.0, min_count: int = 1,
            force_bins: int = 20, force: str = "abs", force_until_ejections: int | None = None,
            include_start: bool = False, n_boot: int = 500, level: float = 0.95,
            seed: int = 0) -> xr.Dataset:
    """Per-realisation statistics of a run, the paper's fits and the MLE fits.

    The statistics are those of the module docstring; every parameter that
    changes them is stored in the result's attributes.

    Args:
      ds: a results dataset (from :func:`jaxdig.run` or :func:`jaxdig.load`).
      bins_per_decade: logarithmic bins per decade of the densities of
        Delta L / Delta L^max and Delta N / Delta N^max (> 0).
      min_count: bins with fewer values are not fitted (>= 1).
      force_bins: equal bins on [0, 1] of f_R / f_R^max (>= 2).
      force: ``"abs"`` (sums of |components| over contacts, the paper's f_R)
        or ``"net"`` (|net force| components).
      force_until_ejections: keep only pushes made before this many grains
        were ejected (None: all pushes).
      include_start: count the initial relaxed position as an event.
      n_boot: bootstrap resamples of the MLE confidence intervals (>= 0).
      level: confidence level of those intervals, in (0, 1).
      seed: seed of the bootstrap.

    Returns:
      A dataset (``jaxdig_kind = "analysis"``) with, per realisation:
      ``n_push_total``, ``n_eject_total``, ``n_events``, ``delta_L_max``,
      ``delta_N_max``, ``slope_delta_L(_se)``, ``slope_delta_N(_se)``,
      ``alpha_delta_L(_se)``, ``alpha_delta_L_ci (bound)``, the
      likelihood-ratio tests ``llr_delta_L_exponential`` /
      ``p_delta_L_exponential`` / ``..._lognormal`` (the same for N),
      ``slope_force(_se) (xy)``; per event ``delta_L``,
      ``delta_L_heading``, ``delta_N_push (realisation, event)``; the
      trajectory ``event_position (realisation, ejection, xy)``; the binned
      densities ``density_delta_L (realisation, bin_L)``,
      ``density_delta_N (realisation, bin_N)``, ``density_force
      (realisation, xy, force_bin)`` and ``density_force_pooled``; and the
      pooled values ``slope_delta_L_pooled`` (the paper's two extreme
      realisations, ``pooled_realisations_L``), ``alpha_delta_L_all`` (MLE on
      all realisations) and ``slope_force_pooled``.

    Raises:
      JaxdigError: a parameter is out of range or the dataset lacks a
        variable; one line that names it.
    """
    _check("bins_per_decade", bins_per_decade, 0.0, lo_open=True)
    _check("min_count", min_count, 1, integer=True)
    _check("force_bins", force_bins, 2, integer=True)
    if force not in ("abs", "net"):
        raise JaxdigError(f"force = {force!r}: must be 'abs' or 'net'")
    if force_until_ejections is not None:
        _check("force_until_ejections", force_until_ejections, 1, integer=True)
    _check("n_boot", n_boot, 0, integer=True)
    _check("level", level, 0.0, 1.0, lo_open=True, hi_open=True)
    _check("seed", seed, 0, 2 ** 63 - 1, integer=True)
    if not isinstance(ds, xr.Dataset):
        raise JaxdigError(f"ds: must be a jaxdig results dataset (jaxdig.run or jaxdig.load), "
                          f"got {type(ds).__name__}")
    _require(ds, REQUIRED)
    facts = _scene_facts(ds)
    realisation = ds["realisation"].values
    n_real = realisation.size

    ev = events(ds, include_start=include_start)
    delta_l, along, delta_n = _intervals(ev, facts["heading"])
    n_int = delta_l.shape[1]

    # the paper's log-binned fits
    norm_l = _normalise_rows(delta_l)
    norm_n = _normalise_rows(delta_n)
    l_max, n_max = _row_max(delta_l), _row_max(delta_n)
    dens_l = log_binned_density(norm_l, bins_per_decade=bins_per_decade, min_count=min_count)
    dens_n = log_binned_density(norm_n, bins_per_decade=bins_per_decade, min_count=min_count)
    fits = {}
    for key, dens in (("L", dens_l), ("N", dens_n)):
        lx = np.broadcast_to(np.log10(dens["centre"]), dens["density"].shape)
        with np.errstate(divide="ignore"):
            ly = np.log10(dens["density"])
        mask = np.isfinite(ly)
        own = line_fit(lx, ly, mask)
        pooled = pooled_extreme_fit(lx, ly, mask, own["slope"])
        fits[key] = (own, pooled)

    # maximum-likelihood fits, per realisation and on all realisations
    mle = {}
    for key, sample, discrete in (("L", delta_l, False), ("N", delta_n, True)):
        own = fit_power_laws(sample, discrete=discrete, n_boot=n_boot, level=level, seed=seed)
        every = fit_power_laws(sample.reshape(1, -1), discrete=discrete, n_boot=n_boot,
                               level=level, seed=seed + 1)
        mle[key] = (own, every)

    # resistance force on log-linear axes
    f = _force_values(ds, force, force_until_ejections)           # [R, B, 2]
    f_norm = _normalise_rows(np.moveaxis(f, 2, 1))                # [R, 2, B]
    centre_f, count_f, dens_f = _linear_binned(f_norm.reshape(n_real * 2, -1), force_bins,
                                               min_count)
    pooled_f = np.moveaxis(f_norm, 1, 0).reshape(2, -1)            # [2, R*B]
    _, count_fp, dens_fp = _linear_binned(pooled_f, force_bins, min_count)
    with np.errstate(divide="ignore"):
        ln_f, ln_fp = np.log(dens_f), np.log(dens_fp)
    cf = np.broadcast_to(centre_f, ln_f.shape)
    own_f = line_fit(cf, ln_f, np.isfinite(ln_f))
    pool_f = line_fit(np.broadcast_to(centre_f, ln_fp.shape), ln_fp, np.isfinite(ln_fp))

    per = ("realisation",)
    per_event = ("realisation", "event")

    def attrs(units, long_name, **extra):
        return {"units": units, "long_name": long_name, **extra}

    data = {
        "n_push_total": (per, ds["n_push_total"].values, attrs("1", "total pushes N_push^tot")),
        "n_eject_total": (per, ds["n_eject_total"].values,
                          attrs("1", "total grains ejected N_eject^tot")),
        "n_events": (per, ev["n_events"].values, attrs("1", "ejection events")),
        "event_bump": ev["event_bump"].variable,
        "event_n_push": ev["event_n_push"].variable,
        "event_position": ev["event_position"].variable,
        "delta_L": (per_event, delta_l, attrs("d_s", "distance between the relaxed digger "
                                                     "positions at consecutive ejection events")),
        "delta_L_heading": (per_event, along, attrs("d_s", "component of that displacement "
                                                           "along the digger's heading")),
        "delta_N_push": (per_event, delta_n, attrs("1", "pushes between consecutive ejection "
                                                        "events", comment="integer values; "
                                                                          "NaN padding")),
        "delta_L_max": (per, l_max, attrs("d_s", "largest Delta L of the realisation")),
        "delta_N_max": (per, n_max, attrs("1", "largest Delta N_push of the realisation")),
        "n_zero_delta_N": (per, (delta_n == 0).sum(axis=1).astype(np.int32),
                           attrs("1", "intervals with no push (left out of the Delta N fits)")),
        "density_delta_L": (("realisation", "bin_L"), dens_l["density"],
                            attrs("1", "density of Delta L / Delta L^max on logarithmic bins")),
        "count_delta_L": (("realisation", "bin_L"), dens_l["count"].astype(np.int32),
                          attrs("1", "values of Delta L / Delta L^max in the bin")),
        "density_delta_N": (("realisation", "bin_N"), dens_n["density"],
                            attrs("1", "density of Delta N / Delta N^max on logarithmic bins")),
        "count_delta_N": (("realisation", "bin_N"), dens_n["count"].astype(np.int32),
                          attrs("1", "values of Delta N / Delta N^max in the bin")),
        "density_force": (("realisation", "xy", "force_bin"),
                          dens_f.reshape(n_real, 2, force_bins),
                          attrs("1", "density of f_R / f_R^max")),
        "count_force": (("realisation", "xy", "force_bin"),
                        count_f.reshape(n_real, 2, force_bins).astype(np.int32),
                        attrs("1", "pushes with f_R / f_R^max in the bin")),
        "density_force_pooled": (("xy", "force_bin"), dens_fp,
                                 attrs("1", "density of f_R / f_R^max, all realisations")),
        "count_force_pooled": (("xy", "force_bin"), count_fp.astype(np.int32),
                               attrs("1", "pushes with f_R / f_R^max in the bin, all "
                                          "realisations")),
        "slope_force": (("realisation", "xy"), own_f["slope"].reshape(n_real, 2),
                        attrs("1", "slope of ln P against f_R / f_R^max")),
        "slope_force_se": (("realisation", "xy"), own_f["se"].reshape(n_real, 2),
                           attrs("1", "standard error of slope_force")),
        "intercept_force": (("realisation", "xy"), own_f["intercept"].reshape(n_real, 2),
                            attrs("1", "intercept of ln P against f_R / f_R^max")),
        "slope_force_pooled": (("xy",), pool_f["slope"],
                               attrs("1", "slope of ln P against f_R / f_R^max, all "
                                          "realisations")),
        "slope_force_pooled_se": (("xy",), pool_f["se"], attrs("1", "its standard error")),
        "intercept_force_pooled": (("xy",), pool_f["intercept"],
                                   attrs("1", "intercept of the pooled force fit")),
    }
    for key, what in (("L", "Delta L / Delta L^max"), ("N", "Delta N / Delta N^max")):
        own, pooled = fits[key]
        data[f"slope_delta_{key}"] = (per, own["slope"], attrs(
            "1", f"slope m of log10 P against log10 of {what} (the paper's fit)"))
        data[f"slope_delta_{key}_se"] = (per, own["se"], attrs("1", "standard error of the slope"))
        data[f"intercept_delta_{key}"] = (per, own["intercept"], attrs("1", "intercept of that "
                                                                           "line (log10 P)"))
        data[f"n_bins_fitted_{key}"] = (per, own["n"].astype(np.int32),
                                        attrs("1", "bins in the slope fit"))
        data[f"slope_delta_{key}_pooled"] = ((), pooled["slope"], attrs(
            "1", "slope of one line through the binned points of the realisations with the "
                 "smallest and largest slopes (Table I, parentheses)"))
        data[f"slope_delta_{key}_pooled_se"] = ((), pooled["se"], attrs("1", "its standard error"))
        data[f"intercept_delta_{key}_pooled"] = ((), pooled["intercept"],
                                                 attrs("1", "intercept of the pooled line"))
        rows = [realisation[r] if r >= 0 else -1 for r in pooled["rows"]]
        data[f"pooled_realisations_{key}"] = (("extreme",), np.array(rows, np.int32), attrs(
            "1", "realisations with the smallest and the largest slope"))
        own_mle, every = mle[key]
        kind = "discrete" if key == "N" else "continuous"
        name = "delta_L" if key == "L" else "delta_N"
        data[f"alpha_{name}"] = (per, own_mle["alpha"], attrs(
            "1", f"MLE exponent of a {kind} power law truncated to the realisation's range"))
        data[f"alpha_{name}_se"] = (per, own_mle["se"], attrs("1", "Fisher standard error"))
        data[f"alpha_{name}_ci"] = (("realisation", "bound"),
                                    np.stack([own_mle["ci_low"], own_mle["ci_high"]], axis=1),
                                    attrs("1", f"percentile bootstrap interval ({level:g})"))
        for alt in ("exponential", "lognormal"):
            data[f"llr_{name}_{alt}"] = (per, own_mle[f"llr_{alt}"], attrs(
                "1", f"log-likelihood ratio power law vs {alt} (> 0 favours the power law)"))
            data[f"p_{name}_{alt}"] = (per, own_mle[f"p_{alt}"],
                                       attrs("1", "Vuong's two-sided p-value"))
        data[f"alpha_{name}_all"] = ((), every["alpha"][0], attrs(
            "1", f"MLE exponent of a {kind} truncated power law, all realisations pooled"))
        data[f"alpha_{name}_all_se"] = ((), every["se"][0], attrs("1", "Fisher standard error"))
        data[f"alpha_{name}_all_ci"] = (("bound",), np.array([every["ci_low"][0],
                                                             every["ci_high"][0]]),
                                        attrs("1", f"percentile bootstrap interval ({level:g})"))
        data[f"x_range_{name}_all"] = (("bound",), np.array([every["x_min"][0],
                                                            every["x_max"][0]]),
                                       attrs("d_s" if key == "L" else "1",
                                             "range the pooled power law is truncated to"))
        for alt in ("exponential", "lognormal"):
            data[f"llr_{name}_all_{alt}"] = ((), every[f"llr_{alt}"][0], attrs(
                "1", f"log-likelihood ratio power law vs {alt}, all realisations"))
            data[f"p_{name}_all_{alt}"] = ((), every[f"p_{alt}"][0],
                                           attrs("1", "Vuong's two-sided p-value"))
    if "status" in ds:
        data["status"] = ds["status"].variable
    if "travel" in ds:
        data["travel"] = (per, ds["travel"].values, attrs("d_s", "final displacement of the "
                                                                 "digger along its heading"))

    coords = {
        "realisation": ("realisation", realisation),
        "event": ("event", np.arange(n_int, dtype=np.int32),
                  {"long_name": "interval between ejection events k and k+1"}),
        "ejection": ("ejection", ev["ejection"].values),
        "xy": ("xy", np.array(["x", "y"])),
        "bound": ("bound", np.array(["low", "high"])),
        "extreme": ("extreme", np.array(["smallest", "largest"])),
        "bin_L": ("bin_L", dens_l["centre"], {"long_name": "geometric bin centre of "
                                                           "Delta L / Delta L^max"}),
        "bin_N": ("bin_N", dens_n["centre"], {"long_name": "geometric bin centre of "
                                                           "Delta N / Delta N^max"}),
        "force_bin": ("force_bin", centre_f, {"long_name": "bin centre of f_R / f_R^max"}),
    }
    out = xr.Dataset(data, coords=coords)
    out.attrs = {
        "jaxdig_kind": "analysis", "jaxdig_format": ANALYSIS_FORMAT,
        "scene_name": facts["name"], "scene_json": facts["scene_json"],
        "digger_diameter": float(facts["diameter"]), "push_scale": float(facts["push_scale"]),
        "bins_per_decade": float(bins_per_decade), "min_count": int(min_count),
        "force_bins": int(force_bins), "force": force,
        "force_until_ejections": -1 if force_until_ejections is None
        else int(force_until_ejections),
        "include_start": int(bool(include_start)), "n_boot": int(n_boot), "level": float(level),
        "seed": int(seed), "realisations": int(n_real),
        "source_title": str(ds.attrs.get("title", "")),
    }
    return out


# ==========================================================================
# files
# ==========================================================================

def save(analysis: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write an analysis dataset to netCDF, atomically (as :func:`jaxdig.results.save`)."""
    return results.save(analysis, path)


def open_dataset(path: str | os.PathLike) -> xr.Dataset:
    """Read a jaxdig results file or analysis file.

    Raises:
      JaxdigError: the file is missing, unreadable, or neither kind; one line
        that names the file.
    """
    path = Path(path)
    ds = results.read_netcdf(path, "file", "netCDF file")
    kind = ds.attrs.get("jaxdig_kind")
    if kind == "results":
        ds = results.check_results(ds, path)
        missing = [n for n in REQUIRED if n not in ds.variables]
        if missing:
            raise JaxdigError(f"{path}: results file lacks {', '.join(missing)}")
        try:
            results.scene_of(ds)
        except (JaxdigError, SceneError) as exc:
            raise JaxdigError(f"{path}: {' '.join(str(exc).split())}") from None
        return ds
    if kind == "analysis":
        fmt = ds.attrs.get("jaxdig_format")
        if not isinstance(fmt, Integral) or not 1 <= fmt <= ANALYSIS_FORMAT:
            raise JaxdigError(f"{path}: analysis format {fmt!r} is not readable by this "
                              f"jaxdig (reads 1 to {ANALYSIS_FORMAT})")
        return ds
    raise JaxdigError(f"{path}: not a jaxdig results or analysis file (jaxdig_kind is "
                      f"{kind!r})")


def load(path: str | os.PathLike) -> xr.Dataset:
    """Read an analysis file written by :func:`save`."""
    ds = open_dataset(path)
    if ds.attrs.get("jaxdig_kind") != "analysis":
        raise JaxdigError(f"{path}: a results file, not an analysis file")
    return ds


# ==========================================================================
# Table I
# ==========================================================================

def _mean_sd(values) -> tuple[float, float]:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan


def _as_analysis(ds: xr.Dataset, options: Mapping[str, Any]) -> xr.Dataset:
    if ds.attrs.get("jaxdig_kind") == "analysis":
        return ds
    return analyze(ds, **options)


def table(datasets: Sequence[xr.Dataset] | Mapping[str, xr.Dataset],
          **options) -> xr.Dataset:
    """Table I's columns for any number of scenes.

    Args:
      datasets: results or analysis datasets, one per scene (a mapping gives
        the row labels; otherwise the scene names label the rows, numbered
        when repeated).
      **options: passed to :func:`analyze` for results datasets.

    Returns:
      A dataset over ``scene``: ``realisations``; mean and sample standard
      deviation (``_mean``, ``_sd``) over realisations of ``n_eject_total``,
      ``n_push_total``, ``delta_L_max`` (in D_d), ``delta_N_max``,
      ``m_delta_L`` and ``m_delta_N`` (the paper's slopes; realisations
      without a slope are left out and ``m_*_count`` says how many remain),
      the pooled slopes ``m_delta_L_pooled``, ``m_delta_N_pooled``, the MLE
      exponents on all realisations ``alpha_delta_L``, ``alpha_delta_N``
      with their intervals (``_low``, ``_high``); and the paper's values as
      ``paper_*`` (NaN for scenes that are not in Table I).
    """
    if isinstance(datasets, xr.Dataset):
        raise JaxdigError("datasets: must be a list (or a mapping) of datasets, one per scene, "
                          "got one dataset")
    items = list(datasets.values() if isinstance(datasets, Mapping) else datasets)
    for ds in items:
        if not isinstance(ds, xr.Dataset):
            raise JaxdigError(f"datasets: each must be a jaxdig results or analysis dataset, "
                              f"got {type(ds).__name__}")
    if isinstance(datasets, Mapping):
        labels = [str(k) for k in datasets]
    else:
        names = []
        for ds in items:
            names.append(ds.attrs.get("scene_name") or _scene_name(ds))
        labels = []
        for i, name in enumerate(names):
            repeats = names[:i].count(name)
            labels.append(name if repeats == 0 else f"{name}#{repeats + 1}")
    if not items:
        raise JaxdigError("table: no datasets given")
    analyses = [_as_analysis(ds, options) for ds in items]
    rows: dict[str, list] = {}

    def put(name, value):
        rows.setdefault(name, []).append(value)

    for a in analyses:
        d_d = float(a.attrs["digger_diameter"])
        put("scene_name", str(a.attrs.get("scene_name", "")))
        put("realisations", int(a.sizes["realisation"]))
        for col, values in (("n_eject_total", a["n_eject_total"].values),
                            ("n_push_total", a["n_push_total"].values),
                            ("delta_L_max", a["delta_L_max"].values / d_d),
                            ("delta_N_max", a["delta_N_max"].values),
                            ("m_delta_L", a["slope_delta_L"].values),
                            ("m_delta_N", a["slope_delta_N"].values)):
            mean, sd = _mean_sd(values)
            put(f"{col}_mean", mean)
            put(f"{col}_sd", sd)
        for key in ("L", "N"):
            put(f"m_delta_{key}_count", int(np.isfinite(a[f"slope_delta_{key}"].values).sum()))
            put(f"m_delta_{key}_pooled", float(a[f"slope_delta_{key}_pooled"]))
            put(f"alpha_delta_{key}", float(a[f"alpha_delta_{key}_all"]))
            low, high = a[f"alpha_delta_{key}_all_ci"].values
            put(f"alpha_delta_{key}_low", float(low))
            put(f"alpha_delta_{key}_high", float(high))
        paper = PAPER_TABLE_I.get(str(a.attrs.get("scene_name", "")), {})
        for col in ("n_eject_total", "n_push_total", "delta_L_max", "delta_N_max",
                    "m_delta_L", "m_delta_N"):
            value = paper.get(col, (None, None, None))
            put(f"paper_{col}_mean", math.nan if value[0] is None else value[0])
            put(f"paper_{col}_sd", math.nan if value[1] is None else value[1])
            if col.startswith("m_"):
                put(f"paper_{col}_pooled", value[2] if len(value) > 2 and value[2] is not None
                    else math.nan)

    units = {"delta_L_max_mean": "D_d", "delta_L_max_sd": "D_d",
             "paper_delta_L_max_mean": "D_d", "paper_delta_L_max_sd": "D_d"}
    data = {}
    for name, values in rows.items():
        data[name] = (("scene",), np.array(values), {"units": units.get(name, "1")})
    out = xr.Dataset(data, coords={"scene": ("scene", np.array(labels))})
    out.attrs = {"jaxdig_kind": "table", "sd": "sample standard deviation (ddof 1)",
                 "paper_realisations": PAPER_REALISATIONS}
    return out


def _scene_name(ds: xr.Dataset) -> str:
    try:
        return results.scene_of(ds).name
    except (JaxdigError, SceneError):
        return "unknown"


def _pm(mean, sd, digits, suffix=""):
    if not np.isfinite(mean):
        return "-"
    text = f"{mean:.{digits}f}"
    if np.isfinite(sd):
        text += f" ± {sd:.{digits}f}"
    return text + suffix


def _slope_cell(mean, sd, pooled):
    text = _pm(mean, sd, 2)
    if np.isfinite(pooled):
        text += f" ({pooled:.2f})"
    return text


def _alpha_cell(alpha, low, high):
    if not np.isfinite(alpha):
        return "-"
    if np.isfinite(low) and np.isfinite(high):
        return f"{alpha:.2f} [{low:.2f}, {high:.2f}]"
    return f"{alpha:.2f}"


_HEADERS = ("scene", "source", "R", "N_eject^tot", "N_push^tot", "ΔL^max", "ΔN_push^max",
            "m_ΔL", "m_ΔN", "α_ΔL (MLE)", "α_ΔN (MLE)")


def _table_rows(tab: xr.Dataset, paper: bool) -> list[tuple[str, ...]]:
    rows = []
    for i, label in enumerate(tab["scene"].values):
        v = {name: tab[name].values[i] for name in tab.data_vars}
        rows.append((str(label), "jaxdig", str(int(v["realisations"])),
                     _pm(v["n_eject_total_mean"], v["n_eject_total_sd"], 1),
                     _pm(v["n_push_total_mean"], v["n_push_total_sd"], 1),
                     _pm(v["delta_L_max_mean"], v["delta_L_max_sd"], 2, " D_d"),
                     _pm(v["delta_N_max_mean"], v["delta_N_max_sd"], 1),
                     _slope_cell(v["m_delta_L_mean"], v["m_delta_L_sd"], v["m_delta_L_pooled"]),
                     _slope_cell(v["m_delta_N_mean"], v["m_delta_N_sd"], v["m_delta_N_pooled"]),
                     _alpha_cell(v["alpha_delta_L"], v["alpha_delta_L_low"],
                                 v["alpha_delta_L_high"]),
                     _alpha_cell(v["alpha_delta_N"], v["alpha_delta_N_low"],
                                 v["alpha_delta_N_high"])))
        if paper and np.isfinite(v["paper_n_push_total_mean"]):
            eject = (f"{v['paper_n_eject_total_mean']:.0f}" if not
                     np.isfinite(v["paper_n_eject_total_sd"]) else
                     _pm(v["paper_n_eject_total_mean"], v["paper_n_eject_total_sd"], 1))
            rows.append((str(label), "paper", str(PAPER_REALISATIONS), eject,
                         _pm(v["paper_n_push_total_mean"], v["paper_n_push_total_sd"], 1),
                         _pm(v["paper_delta_L_max_mean"], v["paper_delta_L_max_sd"], 2, " D_d"),
                         _pm(v["paper_delta_N_max_mean"], v["paper_delta_N_max_sd"], 1),
                         _slope_cell(v["paper_m_delta_L_mean"], v["paper_m_delta_L_sd"],
                                     v["paper_m_delta_L_pooled"]),
                         _slope_cell(v["paper_m_delta_N_mean"], v["paper_m_delta_N_sd"],
                                     v["paper_m_delta_N_pooled"]),
                         "-", "-"))
    return rows


def render_table(tab: xr.Dataset, *, markdown: bool = True, paper: bool = True) -> str:
    """Table I as text: Markdown (default) or aligned plain columns.

    Each scene's row (mean ± sample sd over realisations; the pooled slope in
    parentheses; the MLE exponents on all realisations with their bootstrap
    interval; the paper's m corresponds to -α) is followed, for the paper's
    four scenes, by the paper's row when ``paper`` is true.
    """
    if not isinstance(tab, xr.Dataset) or tab.attrs.get("jaxdig_kind") != "table":
        kind = tab.attrs.get("jaxdig_kind") if isinstance(tab, xr.Dataset) else type(tab).__name__
        raise JaxdigError(f"tab: must be the dataset of analysis.table(...), got {kind!r}")
    rows = _table_rows(tab, paper)
    if markdown:
        lines = ["| " + " | ".join(_HEADERS) + " |",
                 "| " + " | ".join("---" for _ in _HEADERS) + " |"]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines) + "\n"
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(_HEADERS)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*_HEADERS).rstrip(), fmt.format(*("-" * w for w in widths)).rstrip()]
    lines += [fmt.format(*row).rstrip() for row in rows]
    return "\n".join(lines) + "\n"


#: Table I's columns that have error bars, in order, with their headers
COMPARED = (("n_eject_total", "N_eject^tot"), ("n_push_total", "N_push^tot"),
            ("delta_L_max", "ΔL^max (D_d)"), ("delta_N_max", "ΔN_push^max"),
            ("m_delta_L", "m_ΔL"), ("m_delta_N", "m_ΔN"))


def paper_comparison(tab: xr.Dataset) -> xr.Dataset:
    """Each scene of a :func:`table` against the paper's Table I, column by
    column.

    For every column of :data:`COMPARED`: the difference of the means in
    units of the combined standard error of the two means, ``z = (m_ours -
    m_paper) / sqrt(sd_ours^2 / R_ours + sd_paper^2 / R_paper)`` (the paper
    has ``R_paper`` = 10 realisations; a column without a paper sd, such as
    the walled 0.762 row's N_eject^tot of exactly 50, uses ours alone), and
    whether our mean lies within the paper's error bar, ``|m_ours - m_paper|
    <= sd_paper`` (without a paper sd: equal to its value). The pooled
    slopes have no error bars; both values are kept. Scenes not in Table I
    are NaN.

    Returns:
      A dataset over ``(scene, column)``: ``ours_mean``, ``ours_sd``,
      ``paper_mean``, ``paper_sd``, ``z``, ``within``; over ``scene``:
      ``within_count`` (columns within the paper's error bars) and
      ``m_delta_L_pooled``, ``m_delta_N_pooled``, ``paper_m_delta_L_pooled``,
      ``paper_m_delta_N_pooled``.
    """
    if not isinstance(tab, xr.Dataset) or tab.attrs.get("jaxdig_kind") != "table":
        kind = tab.attrs.get("jaxdig_kind") if isinstance(tab, xr.Dataset) else type(tab).__name__
        raise JaxdigError(f"tab: must be the dataset of analysis.table(...), got {kind!r}")
    cols = [c for c, _ in COMPARED]
    get = lambda pre, suf: np.stack([tab[f"{pre}{c}_{suf}"].values.astype(float) for c in cols], 1)
    om, osd = get("", "mean"), get("", "sd")
    pm, psd = get("paper_", "mean"), get("paper_", "sd")
    r_ours = tab["realisations"].values.astype(float)[:, None]
    var = np.where(np.isfinite(osd), osd ** 2, 0.0) / r_ours \
        + np.where(np.isfinite(psd), psd ** 2, 0.0) / PAPER_REALISATIONS
    diff = om - pm
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(var > 0, diff / np.sqrt(var), np.where(diff == 0, 0.0, np.sign(diff) * np.inf))
    z = np.where(np.isfinite(pm) & np.isfinite(om), z, np.nan)
    within = np.where(np.isfinite(psd), np.abs(diff) <= psd, diff == 0) & np.isfinite(pm)
    dims = ("scene", "column")
    out = xr.Dataset(
        {"ours_mean": (dims, om), "ours_sd": (dims, osd), "paper_mean": (dims, pm),
         "paper_sd": (dims, psd), "z": (dims, z), "within": (dims, within),
         "within_count": (("scene",), within.sum(axis=1).astype(int))},
        coords={"scene": tab["scene"].values, "column": cols})
    for key in ("L", "N"):
        out[f"m_delta_{key}_pooled"] = (("scene",), tab[f"m_delta_{key}_pooled"].values)
        out[f"paper_m_delta_{key}_pooled"] = (("scene",), tab[f"paper_m_delta_{key}_pooled"].values)
    out.attrs = {"jaxdig_kind": "paper_comparison", "paper_realisations": PAPER_REALISATIONS,
                 "z": "(ours - paper) / sqrt(sd_ours^2 / R_ours + sd_paper^2 / R_paper)",
                 "within": "|ours - paper| <= the paper's sd (its value, where it has none)"}
    return out


def render_comparison(cmp: xr.Dataset) -> str:
    """:func:`paper_comparison` as a Markdown table: per scene and column,
    ours, the paper's, and z (bold within the paper's error bar), then the
    count of columns within the error bars and the pooled slopes."""
    if not isinstance(cmp, xr.Dataset) or cmp.attrs.get("jaxdig_kind") != "paper_comparison":
        raise JaxdigError("cmp: must be the dataset of analysis.paper_comparison(...)")
    heads = ["scene"] + [h for _, h in COMPARED] + ["within", "pooled m_ΔL, m_ΔN (ours / paper)"]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for i, label in enumerate(cmp["scene"].values):
        cells = [str(label)]
        for j, (col, _) in enumerate(COMPARED):
            digits = 2 if col.startswith(("m_", "delta_L")) else 0 if col == "n_push_total" else 1
            z = float(cmp.z.values[i, j])
            ours = _pm(cmp.ours_mean.values[i, j], cmp.ours_sd.values[i, j], digits)
            paper = _pm(cmp.paper_mean.values[i, j], cmp.paper_sd.values[i, j], digits)
            zt = "-" if not np.isfinite(z) and np.isnan(z) else f"{z:+.1f}"
            zt = f"**{zt}**" if bool(cmp.within.values[i, j]) else zt
            cells.append(f"{ours} / {paper} (z {zt})")
        cells.append(f"{int(cmp.within_count.values[i])} of {len(COMPARED)}")
        pooled = lambda k: (f"{float(cmp[f'm_delta_{k}_pooled'].values[i]):.2f} / "
                            f"{float(cmp[f'paper_m_delta_{k}_pooled'].values[i]):.2f}")
        cells.append(f"{pooled('L')}; {pooled('N')}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def pace(ds: xr.Dataset, step: float = 0.1, *, slow_factor: float = 2.0,
         lead_steps: int = 3) -> tuple[list[np.ndarray], np.ndarray]:
    """Where along its way the digger slows (the paper's Fig. 8c: the walled
    digger slows as it nears the far wall).

    Per realisation, the pushes it took to pass each ``step`` D_d of travel
    along the heading (first passage of the relaxed position), and the
    travel (D_d) at the end of the first step whose pushes exceed
    ``slow_factor`` times their mean over the first ``lead_steps`` steps
    (NaN: it never slowed so, or travelled too little to tell).

    Returns:
      ``(pushes per step [one array per realisation], slows_at [R])``.
    """
    _check("step", step, 0.0, math.inf, lo_open=True)
    _check("slow_factor", slow_factor, 1.0)
    _check("lead_steps", lead_steps, 1, integer=True)
    _require(ds, ("n_bumps", "digger_position", "n_push", "initial_digger_position"))
    scene = results.scene_of(ds)
    d_d = scene.digger.diameter
    e = np.asarray(scene.heading_vector)
    start = ds["initial_digger_position"].values
    per_step, slows = [], []
    for r in range(ds.sizes["realisation"]):
        n = int(ds["n_bumps"].values[r])
        x = (ds["digger_position"].values[r, :n] - start[r]) @ e / d_d
        pushes = ds["n_push"].values[r, :n]
        marks = np.arange(1, int(math.floor(max(float(np.max(x)), 0.0) / step + 1e-9)) + 1) * step
        passed = np.array([int(pushes[np.argmax(x >= m - 1e-9)]) for m in marks], dtype=np.int64)
        per = np.diff(np.concatenate([[0], passed]))
        per_step.append(per)
        slow = math.nan
        if per.size > lead_steps:
            base = per[:lead_steps].mean()
            late = np.flatnonzero(per[lead_steps:] > slow_factor * base)
            if late.size:
                slow = float(marks[lead_steps + late[0]])
        slows.append(slow)
    return per_step, np.array(slows)


# --------------------------------------------------------------------------
# samples for comparing runs
# --------------------------------------------------------------------------

def milestones(ds, marks=(0.2, 0.4, 0.6, 0.8, 1.0)) -> list[dict]:
    """Per realisation: the first bump whose relaxed digger has travelled
    each mark (in D_d) along x, None if it never did; the furthest travel;
    the first bump within 1e-3 D_d of it, and the ejection events before
    that bump."""
    diameter = float(ds.attrs["scene.digger.diameter"])
    rows = []
    for r in range(ds.sizes["realisation"]):
        one = ds.isel(realisation=r)
        n = int(one.n_bumps)
        x = (one.digger_position.values[:n, 0] - float(one.initial_digger_position[0])) / diameter
        reached = {m: (int(np.argmax(x >= m)) if np.any(x >= m) else None) for m in marks}
        near = int(np.argmax(x >= x.max() - 1e-3))
        rows.append({"realisation": int(one.realisation), "bumps": n, "stop": one.stop_reason.item(),
                     "reached": reached, "furthest": float(x.max()), "bump_near_furthest": near,
                     "events_before_furthest": int(np.sum(one.bump_kind.values[:near] == 1))})
    return rows


def push_samples(ds, bumps: int | None = None):
    """Per-push advance along the heading and Delta N samples, one array per
    realisation each; ejections and pushes in all. With ``bumps``: of each
    realisation's first ``bumps`` bumps only (bump 0, the first relaxation,
    included, as ``stop.max_bumps`` counts them), ejections and pushes then
    counted from those bumps' records: what a run to ``bumps`` bumps gives.
    (Two relaxers, or two settings, compare by these samples:
    ``benchmarks/statistics_agreement.py``, with :func:`permutation_ks`.)"""
    kind = ds.bump_kind.values
    pos = ds.digger_position.values
    if bumps is not None:
        if np.any(ds.n_bumps.values < bumps):
            raise JaxdigError(f"bumps = {bumps}: more than a realisation of this run has "
                              f"({int(ds.n_bumps.min())})")
        kind, pos = kind[:, :bumps], pos[:, :bumps]
    heading = np.asarray(results.scene_of(ds).heading_vector)
    adv, dn = [], []
    for r in range(kind.shape[0]):
        ok = kind[r] >= 0
        k, x = kind[r][ok], pos[r][ok] @ heading
        pushes = np.nonzero(k == 0)[0]
        pushes = pushes[pushes > 0]
        adv.append(x[pushes] - x[pushes - 1])
        events = np.nonzero(k == 1)[0]
        n_push = np.cumsum(k == 0)
        dn.append(np.diff(n_push[events]) if len(events) > 1 else np.zeros(0, np.int64))
    if bumps is None:
        return adv, dn, int(np.sum(ds.n_eject_total.values)), int(np.sum(ds.n_push_total.values))
    ejected = ds.n_ejected.values[:, :bumps]
    return adv, dn, int(np.sum(np.where(kind == 1, ejected, 0))), int(np.sum(kind == 0))


def permutation_ks(a: list, b: list, max_masks: int = 4096, seed: int = 0) -> float:
    """p-value of the pooled two-sample KS statistic under a paired
    permutation of whole realisations.

    The pushes of one realisation are not independent samples: the digger's
    surroundings change slowly, and once two relaxers' trajectories have
    drifted apart (after some tens to hundreds of pushes) each realisation
    follows a path of its own, with its own spread of advances. The plain KS
    test on the pooled pushes treats ~20,000 correlated pushes as
    independent and reads such between-realisation scatter as a difference
    of relaxers. Under the null hypothesis (the relaxer does not matter)
    realisation r's run with one relaxer and with the other are
    exchangeable, so the statistic is recomputed with every subset of
    realisations swapped between the two runs (all 2^R subsets for R <= 12,
    else ``max_masks`` random ones); p is the share of swaps whose statistic
    is at least the observed one. A subset and its complement give the same
    two pools with their roles exchanged, and the KS statistic is symmetric,
    so the exhaustive count runs over the 2^(R-1) subsets that keep the last
    realisation in place (the same p)."""
    from scipy.stats import ks_2samp

    r = len(a)
    if r != len(b) or r == 0 or not sum(x.size for x in a) or not sum(x.size for x in b):
        return float("nan")
    if r <= 12:
        masks = np.array([[(m >> k) & 1 for k in range(r)] for m in range(1 << (r - 1))], bool)
    else:
        masks = np.random.default_rng(seed).random((max_masks, r)) < 0.5
    stats = []
    for m in masks:
        x = np.concatenate([b[k] if m[k] else a[k] for k in range(r)])
        y = np.concatenate([a[k] if m[k] else b[k] for k in range(r)])
        stats.append(ks_2samp(x, y).statistic if x.size and y.size else 0.0)
    stats = np.asarray(stats)
    return float(np.mean(stats >= stats[0] - 1e-12))  # mask 0: the observed split
