"""The package's layout: every module has its place in the flow

    scene -> _params -> physics -> relax / protocol / packing -> _engine
          -> results -> api -> analysis -> plots -> cli

and no import, at the top of a module or inside a function, runs back up
it: a module imports only modules of its own layer that come before it, or
of earlier layers. (The JAX-free foundations, codes, errors and file I/O,
come first.)"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxdig"

#: the flow, in order; within a layer, the order of its modules
FLOW = [
    ["jaxdig._xla_flags", "jaxdig._backend", "jaxdig._compile_cache", "jaxdig.status",
     "jaxdig.errors", "jaxdig._checkpoint_io", "jaxdig._groups"],
    ["jaxdig.scene"],
    ["jaxdig._params"],
    ["jaxdig.physics.terms", "jaxdig.physics.diggers", "jaxdig.physics.neighbors",
     "jaxdig.physics.compose",
     "jaxdig.physics.api", "jaxdig.physics"],
    ["jaxdig.protocol", "jaxdig.relax.state", "jaxdig.relax.verlet", "jaxdig.relax.fire",
     "jaxdig.relax.chebyshev", "jaxdig.relax.hybrid", "jaxdig.relax.coasting", "jaxdig.relax.sleeping",
     "jaxdig.relax.loop",
     "jaxdig.relax", "jaxdig.packing"],
    ["jaxdig._engine.records", "jaxdig._engine.program", "jaxdig._engine.strategies",
     "jaxdig._engine.progress", "jaxdig._engine.driver", "jaxdig._engine.checkpoints",
     "jaxdig._engine.pool", "jaxdig._engine.api", "jaxdig._engine"],
    ["jaxdig.results", "jaxdig.exchange"],
    ["jaxdig.api", "jaxdig.worked_case"],
    ["jaxdig.analysis._inputs", "jaxdig.analysis.fits", "jaxdig.analysis.observables",
     "jaxdig.analysis.table", "jaxdig.analysis.compare", "jaxdig.analysis", "jaxdig.sweeps"],
    ["jaxdig.plots"],
    ["jaxdig.cli"],
]
POSITION = {name: (layer, k) for layer, names in enumerate(FLOW) for k, name in enumerate(names)}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_only(tree: ast.AST) -> set[int]:
    """ids of the nodes under ``if TYPE_CHECKING:`` (imports for annotations
    only, which never run)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) \
                and node.test.id == "TYPE_CHECKING":
            out |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return out


def _imports(path: Path) -> set[str]:
    """The jaxdig modules a file imports anywhere in it (type-only imports
    left out)."""
    out = set()
    tree = ast.parse(path.read_text())
    skip = _type_only(tree)
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("jaxdig")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jaxdig"):
            for a in node.names:  # ``from jaxdig import results`` names a module
                full = f"{node.module}.{a.name}"
                out.add(full if full in POSITION else node.module)
    return out


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if _module_name(p) != "jaxdig")


def test_every_module_has_its_place_in_the_flow():
    assert sorted(_module_name(p) for p in MODULES) == sorted(POSITION)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_no_import_runs_back_up_the_flow(path):
    here = POSITION[_module_name(path)]
    back = [m for m in sorted(_imports(path)) if POSITION[m] >= here and m != _module_name(path)
            and not (m == "jaxdig._engine" and _module_name(path).startswith("jaxdig._engine."))]
    assert back == [], f"{_module_name(path)} imports {back}, later in the flow"


def test_the_results_layer_and_the_command_line_start_without_jax():
    """``jaxdig.results`` (xarray, netCDF) and the command line's parser
    import no JAX: `jaxdig --help` and reading results stay quick."""
    code = ("import sys, jaxdig.results, jaxdig.cli, jaxdig._checkpoint_io, jaxdig._groups; "
            "print('jax' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def _readme_paths() -> list[Path]:
    """The paths in the first column of the README's "Where things are"
    table; a bare name is in the folder of the path before it."""
    text = (PACKAGE.parent / "README.md").read_text()
    table = text.split("## Where things are", 1)[1].split("\n## ", 1)[0]
    out = []
    for line in table.splitlines():
        if not line.startswith("| `"):
            continue
        folder = None
        for name in line.split("|")[1].replace("`", "").split(","):
            name = name.strip()
            if "/" not in name.rstrip("/") and folder is not None:
                name = f"{folder}/{name}"
            out.append(PACKAGE.parent / name)
            folder = name.rstrip("/").rsplit("/", 1)[0] if "/" in name.rstrip("/") else folder
    return out


def test_the_readme_s_map_matches_the_tree():
    """Every path the README's "Where things are" names exists, and every
    module and subpackage of jaxdig is named there."""
    paths = _readme_paths()
    missing = [str(p.relative_to(PACKAGE.parent)) for p in paths if not p.exists()]
    assert missing == [], f"the README names paths that do not exist: {missing}"
    named = {p.resolve() for p in paths}
    entries = [p for p in PACKAGE.iterdir() if p.name != "__pycache__"
               and (p.suffix == ".py" or p.is_dir())]
    unnamed = [p.name for p in entries if p.resolve() not in named]
    assert unnamed == [], f"jaxdig entries the README's map does not name: {unnamed}"
