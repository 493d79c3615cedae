"""Reproduce the docs/model.md §9 worked case and print how far jaxdig lands from it.

    python scripts/worked_case.py                 # both schemes, tolerance 1e-20 (minutes)
    python scripts/worked_case.py --tol 1e-12     # quicker, looser
"""

import argparse
import time

import numpy as np

from jaxdig import worked_case


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tol", type=float, default=None, help="PE and KE tolerance (default: the case's)")
    ap.add_argument("--schemes", default="reference,one-eval")
    args = ap.parse_args()
    case = worked_case.load()
    for scheme in args.schemes.split(","):
        t0 = time.perf_counter()
        ds = case.run(scheme, tol=args.tol)
        where, captured = case.expected(scheme)
        got = ds.digger_position.values[0, : len(where)]
        err = np.abs(got - where).max(axis=1)
        print(f"{scheme:>9}: {time.perf_counter() - t0:6.1f} s, "
              f"{int(ds.total_steps[0])} steps, captures match: "
              f"{np.array_equal(ds.n_ejected.values[0, :len(where)], captured)}, "
              f"largest digger deviation {err.max():.2e} d_s (bump {int(err.argmax())})")


if __name__ == "__main__":
    main()
