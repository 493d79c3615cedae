"""Malformed input through the Python API: :func:`jaxdig.run`, the scene's
numbers, TOML files and :func:`jaxdig.analysis.analyze`.

Every case must raise a one-line error that names the argument (or field)
before anything is computed: the engine and the packing growth are replaced
by stubs that fail the test if a case gets that far. A bad checkpoint path,
in particular, must be refused up front, not at the run's first checkpoint
after the work it would have saved. (It stubs the internal engine,
``jaxdig._engine.api``, to see that nothing gets that far.)
"""

from __future__ import annotations

import numpy as np
import pytest

from jaxdig import api as jaxdig_api
from jaxdig._engine import api as engine_api
from jaxdig.errors import ArgumentError, JaxdigError
from jaxdig.packing import Packings
from jaxdig.scene import SceneError, load_scene, preset

TINY = preset("tiny")


@pytest.fixture
def nothing_runs(monkeypatch):
    """Running the realisations, here or on workers, fails the test."""
    def forbidden(*args, **kwargs):
        raise AssertionError("the call got past its checks and started computing")
    monkeypatch.setattr(engine_api, "run_here", forbidden)
    monkeypatch.setattr(engine_api, "run_groups", forbidden)


def _packings(r: int, n: int, bad: bool = False) -> Packings:
    pos = np.ones((r, n, 2))
    if bad:
        pos[0, 0, 0] = np.nan
    return Packings(positions=pos, diameters=np.ones((r, n)),
                    digger_position=np.ones((r, 2)), phi=np.full(r, 0.6),
                    max_overlap=np.zeros(r), indices=np.arange(r),
                    converged=np.ones(r, bool), steps=np.zeros(r, int),
                    stage_steps=np.zeros((r, 1), int))


def _cases(tmp):
    n = TINY.n_grains
    (tmp / "adir").mkdir()
    return [
        ("scene-str", dict(scene="tiny"), "scene = 'tiny'"),
        ("realisations-str", dict(realisations="10"), "realisations = '10'"),
        ("realisations-float", dict(realisations=1.5), "realisations = 1.5"),
        ("realisations-floats", dict(realisations=[1.7, 2.2]), "the indices must be integers"),
        ("realisations-dict", dict(realisations={0: 1}), "realisations = {0: 1}"),
        ("realisations-bool", dict(realisations=True), "realisations = True"),
        ("realisations-huge", dict(realisations=2 ** 40), "[1, 2**31)"),
        ("realisations-zero", dict(realisations=0), "realisations = 0"),
        ("realisations-repeated", dict(realisations=[1, 1]), "distinct"),
        ("seed-float", dict(seed=1.5), "seed = 1.5"),
        ("seed-negative", dict(seed=-1), "seed = -1"),
        ("seed-huge", dict(seed=2 ** 70), "[0, 2**63)"),
        ("seed-none", dict(seed=None), "seed = None"),
        ("strategy", dict(strategy="fast"), "strategy = 'fast'"),
        ("workers", dict(workers=0), "workers = 0"),
        ("checkpoint-every-str", dict(checkpoint_every="x"), "checkpoint_every = 'x'"),
        ("checkpoint-every-nan", dict(checkpoint_every=float("nan")), "checkpoint_every = nan"),
        ("checkpoint-every-inf", dict(checkpoint_every=float("inf")), "checkpoint_every = inf"),
        ("checkpoint-every-negative", dict(checkpoint_every=-1), "checkpoint_every = -1"),
        ("capacity-str", dict(capacity="x"), "capacity = 'x'"),
        ("capacity-negative", dict(capacity=-5), "capacity = -5"),
        ("capacity-fraction", dict(capacity=0.5), "capacity = 0.5"),
        ("executor", dict(executor="pool"), "executor = 'pool'"),
        ("resume-without-checkpoint", dict(resume=True), "resume = True: needs checkpoint"),
        ("checkpoint-missing-dir", dict(checkpoint=str(tmp / "no" / "c.ckpt")), "does not exist"),
        ("checkpoint-is-dir", dict(checkpoint=str(tmp / "adir")), "is a directory"),
        ("checkpoint-type", dict(checkpoint=3), "checkpoint = 3"),
        ("push-table-shape", dict(push_table=np.zeros((3, 4, 2))), "push_table: shape (3, 4, 2)"),
        ("push-table-nan", dict(push_table=np.full((2, 4, 2), np.nan)), "push_table: must be finite"),
        ("packings-type", dict(packings=np.zeros((2, n, 2))), "packings: must be jaxdig.Packings"),
        ("packings-grains", dict(packings=_packings(2, n + 1)), f"must be (2, {n}, 2)"),
        ("packings-realisations", dict(packings=_packings(3, n)), f"must be (2, {n}, 2)"),
        ("packings-nan", dict(packings=_packings(2, n, bad=True)), "positions must be finite"),
    ]



@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    return _cases(tmp_path_factory.mktemp("api"))


def test_every_bad_run_argument_is_one_line_naming_it(cases, nothing_runs, tmp_path):
    assert len(cases) >= 30
    seen = set()
    for case_id, kwargs, needle in cases:
        call = dict(scene=TINY, realisations=2)
        call.update(kwargs)
        before = sorted(p.name for p in tmp_path.iterdir())
        with pytest.raises(ArgumentError) as info:
            jaxdig_api.run(call.pop("scene"), **call)
        message = str(info.value)
        assert "\n" not in message, (case_id, message)
        assert needle in message, (case_id, message)
        assert isinstance(info.value, ValueError) and isinstance(info.value, JaxdigError)
        assert sorted(p.name for p in tmp_path.iterdir()) == before, case_id
        seen.add(case_id)
    assert len(seen) == len(cases)


def test_the_checks_let_a_good_call_through(nothing_runs, tmp_path):
    """The control case: good arguments (a list of indices, a numpy seed, a
    writable checkpoint directory, a push table of the right shape) pass
    every check and reach the engine, and the probe of the checkpoint's
    directory leaves nothing behind."""
    with pytest.raises(AssertionError, match="got past its checks"):
        jaxdig_api.run(TINY, [0, 3], seed=np.int64(5), checkpoint=tmp_path / "c.ckpt",
                   checkpoint_every=0, capacity=8, push_table=np.zeros((2, 4, 2)))
    assert list(tmp_path.iterdir()) == []


def test_numpy_scalars_are_numbers_in_a_scene():
    """NumPy's scalars are numbers like Python's: np.int64 for an integer
    field, np.float32 for a real one (stored as Python numbers, so the TOML
    round trip stays exact); a fractional or boolean value is still refused."""
    scene = TINY.replace({"relax.max_steps": np.int64(5000), "relax.dt": np.float32(0.125)})
    assert scene.relax.max_steps == 5000 and type(scene.relax.max_steps) is int
    assert scene.relax.dt == 0.125 and type(scene.relax.dt) is float
    for bad, needle in [(np.float32(0.5), "must be an integer"), (np.bool_(True), "got bool")]:
        with pytest.raises(SceneError, match=f"relax.max_steps = .*{needle}"):
            TINY.replace({"relax.max_steps": bad})


def test_a_bad_value_in_a_toml_file_names_the_file_and_the_field(tmp_path):
    path = tmp_path / "nan.toml"
    path.write_text("[grains]\nphi = nan\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "grains.phi = nan" in message
    assert message.count(str(path)) == 1 and "\n" not in message
    path.write_text("[grains]\nbogus = 1\n")
    with pytest.raises(SceneError, match=r"nan.toml: grains.bogus: unknown field"):
        load_scene(path)


@pytest.mark.parametrize("seed, needle", [(-1, "seed = -1"), (1.5, "seed = 1.5"),
                                          (None, "seed = None")])
def test_analyze_refuses_a_bad_seed_before_any_work(seed, needle):
    from jaxdig import analysis
    with pytest.raises(JaxdigError, match=needle):
        analysis.fit_power_laws(np.array([[1.0, 2.0, 3.0]]), seed=seed)
    with pytest.raises(JaxdigError, match="ds: must be a jaxdig results dataset"):
        analysis.analyze(None)


def test_table_and_render_table_name_what_they_were_given():
    from jaxdig import analysis
    import xarray as xr
    one = xr.Dataset(attrs={"jaxdig_kind": "results"})
    with pytest.raises(JaxdigError, match="datasets: must be a list .* got one dataset"):
        analysis.table(one)
    with pytest.raises(JaxdigError, match="datasets: each must be .* got NoneType"):
        analysis.table([None])
    with pytest.raises(JaxdigError, match="tab: must be the dataset of analysis.table.*'results'"):
        analysis.render_table(one)


def test_scene_replace_names_a_bad_change():
    with pytest.raises(SceneError, match=r"changes = 'relax.dt=0.1': must be a mapping"):
        TINY.replace("relax.dt=0.1")
    with pytest.raises(SceneError, match=r"1: a scene field is named by a string"):
        TINY.replace({1: 2})
