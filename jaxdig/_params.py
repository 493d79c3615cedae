"""What of a scene is traced and what is static: the one place that says so.

A compiled program (a relaxer, the engine's chunk loop) is keyed on the
scene's *static part* (:func:`static_part`): the fields that decide its
shape (the terms present, the relaxer and its phases, the box, the grains,
the neighbour list). Everything in :class:`Params` is a traced array
(:func:`params_from_scene`), so scenes that differ only there share one
compiled program and changing a tolerance, a coefficient or a limit never
recompiles. :func:`static_part` sets exactly the fields that
:func:`params_from_scene` reads to canonical values, keeping only what
switches a term on or off (a coefficient's zero-ness) or a phase (whether
the drag overdamps the grains, for the hybrid's creep).

This module sits between the scene and the physics: it imports the scene and
JAX only.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from jaxdig import _backend  # x64 and XLA flags before JAX starts
import jax
import jax.numpy as jnp

from jaxdig.scene import Scene


class Vibration(NamedTuple):
    """The recess's vibration (``vibration.*``, docs/model.md §5.2), traced.

    Attributes:
      amplitude: A (d_s).
      omega: 2 pi f, the angular frequency.
      duration: how long it lasts after a push (time units).
      offset: the recess's displacement along the heading at the time the
        forces are evaluated for (d_s): 0 at rest (the scene's values, the
        capture check, the resistance force); the relaxers set it per force
        evaluation from their clock (``jaxdig.relax.state.vibrated``).
    """
    amplitude: jax.Array
    omega: jax.Array
    duration: jax.Array
    offset: jax.Array


class Automated(NamedTuple):
    """The automated protocol's moves (``protocol.*``, docs/model.md §5.3), traced.

    Attributes:
      forward: one sub-move of a forward move along Theta (d_s): the
        forward move over ``moves``.
      retreat: the retreat back along Theta (d_s).
      attempts: push attempts at one heading before the next (int).
      moves: relaxed sub-moves a forward move is made of (int).
    """
    forward: jax.Array
    retreat: jax.Array
    attempts: jax.Array
    moves: jax.Array


class SleepParams(NamedTuple):
    """Sleeping grains' thresholds (``sleep.*``, docs/model.md §5.5), traced.

    Attributes:
      speed, force: a grain may sleep below both (d_s / t0, eps / d_s).
      interval: steps between looks for grains that may sleep (int).
      room: how far the digger may fly (coasting) before it could reach a
        sleeping grain outside the integrated region (d_s): infinite in the
        scene's values; the sleeping relaxer sets it per step
        (``jaxdig.relax.sleeping``).
    """
    speed: jax.Array
    force: jax.Array
    interval: jax.Array
    room: jax.Array


class Params(NamedTuple):
    """Traced model coefficients: changing one never recompiles.

    Attributes:
      eps: contact stiffness amplitude (energy).
      b_n, b_t: grain-grain normal and tangential damping, sqrt(m_s eps)/d_s.
      mu: base-plate drag coefficient (force per velocity), on every body.
      radius: digger radius R = D_d/2.
      recess: recess side s.
      heading: unit heading vector e [2]; with several diggers
        (``digger.others``, docs/model.md §5.4) one per digger [K, 2].
      digger_mass: the digger's mass.
      dt: integration time step.
      tol_pe, tol_ke: relaxation tolerances on mean PE and KE per body.
      switch: the hybrid relaxer hands over from the damped dynamics to FIRE
        once mean PE and KE per body are both below it.
      creep_switch, creep_dt: the hybrid's overdamped creep phase starts
        below ``creep_switch`` and steps by ``creep_dt``.
      push_x, push_y: standard deviations alpha_x sigma and alpha_y sigma of a
        push, along and across the heading (d_s).
      eject_distance: D_d/2 + eject_offset, how far a captured grain moves back.
      max_steps: step limit of one relaxation (int).
      max_ejections, max_bumps: stop rule counts (int); max_travel: stop rule
        travel along the heading (d_s).
      chunk_steps: the engine's step budget per host chunk (int): scenes
        that differ in ``numerics.chunk_steps`` alone share one program.
      vibration: the recess's :class:`Vibration`, or None (no leaves, so
        nothing in the traced program) where the scene has none
        (``Scene.effects().vibration``).
      automated: the automated protocol's :class:`Automated`, or None where
        the scene's protocol is the numerical one. In an automated scene
        ``heading`` is the reference direction Theta = 0; the engine puts
        each realisation's own heading in its place for the physics.
      sleep: sleeping grains' :class:`SleepParams`, or None (no leaves)
        where the scene integrates every grain (``Scene.effects().sleeping``).
    """
    eps: jax.Array
    b_n: jax.Array
    b_t: jax.Array
    mu: jax.Array
    radius: jax.Array
    recess: jax.Array
    heading: jax.Array
    digger_mass: jax.Array
    dt: jax.Array
    tol_pe: jax.Array
    tol_ke: jax.Array
    switch: jax.Array
    creep_switch: jax.Array
    creep_dt: jax.Array
    push_x: jax.Array
    push_y: jax.Array
    eject_distance: jax.Array
    max_steps: jax.Array
    max_ejections: jax.Array
    max_bumps: jax.Array
    max_travel: jax.Array
    chunk_steps: jax.Array
    vibration: Vibration | None = None
    automated: Automated | None = None
    sleep: SleepParams | None = None


def params_from_scene(scene: Scene, dtype=None) -> Params:
    """The traced coefficients of a scene, as arrays of the scene's dtype."""
    dtype = dtype or _backend.real_dtype(scene)
    c, d, pr, rx = scene.contact, scene.digger, scene.protocol, scene.relax
    sigma = pr.sigma * d.diameter
    a = lambda v: jnp.asarray(v, dtype)
    return Params(
        eps=a(c.eps), b_n=a(c.b_n), b_t=a(c.b_t), mu=a(c.mu),
        radius=a(d.diameter / 2), recess=a(d.recess),
        heading=a(scene.heading_vector if not d.others else scene.heading_vectors),
        digger_mass=a(scene.digger_mass), dt=a(rx.dt), tol_pe=a(rx.tol_pe), tol_ke=a(rx.tol_ke),
        switch=a(rx.switch), creep_switch=a(rx.creep_switch), creep_dt=a(rx.creep_dt),
        push_x=a(pr.alpha_x * sigma), push_y=a(pr.alpha_y * sigma),
        eject_distance=a(d.diameter / 2 + pr.eject_offset),
        max_steps=jnp.asarray(rx.max_steps, jnp.int32),
        max_ejections=jnp.asarray(scene.stop.max_ejections, jnp.int32),
        max_bumps=jnp.asarray(scene.stop.max_bumps, jnp.int32),
        max_travel=a(scene.stop.max_travel * d.diameter),
        chunk_steps=jnp.asarray(scene.numerics.chunk_steps, jnp.int32),
        vibration=_vibration(scene, a) if scene.effects().vibration else None,
        automated=_automated(scene, a) if pr.automated else None,
        sleep=_sleep(scene, a) if scene.effects().sleeping else None,
    )


def _automated(scene: Scene, a) -> Automated:
    pr, d = scene.protocol, scene.digger.diameter
    i = lambda v: jnp.asarray(v, jnp.int32)
    return Automated(forward=a(pr.forward * d / pr.forward_moves),
                     retreat=a(pr.retreat_distance * d),
                     attempts=i(pr.attempts), moves=i(pr.forward_moves))


def _sleep(scene: Scene, a) -> SleepParams:
    s = scene.sleep
    return SleepParams(speed=a(s.speed), force=a(s.force),
                       interval=jnp.asarray(s.interval, jnp.int32), room=a(math.inf))


def _vibration(scene: Scene, a) -> Vibration:
    v = scene.vibration
    return Vibration(amplitude=a(v.amplitude), omega=a(2.0 * math.pi * v.frequency),
                     duration=a(v.duration), offset=a(0.0))


def static_part(scene: Scene) -> Scene:
    """``scene`` with every value :func:`params_from_scene` traces set to a
    canonical one: what decides the shape of the compiled program. The
    coefficients whose zero-ness switches a term keep it (1 or 0; the
    vibration, whether it is on at all); the drag also keeps, for the
    hybrid, whether it overdamps the grains (``Scene.creep_applies``: its
    creep phase exists only then)."""
    c = scene.contact
    on = lambda v: 1.0 if v > 0 else 0.0
    mu = 5.0 if scene.creep_applies else on(c.mu)
    shakes = scene.effects().vibration
    return scene.replace({
        "name": "static", "contact.eps": 1.0, "contact.b_n": on(c.b_n), "contact.b_t": on(c.b_t),
        "contact.mu": mu, "protocol.alpha_x": 1.0, "protocol.alpha_y": 1.0,
        "protocol.sigma": 0.01, "protocol.eject_offset": 0.0, "relax.dt": 0.01,
        "relax.tol_pe": 1e-12, "relax.tol_ke": 1e-12, "relax.max_steps": 1, "relax.switch": 1e-8,
        "relax.creep_switch": 1e-8 if scene.creep_applies else 0.0, "relax.creep_dt": 1.0,
        "stop.max_ejections": 1, "stop.max_travel": 1.0, "stop.max_bumps": 1,
        "digger.heading": 0.0, "digger.mass": 1.0, "numerics.chunk_steps": 1,
        "vibration.amplitude": 0.5 * scene.digger.recess if shakes else 0.0,
        "vibration.frequency": 1.0, "vibration.duration": 1.0 if shakes else 0.0,
        "protocol.forward": 0.045, "protocol.retreat": 0.0, "protocol.attempts": 1,
        "protocol.forward_moves": 1,
        # several diggers: their count and starts stay, their headings are traced
        **({"digger.others": [[x, y, 0.0] for x, y, _ in scene.digger.others]}
           if scene.digger.others else {}),
        "sleep.speed": 1.0, "sleep.force": 1.0, "sleep.interval": 1,
    })
