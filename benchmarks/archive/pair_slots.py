"""What the half neighbour list's pair slots hold (issue 4: where the pair
loop's work goes).

The pair loop evaluates every slot of the half list (``OrderedSparse``,
``[2, capacity]``), padding included. For each scene and packing this counts:

- ``slots``: the list's capacity (``default_capacity``: the mean count
  within the list radius at the scene's phi, times ``numerics.capacity``);
- ``listed``: slots holding a pair, closer than jax-md's one list radius
  ``max(1, size_ratio) + skin`` (the large-large contact distance plus the
  skin, for every pair);
- ``own_radius``: listed pairs closer than their own contact distance plus
  the skin, ``(d_i + d_j) / 2 + skin`` (what a per-pair radius would keep;
  the skin/2 rebuild rule stays valid for it);
- ``touching``: pairs in contact.

Counted on the relaxed packings the engine starts from (no digger push).
No timing: counts only, so the machine's speed does not enter.

``--time``: what pruning the list per pair saves (the ``half-pruned``
format keeps, at each rebuild, the pairs ``own_radius`` counts). The bare
damped-Verlet step (``fori_loop`` of ``relax.step``, as in
``step_throughput.py``) on packing 0 of ``--time-scene``, digger pushed
0.3 d_s, with the list as built against the same list pruned per pair and
compacted, in order, into its kept pairs plus ``--margins`` of spare
slots; ``--rounds`` alternating rounds in one process, the minimum and
the median kept.
A pruned pair has no overlap, so its force is an exact zero and the kept
order gives the same scatter-add sums: the program checks that the final
states are bit-identical. Writes ``results/pair_slots_time.{json,md}``.

    python benchmarks/archive/pair_slots.py                  # about 3 minutes
    python benchmarks/archive/pair_slots.py --scenes --time  # about 4 minutes
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, _steps
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)


def _slot_masks(idx, positions, diameters, skin):
    """Per slot of a half list ``idx`` [2, C]: (holds a pair, the pair is
    within its contact distance plus ``skin``, the pair touches)."""
    pos, d = np.asarray(positions), np.asarray(diameters)
    n = len(d)
    filled = (idx[0] < n) & (idx[1] < n)
    i, j = np.minimum(idx[0], n - 1), np.minimum(idx[1], n - 1)
    r = np.linalg.norm(pos[i] - pos[j], axis=1)
    contact = 0.5 * (d[i] + d[j])
    return filled, filled & (r < contact + skin), filled & (r < contact)


def count(scene, positions, diameters) -> dict:
    from jaxdig.physics.compose import make_model
    from jaxdig.physics.neighbors import allocate_neighbors

    model = make_model(scene)
    idx = np.asarray(allocate_neighbors(model, positions, model.capacity).idx)
    filled, reach, touching = _slot_masks(idx, positions, diameters, scene.numerics.skin)
    return {"slots": int(idx.shape[1]), "listed": int(filled.sum()),
            "own_radius": int(reach.sum()), "touching": int(touching.sum())}


def time_pruned(scene_name: str, steps: int, rounds: int, margins) -> list[dict]:
    import time

    import jax
    import jax.numpy as jnp
    import jaxdig
    from jaxdig.physics import Bodies, allocate_neighbors, make_model, params_from_scene
    from jaxdig.relax import make_relaxer

    scene = preset(scene_name).replace({"relax.method": "verlet",
                                                "numerics.neighbor_format": "half"})
    pk = jaxdig.make_packings(scene, indices=[0], seed=0)
    model = make_model(scene)
    relaxer = make_relaxer(scene, model)
    p = params_from_scene(scene)
    pos, diam = jnp.asarray(pk.positions[0]), jnp.asarray(pk.diameters[0])
    n = pos.shape[0]
    b = Bodies(pos, jnp.zeros_like(pos) + 1e-3, diam,
               jnp.asarray(pk.digger_position[0]) + jnp.array([0.3, 0.0]), jnp.zeros(2))
    idx = np.asarray(allocate_neighbors(model, pos, model.capacity).idx)
    kept = idx[:, _slot_masks(idx, pos, diam, scene.numerics.skin)[1]]
    lists = {"as built": idx}
    for margin in margins:
        slots = int(np.ceil(kept.shape[1] * (1 + margin)))
        pad = np.full((2, slots - kept.shape[1]), n, idx.dtype)
        lists[f"pruned, margin {margin:g}"] = np.concatenate([kept, pad], axis=1)
    loops = {}
    for name, ix in lists.items():
        ix = jnp.asarray(ix)
        dyn = relaxer.init(b, ix, p)
        body = lambda k, d, ix=ix: relaxer.step(d, diam, ix, p)
        t0 = time.perf_counter()
        f = jax.jit(lambda d, body=body: jax.lax.fori_loop(0, steps, body, d)).lower(dyn).compile()
        loops[name] = (f, dyn, time.perf_counter() - t0)
    ends = {name: f(d) for name, (f, d, _) in loops.items()}
    times = {name: [] for name in loops}
    for _ in range(rounds):
        for name, (f, d, _) in loops.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(d))
            times[name].append((time.perf_counter() - t0) / steps * 1e6)
    base = min(times["as built"])
    base_median = float(np.median(times["as built"]))
    rows = []
    for name, (f, d, compile_s) in loops.items():
        same = all(np.array_equal(np.asarray(a), np.asarray(c))
                   for a, c in zip(jax.tree_util.tree_leaves(ends[name]),
                                   jax.tree_util.tree_leaves(ends["as built"])))
        rows.append({"scene": scene_name, "list": name, "slots": int(lists[name].shape[1]),
                     "us_per_step": min(times[name]), "speed_up": base / min(times[name]),
                     "median_us": float(np.median(times[name])),
                     "median_speed_up": base_median / float(np.median(times[name])),
                     "rounds_us": " / ".join(f"{t:.1f}" for t in times[name]),
                     "bit_identical_end": same, "compile_s": compile_s})
        print(rows[-1], flush=True)
    return rows


def main(argv=None) -> None:
    import jaxdig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=["paper-0.762", "paper-0.610", "tiny"])
    ap.add_argument("--packings", type=int, default=3)
    ap.add_argument("--name", default="pair_slots")
    ap.add_argument("--time", action="store_true", help="also time the pruned list")
    ap.add_argument("--time-scene", default="paper-0.762")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--margins", type=float, nargs="+", default=[0.1, 0.0])
    args = ap.parse_args(argv)
    if args.time:
        rows = time_pruned(args.time_scene, args.steps, args.rounds, args.margins)
        write_tables(args.name + "_time", rows,
                     {**machine_info(), "steps": args.steps, "rounds": args.rounds,
                      "command": "python benchmarks/archive/pair_slots.py --scenes --time"})
    if not args.scenes:
        return
    rows = []
    for name in args.scenes:
        scene = preset(name).replace({"numerics.neighbor_format": "half"})
        pk = jaxdig.make_packings(scene, indices=list(range(args.packings)), seed=0)
        for k in range(args.packings):
            row = {"scene": name, "packing": k, "grains": int(pk.positions.shape[1]),
                   **count(scene, pk.positions[k], pk.diameters[k])}
            row["listed_of_slots"] = row["listed"] / row["slots"]
            row["own_radius_of_slots"] = row["own_radius"] / row["slots"]
            rows.append(row)
            print(row, flush=True)
    write_tables(args.name, rows, {**machine_info(), "seed": 0,
                                   "command": "python benchmarks/archive/pair_slots.py"})


if __name__ == "__main__":
    main()
