"""jaxdig.analysis on hand-made datasets with known answers (no simulation):
the event intervals, the paper's log-binned fits and pooled-slope rule, the
maximum-likelihood exponents and their tests, resistance-force slopes,
Table I and the analysis files."""

import math

import numpy as np
import pytest
import xarray as xr
from scipy import optimize, stats

from jaxdig import analysis, results
from jaxdig.analysis import compare
from jaxdig.errors import JaxdigError
from jaxdig.scene import preset

PUSH, EJECT, INITIAL = results.BUMP_PUSH, results.BUMP_EJECTION, results.BUMP_INITIAL


# --------------------------------------------------------------------------
# hand-made results datasets (also used by test_plots.py)
# --------------------------------------------------------------------------

def make_results(kinds, positions, *, scene=None, n_ejected=None, forces=None, n_grains=8,
                 seed=0):
    """A results dataset (the engine's layout, via results.to_dataset) from
    prescribed bumps.

    Args:
      kinds: per realisation, the bump kinds (bump 0 must be INITIAL).
      positions: per realisation, [B_r, 2] relaxed digger positions.
      n_ejected: per realisation, grains captured per bump (default: 1 on
        ejection bumps).
      forces: per realisation, [B_r, 2] resistance_abs on push bumps (default
        ones); resistance_force is set to the same values.
    """
    scene = scene or preset("tiny")
    rng = np.random.default_rng(seed)
    n_real = len(kinds)
    n_bumps = np.array([len(k) for k in kinds])
    size = int(n_bumps.max())
    slots = 2

    def padded(shape, fill, dtype):
        return np.full((n_real, size, *shape), fill, dtype)

    kind = padded((), -1, np.int8)
    pos = padded((2,), np.nan, float)
    eject = padded((), -1, np.int32)
    grains = padded((slots,), -1, np.int32)
    n_push = padded((), -1, np.int32)
    f_abs = padded((2,), np.nan, float)
    push = padded((2,), np.nan, float)
    eject_count = np.zeros((n_real, n_grains), np.int32)
    for r in range(n_real):
        k = np.asarray(kinds[r], np.int8)
        b = k.size
        kind[r, :b] = k
        pos[r, :b] = positions[r]
        e = (np.asarray(n_ejected[r], np.int32) if n_ejected is not None
             else (k == EJECT).astype(np.int32))
        eject[r, :b] = e
        n_push[r, :b] = np.cumsum(k == PUSH)
        f = np.ones((b, 2)) if forces is None else np.asarray(forces[r], float)
        f_abs[r, :b] = np.where((k == PUSH)[:, None], f, np.nan)
        push[r, :b] = np.where((k == PUSH)[:, None], [[0.1, 0.0]], 0.0)
        ejected_at = np.flatnonzero(e > 0)
        for i, bump in enumerate(ejected_at):  # grain (i mod N) is ejected at the i-th event
            grains[r, bump, 0] = i % n_grains
            eject_count[r, i % n_grains] += 1
    initial = rng.uniform(0, 10, (n_real, n_grains, 2))
    record = {
        "realisation": np.arange(n_real),
        "status": np.full(n_real, 12), "n_bumps": n_bumps,
        "digger_position": pos, "bump_kind": kind, "n_ejected": eject,
        "ejected_grains": grains, "n_push": n_push,
        "relax_steps": np.where(kind >= 0, 10, -1), "pe": np.where(kind >= 0, 1e-9, np.nan),
        "ke": np.where(kind >= 0, 1e-9, np.nan),
        "resistance_force": f_abs, "resistance_abs": f_abs, "push_displacement": push,
        "relax_status": np.where(kind >= 0, 0, -1),
        "initial_positions": initial, "initial_digger_position": pos[:, 0],
        "diameters": np.tile(np.where(np.arange(n_grains) % 2, 1.6667, 1.0), (n_real, 1)),
        "final_positions": initial + rng.normal(0, 0.2, initial.shape),
        "final_digger_position": np.array([positions[r][-1] for r in range(n_real)]),
        "eject_count": eject_count,
        "n_push_total": np.array([np.sum(np.asarray(k) == PUSH) for k in kinds]),
        "n_eject_total": eject.clip(0).sum(axis=1),
        "total_steps": np.full(n_real, 100), "travel": np.zeros(n_real),
        "packing_phi": np.full(n_real, 0.65), "packing_max_overlap": np.zeros(n_real),
        "wall_time": 1.0,
    }
    travel = [(np.asarray(positions[r][-1]) - positions[r][0]) @ np.array(scene.heading_vector)
              for r in range(n_real)]
    record["travel"] = np.array(travel)
    return results.to_dataset(record, scene, seed=seed)


def track(delta_l, delta_n, *, angles=None, start=(5.0, 6.0), lead=3):
    """Bumps whose intervals between ejections are exactly delta_l, delta_n:
    ``lead`` pushes, a first ejection, then per interval delta_n pushes (the
    digger stuck in place) and an ejection delta_l further along ``angles``."""
    angles = np.zeros(len(delta_l)) if angles is None else np.asarray(angles)
    here = np.array(start, float)
    kinds, pos = [INITIAL], [here.copy()]
    kinds += [PUSH] * lead
    pos += [here.copy()] * lead
    here = here + [0.3, 0.0]
    kinds.append(EJECT)
    pos.append(here.copy())
    for dl, dn, a in zip(delta_l, delta_n, angles):
        kinds += [PUSH] * int(dn)
        pos += [here.copy()] * int(dn)
        here = here + dl * np.array([math.cos(a), math.sin(a)])
        kinds.append(EJECT)
        pos.append(here.copy())
    return np.array(kinds), np.array(pos)


def sample_power_law(rng, alpha, n, lo, hi):
    """Continuous power law x**-alpha on [lo, hi] by inverse transform."""
    u = rng.random(n)
    a = 1.0 - alpha
    if abs(a) < 1e-12:
        return lo * (hi / lo) ** u
    return (lo ** a + u * (hi ** a - lo ** a)) ** (1.0 / a)


def sample_discrete_power_law(rng, alpha, n, lo, hi):
    k = np.arange(lo, hi + 1)
    p = k ** -float(alpha)
    return rng.choice(k, size=n, p=p / p.sum()).astype(float)


# --------------------------------------------------------------------------
# events and intervals
# --------------------------------------------------------------------------

def test_intervals_of_a_hand_made_track():
    """3-4-5 steps: Delta L, its heading component, Delta N (0 for back-to-back
    ejections), maxima, and NaN padding for the shorter realisation."""
    k0, p0 = track([5.0, 10.0, 2.0], [4, 0, 7], angles=[math.atan2(4, 3), 0.0, math.pi / 2])
    k1, p1 = track([1.0], [2])
    ds = make_results([k0, k1], [p0, p1])
    a = analysis.analyze(ds, n_boot=0)
    np.testing.assert_allclose(a.delta_L.values[0], [5.0, 10.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(a.delta_L_heading.values[0], [3.0, 10.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(a.delta_N_push.values[0], [4, 0, 7])
    assert a.delta_L.values[1, 0] == pytest.approx(1.0)
    assert np.isnan(a.delta_L.values[1, 1:]).all() and np.isnan(a.delta_N_push.values[1, 1:]).all()
    assert a.delta_L_max.values.tolist() == pytest.approx([10.0, 1.0])
    assert a.delta_N_max.values.tolist() == [7.0, 2.0]
    assert a.n_zero_delta_N.values.tolist() == [1, 0]
    assert a.n_events.values.tolist() == [4, 2]
    assert a.n_push_total.values.tolist() == [3 + 11, 3 + 2]
    # the trajectory after each ejection is the relaxed position at those bumps
    np.testing.assert_allclose(a.event_position.values[0],
                               [[5.3, 6.0], [8.3, 10.0], [18.3, 10.0], [18.3, 12.0]], atol=1e-12)
    assert a.event_bump.values[0].tolist() == [4, 9, 10, 18]


def test_heading_component_follows_the_scene_heading():
    k, p = track([2.0, 3.0], [1, 1], angles=[0.0, math.pi / 2])
    scene = preset("tiny").replace({"digger.heading": 90.0})
    a = analysis.analyze(make_results([k], [p], scene=scene), n_boot=0)
    np.testing.assert_allclose(a.delta_L_heading.values[0], [0.0, 3.0], atol=1e-12)


def test_include_start_adds_the_walk_to_the_first_ejection():
    k, p = track([2.0], [5], lead=4)
    ds = make_results([k], [p])
    plain = analysis.analyze(ds, n_boot=0)
    with_start = analysis.analyze(ds, n_boot=0, include_start=True)
    assert plain.sizes["event"] == 1 and with_start.sizes["event"] == 2
    assert with_start.delta_L.values[0, 0] == pytest.approx(0.3)
    assert with_start.delta_N_push.values[0].tolist() == [4, 5]


def test_a_capture_of_two_grains_is_one_event():
    k, p = track([1.0, 1.5], [2, 3])
    e = (k == EJECT).astype(int)
    e[np.flatnonzero(k == EJECT)[1]] = 2
    a = analysis.analyze(make_results([k], [p], n_ejected=[e]), n_boot=0)
    assert a.n_events.item() == 3 and a.n_eject_total.item() == 4
    np.testing.assert_allclose(a.delta_L.values[0], [1.0, 1.5])


# --------------------------------------------------------------------------
# least squares, binning, pooled slopes
# --------------------------------------------------------------------------

def test_line_fit_matches_scipy_linregress_and_masks():
    rng = np.random.default_rng(3)
    x = rng.uniform(-2, 0, (4, 9))
    y = 1.5 - 0.8 * x + rng.normal(0, 0.1, x.shape)
    mask = np.ones_like(x, bool)
    mask[1, :5] = False
    fit = analysis.line_fit(x, y, mask)
    for r in range(4):
        ref = stats.linregress(x[r][mask[r]], y[r][mask[r]])
        assert fit["slope"][r] == pytest.approx(ref.slope, rel=1e-12)
        assert fit["intercept"][r] == pytest.approx(ref.intercept, rel=1e-12)
        assert fit["se"][r] == pytest.approx(ref.stderr, rel=1e-10)
    two = analysis.line_fit(np.array([[0.0, 1.0]]), np.array([[0.0, 2.0]]), np.ones((1, 2)))
    assert two["slope"][0] == 2.0 and np.isnan(two["se"][0])


def test_log_bins_count_and_normalise():
    x = np.array([[1.0, 0.9, 0.5, 0.2, 0.05, np.nan, 0.0]])
    d = analysis.log_binned_density(x, bins_per_decade=1)
    assert d["count"].tolist() == [[4, 1]]       # [0.1, 1] holds 4, [0.01, 0.1) holds 1
    assert d["n"].tolist() == [5]                  # zero and NaN are left out
    np.testing.assert_allclose(d["centre"], [10 ** -0.5, 10 ** -1.5])
    np.testing.assert_allclose((d["density"] * d["width"]).sum(), 1.0)
    d2 = analysis.log_binned_density(x, bins_per_decade=2, min_count=2)
    assert d2["count"].tolist() == [[3, 1, 1]]      # edges 1, 0.316, 0.1, 0.0316
    assert np.isfinite(d2["density"][0, 0]) and np.isnan(d2["density"][0, 1:]).all()


def test_log_bins_refuse_values_above_one():
    """Bin 0 would hide a value above 1 (values not divided by their largest)."""
    with pytest.raises(JaxdigError, match=r"x holds 1 value\(s\) above 1 \(largest 1.5\)"):
        analysis.log_binned_density(np.array([[1.5, 0.5, 0.2]]))
    with pytest.raises(JaxdigError, match="must be \\[groups, values\\]"):
        analysis.log_binned_density(np.ones((2, 2, 2)))
    # (rounding in x / x.max() stays in bin 0)
    assert analysis.log_binned_density(np.array([[1.0 + 1e-15, 0.5]]))["count"].sum() == 2


def test_log_binned_slope_of_a_power_law_sample():
    """The paper's fit recovers the density exponent of a large sample."""
    rng = np.random.default_rng(7)
    x = sample_power_law(rng, 0.8, 50_000, 1e-3, 1.0)
    d = analysis.log_binned_density((x / x.max())[None], bins_per_decade=4)
    ly = np.log10(d["density"])
    fit = analysis.line_fit(np.log10(d["centre"])[None], ly, np.isfinite(ly))
    assert fit["slope"][0] == pytest.approx(-0.8, abs=0.03)
    assert fit["se"][0] < 0.03


def test_pooled_rule_uses_the_smallest_and_largest_slopes():
    x = np.tile(np.linspace(-2, 0, 6), (4, 1))
    slopes = np.array([-0.5, -1.0, -2.0, np.nan])
    y = np.stack([1.0 + s * x[0] for s in [-0.5, -1.0, -2.0, 0.0]])
    mask = np.ones_like(x, bool)
    mask[3] = False
    pooled = analysis.pooled_extreme_fit(x, y, mask, slopes)
    assert pooled["rows"] == (2, 0)
    ref = np.polyfit(np.concatenate([x[2], x[0]]), np.concatenate([y[2], y[0]]), 1)
    assert pooled["slope"] == pytest.approx(ref[0], rel=1e-12)
    assert pooled["intercept"] == pytest.approx(ref[1], rel=1e-12)
    assert pooled["slope"] == pytest.approx(-1.25)    # equal weights, same x: the mean
    single = analysis.pooled_extreme_fit(x, y, mask, np.array([np.nan, -1.0, np.nan, np.nan]))
    assert single["rows"] == (1, 1) and single["slope"] == pytest.approx(-1.0)
    none = analysis.pooled_extreme_fit(x, y, mask, np.full(4, np.nan))
    assert none["rows"] == (-1, -1) and np.isnan(none["slope"])


def test_analyze_slopes_and_pooled_rule_on_a_dataset():
    """Three realisations with power-law intervals: every slope equals a line
    fit of its own binned densities, and the pooled slope is the fit through
    the realisations with the extreme slopes."""
    rng = np.random.default_rng(11)
    kinds, positions = [], []
    for alpha in (0.4, 0.9, 1.6):
        dl = sample_power_law(rng, alpha, 120, 0.01, 3.0)
        dn = sample_discrete_power_law(rng, alpha, 120, 1, 300)
        k, p = track(dl, dn, angles=rng.uniform(-0.3, 0.3, 120))
        kinds.append(k)
        positions.append(p)
    a = analysis.analyze(make_results(kinds, positions), bins_per_decade=3, n_boot=0)
    for key in ("L", "N"):
        slopes = a[f"slope_delta_{key}"].values
        assert np.all(np.diff(slopes) < 0)  # steeper for the larger exponents
        lx = np.log10(a[f"bin_{key}"].values)
        ly = np.log10(a[f"density_delta_{key}"].values)
        for r in range(3):
            ok = np.isfinite(ly[r])
            assert slopes[r] == pytest.approx(np.polyfit(lx[ok], ly[r, ok], 1)[0], rel=1e-10)
        assert a[f"pooled_realisations_{key}"].values.tolist() == [2, 0]
        both = np.concatenate([lx[np.isfinite(ly[r])] for r in (2, 0)])
        vals = np.concatenate([ly[r][np.isfinite(ly[r])] for r in (2, 0)])
        assert float(a[f"slope_delta_{key}_pooled"]) == pytest.approx(np.polyfit(both, vals, 1)[0])
    assert a.attrs["bins_per_decade"] == 3.0


# --------------------------------------------------------------------------
# maximum likelihood
# --------------------------------------------------------------------------

@pytest.mark.parametrize("alpha", [0.5, 0.8, 1.5])
def test_continuous_mle_recovers_the_exponent(alpha):
    rng = np.random.default_rng(int(alpha * 100))
    x = sample_power_law(rng, alpha, 400, 0.02, 20.0)
    fit = analysis.fit_power_law(x, n_boot=400, seed=1)
    assert fit["ci_low"] <= alpha <= fit["ci_high"]
    assert abs(fit["alpha"] - alpha) < 3 * fit["se"]
    # the bootstrap interval and the Fisher error agree on the spread
    assert (fit["ci_high"] - fit["ci_low"]) / (2 * 1.96 * fit["se"]) == pytest.approx(1, abs=0.3)
    # it is the maximum of the truncated power-law likelihood
    lo, hi = x.min(), x.max()

    def nll(a):
        z = math.log(hi / lo) if abs(1 - a) < 1e-12 else (hi ** (1 - a) - lo ** (1 - a)) / (1 - a)
        return a * np.log(x).sum() + x.size * math.log(z)

    best = optimize.minimize_scalar(nll, bounds=(-3, 5), method="bounded",
                                    options={"xatol": 1e-10})
    assert fit["alpha"] == pytest.approx(best.x, abs=1e-6)
    assert fit["loglik"] == pytest.approx(-nll(fit["alpha"]), rel=1e-10)


@pytest.mark.parametrize("alpha", [0.5, 0.9, 1.8])
def test_discrete_mle_recovers_the_exponent(alpha):
    """Including exponents below 1, which the powerlaw package cannot fit."""
    rng = np.random.default_rng(int(alpha * 100) + 1)
    k = sample_discrete_power_law(rng, alpha, 400, 1, 2000)
    fit = analysis.fit_power_law(k, discrete=True, n_boot=300, seed=2)
    assert fit["ci_low"] <= alpha <= fit["ci_high"]
    assert abs(fit["alpha"] - alpha) < 3 * fit["se"]
    support = np.arange(k.min(), k.max() + 1)

    def nll(a):
        return a * np.log(k).sum() + k.size * math.log((support ** -a).sum())

    best = optimize.minimize_scalar(nll, bounds=(-3, 5), method="bounded",
                                    options={"xatol": 1e-10})
    assert fit["alpha"] == pytest.approx(best.x, abs=1e-6)
    assert fit["loglik"] == pytest.approx(-nll(fit["alpha"]), rel=1e-10)


def test_discrete_and_continuous_fits_differ_for_small_counts():
    """Counts of a few pushes: the continuous law would be biased."""
    rng = np.random.default_rng(5)
    k = sample_discrete_power_law(rng, 1.2, 3000, 1, 30)
    discrete = analysis.fit_power_law(k, discrete=True, n_boot=0)
    continuous = analysis.fit_power_law(k, n_boot=0)
    assert discrete["alpha"] == pytest.approx(1.2, abs=3 * discrete["se"])
    assert abs(continuous["alpha"] - 1.2) > 5 * continuous["se"]


def test_likelihood_ratio_tests_pick_the_generating_law():
    rng = np.random.default_rng(9)
    power = analysis.fit_power_law(sample_power_law(rng, 1.0, 1000, 0.01, 10.0), n_boot=0)
    assert power["llr_exponential"] > 0 and power["p_exponential"] < 0.01
    assert power["p_lognormal"] > 0.01 or power["llr_lognormal"] > 0
    expo = analysis.fit_power_law(0.5 + rng.exponential(2.0, 1000), n_boot=0)
    assert expo["llr_exponential"] < 0 and expo["p_exponential"] < 0.01
    logn = analysis.fit_power_law(rng.lognormal(1.0, 0.4, 1000), n_boot=0)
    assert logn["llr_lognormal"] < 0 and logn["p_lognormal"] < 0.01
    counts = np.round(rng.exponential(20.0, 1000)) + 1
    dexp = analysis.fit_power_law(counts, discrete=True, n_boot=0)
    assert dexp["llr_exponential"] < 0 and dexp["p_exponential"] < 0.01
    dpow = analysis.fit_power_law(sample_discrete_power_law(rng, 0.8, 1000, 1, 1000),
                                  discrete=True, n_boot=0)
    assert dpow["llr_exponential"] > 0 and dpow["p_exponential"] < 0.01


def test_degenerate_samples_give_nan_without_warnings():
    with np.errstate(all="raise"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            rows = analysis.fit_power_laws(np.array([[2.0, 2.0, np.nan], [np.nan] * 3,
                                                     [1.0, 3.0, 2.0]]), n_boot=50)
            assert np.isnan(rows["alpha"][:2]).all() and np.isfinite(rows["alpha"][2])
            d = analysis.fit_power_laws(np.array([[3.0, 3.0], [1.0, 2.0]]), discrete=True,
                                        n_boot=20)
            assert np.isnan(d["alpha"][0]) and np.isfinite(d["alpha"][1])
    with pytest.raises(JaxdigError, match="integers"):
        analysis.fit_power_law([1.5, 2.0], discrete=True)


def test_analyze_pools_all_realisations_for_the_mle():
    """Intervals drawn with alpha 0.8 in three realisations: per-realisation
    and pooled MLE intervals cover it; the pooled interval is the narrowest."""
    rng = np.random.default_rng(21)
    kinds, positions = [], []
    for _ in range(3):
        dl = sample_power_law(rng, 0.8, 150, 0.01, 2.0)
        dn = sample_discrete_power_law(rng, 0.8, 150, 1, 400)
        k, p = track(dl, dn, angles=rng.uniform(-np.pi, np.pi, 150))
        kinds.append(k)
        positions.append(p)
    a = analysis.analyze(make_results(kinds, positions), n_boot=300)
    for name in ("delta_L", "delta_N"):
        low, high = a[f"alpha_{name}_all_ci"].values
        assert low <= 0.8 <= high, name
        widths = np.diff(a[f"alpha_{name}_ci"].values, axis=1)[:, 0]
        assert high - low < widths.min()
        assert float(a[f"llr_{name}_all_exponential"]) > 0
    assert a["x_range_delta_N_all"].values.tolist() == [1.0, a.delta_N_max.max().item()]


# --------------------------------------------------------------------------
# resistance force
# --------------------------------------------------------------------------

def test_force_slope_of_exponential_forces():
    """f ~ exponential with mean mu: P(f / f_max) has ln-slope -f_max / mu."""
    rng = np.random.default_rng(4)
    n = 6000
    kinds = np.array([INITIAL] + [PUSH] * n)
    positions = np.tile([5.0, 6.0], (n + 1, 1))
    forces = np.column_stack([rng.exponential(1.0, n + 1), rng.exponential(2.0, n + 1)])
    a = analysis.analyze(make_results([kinds], [positions], forces=[forces]), n_boot=0,
                         force_bins=15, min_count=5)
    f_max = forces[1:].max(axis=0)
    expected = -f_max / np.array([1.0, 2.0])
    got = a.slope_force.values[0]
    se = a.slope_force_se.values[0]
    assert np.all(np.abs(got - expected) < 4 * se + 0.05 * np.abs(expected))
    np.testing.assert_allclose(a.slope_force_pooled.values, got)
    dens = a.density_force.values[0]
    np.testing.assert_allclose(np.nansum(dens, axis=-1) / 15, 1.0, rtol=0.02)


def test_force_until_ejections_drops_later_pushes():
    rng = np.random.default_rng(6)
    kinds = np.array([INITIAL] + [PUSH] * 500 + [EJECT] + [PUSH] * 500)
    positions = np.tile([5.0, 6.0], (kinds.size, 1))
    forces = np.column_stack([rng.exponential(1.0, kinds.size)] * 2)
    forces[502:] = 1000.0 * rng.random((500, 2))  # after the ejection: other statistics
    ds = make_results([kinds], [positions], forces=[forces])
    early = analysis.analyze(ds, n_boot=0, force_until_ejections=1)
    first_only = make_results([kinds[:501]], [positions[:501]], forces=[forces[:501]])
    ref = analysis.analyze(first_only, n_boot=0)
    np.testing.assert_allclose(early.slope_force.values, ref.slope_force.values)
    assert early.count_force.values.sum() == 2 * 500
    everything = analysis.analyze(ds, n_boot=0)
    assert everything.count_force.values.sum() == 2 * 1000


# --------------------------------------------------------------------------
# Table I and files
# --------------------------------------------------------------------------

def _two_scene_runs():
    rng = np.random.default_rng(2)
    out = []
    for name in ("paper-0.762", "tiny"):
        kinds, positions = [], []
        for _ in range(3):
            dl = sample_power_law(rng, 0.8, 40, 0.05, 1.5)
            dn = sample_discrete_power_law(rng, 0.8, 40, 1, 100)
            k, p = track(dl, dn)
            kinds.append(k)
            positions.append(p)
        out.append(make_results(kinds, positions, scene=preset(name)))
    return out


def test_table_means_sds_and_paper_values():
    runs = _two_scene_runs()
    tab = analysis.table(runs, n_boot=0)
    assert tab.scene.values.tolist() == ["paper-0.762", "tiny"]
    a = analysis.analyze(runs[0], n_boot=0)
    row = tab.sel(scene="paper-0.762")
    assert float(row.n_push_total_mean) == pytest.approx(a.n_push_total.values.mean())
    assert float(row.n_push_total_sd) == pytest.approx(a.n_push_total.values.std(ddof=1))
    d_d = preset("paper-0.762").digger.diameter
    assert float(row.delta_L_max_mean) == pytest.approx(a.delta_L_max.values.mean() / d_d)
    assert float(row.m_delta_L_mean) == pytest.approx(a.slope_delta_L.values.mean())
    assert float(row.m_delta_N_pooled) == pytest.approx(float(a.slope_delta_N_pooled))
    assert float(row.paper_n_push_total_mean) == 15674.2
    assert float(row.paper_m_delta_N_pooled) == -0.88
    assert np.isnan(float(tab.sel(scene="tiny").paper_n_push_total_mean))
    md = analysis.render_table(tab)
    lines = md.strip().splitlines()
    assert lines[0].startswith("| scene | source | R | N_eject^tot | N_push^tot")
    assert len(lines) == 2 + 3  # header, rule, two scenes and the paper's row for 0.762
    assert "| paper-0.762 | paper | 10 | 50 | 15674.2 ± 5450.0 | 0.10 ± 0.01 D_d" in md
    assert "-0.81 ± 0.19 (-0.77)" in md
    text = analysis.render_table(tab, markdown=False, paper=False)
    assert "|" not in text and len(text.strip().splitlines()) == 4
    again = analysis.table([runs[1], runs[1]], n_boot=0)
    assert again.scene.values.tolist() == ["tiny", "tiny#2"]


def test_analysis_file_round_trip_and_refusals(tmp_path):
    run = _two_scene_runs()[1]
    a = analysis.analyze(run, n_boot=50)
    path = analysis.save(a, tmp_path / "a.nc")
    back = analysis.load(path)
    for name in ("delta_L", "delta_N_push", "alpha_delta_L_ci", "density_delta_N",
                 "slope_delta_L_pooled", "pooled_realisations_N"):
        np.testing.assert_array_equal(back[name].values, a[name].values)
    assert back.attrs["scene_name"] == "tiny"
    assert analysis.table([back]).scene.values.tolist() == ["tiny"]
    results.save(run, tmp_path / "r.nc")
    assert analysis.open_dataset(tmp_path / "r.nc").attrs["jaxdig_kind"] == "results"
    with pytest.raises(JaxdigError, match="r.nc: a results file"):
        analysis.load(tmp_path / "r.nc")
    xr.Dataset({"v": ("x", [1.0])}).to_netcdf(tmp_path / "foreign.nc")
    with pytest.raises(JaxdigError, match="foreign.nc: not a jaxdig"):
        analysis.open_dataset(tmp_path / "foreign.nc")
    (tmp_path / "junk.nc").write_bytes(b"\x89HDF\r\n" + bytes(200))
    with pytest.raises(JaxdigError, match="junk.nc: not a readable netCDF"):
        analysis.open_dataset(tmp_path / "junk.nc")
    with pytest.raises(JaxdigError, match="missing.nc: no such file"):
        analysis.open_dataset(tmp_path / "missing.nc")


@pytest.mark.parametrize("option, value, needle", [
    ("bins_per_decade", 0, r"bins_per_decade = 0: must lie in \(0, inf\)"),
    ("min_count", 0, r"min_count = 0: must lie in \[1, inf\)"),
    ("force_bins", 1, r"force_bins = 1: must lie in \[2, inf\)"),
    ("level", 1.0, r"level = 1.0: must lie in \(0, 1\)"),
    ("n_boot", -1, r"n_boot = -1"),
    ("force", "sum", r"force = 'sum': must be 'abs' or 'net'"),
])
def test_bad_parameters_are_refused_in_one_line(option, value, needle):
    k, p = track([1.0], [1])
    with pytest.raises(JaxdigError, match=needle):
        analysis.analyze(make_results([k], [p]), **{option: value})


def test_a_dataset_without_the_needed_variables_is_refused():
    k, p = track([1.0], [1])
    ds = make_results([k], [p]).drop_vars("bump_kind")
    with pytest.raises(JaxdigError, match="lacks bump_kind"):
        analysis.analyze(ds)


def test_paper_comparison_z_scores_and_error_bars():
    """z = (ours - paper) / sqrt(sd_o^2 / R_o + sd_p^2 / 10), by hand for
    N_push^tot of the walled 0.762 row; N_eject^tot there has no paper sd
    (exactly 50): z from ours alone, 'within' only if ours is 50 too."""
    runs = _two_scene_runs()
    tab = analysis.table(runs, n_boot=0)
    cmp = analysis.paper_comparison(tab)
    row = tab.sel(scene="paper-0.762")
    c = cmp.sel(scene="paper-0.762")
    om, osd = float(row.n_push_total_mean), float(row.n_push_total_sd)
    z = (om - 15674.2) / math.sqrt(osd ** 2 / 3 + 5450.0 ** 2 / 10)
    assert float(c.z.sel(column="n_push_total")) == pytest.approx(z, rel=1e-12)
    assert bool(c.within.sel(column="n_push_total")) == (abs(om - 15674.2) <= 5450.0)
    # every hand-made realisation ejects 41 grains: no spread on either side,
    # so the difference is infinitely many standard errors
    ej, ej_sd = float(row.n_eject_total_mean), float(row.n_eject_total_sd)
    assert ej == 41 and ej_sd == 0
    assert float(c.z.sel(column="n_eject_total")) == -math.inf
    assert not bool(c.within.sel(column="n_eject_total"))
    assert int(c.within_count) == int(c.within.sum())
    assert float(c.paper_m_delta_L_pooled) == -0.77
    assert np.all(np.isnan(cmp.sel(scene="tiny").z.values))
    assert int(cmp.sel(scene="tiny").within_count) == 0
    md = analysis.render_comparison(cmp)
    assert md.splitlines()[0].startswith("| scene | N_eject^tot | N_push^tot")
    assert f"{int(c.within_count)} of 6" in md
    # the resistance force's slopes beside the paper's Fig. 7 (walled 0.762
    # only): ours are the analysis's pooled fits, the paper's -3.25 and -3.46
    ours = analysis.analyze(runs[0], n_boot=0).slope_force_pooled.values
    np.testing.assert_array_equal(c.f_R_slope.values, ours)
    np.testing.assert_array_equal(c.paper_f_R_slope.values, [-3.25, -3.46])
    assert np.all(np.isnan(cmp.sel(scene="tiny").paper_f_R_slope.values))
    assert "f_R slopes x, y (ours / paper)" in md.splitlines()[0]
    assert "/ -3.25;" in md and "/ -3.46 |" in md
    with pytest.raises(JaxdigError, match="analysis.table"):
        analysis.paper_comparison(runs[0])


def test_a_compact_results_file_gives_the_same_analysis(tmp_path):
    """results.compact keeps what the analysis reads, in float32 and small
    integers: the statistics agree to float32 rounding, the counts exactly,
    and the file is smaller."""
    runs = _two_scene_runs()
    full = runs[0]
    small = results.compact(full)
    assert small.digger_position.dtype == np.float32 and small.bump_kind.dtype == np.int8
    assert not set(results.COMPACT_DROPS) & set(small.data_vars)
    results.save(full, tmp_path / "full.nc")
    results.save(small, tmp_path / "small.nc")
    back = results.load(tmp_path / "small.nc")
    assert (tmp_path / "small.nc").stat().st_size < (tmp_path / "full.nc").stat().st_size
    assert int(back.attrs["compact"]) == 1 and results.scene_of(back) == results.scene_of(full)
    a, b = analysis.analyze(full, n_boot=0), analysis.analyze(back, n_boot=0)
    for name in ("n_push_total", "n_eject_total", "delta_N_max", "n_events"):
        np.testing.assert_array_equal(a[name].values, b[name].values)
    for name in ("delta_L_max", "slope_delta_L", "slope_delta_N"):
        np.testing.assert_allclose(a[name].values, b[name].values, rtol=1e-5)


def test_pace_finds_where_the_digger_slows():
    """A digger that takes 10 pushes per 0.1 D_d for its first 0.5 D_d, then
    40: it slows at the end of the sixth step (0.6 D_d); one that keeps its
    pace never slows; a realisation that travels too little cannot tell."""
    scene = preset("paper-0.762")
    d_d = scene.digger.diameter
    start = np.array([10.0, 10.0])

    def walk(pushes_per_step):
        kinds, pos, here = [INITIAL], [start.copy()], start.copy()
        for k, n in enumerate(pushes_per_step):
            for i in range(n):
                kinds.append(PUSH)
                here = start + [(k + (i + 1) / n) * 0.1 * d_d, 0.0]
                pos.append(here.copy())
        return np.array(kinds), np.array(pos)

    tracks = [walk([10] * 5 + [40] * 3), walk([10] * 8), walk([10] * 2)]
    ds = make_results([t[0] for t in tracks], [t[1] for t in tracks], scene=scene)
    per, slows = compare.pace(ds)
    assert per[0].tolist() == [10] * 5 + [40] * 3 and per[1].tolist() == [10] * 8
    assert slows[0] == pytest.approx(0.6) and np.isnan(slows[1]) and np.isnan(slows[2])
    with pytest.raises(JaxdigError, match="step"):
        compare.pace(ds, 0.0)
