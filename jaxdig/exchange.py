"""Files other tools read: the authors' initial-condition format and
extended XYZ (NumPy and xarray only; no JAX until a packing is built).

**The authors' initial conditions.** The public program of the paper's
authors (``ver4.f`` in the Granular-Digger-Model repository of its first
author) reads its starting state from a plain-text file:

    a comment line
    n_small n_large n_diggers phi
    x y vx vy radius          (one line per grain, small grains first)
    x y vx vy radius          (one line per digger)

with coordinates relative to the container's centre, in the unit of the
radii. Their program works in box units (a square box of side 1, walls at
+-1/2); :func:`write_ic` writes that unit by default (``unit="box"``: every
length divided by the container's length) or ours (``unit="d_s"``).
:func:`read_ic` takes either: it reads the unit off the small grains'
radius, which is half of ``d_s`` by definition. Velocities are written as
the state has them (zero for a packing) and read back but not used: a
jaxdig realisation starts from rest. Velocities need no rescaling between
the two units: the authors' program scales its time step with the length
unit (``dt = dt_sigma1 * 2 * radius1``), so a velocity is the same number
in both.

**Extended XYZ** (OVITO, ASE): one frame per kept configuration of a
realisation (:func:`configurations`), ``x y 0`` per body, with the
container as the lattice, the bump, its kind and the pushes so far in the
frame's header, and per body a ``diameter`` and an ``ejected`` flag (1 once
the grain has been captured and ejected at least once, the authors'
``eject_label``). Species are chemical symbols because ASE needs them: ``S``
small grains, ``La`` large grains, ``X`` (ASE's dummy atom) the digger.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import xarray as xr

from jaxdig.errors import ArgumentError, JaxdigError
from jaxdig.scene import Scene
from jaxdig.status import BumpKind

__all__ = ["Configuration", "configurations", "configuration", "write_ic", "read_ic",
           "write_xyz", "IC_UNITS", "XYZ_SPECIES"]

#: the length units :func:`write_ic` writes
IC_UNITS = ("box", "d_s")

#: extended-XYZ species of the small grains, the large grains and the digger
XYZ_SPECIES = ("S", "La", "X")


class Configuration(NamedTuple):
    """One state of a realisation, lab frame, d_s units.

    Attributes:
      bump: the bump after whose relaxation the state is (-1: the packing as
        generated, before bump 0).
      kind: the bump's kind (:class:`jaxdig.status.BumpKind` name).
      n_push: pushes so far (with several diggers, docs/model.md §5.4: of
        all of them; ``kind`` then names each digger's, joined by commas).
      positions: grain centres [N, 2].
      digger_position: the digger centre [2] (unwrapped); several diggers'
        centres [K, 2].
      ejected: [N] True for the grains captured and ejected so far.
    """
    bump: int
    kind: str
    n_push: int
    positions: np.ndarray
    digger_position: np.ndarray
    ejected: np.ndarray


def _realisation(ds: xr.Dataset, realisation: int) -> xr.Dataset:
    have = [int(r) for r in ds.realisation.values]
    if realisation not in have:
        raise ArgumentError(f"realisation = {realisation}: not in the results "
                            f"(they hold {_ranges(have)})")
    return ds.sel(realisation=realisation)


def _ranges(values: list[int]) -> str:
    if not values:
        return "none"
    if values == list(range(values[0], values[-1] + 1)):
        return f"{values[0]} to {values[-1]}" if len(values) > 1 else str(values[0])
    return ", ".join(map(str, values))


def _ejected_by(one: xr.Dataset, bump: int, n_grains: int) -> np.ndarray:
    """The grains captured at bumps 0..bump of a realisation."""
    kinds = one.bump_kind.values[: bump + 1]
    ids = one.ejected_grains.values[: bump + 1][kinds == BumpKind.EJECTION]
    out = np.zeros(n_grains, bool)
    ids = ids[ids >= 0]
    out[ids] = True
    return out


def _kind_name(code) -> str:
    """A bump kind's name; several diggers' kinds (docs/model.md §5.4), one
    per digger, joined by commas."""
    if np.ndim(code):
        return ",".join(BumpKind(int(c)).name.lower() for c in np.ravel(code))
    return BumpKind(int(code)).name.lower()


def configurations(ds: xr.Dataset, realisation: int = 0, every: int | None = None
                   ) -> list[Configuration]:
    """The states of one realisation that the results hold, in bump order.

    With kept frames (a scene with ``numerics.frames_every = k``): the
    relaxed state after every bump that is a multiple of ``every`` (default
    ``k``; it must be a multiple of ``k``) and after every ejection event,
    then the final state if it is not among them. Without frames: the
    packing as generated (bump -1) and the final state.

    Raises:
      ArgumentError: ``realisation`` is not in the results, or ``every`` is
        not a positive multiple of the kept frames' spacing.
    """
    one = _realisation(ds, int(realisation))
    n_grains = ds.sizes["grain"]
    n_bumps = int(one.n_bumps)
    last = n_bumps - 1
    out: list[Configuration] = []
    kinds = one.bump_kind.values
    pushes = one.n_push.values
    if "frame_bump" in ds:
        k = results_frames_every(ds)
        every = k if every is None else int(every)
        if every < 1 or every % k:
            raise ArgumentError(f"every = {every}: must be a positive multiple of the kept "
                                f"frames' spacing numerics.frames_every = {k}")
        for f, b in enumerate(one.frame_bump.values):
            b = int(b)
            if b < 0:
                continue
            if b % every and not np.any(kinds[b] == BumpKind.EJECTION):
                continue
            out.append(Configuration(b, _kind_name(kinds[b]), int(np.sum(pushes[b])),
                                     one.frame_positions.values[f],
                                     one.frame_digger_position.values[f],
                                     _ejected_by(one, b, n_grains)))
    else:
        if every is not None:
            raise ArgumentError(f"every = {every}: these results kept no frames (run the "
                                f"scene with numerics.frames_every = k to keep every k-th "
                                f"bump); only the initial and the final state can be written")
        out.append(Configuration(-1, "packing", 0, one.initial_positions.values,
                                 one.initial_digger_position.values, np.zeros(n_grains, bool)))
    # (a realisation still running, in the results so far of `jaxdig peek`:
    # its final positions are those of a bump still relaxing, so not a state)
    if last >= 0 and (not out or out[-1].bump != last) and not _running(one):
        out.append(Configuration(last, _kind_name(kinds[last]), int(np.sum(pushes[last])),
                                 one.final_positions.values, one.final_digger_position.values,
                                 _ejected_by(one, last, n_grains)))
    return out


def _running(one: xr.Dataset) -> bool:
    from jaxdig.status import Status

    return int(one.status) == Status.RUNNING


def results_frames_every(ds: xr.Dataset) -> int:
    """The ``numerics.frames_every`` of the scene a results dataset ran (0: none)."""
    from jaxdig import results

    return results.scene_of(ds).numerics.frames_every


def configuration(ds: xr.Dataset, realisation: int = 0, bump: int | str = "final"
                  ) -> Configuration:
    """One state of a realisation: ``"initial"`` (the packing as generated),
    ``"final"``, or the bump of a kept frame (or the last bump).

    Raises:
      ArgumentError: the realisation is not in the results, or the results
        hold no state after that bump (the bumps they hold are named).
    """
    states = configurations(ds, realisation) if "frame_bump" in ds else None
    one = _realisation(ds, int(realisation))
    n_grains = ds.sizes["grain"]
    if bump == "initial":
        return Configuration(-1, "packing", 0, one.initial_positions.values,
                             one.initial_digger_position.values, np.zeros(n_grains, bool))
    last = int(one.n_bumps) - 1
    if bump == "final":
        if _running(one):
            raise ArgumentError(f"realisation = {realisation}: still running in these results "
                                f"(jaxdig peek), so it has no final state yet; choose a kept "
                                f"frame's bump or 'initial'")
        bump = last
    try:
        bump = int(bump)
    except (TypeError, ValueError):
        raise ArgumentError(f"bump = {bump!r}: must be 'initial', 'final' or a bump "
                            f"index") from None
    if bump == last and not _running(one):
        return Configuration(last, _kind_name(one.bump_kind.values[last]),
                             int(one.n_push.values[last]), one.final_positions.values,
                             one.final_digger_position.values, _ejected_by(one, last, n_grains))
    for c in states or ():
        if c.bump == bump:
            return c
    held = ", ".join(str(c.bump) for c in states or ()) or f"none but the last, {last}"
    raise ArgumentError(f"bump = {bump}: the results hold no state after it (kept frames: "
                        f"{held}; run with numerics.frames_every to keep more)")


# --------------------------------------------------------------------------
# the authors' initial-condition format
# --------------------------------------------------------------------------

def _centre(scene: Scene) -> np.ndarray:
    return np.array([scene.container.length / 2.0, scene.container.width / 2.0])


def write_ic(path: str | os.PathLike, positions, diameters, digger_position, scene: Scene, *,
             velocities=None, digger_velocity=None, phi: float | None = None,
             unit: str = "box", comment: str = "") -> Path:
    """Write one state in the authors' initial-condition format (module
    docstring), atomically.

    Args:
      positions, diameters, digger_position: the state in d_s, lab frame
        ([N, 2], [N], [2]), small grains first (a state whose grains are not
        in that order is refused: reordering would renumber them).
      scene: its scene (the container's centre, the digger's diameter).
      velocities, digger_velocity: [N, 2] and [2] (default zero).
      phi: the area fraction written in the header (default: the scene's).
      unit: ``"box"`` (lengths / container length: the authors' program's
        unit, a box of side 1) or ``"d_s"``.
      comment: text for the comment line.
    """
    from jaxdig._checkpoint_io import atomic_write

    if unit not in IC_UNITS:
        raise ArgumentError(f"unit = {unit!r}: must be one of {', '.join(IC_UNITS)}")
    pos = np.asarray(positions, np.float64)
    diam = np.asarray(diameters, np.float64)
    n = diam.shape[0]
    if pos.shape != (n, 2):
        raise ArgumentError(f"positions: shape {pos.shape}, must be [{n}, 2] as diameters")
    small = np.abs(diam - 1.0) <= 1e-9   # (d_s, the unit, is the small grains' diameter)
    n_small = int(small.sum())
    if not np.all(small[:n_small]):
        raise ArgumentError("diameters: the small grains must come first (the format's order)")
    vel = np.zeros_like(pos) if velocities is None else np.asarray(velocities, np.float64)
    dvel = np.zeros(2) if digger_velocity is None else np.asarray(digger_velocity, np.float64)
    scale = 1.0 / scene.container.length if unit == "box" else 1.0
    centre = _centre(scene)
    rel = (pos - centre) * scale
    drel = (np.asarray(digger_position, np.float64) - centre) * scale
    phi = scene.grains.phi if phi is None else float(phi)
    head = comment or (f"jaxdig scene {scene.name}: container {scene.container.length:g} x "
                       f"{scene.container.width:g} d_s, {scene.container.boundary}; lengths in "
                       f"{'container lengths' if unit == 'box' else 'd_s'}, centred")
    lines = ["# " + head.replace("\n", " "), f"{n_small} {n - n_small} 1 {phi:.16e}"]
    row = "{:.16e} {:.16e} {:.16e} {:.16e} {:.16e}"  # 17 digits: float64 read back exactly
    for (x, y), (vx, vy), d in zip(rel, vel, diam):
        lines.append(row.format(x, y, vx, vy, d / 2 * scale))
    lines.append(row.format(drel[0], drel[1], dvel[0], dvel[1],
                            scene.digger.diameter / 2 * scale))
    text = "\n".join(lines) + "\n"

    def write(tmp):
        Path(tmp).write_text(text)

    return atomic_write(Path(path), "initial conditions", write)


class InitialCondition(NamedTuple):
    """What an initial-condition file holds, in d_s, lab frame."""
    positions: np.ndarray
    diameters: np.ndarray
    velocities: np.ndarray
    digger_position: np.ndarray
    digger_velocity: np.ndarray
    digger_diameter: float
    phi: float
    scale: float


def parse_ic(path: str | os.PathLike, scene: Scene) -> InitialCondition:
    """Read an initial-condition file into d_s and ``scene``'s lab frame.

    The unit is read off the small grains: their radius is d_s / 2.

    Raises:
      JaxdigError: the file is missing or malformed (one line naming the
        file and the line), or holds other than one digger.
    """
    path = Path(path)
    if not path.is_file():
        raise JaxdigError(f"{path}: no such initial-condition file")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise JaxdigError(f"{path}: not a text file (an initial-condition file is plain "
                          f"text)") from None
    if len(lines) < 2:
        raise JaxdigError(f"{path}: too short for an initial-condition file (a comment line, "
                          f"then 'n_small n_large n_diggers phi')")
    head = lines[1].split()
    try:
        n_small, n_large, n_dig = (int(v) for v in head[:3])
        phi = float(head[3].replace("D", "E").replace("d", "e"))
    except (ValueError, IndexError):
        raise JaxdigError(f"{path}:2: expected 'n_small n_large n_diggers phi', got "
                          f"{lines[1].strip()!r}") from None
    if n_small < 0 or n_large < 0 or n_small + n_large < 1:
        raise JaxdigError(f"{path}:2: n_small = {n_small}, n_large = {n_large}: need at least "
                          f"one grain")
    if n_dig != 1:
        raise JaxdigError(f"{path}:2: n_diggers = {n_dig}: jaxdig has exactly one digger")
    n = n_small + n_large
    body = lines[2: 2 + n + 1]
    if len(body) < n + 1:
        raise JaxdigError(f"{path}: {len(body)} body lines, the header announces {n} grains "
                          f"and 1 digger")
    rows = np.empty((n + 1, 5))
    for k, text in enumerate(body):
        try:
            values = [float(v.replace("D", "E").replace("d", "e")) for v in text.split()]
        except ValueError:
            values = []
        if len(values) != 5 or not np.all(np.isfinite(values)):
            raise JaxdigError(f"{path}:{k + 3}: expected five numbers 'x y vx vy radius', got "
                              f"{text.strip()!r}")
        rows[k] = values
    radius = rows[:n, 4]
    if np.any(radius <= 0) or rows[n, 4] <= 0:
        raise JaxdigError(f"{path}: radii must be positive")
    for part, r in (("small", radius[:n_small]), ("large", radius[n_small:])):
        if r.size and np.ptp(r) > 1e-9 * r[0]:
            raise JaxdigError(f"{path}: the {part} grains have different radii")
    # the unit: the small grains' radius is d_s / 2 (with none, the large ones')
    scale = 0.5 / radius[0] if n_small else 0.5 * scene.grains.size_ratio / radius[0]
    diam = 2 * radius * scale
    if n_small and n_large:
        ratio = diam[n_small] / diam[0]
        if abs(ratio - scene.grains.size_ratio) > 1e-3:
            raise JaxdigError(f"{path}: large/small radius ratio {ratio:.6g}, the scene's "
                              f"grains.size_ratio is {scene.grains.size_ratio:g}")
    centre = _centre(scene)
    pos = rows[:n, :2] * scale + centre
    box = np.array([scene.container.length, scene.container.width])
    outside = np.nonzero(np.any((pos < -1e-9) | (pos > box + 1e-9), axis=1))[0]
    if outside.size:
        raise JaxdigError(f"{path}:{outside[0] + 3}: grain {outside[0]} lies outside the scene's "
                          f"{box[0]:g} x {box[1]:g} container once centred and scaled (another "
                          f"container, or lengths in another unit than the radii's?)")
    return InitialCondition(
        positions=pos, diameters=diam, velocities=rows[:n, 2:4],
        digger_position=rows[n, :2] * scale + centre, digger_velocity=rows[n, 2:4],
        digger_diameter=2 * rows[n, 4] * scale, phi=phi, scale=scale)


def read_ic(paths, scene: Scene, *, indices=None):
    """Initial-condition files as :class:`jaxdig.Packings` that
    :func:`jaxdig.run` accepts (``packings=``), one realisation per file.

    Args:
      paths: a file or a list of files.
      scene: the scene they are for: its grain count, size ratio and digger
        diameter must be the files'.
      indices: the realisation indices (default 0, 1, ...).

    Raises:
      JaxdigError: a file is malformed or does not fit the scene (one line
        naming the file and the mismatch).
    """
    from jaxdig.packing import Packings

    paths = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    if not paths:
        raise ArgumentError("paths: no initial-condition files given")
    states = [parse_ic(p, scene) for p in paths]
    for p, s in zip(paths, states):
        if s.diameters.shape[0] != scene.n_grains:
            raise JaxdigError(f"{p}: {s.diameters.shape[0]} grains, the scene "
                              f"{scene.name!r} has {scene.n_grains} (grains.count)")
        if abs(s.digger_diameter - scene.digger.diameter) > 1e-6 * scene.digger.diameter:
            raise JaxdigError(f"{p}: digger diameter {s.digger_diameter:.6g} d_s, the scene's "
                              f"digger.diameter is {scene.digger.diameter:g}")
    return Packings.from_arrays(np.stack([s.positions for s in states]),
                                np.stack([s.diameters for s in states]),
                                np.stack([s.digger_position for s in states]), scene,
                                indices=indices)


# --------------------------------------------------------------------------
# extended XYZ
# --------------------------------------------------------------------------

def write_xyz(ds: xr.Dataset, path: str | os.PathLike, *, realisation: int = 0,
              every: int | None = None) -> Path:
    """Write a realisation's states (:func:`configurations`) as extended
    XYZ, one frame per state, atomically; returns the path.

    In a periodic scene the grains are written wrapped into the box and the
    digger too (its unwrapped position is in the header as
    ``digger_unwrapped``); ``pbc="T T F"``. With several diggers (docs/model.md
    §5.4) every digger is an ``X`` line after the grains, in digger order
    (``digger_unwrapped`` lists them all), and ``kind`` each digger's bump
    kind, joined by commas.
    """
    from jaxdig import results
    from jaxdig._checkpoint_io import atomic_write

    scene = results.scene_of(ds)
    states = configurations(ds, realisation, every)
    diam = ds.diameters.sel(realisation=realisation).values
    small = diam <= diam.min() * (1 + 1e-9)
    species = np.where(small, XYZ_SPECIES[0], XYZ_SPECIES[1])
    L, W = scene.container.length, scene.container.width
    periodic = scene.container.boundary == "periodic"
    pbc = '"T T F"' if periodic else '"F F F"'
    props = "species:S:1:pos:R:3:diameter:R:1:ejected:I:1"
    out = []
    for c in states:
        # one digger [2], or several [K, 2] (docs/model.md §5.4): one X line each
        dpos = np.atleast_2d(np.asarray(c.digger_position, np.float64))
        shown = np.mod(dpos, [L, W]) if periodic else dpos
        unwrapped = " ".join(f"{x:.10f} {y:.10f}" for x, y in dpos)
        extra = f' digger_unwrapped="{unwrapped}"' if periodic else ""
        out.append(str(len(diam) + len(dpos)))
        out.append(f'Lattice="{L:.10g} 0.0 0.0 0.0 {W:.10g} 0.0 0.0 0.0 1.0" '
                   f'Properties={props} pbc={pbc} realisation={int(realisation)} '
                   f'bump={c.bump} kind={c.kind} n_push={c.n_push} '
                   f'scene={scene.name.replace(" ", "_") or "unnamed"}{extra}')
        grains = np.mod(c.positions, [L, W]) if periodic else c.positions
        for s, (x, y), d, e in zip(species, grains, diam, c.ejected):
            out.append(f"{s} {x:.10f} {y:.10f} 0.0 {d:.6f} {int(e)}")
        for x, y in shown:
            out.append(f"{XYZ_SPECIES[2]} {x:.10f} {y:.10f} 0.0 {scene.digger.diameter:.6f} 0")
    text = "\n".join(out) + "\n"

    def write(tmp):
        Path(tmp).write_text(text)

    return atomic_write(Path(path), "extended XYZ", write)
