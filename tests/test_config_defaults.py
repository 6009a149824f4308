"""Config defaults have one home: the dataclasses of ``cotransport_env.config``.

A scenario file states only what differs from what it would be without that entry (the
dataclass defaults, or its ``base``), and every shipped scenario resolves exactly as it did
when the YAML files still restated the defaults (``data/resolved_configs.json``, written by the
code of commit a329659 with ``to_dict(load_config(name))`` for every ``configs/*.yaml`` and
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
    assert not restated, f"configs/{name}.yaml restates {restated}"
