"""The realisation-level permutation KS test of
``benchmarks/statistics_agreement.py`` (no JAX: plain samples)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.stats import ks_2samp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from statistics_agreement import permutation_ks  # noqa: E402


def _walks(rng, scales, n=400):
    """One correlated sample per realisation: an AR(1) series (the slowly
    changing surroundings of a digger) with a realisation's own spread."""
    out = []
    for s in scales:
        x = np.zeros(n)
        for t in range(1, n):
            x[t] = 0.95 * x[t - 1] + rng.normal(0.0, s)
        out.append(x)
    return out


def test_identical_runs_are_not_distinguished():
    rng = np.random.default_rng(1)
    a = _walks(rng, np.ones(8))
    assert permutation_ks(a, [x.copy() for x in a]) == 1.0


def test_a_shift_in_every_realisation_is_found():
    # every realisation of run b is shifted: only the observed split and its
    # mirror image reach the observed statistic, p = 2 / 2^R
    rng = np.random.default_rng(2)
    a = [rng.normal(0.0, 1.0, 300) for _ in range(8)]
    b = [rng.normal(0.8, 1.0, 300) for _ in range(8)]
    assert permutation_ks(a, b) == 2 / 2 ** 8


def test_scatter_between_realisations_is_not_a_difference():
    # both runs draw realisations from the same law, with spreads that differ
    # between realisations (as once trajectories have drifted apart): the
    # pooled KS test on ~3,200 correlated samples calls them different, the
    # permutation of whole realisations does not
    rng = np.random.default_rng(3)
    scales = rng.uniform(0.3, 2.0, 8)
    a = _walks(rng, scales)
    b = _walks(rng, scales * np.where(np.arange(8) == 7, 0.4, 1.0))
    pooled = ks_2samp(np.concatenate(a), np.concatenate(b)).pvalue
    perm = permutation_ks(a, b)
    assert pooled < 1e-3
    assert perm > 0.05


def test_unpaired_or_empty_runs_give_nan():
    a = [np.arange(5.0)] * 3
    assert np.isnan(permutation_ks(a, a[:2]))
    assert np.isnan(permutation_ks([np.zeros(0)] * 3, a))
