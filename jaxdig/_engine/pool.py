"""The worker pool: every realisation of a run as a task of its own, on
worker processes or any ``concurrent.futures`` executor, with a progress
board in shared memory and a clean stop.

Why processes: on the CPU backend one process runs one compiled loop at a
time (two host devices, or two threads calling one device each, take as
long as the two calls one after the other), while two processes each run
at full speed on a core of their own. One task per realisation balances
the load (realisations run to the stop rule in very different numbers of
bumps); each process compiles the one-lane program once.

The local pool's workers are spawned so that they import jaxdig and nothing
of the caller's main module (:func:`_workers_import_only_jaxdig`): the same
call works from a script without a ``__main__`` guard, a notebook, standard
input and the command line. A worker ignores SIGINT (a terminal sends it to
the whole process group; the parent alone decides) and takes SIGTERM and
SIGHUP, and its parent's death, as the order to stop: it saves its
checkpoint after the chunk in flight and ends its task.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
import types
from concurrent.futures import FIRST_COMPLETED, FIRST_EXCEPTION, wait
from typing import Sequence

import numpy as np

from jaxdig._engine.progress import (COUNTS, Estimate, Interrupted, StopSignals, counts_of_record,
                                    ensemble_bar, show_counts)
from jaxdig._engine.driver import run_here
from jaxdig._engine.records import join_records
from jaxdig._groups import realisation_checkpoint
from jaxdig.packing import Packings
from jaxdig.scene import Scene


class ProgressBoard:
    """Counts that tasks post and the parent reads, in a flat shared array
    (``multiprocessing.Array`` of doubles, no lock): a row of
    :data:`jaxdig._engine.progress.COUNTS` per realisation, then the first
    task's :class:`Estimate`. Each writer owns its cells; a torn read shows
    a count one chunk old at worst, and the estimate's time is written last,
    so a nonzero time means a complete estimate."""

    def __init__(self, cells, realisations: int):
        self.cells = cells
        self.realisations = realisations

    @staticmethod
    def size(realisations: int) -> int:
        return len(COUNTS) * realisations + len(Estimate._fields)

    def post(self, row: int, counts) -> None:
        """Task ``row``'s counts (one realisation's :data:`COUNTS`)."""
        base = row * len(COUNTS)
        for f, value in enumerate(np.asarray(counts, float).ravel()):
            self.cells[base + f] = float(value)

    def counts(self) -> np.ndarray:
        n = self.realisations * len(COUNTS)
        return np.asarray(self.cells[:n], float).reshape(self.realisations, len(COUNTS))

    def post_estimate(self, timing: Estimate) -> None:
        start = len(self.cells) - len(Estimate._fields)
        for f, value in enumerate(timing):
            self.cells[start + f] = float(value)

    def estimate(self) -> Estimate | None:
        if self.cells[len(self.cells) - 1] <= 0:
            return None
        values = np.asarray(self.cells[len(self.cells) - len(Estimate._fields):], float)
        return Estimate(int(values[0]), *values[1:])


class WorkerContext:
    """What a worker process of the local pool knows of its run: the pool's
    stop event (the parent sets it), the progress board, its parent's pid,
    and whether a signal told it to stop."""

    def __init__(self, stop, board_cells, realisations: int, parent: int):
        self.stop = stop
        self.board = None if board_cells is None else ProgressBoard(board_cells, realisations)
        self.parent = parent
        self.signalled = False
        self.busy = False       # a task is running in this process

    def orphaned(self) -> bool:
        return os.getppid() != self.parent

    def should_stop(self) -> bool:
        """The run was told to stop, this process got SIGTERM or SIGHUP, or
        its parent died (the worker is then an orphan: nobody would collect
        what it computes)."""
        return (self.signalled or (self.stop is not None and self.stop.is_set())
                or self.orphaned())

    def watch_parent(self, poll: float = 1.0) -> None:
        """Until this process ends (a daemon thread): once the parent has
        died, end the process as soon as no task is running. A task running
        then stops by itself after its chunk in flight (:meth:`should_stop`)
        and saves its checkpoint; an idle worker would otherwise wait for
        its next task for ever (it holds the task queue's write end itself,
        so the queue never reports the parent gone)."""
        while True:
            time.sleep(poll)
            if self.orphaned() and not self.busy:
                os._exit(0)


#: the context of this worker process, set by :func:`_worker_init` (None in
#: any other process)
WORKER: WorkerContext | None = None


def _worker_init(stop, board_cells, realisations: int, parent: int) -> None:
    global WORKER
    WORKER = WorkerContext(stop, board_cells, realisations, parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def stop_here(signum, frame):
        WORKER.signalled = True

    for name in ("SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), stop_here)
    import threading
    threading.Thread(target=WORKER.watch_parent, name="jaxdig-watch-parent", daemon=True).start()


def group_job(scene_dict: dict, indices: list, seed: int, kwargs: dict) -> tuple[dict, str]:
    """One task of :func:`run_groups` (a realisation), in a worker process.

    A task the pool had already queued when the run was told to stop (a
    process pool hands a worker its next task early, where it can no longer
    be cancelled) stops before it builds anything, and saves nothing. A
    task that fails sets the stop event itself before its error leaves the
    worker: the parent learns of the failure only when the error has come
    back, and by then this worker may already have taken the next task."""
    ctx = WORKER
    if ctx is not None and ctx.should_stop():
        raise Interrupted()
    if ctx is not None:
        ctx.busy = True
    try:
        return run_here(Scene.from_dict(scene_dict), indices, seed,
                        should_stop=None if ctx is None else ctx.should_stop,
                        board=None if ctx is None else ctx.board, **kwargs)
    except BaseException:
        if ctx is not None and ctx.stop is not None:
            ctx.stop.set()
        raise
    finally:
        if ctx is not None:
            ctx.busy = False


@contextlib.contextmanager
def _workers_import_only_jaxdig():
    """While worker processes are spawned: a stand-in ``__main__`` module, so
    that a spawned worker does not import the caller's main module again (a
    script's top level would run in every worker, and a script without a
    ``__main__`` guard would start a run of its own there; standard input
    cannot be imported at all). ``multiprocessing`` re-imports the main
    module by its spec's name unless that name ends in ``.__main__``; the
    stand-in's does, so the workers import only what the tasks need."""
    real = sys.modules.get("__main__")
    stand_in = types.ModuleType("__main__")
    stand_in.__spec__ = types.SimpleNamespace(name="jaxdig.__main__")
    sys.modules["__main__"] = stand_in
    try:
        yield
    finally:
        if real is not None:
            sys.modules["__main__"] = real


def run_groups(scene: Scene, indices: Sequence[int], seed: int, *, workers: int, executor=None,
               strategy: str = "auto", progress: bool = False, push_table=None,
               packings: Packings | None = None, checkpoint=None, resume: bool = False,
               checkpoint_every: float = 30.0, capacity: int | None = None) -> tuple[dict, str]:
    """Run every realisation as a task of its own on ``workers`` processes
    at once, and join their records (in the order of ``indices``).

    Each realisation depends only on (seed, index), so every member is that
    of a one-process run, bit for bit with ``map`` unless the one-process
    run's neighbour capacity (one for all its lanes) grew past the member's
    own, in which case they agree to rounding.

    The tasks go to ``executor`` (any ``concurrent.futures.Executor``, for
    instance a Dask ``Client.get_executor()`` for a cluster) or to a local
    pool of ``workers`` spawned processes. Each realisation checkpoints to a
    file of its own (:func:`jaxdig._groups.realisation_checkpoint`), so a run
    resumes with any number of workers.

    With ``progress``: the run-time estimate of the first task, scaled to
    the ensemble, and a line on stderr as each realisation's task ends. On
    the local pool this process shows one bar for the whole ensemble, read
    every second from the :class:`ProgressBoard`; on another executor, whose
    tasks share no memory with this process, the bar and the estimate are
    the first task's, for its realisation only.

    Stopping: SIGINT, SIGTERM or SIGHUP to this process (or a task stopped
    by one) stops the run: tasks not started are cancelled, the running
    ones save their checkpoints after their chunk in flight and stop, and
    :class:`jaxdig._engine.progress.Interrupted` is raised once every worker
    has exited. If a task fails, the run stops the same way and raises
    :class:`jaxdig.errors.RealisationError`, which names the realisation and
    keeps the records of those that had finished.
    """
    indices = list(indices)
    workers = min(workers, len(indices))
    scene_dict = scene.to_dict()
    own = executor is None
    # the ensemble's bar here, from the board (own pool), or the first task's
    with_board = progress and own
    jobs = []
    for k, index in enumerate(indices):
        one = slice(k, k + 1)
        kwargs = dict(strategy=strategy, progress=progress and k == 0 and not with_board,
                      report_estimate=progress and k == 0, board_row=k if with_board else None,
                      push_table=None if push_table is None else np.asarray(push_table)[one],
                      packings=None if packings is None else Packings(
                          *(None if a is None else np.asarray(a)[one] for a in packings)),
                      checkpoint=None if checkpoint is None else realisation_checkpoint(
                          checkpoint, index),
                      resume=resume, checkpoint_every=checkpoint_every, capacity=capacity,
                      estimate_lanes=len(indices) / workers)
        jobs.append((scene_dict, [index], seed, kwargs))
    stop = cells = None
    if own:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        # spawn: a forked child would inherit JAX's threads mid-flight
        context = multiprocessing.get_context("spawn")
        stop = context.Event()
        if with_board:
            cells = context.Array("d", ProgressBoard.size(len(indices)), lock=False)
        executor = ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                       initializer=_worker_init,
                                       initargs=(stop, cells, len(indices), os.getpid()))
    board = None if cells is None else ProgressBoard(cells, len(indices))
    t0 = time.perf_counter()
    futures, failed = [], None
    signals = StopSignals(immediate=True)
    try:
        # (the local pool starts its processes as the tasks are submitted)
        with _workers_import_only_jaxdig() if own else contextlib.nullcontext():
            futures = [executor.submit(group_job, *job) for job in jobs]
        if progress:
            report_done(futures, indices, t0, scene, board)
        # in the order the tasks end, so that a failure is seen at once,
        # not after every task submitted before it
        wait(futures, return_when=FIRST_EXCEPTION)
        failed = _failed(futures)
        if failed is not None:
            # stop the others as on Ctrl-C (below), then say what is kept
            _stop_tasks(futures, stop)
    except BaseException:
        # a signal (or any error here): every running task saves its
        # checkpoint after its chunk in flight and stops; tasks not started
        # are cancelled
        _stop_tasks(futures, stop)
        raise
    finally:
        try:
            if own:
                executor.shutdown(wait=True, cancel_futures=True)
        finally:
            signals.restore()
    if failed is not None:
        cause = failed.exception()
        if isinstance(cause, KeyboardInterrupt):
            # a task stopped by a signal of its own (a scheduler signals
            # every process of the job): the run was interrupted
            raise Interrupted(getattr(cause, "signum", signal.SIGINT)) from None
        raise _realisation_error(futures, indices, failed, checkpoint, time.perf_counter() - t0,
                                 own) from cause
    parts = [f.result() for f in futures]
    record = join_records([r for r, _ in parts])
    record["wall_time"] = np.float64(time.perf_counter() - t0)
    return record, parts[0][1]


def busiest_over_even(task_steps, workers: int) -> float:
    """The busiest worker's load over ``sum / workers`` when the tasks are
    taken in order, each by the first worker free (the schedule of
    :func:`run_groups`' pool: one task per realisation, in index order).
    ``benchmarks/archive/schedule_balance.py`` reads it off recorded runs."""
    import heapq

    free = [0.0] * workers
    for steps in task_steps:
        heapq.heappush(free, heapq.heappop(free) + float(steps))
    return max(free) / (float(np.sum(task_steps)) / workers)


def _failed(futures):
    """The first of the tasks, in the run's order, that ended with an error
    (not a cancelled one), or ``None``."""
    return next((f for f in futures if f.done() and not f.cancelled()
                 and f.exception() is not None), None)


def _stop_tasks(futures, stop) -> None:
    """Cancel the tasks not started; on the local pool (``stop``, the pool's
    event) also tell the running ones to save their checkpoints after their
    chunk in flight and stop. Tasks running on another executor cannot be
    reached and run on; their results are not waited for."""
    if stop is not None:
        stop.set()
    for f in futures:
        f.cancel()


def _realisation_error(futures, indices: list, failed, checkpoint, wall_time: float,
                       own_pool: bool):
    """The :class:`RealisationError` of a run whose task ``failed``: the
    realisations that finished before the run stopped keep their records.
    If a worker process died, the pool fails every task it had not finished
    with ``BrokenProcessPool`` and cannot say whose process it was: then no
    realisation is named, and the killed tasks saved nothing since their
    last periodic checkpoint."""
    from concurrent.futures.process import BrokenProcessPool

    from jaxdig.errors import RealisationError

    ok = [f.done() and not f.cancelled() and f.exception() is None for f in futures]
    finished = [i for i, good in zip(indices, ok) if good]
    records = join_records([f.result()[0] for f, good in zip(futures, ok) if good]) \
        if finished else None
    if records is not None:
        records["wall_time"] = np.float64(wall_time)
    cause = failed.exception()
    text = (" ".join(str(cause).split()[:40]) or "no message")  # one line
    if isinstance(cause, BrokenProcessPool):
        index = None
        headline = f"a worker process died ({text})"
        kept = "the unfinished realisations kept only their last periodic checkpoints"
    else:
        index = indices[futures.index(failed)]
        headline = f"realisation {index} failed ({type(cause).__name__}: {text})"
        kept = ("the running realisations saved their checkpoints and stopped" if own_pool else
                "tasks already running on the executor were not stopped and may still be "
                "writing their checkpoints")
    done = (f"realisation{'s' if len(finished) > 1 else ''} {', '.join(map(str, finished))} "
            f"had finished (their records: the error's .records and .partial)" if finished
            else "no realisation had finished")
    where = "" if checkpoint is None else f"; the checkpoints are beside {checkpoint}"
    return RealisationError(f"{headline}; the run stopped: {done}; {kept}{where}",
                            index=index, finished=finished, records=records, headline=headline)


def report_done(futures, indices, t0: float, scene: Scene, board: ProgressBoard | None = None,
                poll: float = 1.0, bar=None) -> None:
    """With progress on: one line on stderr as each realisation's task ends;
    with a progress ``board`` (the local pool), also the ensemble's bar
    (``bar``, or a new :func:`jaxdig._engine.progress.ensemble_bar`), updated
    from the board every ``poll`` seconds and, as each task ends, from its
    record. Returns at the first failed task, whose error
    :func:`run_groups` raises."""
    position = {f: k for k, f in enumerate(futures)}
    counts = np.zeros((len(futures), len(COUNTS)))
    ended = np.zeros(len(futures), bool)  # rows set from the task's record
    own_bar = bar is None and board is not None
    if own_bar:
        bar = ensemble_bar(scene, len(futures))
    say = (lambda line: bar.write(line, file=sys.stderr)) if bar is not None else (
        lambda line: print(line, file=sys.stderr, flush=True))
    pending, done, told = set(futures), 0, False
    try:
        while pending:
            finished, pending = wait(pending, timeout=poll, return_when=FIRST_COMPLETED)
            if board is not None:
                counts[~ended] = board.counts()[~ended]
                timing = None if told else board.estimate()
                if timing is not None:
                    say(f"jaxdig: {timing}")
                    told = True
            for f in sorted(finished, key=position.get):
                if f.cancelled() or f.exception() is not None:
                    return
                record, _ = f.result()
                k = position[f]
                counts[k] = counts_of_record(record)[0]
                ended[k] = True
                done += 1
                say(f"jaxdig: realisation {indices[k]} done: {int(record['n_bumps'][0])} bumps, "
                    f"{int(np.sum(record['n_eject_total'][0]))} ejected, travel "
                    f"{float(np.min(record['travel'][0])) / scene.digger.diameter:.3f} D_d "
                    f"({done}/{len(futures)} realisations, {time.perf_counter() - t0:.0f} s)")
            if bar is not None:
                show_counts(bar, scene, counts)
    finally:
        if own_bar:
            bar.close()
