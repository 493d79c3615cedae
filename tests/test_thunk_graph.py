"""The replay of XLA's CPU thunk executor in ``benchmarks/thunk_graph.py``
(issue 4, thread hand-offs): the replay itself on small hand-made graphs,
and, under ``-m slow``, that none of the compiled engine's step loops has
more thunks ready at once than the runtime's split threshold."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import thunk_graph as tg  # noqa: E402


def _fused(name, *operands, shape="f64[4]{0}"):
    ops = ", ".join(f"%{o}" for o in operands)
    return f"%{name} = {shape} fusion({ops}), kind=kLoop, calls=%c"


def test_replay_splits_a_wide_graph_and_not_a_chain():
    """Ten thunks that all read the parameter and write their own buffers
    are ready at once: popping the first leaves 9 > 8, a split. Chained
    through their buffers, only one is ever ready."""
    param = ["%p = f64[4]{0} parameter(0)"]
    slices = {"p": [(0, 0, 32)]}
    wide = param + [_fused(f"f{k}", "p") for k in range(10)]
    chain = param + [_fused("f0", "p")] + [_fused(f"f{k}", f"f{k - 1}") for k in range(1, 10)]
    for k in range(10):
        slices[f"f{k}"] = [(k + 1, 0, 32)]
    out = tg.replay(*tg.body_graph(wide, slices))
    assert out == {"thunks": 10, "sources": 10, "most_ready_after_pop": 9, "splitting_pops": 1}
    out = tg.replay(*tg.body_graph(chain, slices))
    assert out == {"thunks": 10, "sources": 1, "most_ready_after_pop": 0, "splitting_pops": 0}


def test_replay_orders_thunks_that_share_a_buffer():
    """Independent in their data, ten thunks that write one reused buffer
    (as buffer assignment reuses temporaries) must run one after the other:
    write after write is a conflict."""
    lines = ["%p = f64[4]{0} parameter(0)"] + [_fused(f"f{k}", "p") for k in range(10)]
    slices = {"p": [(0, 0, 32)], **{f"f{k}": [(1, 0, 32)] for k in range(10)}}
    thunks, preds = tg.body_graph(lines, slices)
    assert preds["f5"] == ["f0", "f1", "f2", "f3", "f4"]
    assert tg.replay(thunks, preds)["splitting_pops"] == 0


def test_replay_sees_through_tuples_and_bitcasts():
    """A read through ``get-tuple-element`` of the loop parameter and through
    a bitcast conflicts with a write of the same loop-carried buffer."""
    lines = ["%arg = (f64[4]{0}, f64[4]{0}) parameter(0)",
             "%a = f64[4]{0} get-tuple-element(%arg), index=0",
             "%b = f64[2,2]{1,0} bitcast(%a)",
             _fused("reader", "b"),
             _fused("writer", "reader")]
    slices = {"arg{0}": [(0, 0, 32)], "arg{1}": [(1, 0, 32)], "reader": [(2, 0, 32)],
              "writer": [(0, 0, 32)]}
    thunks, preds = tg.body_graph(lines, slices)
    assert thunks == ["reader", "writer"]
    assert preds["writer"] == ["reader"]


@pytest.mark.slow
def test_the_engine_step_loops_never_split(tmp_path):
    """The default hybrid's three phase loops (damped, creep, FIRE) and the
    damped Verlet's step loop, compiled for paper-0.762: never more than 8
    thunks ready after a pop, so XLA's runtime runs them on the calling
    thread (``model.forces`` orders the per-grain terms after the pair
    terms; the phase steps write no constants; the skin check waits for the
    energy). A change that widens a step's graph fails here."""
    for method, loops in (("hybrid", 3), ("verlet", 1)):
        rows = tg.analyse(tg.dump_engine("paper-0.762", method, tmp_path / method), method)
        steps = [r for r in rows if r["role"].startswith("step loop")]
        assert len(steps) == loops, rows
        for r in steps:
            assert r["splitting_pops"] == 0, r
