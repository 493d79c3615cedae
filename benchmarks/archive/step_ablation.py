"""What each force term costs in the damped step (issue 4: where the time
of a step goes, for the per-step targets it does not meet).

The bare step of the scene's damped Verlet (``relax.method = "verlet"``)
on paper-0.762 packing 0, pinned to one core, with the neighbour list and
diameters passed as data (as the engine does: compile-time constant
indices fold differently and overstate some savings), once with every
term and once with each term left out (``make_model(..., leave_out=)``;
such a model is not the scene's physics, so this measures cost only).
The variants are compiled once and then timed in alternating rounds in
one process, so that the machine's drift (up to ~2x within minutes on the
project's 2-core machine) falls on all of them alike; the table gives the
median over rounds of each variant's time per step over the full step's
in the same round, and what that saves.

On a periodic scene the container-wall variant is left out and one more is
timed: the differences wrapped by jax-md's ``periodic_displacement`` (a
remainder) instead of jaxdig's rounding (``minimum_image``). On a coasting
scene (the paper presets) one more: the step without the check for a free
flight (``relax.coast`` off).

Writes ``results/step_ablation[_SCENE].{json,md}`` (``--name``: ``_NAME``).

    python benchmarks/archive/step_ablation.py                 # about 2 minutes
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: _common, _steps
from _common import machine_info, write_tables  # noqa: E402
from jaxdig.scene import preset  # noqa: E402  (NAME, or NAME+spec: SPEC's reading)

#: the variants: terms left out (empty: the full step)
VARIANTS = {
    "full step": (),
    "without digger_elastic": ("digger_elastic",),
    "without grain_damping": ("grain_damping",),
    "without container_walls": ("container_walls",),
    "without base_drag": ("base_drag",),
}


#: the variant of a periodic scene that wraps differences as jax-md's
#: ``space.periodic_displacement`` does (a remainder) instead of jaxdig's
#: rounding (:func:`jaxdig.physics.terms.minimum_image`)
MOD_WRAP = "jax-md's mod wrap"


#: the variant of a coasting scene (``relax.coast``) without the check for a
#: free flight after each step (the damped step alone; from the benchmark's
#: start, a pushed digger in contact, no flight is taken in either)
NO_COAST = "without the coast check"


def _mod_wrap(dr, side):
    import jax.numpy as jnp
    from jax_md import space

    return space.periodic_displacement(jnp.asarray(side, dr.dtype), dr)


def compiled_loop(scene, packings, steps: int, leave_out: tuple, wrap=None):
    """``(compiled fori_loop of steps bare steps, its arguments, fusions)``.
    ``wrap``: a replacement for the minimum-image function, used while the
    step is traced."""
    import contextlib
    from unittest import mock

    import jax
    from _steps import pushed_start

    patch = (mock.patch("jaxdig.physics.terms.minimum_image", wrap) if wrap is not None
             else contextlib.nullcontext())
    with patch:
        _, relaxer, p, dyn, nbrs, diam = pushed_start(scene, packings, leave_out)
        loop = jax.jit(lambda d, idx, diam: jax.lax.fori_loop(
            0, steps, lambda i, d: relaxer.step(d, diam, idx, p), d))
        args = (dyn, nbrs.idx, diam)
        compiled = loop.lower(*args).compile()
    return compiled, args, compiled.as_text().count(" fusion(")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="paper-0.762")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--core", type=int, default=0, help="the CPU this process is pinned to")
    ap.add_argument("--name", default=None, help="results/step_ablation_NAME.{json,md}")
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.core})

    import jax
    import jaxdig

    scene = preset(args.scene).replace({"relax.method": "verlet"})
    packings = jaxdig.make_packings(scene, indices=[0], seed=0)
    from jaxdig.physics import make_model

    terms = set(make_model(scene).term_names)
    # name: (scene, terms left out, minimum-image replacement)
    variants = {name: (scene, leave_out, None) for name, leave_out in VARIANTS.items()
                if set(leave_out) <= terms}
    if scene.periodic:
        variants[MOD_WRAP] = (scene, (), _mod_wrap)
    if scene.relax.coast:
        variants[NO_COAST] = (scene.replace({"relax.coast": False}), (), None)
    loops = {}
    for name, (variant, leave_out, wrap) in variants.items():
        t0 = time.perf_counter()
        compiled, call_args, fusions = compiled_loop(variant, packings, args.steps, leave_out, wrap)
        jax.block_until_ready(compiled(*call_args))
        loops[name] = (compiled, call_args, fusions, time.perf_counter() - t0)
    times = {name: [] for name in loops}
    order = list(loops)
    for r in range(args.rounds):
        for name in (order if r % 2 == 0 else order[::-1]):
            compiled, call_args = loops[name][:2]
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*call_args))
            times[name].append(1e6 * (time.perf_counter() - t0) / args.steps)
    full = np.asarray(times["full step"])
    rows = []
    for name, (_, _, fusions, compile_s) in loops.items():
        t = np.asarray(times[name])
        ratio = float(np.median(t / full))
        rows.append({"variant": name, "us_per_step_median": float(np.median(t)),
                     "us_per_step_min": float(t.min()), "vs_full_step": ratio,
                     "share_of_step": 1.0 - ratio, "fusions_in_program": fusions,
                     "compile_s": compile_s})
        print(rows[-1], flush=True)
    name = "step_ablation" + (f"_{args.name}" if args.name else
                              "" if args.scene == "paper-0.762" else f"_{args.scene}")
    write_tables(name, rows, {
        "scene": args.scene, "steps": args.steps, "rounds": args.rounds, "core": args.core,
        **machine_info(), "command": "python benchmarks/archive/step_ablation.py " + " ".join(sys.argv[1:])})


if __name__ == "__main__":
    main()
