"""Validation of a :class:`cotransport_env.config.Config`: every value against its allowed
range, with errors that name the field (``payload.mass``) and that range."""

from __future__ import annotations

import math
from dataclasses import fields, is_dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from cotransport_env.config import Config, EnvConfig


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and the allowed range."""


def _require(ok: bool, name: str, value: object, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{name} = {value!r} is invalid; allowed: {allowed}")


def _positive(name: str, value: float) -> None:
    _require(math.isfinite(value) and value > 0, name, value, "a finite number > 0")


def _nonnegative(name: str, value: float) -> None:
    _require(math.isfinite(value) and value >= 0, name, value, "a finite number >= 0")


def validate(cfg: Config) -> Config:
    """Check every value of ``cfg``; return it unchanged or raise :class:`ConfigError`."""
    _check_finite(cfg, "")
    p, q, a = cfg.payload, cfg.quadrotor, cfg.attachments
    _positive("payload.mass", p.mass)
    _require(len(p.inertia) == 3, "payload.inertia", p.inertia, "three diagonal entries, kg m^2")
    for k, v in enumerate(p.inertia):
        _positive(f"payload.inertia[{k}]", v)
    J = p.inertia
    _require(
        J[0] + J[1] >= J[2] and J[1] + J[2] >= J[0] and J[0] + J[2] >= J[1],
        "payload.inertia", J, "principal moments obeying the triangle inequality",
    )
    _positive("payload.gravity", p.gravity)
    _require(q.rotor_layout in ("x", "+"), "quadrotor.rotor_layout", q.rotor_layout, "'x' or '+'")
    _positive("quadrotor.moment_arm", q.moment_arm)
    _positive("quadrotor.yaw_coefficient", q.yaw_coefficient)
    _positive("quadrotor.f_max", q.f_max)
    _nonnegative("quadrotor.motor_time_constant", q.motor_time_constant)
    _require(
        isinstance(a.num_quadrotors, int) and a.num_quadrotors >= 1,
        "attachments.num_quadrotors", a.num_quadrotors, "an integer >= 1",
    )
    _require(a.layout in ("ring", "explicit"), "attachments.layout", a.layout,
             "'ring' or 'explicit'")
    if a.layout == "ring":
        _positive("attachments.radius", a.radius)
    else:
        _require(
            len(a.points) == a.num_quadrotors, "attachments.points", a.points,
            f"exactly num_quadrotors = {a.num_quadrotors} pairs (d_i, alpha_i)",
        )
        for k, pt in enumerate(a.points):
            _require(len(pt) == 2, f"attachments.points[{k}]", pt, "a pair (d_i m, alpha_i rad)")
            _nonnegative(f"attachments.points[{k}].d", pt[0])
            _require(-np.pi - 1e-9 <= pt[1] <= np.pi + 1e-9, f"attachments.points[{k}].alpha",
                     pt[1], "[-pi, pi] rad")
    _nonnegative("attachments.perturbation_radius", a.perturbation_radius)
    lift = 4 * q.f_max * a.num_quadrotors
    weight = p.mass * p.gravity * (1 + cfg.disturbances.mass_error)
    _require(
        lift > weight, "quadrotor.f_max", q.f_max,
        f"total thrust 4 * N * f_max > m g (1 + mass_error) = {weight:.3f} N; "
        f"with N = {a.num_quadrotors} that is f_max > {weight / (4 * a.num_quadrotors):.4f} N",
    )
    for name in ("kp", "kv", "kR", "kw"):
        _positive(f"gains.{name}", getattr(cfg.gains, name))
    _require(cfg.allocation.method in ("analytic", "qp"), "allocation.method",
             cfg.allocation.method, "'analytic' or 'qp'")
    _positive("sim.control_dt", cfg.sim.control_dt)
    _require(isinstance(cfg.sim.physics_substeps, int) and cfg.sim.physics_substeps >= 1,
             "sim.physics_substeps", cfg.sim.physics_substeps, "an integer >= 1")
    _require(isinstance(cfg.sim.max_steps, int) and cfg.sim.max_steps >= 1,
             "sim.max_steps", cfg.sim.max_steps, "an integer >= 1")
    for f in fields(cfg.noise):
        _nonnegative(f"noise.{f.name}", getattr(cfg.noise, f.name))
    dist = cfg.disturbances
    _require(0 <= dist.mass_error < 1, "disturbances.mass_error", dist.mass_error, "[0, 1)")
    _require(0 <= dist.inertia_error < 1, "disturbances.inertia_error", dist.inertia_error,
             "[0, 1)")
    _nonnegative("disturbances.com_offset", dist.com_offset)
    _nonnegative("disturbances.gust_std", dist.gust_std)
    _positive("disturbances.gust_time_constant", dist.gust_time_constant)
    _positive("reference.period", cfg.reference.period)
    _nonnegative("reference.scale", cfg.reference.scale)
    _nonnegative("initial.position_error", cfg.initial.position_error)
    _require(0 <= cfg.initial.attitude_error < np.pi / 2, "initial.attitude_error",
             cfg.initial.attitude_error, "[0, pi/2) rad")
    _validate_env(cfg.env)
    return cfg


def _validate_env(e: EnvConfig) -> None:
    _require(e.action_mode in ("thrust", "residual"), "env.action_mode", e.action_mode,
             "'thrust' or 'residual'")
    _nonnegative("env.residual_scale", e.residual_scale)
    for name in ("alive_bonus", "position_weight", "attitude_weight", "effort_weight",
                 "termination_penalty"):
        _nonnegative(f"env.{name}", getattr(e, name))
    _require(math.isfinite(e.ground_z), "env.ground_z", e.ground_z, "a finite number, m")
    _require(0 < e.tilt_limit <= np.pi, "env.tilt_limit", e.tilt_limit, "(0, pi] rad")
    _positive("env.tube_radius", e.tube_radius)
    _require(e.nonfinite_action in ("raise", "replace"), "env.nonfinite_action",
             e.nonfinite_action, "'raise' or 'replace'")


def _check_finite(node: object, prefix: str) -> None:
    if is_dataclass(node):
        for f in fields(node):
            child = getattr(node, f.name)
            _check_finite(child, f"{prefix}{f.name}." if is_dataclass(child) else prefix + f.name)
        return
    values = node if isinstance(node, tuple) else (node,)
    for v in np.ravel(np.asarray(values, dtype=object)):
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"{prefix} = {node!r} is invalid; allowed: finite numbers (no NaN)")


