"""Power-law fits: least squares on the paper's log-binned densities (its
slopes m and the pooled slope of Table I's parentheses), and truncated
power laws by maximum likelihood, with bootstrap intervals and
likelihood-ratio tests against exponential and lognormal alternatives
(:mod:`jaxdig.analysis` says how)."""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from scipy import optimize, special

from jaxdig.analysis._inputs import check_number
from jaxdig.errors import JaxdigError

__all__ = ["line_fit", "log_binned_density", "pooled_extreme_fit", "fit_power_laws", "fit_power_law"]

_ALPHA_BOUND = 30.0  # |alpha| of the discrete fit is searched within this bound
_CHUNK = 2_000_000   # elements per block in the discrete-support sums
# the lognormal alternatives' two-parameter fits (a simplex: no gradients needed)
_SIMPLEX = {"xatol": 1e-7, "fatol": 1e-9, "maxiter": 2000}


# ==========================================================================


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
    check_number("bins_per_decade", bins_per_decade, 0.0, lo_open=True)
    check_number("min_count", min_count, 1, integer=True)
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
    check_number("n_boot", n_boot, 0, integer=True)
    check_number("level", level, 0.0, 1.0, lo_open=True, hi_open=True)
    check_number("seed", seed, 0, 2 ** 63 - 1, integer=True)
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
