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

    python benchmarks/pair_slots.py                  # about 3 minutes
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, write_tables  # noqa: E402


def count(scene, positions, diameters) -> dict:
    from jaxdig.physics.compose import allocate_neighbors, make_model

    model = make_model(scene)
    nbrs = allocate_neighbors(model, positions, model.capacity)
    idx = np.asarray(nbrs.idx)
    pos, d = np.asarray(positions), np.asarray(diameters)
    n = len(d)
    filled = (idx[0] < n) & (idx[1] < n)
    i, j = idx[0][filled], idx[1][filled]
    r = np.linalg.norm(pos[i] - pos[j], axis=1)
    contact = 0.5 * (d[i] + d[j])
    return {"slots": int(idx.shape[1]), "listed": int(filled.sum()),
            "own_radius": int(np.sum(r < contact + scene.numerics.skin)),
            "touching": int(np.sum(r < contact))}


def main(argv=None) -> None:
    import jaxdig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["paper-0.762", "paper-0.610", "tiny"])
    ap.add_argument("--packings", type=int, default=3)
    ap.add_argument("--name", default="pair_slots")
    args = ap.parse_args(argv)
    rows = []
    for name in args.scenes:
        scene = jaxdig.preset(name)
        if scene.numerics.neighbor_format != "half":
            raise SystemExit(f"{name}: numerics.neighbor_format is not 'half'")
        pk = jaxdig.make_packings(scene, indices=list(range(args.packings)), seed=0)
        for k in range(args.packings):
            row = {"scene": name, "packing": k, "grains": int(pk.positions.shape[1]),
                   **count(scene, pk.positions[k], pk.diameters[k])}
            row["listed_of_slots"] = row["listed"] / row["slots"]
            row["own_radius_of_slots"] = row["own_radius"] / row["slots"]
            rows.append(row)
            print(row, flush=True)
    write_tables(args.name, rows, {**machine_info(), "seed": 0,
                                   "command": "python benchmarks/pair_slots.py"})


if __name__ == "__main__":
    main()
