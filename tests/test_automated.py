"""The automated protocol (docs/model.md §5.3): the laboratory digger's
heading draws and forward / retreat moves.

What is asserted: the fields are validated data (one-line errors, TOML,
``show-scene``); a numerical scene traces nothing of the protocol; the
heading law (Theta = theta_1 + theta_2 in 10-degree steps, never beyond
+-90, theta_2 uniform over the values that keep it there, seven theta_2
draws per theta_1, ``attempts`` attempts per Theta, a capture starting the
draws over) on the pure state machine; and on runs of the tiny scene: the
bumps alternate forward and retreat moves along the recorded heading, the
recess and the ejection turn with it, N_push counts attempts, and
checkpoints, batches and worker processes give the same realisations as
for the numerical protocol.
"""

from __future__ import annotations

import collections
import json

import numpy as np
import pytest

import jaxdig
from jaxdig import _backend  # noqa: F401  (x64 before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig import results
from jaxdig._engine.driver import Engine
from jaxdig._engine.program import make_program
from jaxdig._params import params_from_scene, static_part
from jaxdig.analysis import analyze, events
from jaxdig.api import run
from jaxdig.protocol import (THETA2_DRAWS, Heading, automated_move, draw_theta, initial_heading,
                             rotate)
from jaxdig.scene import Scene, SceneError, load_scene, preset
from jaxdig.status import BumpKind, MovePhase

from _compare import assert_same_datasets, one_line  # (tests/_compare.py)

TINY = preset("tiny")
#: the tiny scene with the automated digger: moves of 0.05 D_d (0.3 d_s), a
#: new Theta every 3 attempts, so that a short run passes through every rule
AUTO = TINY.replace({"protocol.kind": "automated", "protocol.forward": 0.05,
                     "protocol.attempts": 3})
BUMPS = 120


# --------------------------------------------------------------------------
# the fields
# --------------------------------------------------------------------------

def test_numerical_by_default_and_the_fields_are_the_scenes():
    pr = Scene().protocol
    assert (pr.kind, pr.automated, pr.attempts, pr.forward_moves) == ("numerical", False, 667, 1)
    assert pr.forward == 0.045 and pr.retreat_distance == pytest.approx(0.0225)
    assert AUTO.effects().automated and not TINY.effects().automated
    assert AUTO.replace({"protocol.retreat": 0.01}).protocol.retreat_distance == 0.01
    for name in ("automated-0.762", "automated-0.686", "automated-0.610"):
        scene = preset(name)
        paper = preset(name.replace("automated", "paper"))
        assert scene.protocol.automated and scene.stop.travel == "distance"
        assert scene.grains == paper.grains and scene.contact == paper.contact
        assert scene.relax == paper.relax and scene.container == paper.container


@pytest.mark.parametrize("change, field, words", [
    ({"protocol.kind": "manual"}, "protocol.kind", "numerical, automated"),
    ({"protocol.forward": 0.0}, "protocol.forward", "> 0"),
    ({"protocol.forward": 1.5}, "protocol.forward", "<= 1"),
    ({"protocol.retreat": -0.1}, "protocol.retreat", ">= 0"),
    ({"protocol.attempts": 0}, "protocol.attempts", ">= 1"),
    ({"protocol.attempts": 2.5}, "protocol.attempts", "an integer"),
    ({"protocol.forward_moves": 0}, "protocol.forward_moves", ">= 1"),
    ({"protocol.capture_check": "pushed"}, "protocol.capture_check", "must be 'relaxed'"),
])
def test_a_bad_value_is_one_line_naming_the_field_and_its_range(change, field, words):
    with pytest.raises(SceneError) as info:
        AUTO.replace(change)
    assert words in one_line(info.value, field)


def test_toml_round_trip_and_old_files(tmp_path):
    path = tmp_path / "auto.toml"
    text = AUTO.to_toml()
    assert 'kind = "automated"' in text and 'retreat = "auto"' in text
    assert "forward / 2" in text and "sub-moves" in text
    path.write_text(text)
    assert load_scene(path) == AUTO
    # a saved run's scene from before the fields is a numerical one
    old = TINY.to_dict()
    for name in ("kind", "forward", "retreat", "attempts", "forward_moves"):
        del old["protocol"][name]
    assert TINY.matches(old) and not AUTO.matches(old)


def test_show_scene_writes_the_fields_with_their_comments(capsys):
    assert jaxdig.cli.main(["show-scene", "automated-0.610"]) == 0
    out = capsys.readouterr().out
    assert 'kind = "automated"' in out and "attempts = 667" in out
    assert "attempts at one heading before the next" in out


# --------------------------------------------------------------------------
# compiled only when asked for
# --------------------------------------------------------------------------

def test_a_numerical_scene_traces_nothing_of_it():
    """The automated fields of a numerical scene are canonical in its
    static part (one program whatever they hold), no traced parameter, no
    heading in the lanes, no record fields; an automated scene has all
    three, and a program of its own."""
    other = TINY.replace({"protocol.forward": 0.2, "protocol.attempts": 9,
                          "protocol.forward_moves": 4})
    assert static_part(other) == static_part(TINY)
    assert make_program(other) is make_program(TINY)
    assert params_from_scene(other).automated is None
    assert make_program(AUTO) is not make_program(TINY)
    p = params_from_scene(TINY)
    lane = Engine(TINY, [0]).initial_state().lanes
    assert lane.heading is None and lane.rec.theta is None and lane.rec.phase is None
    auto = Engine(AUTO, [0]).initial_state().lanes
    assert isinstance(auto.heading, Heading) and auto.rec.theta is not None
    assert len(jax.tree_util.tree_leaves(p)) < len(jax.tree_util.tree_leaves(
        params_from_scene(AUTO)))


# --------------------------------------------------------------------------
# the heading law, on the pure state machine
# --------------------------------------------------------------------------

P = params_from_scene(AUTO)


def test_theta_is_drawn_in_ten_degree_steps_within_ninety_degrees():
    """Over 20,000 draws: theta_1 uniform over its 19 values; Theta a
    multiple of 10 in [-90, 90]; theta_2 uniform over the values that keep
    Theta in range (4 of 7 at theta_1 = +-90, all 7 at theta_1 = 0)."""
    keys = jax.random.split(jax.random.PRNGKey(3), 20_000)
    t1, t2 = jax.vmap(lambda k: draw_theta(k, jnp.zeros(()), True))(keys)
    t1, t2 = np.asarray(t1), np.asarray(t2)
    theta = t1 + t2
    assert np.all(np.abs(theta) <= 90) and np.all(theta % 10 == 0)
    counts = collections.Counter(t1.tolist())
    assert sorted(counts) == list(range(-90, 91, 10))
    assert max(counts.values()) / min(counts.values()) < 1.3   # ~1,053 each
    at90 = collections.Counter(t2[t1 == 90].tolist())
    assert sorted(at90) == [-30, -20, -10, 0]
    at0 = collections.Counter(t2[t1 == 0].tolist())
    assert sorted(at0) == list(range(-30, 31, 10))
    # a kept theta_1 stays
    _, kept2 = jax.vmap(lambda k: draw_theta(k, jnp.asarray(-80.0), False))(keys[:2000])
    assert set(np.asarray(kept2).tolist()) == {-10, 0, 10, 20, 30}


def _walk(p, captures, moves=None):
    """The state machine's sequence of (heading, move, attempt) from bump 0,
    with a capture at the bumps in ``captures``."""
    h = initial_heading(p)
    key = jax.random.PRNGKey(0)
    out = []
    for bump in range(len(captures)):
        h, along, attempt = automated_move(h, captures[bump], key, p)
        out.append((jax.device_get(h), float(along), bool(attempt)))
    return out


def test_forward_then_retreat_and_attempts_per_theta():
    """No capture: the moves alternate forward (+0.3 d_s) and retreat
    (-0.15 d_s), each forward beginning an attempt; every 3 attempts a new
    Theta (the next theta_2 draw), every 7 of those a new theta_1."""
    walk = _walk(P, [False] * (2 * 3 * THETA2_DRAWS * 2))
    phases = [int(h.phase) for h, _, _ in walk]
    assert phases == [MovePhase.FORWARD, MovePhase.RETREAT] * (len(walk) // 2)
    along = [a for _, a, _ in walk]
    assert np.allclose(along[0::2], 0.3) and np.allclose(along[1::2], -0.15)
    assert [att for _, _, att in walk] == [True, False] * (len(walk) // 2)
    attempts = [int(h.attempts) for h, _, _ in walk[0::2]]
    assert attempts == [1, 2, 3] * (len(attempts) // 3)
    n_draw = [int(h.n_draw) for h, _, _ in walk[0::2]]
    assert n_draw == [1 + k // 3 for k in range(len(n_draw))]
    draws = [int(h.draws) for h, _, _ in walk[0::6]]
    assert draws == list(range(1, THETA2_DRAWS + 1)) * 2
    theta1 = [float(h.theta1) for h, _, _ in walk[0::6]]
    assert len(set(theta1[:THETA2_DRAWS])) == 1 and len(set(theta1[THETA2_DRAWS:])) == 1
    for h, _, _ in walk:
        np.testing.assert_allclose(np.asarray(h.vector), np.asarray(rotate(P.heading, h.theta)),
                                   atol=1e-15)
        assert abs(float(h.theta)) <= 90


def test_a_capture_ejects_with_no_move_and_starts_the_draws_over():
    caps = [False, False, False, True, False, False]
    walk = _walk(P, caps)
    h3, along3, att3 = walk[3]
    assert (int(h3.phase), along3, att3) == (MovePhase.NONE, 0.0, False)
    # the heading it ejected along is kept for the ejection ...
    assert float(h3.theta) == float(walk[2][0].theta)
    # ... and the next attempt draws a fresh theta_1 (draws back to 1)
    h4, along4, att4 = walk[4]
    assert (int(h4.phase), att4, int(h4.draws), int(h4.attempts)) == (MovePhase.FORWARD, True, 1, 1)
    assert int(h4.n_draw) == int(h3.n_draw) + 1


def test_sub_moves_make_one_forward_move_and_one_attempt():
    p = params_from_scene(AUTO.replace({"protocol.forward_moves": 3}))
    walk = _walk(p, [False] * 8)
    assert [int(h.phase) for h, _, _ in walk] == [1, 1, 1, 2, 1, 1, 1, 2]
    assert np.allclose([a for _, a, _ in walk], [0.1, 0.1, 0.1, -0.15] * 2)
    assert [att for _, _, att in walk] == [True, False, False, False] * 2


# --------------------------------------------------------------------------
# runs
# --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def auto_runs():
    """Three realisations of the automated tiny scene (vmap), and
    realisation 2 alone (map)."""
    ens = run(AUTO, 3, seed=0, max_bumps=BUMPS, strategy="vmap", workers=1)
    alone = run(AUTO, [2], seed=0, max_bumps=BUMPS, strategy="map", workers=1)
    return ens, alone


def test_the_results_record_the_heading_and_the_moves(auto_runs):
    ens, _ = auto_runs
    assert "heading_angle" in ens and "bump_phase" in ens
    plain = run(TINY, 1, seed=0, max_bumps=3)
    assert "heading_angle" not in plain and "bump_phase" not in plain
    kind, phase = ens.bump_kind.values, ens.bump_phase.values
    theta = ens.heading_angle.values
    assert np.all(kind[:, 0] == BumpKind.INITIAL) and np.all(theta[:, 0] == 0)
    assert np.all(phase[kind == BumpKind.EJECTION] == MovePhase.NONE)
    moved = kind == BumpKind.PUSH
    assert np.all(np.isin(phase[moved], [MovePhase.FORWARD, MovePhase.RETREAT]))
    assert np.all(np.abs(theta[:, 1:]) <= 90) and np.all(theta[:, 1:] % 10 == 0)
    # N_push counts attempts: one per forward move
    forward = phase == MovePhase.FORWARD
    assert np.array_equal(ens.n_push.values, np.cumsum(forward, axis=1))
    assert np.array_equal(ens.n_push_total.values, forward.sum(1))
    # a retreat follows a forward move, at the same Theta, and the heading
    # changes only where an attempt begins
    for r in range(ens.sizes["realisation"]):
        for b in range(1, int(ens.n_bumps[r])):
            if phase[r, b] == MovePhase.RETREAT:
                assert phase[r, b - 1] == MovePhase.FORWARD and theta[r, b] == theta[r, b - 1]
            if theta[r, b] != theta[r, b - 1]:
                assert phase[r, b] == MovePhase.FORWARD
    assert ens.n_eject_total.values.sum() > 0
    moves = ens.push_displacement.values
    assert np.allclose(moves[forward][:, 0], 0.3) and np.allclose(moves[..., 1][moved], 0)
    retreat = phase == MovePhase.RETREAT
    assert np.allclose(moves[retreat][:, 0], -0.15)


def test_the_digger_moves_along_its_heading(auto_runs):
    """A forward move puts the digger 0.3 d_s along Theta before relaxing;
    the relaxation then moves it by less than the move (a push into grains
    is pushed back, a free digger keeps its place): so each forward bump's
    relaxed displacement has a positive component along its Theta larger
    than its component across it, on most bumps, and the track spreads
    across the reference direction as Theta wanders."""
    ens, _ = auto_runs
    phase = ens.bump_phase.values
    theta = np.deg2rad(ens.heading_angle.values)
    pos = ens.digger_position.values
    step = pos[:, 1:] - pos[:, :-1]
    fw = phase[:, 1:] == MovePhase.FORWARD
    e = np.stack([np.cos(theta[:, 1:]), np.sin(theta[:, 1:])], -1)
    along = np.sum(step * e, -1)[fw]
    assert np.all(along <= 0.3 + 1e-9)
    assert np.mean(along > 0) > 0.9
    assert np.ptp(pos[..., 1][np.isfinite(pos[..., 1])]) > 0.3


def test_a_capture_is_ejected_behind_the_turned_digger(auto_runs):
    """An ejected grain lands behind the digger as the digger faced at
    its capture: its relaxed position lies on the far side of the centre
    from the recess, along -Theta."""
    ens, _ = auto_runs
    kind = ens.bump_kind.values
    hits = 0
    for r, b in zip(*np.nonzero(kind == BumpKind.EJECTION)):
        theta = np.deg2rad(float(ens.heading_angle[r, b]))
        e = np.array([np.cos(theta), np.sin(theta)])
        centre = ens.digger_position.values[r, b - 1]
        for g in ens.ejected_grains.values[r, b]:
            if g < 0:
                continue
            # where the capture check saw it: in the recess, ahead
            before = _position_before(ens, r, b, g)
            assert (before - centre) @ e > 0
            hits += 1
    assert hits > 0


def _position_before(ens, r, b, g):
    """Grain ``g``'s relaxed position before bump ``b`` of realisation
    ``r``, from a rerun of its bumps (the results keep only final grains)."""
    scene = results.scene_of(ens)
    engine = Engine(scene.replace({"stop.max_bumps": int(b)}), [int(ens.realisation[r])], seed=0,
                    strategy="map")
    state = engine.initial_state()
    while engine.running(state):
        state = engine.advance(state)
    return np.asarray(state.lanes.dyn.pos)[0, g]


def test_member_i_equals_a_run_of_index_i_alone(auto_runs):
    ens, alone = auto_runs
    member = ens.sel(realisation=[2])
    n = int(alone.n_bumps[0])
    assert int(member.n_bumps[0]) == n
    for name in ("heading_angle", "bump_phase", "n_push", "n_ejected", "bump_kind",
                 "relax_steps"):
        assert np.array_equal(member[name].values[:, :n], alone[name].values[:, :n]), name
    np.testing.assert_allclose(member.digger_position.values[:, :n],
                               alone.digger_position.values[:, :n], atol=1e-9)


def test_a_resumed_run_is_the_uninterrupted_one(auto_runs, tmp_path):
    """Stopped after two chunks (mid-attempt), saved and resumed: the
    heading state is in the checkpoint and the run is the uninterrupted
    one bit for bit."""
    _, alone = auto_runs
    scene = AUTO.replace({"stop.max_bumps": BUMPS, "numerics.chunk_steps": 300})
    engine = Engine(scene, [2], seed=0, strategy="map")
    state = engine.initial_state()
    for _ in range(3):
        state = engine.advance(state)
    assert 0 < int(state.lanes.bump[0]) < BUMPS
    ckpt = tmp_path / "run.ckpt"
    results.save_checkpoint(ckpt, *engine.checkpoint_arrays(state))
    resumed = run(scene, [2], seed=0, checkpoint=ckpt, resume=True, strategy="map", workers=1)
    uninterrupted = run(scene, [2], seed=0, strategy="map", workers=1)
    assert_same_datasets(resumed, uninterrupted)
    for name in ("heading_angle", "bump_phase", "digger_position", "relax_steps"):
        assert np.array_equal(uninterrupted[name].values, alone[name].values, equal_nan=True), name


@pytest.mark.slow
def test_workers_give_the_ensemble_of_one_process(auto_runs):
    two = run(AUTO, 3, seed=0, max_bumps=BUMPS, strategy="map", workers=2)
    one = run(AUTO, 3, seed=0, max_bumps=BUMPS, strategy="map", workers=1)
    assert_same_datasets(two, one)


def test_the_analysis_takes_the_straight_line_between_ejections(auto_runs):
    """ΔL of an automated run is the distance between the digger's
    positions at consecutive ejections (docs/model.md §5.3), whatever the
    headings between them."""
    ens, _ = auto_runs
    an = analyze(ens)
    pos = events(ens).event_position.values
    for r in range(ens.sizes["realisation"]):
        dl = an.delta_L.values[r]
        ok = np.isfinite(dl)
        if ok.sum() == 0:
            continue
        p = pos[r][np.all(np.isfinite(pos[r]), axis=-1)]
        np.testing.assert_allclose(dl[ok], np.linalg.norm(np.diff(p, axis=0), axis=-1)[:ok.sum()])


def test_the_trajectory_plot_shows_theta(auto_runs, tmp_path):
    """The trajectory of an automated run: positions coloured by Theta (a
    colour bar over [-90, 90]) and Theta against N_push / N_push^tot, at
    every bump's recorded heading."""
    from jaxdig import plots
    ens, _ = auto_runs
    fig = plots.trajectory(ens, 0, path=tmp_path / "t.png")
    assert (tmp_path / "t.png").stat().st_size > 0
    xy, xn, th, bar = fig.axes
    assert th.get_ylabel() == "Theta [degrees]" and bar.get_ylabel() == "Theta [degrees]"
    dots = xy.collections[0]
    n = int(ens.n_bumps[0])
    np.testing.assert_array_equal(dots.get_array(), ens.heading_angle.values[0, :n])
    assert dots.norm.vmin == -90 and dots.norm.vmax == 90
    np.testing.assert_array_equal(th.lines[0].get_ydata(), ens.heading_angle.values[0, :n])


def test_the_table_puts_the_experimental_rows_beside_the_automated_presets(auto_runs):
    """An automated preset's row sits beside the paper's experimental row
    (3 realisations), which the comparison's z uses."""
    from jaxdig import analysis
    ens, _ = auto_runs
    scene = results.scene_of(ens).replace(name="automated-0.610")
    named = ens.assign_attrs(scene_json=json.dumps(scene.to_json_dict()))
    tab = analysis.table([named])
    assert str(tab.paper_source.values[0]) == "experiment"
    assert int(tab.paper_realisations.values[0]) == 3
    assert float(tab.paper_n_push_total_mean.values[0]) == 19314.8
    text = analysis.render_table(tab)
    assert "| experiment | 3 |" in text.replace("  ", " ")
    cmp = analysis.paper_comparison(tab)
    j = [c for c, _ in analysis.COMPARED].index("n_push_total")
    ours_mean, ours_sd = float(cmp.ours_mean[0, j]), float(cmp.ours_sd[0, j])
    want = (ours_mean - 19314.8) / np.sqrt(ours_sd ** 2 / 3 + 7731.3 ** 2 / 3)
    assert float(cmp.z[0, j]) == pytest.approx(want)


def test_a_vibrating_recess_vibrates_after_the_retreats():
    """With the recess vibrating (docs/model.md §5.2), the automated digger
    vibrates it in the relaxation after each retreat, as the laboratory
    digger did, and not after a forward move: only the retreats' relaxations
    last at least the vibration's duration."""
    duration = 200.0
    shaken = AUTO.replace({"vibration.amplitude": 0.5, "vibration.frequency": 0.2,
                           "vibration.duration": duration})
    ds = run(shaken, 1, seed=0, max_bumps=30, strategy="map", workers=1)
    phase, steps = ds.bump_phase.values[0], ds.relax_steps.values[0]
    n = shaken.relax.dt
    retreat, forward = phase == MovePhase.RETREAT, phase == MovePhase.FORWARD
    assert retreat.sum() >= 5 and forward.sum() >= 5
    assert np.all(steps[retreat] * n >= duration)
    assert np.mean(steps[forward] * n < duration) > 0.5
