"""The host driver: an :class:`Engine` holds one scene's compiled program
for a set of realisations and runs it chunk by chunk; :func:`drive` is the
loop, with hooks for what to do after a chunk and when to stop;
:func:`run_here` is a run in this process (resume, progress bar, estimate,
progress board, signals) built on them.

Between chunks the host re-allocates overflowed neighbour lists and repeats
the chunk, collects the bump records and writes checkpoints; a checkpoint
holds everything needed to continue bit for bit.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

from jaxdig import _backend  # x64 and XLA flags before JAX starts
import jax
import jax.numpy as jnp
import numpy as np

from jaxdig._engine import records as rec
from jaxdig._engine.program import Frames, Lane, make_program
from jaxdig._engine.strategies import (STRATEGIES, compiled_chunk, compiled_init, default_strategy,
                                      lane_params, stack)
from jaxdig._engine.progress import (COUNTS, Interrupted, StopSignals, ensemble_bar, estimate,
                                    lane_travel, show_counts)
from jaxdig.packing import Packings, make_packings
from jaxdig.physics.neighbors import allocate_lanes, grow_capacity, overflowed
from jaxdig.protocol import STREAM_PUSH, digger_keys, realisation_key
from jaxdig.scene import Scene
from jaxdig.status import Status


def packings_from(arrays: dict) -> Packings:
    """The packings saved in a checkpoint's arrays."""
    return Packings(**{name: arrays.get(f"packing_{name}") for name in Packings._fields})


class RunState(NamedTuple):
    """Host-side progress: the lanes, the neighbour capacity, every lane's
    bump records so far (``records[field][lane]`` a list of arrays), chunks
    run and compute time spent; ``frames[field][lane]`` likewise the kept
    configurations (``numerics.frames_every``), or None when none are kept."""
    lanes: Lane
    capacity: int
    records: dict
    chunks: int
    wall_time: float
    frames: dict | None = None


class Engine:
    """Runs the bump protocol of one scene for a set of realisations.

    Most users call :func:`jaxdig.run`; the class exists so notebooks,
    benchmarks and the command line can keep a compiled program and drive
    it chunk by chunk.
    """

    def __init__(self, scene: Scene, indices: Sequence[int], seed: int = 0, *,
                 strategy: str = "auto", packings: Packings | None = None,
                 push_table=None, capacity: int | None = None):
        if strategy == "auto":
            strategy = default_strategy()
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy = {strategy!r}: must be one of auto, {', '.join(STRATEGIES)}")
        self.scene = scene
        self.indices = [int(i) for i in indices]
        self.seed = int(seed)
        self.strategy = strategy
        self.dtype = _backend.real_dtype(scene)
        self.packings = packings if packings is not None else make_packings(
            scene, indices=self.indices, seed=self.seed)
        self.push_table = None if push_table is None else jnp.asarray(push_table, self.dtype)
        self.program = make_program(scene, with_table=self.push_table is not None)
        n = len(self.indices)
        self.params = lane_params(scene, n)
        self._chunk = compiled_chunk(self.program, strategy, n, self.push_table is not None)
        self._init = compiled_init(self.program)
        self.capacity = int(capacity) if capacity else self.program.model.capacity
        #: the bump record fields this scene's lanes write
        self.record_fields = rec.record_fields(scene)
        #: how many diggers (docs/model.md §5.4)
        self.n_diggers = scene.n_diggers

    def heading(self):
        """The heading(s) the records measure travel along: the digger's
        [2], or one per digger [K, 2]."""
        return self.scene.heading_vector if self.n_diggers == 1 else self.scene.heading_vectors

    # -- lanes ------------------------------------------------------------
    def _neighbors(self, positions, capacity, diameters, digger_positions):
        model = self.program.model
        # several diggers (docs/model.md §5.4): the lists keep no digger
        # candidates, every grain is evaluated against each digger
        one = self.n_diggers == 1
        return stack(allocate_lanes(model, [jnp.asarray(p, self.dtype) for p in positions],
                                    capacity, list(diameters),
                                    [jnp.asarray(x, self.dtype) if one else None
                                     for x in digger_positions]))

    def initial_state(self, capacity: int | None = None) -> RunState:
        """Lanes at the start of bump 0 (the packings, at rest)."""
        pk = self.packings
        capacity = capacity or self.capacity
        while True:
            nbrs = self._neighbors(pk.positions, capacity, pk.diameters, pk.digger_position)
            if not bool(jnp.any(jax.vmap(overflowed)(nbrs))):
                break
            capacity = grow_capacity(capacity)
        if self.n_diggers == 1:
            keys = jnp.stack([realisation_key(self.seed, STREAM_PUSH, i) for i in self.indices])
        else:
            keys = jnp.stack([digger_keys(self.seed, i, self.n_diggers) for i in self.indices])
        lanes = self._init(jnp.asarray(pk.positions, self.dtype), jnp.asarray(pk.diameters, self.dtype),
                           jnp.asarray(pk.digger_position, self.dtype), keys, nbrs, self.params)
        records = {f: [[] for _ in self.indices] for f in self.record_fields}
        return RunState(lanes, capacity, records, 0, 0.0, self._no_frames())

    def _no_frames(self) -> dict | None:
        if not self.scene.numerics.frames_every:
            return None
        return {f: [[] for _ in self.indices] for f in Frames._fields}

    def with_capacity(self, lanes: Lane, capacity: int) -> Lane:
        """The same lanes with neighbour lists rebuilt at a new capacity."""
        return lanes._replace(nbrs=self._neighbors(np.asarray(lanes.dyn.pos), capacity,
                                                   np.asarray(lanes.diam),
                                                   np.asarray(lanes.dyn.dpos)))

    # -- chunks -----------------------------------------------------------
    def advance(self, state: RunState) -> RunState:
        """Run one chunk; on neighbour overflow grow the lists and repeat it
        from the chunk's starting state."""
        t0 = time.perf_counter()
        lanes, capacity = state.lanes, state.capacity
        while True:
            out = self._chunk(lanes, self.params, self.push_table)
            if not bool(jnp.any(jax.vmap(overflowed)(out.nbrs))):
                break
            capacity = grow_capacity(capacity)
            lanes = self.with_capacity(lanes, capacity)
        records = _collected(state.records, *jax.device_get((out.rec_count, out.rec)))
        reset = out._replace(rec_count=jnp.zeros_like(out.rec_count))
        frames = state.frames
        if frames is not None:
            frames = _collected(frames, *jax.device_get((out.frame_count, out.frames)))
            reset = reset._replace(frame_count=jnp.zeros_like(out.frame_count))
        return RunState(reset, capacity, records, state.chunks + 1,
                        state.wall_time + time.perf_counter() - t0, frames)

    def running(self, state: RunState) -> bool:
        return bool(jnp.any(state.lanes.status == Status.RUNNING))

    def counts(self, state: RunState) -> np.ndarray:
        """Every lane's progress counts (:data:`jaxdig._engine.progress.COUNTS`),
        ``[R, len(COUNTS)]``, fetched alone (not the whole lane state)."""
        L = state.lanes
        n_eject, bump, n_push, steps, dpos, start, status = jax.device_get(
            (L.n_eject, L.bump, L.n_push, L.total_steps, L.dyn.dpos, L.start, L.status))
        travel = lane_travel(self.scene, dpos, start)
        if self.n_diggers > 1:
            # several diggers: the progress of the one farthest from its stop
            n_eject, n_push, travel = np.min(n_eject, -1), np.sum(n_push, -1), np.min(travel, -1)
        cols = [n_eject, bump, n_push, steps, travel,
                np.asarray(status) != Status.RUNNING]
        assert len(cols) == len(COUNTS)
        return np.stack([np.asarray(c, float) for c in cols], axis=-1)

    # -- checkpoints ------------------------------------------------------
    def checkpoint_arrays(self, state: RunState) -> tuple[dict, dict]:
        """Everything needed to continue ``state`` bit for bit: the lanes'
        leaves, the records, the packings; and JSON metadata."""
        arrays: dict[str, np.ndarray] = {}
        for k, leaf in enumerate(jax.tree_util.tree_leaves(jax.device_get(state.lanes))):
            arrays[f"lane_{k:03d}"] = np.asarray(leaf)
        for f in self.record_fields:
            for r, parts in enumerate(state.records[f]):
                arrays[f"rec_{f}_{r}"] = rec.concatenated(parts, f, self.n_diggers)
        for f, per_lane in (state.frames or {}).items():
            for r, parts in enumerate(per_lane):
                arrays[f"frame_{f}_{r}"] = self._frame_entries(parts, f)
        for name, value in self.packings._asdict().items():
            if value is not None:
                arrays[f"packing_{name}"] = np.asarray(value)
        meta = {"scene": self.scene.to_dict(), "seed": self.seed, "indices": self.indices,
                "capacity": state.capacity, "chunks": state.chunks, "wall_time": state.wall_time,
                "push_table": self.push_table is not None}
        return arrays, meta

    def restore(self, arrays: dict, meta: dict) -> RunState:
        """The inverse of :meth:`checkpoint_arrays` (this engine's scene)."""
        template = self.initial_state(capacity=int(meta["capacity"]))
        leaves, treedef = jax.tree_util.tree_flatten(template.lanes)
        n_saved = sum(1 for name in arrays if name.startswith("lane_"))
        saved = [arrays.get(f"lane_{k:03d}") for k in range(len(leaves))]
        if n_saved != len(leaves) or any(a is None or np.shape(a) != np.shape(b)
                                         for a, b in zip(saved, leaves)):
            from jaxdig.errors import JaxdigError
            raise JaxdigError(f"checkpoint does not match this scene's state layout ({n_saved} "
                              f"lane arrays saved, {len(leaves)} expected: written by another "
                              f"version of jaxdig?)")
        lanes = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(a) for a in saved])
        records = {f: [[arrays[f"rec_{f}_{r}"]] if len(arrays[f"rec_{f}_{r}"]) else []
                       for r in range(len(self.indices))] for f in self.record_fields}
        frames = template.frames
        if frames is not None:
            frames = {f: [[arrays[f"frame_{f}_{r}"]] if len(arrays[f"frame_{f}_{r}"]) else []
                          for r in range(len(self.indices))] for f in Frames._fields}
        return RunState(lanes, int(meta["capacity"]), records, int(meta["chunks"]),
                        float(meta["wall_time"]), frames)

    def _frame_entries(self, parts: list, field: str) -> np.ndarray:
        """One lane's kept ``field`` entries, its chunks joined."""
        if parts:
            return np.concatenate(parts)
        n = np.shape(self.packings.positions)[1]
        return np.zeros((0,) + rec.frame_shape(field, n, self.n_diggers))

    def record(self, state: RunState) -> dict[str, np.ndarray]:
        """The plain record :func:`jaxdig.results.to_dataset` reads
        (:func:`jaxdig._engine.records.assemble`)."""
        frames = None
        if state.frames is not None:
            frames = {f: [self._frame_entries(parts, f) for parts in per_lane]
                      for f, per_lane in state.frames.items()}
        return rec.assemble(state.records, jax.device_get(state.lanes), self.packings,
                            self.indices, self.heading(), state.wall_time,
                            frames=frames)


def _collected(so_far: dict, counts, buffers) -> dict:
    """``so_far[field][lane]`` (lists of arrays) with each lane's first
    ``counts[lane]`` entries of a chunk's ``buffers`` (a NamedTuple of
    ``[lanes, capacity, ...]`` arrays) appended."""
    out = {f: [list(v) for v in vals] for f, vals in so_far.items()}
    for f in so_far:
        col = getattr(buffers, f)
        for r, k in enumerate(counts):
            if k:
                out[f][r].append(np.asarray(col[r][:k]))
    return out


def drive(engine: Engine, state: RunState, *,
          after_chunk: Callable[[RunState, RunState], None] | None = None,
          should_stop: Callable[[], bool] | None = None,
          checkpoint=None, checkpoint_every: float = 30.0) -> RunState:
    """Run ``engine`` from ``state`` until every lane has stopped.

    After each chunk: ``after_chunk(before, after)`` (progress, estimates),
    a checkpoint to ``checkpoint`` once ``checkpoint_every`` seconds of
    compute have passed since the last, and ``should_stop()``: if it says
    so (or raises a KeyboardInterrupt itself) while lanes are still
    running, the state is saved to ``checkpoint`` and
    :class:`jaxdig._engine.progress.Interrupted` is raised (a chunk that
    ended the run is kept: it returns). A KeyboardInterrupt out of the loop
    saves the last complete state first. The final state is saved too."""
    from jaxdig._checkpoint_io import save_checkpoint

    last_save = state.wall_time
    try:
        while engine.running(state):
            before = state
            state = engine.advance(state)
            if should_stop is not None and engine.running(state) and should_stop():
                raise Interrupted()
            if after_chunk is not None:
                after_chunk(before, state)
            if checkpoint is not None and state.wall_time - last_save >= checkpoint_every:
                save_checkpoint(checkpoint, *engine.checkpoint_arrays(state))
                last_save = state.wall_time
    except KeyboardInterrupt:
        if checkpoint is not None:
            save_checkpoint(checkpoint, *engine.checkpoint_arrays(state))
        raise
    if checkpoint is not None:
        save_checkpoint(checkpoint, *engine.checkpoint_arrays(state))
    return state


def run_here(scene: Scene, indices: list, seed: int, *, strategy: str, progress: bool,
             push_table, packings, checkpoint, resume: bool, checkpoint_every: float,
             capacity, estimate_lanes: float | None = None, report_estimate: bool = False,
             board=None, board_row: int | None = None, should_stop=None) -> tuple[dict, str]:
    """The body of :func:`run` in this process: the plain record
    (:func:`jaxdig._engine.records.assemble`) and the strategy used.

    ``estimate_lanes``: the realisations' worth of steps the printed
    estimate is for (default: this run's). ``report_estimate``: report the
    estimate even without a bar (to ``board`` if this task has a row on it,
    else printed). ``board``, ``board_row``: in a worker of the local pool,
    the :class:`jaxdig._engine.pool.ProgressBoard` and this task's row,
    written after every chunk. ``should_stop``: the pool's order to stop,
    asked after every chunk; SIGINT, SIGTERM and SIGHUP to this process are
    taken between chunks as well (:class:`jaxdig._engine.progress.StopSignals`).
    Interrupted, the run saves its checkpoint and raises
    :class:`jaxdig._engine.progress.Interrupted`."""
    from jaxdig._checkpoint_io import load_checkpoint
    from jaxdig.errors import JaxdigError

    arrays = meta = None
    if resume and checkpoint is not None and Path(checkpoint).exists():
        arrays, meta = load_checkpoint(checkpoint)
        if not scene.matches(meta.get("scene")) or meta.get("seed") != seed \
                or meta.get("indices") != indices:
            raise JaxdigError(f"{checkpoint}: checkpoint is of another run (scene, seed or "
                              f"realisations differ); remove it or change --out")
        packings = packings_from(arrays)
    engine = Engine(scene, indices, seed, strategy=strategy, packings=packings,
                    push_table=push_table, capacity=capacity)
    state = engine.restore(arrays, meta) if arrays is not None else engine.initial_state()
    bar = ensemble_bar(scene, len(indices)) if progress else None
    posting = board is not None and board_row is not None
    lanes = len(engine.indices) if estimate_lanes is None else estimate_lanes
    first_chunk = state.chunks  # (a resumed run's first chunk here compiles too)
    timed = []

    def show(state):
        if posting or bar is not None:
            counts = engine.counts(state)
            if posting:
                board.post(board_row, counts[0])
            if bar is not None:
                show_counts(bar, scene, counts)

    def after_chunk(before, after):
        show(after)
        if ((bar is not None or report_estimate) and not timed
                and after.chunks == before.chunks + 1 and before.chunks >= first_chunk + 1):
            # the first chunk compiles; time the second
            b0, b1 = before.lanes, after.lanes
            timing = estimate(scene, np.asarray(b0.total_steps), np.asarray(b1.total_steps),
                              np.asarray(b1.bump), after.wall_time - before.wall_time, lanes)
            timed.append(timing)
            if bar is not None:
                bar.write(f"jaxdig: {timing}", file=sys.stderr)
            elif posting:
                board.post_estimate(timing)
            else:
                print(f"jaxdig: {timing}", file=sys.stderr, flush=True)

    show(state)
    # signals from here on are taken between chunks (and saved), never
    # inside a compiled chunk or a JAX finalizer
    with StopSignals() as signals:
        def stop_now():
            signals.check()   # a signal came: Interrupted with its number (drive saves)
            return should_stop is not None and should_stop()

        try:
            state = drive(engine, state, after_chunk=after_chunk, should_stop=stop_now,
                          checkpoint=checkpoint, checkpoint_every=checkpoint_every)
        finally:
            if bar is not None:
                bar.close()
    return engine.record(state), engine.strategy
