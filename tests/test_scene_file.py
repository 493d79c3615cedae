"""The scene file explains itself (``Scene.to_toml``, ``jaxdig show-scene``).

A header says what the file is, that any key or table may be left out, and
the units; every field line carries a comment (meaning, unit, allowed
values) from the one table of field rules, ``jaxdig.scene.FIELD_RULES``,
that the validation reads too. Derived values are written ``"auto"``; old
files' sentinels (``start = []``, ``mass = 0.0``, ``count = 0``) still load.
The round trip stays exact.
"""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from jaxdig.scene import (
    AUTO, FIELD_RULES, PAPER_PROGRAM, SECTIONS, TOML_HEADER, Container, Contact, Digger, Grains, Numerics,
    Protocol, Relax, Scene, SceneError, Stop, _bounds_text, load_scene, preset, preset_names,
)

#: the fields whose sentinel means "derived from others": path -> sentinel
DERIVED = {"grains.count": 0, "digger.start": (), "digger.mass": 0.0, "protocol.retreat": 0.0}

ALL_FIELDS = ["name"] + [f"{sec}.{f.name}" for sec, cls in SECTIONS.items()
                         for f in dataclasses.fields(cls)]


def _write(tmp_path, text: str, name: str = "scene.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _field_lines(text: str) -> dict[str, str]:
    """``section.field`` -> its whole line in a scene file."""
    out, sec = {}, None
    for line in text.splitlines():
        if line.startswith("["):
            sec = line.strip("[]")
        elif line and not line.startswith("#"):
            key = line.split("=", 1)[0].strip()
            out[f"{sec}.{key}" if sec else key] = line
    return out


def _one_line(exc: SceneError, *needles: str) -> str:
    message = str(exc)
    assert message.strip() and "\n" not in message, repr(message)
    for needle in needles:
        assert needle in message, f"{needle!r} not in {message!r}"
    return message


# --------------------------------------------------------------------------
# the table of field rules: complete, and the one the validation reads
# --------------------------------------------------------------------------

def test_every_field_of_every_table_has_a_rule():
    """A new field without a rule (meaning, unit, range) fails here."""
    assert sorted(FIELD_RULES) == sorted(ALL_FIELDS)
    for path, rule in FIELD_RULES.items():
        assert rule.doc.strip(), path
        assert rule.allowed().strip(), path
        assert set(rule.means) <= set(rule.choices), path


def test_every_field_line_has_a_comment():
    text = preset("paper-0.762").to_toml()
    lines = _field_lines(text)
    assert sorted(lines) == sorted(ALL_FIELDS)
    for path, line in lines.items():
        value, _, comment = line.partition("  # ")
        assert comment == FIELD_RULES[path].comment(), line
        assert "#" not in value, line


def test_the_derived_fields_are_the_ones_that_may_be_auto():
    assert {p: r.derived for p, r in FIELD_RULES.items() if r.auto} == DERIVED
    for path, sentinel in DERIVED.items():
        sec, name = path.split(".")
        default = getattr(SECTIONS[sec](), name)
        assert default == sentinel and type(default) is type(sentinel)


NUMERIC = [p for p, r in FIELD_RULES.items() if r.kind in ("number", "integer")]


@pytest.mark.parametrize("path", NUMERIC)
def test_numeric_ranges_in_the_comments_are_the_validated_ones(path):
    """Just outside each bound of a field's rule the section refuses the
    value, in the words its comment gives; at a closed bound it takes it."""
    rule = FIELD_RULES[path]
    sec, name = path.split(".")
    cls = SECTIONS[sec]
    hi = rule.hi(cls()) if callable(rule.hi) else rule.hi
    words = _bounds_text(rule.lo, rule.hi_text if callable(rule.hi) else rule.hi,
                         lo_open=rule.lo_open, hi_open=rule.hi_open)
    assert words in rule.comment()
    for bound, is_open, step in ((rule.lo, rule.lo_open, -1), (hi, rule.hi_open, 1)):
        if bound is None:
            continue
        outside = bound + step * max(1, abs(bound))
        with pytest.raises(SceneError) as info:
            cls(**{name: outside})
        _one_line(info.value, path, _bounds_text(rule.lo, hi, lo_open=rule.lo_open,
                                                 hi_open=rule.hi_open))
        if rule.auto:
            assert f'"{AUTO}"' in str(info.value)
        if not is_open:
            value = getattr(cls(**{name: bound}), name)
            assert value == bound


@pytest.mark.parametrize("path", [p for p, r in FIELD_RULES.items() if r.kind == "choice"])
def test_choices_in_the_comments_are_the_validated_ones(path):
    rule = FIELD_RULES[path]
    sec, name = path.split(".")
    for choice in rule.choices:
        assert f'"{choice}"' in rule.comment()
        assert getattr(SECTIONS[sec](**{name: choice}), name) == choice
    with pytest.raises(SceneError) as info:
        SECTIONS[sec](**{name: "nosuch"})
    _one_line(info.value, path, *rule.choices)


# --------------------------------------------------------------------------
# the header
# --------------------------------------------------------------------------

def test_header_says_what_the_file_is_and_its_units():
    text = preset("tiny").to_toml()
    assert text.startswith(TOML_HEADER + "\n")
    header = " ".join(line.lstrip("# ") for line in TOML_HEADER.splitlines())
    assert all(line.startswith("#") for line in TOML_HEADER.splitlines())
    for words in ("jaxdig scene file", "show-scene", "may be left out", "default",
                  "An empty file", "paper-0.762", f'"{AUTO}"', "grains.count",
                  "digger.start", "digger.mass", "d_s", "m_s", "eps", "t0", "D_d"):
        assert words in header, words


def test_empty_file_is_spec_reading_of_paper_0762(tmp_path):
    """What the header and the README say: an empty file (every key left
    out) is SPEC's reading of the paper-0.762 scene, the preset but for its
    name and ``PAPER_PROGRAM``, named "custom"."""
    empty = load_scene(_write(tmp_path, ""))
    assert empty == Scene() == Scene.from_toml("")
    assert empty.name == "custom" and preset("paper-0.762").name == "paper-0.762"
    assert empty.replace({"name": "paper-0.762", **PAPER_PROGRAM}) == preset("paper-0.762")
    assert empty.n_grains == 262
    assert 'named "custom"' in TOML_HEADER


# --------------------------------------------------------------------------
# exact round trips, comments and all
# --------------------------------------------------------------------------

@pytest.mark.parametrize("name", preset_names())
def test_every_preset_round_trips_exactly(tmp_path, name):
    scene = preset(name)
    text = scene.to_toml()
    assert Scene.from_toml(text) == scene
    assert load_scene(_write(tmp_path, text)) == scene
    assert Scene.from_dict(tomllib.loads(text)) == scene
    assert Scene.from_toml(text).to_toml() == text
    assert Scene.from_toml(text).to_dict() == scene.to_dict()


@pytest.mark.parametrize("name", preset_names())
def test_show_scene_prints_the_commented_file(capsys, name):
    from jaxdig import cli   # here: the rest of the file does not need the CLI

    assert cli.main(["show-scene", name]) == 0
    out = capsys.readouterr().out
    assert out == preset(name).to_toml()
    assert Scene.from_toml(out) == preset(name)


@pytest.mark.parametrize("name", preset_names())
def test_lines_stay_readable(name):
    lines = preset(name).to_toml().splitlines()
    assert max(len(line) for line in lines) <= 130
    # comments aligned within a table, unless a long value pushes its own on
    for block in "\n".join(lines).split("\n\n")[1:]:
        columns = {line.index("  # ") for line in block.splitlines() if "  # " in line}
        assert len(columns) <= 2, block


@pytest.mark.parametrize("name", preset_names())
def test_derived_values_are_written_auto(name):
    scene = preset(name)
    lines = _field_lines(scene.to_toml())
    for path, sentinel in DERIVED.items():
        sec, key = path.split(".")
        value = getattr(getattr(scene, sec), key)
        written = lines[path].split("  # ")[0]
        if value == sentinel:
            assert written.rstrip() == f'{key} = "{AUTO}"'
        else:
            assert AUTO not in written


AUTO_FILE = '[grains]\ncount = "auto"\n[digger]\nstart = "auto"\nmass = "auto"\n'
OLD_FILE = "[grains]\ncount = 0\n[digger]\nstart = []\nmass = 0.0\n"


@pytest.mark.parametrize("text", [AUTO_FILE, OLD_FILE, "[grains]\ncount = 0.0\n[digger]\nmass = 0\n",
                                  "[grains]\n[digger]\n", ""],
                         ids=["auto", "old-sentinels", "old-sentinels-other-types", "keys-left-out",
                              "empty"])
def test_auto_old_sentinels_and_missing_keys_load_alike(tmp_path, text):
    scene = load_scene(_write(tmp_path, text))
    assert scene == Scene()
    assert (scene.grains.count, scene.digger.start, scene.digger.mass) == (0, (), 0.0)
    assert type(scene.grains.count) is int and type(scene.digger.mass) is float
    assert scene.to_dict() == Scene().to_dict()
    lines = _field_lines(scene.to_toml())
    for path in DERIVED:
        assert f'= "{AUTO}"' in lines[path]


def test_old_sentinel_files_of_every_preset_still_load(tmp_path):
    """A file written before "auto" (``count = 0``, ``start = []``,
    ``mass = 0.0``) loads to the same scene."""
    for name in preset_names():
        scene = preset(name)
        old = scene.to_toml().replace('count = "auto"', "count = 0") \
            .replace('start = "auto"', "start = []").replace('mass = "auto"', "mass = 0.0") \
            .replace('retreat = "auto"', "retreat = 0.0")
        assert f'= "{AUTO}"' not in old
        assert load_scene(_write(tmp_path, old, f"{name}.toml")) == scene


def test_auto_through_replace_from_dict_and_the_sections():
    explicit = Scene().replace({"grains.count": 200, "digger.start": [12.0, 10.0],
                                "digger.mass": 99.0})
    assert explicit != Scene()
    back = explicit.replace({"grains.count": AUTO, "digger.start": AUTO, "digger.mass": AUTO})
    assert back == Scene()
    assert explicit.replace(digger={"start": AUTO, "mass": AUTO},
                            grains={"count": AUTO}) == Scene()
    data = Scene().to_dict()
    data["grains"]["count"] = data["digger"]["start"] = data["digger"]["mass"] = AUTO
    assert Scene.from_dict(data) == Scene()
    assert Digger(start=AUTO, mass=AUTO) == Digger() and Grains(count=AUTO) == Grains()
    assert Scene().digger_start == (0.35 * 30.0, 20.556 / 2)
    assert Scene().digger_mass == pytest.approx(11.667 ** 2)


def test_to_dict_keeps_the_sentinels():
    """Results files store ``to_dict()`` and checkpoints compare it, so it
    is as before: the sentinels, not "auto"."""
    d = preset("paper-0.762").to_dict()
    assert (d["grains"]["count"], d["digger"]["start"], d["digger"]["mass"]) == (0, [], 0.0)
    assert preset("paper-0.762").flat()["digger.start"] == []


# --------------------------------------------------------------------------
# bad values: still one line naming the field, "auto" where it is allowed
# --------------------------------------------------------------------------

BAD = [
    ("count-negative", "[grains]\ncount = -3", "grains.count", True),
    ("count-word", '[grains]\ncount = "lots"', "grains.count", True),
    ("count-capital-auto", '[grains]\ncount = "Auto"', "grains.count", True),
    ("count-fraction", "[grains]\ncount = 2.5", "grains.count", True),
    ("mass-negative", "[digger]\nmass = -1.0", "digger.mass", True),
    ("mass-word", '[digger]\nmass = "heavy"', "digger.mass", True),
    ("start-word", '[digger]\nstart = "centre"', "digger.start", True),
    ("start-one-value", "[digger]\nstart = [1.0]", "digger.start", True),
    ("start-outside", "[digger]\nstart = [1.0, 1.0]", "digger.start", False),
    ("dt-auto", '[relax]\ndt = "auto"', "relax.dt", False),
    ("phi-auto", '[grains]\nphi = "auto"', "grains.phi", False),
    ("boundary-auto", '[container]\nboundary = "auto"', "container.boundary", False),
    ("recess-too-large", "[digger]\nrecess = 8.0", "digger.recess", False),
]


@pytest.mark.parametrize("text,path,auto", [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_value_gives_one_line_naming_the_field(tmp_path, text, path, auto):
    file = _write(tmp_path, text + "\n", "bad.toml")
    with pytest.raises(SceneError) as info:
        load_scene(file)
    message = _one_line(info.value, path, str(file))
    assert message.startswith(f"{file}: ")
    if auto:
        assert f'"{AUTO}"' in message
    elif path != "digger.start":
        assert f'must be "{AUTO}"' not in message
    with pytest.raises(SceneError) as info:
        Scene.from_toml(text + "\n")
    _one_line(info.value, path)


def test_bad_value_in_python_names_the_field():
    with pytest.raises(SceneError) as info:
        Scene().replace({"grains.count": -1})
    assert _one_line(info.value, "grains.count") == \
        'grains.count = -1: out of range, must be "auto" or >= 0 and <= 1e6'
    with pytest.raises(SceneError) as info:
        Scene().replace({"digger.mass": "auto-ish"})
    _one_line(info.value, "digger.mass", '"auto" or a number')
    with pytest.raises(SceneError) as info:
        Digger(start=(1.0, 2.0, 3.0))
    _one_line(info.value, "digger.start", '[x, y] or "auto"')


def test_not_toml_names_the_source():
    with pytest.raises(SceneError) as info:
        Scene.from_toml("this = = not toml", source="mine.toml")
    _one_line(info.value, "mine.toml")
