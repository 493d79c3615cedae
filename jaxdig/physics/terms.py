"""The force terms of the model, one small factory each (docs/model.md §3-4).

Every factory returns a function ``term(bodies, ctx, params) -> Contribution``
that adds a force on every grain, a force on the digger and a potential energy;
``ctx`` is the shared :class:`PairGeometry` for grain-grain terms and unused by
the others.
The composer (:mod:`jaxdig.physics.compose`) picks only the terms a scene
calls for, so a term that is off never reaches the compiled program.

Conventions: ``r_ij`` is the centre distance, ``d_ij = (d_i + d_j)/2``, the
overlap ``delta_ij = d_ij - r_ij``, ``n_ij`` the unit normal from j to i and
``t_ij = (-n_y, n_x)``; H is the step function. Lengths in d_s, energies in
eps, times in sqrt(m_s d_s^2 / eps).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
import jax
import jax.numpy as jnp

from jaxdig._params import Params  # noqa: F401  (the traced coefficients, re-exported)


class Bodies(NamedTuple):
    """The mechanical state the forces depend on.

    Attributes:
      pos: grain centres [N, 2] (unwrapped in periodic scenes).
      vel: grain velocities [N, 2].
      diam: grain diameters [N].
      dpos: digger centre [2] (unwrapped).
      dvel: digger velocity [2].
    """
    pos: jax.Array
    vel: jax.Array
    diam: jax.Array
    dpos: jax.Array
    dvel: jax.Array


class Contribution(NamedTuple):
    """What one term adds.

    Attributes:
      grain_force: force on every grain [N, 2] (a :class:`SlotForce` for the
        grain-grain terms).
      digger_force: force on the digger that needs no sum over grains [2].
      energy: potential energy that needs no sum over grains [].
      reaction: per-grain forces on the digger [N, 2] (None if none): the
        composer sums them over grains, together with ``grain_energy``, in
        one reduction per force evaluation.
      grain_energy: per-grain potential energy [N] (None if none).
    """
    grain_force: jax.Array
    digger_force: jax.Array
    energy: jax.Array
    reaction: jax.Array | None = None
    grain_energy: jax.Array | None = None


def sum_rows(rows) -> jax.Array:
    """Sum over the leading axis as a chain of elementwise adds.

    On the XLA CPU backend every reduction is a kernel of its own (about
    2 us per lane at N = 262, whatever its size); adding a short leading
    axis (neighbour slots, contact kinds, vector components) row by row
    fuses with the producers instead.
    """
    if rows.shape[0] == 0:
        return jnp.zeros(rows.shape[1:], rows.dtype)
    total = rows[0]
    for k in range(1, rows.shape[0]):
        total = total + rows[k]
    return total


Term = Callable[[Bodies, jax.Array, Params], Contribution]


def _unit(dr: jax.Array, fallback: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Distance and unit vector of ``dr``; ``fallback`` where the distance is 0
    (coincident centres), so the force stays finite and, with an antisymmetric
    fallback, still obeys Newton's third law."""
    r2 = jnp.sum(dr * dr, axis=-1)
    pos = r2 > 0
    r = jnp.sqrt(jnp.where(pos, r2, 1.0))
    n = jnp.where(pos[..., None], dr / r[..., None], fallback)
    return jnp.where(pos, r, 0.0), n


def _perp(v: jax.Array) -> jax.Array:
    """Rotate by +90 degrees: (x, y) -> (-y, x)."""
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


class PairGeometry(NamedTuple):
    """Grain-grain contacts over a neighbour list, computed once per force
    evaluation and shared by the pair terms. Every field has the list's
    layout: ``[K, N]`` for the dense list (slot-major, so elementwise work
    vectorises along the grains), ``[P]`` for the half list (one entry per
    candidate pair)."""
    nx: jax.Array        # n_ij, x component
    ny: jax.Array        # n_ij, y component
    overlap: jax.Array   # delta_ij (0 where no contact)
    d_ij: jax.Array
    contact: jax.Array   # H(delta_ij) and a real neighbour
    dvx: jax.Array | None  # relative velocity v_i - v_j, x (damped scenes)
    dvy: jax.Array | None
    share: float = 0.5   # the fraction of a pair's energy one entry carries


class PairLayout(NamedTuple):
    """How a neighbour-list format turns into pair geometry and back into
    forces on grains.

    Attributes:
      geometry: ``(bodies, nbr_idx) -> PairGeometry``.
      total: ``(slot_force, nbr_idx, base [N, 2]) -> (base + force [N, 2],
        grain_energy [N] or None)``: the pair terms' summed entries added,
        as forces, to ``base`` (the other terms' forces on the grains).
      energy: ``slot_force -> []``: the pairs' potential energy where the
        layout sums it over entries (half list), else 0 (the dense list's
        energy comes per grain from ``total``).
    """
    geometry: Callable
    total: Callable
    energy: Callable


def minimum_image(dr: jax.Array, side) -> jax.Array:
    """A periodic difference wrapped to its minimum image, ``dr - side
    round(dr / side)``: within ``[-side/2, side/2]``, and equal to jax-md's
    ``space.periodic_displacement`` (``mod(dr + side/2, side) - side/2``)
    to rounding, except at exactly half a side, where either image is the
    nearest. The same wrap without the remainder, which XLA's CPU backend
    computes far more slowly than a rounding: with jax-md's wrap the
    paper-0.762-pbc step measured 1.37x this one's
    (``benchmarks/archive/step_ablation.py --scene paper-0.762-pbc``)."""
    side = jnp.asarray(side, dr.dtype)
    return dr - side * jnp.round(dr * (1 / side))


def pair_geometry(box, periodic: bool, *, velocities: bool, half: bool = False,
                  complex_update: bool | None = None) -> PairLayout:
    """Geometry of every candidate pair in a jax-md neighbour list.

    ``half=False``: a dense list ``[N, K]``, where every pair appears twice
    (once per grain), so each grain sums its own slots without a scatter
    and carries half the pair's energy. ``half=True``: jax-md's
    ``OrderedSparse`` list ``[2, P]`` (row 0 the receiver j, row 1 the
    sender i, j < i), where every pair appears once: the pair arithmetic
    is done once and the force is added to i and subtracted from j by two
    scatters of one update array (``numerics.neighbor_format``; 1.3-2x
    cheaper per step on the CPU, ``benchmarks/archive/neighbor_format.py``). With
    ``complex_update`` (the default on the CPU backend, where it makes a
    step ~1.3x cheaper) that array holds one complex number ``fx + i fy``
    per pair; otherwise ``[P, 2]`` reals (the default elsewhere, whose
    atomic scatter-adds are not known to handle complex128 well; no
    accelerator was at hand to measure it).

    Each neighbour's position, diameter and (with ``velocities``) velocity is
    gathered once per evaluation. Differences ``r_i - r_j`` are taken per
    component; in a periodic box each is wrapped to its minimum image
    (:func:`minimum_image`). Padding entries (index N) are
    masked. Coincident centres get the normal +x for i > j and -x for i < j
    (antisymmetric, so forces stay equal and opposite).
    """
    lx, ly = float(box[0]), float(box[1])

    def contacts(b: Bodies, i, j, real) -> PairGeometry:
        """``i`` None: the dense list's own grain, broadcast along the slots
        (no gather)."""
        own = (lambda a: a[None, :]) if i is None else (lambda a: a[i])
        # one 1-D gather per component: measured faster on CPU than one
        # gather of packed rows
        px, py = b.pos[:, 0], b.pos[:, 1]
        dx = own(px) - px[j]
        dy = own(py) - py[j]
        if periodic:
            dx = minimum_image(dx, lx)
            dy = minimum_image(dy, ly)
        r2 = dx * dx + dy * dy
        apart = r2 > 0
        inv_r = jnp.where(apart, jax.lax.rsqrt(jnp.where(apart, r2, 1.0)), 0.0)
        if i is None:
            i_gt_j = jnp.arange(b.pos.shape[0])[None, :] > j
        else:
            i_gt_j = i > j
        nx = jnp.where(apart, dx * inv_r, jnp.where(i_gt_j, 1.0, -1.0))
        ny = dy * inv_r
        d_ij = 0.5 * (own(b.diam) + b.diam[j])
        delta = d_ij - r2 * inv_r
        contact = real & (delta > 0)
        dvx = own(b.vel[:, 0]) - b.vel[:, 0][j] if velocities else None
        dvy = own(b.vel[:, 1]) - b.vel[:, 1][j] if velocities else None
        return PairGeometry(nx, ny, jnp.where(contact, delta, 0.0), d_ij, contact, dvx, dvy,
                            1.0 if half else 0.5)

    use_complex = jax.default_backend() == "cpu" if complex_update is None else bool(complex_update)
    if half:
        def geometry(b: Bodies, nbr_idx: jax.Array) -> PairGeometry:
            n_grains = b.pos.shape[0]
            real = nbr_idx[1] < n_grains
            i = jnp.where(real, nbr_idx[1], 0)
            j = jnp.where(real, nbr_idx[0], 0)
            return contacts(b, i, j, real)

        def total(f: "SlotForce", nbr_idx: jax.Array, base: jax.Array):
            # Padding entries carry index N: dropped by the scatter. Both
            # ends read one update array (subtracted at j: a - f is a + (-f)
            # exactly). With a separate array per end XLA evaluated every
            # pair's arithmetic once per component and once per scatter
            # (four times); a [P, 2] real array takes it to once per
            # component, a complex one (fx + i fy, use_complex) to once.
            # Complex adds are componentwise, so every sum is the real
            # scatter's, in the same order; the values still move at
            # rounding level between the forms because XLA's CPU backend
            # contracts a * b + c into FMAs within a fusion, and the
            # fusions differ (complex: ~1.3x less time per step,
            # benchmarks/archive/thunk_handoffs.py).
            i, j = nbr_idx[1], nbr_idx[0]
            if use_complex:
                update = jax.lax.complex(f.x, f.y)
                acc = jax.lax.complex(base[:, 0], base[:, 1])
            else:
                update, acc = jnp.stack([f.x, f.y], axis=-1), base
            out = acc.at[i].add(update, mode="drop").at[j].subtract(update, mode="drop")
            if use_complex:
                out = jnp.stack([jnp.real(out), jnp.imag(out)], axis=-1)
            return out, None

        def energy(f: "SlotForce"):
            return jnp.zeros((), f.x.dtype) if f.energy is None else jnp.sum(f.energy)
    else:
        def geometry(b: Bodies, nbr_idx: jax.Array) -> PairGeometry:
            n_grains = b.pos.shape[0]
            idx = nbr_idx.T
            real = idx < n_grains
            return contacts(b, None, jnp.where(real, idx, 0), real)

        def total(f: "SlotForce", nbr_idx: jax.Array, base: jax.Array):
            force, grain_energy = f.total()
            return base + force, grain_energy

        def energy(f: "SlotForce"):
            return jnp.zeros((), f.x.dtype)

    return PairLayout(geometry, total, energy)


def grain_elastic() -> Term:
    """Elastic normal force between grains (docs/model.md §3).

    ``f_ij = eps / d_ij^2 * delta_ij * H(delta_ij) * n_ij``, energy
    ``eps/2 (1 - r_ij/d_ij)^2`` per contact. ``ctx`` is the
    :class:`PairGeometry`; the force comes back per list entry
    (:class:`SlotForce`) with the entry's share of the pair energy (half in
    the dense list, where every pair appears twice; all of it in the half
    list), and the composer sums all pair terms' entries at once.
    """
    def term(b: Bodies, g: PairGeometry, p: Params) -> Contribution:
        # one division per entry: eps delta / d^2 as eps (delta/d)(1/d) (the
        # same to rounding; ~4% of the damped step on the CPU)
        inv_d = 1.0 / g.d_ij
        strain = g.overlap * inv_d
        mag = p.eps * strain * inv_d
        energy = (0.5 * g.share) * p.eps * strain * strain
        zero = jnp.zeros((), b.pos.dtype)
        return Contribution(SlotForce(mag * g.nx, mag * g.ny, energy), jnp.zeros(2, b.pos.dtype), zero)
    return term


def grain_damping(*, normal: bool, tangential: bool) -> Term:
    """Inelastic damping between touching grains (docs/model.md §3), from the relative
    velocity ``v_ij = v_i - v_j``: ``-b_n H(delta) (v_ij . n) n`` and
    ``-b_t H(delta) (v_ij . t) t`` with ``t = (-n_y, n_x)``. Only the parts
    the scene asks for are built. ``ctx`` is the :class:`PairGeometry` (built
    with velocities); the force comes back per slot."""
    def term(b: Bodies, g: PairGeometry, p: Params) -> Contribution:
        fx = jnp.zeros_like(g.dvx)
        fy = jnp.zeros_like(g.dvy)
        if normal:
            vn = p.b_n * (g.dvx * g.nx + g.dvy * g.ny)
            fx, fy = fx - vn * g.nx, fy - vn * g.ny
        if tangential:
            vt = p.b_t * (g.dvy * g.nx - g.dvx * g.ny)
            fx, fy = fx + vt * g.ny, fy - vt * g.nx
        slots = SlotForce(jnp.where(g.contact, fx, 0.0), jnp.where(g.contact, fy, 0.0))
        return Contribution(slots, jnp.zeros(2, b.pos.dtype), jnp.zeros((), b.pos.dtype))
    return term


class SlotForce(NamedTuple):
    """A pair term's force on grain i from its neighbour j in each list
    entry, x and y (the list's layout: [K, N] dense, [P] half), and (elastic
    term) the entry's share of the pair energy (None otherwise)."""
    x: jax.Array
    y: jax.Array
    energy: jax.Array | None = None

    def __add__(self, other):
        e = (self.energy if other.energy is None else other.energy if self.energy is None
             else self.energy + other.energy)
        return SlotForce(self.x + other.x, self.y + other.y, e)

    def total(self) -> tuple[jax.Array, jax.Array | None]:
        """Dense layout, summed over slots: (force on each grain [N, 2], energy [N] or None)."""
        e = None if self.energy is None else sum_rows(self.energy)
        return jnp.stack([sum_rows(self.x), sum_rows(self.y)], axis=-1), e


class DiggerGeometry(NamedTuple):
    """Each grain against the digger disk and its recess square."""
    normal: jax.Array     # unit vector from the digger centre to the grain [N, 2]
    overlap: jax.Array    # disk overlap delta [N] (0 where none)
    d_contact: jax.Array  # d_i/2 + contact radius [N]
    x: jax.Array          # x' heading-frame coordinates [N]
    y: jax.Array          # y' [N]
    in_square: jax.Array  # centre inside the recess square [N]
    # the recess bottom x' = R - s + offset of a vibrating recess [] (None,
    # no leaf, where the recess does not vibrate: then it is R - s)
    bottom: jax.Array | None = None


def digger_geometry(displacement, *, recess: bool, vibration: bool = False):
    """Grain coordinates in the digger's frame and the disk contact (docs/model.md §4).

    With ``x' = (r - X).e``, ``y' = (r - X).e_perp``: a grain with
    ``x' >= R - s`` and ``|y'| <= s/2`` meets a carved surface of radius
    ``R - s``; every other grain meets radius ``R``. A grain at the digger's
    centre is pushed along the heading.

    ``vibration`` (a vibrating recess, docs/model.md §5.2; ``recess`` only):
    the recess is displaced along the heading by ``o =
    params.vibration.offset``: the strip is ``x' >= R - s + o``, its
    carved radius ``R - s + o``, the square ``R - s + o <= x' <= R + o``
    (its walls follow, :func:`recess_walls`); the disk's radius R
    elsewhere stays. At ``o = 0`` every value is the still recess's.
    """
    shifted = recess and vibration
    disp = jax.vmap(displacement, (0, None))

    def geometry(b: Bodies, p: Params) -> DiggerGeometry:
        dr = disp(b.pos, b.dpos)
        r, n = _unit(dr, p.heading)
        # elementwise, not ``dr @ heading``: a dot is a kernel of its own on
        # CPU, the products fuse with the rest of the geometry
        x = dr[:, 0] * p.heading[0] + dr[:, 1] * p.heading[1]
        y = dr[:, 1] * p.heading[0] - dr[:, 0] * p.heading[1]
        bottom = None
        if recess:
            # the carved surface x' = R - s and the square's mouth x' = R,
            # both moved by the offset of a vibrating recess
            floor, mouth = p.radius - p.recess, p.radius
            if shifted:
                with jax.named_scope("vibration"):
                    floor = bottom = floor + p.vibration.offset
                    mouth = mouth + p.vibration.offset
            strip = (x >= floor) & (jnp.abs(y) <= 0.5 * p.recess)
            rc = jnp.where(strip, floor, p.radius)
            in_square = strip & (x <= mouth)
        else:
            rc = jnp.broadcast_to(p.radius, r.shape)
            in_square = jnp.zeros(r.shape, bool)
        d_contact = 0.5 * b.diam + rc
        delta = d_contact - r
        out = DiggerGeometry(n, jnp.where(delta > 0, delta, 0.0), d_contact, x, y, in_square,
                             bottom)
        # on the CPU, computed once: without the barrier XLA recomputes the
        # geometry inside each of the several kernels that read it (the
        # damped step ~3% faster with it; the same values)
        return jax.lax.optimization_barrier(out) if barrier else out

    barrier = jax.default_backend() == "cpu"
    return geometry


#: the wall laws (``contact.wall_law``): the factors on docs/model.md §3's mirror-image
#: force ``eps (d - 2h) / d^2`` and energy ``eps/2 (1 - 2h/d)^2``
WALL_LAWS = {"mirror": (1.0, 1.0), "radius": (4.0, 2.0)}


def wall_law(name: str) -> tuple[float, float]:
    """``(force factor, energy factor)`` of a wall law, on docs/model.md §3's mirror image.

    ``mirror`` (docs/model.md §3): the disk meets its mirror image behind the wall,
    force ``eps (d - 2h) / d^2`` while ``2h < d``, energy ``eps/2 (1 -
    2h/d)^2``. ``radius`` (not SPEC): the paper's wall law read with its
    ``eps^W = 2 eps`` and ``d_ij`` taken as the disk's own radius ``r =
    d/2`` against the overlap with the wall itself, ``delta = r - h``: force
    ``2 eps (r - h) / r^2 = 4 eps (d - 2h) / d^2`` (four times stiffer),
    energy ``eps (1 - h/r)^2 = eps (1 - 2h/d)^2`` (twice), whose gradient
    is the force."""
    if name not in WALL_LAWS:
        raise ValueError(f"contact.wall_law = {name!r}: must be one of {', '.join(WALL_LAWS)}")
    return WALL_LAWS[name]


def _scaled(x, factor: float):
    """``factor * x``, with no multiplication in the program for SPEC's 1."""
    return x if factor == 1.0 else factor * x


def recess_walls(g: "DiggerGeometry", b: Bodies, p: Params, law: str = "mirror", energy=None):
    """The recess's three walls on the grains inside its square (docs/model.md §4): the
    bottom at ``x' = R - s`` and the sides at ``y' = +-s/2``, each with the
    wall law (:func:`wall_law`). Returns the force rows ``[3][N, 2]`` on the
    grains and their energy [N], added wall by wall onto ``energy`` where
    one is given. A vibrating recess's bottom is the geometry's
    (``DiggerGeometry.bottom``, ``R - s + offset``), and its side walls
    reach over its square, which the geometry has displaced."""
    fs, es = wall_law(law)
    e = p.heading
    e_perp = _perp(e)
    bottom = p.radius - p.recess if g.bottom is None else g.bottom
    walls = (
        (g.x - bottom, e),
        (0.5 * p.recess - g.y, -e_perp),
        (g.y + 0.5 * p.recess, e_perp),
    )
    rows = []
    for h, normal in walls:
        gap = b.diam - 2.0 * h
        touch = g.in_square & (gap > 0)
        gap = jnp.where(touch, gap, 0.0)
        rows.append((_scaled(p.eps, fs) * gap / b.diam ** 2)[:, None] * normal)
        one = 0.5 * _scaled(p.eps, es) * (gap / b.diam) ** 2
        energy = one if energy is None else energy + one
    return rows, energy


def digger_contact_forces(geometry, *, recess: bool, wall_law: str = "mirror"):
    """Per-contact elastic forces on the grains from the digger (docs/model.md §4).

    Returns ``fn(bodies, params) -> (forces [C, N, 2], energy [N])`` with one row
    per contact kind: the disk surface, then (with a recess) its bottom at
    ``x' = R - s`` and its sides at ``y' = +-s/2``. The recess walls act on
    grains whose centre is inside the square, with the wall law
    (:func:`recess_walls`; SPEC's ``eps (d_i - 2h) / d_i^2`` along the wall
    normal while ``2h < d_i``, energy ``eps/2 (1 - 2h/d_i)^2``). The digger
    feels the reaction.
    """
    def forces(b: Bodies, p: Params):
        g = geometry(b, p)
        disk = (p.eps * g.overlap / g.d_contact ** 2)[:, None] * g.normal
        energy = 0.5 * p.eps * (g.overlap / g.d_contact) ** 2
        rows = [disk]
        if recess:
            walls, energy = recess_walls(g, b, p, wall_law, energy)
            rows += walls
        return jnp.stack(rows), energy
    return forces


def digger_elastic(contact_forces) -> Term:
    """Elastic grain-digger contacts, disk and recess walls (docs/model.md §4); the
    digger feels the sum of the reactions.

    The context ``near`` is None (every grain) or the digger's candidate
    grains [K] of a pruned neighbour list (padded with N;
    ``neighbors.PrunedNeighbors``): then the contacts are evaluated on those
    grains only, the forces scattered back onto them, and the reaction and
    energy summed over them. A grain left out touches neither the disk nor
    the recess, so its force would be an exact zero."""
    def term(b: Bodies, near, p: Params) -> Contribution:
        zero = jnp.zeros((), b.pos.dtype)
        if near is None:
            rows, energy = contact_forces(b, p)
            on_grains = sum_rows(rows)
            return Contribution(on_grains, jnp.zeros(2, b.pos.dtype), zero, -on_grains, energy)
        n = b.pos.shape[0]
        real = near < n
        k = jnp.where(real, near, 0)
        rows, energy = contact_forces(Bodies(b.pos[k], b.vel[k], b.diam[k], b.dpos, b.dvel), p)
        on_near = jnp.where(real[:, None], sum_rows(rows), 0.0)
        energy = jnp.where(real, energy, 0.0)
        sums = jnp.sum(jnp.stack([on_near[:, 0], on_near[:, 1], energy]), axis=1)
        on_grains = jnp.zeros_like(b.pos).at[near].add(on_near, mode="drop")
        return Contribution(on_grains, -sums[:2], sums[2])
    return term


def digger_damping(geometry, *, normal: bool, tangential: bool) -> Term:
    """Optional damping on grain-digger disk contacts (docs/model.md §3 [choice]: off in
    the reference program), with the grain-grain coefficients and the relative
    velocity ``v_i - V``."""
    def term(b: Bodies, nbr_idx, p: Params) -> Contribution:
        g = geometry(b, p)
        v = b.vel - b.dvel
        f = jnp.zeros_like(v)
        if normal:
            f = f - p.b_n * jnp.sum(v * g.normal, -1, keepdims=True) * g.normal
        if tangential:
            t = _perp(g.normal)
            f = f - p.b_t * jnp.sum(v * t, -1, keepdims=True) * t
        f = jnp.where((g.overlap > 0)[:, None], f, 0.0)
        zero = jnp.zeros((), b.pos.dtype)
        return Contribution(f, jnp.zeros(2, b.pos.dtype), zero, reaction=-f)
    return term


def _wall_push(pos, diam, box, eps, law: str = "mirror"):
    """Walls at x = 0, L and y = 0, W on disks of diameter ``diam`` centred
    at ``pos``, with the wall law (:func:`wall_law`): docs/model.md §3's mirror image,
    force ``eps (d - 2h) / d^2`` along the inward normal while ``2h < d``,
    energy ``eps/2 (1 - 2h/d)^2``. As in SPEC, the mirror force is half the
    gradient of that energy (the paper's image picture); the energy serves
    the stopping rule only. Returns the force ``[..., 2]`` and the energy
    per body ``[...]``."""
    fs, es = wall_law(law)
    lo = diam[..., None] - 2.0 * pos
    hi = diam[..., None] - 2.0 * (box - pos)
    lo = jnp.maximum(lo, 0.0)
    hi = jnp.maximum(hi, 0.0)
    force = _scaled(eps, fs) * (lo - hi) / (diam ** 2)[..., None]
    e2 = lo ** 2 + hi ** 2
    energy = 0.5 * _scaled(eps, es) * (e2[..., 0] + e2[..., 1]) / diam ** 2
    return force, energy


def container_walls(box, law: str = "mirror") -> Term:
    """The container's side walls on every grain and on the digger (docs/model.md §3;
    the digger-wall force is a SPEC [choice]), with the wall law
    ``contact.wall_law`` (:func:`wall_law`)."""
    box = jnp.asarray(box)

    def term(b: Bodies, nbr_idx, p: Params) -> Contribution:
        fg, eg = _wall_push(b.pos, b.diam, box.astype(b.pos.dtype), p.eps, law)
        fd, ed = _wall_push(b.dpos, 2.0 * p.radius, box.astype(b.pos.dtype), p.eps, law)
        return Contribution(fg, fd, ed, grain_energy=eg)
    return term


def base_drag() -> Term:
    """Base-plate friction ``-mu v`` on every grain and the digger (docs/model.md §3)."""
    def term(b: Bodies, nbr_idx, p: Params) -> Contribution:
        return Contribution(-p.mu * b.vel, -p.mu * b.dvel, jnp.zeros((), b.pos.dtype))
    return term
