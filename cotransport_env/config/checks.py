"""Validation of a :class:`cotransport_env.config.Config`: every value against its allowed
range (:mod:`cotransport_env.config.validation`), with errors that name the field
(``payload.mass``) and that range.

Some ranges depend on the world the config describes: a reference must be flyable (its nominal
tilt, from :mod:`cotransport_env.trajectory.references`) and no episode may start touching a box
(:mod:`cotransport_env.planning.obstacles`).  Those modules are below this one (they take arrays and
never read a config) but load SciPy and Numba, so they are imported where those checks run,
not with this module: ``import cotransport_env.config`` (a command's ``--help``) stays light.
"""

from __future__ import annotations

import functools
import math
from dataclasses import fields, is_dataclass
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from cotransport_env.config.schema import broken_triangle_inequality
from cotransport_env.config.validation import (
    COINCIDENT_POINTS,
    COM_OFFSET_MODES,
    LAYOUTS,
    MAX_EPISODE_SECONDS,
    MAX_OBSTACLES,
    MAX_PHYSICS_SUBSTEPS,
    MAX_QUADROTORS,
    MAX_STEPS,
    MIN_PERIOD_STEPS,
    POSITION_ERROR_MODES,
    TIMED_REFERENCES,
    ConfigError,
    qp_solvers,
    reference_names,
    shown,
)

if TYPE_CHECKING:
    from cotransport_env.config.schema import AttachmentConfig, Config, EnvConfig

SAMPLES_PER_SEGMENT = 64
"""Samples per polynomial segment when checking a reference's acceleration (segments are
1/16 lap; the sampled maximum is within about 1e-3 relative of the true one)."""


def _require(ok: bool, name: str, value: object, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{name} = {shown(value)} is invalid; allowed: {allowed}")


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
    broken = broken_triangle_inequality(p.inertia)
    _require(broken is None, "payload.inertia", p.inertia,
             "principal moments a rigid body can have (J_x + J_y >= J_z, J_y + J_z >= J_x, "
             f"J_z + J_x >= J_y); these break {broken}")
    _positive("payload.gravity", p.gravity)
    _nonnegative("payload.disc_thickness", p.disc_thickness)
    _nonnegative("payload.disc_margin", p.disc_margin)
    _require(q.rotor_layout in ("x", "+"), "quadrotor.rotor_layout", q.rotor_layout, "'x' or '+'")
    _positive("quadrotor.moment_arm", q.moment_arm)
    _positive("quadrotor.yaw_coefficient", q.yaw_coefficient)
    _positive("quadrotor.f_max", q.f_max)
    _nonnegative("quadrotor.motor_time_constant", q.motor_time_constant)
    _require(
        isinstance(a.num_quadrotors, int) and 1 <= a.num_quadrotors <= MAX_QUADROTORS,
        "attachments.num_quadrotors", a.num_quadrotors, f"an integer in [1, {MAX_QUADROTORS}]",
    )
    _validate_layout(a)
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
    _require(cfg.allocation.solver in qp_solvers(), "allocation.solver",
             cfg.allocation.solver, f"an installed qpsolvers solver, one of "
             f"{sorted(qp_solvers())}")
    _validate_sim(cfg)
    for f in fields(cfg.noise):
        _nonnegative(f"noise.{f.name}", getattr(cfg.noise, f.name))
    dist = cfg.disturbances
    _require(0 <= dist.mass_error < 1, "disturbances.mass_error", dist.mass_error, "[0, 1)")
    _require(0 <= dist.inertia_error < 1, "disturbances.inertia_error", dist.inertia_error,
             "[0, 1)")
    _nonnegative("disturbances.com_offset", dist.com_offset)
    _require(dist.com_offset_mode in COM_OFFSET_MODES, "disturbances.com_offset_mode",
             dist.com_offset_mode, " or ".join(repr(k) for k in COM_OFFSET_MODES))
    _nonnegative("disturbances.gust_std", dist.gust_std)
    _positive("disturbances.gust_time_constant", dist.gust_time_constant)
    _nonnegative("initial.position_error", cfg.initial.position_error)
    _require(cfg.initial.position_error_mode in POSITION_ERROR_MODES,
             "initial.position_error_mode", cfg.initial.position_error_mode,
             " or ".join(repr(k) for k in POSITION_ERROR_MODES))
    _require(0 <= cfg.initial.attitude_error < np.pi / 2, "initial.attitude_error",
             cfg.initial.attitude_error, "[0, pi/2) rad")
    _validate_env(cfg.env)
    _validate_reference(cfg)
    _validate_obstacles(cfg.obstacles)
    _validate_start(cfg)
    return cfg


def _validate_obstacles(boxes: tuple) -> None:
    """At most :data:`MAX_OBSTACLES` boxes, each with finite corners (m) and ``min < max`` in
    each of x, y, z."""
    _require(len(boxes) <= MAX_OBSTACLES, "obstacles", f"{len(boxes)} boxes",
             f"at most {MAX_OBSTACLES} boxes")
    for k, box in enumerate(boxes):
        for end in ("min", "max"):
            corner = getattr(box, end)
            _require(len(corner) == 3 and all(math.isfinite(v) for v in corner),
                     f"obstacles[{k}].{end}", corner, "three finite numbers (x, y, z), m")
        for axis, name in enumerate("xyz"):
            _require(box.min[axis] < box.max[axis], f"obstacles[{k}].max", box.max,
                     f"greater than obstacles[{k}].min = {box.min} in every axis "
                     f"(not in {name})")


def _validate_layout(a: AttachmentConfig) -> None:
    """The layout and its per-episode draws (``config.AttachmentConfig``)."""
    _require(a.layout in LAYOUTS, "attachments.layout", a.layout,
             " or ".join(repr(k) for k in LAYOUTS))
    if a.layout == "explicit":
        _validate_points(a.points, a.num_quadrotors)
    else:
        _require(not a.points, "attachments.points", a.points,
                 f"no points with layout {a.layout!r} (points are for layout 'explicit')")
    if a.layout == "ring":
        _positive("attachments.radius", a.radius)
    spread = a.radius_spread
    _require(len(spread) in (0, 2), "attachments.radius_spread", spread,
             "[] (none) or [min, max] in m")
    if spread:
        _require(0 <= spread[0] <= spread[1] and spread[1] > 0, "attachments.radius_spread",
                 spread, "[min, max] m with 0 <= min <= max and max > 0")
    _require(a.layout != "random" or bool(spread), "attachments.radius_spread", spread,
             "[min, max] m, required with layout 'random' (the range of every d_i)")
    _require(a.layout != "explicit" or not spread, "attachments.radius_spread", spread,
             "[] with layout 'explicit' (the points give every d_i; use 'ring' or 'random')")
    _require(0 <= a.angle_jitter <= np.pi, "attachments.angle_jitter", a.angle_jitter,
             "[0, pi] rad")
    _require(a.layout != "random" or a.angle_jitter == 0, "attachments.angle_jitter",
             a.angle_jitter, "0 with layout 'random' (its angles are uniform already)")
    _require(0 < a.random_hover_limit <= 1, "attachments.random_hover_limit",
             a.random_hover_limit, "(0, 1], a fraction of f_max")
    _nonnegative("attachments.perturbation_radius", a.perturbation_radius)


def _validate_start(cfg: Config) -> None:
    """No episode may start touching a box (it would end at its first step with
    ``"collision"``): the assembly's disc (``obstacles.assembly_disc``, which already holds the
    attachment perturbation and the centre-of-mass offset) at the reference's start, tilted by
    the nominal tilt there plus ``initial.attitude_error``, must be more than
    ``initial.position_error`` from every box, since the reset moves the start by exactly that
    distance in a uniform direction (``sim.simulator``).  The clearance is the one the
    environments test each step (``obstacles.disc_distance``, conservative when tilted)."""
    if not cfg.obstacles:
        return
    from cotransport_env.planning.obstacles import assembly_disc, config_corners, disc_distance

    start, acc = _reference_start(cfg.reference)
    tilt = min(_max_tilt(acc[None], cfg.payload.gravity) + cfg.initial.attitude_error,
               np.pi / 2)
    radius, thickness = assembly_disc(cfg)
    axis = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    clear = disc_distance(start, config_corners(cfg), radius, thickness, axes=axis)
    error = cfg.initial.position_error
    for k, box in enumerate(cfg.obstacles):
        _require(clear[k] > error, f"obstacles[{k}]", {"min": box.min, "max": box.max},
                 f"a box clear of every start: more than initial.position_error = {error:g} m "
                 f"from the assembly's disc at the reference's start "
                 f"{np.round(start, 4).tolist()} m (disc radius {radius:.4g} m, thickness "
                 f"{thickness:.4g} m, tilt up to {tilt:.4g} rad); its clearance is "
                 f"{clear[k]:.4g} m{' (the disc touches or overlaps it)' if clear[k] <= 0 else ''}"
                 f", so episodes would start in collision")


@functools.lru_cache(maxsize=64)
def _reference_start(ref: object) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) m and acceleration (3,) m/s^2 of a reference at t = 0 (inertial, z down),
    where every episode starts (before its initial error)."""
    from cotransport_env.trajectory.references import reference_from_config

    d = reference_from_config(ref, ref.period).derivatives(0.0, 2)
    return d[0, :3], d[2, :3]


def _validate_points(points: tuple, num_quadrotors: int) -> None:
    _require(len(points) == num_quadrotors, "attachments.points", points,
             f"exactly num_quadrotors = {num_quadrotors} pairs (d_i, alpha_i)")
    for k, pt in enumerate(points):
        _require(len(pt) == 2, f"attachments.points[{k}]", pt, "a pair (d_i m, alpha_i rad)")
        _nonnegative(f"attachments.points[{k}].d", pt[0])
        _require(-np.pi - 1e-9 <= pt[1] <= np.pi + 1e-9, f"attachments.points[{k}].alpha",
                 pt[1], "[-pi, pi] rad")
    # Compared as positions: (0, a) is the centre for every a, and alpha = -pi is alpha = pi.
    xy = np.array([(d * np.cos(al), d * np.sin(al)) for d, al in points]).reshape(-1, 2)
    gap = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.diag(np.full(len(xy), np.inf))
    i, j = np.unravel_index(np.argmin(gap), gap.shape) if len(xy) > 1 else (0, 0)
    _require(len(xy) < 2 or gap[i, j] > COINCIDENT_POINTS, f"attachments.points[{max(i, j)}]",
             points[max(i, j)], f"a point at least {COINCIDENT_POINTS:g} m from every other "
             f"(it coincides with attachments.points[{min(i, j)}] = {points[min(i, j)]})")


def _validate_sim(cfg: Config) -> None:
    sim = cfg.sim
    _positive("sim.control_dt", sim.control_dt)
    _require(isinstance(sim.physics_substeps, int)
             and 1 <= sim.physics_substeps <= MAX_PHYSICS_SUBSTEPS, "sim.physics_substeps",
             sim.physics_substeps, f"an integer in [1, {MAX_PHYSICS_SUBSTEPS}]")
    _require(isinstance(sim.max_steps, int) and 1 <= sim.max_steps <= MAX_STEPS,
             "sim.max_steps", sim.max_steps, f"an integer in [1, {MAX_STEPS}]")
    duration = sim.max_steps * sim.control_dt
    _require(duration <= MAX_EPISODE_SECONDS, "sim.max_steps", sim.max_steps,
             f"max_steps * control_dt <= {MAX_EPISODE_SECONDS:g} s (here {duration:g} s); with "
             f"control_dt = {sim.control_dt:g} s that is max_steps <= "
             f"{math.floor(MAX_EPISODE_SECONDS / sim.control_dt + 1e-9)}")


def _validate_reference(cfg: Config) -> None:
    """The reference must be one the robots can follow at all (Sec. III, flatness): its nominal
    body z axis ``b3 = (g e3 - acc) / |g e3 - acc|`` must tilt less than ``env.tilt_limit``
    (or perfect tracking ends the episode) and less than pi/2, where the zero-body-z-rate yaw
    (``sim.broadcast``) is undefined and its integration fails; and it must be resolved at the
    control rate (:data:`MIN_PERIOD_STEPS`).  The nominal thrust is not bounded here: a
    reference beyond the robots' wrench bounds is a scenario the paper studies (Sec. IV; its
    hand-picked Fig. 5 times violate them and Algorithm 1 repairs them)."""
    ref = cfg.reference
    names = reference_names()
    _require(ref.name in names, "reference.name", ref.name, f"one of {list(names)}")
    _positive("reference.period", ref.period)
    _nonnegative("reference.scale", ref.scale)
    if ref.name == "hover":
        return
    if ref.name == "random":  # speed and acceleration bounded by construction (random_course)
        _require(isinstance(ref.seed, int) and ref.seed >= 0, "reference.seed", ref.seed,
                 "an integer >= 0")
        return
    timed = ref.name in TIMED_REFERENCES
    if timed:
        fastest = MIN_PERIOD_STEPS * cfg.sim.control_dt
        _require(ref.period >= fastest, "reference.period", ref.period,
                 f">= {MIN_PERIOD_STEPS} control_dt = {fastest:g} s, so that the reference's "
                 f"fastest harmonic spans >= 10 control steps")
    acc1 = _unit_period_acceleration(ref.name, ref.scale, ref.height)
    period = ref.period if timed else 1.0
    tilt_max = min(cfg.env.tilt_limit, np.pi / 2)
    tilt = _max_tilt(acc1 / period**2, cfg.payload.gravity)
    if tilt < tilt_max:
        return
    demand = (f"tilts the body z axis up to {tilt:.4g} rad, and the largest allowed is "
              f"min(env.tilt_limit, pi/2) = {tilt_max:.4g} rad")
    if not timed:
        _require(False, "reference.name", ref.name, f"a course these robots can fly; this one "
                 f"{demand}")
    slowest = _slowest_period(acc1, cfg.payload.gravity, tilt_max)
    _require(False, "reference.period", ref.period,
             f">= {slowest:.4g} s for this {ref.name} (scale {ref.scale:g} m, height "
             f"{ref.height:g} m); at {ref.period:g} s its nominal attitude {demand}")


@functools.lru_cache(maxsize=64)
def _unit_period_acceleration(name: str, scale: float, height: float) -> np.ndarray:
    """Reference acceleration (n, 3), m/s^2, sampled densely over two laps (or legs) flown at
    ``period = 1 s``, the ramps in and out included; a timed reference's time is ``t / period``
    throughout (phase and smoothstep), so at period ``P`` it is this divided by ``P**2``.
    For a stored course: its own acceleration (``scale``, ``period``, ``height`` unused)."""
    from cotransport_env.trajectory.references import reference_from_config

    ref = SimpleNamespace(name=name, scale=scale, period=1.0, height=height)
    traj = reference_from_config(ref, 2.0)
    u = np.linspace(0.0, 1.0, SAMPLES_PER_SEGMENT + 1)
    t = (traj.breaks[:-1, None] + traj.durations[:, None] * u).ravel()
    return traj.derivatives(t, 2)[2, :, :3]


def _max_tilt(acc: np.ndarray, gravity: float) -> float:
    """Largest nominal tilt ``angle(b3, e3)`` (rad) along ``acc`` (n, 3), m/s^2."""
    u = -acc
    u[:, 2] += gravity
    cos = u[:, 2] / np.maximum(np.linalg.norm(u, axis=-1), 1e-300)
    return float(np.arccos(np.clip(cos, -1.0, 1.0)).max())


def _slowest_period(acc1: np.ndarray, gravity: float, tilt_max: float) -> float:
    """Smallest period (s) at which ``acc1 / period**2`` tilts less than ``tilt_max``
    (bisection on ``1 / period**2``; the tilt grows with it for the shapes we ship)."""
    lo, hi = 0.0, 1.0
    while _max_tilt(acc1 * hi, gravity) < tilt_max:
        lo, hi = hi, 2 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _max_tilt(acc1 * mid, gravity) < tilt_max else (lo, mid)
    return float(1 / np.sqrt(lo)) if lo > 0 else math.inf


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
