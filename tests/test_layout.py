"""The package's layout: every module has its place in the flow

    scene -> params -> physics -> relax / protocol / packing -> engine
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
     "jaxdig.errors", "jaxdig.checkpoint_io", "jaxdig.groups"],
    ["jaxdig.scene"],
    ["jaxdig.params"],
    ["jaxdig.physics.terms", "jaxdig.physics.compose", "jaxdig.physics.api", "jaxdig.physics"],
    ["jaxdig.protocol", "jaxdig.relax", "jaxdig.packing"],
    ["jaxdig.engine.records", "jaxdig.engine.program", "jaxdig.engine.strategies",
     "jaxdig.engine.progress", "jaxdig.engine.driver", "jaxdig.engine.checkpoints",
     "jaxdig.engine.pool", "jaxdig.engine.api", "jaxdig.engine"],
    ["jaxdig.results", "jaxdig.exchange"],
    ["jaxdig.api", "jaxdig.worked_case"],
    ["jaxdig.analysis", "jaxdig.sweeps"],
    ["jaxdig.plots"],
    ["jaxdig.cli"],
]
POSITION = {name: (layer, k) for layer, names in enumerate(FLOW) for k, name in enumerate(names)}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The jaxdig modules a file imports anywhere in it."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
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
            and not (m == "jaxdig.engine" and _module_name(path).startswith("jaxdig.engine."))]
    assert back == [], f"{_module_name(path)} imports {back}, later in the flow"


def test_the_results_layer_and_the_command_line_start_without_jax():
    """``jaxdig.results`` (xarray, netCDF) and the command line's parser
    import no JAX: `jaxdig --help` and reading results stay quick."""
    code = ("import sys, jaxdig.results, jaxdig.cli, jaxdig.checkpoint_io, jaxdig.groups; "
            "print('jax' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
