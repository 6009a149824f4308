"""Config defaults have one home: the dataclasses of ``cotransport_env.config``.

A scenario file states only what differs from what it would be without that entry (the dataclass
defaults, or its ``base``), and every shipped scenario resolves exactly as it did when the YAML
files still restated the defaults (``data/resolved_configs.json``, written by the code of commit
a329659 with ``to_dict(load_config(name))`` for every ``cotransport_env/data/configs/*.yaml`` and
``to_dict(Config())``).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from cotransport_env.config import CONFIG_DIR, Config, load_config, to_dict

RESOLVED = json.loads((Path(__file__).parent / "data" / "resolved_configs.json").read_text())
NAMES = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def _plain(value: object) -> object:
    """JSON's view of a value (tuples become lists), as the stored file has it."""
    return json.loads(json.dumps(value))


def test_every_shipped_scenario_is_stored():
    assert sorted(k for k in RESOLVED if not k.startswith("<")) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_each_scenario_resolves_as_before(name):
    assert _plain(to_dict(load_config(name))) == RESOLVED[name]


def test_the_dataclass_defaults_are_as_before():
    assert _plain(to_dict(Config())) == RESOLVED["<Config()>"]


def _leaves(node: dict, prefix: str = "") -> dict:
    """Dotted path -> value of every entry of a section mapping (lists are values)."""
    out = {}
    for key, value in node.items():
        if isinstance(value, dict):
            out.update(_leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


@pytest.mark.parametrize("name", NAMES)
def test_a_scenario_file_states_only_what_differs(name):
    """Each entry of the file changes the resolved config: removing it gives a different
    value at its path (the base's, or the dataclass default)."""
    data = yaml.safe_load((CONFIG_DIR / f"{name}.yaml").read_text())
    base = data.pop("base", None)
    without = to_dict(load_config(base) if base else Config())
    restated = []
    for path, value in _leaves(data).items():
        node = without
        for part in path.split("."):
            node = node[part]
        if path == "name" or _plain(node) == _plain(value):
            restated.append(f"{path}: {value!r}")
    assert not restated, f"cotransport_env/data/configs/{name}.yaml restates {restated}"


# The nominal assembly (mass, inertia, g) of the functions that take it as keyword defaults:
# module, and the functions or classes whose ``mass``/``inertia``/``gravity`` defaults it has.
NOMINAL_DEFAULTS = {
    "cotransport_env.trajectory.constraints": ("fig5_box", "Constraints", "violation"),
    "cotransport_env.trajectory.optimize": ("optimize_durations",),
    "cotransport_env.planning.planner": ("plan_path",),
}
NOMINAL = ("mass", "inertia", "gravity")


def _default_nodes(module: str) -> dict:
    """``{(function or class, parameter): default's AST node}`` for the ``NOMINAL`` parameters
    (``field(default_factory=lambda: ...)`` gives the lambda's body) of ``module``'s source."""
    import ast
    import importlib.util

    tree = ast.parse(Path(importlib.util.find_spec(module).origin).read_text())
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            args = node.args.args + node.args.kwonlyargs
            defaults = [None] * (len(node.args.args) - len(node.args.defaults)) + \
                node.args.defaults + node.args.kw_defaults
            out |= {(node.name, a.arg): d for a, d in zip(args, defaults, strict=True)
                    if a.arg in NOMINAL and d is not None}
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, ast.AnnAssign) and item.target.id in NOMINAL:
                    value = item.value
                    if isinstance(value, ast.Call) and value.keywords:
                        value = value.keywords[0].value.body  # field(default_factory=lambda)
                    out[(node.name, item.target.id)] = value
    return out


@pytest.mark.parametrize("module", sorted(NOMINAL_DEFAULTS))
def test_nominal_assembly_defaults_read_the_schema(module):
    """Every default mass, inertia and g is read from ``PayloadConfig`` (no literal copy that
    could drift from it), and the values agree with ``PayloadConfig()``."""
    import ast
    import importlib
    import inspect

    import numpy as np

    from cotransport_env.config.schema import PayloadConfig

    nodes = _default_nodes(module)
    owners = {owner for owner, _ in nodes}
    assert owners == set(NOMINAL_DEFAULTS[module]), owners
    literal = [f"{owner}({name}=...)" for (owner, name), node in nodes.items()
               if not any(isinstance(n, ast.Name) and n.id == "PayloadConfig"
                          for n in ast.walk(node))]
    assert not literal, f"{module}: defaults not read from PayloadConfig: {literal}"
    mod, nominal = importlib.import_module(module), PayloadConfig()
    for owner in NOMINAL_DEFAULTS[module]:
        obj = getattr(mod, owner)
        if inspect.isclass(obj):
            import dataclasses

            values = {f.name: (f.default_factory() if f.default_factory is not
                               dataclasses.MISSING else f.default)
                      for f in dataclasses.fields(obj) if f.name in NOMINAL}
        else:
            values = {k: p.default for k, p in inspect.signature(obj).parameters.items()
                      if p.default is not inspect.Parameter.empty}
        for name in NOMINAL:
            if name in values:
                assert np.array_equal(values[name], getattr(nominal, name)), (owner, name)


def test_fig5_reproduction_flies_the_nominal_assembly():
    import numpy as np

    from cotransport_env.config.schema import PayloadConfig
    from cotransport_env.trajectory import fig5_7_run

    p = PayloadConfig()
    assert (fig5_7_run.MASS, fig5_7_run.G) == (p.mass, p.gravity)
    assert np.array_equal(fig5_7_run.INERTIA, p.inertia)
