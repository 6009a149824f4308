"""Typed, frozen, validated configuration, loaded from YAML files in ``data/configs/``.

A config is a tree of frozen dataclasses (defined in :mod:`.schema`, re-exported
here).  Every field has a docstring-style comment with its unit; :func:`validate` (in
``checks``) checks every value against its allowed range (``validation``) and raises
:class:`ConfigError` naming the field (``payload.mass``) and that range.  Unknown YAML keys
are errors.  Overrides use dotted paths (``payload.mass=2.5``) or the short aliases of
:data:`ALIASES` (``num_quadrotors=16``), and pass through the same validation.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Hashable
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

import numpy as np
import yaml

from cotransport_env.config.checks import validate
from cotransport_env.config.schema import (
    AllocationConfig,
    AttachmentConfig,
    BoxConfig,
    Config,
    DisturbanceConfig,
    EnvConfig,
    GainsConfig,
    InitialConfig,
    NoiseConfig,
    PayloadConfig,
    QuadrotorConfig,
    ReferenceConfig,
    SimConfig,
)
from cotransport_env.config.validation import ConfigError, shown
from cotransport_env.package_data import CONFIG_DIR

ALIASES = {
    "num_quadrotors": "attachments.num_quadrotors",
    "max_steps": "sim.max_steps",
    "mass": "payload.mass",
    "f_max": "quadrotor.f_max",
    "rotor_layout": "quadrotor.rotor_layout",
    "action_mode": "env.action_mode",
    "residual_scale": "env.residual_scale",
}
"""Short override names; ``reference="circle"`` (a name) sets ``reference.name`` too."""


# ---------------------------------------------------------------------------------------------
# Construction from dictionaries, YAML and overrides


def _coerce(tp: Any, value: Any, name: str) -> Any:
    """Convert a YAML value to the annotated field type, or raise a ConfigError."""
    origin = get_origin(tp)
    if is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{name} must be a mapping of its fields, got {shown(value)}")
        return _from_dict(tp, value, name + ".")
    if origin is tuple:
        args = get_args(tp)
        try:
            items = list(value)
        except TypeError:
            raise ConfigError(f"{name} = {shown(value)} is invalid; allowed: a list") from None
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{name}[{k}]") for k, v in enumerate(items))
        if len(items) != len(args):
            raise ConfigError(f"{name} = {shown(value)} is invalid; allowed: a list of {len(args)}")
        pairs = enumerate(zip(args, items, strict=True))
        return tuple(_coerce(t, v, f"{name}[{k}]") for k, (t, v) in pairs)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ConfigError(f"{name} = {shown(value)} is invalid; allowed: a number"
                              + _string_number_hint(value))
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ConfigError(f"{name} = {shown(value)} is invalid; allowed: an integer"
                              + _string_number_hint(value))
        return int(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {shown(value)} is invalid; allowed: a string")
        return value
    return value


def _string_number_hint(value: Any) -> str:
    if isinstance(value, str) and _YAML11_STRING_NUMBER.fullmatch(value.strip()):
        return (f" (a string here: PyYAML, which follows YAML 1.1, reads {value} as a string; "
                f"write {_yaml11_float(value.strip())})")
    if isinstance(value, str):
        return " (a string here; write the number unquoted)"
    return ""


def _from_dict(cls: type, data: dict, prefix: str = "") -> Any:
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    odd = [k for k in data if not isinstance(k, str)]
    if odd:  # YAML reads "1: 2" as an integer key
        raise ConfigError(f"key {shown(odd[0])} ({type(odd[0]).__name__}) in "
                          f"{prefix.rstrip('.') or 'the config'} is invalid; allowed: one of "
                          f"{sorted(names)}")
    unknown = set(data) - names
    if unknown:
        raise ConfigError(
            f"unknown key(s) {sorted(prefix + k for k in unknown)}; allowed: {sorted(names)}"
        )
    required = [f.name for f in fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    missing = [k for k in required if k not in data]
    if missing:
        raise ConfigError(f"missing key(s) {[prefix + k for k in missing]}; required: "
                          f"{required}")
    kwargs = {k: _coerce(hints[k], v, prefix + k) for k, v in data.items()}
    return cls(**kwargs)


def from_dict(data: dict) -> Config:
    """Build and validate a :class:`Config` from a nested dictionary (YAML layout)."""
    return validate(_from_dict(Config, data))


def to_dict(cfg: Config) -> dict:
    """The nested-dictionary (YAML) form of ``cfg``; ``from_dict(to_dict(c)) == c``."""

    def plain(v: Any) -> Any:
        if is_dataclass(v):
            return walk(v)
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v

    def walk(node: Any) -> Any:
        return {f.name: (walk(getattr(node, f.name)) if is_dataclass(getattr(node, f.name))
                         else plain(getattr(node, f.name))) for f in fields(node)}

    return walk(cfg)


def load_config(config: str | Path | Config | None = None, **overrides: Any) -> Config:
    """Load a config by name (``"paper_8quad"``), path, or object, then apply overrides.

    Args:
        config: a name of a file in ``cotransport_env/data/configs/`` (without ``.yaml``), a path to
            a YAML file, a :class:`Config`, or ``None`` for ``paper_8quad``.
        **overrides: dotted paths (``payload.mass``) or aliases from :data:`ALIASES`; the
            special key ``attachments`` takes a list of ``(d_i, alpha_i)`` pairs (and sets
            ``num_quadrotors`` to their number; giving a different ``num_quadrotors`` too is
            an error).
    """
    if config is None:
        config = "paper_8quad"
    data = to_dict(config) if isinstance(config, Config) else _read_yaml(config, ())
    _check_attachment_count(overrides)
    for key, value in overrides.items():
        _set_path(data, key, value)
    return from_dict(data)


def _check_attachment_count(overrides: dict) -> None:
    points = overrides.get("attachments")
    if points is None or isinstance(points, dict):
        return
    for key in ("num_quadrotors", "attachments.num_quadrotors"):
        if key in overrides and overrides[key] != len(points):
            raise ConfigError(
                f"{key} = {overrides[key]!r} conflicts with the {len(points)} attachment points "
                f"given; allowed: {len(points)} (or leave {key} out)")


MAX_YAML_DEPTH = 64
"""Deepest nesting of a YAML document (a config is 4 levels deep): PyYAML composes nodes
recursively, and 5000 levels ended in a ``RecursionError``."""


class UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, except that a key repeated in one mapping is an error (YAML says
    keys are unique; PyYAML silently keeps the last), so is a plain scalar like ``1.0e6``,
    which YAML 1.1 (PyYAML) reads as a string where YAML 1.2 and Python read a number, and so
    is nesting deeper than :data:`MAX_YAML_DEPTH`."""

    depth = 0

    def compose_node(self, parent: yaml.Node | None, index: object) -> yaml.Node:
        self.depth += 1
        try:
            if self.depth > MAX_YAML_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f"nested more than {MAX_YAML_DEPTH} levels deep; allowed: at "
                    f"most {MAX_YAML_DEPTH}", self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        first: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, Hashable):
                continue  # PyYAML's own error follows
            if key in first:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {shown(key)} (first given at line "
                    f"{first[key].start_mark.line + 1}); allowed: each key once per section",
                    key_node.start_mark)
            first[key] = key_node
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_str(self, node: yaml.ScalarNode) -> str:
        value = super().construct_scalar(node)
        if node.style is None and _YAML11_STRING_NUMBER.fullmatch(value):
            raise yaml.constructor.ConstructorError(
                None, None, f"{value} is read by PyYAML (YAML 1.1) as the string {shown(value)}, "
                f"not a number; write it with a signed exponent and a decimal point, e.g. "
                f"{_yaml11_float(value)}", node.start_mark)
        return value


UniqueKeyLoader.add_constructor("tag:yaml.org,2002:str", UniqueKeyLoader.construct_yaml_str)
_YAML11_STRING_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _yaml11_float(text: str) -> str:
    """``1.0e6`` -> ``1.0e+6``, ``2e-3`` -> ``2.0e-3``: a spelling YAML 1.1 reads as a float."""
    mantissa, exponent = re.split("[eE]", text)
    if "." not in mantissa:
        mantissa += ".0"
    if exponent[0] not in "+-":
        exponent = "+" + exponent
    return f"{mantissa}e{exponent}"


def parse_yaml(text: str, source: str) -> Any:
    """``text`` parsed with :class:`UniqueKeyLoader`; any YAML error becomes a
    :class:`ConfigError` that starts with ``source`` (a file name, or ``--override x``)."""
    try:
        return yaml.load(text, Loader=UniqueKeyLoader)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f", line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        kind = "" if isinstance(err, yaml.constructor.ConstructorError) else "invalid YAML, "
        raise ConfigError(f"{source}{where}: {kind}{err.problem or err.context}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{source}: invalid YAML: {err}") from None


def _config_path(config: str | Path, including: Path | None) -> Path:
    """A YAML path as given (relative to the including file's folder, if any), or the file of
    a config name in ``cotransport_env/data/configs/``."""
    path = Path(config)
    if path.suffix not in (".yaml", ".yml"):
        return CONFIG_DIR / f"{config}.yaml"
    if including is not None and not path.is_absolute():
        return including.parent / path
    return path


def _read_yaml(config: str | Path, seen: tuple[str, ...]) -> dict:
    """The YAML of a config name or path, with ``base: <name or path>`` resolved: the file's
    sections are merged over its base's, field by field, so a scenario states only what it
    changes.  A relative ``base`` path is relative to the folder of the file that names it."""
    path = _config_path(config, Path(seen[-1]) if seen else None)
    if not path.is_file():
        known = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
        where = f" (base of {seen[-1]})" if seen else ""
        raise ConfigError(f"config {str(config)!r} not found{where}; a path to a .yaml file or "
                          f"one of the names {known}")
    if str(path.resolve()) in seen:
        raise ConfigError(f"config {path}: 'base' chain loops through {list(seen)}")
    data = parse_yaml(path.read_text(), f"config file {path}")
    if data is None:
        raise ConfigError(f"config file {path} is empty; allowed: a mapping of sections "
                          f"(at least 'base: paper_8quad')")
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must be a mapping of sections, got "
                          f"{type(data).__name__} {shown(data)}")
    base = data.pop("base", None)
    name = data.get("name", path.stem)
    if base is not None:
        if not isinstance(base, str) or not base:
            raise ConfigError(f"config file {path}: base = {shown(base)} is invalid; allowed: a "
                              f"config name {sorted(p.stem for p in CONFIG_DIR.glob('*.yaml'))}"
                              f" or a path to a .yaml file (relative to {path.parent})")
        merged = _read_yaml(base, seen + (str(path.resolve()),))
        for key, value in data.items():
            if isinstance(value, dict) and isinstance(merged.get(key), dict):
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = value
        data = merged
    data["name"] = name
    return data


def _set_path(data: dict, key: str, value: Any) -> None:
    if key == "attachments" and not isinstance(value, dict) and not is_dataclass(value):
        try:
            if isinstance(value, str) or any(isinstance(pt, str) for pt in value):
                raise TypeError
            points = [tuple(float(x) for x in pt) for pt in value]
        except (TypeError, ValueError):
            raise ConfigError(f"attachments = {shown(value)} is invalid; allowed: a list of "
                              f"(d_i m, alpha_i rad) pairs, or a mapping of the attachments "
                              f"section") from None
        att = data.setdefault("attachments", {})
        att.update(layout="explicit", points=points, num_quadrotors=len(points))
        return
    if key == "obstacles" and value is not None and not isinstance(value, (dict, str)):
        try:
            items = value.tolist() if isinstance(value, np.ndarray) else list(value)
        except TypeError:
            raise ConfigError(f"obstacles = {shown(value)} is invalid; allowed: a list of boxes")\
                from None
        data["obstacles"] = [_box_dict(box, k) for k, box in enumerate(items)]
        return
    if key == "reference" and isinstance(value, str):
        data.setdefault("reference", {})["name"] = value
        return
    path = ALIASES.get(key, key).split(".")
    node = data
    for part in path[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {shown(key)}: {shown(part)} is not a section")
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if dataclasses.is_dataclass(value):
        value = to_dict(value) if isinstance(value, Config) else dataclasses.asdict(value)
    node[path[-1]] = value


def _box_dict(box: Any, k: int) -> Any:
    """One box of an ``obstacles`` override in the YAML form: a mapping (checked later) as it
    is, a :class:`BoxConfig`, or a pair of corners ``(min, max)``."""
    if isinstance(box, dict):
        return box
    if dataclasses.is_dataclass(box):
        return dataclasses.asdict(box)
    try:
        return {"min": list(box[0]), "max": list(box[1])}
    except (TypeError, IndexError, KeyError):
        raise ConfigError(f"obstacles[{k}] = {shown(box)} is invalid; allowed: a mapping "
                          f"{{min: [x, y, z], max: [x, y, z]}} or a pair of corners") from None


def check_entry(base: Any, overrides: Any, where: str) -> tuple[str, dict]:
    """A scenario that another file names (a suite cell, a training-mixture entry), checked
    before :func:`load_config` is called with it: ``base`` a config name or ``.yaml`` path (a
    non-empty string) and ``overrides`` as :func:`check_overrides` wants them.  Returns
    ``(base, dict(overrides))``; errors start with ``where``."""
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{where}: base = {shown(base)} is invalid; allowed: a config name "
                          f"{sorted(p.stem for p in CONFIG_DIR.glob('*.yaml'))} or a path to a "
                          f".yaml file")
    return base, check_overrides(overrides, where)


def check_overrides(overrides: Any, where: str) -> dict:
    """``overrides`` that another file gives for :func:`load_config`, as a dict: a mapping of
    dotted paths or aliases (strings) to values; errors start with ``where``."""
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}: overrides = {shown(overrides)} is invalid; allowed: a mapping "
                          f"of dotted paths to values, e.g. {{payload.mass: 2.5}}")
    for key in overrides:
        if not isinstance(key, str):
            raise ConfigError(f"{where}: overrides key {shown(key)} is invalid; allowed: a string "
                              f"(a dotted path such as payload.mass)")
    return dict(overrides)


def with_overrides(cfg: Config, **overrides: Any) -> Config:
    """A validated copy of ``cfg`` with overrides applied (see :func:`load_config`)."""
    return load_config(cfg, **overrides)


__all__ = [
    "ALIASES", "AllocationConfig", "AttachmentConfig", "BoxConfig", "Config", "ConfigError",
    "DisturbanceConfig", "EnvConfig", "GainsConfig", "InitialConfig", "NoiseConfig",
    "PayloadConfig",
    "QuadrotorConfig", "ReferenceConfig", "SimConfig", "check_entry", "check_overrides",
    "from_dict", "load_config",
    "replace", "to_dict", "validate", "with_overrides",
]
