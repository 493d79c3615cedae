"""The bump protocol (docs/model.md §5) as pure per-realisation functions.

One bump: if any grain's centre lies in the recess square, capture every
such grain and move it back along the heading by ``D_d/2 + eject_offset``
(an ejection event, no push); otherwise push the digger with the grains held
fixed by ``|N(0, alpha_x sigma)|`` along the heading and ``N(0, alpha_y
sigma)`` sideways, and record the resistance force right after the push. The
relaxation that follows is :mod:`jaxdig.relax`'s; the engine strings bumps
together and applies :func:`stop_status`.
"""

from __future__ import annotations

from typing import NamedTuple

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.physics.terms import Bodies, Params, _perp
from jaxdig.status import Status

# Random streams: each realisation's keys depend only on (seed, stream, index).
STREAM_PACKING = 1
STREAM_PUSH = 2


def realisation_key(seed: int, stream: int, index) -> jax.Array:
    """The PRNG key of one realisation's stream (``index`` may be traced)."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), stream), index)


class Capture(NamedTuple):
    """Result of the capture check: which grains, how many, their first
    ``max_ids`` indices (-1 fill), and the grain positions after the move."""
    mask: jax.Array
    count: jax.Array
    ids: jax.Array
    pos: jax.Array


def capture(digger_geometry, max_ids: int):
    """The capture check of docs/model.md §5 step 2.

    ``digger_geometry`` is :func:`jaxdig.physics.terms.digger_geometry` built
    with the recess; a grain is captured when its centre satisfies
    ``R - s <= x' <= R`` and ``|y'| <= s/2`` (boundaries included), and moves
    by ``-eject_distance * e`` from its own position, landing in the digger's
    rear half, from where the elastic force ejects it.
    """
    def fn(b: Bodies, p: Params) -> Capture:
        g = digger_geometry(b, p)
        mask = g.in_square
        pos = jnp.where(mask[:, None], b.pos - p.eject_distance * p.heading, b.pos)
        ids = jnp.nonzero(mask, size=max_ids, fill_value=-1)[0].astype(jnp.int32)
        return Capture(mask, jnp.sum(mask).astype(jnp.int32), ids, pos)
    return fn


def draw_push(key: jax.Array, p: Params) -> jax.Array:
    """One push in the heading frame: ``(|N(0, alpha_x sigma)|, N(0, alpha_y sigma))``."""
    z = jax.random.normal(key, (2,), p.push_x.dtype)
    return jnp.stack([jnp.abs(z[0]) * p.push_x, z[1] * p.push_y])


def push_digger(dpos: jax.Array, draw: jax.Array, p: Params) -> jax.Array:
    """Move the digger by ``draw`` (along, across the heading)."""
    return dpos + draw[0] * p.heading + draw[1] * _perp(p.heading)


def travel(dpos: jax.Array, start: jax.Array, p: Params, measure: str = "heading") -> jax.Array:
    """How far the digger has moved since the start (unwrapped), as the stop
    rule measures it (``stop.travel``): ``heading`` (docs/model.md §5), along the
    heading; ``distance``, the straight-line distance."""
    if measure == "distance":
        d = dpos - start
        return jnp.sqrt(d[0] * d[0] + d[1] * d[1])
    return (dpos - start) @ p.heading


def stop_status(n_eject, travelled, bumps_done, p: Params) -> jax.Array:
    """docs/model.md §5 stop rule after a relaxed bump: the first of ``max_ejections``
    grains ejected, ``max_travel`` along the heading, ``max_bumps`` bumps
    (bump 0 counted). RUNNING if none applies."""
    return jnp.where(n_eject >= p.max_ejections, Status.MAX_EJECTIONS,
           jnp.where(travelled >= p.max_travel, Status.MAX_TRAVEL,
           jnp.where(bumps_done >= p.max_bumps, Status.MAX_BUMPS, Status.RUNNING))).astype(jnp.int32)
