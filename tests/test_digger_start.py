"""``scripts/digger_start.py``'s reading of a run: the bump at which the
digger first travelled each mark, its furthest travel, and the ejection
events before it got there (a hand-made record; no JAX)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from jaxdig.analysis.compare import milestones


def test_milestones_of_a_hand_made_run():
    """One realisation of 7 bumps whose relaxed digger travels 0, 0.1, 0.3,
    0.25, 0.5, 0.5, 0.5 D_d along x, with ejection events at bumps 2 and 5:
    0.2 D_d first at bump 2, 0.4 at bump 4, 0.6 never; furthest 0.5, first
    reached at bump 4, after one ejection event."""
    from jaxdig import results
    from jaxdig.scene import preset
    from jaxdig.status import Status

    scene = preset("tiny")
    d = scene.digger.diameter
    bumps = 7
    sizes = {"realisation": 1, "bump": bumps, "grain": 4, "slot": 2, "xy": 2}
    record = {"realisation": np.arange(1)}
    for name, (dims, dtype, *_rest) in results.VARIABLES.items():
        record[name] = np.zeros([sizes[k] for k in dims], dtype)
    start = np.array([3.0, 6.0])
    travel = np.array([0.0, 0.1, 0.3, 0.25, 0.5, 0.5, 0.5])
    record["initial_digger_position"][0] = start
    record["digger_position"][0] = start + np.stack([travel * d, np.zeros(bumps)], axis=1)
    record["bump_kind"][0] = [2, 0, 1, 0, 0, 1, 0]
    record["n_bumps"][:] = bumps
    record["status"][:] = Status.MAX_BUMPS
    [row] = milestones(results.to_dataset(record, scene, seed=0), marks=(0.2, 0.4, 0.6))
    assert row["reached"] == {0.2: 2, 0.4: 4, 0.6: None}
    assert row["furthest"] == 0.5 and row["bump_near_furthest"] == 4
    assert row["events_before_furthest"] == 1
    assert (row["bumps"], row["stop"]) == (bumps, "max_bumps")
