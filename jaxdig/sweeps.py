"""Parameter sweeps handed to Dask: many :func:`jaxdig.run` calls, one per
point of a grid of scene fields, on a ``dask.distributed`` cluster.

jaxdig has no scheduler of its own: each point is one task of a
``distributed`` client, a ``LocalCluster`` of this machine by default (one
single-threaded worker process per core) or any running scheduler, so the
same sweep runs unchanged on a SLURM or Kubernetes Dask deployment. A point
is the run of its realisations in one process (``workers=1``, the ``map``
strategy on a CPU), so its results are, bit for bit, those of ``jaxdig
run --workers 1`` on the point's scene with the same realisations and seed
(and those of a run on worker processes, whose members are the same unless
a realisation had to grow its neighbour list, when they agree to rounding:
:func:`jaxdig._engine.pool.run_groups`). Call :func:`sweep` from a script
under ``if __name__ == "__main__":``: Dask starts its local workers afresh,
and they import the script's main module.

A sweep file (TOML)::

    base = "paper-0.762"            # a preset, or a scene file (relative to this file)
    realisations = 4
    seed = 0
    mode = "product"                # or "zip": the i-th values of every field together

    [vary]                          # fields by their dotted names
    "grains.phi" = [0.70, 0.73, 0.762]
    "digger.recess" = { start = 2.0, stop = 3.0, count = 2 }   # evenly spaced, ends included

    [set]                           # optional: fields fixed for every point
    "stop.max_bumps" = 5000

    [derive]                        # optional: fields computed from each point's scene
    "container.width" = "container.length"
    "contact.mu" = "5 / container.length"

A derived field is an arithmetic expression (numbers, ``+ - * / **``,
parentheses, ``min``, ``max``, ``sqrt``) of the point's numeric scene
fields by their dotted names (a point field such as ``digger.start``: a
list of two, ``["0.4 * container.length", "container.width / 2"]``),
evaluated in the order given on the scene
with the fixed and varied fields applied (and the derived ones before it):
the authors' program reads its drag in units of its box, so a sweep over
the box side ties the drag to it as above. Derived fields are not part of
a point's name, which its varied values make unique.

Results: ``DIR/<point>.nc``, one results file per point (atomic; it holds
its scene and seed), named by its values (``grains.phi=0.7,digger.recess=2.nc``),
and ``DIR/sweep.json``, the sweep itself. Run again, a sweep computes only
the points whose file is missing (resuming a point from its checkpoint
where one was left); a failed point is reported with its values and the
others go on. :func:`load_sweep` reads a directory back as one dataset
with the swept fields as dimensions.
"""

from __future__ import annotations

import ast
import json
import math
import operator
import os
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import xarray as xr

from jaxdig.errors import JaxdigError
from jaxdig.scene import FIELD_RULES, Scene, SceneError, is_preset, load_scene, preset, preset_names

__all__ = ["Sweep", "SweepError", "SweepReport", "load_spec", "sweep", "run_sweep", "load_sweep",
           "sweep_table", "MANIFEST", "MODES"]

#: the file in a sweep's directory that describes the sweep
MANIFEST = "sweep.json"
#: how the varied fields combine
MODES = ("product", "zip")
_KEYS = ("base", "realisations", "seed", "mode", "vary", "set", "derive", "name")


class SweepError(JaxdigError):
    """A sweep file or specification that cannot run (one line naming the entry)."""


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scene, the varied fields and their values
    (in order), how they combine, the realisations per point and the seed.

    Every point's scene is checked when the sweep is made, so a value the
    scene refuses is an error before anything runs.
    """
    base: Scene
    vary: dict[str, tuple]
    mode: str = "product"
    realisations: int = 4
    seed: int = 0
    fixed: dict[str, Any] = field(default_factory=dict)
    name: str = "sweep"
    source: str = "sweep"
    derived: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        src = self.source
        if not isinstance(self.base, Scene):
            raise SweepError(f"{src}: base must be a Scene, got {type(self.base).__name__}")
        if self.mode not in MODES:
            raise SweepError(f"{src}: mode = {self.mode!r}: must be one of {', '.join(MODES)}")
        for key, value in (("realisations", self.realisations), ("seed", self.seed)):
            lo = 1 if key == "realisations" else 0
            if isinstance(value, bool) or not isinstance(value, int) or value < lo:
                raise SweepError(f"{src}: {key} = {value!r}: must be an integer >= {lo}")
        if not self.vary:
            raise SweepError(f"{src}: vary: no field to vary (a table of 'section.field' = "
                             f"[values])")
        for name, values in self.vary.items():
            _check_field(src, "vary", name)
            if not isinstance(values, tuple) or not values:
                raise SweepError(f"{src}: vary.{name}: needs at least one value")
            bad = next((v for v in values if not isinstance(v, (int, float, str, bool))), None)
            if bad is not None:
                raise SweepError(f"{src}: vary.{name}: a value must be a number, a string or a "
                                 f"boolean (a swept coordinate), got {bad!r}; vary such a field "
                                 f"through a scene file per value instead")
            if len({_show(v) for v in values}) != len(values):
                raise SweepError(f"{src}: vary.{name}: repeats a value")
        for name in self.fixed:
            _check_field(src, "set", name)
            if name in self.vary:
                raise SweepError(f"{src}: set.{name}: also varied")
        for name, expr in self.derived.items():
            _check_field(src, "derive", name)
            if name in self.vary or name in self.fixed:
                raise SweepError(f"{src}: derive.{name}: also {'varied' if name in self.vary else 'set'}")
            _expressions(src, name, expr)
        if self.mode == "zip":
            counts = {name: len(v) for name, v in self.vary.items()}
            if len(set(counts.values())) > 1:
                shown = ", ".join(f"{k} {n}" for k, n in counts.items())
                raise SweepError(f"{src}: mode = 'zip' needs as many values of every field "
                                 f"({shown})")
        for point in self.points():
            try:
                self.scene_at(point)
            except SceneError as exc:
                raise SweepError(f"{src}: point {point_name(point)}: {exc}") from None

    def points(self) -> list[dict[str, Any]]:
        """Every point, field -> value, in order (the last field fastest)."""
        names = list(self.vary)
        if self.mode == "zip":
            return [dict(zip(names, vals)) for vals in zip(*self.vary.values())]
        out: list[dict[str, Any]] = [{}]
        for name in names:
            out = [{**p, name: v} for p in out for v in self.vary[name]]
        return out

    def scene_at(self, point: Mapping[str, Any]) -> Scene:
        """The scene of one point: the base with the fixed and the point's
        fields, then the derived ones computed from it in order."""
        changes = {**self.fixed, **point}
        for name, expr in self.derived.items():
            changes[name] = _evaluate(self.source, name, expr, {**self.base.flat(), **changes})
        return self.base.replace(changes, name=f"{self.base.name} {point_name(point)}")

    def to_dict(self) -> dict:
        return {"name": self.name, "base": self.base.to_dict(),
                "vary": {k: list(v) for k, v in self.vary.items()}, "mode": self.mode,
                "realisations": self.realisations, "seed": self.seed, "set": dict(self.fixed),
                "derive": dict(self.derived)}


#: what a derived field's expression may use besides numbers and fields
_OPERATORS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
              ast.Div: operator.truediv, ast.Pow: operator.pow, ast.USub: operator.neg,
              ast.UAdd: operator.pos}
_FUNCTIONS = {"min": min, "max": max, "sqrt": math.sqrt}


def _expression(src: str, name: str, expr: Any) -> ast.expr:
    """The parsed expression of derived field ``name``, checked: arithmetic
    of numbers and scene fields only (one-line :class:`SweepError` else)."""
    where = f"{src}: derive.{name}"
    if not isinstance(expr, str) or not expr.strip():
        raise SweepError(f"{where}: must be an expression in a string, e.g. \"5 / container.length\"")
    try:
        tree = ast.parse(expr.strip(), mode="eval").body
    except SyntaxError:
        raise SweepError(f"{where} = {expr!r}: not an arithmetic expression") from None

    def check(node):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):
            return
        if isinstance(node, ast.BinOp) and type(node.op) in _OPERATORS:
            check(node.left), check(node.right)
            return
        if isinstance(node, ast.UnaryOp) and type(node.op) in _OPERATORS:
            check(node.operand)
            return
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in _FUNCTIONS and node.args and not node.keywords:
            for a in node.args:
                check(a)
            return
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            field_name = f"{node.value.id}.{node.attr}"
            if field_name in FIELD_RULES and FIELD_RULES[field_name].kind in ("number", "integer"):
                return
            raise SweepError(f"{where} = {expr!r}: {field_name} is not a numeric scene field")
        raise SweepError(f"{where} = {expr!r}: only numbers, numeric scene fields, "
                         f"+ - * / **, min, max and sqrt are allowed")

    check(tree)
    return tree


def _expressions(src: str, name: str, expr: Any) -> list[ast.expr]:
    """The parsed expressions of derived field ``name``: one, or ``[x, y]``
    for a point field (``digger.start``)."""
    if FIELD_RULES[name].kind == "point":
        if not isinstance(expr, list) or len(expr) != 2:
            raise SweepError(f"{src}: derive.{name}: a point is derived from two expressions "
                             f"[\"x\", \"y\"], got {expr!r}")
        return [_expression(src, f"{name}[{i}]", e) for i, e in enumerate(expr)]
    if FIELD_RULES[name].kind not in ("number", "integer"):
        raise SweepError(f"{src}: derive.{name}: not a numeric field (set it instead)")
    return [_expression(src, name, expr)]


def _evaluate(src: str, name: str, expr: Any, values: Mapping[str, Any]) -> Any:
    """Derived field ``name``'s value from the fields ``values`` (dotted
    name -> value: the base scene's, with the point's changes)."""

    def value(node):
        if isinstance(node, ast.Constant):
            return float(node.value)   # (float: a huge power overflows, it never hangs)
        if isinstance(node, ast.BinOp):
            return _OPERATORS[type(node.op)](value(node.left), value(node.right))
        if isinstance(node, ast.UnaryOp):
            return _OPERATORS[type(node.op)](value(node.operand))
        if isinstance(node, ast.Call):
            return _FUNCTIONS[node.func.id](*(value(a) for a in node.args))
        return values[f"{node.value.id}.{node.attr}"]

    try:
        result = [float(value(tree)) for tree in _expressions(src, name, expr)]
    except (ArithmeticError, ValueError, TypeError) as exc:
        raise SweepError(f"{src}: derive.{name} = {expr!r}: {exc}") from None
    if FIELD_RULES[name].kind == "point":
        return result
    if FIELD_RULES[name].kind == "integer":
        return int(round(result[0]))
    return result[0]


def _check_field(src: str, table: str, name: str) -> None:
    if name not in FIELD_RULES or name == "name":
        raise SweepError(f"{src}: {table}.{name}: unknown scene field (see jaxdig "
                         f"show-scene for the fields)")


def _show(v) -> str:
    return f"{v:.10g}" if isinstance(v, float) else str(v)


def point_name(point: Mapping[str, Any]) -> str:
    """A point's file stem: its fields and values, ``a.b=1,c.d=2`` (values
    that print alike are refused by :class:`Sweep`, so names are unique)."""
    return ",".join(f"{k}={_show(v)}".replace("/", "_").replace(" ", "_")
                    for k, v in point.items())


def _values(src: str, name: str, spec: Any) -> tuple:
    if isinstance(spec, Mapping):
        extra = set(spec) - {"start", "stop", "count"}
        if extra or not {"start", "stop", "count"} <= set(spec):
            raise SweepError(f"{src}: vary.{name}: a range is {{start, stop, count}}, got "
                             f"{sorted(spec)}")
        count = spec["count"]
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise SweepError(f"{src}: vary.{name}.count = {count!r}: must be an integer >= 1")
        try:
            start, stop = float(spec["start"]), float(spec["stop"])
        except (TypeError, ValueError):
            raise SweepError(f"{src}: vary.{name}: start and stop must be numbers") from None
        if not (math.isfinite(start) and math.isfinite(stop)):
            raise SweepError(f"{src}: vary.{name}: start and stop must be finite")
        return tuple(float(v) for v in np.linspace(start, stop, count))
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{src}: vary.{name}: empty list of values")
        return tuple(spec)
    raise SweepError(f"{src}: vary.{name}: must be a list of values or a range "
                     f"{{start, stop, count}}, got {type(spec).__name__}")


def from_dict(data: Mapping[str, Any], *, source: str = "sweep",
              base_dir: Path | None = None) -> Sweep:
    """A :class:`Sweep` from the tables of a sweep file (module docstring)."""
    if not isinstance(data, Mapping):
        raise SweepError(f"{source}: must be a table")
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise SweepError(f"{source}: {unknown[0]}: unknown entry, allowed: {', '.join(_KEYS)}")
    base = data.get("base")
    if isinstance(base, Mapping):
        scene = Scene.from_dict(base, source=f"{source}: base")
    elif isinstance(base, str):
        if is_preset(base):
            scene = preset(base)
        else:
            path = Path(base)
            if not path.is_absolute() and base_dir is not None:
                path = base_dir / path
            if not path.exists():
                raise SweepError(f"{source}: base = {base!r}: neither a preset "
                                 f"({', '.join(preset_names())}) nor a scene file")
            scene = load_scene(path)
    else:
        raise SweepError(f"{source}: base: a preset name or a scene file is required")
    vary = data.get("vary")
    if not isinstance(vary, Mapping):
        raise SweepError(f"{source}: vary: a table of 'section.field' = [values] is required")
    fixed = data.get("set", {})
    if not isinstance(fixed, Mapping):
        raise SweepError(f"{source}: set: must be a table of 'section.field' = value")
    derived = data.get("derive", {})
    if not isinstance(derived, Mapping):
        raise SweepError(f"{source}: derive: must be a table of 'section.field' = \"expression\"")
    return Sweep(base=scene, vary={k: _values(source, k, v) for k, v in vary.items()},
                 mode=data.get("mode", "product"), realisations=data.get("realisations", 4),
                 seed=data.get("seed", 0), fixed=dict(fixed), derived=dict(derived),
                 name=str(data.get("name", "sweep")), source=source)


def load_spec(path: str | os.PathLike) -> Sweep:
    """Read and validate a sweep file; one-line :class:`SweepError` (or
    :class:`~jaxdig.scene.SceneError` for a bad base scene file) naming it."""
    path = Path(path)
    if not path.is_file():
        raise SweepError(f"{path}: no such sweep file")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: not a TOML sweep file ({exc})") from None
    return from_dict(data, source=str(path), base_dir=path.parent)


# --------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------

@dataclass
class SweepReport:
    """What a sweep did: the points computed now, those found done, those
    that failed (name -> one-line reason), and the wall time; ``resumed``:
    the points computed now that went on from a checkpoint (of an earlier
    sweep, or of a worker lost in this one, whose point Dask ran again)."""
    computed: list[str]
    reused: list[str]
    failed: dict[str, str]
    wall_s: float
    out: Path
    resumed: list[str] = field(default_factory=list)


def _run_point(scene_dict: dict, realisations: int, seed: int, path: str,
               checkpoint_every: float = 30.0) -> tuple[str, float, bool]:
    """One point on a worker: its realisations in one process, to the
    results file ``path`` (resuming from its checkpoint, saved every
    ``checkpoint_every`` seconds of compute), which is written atomically;
    the checkpoint is removed once it is. Returns the point's name, its
    wall time and whether it resumed. A worker lost mid-point leaves the
    checkpoint, and the task Dask runs again goes on from it: a resumed run
    is the uninterrupted one bit for bit."""
    from jaxdig import results
    from jaxdig.api import run

    t0 = time.perf_counter()
    out = Path(path)
    ckpt = out.with_name(out.name + ".ckpt")
    resumed = ckpt.exists()
    ds = run(Scene.from_dict(scene_dict), realisations, seed, workers=1, progress=False,
             checkpoint=ckpt, resume=True, checkpoint_every=checkpoint_every)
    results.save(ds, out)
    ckpt.unlink(missing_ok=True)
    return out.stem, time.perf_counter() - t0, resumed


def _done(path: Path, scene: Scene, realisations: int, seed: int) -> bool:
    """Whether ``path`` holds this point's results; a file of another run
    under the point's name is an error."""
    from jaxdig import results

    if not path.exists():
        return False
    ds = results.load(path)
    same = (scene.matches(json.loads(ds.attrs.get("scene_json", "null")))
            and ds.attrs.get("seed") == seed and ds.sizes.get("realisation") == realisations)
    if not same:
        raise SweepError(f"{path}: results of another scene, seed or number of realisations; "
                         f"remove it or choose another --out")
    return True


def _local_client(workers: int | None):
    from distributed import Client, LocalCluster

    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise


def run_sweep(spec: Sweep, out: str | os.PathLike, *, client=None, scheduler: str | None = None,
              workers: int | None = None, progress: bool = True,
              checkpoint_every: float = 30.0) -> SweepReport:
    """Run every missing point of ``spec`` as one task on a Dask cluster.

    Args:
      spec: the sweep.
      out: its directory (made if missing).
      client: a ``distributed.Client`` to use (left open).
      scheduler: else the address of a running scheduler to connect to;
        neither: a ``LocalCluster`` of ``workers`` single-threaded worker
        processes (default one per core), closed at the end.
      progress: a bar of points done / total with an estimate.
      checkpoint_every: seconds of compute between a point's checkpoints:
        what a lost worker costs at most (its point goes on from there).

    Returns:
      A :class:`SweepReport`; failed points are in it (and on stderr with
      their values), and the others ran.
    """
    t0 = time.perf_counter()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SweepError(f"{out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    from jaxdig._checkpoint_io import atomic_write

    points = spec.points()
    todo, reused = [], []
    for p in points:   # (every file checked before the manifest is written)
        scene = spec.scene_at(p)
        path = out / f"{point_name(p)}.nc"
        if _done(path, scene, spec.realisations, spec.seed):
            reused.append(point_name(p))
        else:
            todo.append((p, scene, path))
    manifest = {"sweep": spec.to_dict(),
                "points": [{"name": point_name(p), "values": p} for p in points]}
    atomic_write(out / MANIFEST, "sweep manifest",
                 lambda tmp: Path(tmp).write_text(json.dumps(manifest, indent=1, default=str)))
    failed: dict[str, str] = {}
    computed: list[str] = []
    resumed: list[str] = []
    if todo:
        own = None
        if client is None:
            if scheduler:
                from distributed import Client

                client = Client(scheduler)
                own = (client, None)
            else:
                client, cluster = _local_client(workers)
                own = (client, cluster)
        try:
            computed, failed, resumed = _submit(client, spec, todo, progress, checkpoint_every)
        finally:
            if own is not None:
                own[0].close()
                if own[1] is not None:
                    own[1].close()
    return SweepReport(computed, reused, failed, time.perf_counter() - t0, out, resumed)


def sweep(spec: Sweep | str | os.PathLike | Mapping, out: str | os.PathLike, *, client=None,
          scheduler: str | None = None, workers: int | None = None,
          progress: bool = True, checkpoint_every: float = 30.0) -> SweepReport:
    """``jaxdig.sweep``: run a sweep (a :class:`Sweep`, a sweep file's path,
    or its tables as a mapping) into the directory ``out`` on a Dask
    cluster (:func:`run_sweep`); read it back with :func:`load_sweep`."""
    if isinstance(spec, (str, os.PathLike)):
        spec = load_spec(spec)
    elif isinstance(spec, Mapping):
        spec = from_dict(spec)
    elif not isinstance(spec, Sweep):
        raise SweepError(f"spec: a Sweep, a sweep file or a mapping, got {type(spec).__name__}")
    return run_sweep(spec, out, client=client, scheduler=scheduler, workers=workers,
                     progress=progress, checkpoint_every=checkpoint_every)


def _submit(client, spec: Sweep, todo: list, progress: bool,
            checkpoint_every: float) -> tuple[list[str], dict[str, str], list[str]]:
    from distributed import as_completed

    futures = {}
    for p, scene, path in todo:
        f = client.submit(_run_point, scene.to_dict(), spec.realisations, spec.seed, str(path),
                          checkpoint_every, pure=False,
                          key=f"jaxdig-point-{point_name(p)}-{time.time_ns()}")
        futures[f] = p
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(futures), desc=f"sweep {spec.name}", unit="point", file=sys.stderr)
    computed, failed, resumed = [], {}, []
    for f in as_completed(futures):
        p = futures[f]
        name = point_name(p)
        try:
            if f.result()[2]:
                resumed.append(name)
            computed.append(name)
        except Exception as exc:   # a failed point is reported; the others go on
            text = " ".join(str(exc).split()) or type(exc).__name__
            failed[name] = f"{type(exc).__name__}: {text}"
            print(f"jaxdig: sweep point {name} failed: {failed[name]}", file=sys.stderr)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return computed, failed, resumed


# --------------------------------------------------------------------------
# reading back
# --------------------------------------------------------------------------

def _manifest(directory: Path) -> dict:
    path = directory / MANIFEST
    if not directory.is_dir():
        raise SweepError(f"{directory}: no such sweep directory")
    if not path.is_file():
        raise SweepError(f"{directory}: not a sweep directory (no {MANIFEST})")
    try:
        return json.loads(path.read_text())
    except ValueError as exc:
        raise SweepError(f"{path}: not a readable sweep manifest ({exc})") from None


def is_sweep_directory(path: str | os.PathLike) -> bool:
    return (Path(path) / MANIFEST).is_file()


def sweep_table(directory: str | os.PathLike, **options) -> xr.Dataset:
    """Table I's columns (:func:`jaxdig.analysis.table`), one row per point
    whose results exist, labelled by the point's name, with each swept
    field's value as a coordinate along ``scene``."""
    from jaxdig import analysis, results

    directory = Path(directory)
    man = _manifest(directory)
    present = [p for p in man["points"] if (directory / f"{p['name']}.nc").exists()]
    if not present:
        raise SweepError(f"{directory}: no point of the sweep has results yet")
    spec = from_dict(man["sweep"], source=str(directory / MANIFEST))
    loaded = {}
    for p in present:
        path = directory / f"{p['name']}.nc"
        _done(path, spec.scene_at(p["values"]), spec.realisations, spec.seed)
        loaded[p["name"]] = results.load(path)
    tab = analysis.table(loaded, **options)
    for name in man["sweep"]["vary"]:
        values = [p["values"][name] for p in present]
        tab = tab.assign_coords({name: ("scene", np.asarray(values))})
    tab.attrs["sweep_json"] = json.dumps(man["sweep"])
    return tab


def load_sweep(directory: str | os.PathLike, **options) -> xr.Dataset:
    """A sweep's results as one dataset with the swept fields as dimensions
    (``mode = "zip"``: one ``point`` dimension with the fields as its
    coordinates): Table I's columns per point (:func:`sweep_table`), the
    per-realisation totals ``n_push_total``, ``n_eject_total`` and
    ``travel`` (in D_d) over ``realisation``, and ``complete``, whether the
    point's results exist (points without are NaN)."""
    from jaxdig import results

    directory = Path(directory)
    man = _manifest(directory)
    tab = sweep_table(directory, **options)
    fields_ = list(man["sweep"]["vary"])
    n_real = int(man["sweep"]["realisations"])
    names = [str(n) for n in tab.scene.values]
    totals = {k: np.full((len(names), n_real), np.nan) for k in
              ("n_push_total", "n_eject_total", "travel")}
    for i, name in enumerate(names):
        ds = results.load(directory / f"{name}.nc")
        d_d = results.scene_of(ds).digger.diameter
        for k in totals:
            v = ds[k].values.astype(float)
            totals[k][i, : len(v)] = v / d_d if k == "travel" else v
    for k, v in totals.items():
        tab[k] = (("scene", "realisation"), v)
    tab["travel"].attrs["units"] = "D_d"
    tab["complete"] = ("scene", np.ones(len(names), bool))
    tab = tab.drop_vars([v for v in tab.data_vars if tab[v].dtype.kind in "OUS"])
    if man["sweep"]["mode"] == "zip":
        out = tab.rename({"scene": "point"})
        out = out.reindex(point=[p["name"] for p in man["points"]])
        for name in fields_:
            out = out.assign_coords({name: ("point", [p["values"][name] for p in man["points"]])})
        out["complete"] = out["complete"].fillna(False).astype(bool)
    else:
        if len(fields_) == 1:
            out = tab.drop_vars("scene").swap_dims(scene=fields_[0])
        else:
            out = tab.drop_vars("scene").set_index(scene=fields_).unstack("scene")
        out = out.reindex({name: list(values) for name, values in man["sweep"]["vary"].items()})
        out["complete"] = out["complete"].fillna(False).astype(bool)
    out.attrs = {"sweep_json": json.dumps(man["sweep"]), "sweep_mode": man["sweep"]["mode"],
                 "jaxdig_kind": "sweep"}
    return out
