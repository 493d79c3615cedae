"""How the walled digger's pace changes on its way to the far wall, for a
start of its own (docs/model.md §5's default start, x = 0.35 L_c, is a [choice]: the
paper gives none).

Runs paper-0.762 with the digger's centre starting at ``--start`` x L_c
(and W_c / 2), the default relaxer and SPEC's stop rule (50 ejections, or
D_d of travel along the heading), and prints, per realisation, the bump at
which the digger's relaxed position first reached each fifth of D_d of
travel, the gap left between its front and the far wall at the start, and
the ejections before it first came within 1e-3 D_d of its furthest point.
The paper's walled digger "slows down while approaching the wall of the
container perpendicular to its moving direction" (docs/model.md §7: after about
0.6 D_d, reaching at most about 0.9 D_d after 50 ejections).

    python scripts/digger_start.py --start 0.5 --realisations 4 --max-bumps 9000 --out start.nc
    python scripts/digger_start.py --set protocol.capture_check=pushed --out pushed.nc

A long run can be read part-way with ``jaxdig peek start.nc`` (it
checkpoints to ``start.nc.ckpt``, and ``--resume`` continues it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from jaxdig.analysis.compare import milestones


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start", type=float, default=0.35,
                    help="the digger centre's start, a fraction of L_c (default: %(default)s)")
    ap.add_argument("--realisations", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-bumps", type=int, default=20000)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="another scene change, e.g. protocol.capture_check=pushed or "
                         "digger.mass=1000 (repeatable; numbers are read as numbers)")
    ap.add_argument("--out", type=Path, required=True, help="results file (netCDF)")
    args = ap.parse_args(argv)
    import jaxdig
    from jaxdig import results

    base = jaxdig.preset("paper-0.762")
    length, width = base.container.length, base.container.width
    if not 0.0 < args.start < 1.0:
        raise SystemExit(f"--start = {args.start}: must lie in (0, 1), a fraction of L_c")
    changes = {"digger.start": [args.start * length, width / 2], "stop.max_bumps": args.max_bumps}
    for item in args.set:
        field, sep, text = item.partition("=")
        if not sep or not field:
            raise SystemExit(f"--set {item!r}: must be FIELD=VALUE")
        try:
            changes[field] = float(text)
        except ValueError:
            changes[field] = text
    scene = base.replace(changes)
    gap = (length - args.start * length - scene.digger.diameter / 2) / scene.digger.diameter
    ds = jaxdig.run(scene, args.realisations, seed=args.seed, strategy="map", progress=True,
                    checkpoint=args.out.with_name(args.out.name + ".ckpt"), resume=True,
                    checkpoint_every=60.0)
    results.save(ds, args.out)
    print(f"start {args.start} L_c: the front {gap:.3f} D_d from the far wall")
    for row in milestones(ds):
        print(row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
