"""Sweeps that outgrow one machine go to Dask (``run(..., executor=)``):
the per-realisation tasks run on a ``distributed`` cluster through
``Client.get_executor()`` and give the members of a one-process run, bit
for bit. The default test uses an in-process cluster (its workers are
threads of this process, so nothing compiles twice); the ``slow`` one a
local cluster of two worker processes, where the tasks and their records
travel pickled, as they would to other machines."""

from __future__ import annotations

import numpy as np
import pytest

import jaxdig
from jaxdig import run

distributed = pytest.importorskip("distributed")

TINY = jaxdig.preset("tiny")
BUMPS = 5
COMPARED = ("digger_position", "relax_steps", "final_positions", "n_push", "bump_kind",
            "n_bumps", "status")


@pytest.fixture(scope="module")
def one_process():
    return run(TINY, 4, seed=0, max_bumps=BUMPS)


def _same(ds, reference):
    for name in COMPARED:
        assert np.array_equal(ds[name].values, reference[name].values, equal_nan=True), name
    assert list(ds.realisation.values) == list(reference.realisation.values)


def test_a_run_on_an_in_process_dask_cluster_is_the_one_process_run(one_process):
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2,
                            dashboard_address=None) as client:
        ds = run(TINY, 4, seed=0, max_bumps=BUMPS, workers=2, executor=client.get_executor())
    _same(ds, one_process)


@pytest.mark.slow
def test_a_run_on_dask_worker_processes_is_the_one_process_run(one_process, tmp_path):
    """Two worker processes, one thread each; the workers write a
    checkpoint per realisation, and a resumed run (every realisation
    finished) gives the same members from them."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        ckpt = tmp_path / "dask.ckpt"
        ds = run(TINY, 4, seed=0, max_bumps=BUMPS, workers=2, executor=client.get_executor(),
                 checkpoint=ckpt)
        assert sorted(p.name for p in tmp_path.iterdir()) == [f"dask.r{i}.ckpt" for i in range(4)]
        again = run(TINY, 4, seed=0, max_bumps=BUMPS, workers=2,
                    executor=client.get_executor(), checkpoint=ckpt, resume=True)
    _same(ds, one_process)
    _same(again, one_process)
