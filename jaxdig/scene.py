"""Scenes: the validated, immutable description of one digging experiment.

A :class:`Scene` holds everything that defines a simulation (docs/model.md sections
1-5): the container, the grains, the digger and its recess, the contact law,
the bump protocol, the relaxation (and the recess's vibration during it) and
the stop rule, plus the numerics that do not change the physics (precision,
neighbour-list skin, chunk sizes).

Every length is in units of the small grain diameter ``d_s``, every mass in
``m_s``, every energy in ``eps``; the few quantities given relative to the
digger diameter ``D_d`` say so (``protocol.sigma``, ``stop.max_travel``).

Scenes are frozen dataclasses, validated on construction: a bad value raises
:class:`SceneError` with one line that names the field and the allowed range.
They round-trip through TOML exactly (``Scene.to_toml`` / :func:`load_scene`,
:meth:`Scene.from_toml`). The TOML explains itself: a header on units and
defaults, and after every field its meaning, unit and allowed values, from
the one table of field rules (:data:`FIELD_RULES`) that the validation reads
too. A file may leave out any key or table (its default is taken), and
writes ``"auto"`` for a value derived from others (``grains.count``,
``digger.start``, ``digger.mass``; old files' ``0`` and ``[]`` still load).

Which force terms get compiled is derived from the scene (:meth:`Scene.effects`):
a term that is switched off, or whose coefficient is zero, is left out of the
traced program altogether.
"""

from __future__ import annotations

import math
import tomllib
from numbers import Integral, Real
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

__all__ = [
    "SceneError", "Container", "Grains", "Digger", "Contact", "Protocol",
    "Relax", "Vibration", "Sleep", "Stop", "Numerics", "Scene", "Effects", "preset", "preset_names",
    "load_scene", "PRESETS", "AUTO", "FIELD_RULES", "FieldRule", "PAPER_PROGRAM", "SPEC_READING",
    "SPEC_SUFFIX", "is_preset",
]

# Densest packing of equal disks (hexagonal); no bidisperse packing can exceed
# it by much, and the scene's phi must stay below it.
PHI_MAX = math.pi / (2.0 * math.sqrt(3.0))

#: Relative spacing of float32 numbers (machine epsilon): positions near x are
#: resolved to about ``FLOAT32_EPS * x``.
FLOAT32_EPS = 2.0 ** -23

#: what a scene file writes for a value derived from others (``grains.count``
#: from ``phi``, ``digger.start`` and ``digger.mass`` from the box and the
#: diameter); leaving the key out means the same
AUTO = "auto"


class SceneError(ValueError):
    """A scene value outside its allowed range; the message names the field."""


# --------------------------------------------------------------------------
# field checks
# --------------------------------------------------------------------------

def _num(path: str, value: Any, *, integer: bool = False, auto: bool = False) -> float | int:
    # numbers.Integral / Real: NumPy's integer and float scalars count too
    either = f'"{AUTO}" or ' if auto else ""
    if isinstance(value, bool) or not isinstance(value, (Integral, Real)):
        kind = "an integer" if integer else "a number"
        raise SceneError(f"{path} = {value!r}: must be {either}{kind}, got {type(value).__name__}")
    if integer:
        if not isinstance(value, Integral):
            if not math.isfinite(value) or value != int(value):
                raise SceneError(f"{path} = {value!r}: must be {either}an integer")
            value = int(value)
        return int(value)
    try:
        value = float(value)
    except OverflowError:
        raise SceneError(f"{path}: must be a finite number, got an integer beyond the float range") from None
    if not math.isfinite(value):
        raise SceneError(f"{path} = {value!r}: must be a finite number")
    return value


def _bounds_text(lo=None, hi=None, *, lo_open=False, hi_open=False) -> str:
    """``>= lo and < hi``: the words of a range, in error messages and in the
    comments of :meth:`Scene.to_toml` alike (a bound may be a string such as
    ``"diameter / 2"`` where another field sets it)."""
    def bound(op, x):
        if isinstance(x, str):
            return f"{op} {x}"
        text = f"{x:g}"   # 1e+06 -> 1e6, 1e-07 -> 1e-7
        return f"{op} {text.replace('e+0', 'e').replace('e+', 'e').replace('e-0', 'e-')}"
    lo_s = "" if lo is None else bound(">" if lo_open else ">=", lo)
    hi_s = "" if hi is None else bound("<" if hi_open else "<=", hi)
    return " and ".join(s for s in (lo_s, hi_s) if s)


def _range(path: str, value: Any, lo=None, hi=None, *, lo_open=False, hi_open=False,
           integer=False, auto=False):
    v = _num(path, value, integer=integer, auto=auto)
    lo_bad = lo is not None and (v <= lo if lo_open else v < lo)
    hi_bad = hi is not None and (v >= hi if hi_open else v > hi)
    if lo_bad or hi_bad:
        allowed = _bounds_text(lo, hi, lo_open=lo_open, hi_open=hi_open)
        either = f'"{AUTO}" or ' if auto else ""
        shown = repr(v) if abs(v) < 1e18 else f"{'-' if v < 0 else ''}(beyond 1e18)"
        raise SceneError(f"{path} = {shown}: out of range, must be {either}{allowed}")
    return v


def _choice(path: str, value: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise SceneError(f"{path} = {value!r}: must be one of {', '.join(choices)}")
    return value


def _bool(path: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise SceneError(f"{path} = {value!r}: must be true or false")
    return value


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


def _is_auto(value: Any) -> bool:
    return isinstance(value, str) and value == AUTO


def _point(path: str, value: Any) -> tuple:
    """``[x, y]`` (a list or tuple of two numbers), or ``()`` for "derived"
    (``"auto"``, or the old sentinel ``[]``)."""
    if _is_auto(value):
        return ()
    point = tuple(value) if isinstance(value, list) else value
    if not isinstance(point, tuple) or len(point) not in (0, 2):
        raise SceneError(f'{path} = {value!r}: must be [x, y] or "{AUTO}" for the default')
    return tuple(_num(f"{path}[{i}]", v) for i, v in enumerate(point))


#: how many diggers ``digger.others`` may add to the main one
MAX_OTHER_DIGGERS = 15


def _diggers(path: str, value: Any) -> tuple:
    """``[[x, y, heading], ...]`` (lists or tuples of three numbers: a
    centre in d_s and a heading in degrees from +x within [-360, 360]) as a
    tuple of float triples; ``()`` (``[]``) for none."""
    items = tuple(value) if isinstance(value, (list, tuple)) else None
    if items is None:
        raise SceneError(f"{path} = {value!r}: must be a list of [x, y, heading], [] for none")
    if len(items) > MAX_OTHER_DIGGERS:
        raise SceneError(f"{path}: {len(items)} diggers, out of range, must be at most "
                         f"{MAX_OTHER_DIGGERS}")
    out = []
    for k, item in enumerate(items):
        triple = tuple(item) if isinstance(item, (list, tuple)) else None
        if triple is None or len(triple) != 3:
            raise SceneError(f"{path}[{k}] = {item!r}: must be [x, y, heading] (d_s, d_s, degrees)")
        x, y = (_num(f"{path}[{k}][{i}]", v) for i, v in enumerate(triple[:2]))
        heading = _range(f"{path}[{k}][2]", triple[2], -360.0, 360.0)
        out.append((x, y, heading))
    return tuple(out)


# --------------------------------------------------------------------------
# the field table: one rule per field, read by the validation and by the
# comments of Scene.to_toml
# --------------------------------------------------------------------------

#: :attr:`FieldRule.derived` of a field that cannot be ``"auto"``. A field that
#: can (``grains.count``, ``digger.start``, ``digger.mass``) holds its sentinel
#: (``0``, ``()``, ``0.0``) when derived, in the scene and its ``to_dict()``;
#: ``to_toml()`` writes ``"auto"`` for it, and old files' sentinels still load
_NOT_DERIVED = object()


@dataclass(frozen=True)
class FieldRule:
    """One scene field: what it means and what it may hold.

    ``kind``: ``number`` or ``integer`` (in ``[lo, hi]``, open at an end
    where ``lo_open`` / ``hi_open``; ``hi`` may be a function of the section,
    its earlier fields already checked, with ``hi_text`` the bound in
    words), ``choice`` (one of ``choices``, each glossed in ``means``),
    ``bool``, ``string`` (non-empty), ``point`` (``[x, y]``) or
    ``diggers`` (a list of ``[x, y, heading]``, :func:`_diggers`).
    ``derived``: for a field derived from others when left at a sentinel,
    that sentinel, which ``"auto"`` stands for (``auto_doc`` says how it is
    derived). ``unit``: ``""`` for a pure number. ``note``: what a special
    value means, or how the rest of the scene constrains the field.

    :meth:`check` validates a value (the sections' ``__post_init__``);
    :meth:`comment` is the field's comment in :meth:`Scene.to_toml`, its
    allowed values in the words of :meth:`check`'s errors."""
    doc: str
    kind: str = "number"
    unit: str = ""
    lo: Any = None
    hi: Any = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    means: Mapping[str, str] = field(default_factory=dict)
    derived: Any = _NOT_DERIVED
    auto_doc: str = ""
    hi_text: str | None = None
    note: str = ""

    @property
    def auto(self) -> bool:
        """Whether the field may be ``"auto"`` (derived from others)."""
        return self.derived is not _NOT_DERIVED

    def check(self, path: str, value: Any, section: Any = None) -> Any:
        """The validated (coerced) value, or :class:`SceneError` naming
        ``path`` and the allowed values in one line."""
        if self.auto and _is_auto(value):
            return self.derived
        if self.kind == "choice":
            return _choice(path, value, self.choices)
        if self.kind == "bool":
            return _bool(path, value)
        if self.kind == "string":
            if not isinstance(value, str) or not value:
                raise SceneError(f"{path} = {value!r}: must be a non-empty string")
            return value
        if self.kind == "point":
            return _point(path, value)
        if self.kind == "diggers":
            return _diggers(path, value)
        hi = self.hi(section) if callable(self.hi) else self.hi
        return _range(path, value, self.lo, hi, lo_open=self.lo_open, hi_open=self.hi_open,
                      integer=self.kind == "integer", auto=self.auto)

    def allowed(self) -> str:
        """The allowed values in words."""
        if self.kind == "choice":
            named = [f'"{c}" ({self.means[c]})' if self.means.get(c) else f'"{c}"'
                     for c in self.choices]
            return ", ".join(named[:-1]) + " or " + named[-1] if len(named) > 1 else named[0]
        if self.kind == "bool":
            return "true or false"
        if self.kind == "string":
            return "a non-empty string"
        either = ""
        if self.auto:
            either = f'"{AUTO}" ({self.auto_doc}) or ' if self.auto_doc else f'"{AUTO}" or '
        if self.kind == "point":
            return f"{either}[x, y]"
        if self.kind == "diggers":
            return f"at most {MAX_OTHER_DIGGERS} [x, y, heading], [] for none"
        hi = self.hi_text if callable(self.hi) else self.hi
        return either + ("an integer " if self.kind == "integer" else "") + _bounds_text(
            self.lo, hi, lo_open=self.lo_open, hi_open=self.hi_open)

    def comment(self) -> str:
        """The comment :meth:`Scene.to_toml` writes after the field:
        ``meaning [unit]; allowed values[; note]``."""
        unit = f" [{self.unit}]" if self.unit else ""
        note = f"; {self.note}" if self.note else ""
        return f"{self.doc}{unit}; {self.allowed()}{note}"


#: every field of a scene, ``"section.field"`` (and ``"name"``) -> its rule;
#: each section's entries stand just above its dataclass
FIELD_RULES: dict[str, FieldRule] = {
    "name": FieldRule("the scene's label, kept with its results", kind="string"),
}


def _rules(section: str, **rules: FieldRule) -> None:
    FIELD_RULES.update({f"{section}.{name}": rule for name, rule in rules.items()})


def _validate(obj, section: str) -> None:
    """Check and coerce every field of a section in order, by its rule."""
    for f in fields(obj):
        path = f"{section}.{f.name}"
        rule = FIELD_RULES.get(path)
        if rule is None:   # a new field needs its rule (and so its comment)
            raise TypeError(f"{path}: no rule in jaxdig.scene.FIELD_RULES")
        _set(obj, f.name, rule.check(path, getattr(obj, f.name), obj))


# --------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------

_rules(
    "container",
    length=FieldRule("box side along x, the digging direction", unit="d_s",
                     lo=0, hi=1e5, lo_open=True),
    width=FieldRule("box side along y", unit="d_s", lo=0, hi=1e5, lo_open=True),
    boundary=FieldRule("the box's edges", kind="choice", choices=("walls", "periodic"),
                       means={"walls": "mirror-image walls", "periodic": "in x and y"}),
)


@dataclass(frozen=True)
class Container:
    """The box (docs/model.md §1): ``length`` along x (the digging direction), ``width``
    along y, in d_s. ``boundary`` is ``"walls"`` (mirror-image walls, docs/model.md §3)
    or ``"periodic"`` (periodic in x and y, no walls)."""
    length: float = 30.0
    width: float = 20.556
    boundary: str = "walls"

    def __post_init__(self):
        _validate(self, "container")


_rules(
    "grains",
    size_ratio=FieldRule("large to small grain diameter, d_L / d_s", lo=1.0, hi=10.0),
    small_fraction=FieldRule("share of small grains, by number", lo=0.0, hi=1.0),
    phi=FieldRule("target area fraction phi_2D, the digger's area left out",
                  lo=0.0, hi=PHI_MAX, lo_open=True, hi_open=True),
    count=FieldRule("number of grains, after thinning", kind="integer", lo=0, hi=1_000_000,
                    derived=0, auto_doc="from phi", note=f'0: also "{AUTO}"'),
    thin_fraction=FieldRule("share removed at random from a packing at phi / (1 - this)",
                            lo=0.0, hi=0.9, note="0: no thinning"),
    growth_steps=FieldRule("packing: growth stages, each minimised", kind="integer",
                           lo=1, hi=10_000, note="1: straight to the final sizes"),
    phi_start=FieldRule("packing: area fraction of the first growth stage",
                        lo=0.0, hi=1.0, lo_open=True, hi_open=True,
                        note="capped at the packing's phi"),
    minimizer=FieldRule("packing: the minimiser of each growth stage",
                        kind="choice", choices=("lbfgs", "fire"),
                        means={"lbfgs": "L-BFGS", "fire": "FIRE, unit masses"}),
)


@dataclass(frozen=True)
class Grains:
    """The bidisperse grains (docs/model.md §2).

    ``size_ratio`` d_L/d_s; ``small_fraction`` the share of small grains by
    number; ``phi`` the target area fraction phi_2D with the digger's area
    excluded; ``count`` fixes the number of grains instead (0, written
    ``"auto"``, means: from ``phi``). ``thin_fraction`` > 0 makes the
    packing by removing that share of grains at random from a denser packing
    at ``phi / (1 - thin_fraction)`` (the paper's 0.686 and 0.610 scenes
    come from its 0.762 packing).

    The preparation (docs/model.md §2's "random points, quasi-static growth, energy
    minimisation", whose rate the paper does not give): the diameters grow
    from those at area fraction ``phi_start`` to their targets in
    ``growth_steps`` stages, evenly spaced in phi, the elastic energy
    minimised after each by ``minimizer`` (``jaxdig.packing``). Fewer
    stages is a faster, less quasi-static compression; one stage places
    the grains at their final sizes and minimises once."""
    size_ratio: float = 1.6667
    small_fraction: float = 0.5
    phi: float = 0.762
    count: int = 0
    thin_fraction: float = 0.0
    growth_steps: int = 10
    phi_start: float = 0.3
    minimizer: str = "lbfgs"

    def __post_init__(self):
        _validate(self, "grains")


_rules(
    "digger",
    diameter=FieldRule("digger diameter D_d", unit="d_s", lo=0, hi=1e4, lo_open=True,
                       note="must fit in the box"),
    recess=FieldRule("side s of the square recess at the front", unit="d_s",
                     lo=0.0, hi=lambda dg: dg.diameter / 2, hi_open=True,
                     hi_text="diameter / 2", note="0: no recess"),
    start=FieldRule("digger centre at bump 0", unit="d_s", kind="point", derived=(),
                    auto_doc="0.35 length, width / 2", note="inside the walls"),
    heading=FieldRule("digging direction, from +x", unit="degrees", lo=-360.0, hi=360.0),
    mass=FieldRule("digger mass", unit="m_s", lo=0.0, hi=1e12, derived=0.0,
                   auto_doc="area rule (D_d / d_s)^2", note=f'0: also "{AUTO}"'),
    # (several diggers share the diameter, recess and mass; Scene refuses
    # what they do not run: docs/model.md §5.4)
    others=FieldRule("more diggers (§5.4)", unit="d_s, d_s, deg", kind="diggers"),
)


@dataclass(frozen=True)
class Digger:
    """The digger disk and its recess (docs/model.md §4).

    ``diameter`` D_d; ``recess`` the side s of the square recess at the front
    (0: no recess); ``start`` the centre at bump 0, ``()`` (written
    ``"auto"``) meaning (0.35 L_c, W_c/2); ``heading`` the digging direction
    in degrees from +x; ``mass`` 0 (written ``"auto"``) means the area rule
    m = (D_d/d_s)^2.

    ``others`` (docs/model.md §5.4): more diggers, ``[[x, y, heading],
    ...]``, each with its own centre at bump 0 (d_s) and heading (degrees
    from +x), the same diameter, recess and mass as this one; ``()``
    (written ``[]``, the default) for none, the one-digger scene."""
    diameter: float = 11.667
    recess: float = 2.0
    start: tuple = ()
    heading: float = 0.0
    mass: float = 0.0
    others: tuple = ()

    def __post_init__(self):
        _validate(self, "digger")


#: the wall laws of :class:`Contact` (``jaxdig.physics.terms.wall_law``)
WALL_LAWS = ("mirror", "radius")


_DAMPING = "sqrt(m_s eps) / d_s"

_rules(
    "contact",
    eps=FieldRule("contact stiffness amplitude, SPEC's energy unit", unit="eps",
                  lo=0, hi=1e6, lo_open=True),
    b_n=FieldRule("grain-grain normal damping", unit=_DAMPING, lo=0.0, hi=1e6),
    b_t=FieldRule("grain-grain tangential damping", unit=_DAMPING, lo=0.0, hi=1e6),
    mu=FieldRule("base-plate drag -mu v, on every body", unit=_DAMPING, lo=0.0, hi=1e6,
                 note="0: no drag"),
    digger_damping=FieldRule("the grain-grain damping on grain-digger contacts too",
                             kind="bool"),
    wall_law=FieldRule("the walls' law", kind="choice", choices=WALL_LAWS,
                       means={"mirror": "§3", "radius": "4x stiffer"}),
)


@dataclass(frozen=True)
class Contact:
    """The contact law (docs/model.md §3): stiffness ``eps``, grain-grain normal and
    tangential damping ``b_n``, ``b_t`` (sqrt(m_s eps)/d_s), base-plate drag
    ``mu`` (on every body), and ``digger_damping`` to put the grain-grain
    damping on grain-digger contacts too (off in the reference program).

    ``wall_law``, for the container walls and the recess walls: ``mirror``
    (docs/model.md §3, the default) is the disk against its mirror image, force
    ``eps (d - 2h) / d^2``; ``radius`` (not SPEC) reads the paper's
    ``eps^W = 2 eps`` with ``d_ij`` the disk's own radius against its
    overlap with the wall, a wall four times stiffer, ``4 eps (d - 2h) /
    d^2`` (``jaxdig.physics.terms.wall_law``)."""
    eps: float = 1.0
    b_n: float = 0.2
    b_t: float = 0.2
    mu: float = 5.0
    digger_damping: bool = False
    wall_law: str = "mirror"

    def __post_init__(self):
        _validate(self, "contact")


#: where the bump protocol looks for grains in the recess (:class:`Protocol`)
CAPTURE_CHECKS = ("relaxed", "pushed")
PROTOCOL_KINDS = ("numerical", "automated")


_rules(
    "protocol",
    alpha_x=FieldRule("push along the heading, |N(0, alpha_x sigma)|", lo=0.0, hi=1e3),
    alpha_y=FieldRule("push sideways, N(0, alpha_y sigma)", lo=0.0, hi=1e3),
    sigma=FieldRule("push scale", unit="D_d", lo=0.0, hi=1.0, lo_open=True),
    eject_offset=FieldRule("a captured grain moves back by D_d / 2 + this", unit="d_s",
                           lo=0.0, hi=1e4),
    capture_check=FieldRule("when to look in the recess", kind="choice",
                            choices=CAPTURE_CHECKS,
                            means={"relaxed": "§5, after relaxing",
                                   "pushed": "after each push"}),
    kind=FieldRule("how the digger moves", kind="choice", choices=PROTOCOL_KINDS,
                   means={"numerical": "§5, random pushes",
                          "automated": "§5.3, the lab's digger"}),
    forward=FieldRule("automated: an attempt's forward move along Theta", unit="D_d",
                      lo=0.0, hi=1.0, lo_open=True),
    retreat=FieldRule("automated: the retreat back along Theta", unit="D_d",
                      lo=0.0, hi=1.0, derived=0.0, auto_doc="forward / 2"),
    attempts=FieldRule("automated: attempts at one heading before the next", kind="integer",
                       lo=1, hi=10**7),
    forward_moves=FieldRule("automated: relaxed sub-moves of a forward move",
                            kind="integer", lo=1, hi=1000),
)


@dataclass(frozen=True)
class Protocol:
    """The bump protocol (docs/model.md §5): a push moves the digger by
    |N(0, alpha_x sigma)| along the heading and N(0, alpha_y sigma) sideways,
    with ``sigma`` given as a fraction of D_d; a captured grain is moved back by
    D_d/2 + ``eject_offset`` (d_s).

    ``capture_check``: ``relaxed`` (docs/model.md §5, the default) looks for grains in
    the recess in the relaxed state, and a bump that captures makes no push;
    ``pushed`` (not SPEC: a reading of the paper's text, "during the course
    of quasi-static movement, the digger relocates granular particles whose
    centers fall into its recess area") pushes on every bump and looks right
    after the push, before relaxing, so one bump may push and eject.

    ``kind``: ``numerical`` (docs/model.md §5, the default) or ``automated``
    (§5.3, the paper's laboratory digger, not simulated in the paper): the
    digger faces a heading Theta = theta_1 + theta_2 drawn from
    {-90, -80, ..., 90} + {-30, ..., 30} degrees about ``digger.heading``
    (a Theta beyond +-90 drawn again; seven theta_2 draws per theta_1), and
    makes up to ``attempts`` push attempts there, each a ``forward`` move
    along Theta (D_d; in ``forward_moves`` equal sub-moves, each relaxed)
    and a ``retreat`` back (D_d, ``"auto"``: half the forward), every move
    followed by a relaxation and the capture check; a capture ejects as in
    §5 and starts the heading draws over. ``alpha_x``, ``alpha_y`` and
    ``sigma`` play no part there; the others play none in ``numerical``.
    """
    alpha_x: float = 5.0
    alpha_y: float = 2.0
    sigma: float = 0.005
    eject_offset: float = 3.0
    capture_check: str = "relaxed"
    kind: str = "numerical"
    forward: float = 0.045
    retreat: float = 0.0
    attempts: int = 667
    forward_moves: int = 1

    def __post_init__(self):
        _validate(self, "protocol")
        if self.kind == "automated" and self.capture_check != "relaxed":
            raise SceneError(f"protocol.capture_check = {self.capture_check!r}: the automated "
                             f"protocol looks in the recess after each relaxation, must be "
                             f"'relaxed'")

    @property
    def automated(self) -> bool:
        return self.kind == "automated"

    @property
    def retreat_distance(self) -> float:
        """The retreat in D_d (``retreat``, or half the forward move where
        ``"auto"``)."""
        return self.retreat if self.retreat > 0 else self.forward / 2


RELAX_METHODS = ("verlet", "fire", "hybrid")
VERLET_SCHEMES = ("one-eval", "reference", "exact-drag")
STOP_RULES = ("mean", "authors")


_rules(
    "relax",
    method=FieldRule("the relaxation", kind="choice", choices=RELAX_METHODS,
                     means={"verlet": "damped dynamics", "fire": "FIRE",
                            "hybrid": "damped, then FIRE"}),
    scheme=FieldRule("the damped dynamics' step", kind="choice", choices=VERLET_SCHEMES,
                     means={"reference": "the authors'", "exact-drag": "exact drag"}),
    dt=FieldRule("time step", unit="t0", lo=0.0, hi=10.0, lo_open=True),
    tol_pe=FieldRule("relaxed once the potential energy (stop_rule) is below this", unit="eps",
                     lo=0.0, hi=1.0, lo_open=True),
    tol_ke=FieldRule("and the kinetic energy below this", unit="eps",
                     lo=0.0, hi=1.0, lo_open=True),
    max_steps=FieldRule("step limit of one relaxation", kind="integer", lo=1, hi=10**9),
    switch=FieldRule("hybrid: FIRE once PE and KE per body are below this", unit="eps",
                     lo=0.0, hi=1.0, lo_open=True),
    creep_switch=FieldRule("hybrid: overdamped creep once below this", unit="eps",
                           lo=0.0, hi=1.0, note="0: no creep"),
    creep_dt=FieldRule("hybrid: creep time step", unit="t0", lo=0.0, hi=100.0, lo_open=True),
    creep_stages=FieldRule("hybrid: creep stages, 1 Euler, s > 1 Runge-Kutta-Chebyshev",
                           kind="integer", lo=1, hi=64),
    stop_rule=FieldRule("what tol_pe and tol_ke measure", kind="choice", choices=STOP_RULES,
                        means={"mean": "§5, per body", "authors": "their program's"}),
    coast=FieldRule("the digger's free flights in one exact step", kind="bool",
                    note='needs method = "verlet"'),
)


@dataclass(frozen=True)
class Relax:
    """The relaxation after each bump (docs/model.md §5).

    ``method``: ``verlet`` (damped velocity Verlet, the physical dynamics),
    ``fire`` (FIRE energy minimisation with physical masses; a different path
    to a minimum) or ``hybrid`` (the damped dynamics until mean PE and KE per
    body are both below ``switch``, then FIRE finishes the descent; see
    ``jaxdig.relax.hybrid``). ``scheme``: ``reference`` is the authors'
    two-evaluation step, ``one-eval`` the cheaper one, ``exact-drag`` the
    one-eval step with base drag integrated exactly (stable past the
    explicit schemes' ``mu dt / m ~ 2`` edge; also the hybrid's damped
    phase if asked for; see ``jaxdig.relax``).
    ``dt`` the time step; stop when mean PE and mean KE per body are below
    ``tol_pe`` and ``tol_ke``; ``max_steps`` bounds one relaxation (status
    ``step_limit``). ``creep_switch`` (hybrid only; 0 = off): once mean PE
    and KE per body are below it, the damped phase goes on as overdamped
    creep, the grains following ``mu dx/dt = F`` with steps of ``creep_dt``
    and the digger keeping its inertia (``jaxdig.relax.hybrid``); without
    base drag (``contact.mu = 0``) there is no overdamped limit and the
    phase is left out. ``creep_stages`` (1-64): 1 integrates the creep by
    explicit Euler; s > 1 by the s-stage Runge-Kutta-Chebyshev step, s
    force evaluations covering ~0.97 s^2 creep_dt of time with Euler's
    stability margin at creep_dt (``jaxdig.relax.chebyshev_creep``); the
    step is cut so that no stage advances the digger by more than half its
    drag time m_d / mu, so it pays off for heavy diggers (m_d / mu = 27 on
    the paper scenes).

    Defaults (a deviation from docs/model.md §5's ``verlet`` at dt 0.05,
    §10.2): ``hybrid`` with dt 0.2, the creep from 1e-6 at creep_dt 1.5 in
    3 Chebyshev stages and the FIRE switch at 1e-10, chosen for what their
    accuracy costs and for statistics not distinguishable from dt 0.05's
    (``benchmarks/accuracy_cost.py``, ``statistics_agreement.py``).
    ``method = "verlet"``, ``dt = 0.05`` is docs/model.md §5's relaxation exactly.

    ``stop_rule``: what ``tol_pe`` and ``tol_ke`` are compared with.
    ``mean`` (docs/model.md §5, the default): the mean potential and kinetic energy
    per body, every contact and the digger included. ``authors`` (not
    SPEC; the authors' program): the grain-grain elastic energy summed
    over pairs plus the container- and recess-wall energies divided by the
    grain count, the digger's disk contacts left out; and the grains' mean
    kinetic energy per grain plus the digger's own. The hybrid's switches
    read the same measures.

    ``coast`` (``verlet`` only; off by default): where the digger flies free
    of every contact with the grains at rest, its flight under base drag
    is taken in one step, by its exact solution, instead of thousands of
    steps (``jaxdig.relax.coasting``; at low drag most of a relaxation).
    Without base drag (``contact.mu = 0``) there is no such flight to take."""
    method: str = "hybrid"
    scheme: str = "one-eval"
    dt: float = 0.2
    tol_pe: float = 1e-12
    tol_ke: float = 1e-12
    max_steps: int = 1_000_000
    switch: float = 1e-10
    creep_switch: float = 1e-6
    creep_dt: float = 1.5
    creep_stages: int = 3
    stop_rule: str = "mean"
    coast: bool = False

    def __post_init__(self):
        _validate(self, "relax")
        if self.coast and self.method != "verlet":
            raise SceneError(f"relax.coast = true: takes the damped dynamics' free flights, "
                             f"needs relax.method = \"verlet\", got {self.method!r}")


_rules(
    "vibration",
    amplitude=FieldRule("the recess moves by A sin(2 pi f t) after a push", unit="d_s",
                        lo=0.0, hi=1e4, note="0: off; must be < digger.recess"),
    frequency=FieldRule("its frequency f", unit="1 / t0", lo=0.0, hi=1e3, lo_open=True,
                        note="must be < 1 / (2 relax.dt) when on"),
    duration=FieldRule("for this long in the relaxation", unit="t0", lo=0.0, hi=1e9,
                       note="0: off"),
)


@dataclass(frozen=True)
class Vibration:
    """Localised vibration of the recess (docs/model.md §5.2; off by default).

    While the relaxation after a push runs, for ``t < duration`` (``t`` the
    relaxation's own time, steps x ``relax.dt`` since it began), the recess
    square, its three walls and its carved strip with it, is displaced
    along the heading by ``amplitude sin(2 pi frequency t)``; the disk's
    outer surface stays where it is. From ``t = duration`` on the recess is
    back in place and the relaxation ends as usual, on the relaxed state
    the capture check then looks at; it cannot end before.

    ``amplitude`` A (d_s): 0 (the default) or ``duration`` 0 is no
    vibration, and nothing of it is compiled. It must be below the recess
    side s (``digger.recess``): then the carved radius ``R - s + offset``
    stays positive (s < R) and the recess never slides wholly into nor
    wholly out of the disk. ``frequency`` f (per time unit t0) must be
    below the time step's Nyquist frequency ``1 / (2 relax.dt)`` (at
    ``f dt = 1/2`` every sampled offset is 0); ``1 / (20 dt)`` or less
    resolves the oscillation well. ``duration`` (t0): how long it lasts;
    a relaxation needs at least ``duration / relax.dt`` steps, within
    ``relax.max_steps``. The relaxer must have physical time: ``verlet``,
    or ``hybrid``, which stays in its damped phase while the recess
    vibrates (its creep and FIRE phases have no time of their own);
    ``fire`` is refused. Coasting (``relax.coast``) takes no flight while
    the recess vibrates (``jaxdig.relax.coasting``). In the automated
    protocol (``protocol.kind``, §5.3) the recess vibrates in the
    relaxation after each retreat, as the laboratory digger did."""
    amplitude: float = 0.0
    frequency: float = 0.05
    duration: float = 100.0

    def __post_init__(self):
        _validate(self, "vibration")

    @property
    def on(self) -> bool:
        """Whether the recess vibrates at all (``amplitude`` and ``duration``
        both above 0)."""
        return self.amplitude > 0 and self.duration > 0


_rules(
    "sleep",
    enabled=FieldRule("integrate only the grains that are awake", kind="bool",
                      note="false: every grain, the exact integration"),
    speed=FieldRule("a grain may sleep below this speed", unit="d_s / t0", lo=0.0, hi=1e3),
    force=FieldRule("and below this net force", unit="eps / d_s", lo=0.0, hi=1e3),
    interval=FieldRule("steps between looks for grains that may sleep", kind="integer",
                       lo=1, hi=10**6),
)


@dataclass(frozen=True)
class Sleep:
    """Sleeping grains (docs/model.md §5.5; off by default).

    With ``enabled`` the damped dynamics integrates only the grains that
    are awake: a grain whose speed is below ``speed`` and whose net force
    is below ``force``, and that is not within a few contacts of a grain
    above them nor near the digger, falls asleep with its velocity set to zero and its position held; it
    wakes when an awake grain or the digger comes within its contact range
    plus the neighbour-list skin. ``interval``: the steps between looks for
    grains that may fall asleep (wake-ups do not wait for it). What the
    defaults cost in accuracy against the full integration is measured by
    ``benchmarks/sleeping.py``. Needs ``relax.method =
    "verlet"`` (with or without ``coast``), ``relax.stop_rule = "mean"``,
    ``numerics.neighbor_format = "half-pruned"`` and a still recess.
    Off, nothing of it is compiled and a run is bit for bit the plain
    one."""
    enabled: bool = False
    speed: float = 1e-8
    force: float = 1e-8
    interval: int = 64

    def __post_init__(self):
        _validate(self, "sleep")


TRAVEL_MEASURES = ("heading", "distance")


_rules(
    "stop",
    max_ejections=FieldRule("end at this many grains ejected", kind="integer", lo=1, hi=10**7),
    max_travel=FieldRule("end after this travel from the start", unit="D_d",
                         lo=0.0, hi=1e4, lo_open=True),
    max_bumps=FieldRule("end after this many bumps, bump 0 included", kind="integer",
                        lo=1, hi=10**8),
    travel=FieldRule("how max_travel is measured", kind="choice", choices=TRAVEL_MEASURES,
                     means={"heading": "§5", "distance": "straight line"}),
)


@dataclass(frozen=True)
class Stop:
    """When a realisation ends (docs/model.md §5): at ``max_ejections`` grains ejected,
    after ``max_travel`` (in units of D_d) from the start, or after
    ``max_bumps`` bumps (bump 0, the initial relaxation, included).

    ``travel``: how ``max_travel`` is measured: ``heading`` (docs/model.md §5, the
    default), the displacement along the heading; ``distance`` (not SPEC),
    the straight-line distance from the start. (The results' ``travel`` is
    along the heading either way.)"""
    max_ejections: int = 50
    max_travel: float = 1.0
    max_bumps: int = 100_000
    travel: str = "heading"

    def __post_init__(self):
        _validate(self, "stop")


_rules(
    "numerics",
    dtype=FieldRule("floating-point precision", kind="choice", choices=("float64", "float32")),
    skin=FieldRule("neighbour-list skin, rebuilt after a move of skin / 2", unit="d_s",
                   lo=0.0, hi=100.0, lo_open=True),
    capacity=FieldRule("neighbour-list capacity multiplier", lo=1.0, hi=100.0,
                       note="an overflow grows the list"),
    chunk_steps=FieldRule("integration steps per compiled chunk", kind="integer",
                          lo=1, hi=10**9),
    record_capacity=FieldRule("bumps a lane can record within one chunk", kind="integer",
                              lo=1, hi=10**6),
    neighbor_format=FieldRule("the force loop's neighbour list", kind="choice",
                              choices=("half", "half-pruned", "dense")),
    frames_every=FieldRule("keep the state after every k-th bump and every "
                           "ejection (0: none)", kind="integer", lo=0, hi=10**9),
)


@dataclass(frozen=True)
class Numerics:
    """How the model is computed, not what it is.

    ``dtype``: ``float64`` or ``float32``. ``skin``: neighbour-list skin in
    d_s (a list is rebuilt when a grain has moved skin/2). ``capacity``:
    neighbour-list capacity multiplier (dense list: slots per grain =
    capacity x the mean count within the list radius at the densest disk
    packing, 1.2 giving 10 for the paper scenes, whose packings need 8-10;
    half list: pair slots = capacity x the mean count at the scene's phi x
    N/2, 983 for paper-0.762, whose packings hold ~700 pairs; an overflow
    grows the lists and repeats the chunk). ``chunk_steps``: integration steps per
    compiled chunk between host check-ins; ``record_capacity``: bumps a lane can
    record within one chunk. ``neighbor_format``: ``half-pruned`` (the
    default) runs the force loop over jax-md's half list pruned at each
    rebuild to the pairs within their own contact distance plus the skin
    (jax-md lists every pair out to the large-large one), in fewer slots
    (:class:`jaxdig.physics.neighbors.PrunedNeighbors`); ``half`` over that
    list as built (each grain pair once, in jax-md's ``OrderedSparse``
    list; the pair arithmetic is done once and the force added to both
    grains by scatter-adds); ``dense`` over each pair twice, in per-grain
    slots summed without a scatter (the packing generator's list). Pruned
    and half give the same forces bit for bit and the energy to rounding,
    the pruned list in 1.13-1.26x less engine time on paper-0.762
    (``benchmarks/archive/neighbor_format.py --formats half,half-pruned``); half
    and dense the same forces to rounding.
    ``frames_every``: 0 (the default) keeps no configurations beyond the
    initial and the final one; k > 0 keeps the relaxed grain and digger
    positions after every bump whose index is a multiple of k (bump 0, the
    relaxed packing, included) and after every ejection event, as the
    results' ``frame_*`` variables (:func:`jaxdig.exchange.write_xyz`).
    The frames are written outside the dynamics: a run's numbers are the
    same with or without them.
    Changing any of these recompiles, except ``chunk_steps`` (traced)."""
    dtype: str = "float64"
    skin: float = 0.3
    capacity: float = 1.2
    chunk_steps: int = 20_000
    record_capacity: int = 64
    neighbor_format: str = "half-pruned"
    frames_every: int = 0

    def __post_init__(self):
        _validate(self, "numerics")


SECTIONS: dict[str, type] = {
    "container": Container, "grains": Grains, "digger": Digger, "contact": Contact,
    "protocol": Protocol, "relax": Relax, "vibration": Vibration, "stop": Stop,
    "numerics": Numerics,
}
SECTIONS["sleep"] = Sleep


@dataclass(frozen=True)
class Effects:
    """Which force terms exist in a scene: the static switches the force
    composer reads (docs/model.md §3-4), and whether the recess vibrates
    (§5.2), and whether the digger follows the automated protocol (§5.3:
    its heading then is part of each realisation's state). A term that is
    False is absent from the compiled program."""
    walls: bool
    periodic: bool
    normal_damping: bool
    tangential_damping: bool
    digger_damping: bool
    recess: bool
    drag: bool
    vibration: bool = False
    automated: bool = False
    #: how many diggers (``digger.others``, docs/model.md §5.4): 1 compiles
    #: the one-digger program, more the diggers' arrays and their contacts
    diggers: int = 1
    sleeping: bool = False


@dataclass(frozen=True)
class Scene:
    """One digging experiment: the sections above plus a ``name``.

    Derived quantities (grain count, digger mass and start, heading vector...)
    are properties, so a scene never stores two versions of one fact.
    """
    name: str = "custom"
    container: Container = field(default_factory=Container)
    grains: Grains = field(default_factory=Grains)
    digger: Digger = field(default_factory=Digger)
    contact: Contact = field(default_factory=Contact)
    protocol: Protocol = field(default_factory=Protocol)
    relax: Relax = field(default_factory=Relax)
    stop: Stop = field(default_factory=Stop)
    numerics: Numerics = field(default_factory=Numerics)
    vibration: Vibration = field(default_factory=Vibration)
    sleep: Sleep = field(default_factory=Sleep)

    def __post_init__(self):
        FIELD_RULES["name"].check("name", self.name)
        for sec, cls in SECTIONS.items():
            if not isinstance(getattr(self, sec), cls):
                raise SceneError(f"{sec}: must be a {cls.__name__}, got {type(getattr(self, sec)).__name__}")
        c, dg = self.container, self.digger
        x, y = self.digger_start
        r = dg.diameter / 2
        if c.boundary == "walls":
            if dg.diameter >= min(c.length, c.width):
                raise SceneError(
                    f"digger.diameter = {dg.diameter!r}: the digger does not fit in the container, "
                    f"must be < {min(c.length, c.width):g}")
            if not (r <= x <= c.length - r and r <= y <= c.width - r):
                raise SceneError(
                    f"digger.start = [{x:g}, {y:g}]: the digger must lie inside the container, "
                    f"x in [{r:g}, {c.length - r:g}] and y in [{r:g}, {c.width - r:g}]")
        elif dg.diameter + self.grains.size_ratio >= min(c.length, c.width):
            # minimum-image contacts need the longest contact (digger radius
            # plus a large grain's radius) below half the shorter side
            raise SceneError(
                f"digger.diameter = {dg.diameter!r}: too large for the periodic box, "
                f"must be < {min(c.length, c.width) - self.grains.size_ratio:g}")
        free = self.free_area
        base_phi = self.grains.phi / (1.0 - self.grains.thin_fraction)
        if self.grains.count == 0 and base_phi >= PHI_MAX:
            raise SceneError(
                f"grains.phi = {self.grains.phi!r}: with thin_fraction {self.grains.thin_fraction:g} "
                f"the base packing needs phi {base_phi:.3f}, must be < {PHI_MAX:.4f}")
        n = self.n_grains
        if n < 1:
            raise SceneError(f"grains.phi = {self.grains.phi!r}: gives no grains, must be larger")
        if self.n_base_grains * self.mean_grain_area / free >= PHI_MAX:
            raise SceneError(
                f"grains.count = {self.grains.count!r}: the grains cannot fit, must be "
                f"< {int(PHI_MAX * free / self.mean_grain_area)}")
        self._check_vibration()
        if self.digger.others:
            self._check_diggers()
        self._check_sleep()

    def _check_diggers(self) -> None:
        """Several diggers (docs/model.md §5.4): each inside the walls, no two
        overlapping at bump 0, and only what is defined for several of them
        (the numerical protocol with its capture check on the relaxed state,
        no coasting, the mean stopping rule)."""
        c, d = self.container, self.digger
        r = d.diameter / 2
        starts = self.digger_starts
        for k, (x, y) in enumerate(starts[1:]):
            if c.boundary == "walls" and not (r <= x <= c.length - r and r <= y <= c.width - r):
                raise SceneError(
                    f"digger.others[{k}] = [{x:g}, {y:g}, ...]: the digger must lie inside the "
                    f"container, x in [{r:g}, {c.length - r:g}] and y in [{r:g}, {c.width - r:g}]")
        for i in range(len(starts)):
            for j in range(i + 1, len(starts)):
                dx, dy = starts[i][0] - starts[j][0], starts[i][1] - starts[j][1]
                if self.periodic:
                    dx -= c.length * round(dx / c.length)
                    dy -= c.width * round(dy / c.width)
                if math.hypot(dx, dy) < d.diameter:
                    name = lambda k: "digger.start" if k == 0 else f"digger.others[{k - 1}]"
                    raise SceneError(
                        f"{name(j)}: overlaps {name(i)} at bump 0 (centres "
                        f"{math.hypot(dx, dy):.3g} apart), must be >= digger.diameter "
                        f"({d.diameter:g}) apart")
        refused = (
            (self.protocol.automated, "protocol.kind = \"automated\""),
            (self.protocol.capture_check != "relaxed", f"protocol.capture_check = "
                                                       f"{self.protocol.capture_check!r}"),
            (self.relax.coast, "relax.coast = true"),
            (self.relax.stop_rule != "mean", f"relax.stop_rule = {self.relax.stop_rule!r}"),
        )
        for bad, what in refused:
            if bad:
                raise SceneError(f"digger.others: several diggers run the numerical protocol "
                                 f"with the mean stopping rule and no coasting (docs/model.md "
                                 f"§5.4), not {what}; use digger.others = [] for it")

    def _check_sleep(self) -> None:
        """What sleeping grains need of the other sections (docs/model.md §5.5)."""
        if not self.sleep.enabled:
            return
        needs = (("relax.method", self.relax.method, "verlet"),
                 ("relax.stop_rule", self.relax.stop_rule, "mean"),
                 ("numerics.neighbor_format", self.numerics.neighbor_format, "half-pruned"))
        for path, value, want in needs:
            if value != want:
                raise SceneError(f"sleep.enabled = true: needs {path} = \"{want}\", got {value!r}")
        if self.digger.others or self.protocol.automated:
            raise SceneError("sleep.enabled = true: needs one digger (digger.others = []) and "
                             "the numerical protocol (protocol.kind = \"numerical\")")
        if self.vibration.on:
            raise SceneError(f"sleep.enabled = true: needs a still recess, got vibration.amplitude "
                             f"= {self.vibration.amplitude!r}")

    def _check_vibration(self) -> None:
        """The vibration's bounds that other sections set (docs/model.md §5.2):
        an amplitude below the recess side, a frequency the time step
        resolves, a relaxer with physical time."""
        vib, s = self.vibration, self.digger.recess
        if vib.amplitude > 0 and s == 0:
            raise SceneError(f"vibration.amplitude = {vib.amplitude!r}: out of range, must be 0 "
                             f"without a recess (digger.recess = 0)")
        if vib.amplitude >= s > 0:
            raise SceneError(f"vibration.amplitude = {vib.amplitude!r}: out of range, must be "
                             f">= 0 and < digger.recess ({s:g})")
        if not vib.on:
            return
        nyquist = 0.5 / self.relax.dt
        if vib.frequency >= nyquist:
            raise SceneError(f"vibration.frequency = {vib.frequency!r}: out of range, must be > 0 "
                             f"and < 1 / (2 relax.dt) = {nyquist:g} (relax.dt {self.relax.dt:g} "
                             f"cannot resolve it)")
        if self.relax.method == "fire":
            raise SceneError(f"vibration.amplitude = {vib.amplitude!r}: the recess vibrates in "
                             f"time, needs relax.method = \"verlet\" or \"hybrid\" (FIRE has no "
                             f"physical time), got 'fire'")

    # --- derived quantities -------------------------------------------------
    @property
    def free_area(self) -> float:
        """Container area minus the digger's area (the phi_2D denominator)."""
        return (self.container.length * self.container.width
                - self.n_diggers * math.pi * self.digger.diameter ** 2 / 4)

    @property
    def mean_grain_area(self) -> float:
        g = self.grains
        return math.pi / 4 * (g.small_fraction + (1 - g.small_fraction) * g.size_ratio ** 2)

    @property
    def n_base_grains(self) -> int:
        """Grains in the packing before thinning."""
        g = self.grains
        if g.count:
            return int(round(g.count / (1.0 - g.thin_fraction))) if g.thin_fraction else g.count
        return int(round(g.phi / (1.0 - g.thin_fraction) * self.free_area / self.mean_grain_area))

    @property
    def n_grains(self) -> int:
        """Grains in the simulated packing (after thinning)."""
        g = self.grains
        if g.count:
            return g.count
        if g.thin_fraction == 0.0:
            return self.n_base_grains
        return self.n_base_grains - sum(self.thinning_split())

    def thinning_split(self) -> tuple[int, int]:
        """How many (small, large) grains thinning removes from the base
        packing (docs/model.md §2: the paper removes grains at random).

        With ``grains.count`` set: ``N_base - count`` grains, split in
        proportion. Otherwise the total is ``round(thin_fraction * N_base)``
        or one more or fewer, and the split within 3 of proportional, whichever
        brings phi_2D closest to ``grains.phi`` (ties: nearer the nominal
        count, then nearer proportional). The sizes are fixed, so the nominal
        count alone can miss phi by more than 1e-3 (paper-0.610 removes 51
        grains, not 52).
        """
        g = self.grains
        n_base = self.n_base_grains
        n_small = int(round(g.small_fraction * n_base))
        n_large = n_base - n_small
        nominal = (n_base - g.count) if g.count else int(round(g.thin_fraction * n_base))
        area = lambda ns, nl: math.pi / 4 * (ns + nl * g.size_ratio ** 2) / self.free_area

        def proportional(removed):
            lo, hi = max(0, removed - n_large), min(removed, n_small)
            k = int(round(removed * n_small / n_base)) if n_base else 0
            return min(max(k, lo), hi), lo, hi

        if g.count or g.thin_fraction == 0.0:
            k, _, _ = proportional(nominal)
            return k, nominal - k
        candidates = []
        for removed in (nominal - 1, nominal, nominal + 1):
            if not 0 <= removed < n_base:
                continue
            k0, lo, hi = proportional(removed)
            for k in range(max(lo, k0 - 3), min(hi, k0 + 3) + 1):
                phi = area(n_small - k, n_large - removed + k)
                candidates.append((abs(phi - g.phi), abs(removed - nominal), abs(k - k0), k, removed))
        _, _, _, k, removed = min(candidates)
        return k, removed - k

    @property
    def n_small(self) -> int:
        return int(round(self.grains.small_fraction * self.n_grains))

    @property
    def digger_start(self) -> tuple[float, float]:
        if self.digger.start:
            return tuple(self.digger.start)
        return (0.35 * self.container.length, 0.5 * self.container.width)

    @property
    def n_diggers(self) -> int:
        """How many diggers the scene has: the main one and ``digger.others``."""
        return 1 + len(self.digger.others)

    @property
    def digger_starts(self) -> tuple:
        """Every digger's centre at bump 0, ``((x, y), ...)``: the main
        digger's first."""
        return (tuple(self.digger_start),) + tuple((x, y) for x, y, _ in self.digger.others)

    @property
    def digger_headings(self) -> tuple:
        """Every digger's heading in degrees, the main digger's first."""
        return (self.digger.heading,) + tuple(h for _, _, h in self.digger.others)

    @property
    def heading_vectors(self) -> tuple:
        """Every digger's unit heading, ``((e_x, e_y), ...)``."""
        return tuple((math.cos(math.radians(a)), math.sin(math.radians(a)))
                     for a in self.digger_headings)

    @property
    def digger_mass(self) -> float:
        return self.digger.mass if self.digger.mass > 0 else self.digger.diameter ** 2

    @property
    def heading_vector(self) -> tuple[float, float]:
        a = math.radians(self.digger.heading)
        return (math.cos(a), math.sin(a))

    @property
    def box(self) -> tuple[float, float]:
        return (self.container.length, self.container.width)

    @property
    def periodic(self) -> bool:
        return self.container.boundary == "periodic"

    def effects(self) -> Effects:
        c = self.contact
        return Effects(
            walls=not self.periodic,
            periodic=self.periodic,
            normal_damping=c.b_n > 0,
            tangential_damping=c.b_t > 0,
            digger_damping=c.digger_damping and (c.b_n > 0 or c.b_t > 0),
            recess=self.digger.recess > 0,
            drag=c.mu > 0,
            vibration=self.vibration.on and self.digger.recess > 0,
            automated=self.protocol.automated,
            diggers=self.n_diggers,
            sleeping=self.sleep.enabled,
        )

    @property
    def creep_applies(self) -> bool:
        """Whether the hybrid relaxer has its overdamped creep phase
        (``relax.creep_switch``): only where the grains are overdamped, so
        that the slow tail of a relaxation is the creep ``mu dx/dt = F`` it
        integrates: the base drag at least the critical damping of a small
        grain on one contact of stiffness ``eps / d_s^2``, ``mu >= 2
        sqrt(eps m_s) / d_s`` (2 in the model's units; the paper presets'
        5 qualifies). Below it (the underdamped regime of a low drag) the
        creep's premise ``v = F / mu`` fails and its explicit step, stable
        only below ``~2 mu / k``, would blow up: the hybrid then goes from
        the damped dynamics straight to FIRE."""
        return self.relax.method == "hybrid" and self.relax.creep_switch > 0 and self.overdamped

    @property
    def overdamped(self) -> bool:
        """The base drag is at least the critical damping of a small grain
        on one contact, ``mu >= 2 sqrt(eps m_s) / d_s`` (see
        :attr:`creep_applies`)."""
        return self.contact.mu >= 2.0 * math.sqrt(self.contact.eps)

    def float32_pe_floor(self) -> float:
        """About the lowest mean potential energy per body (eps) a float32
        relaxation of this scene can reach.

        Positions near the far wall are resolved to ``u = FLOAT32_EPS *
        max(L, W)``. Under base drag a body crawls at ``|F| / mu``, so it stops
        moving once a step ``|F| dt / mu`` rounds away: forces below
        ``mu u / (2 dt)`` are never relaxed. The softest contact, a small grain
        on the digger (stiffness ``eps / d_c^2``, ``d_c = (D_d + d_s) / 2``),
        then keeps an overlap ``delta = max(u, mu u d_c^2 / (2 eps dt))`` and
        an energy ``eps/2 (delta/d_c)^2``. FIRE has no drag, so there
        ``delta = u``; the hybrid gets that far only if its damped phase can
        reach ``relax.switch``, otherwise it stalls at the damped floor. On the tiny preset this gives
        1.4e-8, and float32 relaxations measured there stall at mean energies
        of about 1e-8. Kinetic energy has no such floor.
        """
        u = FLOAT32_EPS * max(self.box)
        d_c = 0.5 * (self.digger.diameter + 1.0)
        floor = lambda mu: 0.5 * self.contact.eps * (max(
            u, mu * u * d_c ** 2 / (2.0 * self.contact.eps * self.relax.dt)) / d_c) ** 2
        damped, undamped = floor(self.contact.mu), floor(0.0)
        if self.relax.method == "fire":
            return undamped
        if self.relax.method == "hybrid" and self.relax.switch >= damped:
            return undamped   # the damped phase reaches the switch, FIRE goes on
        return damped

    def precision_problem(self) -> str | None:
        """A one-line message if ``numerics.dtype = "float32"`` cannot reach
        ``relax.tol_pe`` (see :meth:`float32_pe_floor`: relaxations would end on
        their step limit), else None. ``jaxdig run`` refuses such a scene."""
        if self.numerics.dtype != "float32":
            return None
        floor = self.float32_pe_floor()
        if self.relax.tol_pe >= floor:
            return None
        unit = 10.0 ** (math.floor(math.log10(floor)) - 1)
        enough = math.ceil(floor / unit) * unit  # two digits, rounded up
        return (f"relax.tol_pe = {self.relax.tol_pe!r}: float32 (numerics.dtype) cannot relax "
                f"this scene below a mean energy of about {floor:.1e} (dt {self.relax.dt:g}, "
                f"mu {self.contact.mu:g}, box {max(self.box):g} d_s), so relaxations would end "
                f"on their step limit; set relax.tol_pe >= {enough:.2g} or numerics.dtype = "
                f"\"float64\"")

    def stability_problem(self) -> str | None:
        """A one-line message if the damped dynamics' explicit step is past
        the base drag's stability edge, else None: with ``relax.scheme``
        ``one-eval`` or ``reference`` (``verlet``, and the hybrid's damped
        phase) a grain's velocity is multiplied by about ``1 - mu dt / m``
        each step, which grows for ``mu dt / m_s >= 2`` (``m_s = 1``, the
        small grain), and the run ends ``diverged``. A paper preset (dt 0.6,
        made for its mu = 5/30) given SPEC's mu = 5 alone is such a scene.
        ``jaxdig.run`` and ``jaxdig run`` warn (the reliability tests run
        past the edge on purpose, to see the ``diverged`` status)."""
        rx, mu = self.relax, self.contact.mu
        if rx.method == "fire" or rx.scheme == "exact-drag" or mu * rx.dt < 2.0:
            return None
        return (f"relax.dt = {rx.dt:g} with contact.mu = {mu:g}: the explicit damped step is "
                f"unstable for mu dt / m_s >= 2 (here {mu * rx.dt:.3g}, m_s = 1 the small grain's "
                f"mass), so the run will end diverged; take relax.dt < {2.0 / mu:.3g} or "
                f"relax.scheme = \"exact-drag\" (with SPEC's drag on a paper preset: the relax "
                f"fields of jaxdig.SPEC_READING)")

    # --- changing and serialising ------------------------------------------
    def replace(self, changes: Mapping[str, Any] | None = None, /, **kwargs) -> "Scene":
        """A copy with some fields changed, validated again.

        ``scene.replace({"relax.dt": 0.02, "stop.max_bumps": 50})`` or
        ``scene.replace(name="x", relax=Relax(dt=0.02))``.
        """
        if changes is not None and not isinstance(changes, Mapping):
            raise SceneError(f"changes = {changes!r}: must be a mapping of 'section.field' "
                             f"to values, e.g. {{'relax.dt': 0.02}}")
        data = self.to_dict()
        for key, value in {**(changes or {}), **kwargs}.items():
            if not isinstance(key, str):
                raise SceneError(f"{key!r}: a scene field is named by a string 'section.field'")
            if "." in key:
                sec, name = key.split(".", 1)
                if sec not in SECTIONS or name not in _field_names(SECTIONS[sec]):
                    raise SceneError(f"{key}: unknown scene field")
                data[sec][name] = value
            elif key == "name":
                data["name"] = value
            elif key in SECTIONS:
                if isinstance(value, SECTIONS[key]):
                    value = _section_dict(value)
                elif not isinstance(value, Mapping):
                    raise SceneError(f"{key}: must be a table or a {SECTIONS[key].__name__}, "
                                     f"got {type(value).__name__}")
                data[key] = dict(value)
            else:
                raise SceneError(f"{key}: unknown scene field")
        return Scene.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name}
        for sec in SECTIONS:
            out[sec] = _section_dict(getattr(self, sec))
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "scene") -> "Scene":
        if not isinstance(data, Mapping):
            raise SceneError(f"{source}: must be a table of sections")
        unknown = set(data) - set(SECTIONS) - {"name"}
        if unknown:
            raise SceneError(f"{sorted(unknown)[0]}: unknown scene section, allowed: "
                             f"name, {', '.join(SECTIONS)}")
        kwargs: dict[str, Any] = {}
        if "name" in data:
            kwargs["name"] = data["name"]
        for sec, sec_cls in SECTIONS.items():
            if sec not in data:
                continue
            table = data[sec]
            if not isinstance(table, Mapping):
                raise SceneError(f"{sec}: must be a table, got {type(table).__name__}")
            names = _field_names(sec_cls)
            for key in table:
                if key not in names:
                    raise SceneError(f"{sec}.{key}: unknown field, allowed: {', '.join(names)}")
            kwargs[sec] = sec_cls(**dict(table))
        return cls(**kwargs)

    def matches(self, data: Any) -> bool:
        """Whether ``data`` (a :meth:`to_dict` of a saved run: a checkpoint's,
        a results file's) describes this scene. Fields the saved dict lacks
        take their defaults, so a run saved before a field with a default was
        added still matches the scene it was run with."""
        try:
            return Scene.from_dict(data) == self
        except (SceneError, TypeError):
            return False

    def to_toml(self) -> str:
        """The scene as a TOML scene file that explains itself: a header
        (:data:`TOML_HEADER`), then every field with a comment giving its
        meaning, unit and allowed values (from :data:`FIELD_RULES`). A
        derived field left at its sentinel is written ``"auto"``.
        ``Scene.from_toml(scene.to_toml()) == scene`` exactly."""
        def line(key: str, path: str, value: Any) -> tuple[str, str]:
            rule = FIELD_RULES[path]
            if rule.auto and _same(value, rule.derived):
                value = AUTO
            return f"{key} = {_toml_value(value)}", rule.comment()

        blocks = [[line("name", "name", self.name)]]
        for sec in SECTIONS:
            obj = getattr(self, sec)
            blocks.append([(f"[{sec}]", "")] + [
                line(f.name, f"{sec}.{f.name}", getattr(obj, f.name)) for f in fields(obj)])
        out = [TOML_HEADER]
        for block in blocks:
            width = min(_COMMENT_COLUMN, max(len(text) for text, note in block if note))
            out.append("")
            out.extend(f"{text:<{width}}  # {note}" if note else text for text, note in block)
        return "\n".join(out) + "\n"

    @classmethod
    def from_toml(cls, text: str, *, source: str = "scene") -> "Scene":
        """A scene from the text of a TOML scene file (see :func:`load_scene`)."""
        try:
            data = tomllib.loads(text)
        except ValueError as exc:
            raise SceneError(f"{source}: not a valid TOML file ({exc})") from None
        return cls.from_dict(data, source=source)

    def to_json_dict(self) -> dict[str, Any]:
        """The scene as plain JSON-able data (for result attributes)."""
        return self.to_dict()

    def flat(self) -> dict[str, Any]:
        """Flattened ``section.field`` scalars (for netCDF attributes)."""
        out = {"name": self.name}
        for sec in SECTIONS:
            for key, value in _section_dict(getattr(self, sec)).items():
                out[f"{sec}.{key}"] = list(value) if isinstance(value, tuple) else value
        return out


#: the header of :meth:`Scene.to_toml`
TOML_HEADER = f"""\
# A jaxdig scene file: one digging experiment (docs/model.md §1-5; the §
# below are its sections), for `jaxdig run --scene FILE.toml`;
# `jaxdig show-scene NAME|FILE.toml` prints one.
# Any key or table may be left out and then takes its default, SPEC's
# reading of the paper (docs/model.md): mu = 5, the 30 x 20.556 box, the
# hybrid relaxer (§10.2). An empty file is that reading of the paper's 0.762
# scene, named "custom"; the paper presets (`jaxdig show-scene paper-0.762`)
# differ from it in contact.mu, container.width and the relax fields.
# "{AUTO}", like leaving the key out, derives a value: grains.count from phi,
# digger.start and digger.mass from the box and the digger diameter (an old
# file's 0 or [] there means the same).
# Units: lengths in small-grain diameters d_s, masses in small-grain masses m_s,
# energies in eps (the contact stiffness), times in t0 = sqrt(m_s d_s^2 / eps);
# protocol.sigma and stop.max_travel in digger diameters D_d.
# After each value: its meaning [unit]; the values allowed."""

#: where :meth:`Scene.to_toml` aligns its comments (longer lines push theirs on)
_COMMENT_COLUMN = 26


def _same(value: Any, sentinel: Any) -> bool:
    """``value`` is ``sentinel`` (``0``, ``0.0`` or ``()``), not merely equal
    to it as ``False == 0`` is."""
    return type(value) is type(sentinel) and value == sentinel


def _field_names(cls) -> list[str]:
    return [f.name for f in fields(cls)]


def _section_dict(obj) -> dict[str, Any]:
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


_TOML_ESCAPES = {
    **{chr(i): f"\\u{i:04x}" for i in (*range(0x20), 0x7F)},
    "\t": "\\t", "\n": "\\n", "\r": "\\r", '"': '\\"', "\\": "\\\\",
}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + "".join(_TOML_ESCAPES.get(ch, ch) for ch in v) + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def load_scene(path: str | Path) -> Scene:
    """Read a scene from a TOML file; missing sections and keys take defaults,
    and ``"auto"`` (or an old file's ``0`` / ``[]``) stands for a derived value
    (``grains.count``, ``digger.start``, ``digger.mass``)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SceneError(f"{p}: cannot read scene file ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except ValueError as exc:
        raise SceneError(f"{p}: not a valid TOML file ({exc})") from None
    try:
        return Scene.from_toml(text, source=str(p))
    except SceneError as exc:
        message = str(exc)
        raise SceneError(message if message.startswith(f"{p}:") else f"{p}: {message}") from None


# --------------------------------------------------------------------------
# presets
# --------------------------------------------------------------------------

#: What the paper presets change from SPEC's reading (the ``Scene``
#: defaults): the paper's simulations as its authors' program ran them
#: (docs/model.md §10.1). That program works in units of a square box of
#: side 1 and uses the drag as read, so the paper's mu = 5 was 5 d_s / L
#: in ours (5/30 for a box of side 30), and its box is square. At that drag
#: the dynamics is underdamped, so the presets relax by damped Verlet with
#: the digger's free flights taken exactly, at the largest step as accurate
#: as dt 0.05 (§10.2; the measurements are in benchmarks/README.md).
#: ``preset(name).replace(SPEC_READING)`` is the same row at SPEC's reading.
PAPER_PROGRAM: dict[str, Any] = {
    "contact.mu": 5.0 / 30.0, "container.width": 30.0,
    "relax.method": "verlet", "relax.dt": 0.6, "relax.coast": True,
}
#: SPEC's reading of the paper's simulations (the ``Scene`` defaults) for
#: the fields the paper presets change: ``contact.mu`` (SPEC's drag) and
#: ``container.width`` (SPEC's box) are each one field, the relaxer follows
#: the drag (the default hybrid at mu = 5).
SPEC_READING: dict[str, Any] = {
    "contact.mu": 5.0, "container.width": 20.556,
    "relax.method": "hybrid", "relax.dt": 0.2, "relax.coast": False,
}


def _paper(name: str, **changes) -> Scene:
    return Scene(name=name).replace({**PAPER_PROGRAM, **changes})


#: What the automated presets change from the paper presets: the
#: laboratory digger's protocol (docs/model.md §5.3), its stop rule (50
#: grains or a travel of D_d in a straight line, the heading being a draw)
#: and a bump limit for its two relaxed moves per attempt.
AUTOMATED: dict[str, Any] = {
    "protocol.kind": "automated", "stop.travel": "distance", "stop.max_bumps": 2_000_000,
}


def _automated(name: str, **changes) -> Scene:
    return _paper(name, **{**AUTOMATED, **changes})


def _tiny() -> Scene:
    # Larger pushes (sigma 0.02 D_d), a larger step and loose tolerances so a laptop
    # sees ejections within seconds; not a physics scene.
    return Scene(
        name="tiny",
        container=Container(length=16.0, width=12.0),
        grains=Grains(phi=0.65),
        digger=Digger(diameter=6.0, recess=2.0, start=(5.6, 6.0)),
        # eject_offset 1: a captured grain lands in the digger's rear half
        # (at x' = -2 of R = 3), as docs/model.md §5 intends; the paper's 3 d_s would put
        # it behind this small digger, into the grains there
        protocol=Protocol(sigma=0.02, eject_offset=1.0),
        # plain damped Verlet: at tolerance 1e-7 the hybrid's switch (1e-10)
        # is never reached
        relax=Relax(method="verlet", dt=0.1, tol_pe=1e-7, tol_ke=1e-7, max_steps=100_000),
        stop=Stop(max_ejections=5, max_travel=1.0, max_bumps=40),
        numerics=Numerics(chunk_steps=4_000),
    )


def _several(name: str, others, **changes) -> Scene:
    # several diggers (docs/model.md §5.4) at SPEC's reading of the physics,
    # whose default relaxer (the hybrid) needs no coasting
    return Scene(name=name).replace({"digger.others": others, **changes})


PRESETS: dict[str, Any] = {
    "paper-0.762": lambda: _paper("paper-0.762"),
    "paper-0.686": lambda: _paper("paper-0.686", **{"grains.phi": 0.686, "grains.thin_fraction": 0.1}),
    "paper-0.610": lambda: _paper("paper-0.610", **{"grains.phi": 0.610, "grains.thin_fraction": 0.2}),
    "paper-0.762-pbc": lambda: _paper("paper-0.762-pbc", **{"container.boundary": "periodic"}),
    "automated-0.762": lambda: _automated("automated-0.762"),
    "automated-0.686": lambda: _automated("automated-0.686", **{"grains.phi": 0.686,
                                                                "grains.thin_fraction": 0.1}),
    "automated-0.610": lambda: _automated("automated-0.610", **{"grains.phi": 0.610,
                                                                "grains.thin_fraction": 0.2}),
    "two-diggers": lambda: _several(
        "two-diggers", [[10.5, 22.5, 0.0]],
        **{"container.width": 30.0, "digger.start": [10.5, 7.5]}),
    "digger-chain": lambda: _several(
        "digger-chain", [[24.0, 12.5, 0.0], [10.0, 12.5, 0.0]],
        **{"container.length": 55.0, "container.width": 25.0, "digger.start": [38.0, 12.5]}),
    "tiny": _tiny,
}

PRESET_DESCRIPTIONS = {
    "paper-0.762": ("the paper's densest scene as its authors' program ran it: 30 x 30 d_s box "
                    "with walls, phi 0.762, N = 407, mu = 5/30 (SPEC_READING: SPEC's)"),
    "paper-0.686": "thinned by 10 % from a 0.762 packing, walls",
    "paper-0.610": "thinned by 20 % from a 0.762 packing, walls",
    "paper-0.762-pbc": "phi 0.762 with periodic boundaries instead of walls",
    "automated-0.762": ("the paper's automated laboratory digger (headings drawn over +-90 "
                        "degrees, forward 0.045 D_d and back) on the paper-0.762 scene"),
    "automated-0.686": "the automated digger on the paper-0.686 scene",
    "automated-0.610": "the automated digger on the paper-0.610 scene",
    "two-diggers": ("two diggers side by side heading +x, 15 d_s apart, in a 30 x 30 box "
                    "at phi 0.762 (SPEC's physics; docs/model.md §5.4)"),
    "digger-chain": ("three diggers in file heading +x, each into the wake of the one "
                     "ahead, in a 55 x 25 box at phi 0.762 (SPEC's physics; §5.4)"),
    "tiny": "16 x 12 box, digger of 6 d_s, a few dozen grains, loose tolerances (demos, tests)",
}


#: a paper preset's name with this suffix is the same row at SPEC's reading
#: (``preset("paper-0.762+spec")``: :data:`SPEC_READING` applied)
SPEC_SUFFIX = "+spec"


def preset_names() -> list[str]:
    return list(PRESETS)


def is_preset(name: str) -> bool:
    """Whether ``name`` names a preset (a paper preset may carry
    :data:`SPEC_SUFFIX`)."""
    base = name[: -len(SPEC_SUFFIX)] if name.endswith(SPEC_SUFFIX) else name
    return base in PRESETS and (base == name or base.startswith(("paper-", "automated-")))


def preset(name: str) -> Scene:
    """A named scene: ``paper-0.762``, ``paper-0.686``, ``paper-0.610``,
    ``paper-0.762-pbc`` or ``tiny``; a paper preset's name followed by
    ``+spec`` (``paper-0.762+spec``) is the same row at SPEC's reading
    (docs/model.md §10), under the preset's own name."""
    if not isinstance(name, str) or not is_preset(name):
        allowed = ", ".join(PRESETS)
        raise SceneError(f"scene {name!r}: unknown preset, allowed: {allowed} (a paper "
                         f"preset with {SPEC_SUFFIX} for SPEC's reading)")
    if name.endswith(SPEC_SUFFIX):
        return PRESETS[name[: -len(SPEC_SUFFIX)]]().replace(SPEC_READING)
    return PRESETS[name]()
