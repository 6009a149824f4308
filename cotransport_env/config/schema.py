"""The configuration schema: typed, frozen dataclasses, one per section of a scenario YAML.

Every field carries a comment with its unit and meaning (the training commands turn these into
their help texts).  Loading, overrides and YAML live in :mod:`cotransport_env.config`, the allowed
range of every value in :mod:`.validation`; this module imports neither, so every
layer of the package may name these types.
"""

from __future__ import annotations

from dataclasses import dataclass, field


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
    moment_arm: float = 0.1414  # m, r of eq. (1); source: data/configs/paper_8quad.yaml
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
    # Draw order per episode (sim.layouts.draw_attachments): the layout (random, or the nominal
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
    physics_substeps: int = 5  # RK4 steps per control period (2 ms each), 1 to
    # validation.MAX_PHYSICS_SUBSTEPS (1000)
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
    inertia_error: float = 0.0  # relative, per diagonal entry, redrawn until a body can have it
    com_offset: float = 0.0  # m, true CoM offset, in the x-y plane, drawn as com_offset_mode says
    com_offset_mode: str = "disc"  # "disc": uniform in the disc of radius com_offset; "circle":
    # at exactly com_offset in a uniform direction (a constant torque m g com_offset)
    wind_force: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N, constant, inertial, at the CoM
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

    position_error: float = 0.0  # m, radius of the initial position error (see the mode)
    # "sphere": the error is exactly position_error long, in a uniform direction; "ball":
    # uniform in the ball of that radius (the paper's "up to 0.1 m" read literally)
    position_error_mode: str = "sphere"
    attitude_error: float = 0.0  # rad, initial tilt about a random horizontal axis


@dataclass(frozen=True)
class EnvConfig:
    """The RL task on top of the simulator (``cotransport_env.envs.outcome`` has the formulas)."""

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


def broken_triangle_inequality(J: tuple[float, float, float]) -> str | None:
    """The first triangle inequality that the principal moments ``J = (J_x, J_y, J_z)``
    (kg m^2) break, as text with the numbers (``"J_x + J_y >= J_z (here 0.1 + 0.1 < 0.34)"``),
    or None when all three hold.

    Every rigid body's principal moments obey them: ``J_x + J_y - J_z = 2 int z^2 dm >= 0``
    (body axes), and so on; equality is a body flat in that plane.  MuJoCo refuses a body that
    breaks one.
    """
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        if not J[i] + J[j] >= J[k]:
            return (f"J_{'xyz'[i]} + J_{'xyz'[j]} >= J_{'xyz'[k]} "
                    f"(here {J[i]:g} + {J[j]:g} < {J[k]:g})")
    return None


def hover_thrust(cfg: Config) -> float:
    """Nominal per-rotor hover thrust ``m g / (4 N)``, N (what every robot can compute).

    Here, beside the schema it reads, so that the compiled modules that need it (the reward's
    effort term in ``envs.outcome``) do not import the simulator: a kernel module's cache
    folder follows everything it imports (``cotransport_env.jit``)."""
    return cfg.payload.mass * cfg.payload.gravity / (4 * cfg.attachments.num_quadrotors)
