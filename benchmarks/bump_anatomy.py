"""Where a run's integration steps go, bump by bump and within one long
relaxation (no timing: step counts and states only).

Part 1: one realisation of a scene (paper-0.762 by default, the presets'
walled row) run for ``--bumps`` bumps in one process; the distribution of
steps per bump (``relax_steps``): percentiles, the share of one-step bumps
and the share of all steps taken by the longest 1 / 5 / 10 / 20 % of bumps.

Part 2: the longest of those bumps replayed step by step with the scene's
relaxer from the relaxed state before it (the engine's positions; grain and
digger velocities set to zero, which the engine carries at the tolerance's
level) and the same push. Every step is classed by what the coasting
relaxer (``relax.coast``) sees after it: *quiet* (the potential measure and
the grains' kinetic measure below ``COAST_QUIET`` times the tolerances, the
states where it looks for a free flight), whether the digger touches a
grain there (its contact energy with the grains is not zero), and the
steps where it flew (the digger moved more than ten times ``V dt``).

    python benchmarks/bump_anatomy.py            # about 3 minutes

Writes ``results/bump_anatomy.{json,md}`` (``--name`` adds a suffix).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)


def distribution(steps) -> dict:
    import numpy as np

    s = np.sort(np.asarray(steps))[::-1]
    share = np.cumsum(s) / max(1, s.sum())
    top = lambda f: float(share[max(0, int(round(f * len(s))) - 1)])
    return {"bumps": int(len(s)), "steps": int(s.sum()), "mean": float(s.mean()),
            **{f"p{q}": float(np.percentile(s, q)) for q in (25, 50, 75, 90, 99)},
            "max": int(s.max()), "one_step_share": float(np.mean(s == 1)),
            "top1%_share": top(0.01), "top5%_share": top(0.05), "top10%_share": top(0.10),
            "top20%_share": top(0.20)}


def replay(scene, bump: int, seed: int = 0, max_steps: int = 200_000) -> dict:
    """Bump ``bump`` of realisation 0, step by step (module docstring)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxdig
    import _relaxbench as rb
    from jaxdig.physics.compose import make_model, params_from_scene
    from jaxdig.physics.neighbors import allocate_neighbors, default_capacity, update_neighbors
    from jaxdig.physics.terms import Bodies
    from jaxdig.relax import coast_quiet, converged, make_relaxer

    before = jaxdig.run(scene, [0], seed, max_bumps=bump, workers=1)
    pos = before.final_positions.values[0]
    dpos = before.final_digger_position.values[0]
    diam = before.diameters.values[0]
    state = rb.State(pos[None], np.zeros_like(pos)[None], dpos[None], np.zeros((1, 2)))
    pos1, dpos1, captured = rb.apply_bumps(scene, state, diam[None], rb.push_keys(seed, [0]),
                                           np.array([int(before.n_push_total.values[0])]))
    model, p = make_model(scene), params_from_scene(scene)
    relaxer = make_relaxer(scene, model)
    D = jnp.asarray(diam)
    b = Bodies(jnp.asarray(pos1[0]), jnp.zeros_like(jnp.asarray(pos1[0])), D,
               jnp.asarray(dpos1[0]), jnp.zeros(2))
    nbrs = allocate_neighbors(model, b.pos, int(default_capacity(scene) * 1.5), D, b.dpos)

    @jax.jit
    def step(dyn, nbrs):
        new = relaxer.step(dyn, D, nbrs.idx, p)
        quiet = coast_quiet(new, D, p, scene.relax.stop_rule)
        touch = jnp.sum(model.digger_contacts(Bodies(new.pos, new.vel, D, new.dpos, new.dvel), p)[1]) > 0
        before = jnp.sqrt(jnp.sum(dyn.dvel ** 2))
        flew = jnp.sqrt(jnp.sum((new.dpos - dyn.dpos) ** 2)) > 10 * before * p.dt + 1e-12
        speed = jnp.sqrt(jnp.sum(new.dvel ** 2))      # the digger's, after the step
        return new, update_neighbors(model, nbrs, new.pos, new.dpos), quiet, touch, flew, speed

    dyn = relaxer.init(b, nbrs.idx, p)
    quiet_n = touch_n = flew_n = 0
    speeds = []
    steps = 0
    while steps < max_steps:
        dyn, nbrs, quiet, touch, flew, speed = step(dyn, nbrs)
        steps += 1
        quiet_n += bool(quiet)
        touch_n += bool(quiet) and bool(touch)
        flew_n += bool(flew)
        speeds.append(float(speed))
        if bool(converged(dyn, p)):
            break
    return {"bump": bump, "captured": bool(captured[0]), "steps": steps,
            "quiet_steps": quiet_n, "quiet_and_touching": touch_n, "flights": flew_n,
            "digger_speed_first": speeds[0], "digger_speed_max": max(speeds),
            "digger_speed_last": speeds[-1]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--bumps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)

    import numpy as np
    import jaxdig

    scene = preset(args.scene)
    ds = jaxdig.run(scene, [0], args.seed, max_bumps=args.bumps, workers=1)
    steps = ds.relax_steps.values[0]
    steps = steps[steps >= 0]
    dist = distribution(steps)
    rows = [{"what": f"{args.scene} realisation 0, {dist['bumps']} bumps", **dist}]
    print(rows[-1], flush=True)
    longest = int(np.argmax(steps))
    one = {**replay(scene, longest, args.seed), "engine_steps": int(steps[longest])}
    rows.append({"what": f"bump {longest} (the longest) replayed", **one})
    print(rows[-1], flush=True)
    name = "bump_anatomy" + (f"_{args.name}" if args.name else "")
    command = "python benchmarks/bump_anatomy.py " + " ".join(sys.argv[1:] if argv is None else argv)
    write_tables(name, rows, {"scene": args.scene, "seed": args.seed, **machine_info(),
                              "command": command.strip()})


if __name__ == "__main__":
    main()
