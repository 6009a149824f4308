"""The package's layers import downwards only, and ``import cotransport_env.config`` stays light.

The order is :data:`LAYERS`, written here once; the README's Layout section and
docs/architecture.md state it, and a test keeps the three equal.  A module's layer is that of
the longest entry naming it or a package holding it.  Every import counts: module level, inside
functions, and under ``if TYPE_CHECKING:`` (a type-only import still shows a layer reaching
upwards).  An import may stay within its layer; the module graph must then have no cycle.  The
package's own ``__init__`` (its public face) sits on top.
"""

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "cotransport_env"

LAYERS = (
    ("files", "jit", "metrics", "package_data", "config.schema"),  # files, Numba, statistics,
    # the data folder, the config dataclasses
    # the numerical core: plain functions over arrays, never reading a Config
    ("physics",),
    # boxes, free space, sampled paths
    ("planning.obstacles", "planning.polyline", "planning.grid_search",
     "planning.connectivity", "planning.sampling", "planning.worlds"),
    ("control",),  # without control.distributed (below)
    ("sim",),  # without sim.simulator (below)
    ("trajectory",),  # with the wrench feasibility analysis, trajectory.feasibility
    # the allowed ranges, the checks against them (using the core where a range depends on
    # the world) and the loader
    ("config.validation",),
    ("config.checks",),
    ("config",),
    # built from a config
    ("control.distributed", "sim.layouts", "sim.episodes", "sim.simulator"),
    ("envs",),
    ("rollout",),  # the episode runner
    ("demo", "precompile", "planning", "report", "integrations"),
)
"""Bottom first; names relative to the package."""


def module_files() -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its ``__init__``)."""
    mods = {}
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


def layer(module: str) -> int:
    """Index in :data:`LAYERS` of the longest entry naming ``module`` or a package above it;
    ``len(LAYERS)`` for the package's face."""
    if module == PACKAGE:
        return len(LAYERS)
    best, index = -1, None
    for k, names in enumerate(LAYERS):
        for name in names:
            full = f"{PACKAGE}.{name}"
            if (module == full or module.startswith(full + ".")) and len(full) > best:
                best, index = len(full), k
    assert index is not None, f"{module} is in no layer of LAYERS; add it there"
    return index


def imports(module: str, path: Path, mods: dict[str, Path]) -> list[tuple[int, str]]:
    """``(line, imported package module)`` for every import in ``path``, wherever it is.

    ``from a import b`` is an import of ``a.b`` when that is a module, else of ``a``; modules
    outside the package are left out."""
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = module.split(".") if is_package else module.split(".")[:-1]
                pkg = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join(pkg + ([node.module] if node.module else []))
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in mods]
            found += [(node.lineno, s) for s in subs]
            if len(subs) < len(node.names):
                found.append((node.lineno, base))
    out = []
    for line, name in found:
        while name not in mods and "." in name:
            name = name.rsplit(".", 1)[0]
        if name in mods and name != module:
            out.append((line, name))
    return out


def edges() -> dict[str, list[tuple[int, str]]]:
    mods = module_files()
    return {m: imports(m, p, mods) for m, p in mods.items()}


def test_every_import_goes_down_or_stays_in_its_layer():
    upward = [
        f"{m} (layer {layer(m)}) line {line} imports {t} (layer {layer(t)})"
        for m, targets in edges().items() for line, t in targets if layer(t) > layer(m)
    ]
    assert not upward, "imports that reach upwards:\n" + "\n".join(upward)


def test_the_module_graph_has_no_cycle():
    graph = {m: sorted({t for _, t in ts}) for m, ts in edges().items()}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:
        state[v] = 1
        stack.append(v)
        for w in graph[v]:
            if state.get(w) == 1:
                cycles.append(" -> ".join(stack[stack.index(w):] + [w]))
            elif w not in state:
                visit(w)
        stack.pop()
        state[v] = 2

    for v in graph:
        if v not in state:
            visit(v)
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_checker_sees_function_local_and_type_only_imports(tmp_path):
    """The parser itself: an upward import hidden in a function or under TYPE_CHECKING is seen."""
    source = ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
              "    from cotransport_env.envs.task import TransportTask\n"
              "def f():\n    from .. import rollout\n    from . import geometry\n")
    path = tmp_path / "so3.py"
    path.write_text(source)
    mods = module_files()
    found = {t for _, t in imports("cotransport_env.physics.so3", path, mods)}
    assert found == {"cotransport_env.envs.task", "cotransport_env.rollout",
                     "cotransport_env.physics.geometry"}


@pytest.mark.parametrize("page", ["README.md", "docs/architecture.md"])
def test_the_readme_and_the_architecture_page_state_this_order(page):
    order = " < ".join(" ".join(names) for names in LAYERS)
    text = " ".join((ROOT / page).read_text().split())
    assert f"Layers, from the bottom: {order}." in text


def test_importing_the_config_loads_no_numerics():
    """``import cotransport_env.config`` (what a command's ``--help`` needs) loads no solver,
    no Numba and no compiled kernel module, so that it stays fast."""
    code = ("import sys, json, cotransport_env.config\n"
            "print(json.dumps(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    loaded = set(json.loads(out.stdout))
    heavy = {"scipy.optimize", "qpsolvers", "numba", "torch", "cotransport_env.jit"}
    assert not heavy & loaded, sorted(heavy & loaded)
    ours = {m for m in loaded if m.startswith(PACKAGE)}
    assert ours <= {PACKAGE, f"{PACKAGE}.config", f"{PACKAGE}.package_data",
                    f"{PACKAGE}.config.schema", f"{PACKAGE}.config.validation",
                    f"{PACKAGE}.config.checks"}, sorted(ours)


def test_every_module_has_a_layer():
    assert all(0 <= layer(m) <= len(LAYERS) for m in module_files())
