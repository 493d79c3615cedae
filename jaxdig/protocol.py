"""The bump protocol (docs/model.md §5) as pure per-realisation functions.

One bump: if any grain's centre lies in the recess square, capture every
such grain and move it back along the heading by ``D_d/2 + eject_offset``
(an ejection event, no push); otherwise push the digger with the grains held
fixed by ``|N(0, alpha_x sigma)|`` along the heading and ``N(0, alpha_y
sigma)`` sideways, and record the resistance force right after the push. The
relaxation that follows is :mod:`jaxdig.relax`'s; the engine strings bumps
together and applies :func:`stop_status`.

The automated protocol (docs/model.md §5.3, ``protocol.kind = "automated"``)
replaces the random push by the laboratory digger's moves: :class:`Heading`
is a realisation's heading and where it stands in its attempts, and
:func:`automated_move` the move its next bump makes.
"""

from __future__ import annotations

from typing import NamedTuple

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig.physics.terms import Bodies, Params, _perp
from jaxdig.status import MovePhase, Status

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


# --------------------------------------------------------------------------
# the automated protocol (docs/model.md §5.3)
# --------------------------------------------------------------------------

#: the headings the automated digger draws from, in degrees about the
#: reference direction (``digger.heading``): theta_1 in {-90, ..., 90},
#: theta_2 in {-30, ..., 30}, and Theta = theta_1 + theta_2 within +-THETA_MAX
THETA1_DEGREES = tuple(range(-90, 91, 10))
THETA2_DEGREES = tuple(range(-30, 31, 10))
THETA_MAX = 90.0
#: theta_2 draws per theta_1 (the experiment's seven one-minute tries)
THETA2_DRAWS = 7


class Heading(NamedTuple):
    """An automated realisation's heading and its place in the attempts.

    Attributes:
      theta: the heading Theta (degrees from the reference direction).
      theta1: its theta_1 (degrees).
      draws: theta_2 draws taken at this theta_1 (1 to THETA2_DRAWS).
      attempts: push attempts begun at this Theta.
      phase: the :class:`jaxdig.status.MovePhase` of the bump under way.
      sub: forward sub-moves made in the attempt under way.
      n_draw: Thetas drawn so far (the heading stream's counter).
      vector: the unit heading, the reference rotated by Theta [2].
    """
    theta: jax.Array
    theta1: jax.Array
    draws: jax.Array
    attempts: jax.Array
    phase: jax.Array
    sub: jax.Array
    n_draw: jax.Array
    vector: jax.Array


def initial_heading(p: Params) -> Heading:
    """Facing the reference direction (Theta = 0) for bump 0, every draw
    spent, so that the first attempt draws a fresh theta_1."""
    i = lambda v: jnp.asarray(v, jnp.int32)
    zero = jnp.zeros((), p.heading.dtype)
    return Heading(theta=zero, theta1=zero, draws=i(THETA2_DRAWS), attempts=p.automated.attempts,
                   phase=i(MovePhase.NONE), sub=i(0), n_draw=i(0), vector=p.heading)


def rotate(e: jax.Array, degrees) -> jax.Array:
    """The unit vector ``e`` turned by ``degrees`` counter-clockwise."""
    a = jnp.deg2rad(degrees)
    c, s = jnp.cos(a), jnp.sin(a)
    return jnp.stack([c * e[0] - s * e[1], s * e[0] + c * e[1]])


def draw_theta(key: jax.Array, theta1, new_theta1):
    """A theta_1 (a fresh one where ``new_theta1``, else ``theta1``) and a
    theta_2 for it, uniform over the values that keep Theta within
    +-THETA_MAX: the law of drawing theta_2 again until Theta is in range."""
    k1, k2 = jax.random.split(key)
    t1 = jnp.asarray(THETA1_DEGREES, theta1.dtype)
    t2 = jnp.asarray(THETA2_DEGREES, theta1.dtype)
    theta1 = jnp.where(new_theta1, t1[jax.random.randint(k1, (), 0, t1.shape[0])], theta1)
    ok = jnp.abs(theta1 + t2) <= THETA_MAX
    theta2 = t2[jax.random.categorical(k2, jnp.where(ok, 0.0, -jnp.inf))]
    return theta1, theta2


def automated_move(h: Heading, captured, key: jax.Array, p: Params):
    """The automated digger's next bump after a relaxed one (docs/model.md
    §5.3): ``(heading, along, attempt)``, the new :class:`Heading`, the move
    along its vector (d_s; negative for a retreat, 0 for an ejection) and
    whether the bump begins a push attempt (which ``N_push`` counts).

    A capture (``captured``) ejects with no move, and the heading draws
    start over. Otherwise: a forward move not yet made in full makes its
    next sub-move; a full one is followed by the retreat; after a retreat
    (or bump 0, or an ejection) a new attempt begins, at a new Theta once
    ``attempts`` are spent there (the next theta_2 draw; a new theta_1 once
    THETA2_DRAWS are spent). ``key`` is the realisation's heading stream,
    folded with ``n_draw`` for each new Theta.
    """
    a = p.automated
    captured = jnp.asarray(captured, bool)
    forward = (h.phase == MovePhase.FORWARD) & ~captured
    more = forward & (h.sub < a.moves)
    retreat = forward & ~more
    begin = (h.phase != MovePhase.FORWARD) & ~captured
    spent = h.attempts >= a.attempts
    redraw = begin & spent
    fresh = h.draws >= THETA2_DRAWS
    theta1, theta2 = draw_theta(jax.random.fold_in(key, h.n_draw), h.theta1, fresh)
    theta = jnp.where(redraw, theta1 + theta2, h.theta)
    one = jnp.ones((), jnp.int32)
    draws = jnp.where(redraw, jnp.where(fresh, one, h.draws + 1), h.draws)
    attempts = jnp.where(begin, jnp.where(spent, one, h.attempts + 1), h.attempts)
    # an ejection starts the draws over: the next attempt takes a new theta_1
    attempts = jnp.where(captured, a.attempts, attempts)
    draws = jnp.where(captured, THETA2_DRAWS, draws)
    phase = jnp.where(captured, int(MovePhase.NONE),
                      jnp.where(retreat, int(MovePhase.RETREAT), int(MovePhase.FORWARD)))
    sub = jnp.where(begin, one, jnp.where(more, h.sub + 1, h.sub))
    along = jnp.where(captured, 0.0, jnp.where(retreat, -a.retreat, a.forward))
    new = Heading(theta=theta, theta1=jnp.where(redraw, theta1, h.theta1),
                  draws=draws.astype(jnp.int32), attempts=attempts.astype(jnp.int32),
                  phase=phase.astype(jnp.int32), sub=sub.astype(jnp.int32),
                  n_draw=h.n_draw + redraw.astype(jnp.int32),
                  vector=jnp.where(redraw, rotate(p.heading, theta), h.vector))
    return new, along.astype(p.heading.dtype), begin


# --------------------------------------------------------------------------
# several diggers (docs/model.md §5.4)
# --------------------------------------------------------------------------

#: the random stream of the diggers beyond the first (``digger.others``):
#: digger k >= 1 of a realisation draws its pushes from this stream of the
#: realisation folded with k; the first digger keeps STREAM_PUSH, as alone
STREAM_DIGGERS = 3


def digger_keys(seed: int, index, n_diggers: int) -> jax.Array:
    """The push streams of a realisation's diggers [K, 2]: the first
    digger's is the one-digger scene's (:data:`STREAM_PUSH`), digger k's
    the realisation's :data:`STREAM_DIGGERS` key folded with k."""
    others = realisation_key(seed, STREAM_DIGGERS, index)
    return jnp.stack([realisation_key(seed, STREAM_PUSH, index)]
                     + [jax.random.fold_in(others, k) for k in range(1, n_diggers)])


def capture_each(digger_geometry, max_ids: int):
    """The capture check of docs/model.md §5 step 2 for each digger
    (§5.4): ``fn(bodies, params, active [K]) -> Capture`` with ``mask``
    [K, N], ``count`` [K] and ``ids`` [K, max_ids], the grain positions
    after every capture. Only the diggers still ``active`` capture; a grain
    whose centre lies in two recesses at once goes to the first of them.
    Each captured grain moves back along its own digger's heading by
    ``eject_distance``, from where it is."""
    def in_square(b, p, dpos, heading):
        return digger_geometry(b._replace(dpos=dpos), p._replace(heading=heading)).in_square

    squares = jax.vmap(in_square, (None, None, 0, 0))

    def fn(b: Bodies, p: Params, active) -> Capture:
        mask = squares(b, p, b.dpos, p.heading) & active[:, None]
        mask = mask & (jnp.cumsum(mask.astype(jnp.int32), axis=0) == 1)
        back = jnp.sum(jnp.where(mask[:, :, None], p.heading[:, None, :], 0.0), axis=0)
        pos = b.pos - p.eject_distance * back
        ids = jax.vmap(lambda m: jnp.nonzero(m, size=max_ids, fill_value=-1)[0])(mask)
        return Capture(mask, jnp.sum(mask, axis=1).astype(jnp.int32), ids.astype(jnp.int32), pos)
    return fn


def push_each(dpos: jax.Array, draws: jax.Array, p: Params) -> jax.Array:
    """Move each digger [K, 2] by its draw [K, 2] (along, across its own
    heading)."""
    return dpos + draws[:, :1] * p.heading + draws[:, 1:] * _perp(p.heading)


def travel_each(dpos: jax.Array, start: jax.Array, p: Params, measure: str = "heading"):
    """Each digger's travel since its start [K], as :func:`travel` measures
    one digger's (along its own heading, or the straight-line distance)."""
    d = dpos - start
    if measure == "distance":
        return jnp.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    return d[:, 0] * p.heading[:, 0] + d[:, 1] * p.heading[:, 1]


def stop_each(n_eject, travelled, stopped, bumps_done, p: Params):
    """The stop rule with several diggers (docs/model.md §5.4): ``(each
    [K], run [])``. A digger stops at its own ``max_ejections`` grains
    ejected or ``max_travel`` (the first that applies; a stopped digger
    keeps its code in ``stopped``, RUNNING for one still going). The run
    stops once every digger has, with the code of the first digger among
    those that stopped last, or at ``max_bumps`` bumps (bump 0 counted)
    with the diggers still going left RUNNING."""
    own = jnp.where(n_eject >= p.max_ejections, Status.MAX_EJECTIONS,
                    jnp.where(travelled >= p.max_travel, Status.MAX_TRAVEL, Status.RUNNING))
    each = jnp.where(stopped != Status.RUNNING, stopped, own).astype(jnp.int32)
    newly = (stopped == Status.RUNNING) & (each != Status.RUNNING)
    last = each[jnp.argmax(newly)]
    all_done = jnp.all(each != Status.RUNNING)
    run = jnp.where(all_done, last,
                    jnp.where(bumps_done >= p.max_bumps, Status.MAX_BUMPS, Status.RUNNING))
    return each, run.astype(jnp.int32)
