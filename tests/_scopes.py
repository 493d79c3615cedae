"""Equation counts per named scope of a traced force function (the tests
that only the effects a scene calls for are compiled)."""

import jax
import jax.extend
import jax.numpy as jnp

from jaxdig.physics import Bodies, params_from_scene, neighbors


def scope_counts(model, scene, n: int = 5) -> dict[str, int]:
    """Equations per top-level named scope of ``model.forces`` traced on
    ``n`` grains with every pair listed."""
    b = Bodies(jnp.zeros((n, 2)), jnp.zeros((n, 2)), jnp.ones(n), jnp.zeros(2), jnp.zeros(2))
    jaxpr = jax.make_jaxpr(model.forces)(b, neighbors.all_pairs(model, n), params_from_scene(scene))
    counts: dict[str, int] = {}

    def walk(jp, prefix):
        for eqn in jp.eqns:
            stack = "/".join(s for s in (prefix, str(eqn.source_info.name_stack)) if s)
            top = stack.split("/")[0]
            counts[top] = counts.get(top, 0) + 1
            for v in eqn.params.values():
                for sub in (v if isinstance(v, (list, tuple)) else [v]):
                    if isinstance(sub, jax.extend.core.ClosedJaxpr):
                        walk(sub.jaxpr, stack)
                    elif isinstance(sub, jax.extend.core.Jaxpr):
                        walk(sub, stack)

    walk(jaxpr.jaxpr, "")
    return counts
