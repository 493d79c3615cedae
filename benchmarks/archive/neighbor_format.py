"""The neighbour-list formats against each other (``numerics.neighbor_format``),
alternating in one process so that the machine's drift hits them alike
(issue 4).

The dense list holds every pair twice (per-grain slots, summed without a
scatter); the half list (jax-md ``OrderedSparse``) holds it once, does the
pair arithmetic once and adds the force to both grains by scatter-adds;
the pruned half list (``half-pruned``, the default) keeps, at each
rebuild, only the half list's pairs within their own contact distance
plus the skin. ``--formats`` picks them (by default dense and half,
``results/neighbor_format.md``).

Rows:
- ``numba``: the single-core yardstick of ``step_throughput.py``, same run.
- ``bare step``: ``fori_loop`` of ``relax.step`` with a fixed list, for
  each ``--methods`` relaxer and format, on one lane and on ``--vmap-lanes``
  lanes under ``vmap`` (each lane its own list, as in the ``vmap``
  strategy, so the scatter is batched); ``--repeats`` rounds of every
  variant, the minimum kept (and every round listed).
- ``engine``: the whole engine (``map``, one process) on ``--realisations``
  realisations to ``--bumps`` bumps from the same packings, compiled by a
  first round that is not kept, then ``--repeats`` alternating rounds;
  ``chunk_s`` is the compiled chunks' time alone (``RunState.wall_time``),
  ``wall_s`` adds the set-up (lists, lanes) that a round repeats.

Writes ``results/neighbor_format.{json,md}`` (``--name``).

    python benchmarks/archive/neighbor_format.py --vmap-lanes 0      # about 6 minutes
    python benchmarks/archive/neighbor_format.py --methods verlet --steps 1000 --no-engine --name neighbor_format_vmap
    python benchmarks/archive/neighbor_format.py --formats half,half-pruned --vmap-lanes 0 --name neighbor_format_pruned
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, _steps
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)
from _steps import compile_bare_step, numba_rows  # noqa: E402


def engine_round(engine):
    """One run of ``engine`` from its packings: its row (``wall_s`` with the
    set-up, ``chunk_s`` the compiled chunks alone, realisation-steps, bumps,
    and the chunks' cost per realisation-step and per realisation-bump) and
    its record (:meth:`jaxdig._engine.Engine.record`)."""
    t0 = time.perf_counter()
    state = engine.initial_state()
    while engine.running(state):
        state = engine.advance(state)
    wall = time.perf_counter() - t0
    rec = engine.record(state)
    chunk, steps, bumps = state.wall_time, int(np.sum(rec["total_steps"])), int(np.sum(rec["n_bumps"]))
    row = {"wall_s": wall, "chunk_s": chunk, "realisation_steps": steps, "bumps": bumps,
           "steps_per_bump": steps / bumps, "us_per_realisation_step": 1e6 * chunk / steps,
           "ms_per_realisation_bump": 1e3 * chunk / bumps}
    return row, rec


FORMATS = ("dense", "half")


def bare_steps(scene, packings, steps, lanes=1):
    """The compiled bare-step loop, its start state, compile time, list
    shape and real entries for one format (``lanes`` > 1: vmapped, a list
    per lane)."""
    compiled, dyn, compile_s, nbrs = compile_bare_step(scene, packings, steps, lanes, lane_lists=True)
    # the pruned list's pairs (its idx also holds the digger's candidates)
    idx = np.asarray(nbrs.pairs if hasattr(nbrs, "pairs") else nbrs.idx)
    n = np.asarray(packings.positions[0]).shape[0]
    real = int(np.sum((idx[1] if scene.numerics.neighbor_format != "dense" else idx) < n))
    return compiled, dyn, compile_s, tuple(idx.shape), real


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--methods", default="verlet,hybrid")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--realisations", type=int, default=4)
    ap.add_argument("--bumps", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--vmap-lanes", type=int, default=10, help="0: no vmap rows")
    ap.add_argument("--no-engine", action="store_true")
    ap.add_argument("--formats", default=",".join(FORMATS),
                    help="numerics.neighbor_format values, comma-separated")
    ap.add_argument("--name", default="neighbor_format", help="results/NAME.{json,md}")
    args = ap.parse_args()
    formats = args.formats.split(",")

    import jax
    import jaxdig

    base = preset(args.scene)
    n = args.realisations
    packings = jaxdig.make_packings(base, indices=list(range(n)), seed=0)
    rows = [numba_rows(base.replace({"relax.method": "verlet"}), packings, 20_000)]
    rows[0]["what"] = "numba single core (min of 3)"
    print(rows[-1], flush=True)

    loops = {}
    for lanes in [1] + ([args.vmap_lanes] if args.vmap_lanes > 1 else []):
        for method in args.methods.split(","):
            for fmt in formats:
                sc = base.replace({"relax.method": method, "numerics.neighbor_format": fmt})
                loops[method, fmt, lanes] = bare_steps(sc, packings, args.steps, lanes)
    times = {k: [] for k in loops}
    for _ in range(args.repeats):
        for k, (compiled, dyn, *_rest) in loops.items():
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(dyn))
            times[k].append(1e6 * (time.perf_counter() - t0) / args.steps / k[2])
    for (method, fmt, lanes), (_, _, compile_s, shape, real) in loops.items():
        t = times[method, fmt, lanes]
        how = "one lane" if lanes == 1 else f"vmap x{lanes}"
        rows.append({"what": f"bare step {method} {fmt}, {how} (min of {len(t)})", "format": fmt,
                     "realisations": lanes,
                     "us_per_realisation_step": min(t),
                     "rounds_us": " / ".join(f"{x:.1f}" for x in t), "compile_s": compile_s,
                     "idx_shape": "x".join(map(str, shape)), "real_entries": real})
        print(rows[-1], flush=True)

    if not args.no_engine:
        from jaxdig._engine.driver import Engine
        engines = {fmt: Engine(base.replace({"numerics.neighbor_format": fmt,
                                             "stop.max_bumps": args.bumps}),
                               list(range(n)), seed=0, strategy="map", packings=packings)
                   for fmt in formats}
        for e in engines.values():
            engine_round(e)   # compiles
        for rep in range(args.repeats):
            for fmt, e in engines.items():
                rows.append({"what": f"engine map, round {rep + 1}", "format": fmt,
                             **engine_round(e)[0]})
                print(rows[-1], flush=True)
    numba_us = rows[0]["us_per_realisation_step"]
    for r in rows:
        r["speedup_vs_numba"] = numba_us / r["us_per_realisation_step"]
    write_tables(args.name, rows, {"scene": args.scene, "realisations": n, **machine_info(),
                                   "command": "python benchmarks/archive/neighbor_format.py "
                                              + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
