"""The fidelity fit's bookkeeping (scripts/fidelity_fit.py): candidates are
the row's preset with the same changes, the drag tied to the box side; the
summary block is written from results, fitted and held-out rows apart, and
only between its markers. No simulation runs here."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fit():
    spec = importlib.util.spec_from_file_location("fidelity_fit", ROOT / "scripts" / "fidelity_fit.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_box_candidate_ties_the_drag_to_the_side(fit):
    for row in fit.FIT_ROWS + fit.TEST_ROWS:
        s = fit.scene_of("L27-tol1e-5", row)
        assert s.container.length == s.container.width == 27.0
        assert math.isclose(s.contact.mu, 5.0 / 27.0)
        assert s.relax.stop_rule == "authors"
        assert s.relax.tol_pe == s.relax.tol_ke == 1e-5
        assert s.stop.max_bumps == fit.FIT_BUMPS
        # everything else is the row's preset: the packing's density stays the row's
        import jaxdig
        assert s.grains.phi == jaxdig.preset(row).grains.phi
        assert s.container.boundary == jaxdig.preset(row).container.boundary


def _row(cand, row, within, z2):
    return {"candidate": cand, "row": row, "within": within, "z2": z2}


def test_summary_block_orders_by_score_and_keeps_held_out_rows_apart(fit):
    rows = [_row("presets", r, w, 400.0) for r, w in zip(fit.FIT_ROWS + fit.TEST_ROWS, (2, 3, 2, 3))]
    rows += [_row("tol1e-5", r, w, 150.0) for r, w in zip(fit.FIT_ROWS, (3, 2))]
    rows += [_row("L25-tol1e-5", r, w, 50.0) for r, w in zip(fit.FIT_ROWS + fit.TEST_ROWS, (0, 3, 1, 0))]
    rows += [_row("recess3.5", fit.FIT_ROWS[0], 4, 1.0)]   # half a fit: not scored
    data = {"rows": rows, "candidates": {k: {} for k in fit.CANDIDATES}}
    lines = fit.summary_block(data).splitlines()
    assert "held out" in lines[0] and "(fit)" in lines[0]
    body = [ln.split("|")[1].strip() for ln in lines[2:]]
    assert body == ["presets", "L25-tol1e-5", "tol1e-5"]
    assert lines[3].split("|")[2:8] == [" 100 ", " 0 ", " 3 ", " 1 ", " 0 ", " 100 "]
    assert lines[4].split("|")[5:8] == [" - ", " - ", " - "]


def test_summaries_rewrite_only_between_markers(fit, tmp_path, monkeypatch):
    page = tmp_path / "page.md"
    page.write_text(f"before\n{fit.MARK_BEGIN}\nold table\n{fit.MARK_END}\nafter\n")
    plain = tmp_path / "plain.md"
    plain.write_text("no markers here\n")
    monkeypatch.setattr(fit, "SUMMARY_FILES", (page, plain))
    rows = [_row("presets", r, 2, 1.0) for r in fit.FIT_ROWS]
    fit.write_summaries({"rows": rows, "candidates": {"presets": {}}})
    text = page.read_text()
    assert text.startswith("before\n") and text.endswith(f"{fit.MARK_END}\nafter\n")
    assert "old table" not in text and "| presets | 2 |" in text
    assert plain.read_text() == "no markers here\n"


@pytest.fixture(scope="module")
def screen():
    spec = importlib.util.spec_from_file_location("fidelity_screen",
                                                  ROOT / "scripts" / "fidelity_screen.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_lever_block_gives_each_levers_range_against_the_preset_point(screen):
    def point(lever, name, rate, pace, eaten):
        return {"lever": lever, "point": name, "row": screen.row_of(lever),
                "eject_rate": rate, "pace": pace, "eaten": eaten}

    pts = [point("walls-recess", "digger.recess=2", 2.0, 1000.0, 1.0),
           point("walls-recess", "digger.recess=3", 6.0, 500.0, 2.0),
           point("walls-tol", "relax.tol_pe=1e-05", 4.0, 250.0, 3.0),
           point("validate-walls-mu", "contact.mu=1", 9.0, 9.0, 9.0)]
    lines = screen.lever_block({"points": pts}).splitlines()
    rows = {ln.split("|")[2].strip(): [c.strip() for c in ln.split("|")[3:7]] for ln in lines[2:]}
    assert rows["walls-recess"] == ["2", "1.00-3.00", "0.50-1.00", "1.00-2.00"]
    assert rows["walls-tol"] == ["1", "2.00", "0.25", "3.00"]
    assert "validate-walls-mu" not in rows          # validation points are not levers
