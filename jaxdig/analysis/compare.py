"""Comparing runs: where along its way the digger slows, when it passed
marks of travel, the per-push samples two relaxers (or two settings) are
compared by, and a permutation test over whole realisations. Benchmarks
and scripts use these; the paper's statistics are in
:mod:`~jaxdig.analysis.observables`."""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from jaxdig import results
from jaxdig.analysis._inputs import check_number, require
from jaxdig.errors import JaxdigError

__all__ = ["pace", "milestones", "push_samples", "permutation_ks"]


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
    check_number("step", step, 0.0, math.inf, lo_open=True)
    check_number("slow_factor", slow_factor, 1.0)
    check_number("lead_steps", lead_steps, 1, integer=True)
    require(ds, ("n_bumps", "digger_position", "n_push", "initial_digger_position"))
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
