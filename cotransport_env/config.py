"""Typed, frozen, validated configuration, loaded from YAML files in ``configs/``.

A config is a tree of frozen dataclasses.  Every field has a docstring-style comment with its
unit; :func:`validate` (in ``validation``) checks every value against its allowed range and raises
:class:`ConfigError` naming the field (``payload.mass``) and that range.  Unknown YAML keys are
errors.  Overrides use dotted paths (``payload.mass=2.5``) or the short aliases of
:data:`ALIASES` (``num_quadrotors=16``), and pass through the same validation.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Hashable
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

import numpy as np
import yaml

from cotransport_env.validation import ConfigError, validate

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


@dataclass(frozen=True)
class PayloadConfig:
    """The assembly (object plus attached quadrotors) as the robots know it (Sec. II, VI)."""

    mass: float = 2.0  # kg, total assembly mass m (Sec. VI)
    inertia: tuple[float, float, float] = (0.17, 0.17, 0.34)  # kg m^2, diag of J (Sec. VI)
    gravity: float = 9.8  # m/s^2 (authors' code)
    disc_thickness: float = 0.1  # m, thickness of the disc that bounds the assembly (collisions)
    disc_margin: float = 0.0  # m, added to the disc radius (e.g. propeller radius, safety)
    # The disc's radius is derived (obstacles.assembly_disc): largest attachment radius
    # + attachments.perturbation_radius + disturbances.com_offset + rotor arm + disc_margin.


@dataclass(frozen=True)
class QuadrotorConfig:
    """One quadrotor: rotor layout and limits (eq. 1)."""

    rotor_layout: str = "x"  # "x" (eq. 1) or "+" (authors' code)
    moment_arm: float = 0.1414  # m, r of eq. (1); see configs/paper_8quad.yaml for its source
    yaw_coefficient: float = 0.02  # m, c of eq. (1) (authors' code)
    f_max: float = 0.9  # N per rotor (Sec. VI)
    motor_time_constant: float = 0.0  # s, first-order motor lag; 0 means none


@dataclass(frozen=True)
class AttachmentConfig:
    """Where the robots sit on the object (Sec. II)."""

    num_quadrotors: int = 8  # N, 1 to validation.MAX_QUADROTORS (4096)
    layout: str = "ring"  # "ring" (evenly spaced), "explicit" (points below) or "random"
    # (drawn per episode: d_i ~ U(radius_spread), alpha_i ~ U(-pi, pi), all independent)
    radius: float = 0.5  # m, ring radius d (Sec. VI)
    phase: float = 0.0  # rad, angle of robot 0 on the ring
    points: tuple[tuple[float, float], ...] = ()  # (d_i m, alpha_i rad) for layout "explicit"
    angle_jitter: float = 0.0  # rad, ring/explicit: alpha_i + U(-x, x) per robot and episode
    radius_spread: tuple[float, ...] = ()  # m, (min, max): ring: d_i ~ U(min, max) per robot
    # and episode instead of radius; random: the range of d_i (required); () for none
    random_hover_limit: float = 0.9  # random: redraw until a level hover is possible with no
    # rotor above this fraction of f_max (feasibility.min_hover_fraction, at m g (1 + mass_error))
    perturbation_radius: float = 0.0  # m, uniform random shift per episode (Sec. VI: 0.05)
    # Draw order per episode (simulator.draw_attachments): the layout (random, or the nominal
    # one with radius_spread then angle_jitter), then perturbation_radius.  Every robot knows its
    # own drawn point (it is in its observation), as with the perturbation (authors' code).


@dataclass(frozen=True)
class GainsConfig:
    """SE(3) gains on the total wrench, eqs. (7)-(8)."""

    kp: float = 4.0  # N/m (authors' code)
    kv: float = 6.0  # N s/m
    kR: float = 15.0  # N m / rad
    kw: float = 8.0  # N m s / rad


@dataclass(frozen=True)
class AllocationConfig:
    """Per-robot wrench allocation, eqs. (11)-(25)."""

    method: str = "analytic"  # "analytic" (closed form) or "qp" (qpsolvers)
    solver: str = "osqp"  # qpsolvers solver name for method "qp"


@dataclass(frozen=True)
class SimConfig:
    """Integration and timing."""

    control_dt: float = 0.01  # s, control period (100 Hz)
    physics_substeps: int = 5  # RK4 steps per control period (2 ms each)
    max_steps: int = 2000  # control steps per episode (20 s at 100 Hz)


@dataclass(frozen=True)
class NoiseConfig:
    """Independent zero-mean Gaussian sensor noise per robot (standard deviations)."""

    position: float = 0.0  # m (authors' code: 0.02)
    velocity: float = 0.0  # m/s (authors' code: 0.01)
    euler: float = 0.0  # rad, on each ZYX Euler angle (authors' code: 0.003)
    body_rate: float = 0.0  # rad/s (authors' code: 0.001)


@dataclass(frozen=True)
class DisturbanceConfig:
    """What the robots do not know: model mismatch and wind, drawn per episode."""

    mass_error: float = 0.0  # relative, true mass = m (1 + U(-x, x))
    inertia_error: float = 0.0  # relative, per diagonal entry
    com_offset: float = 0.0  # m, true centre of mass offset (x-y), drawn as com_offset_mode says
    com_offset_mode: str = "disc"  # "disc": uniform in the disc of radius com_offset; "circle":
    # at exactly com_offset in a uniform direction (a constant torque m g com_offset)
    wind_force: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N, constant, inertial frame
    gust_std: float = 0.0  # N, stationary std of an Ornstein-Uhlenbeck gust per axis
    gust_time_constant: float = 1.0  # s, correlation time of the gust


@dataclass(frozen=True)
class ReferenceConfig:
    """The broadcast reference trajectory (named; see ``cotransport_env.trajectory.references``)."""

    name: str = "figure_eight"  # hover, line, circle, figure_eight, random, fig5 (= waypoints),
    # cluttered
    scale: float = 1.0  # m, size of the shape (random: half-width of the waypoint box)
    period: float = 10.0  # s, time of one lap (circle, figure_eight) or of the line
    height: float = 0.0  # m, vertical amplitude (z down) of the 3D variants
    seed: int = 0  # random: seed of the course's generator (trajectory.random_course)


@dataclass(frozen=True)
class InitialConfig:
    """Initial condition of each episode."""

    position_error: float = 0.0  # m, initial position error uniform on a sphere of this radius
    attitude_error: float = 0.0  # rad, initial tilt about a random horizontal axis


@dataclass(frozen=True)
class EnvConfig:
    """The RL task on top of the simulator (see ``cotransport_env.envs.task`` for the formulas)."""

    action_mode: str = "thrust"  # "thrust" (a -> f in [0, f_max]) or "residual" (on the controller)
    residual_scale: float = 0.1  # N per rotor, thrust correction at |a| = 1 in residual mode
    alive_bonus: float = 1.0  # reward per step while flying
    position_weight: float = 1.0  # 1/m, times |e_p|
    attitude_weight: float = 0.5  # times |e_R| of eq. (9)
    effort_weight: float = 0.1  # times mean ((f - f_hover) / f_max)^2 over all rotors
    termination_penalty: float = 10.0  # subtracted once at a termination
    ground_z: float = 0.0  # m, terminate when the payload z >= ground_z (z down: at or below)
    tilt_limit: float = 1.0  # rad, terminate when the body z axis tilts more than this
    tube_radius: float = 1.0  # m, terminate when |e_p| exceeds this
    nonfinite_action: str = "raise"  # "raise" (ValueError) or "replace" (by 0, counted in infos)


@dataclass(frozen=True)
class BoxConfig:
    """An axis-aligned box obstacle (inertial frame, z down: ``min[2]`` is its top)."""

    min: tuple[float, float, float]  # m, minimum corner (x, y, z); required
    max: tuple[float, float, float]  # m, maximum corner, > min in every axis; required


@dataclass(frozen=True)
class Config:
    """A whole scenario."""

    name: str = "paper_8quad"
    payload: PayloadConfig = field(default_factory=PayloadConfig)
    quadrotor: QuadrotorConfig = field(default_factory=QuadrotorConfig)
    attachments: AttachmentConfig = field(default_factory=AttachmentConfig)
    gains: GainsConfig = field(default_factory=GainsConfig)
    allocation: AllocationConfig = field(default_factory=AllocationConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    obstacles: tuple[BoxConfig, ...] = ()  # boxes; touching one ends the episode ("collision")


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
            raise ConfigError(f"{name} must be a mapping of its fields, got {value!r}")
        return _from_dict(tp, value, name + ".")
    if origin is tuple:
        args = get_args(tp)
        try:
            items = list(value)
        except TypeError:
            raise ConfigError(f"{name} = {value!r} is invalid; allowed: a list") from None
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{name}[{k}]") for k, v in enumerate(items))
        if len(items) != len(args):
            raise ConfigError(f"{name} = {value!r} is invalid; allowed: a list of {len(args)}")
        pairs = enumerate(zip(args, items, strict=True))
        return tuple(_coerce(t, v, f"{name}[{k}]") for k, (t, v) in pairs)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ConfigError(f"{name} = {value!r} is invalid; allowed: a number"
                              + _string_number_hint(value))
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ConfigError(f"{name} = {value!r} is invalid; allowed: an integer"
                              + _string_number_hint(value))
        return int(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r} is invalid; allowed: a string")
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
        config: a name of a file in ``configs/`` (without ``.yaml``), a path to a YAML file,
            a :class:`Config`, or ``None`` for ``paper_8quad``.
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


class UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, except that a key repeated in one mapping is an error (YAML says
    keys are unique; PyYAML silently keeps the last) and so is a plain scalar like ``1.0e6``,
    which YAML 1.1 (PyYAML) reads as a string where YAML 1.2 and Python read a number."""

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
                    None, None, f"duplicate key {key!r} (first given at line "
                    f"{first[key].start_mark.line + 1}); allowed: each key once per section",
                    key_node.start_mark)
            first[key] = key_node
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_str(self, node: yaml.ScalarNode) -> str:
        value = super().construct_scalar(node)
        if node.style is None and _YAML11_STRING_NUMBER.fullmatch(value):
            raise yaml.constructor.ConstructorError(
                None, None, f"{value} is read by PyYAML (YAML 1.1) as the string {value!r}, "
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
        return yaml.load(text, Loader=UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f", line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        kind = "" if isinstance(err, yaml.constructor.ConstructorError) else "invalid YAML, "
        raise ConfigError(f"{source}{where}: {kind}{err.problem or err.context}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{source}: invalid YAML: {err}") from None


def _config_path(config: str | Path, including: Path | None) -> Path:
    """A YAML path as given (relative to the including file's folder, if any), or the file of
    a config name in ``configs/``."""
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
                          f"{type(data).__name__} {data!r}")
    base = data.pop("base", None)
    name = data.get("name", path.stem)
    if base is not None:
        if not isinstance(base, str) or not base:
            raise ConfigError(f"config file {path}: base = {base!r} is invalid; allowed: a "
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
            raise ConfigError(f"attachments = {value!r} is invalid; allowed: a list of "
                              f"(d_i m, alpha_i rad) pairs, or a mapping of the attachments "
                              f"section") from None
        att = data.setdefault("attachments", {})
        att.update(layout="explicit", points=points, num_quadrotors=len(points))
        return
    if key == "obstacles" and value is not None and not isinstance(value, (dict, str)):
        try:
            items = value.tolist() if isinstance(value, np.ndarray) else list(value)
        except TypeError:
            raise ConfigError(f"obstacles = {value!r} is invalid; allowed: a list of boxes")\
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
            raise ConfigError(f"override {key!r}: {part!r} is not a section")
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
        raise ConfigError(f"obstacles[{k}] = {box!r} is invalid; allowed: a mapping "
                          f"{{min: [x, y, z], max: [x, y, z]}} or a pair of corners") from None


def check_entry(base: Any, overrides: Any, where: str) -> tuple[str, dict]:
    """A scenario that another file names (a suite cell, a training-mixture entry), checked
    before :func:`load_config` is called with it: ``base`` a config name or ``.yaml`` path (a
    non-empty string) and ``overrides`` as :func:`check_overrides` wants them.  Returns
    ``(base, dict(overrides))``; errors start with ``where``."""
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{where}: base = {base!r} is invalid; allowed: a config name "
                          f"{sorted(p.stem for p in CONFIG_DIR.glob('*.yaml'))} or a path to a "
                          f".yaml file")
    return base, check_overrides(overrides, where)


def check_overrides(overrides: Any, where: str) -> dict:
    """``overrides`` that another file gives for :func:`load_config`, as a dict: a mapping of
    dotted paths or aliases (strings) to values; errors start with ``where``."""
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}: overrides = {overrides!r} is invalid; allowed: a mapping "
                          f"of dotted paths to values, e.g. {{payload.mass: 2.5}}")
    for key in overrides:
        if not isinstance(key, str):
            raise ConfigError(f"{where}: overrides key {key!r} is invalid; allowed: a string "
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
