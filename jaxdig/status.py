"""Status codes carried by every realisation inside compiled loops.

Compiled code never raises: each lane carries one of these codes, and the host
reads them between chunks (STYLE 4). Codes below ``STOPPED`` mean the lane is
still working; the others say why it stopped. Under vmap one lane's failure
never hides or stops the others.
"""

import enum


class Status(enum.IntEnum):
    """Per-realisation state and stop reason."""
    RUNNING = 0
    #: the stop rule fired: ``stop.max_ejections`` grains ejected
    MAX_EJECTIONS = 10
    #: the stop rule fired: the digger travelled ``stop.max_travel`` D_d
    MAX_TRAVEL = 11
    #: the stop rule fired: ``stop.max_bumps`` bumps done
    MAX_BUMPS = 12
    #: a relaxation reached ``relax.max_steps`` without meeting the tolerances
    STEP_LIMIT = 20
    #: a position, velocity or energy became NaN or infinite
    NONFINITE = 21
    #: the kinetic energy grew without bound (time step beyond stability)
    DIVERGED = 22
    #: the neighbour list overflowed; the host re-allocates and repeats
    NEIGHBOR_OVERFLOW = 30

    @property
    def finished_ok(self) -> bool:
        return self in (Status.MAX_EJECTIONS, Status.MAX_TRAVEL, Status.MAX_BUMPS)

    @property
    def failed(self) -> bool:
        return self >= Status.STEP_LIMIT


STOP_REASONS = {s.value: s.name.lower() for s in Status}


class BumpKind(enum.IntEnum):
    """What a recorded bump was (the ``bump_kind`` of the results); the
    engine writes these codes, the results and the analysis read them."""
    #: the digger was pushed (docs/model.md §5 step 3)
    PUSH = 0
    #: grains in the recess were captured and ejected (docs/model.md §5 step 2)
    EJECTION = 1
    #: bump 0: the relaxation of the packing as made
    INITIAL = 2
    #: padding: a bump the realisation did not reach
    PAD = -1
    #: several diggers (docs/model.md §5.4): a digger that has stopped made
    #: no move (it is still a body the others and the grains push)
    HELD = 3


BUMP_KIND_NAMES = {BumpKind.PUSH: "push", BumpKind.EJECTION: "ejection",
                   BumpKind.INITIAL: "initial_relaxation"}
#: the names of a several-digger scene's bump kinds (docs/model.md §5.4)
DIGGER_BUMP_KIND_NAMES = {**BUMP_KIND_NAMES, BumpKind.HELD: "held"}


class MovePhase(enum.IntEnum):
    """Which move of the automated protocol (docs/model.md §5.3) a bump made
    (the ``bump_phase`` of the results)."""
    #: no move: bump 0, or an ejection
    NONE = 0
    #: a forward move (or sub-move) along Theta
    FORWARD = 1
    #: the retreat back along Theta
    RETREAT = 2
    #: padding: a bump the realisation did not reach
    PAD = -1


MOVE_PHASE_NAMES = {MovePhase.NONE: "none", MovePhase.FORWARD: "forward",
                    MovePhase.RETREAT: "retreat"}
