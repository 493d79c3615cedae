"""The realisation-level permutation KS test (``jaxdig.analysis.compare.permutation_ks``,
which ``benchmarks/statistics_agreement.py`` applies) and the push samples' cut of a run to its first bumps (no JAX: plain samples and a
hand-made record)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.stats import ks_2samp

from jaxdig.analysis.compare import permutation_ks, push_samples as observables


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


def test_observables_of_the_first_bumps():
    """``observables(ds, bumps)``: what a run to ``bumps`` bumps gives, from
    a longer run's records. One realisation, bumps 0..7 of kinds relax,
    push, push, eject (2 grains), push, push, eject (1), push, the digger
    advancing 1, 2, ... along x: cut at 5 bumps, the pushes are bumps 1, 2
    and 4 (advances 1, 2, 4), one ejection event (no Delta N), 2 grains,
    3 pushes; the whole run has Delta N = 2 and its totals from the
    counters."""
    from jaxdig import results
    from jaxdig.scene import preset
    from jaxdig.status import Status

    bumps = 8
    sizes = {"realisation": 1, "bump": bumps, "grain": 4, "slot": 2, "xy": 2}
    record = {"realisation": np.arange(1)}
    for name, (dims, dtype, *_rest) in results.VARIABLES.items():
        record[name] = np.zeros([sizes[d] for d in dims], dtype)
    record["bump_kind"][0] = [2, 0, 0, 1, 0, 0, 1, 0]
    record["n_ejected"][0] = [0, 0, 0, 2, 0, 0, 1, 0]
    x = np.cumsum(np.arange(bumps, dtype=float))
    record["digger_position"][0] = np.stack([x, np.zeros(bumps)], axis=1)
    record["n_bumps"][:] = bumps
    record["n_eject_total"][:] = 3
    record["n_push_total"][:] = 5
    record["status"][:] = Status.MAX_BUMPS
    ds = results.to_dataset(record, preset("tiny"), seed=0)

    adv, dn, ejected, pushes = observables(ds, 5)
    assert adv[0].tolist() == [1.0, 2.0, 4.0] and dn[0].size == 0
    assert (ejected, pushes) == (2, 3)
    adv, dn, ejected, pushes = observables(ds)
    assert adv[0].tolist() == [1.0, 2.0, 4.0, 5.0, 7.0] and dn[0].tolist() == [2]
    assert (ejected, pushes) == (3, 5)
