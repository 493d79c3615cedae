"""Time to prepare paper packings (docs/model.md §2): compile apart from run.

    python benchmarks/packing_time.py --scene paper-0.762 --n 10
"""

import argparse
import time

import numpy as np

from _common import machine_info, write_tables
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--n", type=int, default=10)
    args = ap.parse_args()
    import jaxdig
    import jaxdig.packing

    scene = preset(args.scene)
    rows = []
    for method in ("lbfgs", "fire"):
        grown = scene.replace({"grains.minimizer": method})
        t0 = time.perf_counter()
        jaxdig.make_packings(grown, 1, seed=99)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        p = jaxdig.make_packings(grown, args.n, seed=0)
        run = time.perf_counter() - t0
        rows.append({"method": method, "n": args.n, "first_call_s (compile + 1 packing)": first,
                     "run_s": run, "phi_mean": float(np.mean(p.phi)),
                     "max_overlap": float(np.max(p.max_overlap)),
                     "steps_mean": float(np.mean(p.steps))})
        print(rows[-1], flush=True)
    write_tables("packing_time", rows, {"scene": args.scene, **machine_info()})


if __name__ == "__main__":
    main()
