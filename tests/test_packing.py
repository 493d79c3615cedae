"""Packings (docs/model.md §2): grain counts, phi_2D, no overlaps, reproducibility.

The packings are checked against independent numpy geometry (pair distances,
digger and wall clearances), not against the module's own overlap measure.
Compiled growths are shared through module-scope fixtures: the tiny scene and
its thinned variant share one base packing and one compilation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jaxdig import packing as P
from jaxdig.packing import PackingOptions, make_packings, thinning_split
from jaxdig.scene import SPEC_READING, preset

TOL = 1e-6  # d_s: "numerically no overlaps"


# --------------------------------------------------------------------------
# independent geometry
# --------------------------------------------------------------------------

def phi_formula(scene, diam):
    """docs/model.md §2: sum pi d^2/4 over (L W - pi D_d^2/4)."""
    L, W = scene.box
    return np.sum(np.pi * np.asarray(diam) ** 2 / 4) / (L * W - np.pi * scene.digger.diameter ** 2 / 4)


def phi_step(scene):
    """How far phi moves when one small grain becomes a large one."""
    return (scene.grains.size_ratio ** 2 - 1) * math.pi / 4 / scene.free_area


def overlaps(scene, pos, diam):
    """Largest grain-grain, grain-digger and grain-wall overlaps (numpy)."""
    pos, diam = np.asarray(pos, np.float64), np.asarray(diam, np.float64)
    box = np.asarray(scene.box)
    dr = pos[:, None, :] - pos[None, :, :]
    if scene.periodic:
        dr -= box * np.round(dr / box)
    r = np.sqrt(np.sum(dr ** 2, -1))
    pair = 0.5 * (diam[:, None] + diam[None, :]) - r
    np.fill_diagonal(pair, -np.inf)
    dd = pos - np.asarray(scene.digger_start)
    if scene.periodic:
        dd -= box * np.round(dd / box)
    digger = scene.digger.diameter / 2 + diam / 2 - np.sqrt(np.sum(dd ** 2, -1))
    if scene.periodic:
        wall = np.array([-np.inf])
    else:
        wall = np.maximum(diam[:, None] / 2 - pos, diam[:, None] / 2 - (box - pos))
    return pair.max(), digger.max(), wall.max()


def assert_valid(scene, p, tol=TOL):
    for k in range(p.positions.shape[0]):
        gg, gd, gw = overlaps(scene, p.positions[k], p.diameters[k])
        assert gg < tol and gd < tol and gw < tol, (k, gg, gd, gw)
        assert p.max_overlap[k] == pytest.approx(max(gg, gd, gw, 0.0), abs=1e-12)
    assert np.all(p.max_overlap < tol)


# --------------------------------------------------------------------------
# shared packings
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny():
    return preset("tiny")


@pytest.fixture(scope="module")
def tiny_thinned(tiny):
    # base phi 0.585 / 0.9 = 0.65: the same base packing as "tiny"
    scene = tiny.replace({"grains.phi": 0.585, "grains.thin_fraction": 0.1})
    assert scene.n_base_grains == tiny.n_grains
    return scene


@pytest.fixture(scope="module")
def packs(tiny):
    return make_packings(tiny, 3, seed=0)


@pytest.fixture(scope="module")
def singles(tiny):
    return [make_packings(tiny, indices=[i], seed=0) for i in range(3)]


# --------------------------------------------------------------------------
# tiny scene
# --------------------------------------------------------------------------

def test_shapes_and_counts(tiny, packs):
    n, N = 3, tiny.n_grains
    assert packs.positions.shape == (n, N, 2)
    assert packs.diameters.shape == (n, N)
    assert packs.digger_position.shape == (n, 2)
    assert packs.phi.shape == packs.max_overlap.shape == packs.steps.shape == (n,)
    assert packs.stage_steps.shape == (n, tiny.grains.growth_steps)
    np.testing.assert_array_equal(packs.indices, [0, 1, 2])
    np.testing.assert_array_equal(packs.digger_position, np.tile(tiny.digger_start, (n, 1)))
    assert packs.positions.dtype == np.float64
    assert packs.base_positions is None and packs.kept is None
    for d in packs.diameters:
        assert np.sum(d == 1.0) == tiny.n_small
        assert np.sum(d == tiny.grains.size_ratio) == N - tiny.n_small


def test_phi_matches_spec_formula(tiny, packs):
    for k in range(3):
        assert packs.phi[k] == pytest.approx(phi_formula(tiny, packs.diameters[k]), rel=1e-14)
    # with fixed diameters phi moves in grain-sized steps around the target
    assert abs(packs.phi[0] - tiny.grains.phi) < tiny.mean_grain_area / 2 / tiny.free_area


def test_no_overlaps_and_converged(tiny, packs):
    assert_valid(tiny, packs)
    assert packs.converged.all()
    assert np.all(packs.steps == packs.stage_steps.sum(axis=1))


def test_zero_energy_under_the_scene_model(tiny, packs):
    """The growth uses a full digger disk; the scene's own model (recess,
    walls) sees no contact either, so the engine starts at rest."""
    from jaxdig.physics import potential_energy
    for k in range(3):
        e = potential_energy(tiny, packs.positions[k], None, packs.diameters[k],
                             packs.digger_position[k])
        assert float(e) < 1e-16


def test_grains_outside_digger_and_inside_walls(tiny, packs):
    L, W = tiny.box
    r = packs.diameters / 2
    x, y = packs.positions[..., 0], packs.positions[..., 1]
    assert np.all((x >= r - TOL) & (x <= L - r + TOL) & (y >= r - TOL) & (y <= W - r + TOL))
    gap = np.linalg.norm(packs.positions - np.asarray(tiny.digger_start), axis=-1)
    assert np.all(gap >= tiny.digger.diameter / 2 + r - TOL)


def test_realisation_depends_only_on_seed_and_index(tiny, packs, singles):
    for i, single in enumerate(singles):
        np.testing.assert_array_equal(single.positions[0], packs.positions[i])
        np.testing.assert_array_equal(single.indices, [i])
        assert single.steps[0] == packs.steps[i]
    picked = make_packings(tiny, indices=[2, 0, 1], seed=0)
    np.testing.assert_array_equal(picked.positions, packs.positions[[2, 0, 1]])
    np.testing.assert_array_equal(picked.indices, [2, 0, 1])


def test_reproducible_and_seeds_differ(tiny, packs):
    again = make_packings(tiny, 3, seed=0)
    np.testing.assert_array_equal(again.positions, packs.positions)
    other = make_packings(tiny, 3, seed=1)
    assert_valid(tiny, other)
    for k in range(3):
        assert not np.allclose(other.positions[k], packs.positions[k])
    assert not np.allclose(packs.positions[0], packs.positions[1])


def test_packings_do_not_depend_on_the_neighbour_format(tiny, packs):
    """The growth always uses the dense list: a scene run with the pruned
    half list (the default) or the dense one gets the same packings, bit
    for bit."""
    assert tiny.numerics.neighbor_format == "half-pruned"
    assert P.growth_scene(tiny).numerics.neighbor_format == "dense"
    dense = make_packings(tiny.replace({"numerics.neighbor_format": "dense"}), 3, seed=0)
    np.testing.assert_array_equal(dense.positions, packs.positions)
    np.testing.assert_array_equal(dense.diameters, packs.diameters)


def test_second_call_does_not_recompile(tiny, packs):
    """Another seed and another number of realisations reuse the compiled
    one-realisation program (``map``: one program for every count)."""
    gscene = P.growth_scene(tiny)
    grower = P.compiled_growth(gscene, PackingOptions(), P.packing_capacity(gscene))
    before = grower._cache_size()
    assert before == 1
    two = make_packings(tiny, indices=[2, 0], seed=0)
    make_packings(tiny, 1, seed=7)
    assert grower._cache_size() == before
    np.testing.assert_array_equal(two.positions, packs.positions[[2, 0]])


def test_thinning(tiny, tiny_thinned, packs):
    p = make_packings(tiny_thinned, 3, seed=0)
    N, n_base = tiny_thinned.n_grains, tiny_thinned.n_base_grains
    assert p.positions.shape == (3, N, 2) and p.kept.shape == (3, N)
    assert p.base_positions.shape == (3, n_base, 2)
    # the base packing is the unthinned scene's packing of the same seed
    np.testing.assert_array_equal(p.base_positions, packs.positions)
    remove_small, remove_large = thinning_split(tiny_thinned)
    assert remove_small + remove_large == n_base - N
    n_small_base = int(np.sum(p.base_diameters[0] == 1.0))
    for k in range(3):
        assert np.all(np.diff(p.kept[k]) > 0)
        np.testing.assert_array_equal(p.positions[k], p.base_positions[k][p.kept[k]])
        np.testing.assert_array_equal(p.diameters[k], p.base_diameters[k][p.kept[k]])
        assert np.sum(p.diameters[k] == 1.0) == n_small_base - remove_small
    assert len({tuple(k) for k in p.kept}) == 3  # grains removed at random
    assert p.phi[0] == pytest.approx(phi_formula(tiny_thinned, p.diameters[0]), rel=1e-14)
    assert abs(p.phi[0] - tiny_thinned.grains.phi) <= phi_step(tiny_thinned) / 2 + 1e-12
    assert_valid(tiny_thinned, p)


def test_periodic(tiny):
    scene = tiny.replace({"container.boundary": "periodic"})
    p = make_packings(scene, 2, seed=0)
    assert np.all((p.positions >= 0) & (p.positions < np.asarray(scene.box)))
    assert_valid(scene, p)


def test_count_scene_and_dense_target_return(tiny):
    """grains.count fixes N and phi is only reported; a target above
    jamming returns within the step caps, its overlaps reported."""
    scene = tiny.replace({"grains.count": 96})
    opts = PackingOptions(max_stage_steps=50, max_final_steps=300)
    p = make_packings(scene, 2, seed=0, options=opts)
    assert p.positions.shape == (2, 96, 2)
    assert p.phi[0] == pytest.approx(phi_formula(scene, p.diameters[0]), rel=1e-14)
    assert p.phi[0] > 0.85
    assert np.all(p.steps <= 9 * 50 + 300)
    assert np.all(np.isfinite(p.positions)) and np.all(p.max_overlap > TOL)
    for k in range(2):
        assert p.max_overlap[k] == pytest.approx(
            max(*overlaps(scene, p.positions[k], p.diameters[k]), 0.0), abs=1e-12)


def test_paper_split():
    # the removal closest to the target phi, in SPEC's box: 25 of 262 (9.5 %)
    # and 51 (19.5 %)
    assert thinning_split(preset("paper-0.686").replace(SPEC_READING)) == (11, 14)
    assert thinning_split(preset("paper-0.610").replace(SPEC_READING)) == (24, 27)
    for name in ("paper-0.686", "paper-0.610"):
        scene = preset(name).replace(SPEC_READING)
        ks, kl = thinning_split(scene)
        phi = math.pi / 4 * ((131 - ks) + (131 - kl) * 1.6667 ** 2) / scene.free_area
        assert abs(phi - scene.grains.phi) < 1e-3


def test_growth_protocol_is_a_scene_field(tiny, packs):
    """The preparation's rate (grains.growth_steps, phi_start) and its
    minimiser decide the packing: the final sizes at once (one stage), or
    three stages from phi 0.5 minimised by FIRE, are other packings of the
    same grains from the same random placement, just as free of overlaps at
    the same phi, each stage's iterations recorded."""
    for changes, stages in (({"grains.growth_steps": 1}, 1),
                            ({"grains.growth_steps": 3, "grains.phi_start": 0.5,
                              "grains.minimizer": "fire"}, 3)):
        _other_packing(tiny.replace(changes), stages, packs)


def _other_packing(fast, stages, packs):
    p = make_packings(fast, 3, seed=0)
    assert p.stage_steps.shape == (3, stages)
    np.testing.assert_array_equal(p.diameters, packs.diameters)
    np.testing.assert_allclose(p.phi, packs.phi, rtol=0, atol=1e-12)
    assert_valid(fast, p)
    moved = np.abs(p.positions - packs.positions).max(axis=(1, 2))
    assert np.all(moved > 0.1), moved       # another packing, not the default's rounded
    assert p.converged.all()


def test_options_validated():
    with pytest.raises(ValueError, match="strategy"):
        PackingOptions(strategy="newton")
    for bad in [dict(capacity=2.5), dict(capacity="10"),
                dict(final_force_tol=-1.0), dict(stage_force_tol=math.inf),
                dict(dt_max=math.nan), dict(max_stage_steps=1.5), dict(max_final_steps=0)]:
        [(name, value)] = bad.items()
        with pytest.raises(ValueError, match=f"^{name} = .*: must be "):
            PackingOptions(**bad)
    with pytest.raises(ValueError, match="n or indices"):
        make_packings(preset("tiny"))


# --------------------------------------------------------------------------
# the paper's scenes (262 grains before thinning)
# --------------------------------------------------------------------------

def _check_paper(name, p):
    scene = preset(name)
    assert p.positions.shape[1] == scene.n_grains
    # the removal count is chosen so that phi lands within 1e-3 (docs/model.md §2); an
    # unthinned packing's count within one large grain's area
    tol = 1e-3 if scene.grains.thin_fraction else (
        math.pi / 4 * scene.grains.size_ratio ** 2 / scene.free_area)
    assert np.all(np.abs(p.phi - scene.grains.phi) < tol), p.phi
    assert np.all(p.max_overlap < 1e-6)
    assert p.converged.all()
    assert_valid(scene, p)


# about 25 s on two cores, most of it compiling (the three walled scenes share
# one compiled growth)
# (the periodic paper scene compiles a growth of its own; the periodic growth
# is checked by default on tiny, test_periodic: CI time)
@pytest.mark.parametrize("name", ["paper-0.762", "paper-0.686", "paper-0.610",
                                  pytest.param("paper-0.762-pbc", marks=pytest.mark.slow)])
def test_paper_scenes(name):
    _check_paper(name, make_packings(preset(name), 2, seed=0))


@pytest.mark.slow
@pytest.mark.parametrize("method", ["fire", "lbfgs"])
@pytest.mark.parametrize("neighbors", ["list", "all-pairs"])
def test_methods_and_neighbour_modes(tiny, method, neighbors):
    p = make_packings(tiny.replace({"grains.minimizer": method}), 2, seed=3,
                      options=PackingOptions(neighbors=neighbors))
    assert p.converged.all()
    assert_valid(tiny, p)


@pytest.mark.slow
def test_neighbour_overflow_grows_capacity(tiny):
    misses = P.compiled_growth.cache_info().misses
    p = make_packings(tiny, 2, seed=0, options=PackingOptions(capacity=10))
    assert P.compiled_growth.cache_info().misses - misses >= 2  # overflowed, redone
    assert_valid(tiny, p)


def test_from_arrays_measures_the_largest_overlap():
    """Hand-made packings report their largest overlap (pairs, the full
    digger disk, the walls), so results built on them hold no NaN."""
    scene = preset("tiny")
    x0 = np.asarray(scene.digger_start)
    pos = np.array([[2.0, 2.0], [2.9, 2.0], [10.0, 0.3], [x0[0] - 3.4, x0[1]]])
    diam = np.array([1.0, 1.0, 1.0, 1.0])
    pk = P.Packings.from_arrays(pos[None], diam[None], x0[None], scene)
    # pair 0.1, wall 0.5 - 0.3 = 0.2, digger 3 + 0.5 - 3.4 = 0.1
    assert pk.max_overlap[0] == pytest.approx(0.2)
    pos[2, 1] = 5.0
    pk = P.Packings.from_arrays(pos[None], diam[None], x0[None], scene)
    assert pk.max_overlap[0] == pytest.approx(0.1)
    assert np.isnan(P.Packings.from_arrays(pos[None], diam[None], x0[None]).max_overlap[0])


def test_an_unconverged_growth_warns_and_says_which(tiny):
    """A growth stopped by its step cap before the force tolerance is still
    returned (its overlaps in max_overlap), with a warning naming the
    realisations and the option to raise, and converged False for them."""
    opts = PackingOptions(max_final_steps=2, final_force_tol=1e-14)
    with pytest.warns(RuntimeWarning, match=r"realisation\(s\) 0, 1 did not reach final_force_tol"
                                            r" = 1e-14 within max_final_steps = 2"):
        p = make_packings(tiny, 2, seed=0, options=opts)
    assert not p.converged.any()


@pytest.mark.parametrize("change, message", [
    ({"positions": np.zeros((1, 3))}, r"positions has shape \[1, 3\]: must be \[n, N, 2\]"),
    ({"diameters": np.ones((1, 3))}, r"diameters has shape \[1, 3\]: must be \[n, N\] = \[1, 4\]"),
    ({"digger_position": np.zeros(2)}, r"digger_position has shape \[2\]: must be \[n, 2\]"),
    ({"diameters": [[1.0, np.nan, 1.0, 1.0]]}, r"diameters: must be finite \(1 value is not\)"),
    ({"positions": "grains"}, r"positions: must be a numeric array of shape \[n, N, 2\]"),
    ({"indices": [0.5]}, r"indices: must be 1 integers"),
])
def test_from_arrays_names_a_bad_array(change, message):
    """A hand-made packing with a wrong shape or a non-finite value is one
    line naming the array (was numpy's broadcast error, or a NaN packing)."""
    from jaxdig.errors import ArgumentError

    args = {"positions": np.zeros((1, 4, 2)), "diameters": np.ones((1, 4)),
            "digger_position": np.zeros((1, 2)), "indices": None}
    args.update(change)
    with pytest.raises(ArgumentError, match=message):
        P.Packings.from_arrays(args["positions"], args["diameters"], args["digger_position"],
                               indices=args["indices"])
    ok = P.Packings.from_arrays(np.zeros((1, 4, 2)), np.ones((1, 4)), np.zeros((1, 2)),
                                indices=[7])
    assert ok.indices.tolist() == [7] and ok.positions.shape == (1, 4, 2)
