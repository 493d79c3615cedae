"""The worker pool's schedule replayed (``jaxdig._engine.pool.busiest_over_even``,
which ``benchmarks/archive/schedule_balance.py`` applies to recorded runs): tasks taken in order, each by the first free worker, and the busiest
worker's load over an even split."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from jaxdig._engine.pool import busiest_over_even


def test_equal_tasks_split_evenly():
    assert busiest_over_even([5.0] * 10, 2) == pytest.approx(1.0)


def test_a_long_last_task_leaves_a_worker_waiting():
    # 1 and 1 start at once; the 2 goes to a worker at t = 1 and ends at 3,
    # while the other has been idle since 1: 3 against an even 2
    assert busiest_over_even([1.0, 1.0, 2.0], 2) == pytest.approx(1.5)


def test_the_order_of_the_tasks_matters():
    # the same tasks with the long one first: 2 | 1 + 1, even
    assert busiest_over_even([2.0, 1.0, 1.0], 2) == pytest.approx(1.0)


def test_one_worker_is_always_even():
    rng = np.random.default_rng(0)
    assert busiest_over_even(rng.uniform(1, 9, 10), 1) == pytest.approx(1.0)


def test_never_below_an_even_split_nor_above_the_list_bound():
    # Graham's bound for list scheduling: at most the even split plus the
    # longest task (its share not yet counted), i.e. <= 1 + (w-1)/w * max/mean_load
    rng = np.random.default_rng(3)
    for _ in range(200):
        tasks = rng.uniform(0.1, 5.0, rng.integers(1, 12))
        w = int(rng.integers(1, 4))
        ratio = busiest_over_even(tasks, w)
        even = tasks.sum() / w
        assert 1.0 - 1e-12 <= ratio <= (even + (w - 1) / w * tasks.max()) / even + 1e-12
