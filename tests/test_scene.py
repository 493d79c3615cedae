"""Scenes: SPEC defaults, presets, exact TOML round trips, and validation.

Every bad value must raise :class:`SceneError` with a one-line message that
names the offending field, whether it comes from Python or from a TOML file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxdig.scene import (
    PAPER_PROGRAM, PHI_MAX, PRESET_DESCRIPTIONS, SECTIONS, SPEC_READING, Container, Contact, Digger, Grains, Numerics,
    Protocol, Relax, Scene, SceneError, Stop, load_scene, preset, preset_names,
)


def _write(tmp_path, text: str, name: str = "scene.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _assert_one_line(exc: SceneError, field: str) -> None:
    message = str(exc)
    assert message.strip(), "empty message"
    assert "\n" not in message, f"message is not one line: {message!r}"
    assert field in message, f"{field!r} not named in {message!r}"


# --------------------------------------------------------------------------
# defaults and derived quantities (docs/model.md §1-5)
# --------------------------------------------------------------------------

SPEC_DEFAULTS = [
    ("grains.size_ratio", 1.6667),
    ("grains.small_fraction", 0.5),
    ("grains.phi", 0.762),
    ("digger.diameter", 11.667),
    ("digger.recess", 2.0),
    ("digger.heading", 0.0),
    ("container.length", 30.0),
    ("container.width", 20.556),
    ("container.boundary", "walls"),
    ("contact.eps", 1.0),
    ("contact.b_n", 0.2),
    ("contact.b_t", 0.2),
    ("contact.mu", 5.0),
    ("contact.digger_damping", False),
    ("protocol.alpha_x", 5.0),
    ("protocol.alpha_y", 2.0),
    ("protocol.sigma", 0.005),
    ("protocol.eject_offset", 3.0),
    ("relax.tol_pe", 1e-12),
    ("relax.tol_ke", 1e-12),
    ("stop.max_ejections", 50),
    ("stop.max_travel", 1.0),
    ("numerics.dtype", "float64"),
]


def test_default_relaxer_is_the_documented_deviation():
    """docs/model.md §5's relaxation is damped Verlet at dt 0.05; jaxdig's default is
    the hybrid at dt 0.2, creep from 1e-6 at creep_dt 1.5 by the 3-stage
    Chebyshev step, switch 1e-10 (chosen from the accuracy-cost benchmarks,
    README "Performance"), and SPEC's is two values away."""
    rx = Scene().relax
    assert (rx.method, rx.dt, rx.switch, rx.scheme) == ("hybrid", 0.2, 1e-10, "one-eval")
    assert (rx.creep_switch, rx.creep_dt, rx.creep_stages) == (1e-6, 1.5, 3)
    # the half list pruned per pair (numerics.neighbor_format), measured
    # faster (benchmarks/archive/neighbor_format.py --formats); the half list's
    # forces bit for bit, the dense list's to rounding
    assert Scene().numerics.neighbor_format == "half-pruned"
    spec = Scene().replace({"relax.method": "verlet", "relax.dt": 0.05}).relax
    assert (spec.method, spec.dt, spec.tol_pe, spec.tol_ke) == ("verlet", 0.05, 1e-12, 1e-12)


@pytest.mark.parametrize("key,expected", SPEC_DEFAULTS, ids=[k for k, _ in SPEC_DEFAULTS])
def test_default_equals_spec(key, expected):
    section, name = key.split(".")
    value = getattr(getattr(Scene(), section), name)
    assert value == expected
    assert type(value) is type(expected)


def test_default_derived_quantities():
    scene = Scene()
    assert scene.digger_start == pytest.approx((0.35 * 30.0, 20.556 / 2))
    assert scene.digger_mass == pytest.approx(11.667 ** 2)
    assert scene.heading_vector == pytest.approx((1.0, 0.0))
    assert scene.box == (30.0, 20.556)
    assert not scene.periodic
    assert scene.free_area == pytest.approx(30.0 * 20.556 - math.pi * 11.667 ** 2 / 4)
    assert scene.mean_grain_area == pytest.approx(math.pi / 4 * (1 + 1.6667 ** 2) / 2)
    assert scene.n_small == scene.n_grains // 2


def test_default_scene_is_paper_0762_at_spec_reading():
    # the Scene defaults are SPEC's reading; the paper presets are the
    # authors' program's, SPEC_READING away
    assert Scene(name="paper-0.762") == preset("paper-0.762").replace(SPEC_READING)
    assert Scene(name="paper-0.762").replace(PAPER_PROGRAM) == preset("paper-0.762")
    assert set(SPEC_READING) == set(PAPER_PROGRAM)
    assert all(Scene().flat()[k] == v for k, v in SPEC_READING.items())


def test_paper_presets_drag_is_the_programs_in_box_units():
    # docs/model.md §3: the authors' program reads mu = 5 in units of its square box of
    # side 1, i.e. 5 d_s / L in ours
    for name in ("paper-0.762", "paper-0.686", "paper-0.610", "paper-0.762-pbc"):
        scene = preset(name)
        assert scene.container.length == scene.container.width == 30.0
        assert scene.contact.mu * scene.container.length == pytest.approx(5.0, rel=1e-15)
        # underdamped there: the hybrid's creep would not apply, the presets
        # relax by damped Verlet with coasting
        assert not scene.overdamped and scene.relax.method == "verlet" and scene.relax.coast


def test_default_effects():
    effects = Scene().effects()
    assert effects.walls and not effects.periodic
    assert effects.normal_damping and effects.tangential_damping
    assert not effects.digger_damping
    assert effects.recess and effects.drag


@pytest.mark.parametrize("changes,name,expected", [
    ({"contact.mu": 0.0}, "drag", False),
    ({"contact.b_n": 0.0}, "normal_damping", False),
    ({"contact.b_t": 0.0}, "tangential_damping", False),
    ({"contact.digger_damping": True}, "digger_damping", True),
    ({"contact.digger_damping": True, "contact.b_n": 0.0, "contact.b_t": 0.0},
     "digger_damping", False),
    ({"digger.recess": 0.0}, "recess", False),
    ({"container.boundary": "periodic"}, "walls", False),
    ({"container.boundary": "periodic"}, "periodic", True),
])
def test_effects_follow_scene(changes, name, expected):
    assert getattr(Scene().replace(changes).effects(), name) is expected


def test_heading_and_explicit_start():
    scene = Scene().replace({"digger.heading": 90.0, "digger.start": [12.0, 10.0]})
    assert scene.heading_vector == pytest.approx((0.0, 1.0))
    assert scene.digger_start == (12.0, 10.0)
    assert scene.digger.start == (12.0, 10.0)


def test_explicit_mass_overrides_area_rule():
    assert Scene().replace({"digger.mass": 7.5}).digger_mass == 7.5


# --------------------------------------------------------------------------
# presets
# --------------------------------------------------------------------------

def test_paper_0762_has_262_grains_in_spec_box_and_407_in_the_square():
    scene = preset("paper-0.762").replace(SPEC_READING)
    assert scene.n_grains == 262
    assert scene.n_base_grains == 262
    assert scene.n_small == 131
    # the square box of side 30 at the same phi
    assert preset("paper-0.762").n_grains == 407


@pytest.mark.parametrize("name,phi,count", [
    ("paper-0.686", 0.686, 237),
    ("paper-0.610", 0.610, 211),
])
def test_thinned_presets(name, phi, count):
    scene = preset(name).replace(SPEC_READING)
    assert scene.n_base_grains == 262
    assert scene.n_grains == count
    actual_phi = scene.n_grains * scene.mean_grain_area / scene.free_area
    assert actual_phi == pytest.approx(phi, abs=0.005)
    assert scene.container == preset("paper-0.762").replace(SPEC_READING).container
    assert preset(name).container == preset("paper-0.762").container
    assert preset(name).digger == preset("paper-0.762").digger


def test_pbc_preset_differs_only_in_boundary():
    pbc, walls = preset("paper-0.762-pbc"), preset("paper-0.762")
    assert pbc.periodic and pbc.n_grains == walls.n_grains == 407
    assert pbc.replace(name=walls.name, **{"container.boundary": "walls"}) == walls


def test_tiny_preset_is_small():
    scene = preset("tiny")
    assert 20 <= scene.n_grains <= 100
    assert scene.stop.max_bumps <= 100


def test_every_preset_has_a_description():
    assert preset_names() == list(PRESET_DESCRIPTIONS)
    assert all(PRESET_DESCRIPTIONS[name].strip() for name in preset_names())


@pytest.mark.parametrize("name", preset_names())
def test_preset_is_fresh_and_named(name):
    scene = preset(name)
    assert scene.name == name
    assert preset(name) == scene


def test_unknown_preset():
    with pytest.raises(SceneError) as info:
        preset("paper-0.999")
    _assert_one_line(info.value, "paper-0.999")


@pytest.mark.parametrize("name", [n for n in preset_names() if n.startswith("paper-")])
def test_a_paper_preset_at_spec_s_reading_is_one_suffix_away(name):
    """``NAME+spec``: the row at SPEC's reading (mu = 5, the experiment's
    box, the hybrid), under the row's own name, so that its analysis finds
    the paper's row; the suffix is for the paper presets only."""
    spec = preset(name + "+spec")
    assert spec == preset(name).replace(SPEC_READING)
    assert spec.name == name
    assert (spec.contact.mu, spec.container.width, spec.relax.method) == (5.0, 20.556, "hybrid")
    with pytest.raises(SceneError) as info:
        preset("tiny+spec")
    _assert_one_line(info.value, "tiny+spec")
    assert "+spec for SPEC's reading" in str(info.value)


# --------------------------------------------------------------------------
# TOML round trips
# --------------------------------------------------------------------------

@pytest.mark.parametrize("name", preset_names())
def test_preset_round_trips_through_toml(tmp_path, name):
    scene = preset(name)
    text = scene.to_toml()
    loaded = load_scene(_write(tmp_path, text))
    assert loaded == scene
    assert loaded.to_toml() == text
    assert Scene.from_dict(tomllib.loads(text)) == scene


def test_custom_scene_round_trips(tmp_path):
    scene = Scene(
        name='odd "name" \\ with\ttab\nnewline \x7f and é',
        container=Container(length=40.5, width=25.25, boundary="periodic"),
        grains=Grains(size_ratio=1.4, small_fraction=0.3, count=120, thin_fraction=0.1),
        digger=Digger(diameter=9.0, recess=1.25, start=(14.0, 12.5), heading=-30.0, mass=50.0),
        contact=Contact(eps=2.0, b_n=0.0, b_t=0.35, mu=1e-3, digger_damping=True),
        protocol=Protocol(alpha_x=4.0, alpha_y=0.0, sigma=0.01, eject_offset=2.5,
                          kind="automated", forward=0.03, retreat=0.02, attempts=12,
                          forward_moves=3),
        relax=Relax(method="fire", scheme="reference", dt=0.02, tol_pe=1e-14, tol_ke=3e-13,
                    max_steps=12345),
        stop=Stop(max_ejections=7, max_travel=0.5, max_bumps=999),
        numerics=Numerics(dtype="float32", skin=0.3, capacity=2.0, chunk_steps=100,
                          record_capacity=8),
    )
    text = scene.to_toml()
    loaded = load_scene(_write(tmp_path, text))
    assert loaded == scene
    assert loaded.to_toml() == text
    assert Scene.from_dict(tomllib.loads(text)) == scene
    # explicit count, start, mass and retreat are written as themselves, not "auto"
    # (the name, with its odd characters, aside)
    values = "".join(line.partition("#")[0] for line in text.splitlines()
                     if not line.startswith("name"))
    assert '"auto"' not in values


@settings(max_examples=60, deadline=None)
@given(
    length=st.floats(28.0, 1e4),
    phi=st.floats(0.01, 0.8),
    dt=st.floats(1e-6, 10.0),
    tol=st.floats(1e-300, 1.0),
    heading=st.floats(-360.0, 360.0),
    max_bumps=st.integers(1, 10**8),
)
def test_round_trip_is_exact(length, phi, dt, tol, heading, max_bumps):
    scene = Scene().replace({
        "container.length": length, "grains.phi": phi, "relax.dt": dt,
        "relax.tol_pe": tol, "digger.heading": heading, "stop.max_bumps": max_bumps,
    })
    text = scene.to_toml()
    loaded = Scene.from_dict(tomllib.loads(text))
    assert loaded == scene
    assert loaded.to_toml() == text


def test_missing_sections_and_keys_take_defaults(tmp_path):
    path = _write(tmp_path, 'name = "short"\n[relax]\ndt = 0.02\n')
    assert load_scene(path) == Scene(name="short", relax=Relax(dt=0.02))
    assert load_scene(_write(tmp_path, "", "empty.toml")) == Scene()


def test_numbers_are_coerced(tmp_path):
    scene = load_scene(_write(tmp_path, "[container]\nlength = 30\n[grains]\ncount = 100.0\n"))
    assert scene.container.length == 30.0 and type(scene.container.length) is float
    assert scene.grains.count == 100 and type(scene.grains.count) is int
    assert scene.n_grains == 100


def test_flat_and_json_views():
    scene = preset("tiny")
    flat = scene.flat()
    assert flat["name"] == "tiny"
    assert flat["relax.dt"] == scene.relax.dt == 0.1
    assert flat["digger.start"] == [5.6, 6.0]
    assert len(flat) == 1 + sum(len(dataclasses.fields(cls)) for cls in SECTIONS.values())
    assert Scene.from_dict(json.loads(json.dumps(scene.to_json_dict()))) == scene


# --------------------------------------------------------------------------
# replace and immutability
# --------------------------------------------------------------------------

def test_replace_dotted_keys():
    base = Scene()
    scene = base.replace({"relax.dt": 0.02, "stop.max_bumps": 50}, name="changed")
    assert scene.relax.dt == 0.02
    assert scene.stop.max_bumps == 50
    assert scene.name == "changed"
    assert scene.relax.tol_pe == base.relax.tol_pe
    assert base.relax.dt == 0.2


def test_replace_keyword_dotted_keys():
    assert Scene().replace(**{"grains.phi": 0.7}).grains.phi == 0.7


def test_replace_whole_section():
    scene = Scene().replace(relax=Relax(dt=0.01), stop={"max_bumps": 3})
    assert scene.relax == Relax(dt=0.01)
    assert scene.stop == Stop(max_bumps=3)


def test_replace_validates_again():
    with pytest.raises(SceneError) as info:
        Scene().replace({"digger.recess": 6.0})
    _assert_one_line(info.value, "digger.recess")


def test_scene_is_frozen():
    scene = Scene()
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.name = "x"
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.relax.dt = 1.0


def test_scene_is_hashable():
    assert len({preset("tiny"), preset("tiny"), Scene()}) == 2


# --------------------------------------------------------------------------
# bad input: every case names its field in one line
# --------------------------------------------------------------------------

BAD_TOML = [
    ("length-negative", "[container]\nlength = -1.0", "container.length"),
    ("length-zero", "[container]\nlength = 0.0", "container.length"),
    ("length-huge", "[container]\nlength = 1e9", "container.length"),
    ("length-huge-int", "[container]\nlength = 1000000000000000000000000000000", "container.length"),
    ("length-string", '[container]\nlength = "30"', "container.length"),
    ("width-nan", "[container]\nwidth = nan", "container.width"),
    ("width-inf", "[container]\nwidth = inf", "container.width"),
    ("width-overflow", "[container]\nwidth = 1e400", "container.width"),
    ("boundary-unknown", '[container]\nboundary = "mirror"', "container.boundary"),
    ("boundary-number", "[container]\nboundary = 1", "container.boundary"),
    ("phi-above-disk-limit", f"[grains]\nphi = {PHI_MAX + 0.01}", "grains.phi"),
    ("phi-zero", "[grains]\nphi = 0.0", "grains.phi"),
    ("phi-negative", "[grains]\nphi = -0.5", "grains.phi"),
    ("phi-no-grains", "[grains]\nphi = 1e-6", "grains.phi"),
    ("phi-thinned-base-too-dense", "[grains]\nphi = 0.85\nthin_fraction = 0.2", "grains.phi"),
    ("phi-bool", "[grains]\nphi = true", "grains.phi"),
    ("size-ratio-below-one", "[grains]\nsize_ratio = 0.5", "grains.size_ratio"),
    ("small-fraction-above-one", "[grains]\nsmall_fraction = 1.5", "grains.small_fraction"),
    ("count-fractional", "[grains]\ncount = 2.5", "grains.count"),
    ("count-negative", "[grains]\ncount = -3", "grains.count"),
    ("count-bool", "[grains]\ncount = true", "grains.count"),
    ("count-does-not-fit", "[grains]\ncount = 100000", "grains.count"),
    ("thin-fraction-too-large", "[grains]\nthin_fraction = 0.95", "grains.thin_fraction"),
    ("diameter-zero", "[digger]\ndiameter = 0.0", "digger.diameter"),
    ("diameter-does-not-fit", "[digger]\ndiameter = 25.0", "digger.diameter"),
    ("diameter-too-large-periodic",
     '[container]\nboundary = "periodic"\n[digger]\ndiameter = 19.5', "digger.diameter"),
    ("recess-equals-radius", "[digger]\nrecess = 5.8335", "digger.recess"),
    ("recess-above-radius", "[digger]\nrecess = 8.0", "digger.recess"),
    ("recess-negative", "[digger]\nrecess = -0.5", "digger.recess"),
    ("start-outside", "[digger]\nstart = [1.0, 1.0]", "digger.start"),
    ("start-one-value", "[digger]\nstart = [1.0]", "digger.start"),
    ("start-string-entry", '[digger]\nstart = ["a", 2.0]', "digger.start"),
    ("start-not-a-list", "[digger]\nstart = 10.0", "digger.start"),
    ("heading-huge", "[digger]\nheading = 720.0", "digger.heading"),
    ("mass-negative", "[digger]\nmass = -1.0", "digger.mass"),
    ("eps-zero", "[contact]\neps = 0.0", "contact.eps"),
    ("b-n-nan", "[contact]\nb_n = nan", "contact.b_n"),
    ("mu-negative", "[contact]\nmu = -5.0", "contact.mu"),
    ("digger-damping-number", "[contact]\ndigger_damping = 1", "contact.digger_damping"),
    ("digger-damping-string", '[contact]\ndigger_damping = "yes"', "contact.digger_damping"),
    ("sigma-zero", "[protocol]\nsigma = 0.0", "protocol.sigma"),
    ("sigma-above-one", "[protocol]\nsigma = 2.0", "protocol.sigma"),
    ("alpha-x-negative", "[protocol]\nalpha_x = -1.0", "protocol.alpha_x"),
    ("eject-offset-inf", "[protocol]\neject_offset = inf", "protocol.eject_offset"),
    ("method-unknown", '[relax]\nmethod = "euler"', "relax.method"),
    ("scheme-unknown", '[relax]\nscheme = "rk4"', "relax.scheme"),
    ("dt-zero", "[relax]\ndt = 0.0", "relax.dt"),
    ("dt-minus-inf", "[relax]\ndt = -inf", "relax.dt"),
    ("creep-switch-negative", "[relax]\ncreep_switch = -1e-7", "relax.creep_switch"),
    ("creep-switch-nan", "[relax]\ncreep_switch = nan", "relax.creep_switch"),
    ("creep-dt-zero", "[relax]\ncreep_dt = 0.0", "relax.creep_dt"),
    ("creep-dt-huge", "[relax]\ncreep_dt = 1e6", "relax.creep_dt"),
    ("creep-stages-zero", "[relax]\ncreep_stages = 0", "relax.creep_stages"),
    ("creep-stages-huge", "[relax]\ncreep_stages = 65", "relax.creep_stages"),
    ("creep-stages-fraction", "[relax]\ncreep_stages = 2.5", "relax.creep_stages"),
    ("tol-pe-zero", "[relax]\ntol_pe = 0.0", "relax.tol_pe"),
    ("tol-ke-above-one", "[relax]\ntol_ke = 2.0", "relax.tol_ke"),
    ("max-steps-zero", "[relax]\nmax_steps = 0", "relax.max_steps"),
    ("max-steps-huge-float", "[relax]\nmax_steps = 1e30", "relax.max_steps"),
    ("max-ejections-zero", "[stop]\nmax_ejections = 0", "stop.max_ejections"),
    ("max-bumps-string", '[stop]\nmax_bumps = "many"', "stop.max_bumps"),
    ("max-travel-negative", "[stop]\nmax_travel = -1.0", "stop.max_travel"),
    ("dtype-unknown", '[numerics]\ndtype = "float16"', "numerics.dtype"),
    ("skin-negative", "[numerics]\nskin = -0.1", "numerics.skin"),
    ("capacity-below-one", "[numerics]\ncapacity = 0.5", "numerics.capacity"),
    ("chunk-steps-zero", "[numerics]\nchunk_steps = 0", "numerics.chunk_steps"),
    ("neighbor-format-unknown", '[numerics]\nneighbor_format = "sparse"', "numerics.neighbor_format"),
    ("unknown-key", "[container]\nheight = 3.0", "container.height"),
    ("unknown-section", "[walls]\nstiffness = 1.0", "walls"),
    ("unknown-top-level-key", "foo = 1", "foo"),
    ("section-not-a-table", "container = 5", "container"),
    ("name-number", "name = 5", "name"),
    ("name-empty", 'name = ""', "name"),
]


@pytest.mark.parametrize("text,field", [c[1:] for c in BAD_TOML], ids=[c[0] for c in BAD_TOML])
def test_bad_toml_value(tmp_path, text, field):
    with pytest.raises(SceneError) as info:
        load_scene(_write(tmp_path, text + "\n"))
    _assert_one_line(info.value, field)


BAD_PYTHON = [
    ("length-huge-int", lambda: Container(length=10 ** 400), "container.length"),
    ("width-none", lambda: Container(width=None), "container.width"),
    ("start-tuple-of-three", lambda: Digger(start=(1.0, 2.0, 3.0)), "digger.start"),
    ("start-nan", lambda: Digger(start=(math.nan, 2.0)), "digger.start"),
    ("max-bumps-bool", lambda: Stop(max_bumps=True), "stop.max_bumps"),
    ("max-bumps-nan", lambda: Stop(max_bumps=math.nan), "stop.max_bumps"),
    ("section-wrong-type", lambda: Scene(relax=Stop()), "relax"),
    ("name-none", lambda: Scene(name=None), "name"),
    ("replace-unknown-field", lambda: Scene().replace({"relax.nosuch": 1}), "relax.nosuch"),
    ("replace-unknown-section", lambda: Scene().replace({"nosuch.dt": 1}), "nosuch.dt"),
    ("replace-unknown-key", lambda: Scene().replace(nosuch=1), "nosuch"),
    ("replace-section-not-a-table", lambda: Scene().replace(relax=5), "relax"),
    ("replace-section-bad-value", lambda: Scene().replace(relax={"dt": "x"}), "relax.dt"),
    ("from-dict-not-a-table", lambda: Scene.from_dict([1, 2]), "scene"),
]


@pytest.mark.parametrize("make,field", [c[1:] for c in BAD_PYTHON], ids=[c[0] for c in BAD_PYTHON])
def test_bad_python_value(make, field):
    with pytest.raises(SceneError) as info:
        make()
    _assert_one_line(info.value, field)


def test_scene_error_is_a_value_error():
    assert issubclass(SceneError, ValueError)


@pytest.mark.parametrize("content", [
    "this is = = not toml",
    "[container\nlength = 1.0",
    "[grains]\ncount = " + "1" * 5000,
    b"\xff\xfe\x00 binary",
], ids=["garbage", "unclosed-table", "int-too-long", "not-utf8"])
def test_file_not_toml(tmp_path, content):
    path = tmp_path / "broken.toml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    _assert_one_line(info.value, "broken.toml")


def test_file_missing(tmp_path):
    with pytest.raises(SceneError) as info:
        load_scene(tmp_path / "nosuch.toml")
    _assert_one_line(info.value, "nosuch.toml")


def test_file_is_a_directory(tmp_path):
    with pytest.raises(SceneError) as info:
        load_scene(tmp_path)
    _assert_one_line(info.value, str(tmp_path))
