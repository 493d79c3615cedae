"""Progress and interruption: the progress bar, the run-time estimate, and
the signals that stop a run cleanly (host side, NumPy only).

The bar shows each realisation's way to its stop rule, whichever limit
binds: the largest of its fractions of ``stop.max_ejections``,
``stop.max_bumps`` and ``stop.max_travel`` (1 once it has stopped), summed
over the realisations, so it ends at 100 % whatever ends the run.

Ctrl-C (SIGINT), SIGTERM and SIGHUP (what batch schedulers and closed
terminals send) are taken between chunks (:class:`StopSignals`): the chunk
in flight finishes, the run saves its checkpoint and raises
:class:`Interrupted` (a ``KeyboardInterrupt``), which the command line
turns into the resume command.
"""

from __future__ import annotations

import signal
import sys
import threading
from typing import NamedTuple

import numpy as np

from jaxdig.scene import Scene
from jaxdig.status import Status

#: docs/model.md §7 (Table I) pushes plus ejections per realisation of the paper
#: scenes, the expected length of a run to the stop rule
EXPECTED_BUMPS = {"paper-0.762": 15724, "paper-0.762-pbc": 7820, "paper-0.686": 8720,
                  "paper-0.610": 4467}

#: the counts a run reports per realisation while it goes (the
#: :class:`jaxdig._engine.program.Lane` fields, travel and whether it has
#: stopped), and the plain-record variables that hold them once it ends
COUNTS = ("n_eject", "bump", "n_push", "total_steps", "travel", "stopped")
RECORD_COUNTS = ("n_eject_total", "n_bumps", "n_push_total", "total_steps", "travel", "status")


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal (SIGINT, SIGTERM or SIGHUP) after saving
    its checkpoint; ``signum`` says which."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    def __reduce__(self):
        # a worker's Interrupted crosses back to the parent pickled; by its
        # name alone (the default) it could not be rebuilt
        return (Interrupted, (self.signum,))


class StopSignals:
    """While a run goes: SIGINT, SIGTERM and SIGHUP only set ``pending``;
    the host loop stops after the chunk in flight, with its state ready to
    checkpoint. (Python delivers signals between bytecodes of the main
    thread, so a KeyboardInterrupt raised by the default handler can land in
    a finalizer or a gc callback, which JAX runs as arrays are freed, where
    it is printed as "Exception ignored" and lost.) A second signal while
    one is pending interrupts at once. Only signals with their default
    disposition are taken (a SIGINT ignored by a background job, a SIGHUP
    ignored under nohup stay so), and only on the main thread.

    ``immediate``: raise :class:`Interrupted` from the handler itself (a
    parent that only waits for its workers, and so has nothing to finish)."""

    SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")

    def __init__(self, immediate: bool = False):
        self.pending = None
        self.immediate = immediate
        self.saved = {}
        if threading.current_thread() is not threading.main_thread():
            return
        for name in self.SIGNALS:
            sig = getattr(signal, name, None)
            if sig is None:
                continue
            current = signal.getsignal(sig)
            default = signal.default_int_handler if sig == signal.SIGINT else signal.SIG_DFL
            if current is default:
                self.saved[sig] = signal.signal(sig, self._handler)

    def _handler(self, signum, frame):
        if self.immediate or self.pending is not None:
            raise Interrupted(signum)
        self.pending = signum

    def check(self) -> None:
        """Raise :class:`Interrupted` if a signal came."""
        if self.pending is not None:
            raise Interrupted(self.pending)

    def restore(self) -> None:
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)
        self.saved = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.restore()
        return False


class Estimate(NamedTuple):
    """A run-time estimate from one timed chunk."""
    bumps: int                # expected bumps per realisation
    steps_per_bump: float     # measured so far (initial relaxation included)
    us_per_step: float        # per realisation-step, all lanes together
    seconds: float            # expected wall time for the whole ensemble

    def __str__(self):
        h = self.seconds / 3600
        when = f"{h:.1f} h" if h >= 1 else f"{self.seconds / 60:.0f} min"
        return (f"estimate {when} for the ensemble ({self.bumps} bumps per realisation expected x "
                f"{self.steps_per_bump:.0f} steps per bump x {self.us_per_step:.1f} us per "
                f"realisation-step, measured on the first timed chunk)")


def estimate(scene: Scene, steps_before, steps_after, bumps_after, seconds: float,
             lanes: float) -> Estimate:
    """Expected wall time of a whole run from one chunk: bumps per
    realisation (Table I's count for a paper preset, else the stop rule's
    ``max_bumps``) x steps per bump so far x the chunk's wall time per
    realisation-step x realisations (``lanes``: with worker processes,
    realisations per worker). ``steps_*``, ``bumps_after``: the lanes'
    ``total_steps`` and ``bump`` counters."""
    steps = float(np.sum(steps_after) - np.sum(steps_before))
    us = 1e6 * seconds / max(steps, 1.0)
    per_bump = float(np.sum(steps_after)) / max(1.0, float(np.sum(bumps_after)))
    bumps = min(scene.stop.max_bumps, EXPECTED_BUMPS.get(scene.name, scene.stop.max_bumps))
    return Estimate(int(bumps), per_bump, us, bumps * per_bump * us * 1e-6 * lanes)


def lane_travel(scene: Scene, dpos, start) -> np.ndarray:
    """Each lane's travel as the stop rule measures it (``stop.travel``),
    in d_s."""
    moved = np.asarray(dpos, float) - np.asarray(start, float)
    if scene.stop.travel == "distance":
        return np.linalg.norm(moved, axis=-1)
    if scene.n_diggers > 1:
        # several diggers [..., K, 2] (docs/model.md §5.4): each along its own heading
        return np.sum(moved * np.asarray(scene.heading_vectors, float), axis=-1)
    return moved @ np.asarray(scene.heading_vector, float)


def stop_fraction(scene: Scene, n_eject, bumps, travel, stopped) -> np.ndarray:
    """Each realisation's way to its stop rule, in [0, 1]: the largest of
    its fractions of the three limits (the one that will bind), 1 once
    stopped."""
    s = scene.stop
    frac = np.maximum.reduce([np.asarray(n_eject, float) / s.max_ejections,
                              np.asarray(bumps, float) / s.max_bumps,
                              np.asarray(travel, float) / (s.max_travel * scene.digger.diameter)])
    return np.where(np.asarray(stopped, bool), 1.0, np.clip(frac, 0.0, 1.0))


def counts_of_record(record: dict) -> np.ndarray:
    """:data:`COUNTS` of a finished task's plain record, per realisation
    ``[R, len(COUNTS)]``."""
    cols = [np.asarray(record[name], float) for name in RECORD_COUNTS[:-1]]
    # several diggers (docs/model.md §5.4): per-digger totals [R, K] as the
    # lanes' counts (Engine.counts): the least ejections and travel, all pushes
    cols = [c if c.ndim == 1 else (np.sum(c, -1) if name == "n_push_total" else np.min(c, -1))
            for name, c in zip(RECORD_COUNTS, cols)]
    cols.append((np.asarray(record["status"]) != Status.RUNNING).astype(float))
    return np.stack(cols, axis=-1)


def ensemble_bar(scene: Scene, realisations: int):
    """A tqdm bar of the ensemble's way to the stop rule (in realisations,
    shown as a percentage), with the ejections, bumps, pushes and steps so
    far beside it."""
    from tqdm.auto import tqdm
    return tqdm(total=realisations, desc=f"{scene.name} x{realisations}", file=sys.stderr,
                dynamic_ncols=True, mininterval=2.0,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]")


def show_counts(bar, scene: Scene, counts) -> None:
    """Show per-realisation :data:`COUNTS` (``[R, len(COUNTS)]``) on a bar of
    :func:`ensemble_bar`."""
    counts = np.asarray(counts, float).reshape(-1, len(COUNTS))
    n_eject, bumps, pushes, steps, travel, stopped = counts.T
    bar.set_postfix({"ejected": int(np.sum(n_eject)), "bumps": int(np.sum(bumps)),
                     "pushes": int(np.sum(pushes)), "steps": int(np.sum(steps))}, refresh=False)
    bar.update(float(np.sum(stop_fraction(scene, n_eject, bumps, travel, stopped))) - bar.n)
