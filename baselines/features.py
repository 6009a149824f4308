"""The residual's feature maps: what each robot computes from its own observation stream.

## Own errors and their integrals (:class:`OwnErrorFeatures`)
The memoryless observation shows only the current error, while the offsets to remove are
steady; so each robot integrates its own errors (no peer data), as an integral controller
would.  From the robot's observation and the controller's own SE(3) computation (eqs. 7-10):

| name | frame | scale (divided by) | meaning                                        |
|------|-------|--------------------|------------------------------------------------|
| e_p  | body  | 0.05 m             | ``R^T e_p``                                    |
| e_v  | body  | 0.1 m/s            | ``R^T e_v``                                    |
| I_p  | body  | 0.1 m s            | ``R^T int e_p dt`` (clamped to +-0.5 m s)      |
| e_R  | body  | 0.01               | eq. (9)                                        |
| e_w  | body  | 0.1 rad/s          | eq. (10)                                       |
| I_R  | body  | 0.02 s             | ``int e_R dt`` (clamped to +-0.2 s)            |

The 18 error features ``x`` are stacked with their products by the robot's own attachment
``(p_x, p_y) / 0.5 m`` (body frame, eq. 2): ``[x, x p_x, x p_y]``, 54 entries.  Every entry
vanishes with the errors; the actor (linear, or an MLP with tanh layers) has no biases, so the
residual is exactly zero when a robot's errors are (see ``train/ppo_residual.py``).

Two more maps in the same slots: :class:`GatedErrorFeatures` (gated by the robot's
low-passed own position error) and :class:`EquilibriumFeatures` (zero at the equilibrium that
the integral base reaches under a constant disturbance); and one wider map,
:class:`WrenchFeatures` (the equilibrium features, then the base's own command, estimate and
thrusts: :data:`WRENCH_FEATURE_DIM` entries); :func:`make_features` builds one by name
(:data:`FEATURE_KINDS`), :func:`feature_dim` gives its width.  The policy that uses them:
``baselines.residual``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.observation import OBS_SLICES, split_observation
from cotransport_env.control.policy import RobotRows
from cotransport_env.control.se3 import se3_from_observation

SCALES = (0.05, 0.1, 0.1, 0.01, 0.1, 0.02)  # e_p, e_v, I_p, e_R, e_w, I_R (table above)
IP_LIMIT, IR_LIMIT = 0.5, 0.2  # m s, s: anti-windup clamps of the integrals
ARM_SCALE = 0.5  # m
FEATURE_DIM = 3 * 3 * len(SCALES)
"""Entries of the error features: the 18 scaled parts and their products by ``(p_x, p_y)``."""


def to_body(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R^T v`` (..., 3): inertial vectors ``v`` (..., 3) in the body frame of the attitudes
    ``R`` (..., 3, 3) (body to inertial)."""
    return np.einsum("...ij,...j->...i", np.swapaxes(R, -1, -2), v)


def stack_features(parts: tuple[np.ndarray, ...], attachment: np.ndarray) -> np.ndarray:
    """The FEATURE_DIM features (..., 54) float32 of the module table.

    Args:
        parts: the six error parts (..., 3) each, in the table's order and frames, unscaled.
        attachment: (..., 3) the robot's own ``(d, cos alpha, sin alpha)`` (m, -, -).

    Returns:
        ``[x, x p_x, x p_y]`` with ``x`` the 18 parts divided by :data:`SCALES` and
        ``(p_x, p_y) = d (cos alpha, sin alpha) / ARM_SCALE``; a non-finite entry is 0.
    """
    x = np.concatenate([p / s for p, s in zip(parts, SCALES, strict=True)], -1)
    return attachment_products(x, attachment)


def attachment_products(x: np.ndarray, attachment: np.ndarray) -> np.ndarray:
    """``[x, x p_x, x p_y]`` (..., 3 k) float32 of entries ``x`` (..., k), with ``(p_x, p_y) =
    d (cos alpha, sin alpha) / ARM_SCALE`` of the robot's own ``attachment`` (..., 3)
    ``(d, cos alpha, sin alpha)`` (m, -, -); a non-finite entry is 0."""
    d, cos_a, sin_a = np.moveaxis(attachment, -1, 0)
    px, py = (d * cos_a / ARM_SCALE)[..., None], (d * sin_a / ARM_SCALE)[..., None]
    return np.nan_to_num(np.concatenate([x, x * px, x * py], -1)).astype(np.float32)


@dataclass
class OwnErrorFeatures:
    """Per-row error features with integrators (see the module table).

    Attributes:
        controller: supplies gains and gravity for e_R, e_w of eqs. (9)-(10).
        dt: s, control period (time between calls).
    """

    controller: DistributedWrenchController
    dt: float
    dim: ClassVar[int] = FEATURE_DIM  # entries per robot
    _ip: np.ndarray | None = field(default=None, repr=False)  # (..., 3) m s, inertial
    _iR: np.ndarray | None = field(default=None, repr=False)  # (..., 3) s, body
    rows: RobotRows = field(default_factory=RobotRows, init=False, repr=False)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero all integrators (``mask`` None, forgets the batch shape) or the masked rows."""
        self.rows.reset(mask)
        if mask is None or self._ip is None:
            self._ip = self._iR = None
            return
        self._ip[mask] = 0.0
        self._iR[mask] = 0.0

    @property
    def state(self) -> tuple:
        """Copies of the per-row state (to peek at features without advancing them)."""
        return tuple(None if a is None else a.copy() for a in (self._ip, self._iR))

    @state.setter
    def state(self, value: tuple) -> None:
        self._ip, self._iR = value

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Features (..., FEATURE_DIM) float32 of observations (..., OBS_DIM); advances the
        integrators by one control period."""
        o = split_observation(np.asarray(obs, float))
        self.rows.check(np.asarray(obs))
        shape = o["mass"].shape
        if self._ip is None:
            self._ip, self._iR = np.zeros(shape + (3,)), np.zeros(shape + (3,))
        c = self.controller
        cmd = se3_from_observation(o, c.gains, c.gravity)
        e_R, e_w = np.nan_to_num(cmd.e_R), np.nan_to_num(cmd.e_w)
        self._ip = np.clip(self._ip + o["pos_error"] * self.dt, -IP_LIMIT, IP_LIMIT)
        self._iR = np.clip(self._iR + e_R * self.dt, -IR_LIMIT, IR_LIMIT)
        R = o["rotation"]
        parts = (to_body(R, o["pos_error"]), to_body(R, o["vel_error"]), to_body(R, self._ip),
                 e_R, e_w, self._iR)
        return stack_features(parts, o["attachment"])


GATE_TIME, GATE_SCALE = 0.5, 0.02  # s, m: the gate's low-pass time constant and scale


@dataclass
class GatedErrorFeatures(OwnErrorFeatures):
    """:class:`OwnErrorFeatures` times a gate ``g = r^2 / (1 + r^2)``, ``r = |p| / GATE_SCALE``,
    with ``p`` the robot's own position error low-passed over ``GATE_TIME`` (first order,
    inertial frame, reset with the integrators).

    The gate keeps a linear residual from amplifying sensor noise where the base already holds
    the payload: at the integral controller's steady state (|e_p| a few mm, 2 cm position noise
    per robot of which about a tenth passes the filter) ``g`` is about 0.05, at the 0.1 m
    initial error or in strong wind it is above 0.9.  Still the robot's own stream only.
    """

    _pf: np.ndarray | None = field(default=None, repr=False)  # (..., 3) m, filtered e_p

    def reset(self, mask: np.ndarray | None = None) -> None:
        """As :meth:`OwnErrorFeatures.reset`, also for the filtered error."""
        if mask is None or self._pf is None:
            self._pf = None
        else:
            self._pf[mask] = 0.0
        super().reset(mask)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Gated features (..., FEATURE_DIM) float32; advances integrators and filter."""
        x = super().__call__(obs)
        e_p = np.asarray(obs, float)[..., OBS_SLICES["pos_error"]]
        if self._pf is None:
            self._pf = np.zeros(e_p.shape)
        self._pf = self._pf + (self.dt / GATE_TIME) * (np.nan_to_num(e_p) - self._pf)
        r2 = np.sum(self._pf ** 2, -1, keepdims=True) / GATE_SCALE ** 2
        return (x * (r2 / (1.0 + r2))).astype(np.float32)

    @property
    def state(self) -> tuple:
        """Copies of the per-row state (to peek at features without advancing them)."""
        return super().state + (None if self._pf is None else self._pf.copy(),)

    @state.setter
    def state(self, value: tuple) -> None:
        OwnErrorFeatures.state.fset(self, value[:2])
        self._pf = value[2]


LEAK_TIME = 2.0  # s: time constant of the leaky integrals of EquilibriumFeatures


@dataclass
class EquilibriumFeatures(OwnErrorFeatures):
    """Error features that vanish at the equilibrium the base's integral action reaches.

    Under a constant disturbance (wind, an unknown centre of mass) the integral base settles
    where its own errors are zero, with nonzero integrators and an attitude tilted by its
    integral force.  :class:`OwnErrorFeatures` do not vanish there: their ``I_p`` and ``I_R``
    hold the integrators' settled values and their ``e_R`` is measured against the plain
    controller's attitude, so a linear residual adds a constant that the base must fight.
    Here, in the slots of the module table:

    | slot | feature                                                                  |
    |------|--------------------------------------------------------------------------|
    | e_p, e_v | as :class:`OwnErrorFeatures` (zero at the equilibrium)               |
    | I_p  | leaky integral ``L' = e_p - L / LEAK_TIME`` of ``R^T``-rotated e_p (its  |
    |      | rate is the error, so it decays to zero wherever e_p does)               |
    | e_R, e_w | eqs. (9)-(10) against the base's own desired attitude (the integral  |
    |      | controller's ``attitude_errors``, tilted by its integral force)          |
    | I_R  | leaky integral of that e_R                                               |

    Same scales, same products by the attachment: FEATURE_DIM (54) entries, each zero where the
    base's errors are.  ``base``: the controller whose errors are used; it must have been
    stepped on the same observations first (``ResidualPolicy`` does so).  Without an
    integral base (the plain controller) e_R and e_w are those of eqs. (9)-(10).
    """

    base: object | None = None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Features (..., FEATURE_DIM) float32; advances the leaky integrals."""
        errors = getattr(self.base, "attitude_errors", None)
        o = split_observation(np.asarray(obs, float))
        self.rows.check(np.asarray(obs))
        shape = o["mass"].shape
        if self._ip is None:
            self._ip, self._iR = np.zeros(shape + (3,)), np.zeros(shape + (3,))
        if errors is None:
            c = self.controller
            cmd = se3_from_observation(o, c.gains, c.gravity)
            errors = (cmd.e_R, cmd.e_w)
        e_R, e_w = (np.nan_to_num(np.broadcast_to(e, shape + (3,))) for e in errors)
        R = o["rotation"]
        e_p = to_body(R, o["pos_error"])
        leak = self.dt / LEAK_TIME
        self._ip = self._ip * (1.0 - leak) + e_p * self.dt
        self._iR = self._iR * (1.0 - leak) + e_R * self.dt
        parts = (e_p, to_body(R, o["vel_error"]), self._ip, e_R, e_w, self._iR)
        return stack_features(parts, o["attachment"])


WRENCH_SCALES = (1.0, 0.5, 1.0, 0.5, 1.0, 0.5, 0.1)
"""Divisors of :class:`WrenchFeatures`' parts, in its table's order: N, N m, N, N m, N, N m, N."""
WRENCH_PARTS = 20  # entries of wrench_parts: 4 + 3 + 3 + 3 + 3 + 4


def wrench_parts(obs: np.ndarray, wrench: np.ndarray, estimate: np.ndarray,
                 integral: np.ndarray, thrusts: np.ndarray, gravity: float) -> np.ndarray:
    """The 20 scaled entries (..., 20) that :class:`WrenchFeatures` adds (before the products
    with the attachment), in its table's order.

    Args:
        obs: (..., OBS_DIM) the robot's observations (attitude, nominal m and N).
        wrench: (..., 4) ``(f_z, tau)`` N and N m, body: its base's commanded team wrench.
        estimate: (..., 6) its observer's ``d_hat``: force (3) N, inertial; torque (3) N m,
            body (zeros without an observer).
        integral: (..., 6) its integral terms ``(k_ip I_p, k_iR I_R)``: N, inertial; N m, body.
        thrusts: (..., 4) N, its base's rotor thrusts on this step.
        gravity: m/s^2.
    """
    o = split_observation(np.asarray(obs, float))
    R, m, n = o["rotation"], o["mass"][..., None], o["num_quadrotors"][..., None]
    wrench, estimate, integral = (np.asarray(v, float) for v in (wrench, estimate, integral))
    parts = (wrench[..., :1] - m * gravity, wrench[..., 1:],
             to_body(R, estimate[..., :3]), estimate[..., 3:],
             to_body(R, integral[..., :3]), integral[..., 3:],
             np.asarray(thrusts, float) - m * gravity / (4.0 * n))
    return np.concatenate([p / s for p, s in zip(parts, WRENCH_SCALES, strict=True)], -1)


@dataclass
class WrenchFeatures(EquilibriumFeatures):
    """The equilibrium features, then what the base itself commanded on this step, each scaled
    entry stacked with its products by the robot's own attachment as the error features are:
    ``[x_eq (54), y, y p_x, y p_y]``, :data:`WRENCH_FEATURE_DIM` (114) entries.

    | entries | name     | frame    | scale (divided by) | meaning                             |
    |---------|----------|----------|--------------------|-------------------------------------|
    | 0       | f_z      | body     | 1 N                | commanded collective thrust - m g   |
    | 1:4     | tau      | body     | 0.5 N m            | commanded torque                    |
    | 4:7     | d_F      | body     | 1 N                | ``R^T`` observer force estimate     |
    | 7:10    | d_tau    | body     | 0.5 N m            | observer torque estimate            |
    | 10:13   | I_F      | body     | 1 N                | ``R^T k_ip I_p``, integral force    |
    | 13:16   | I_tau    | body     | 0.5 N m            | ``k_iR I_R``, integral torque       |
    | 16:20   | f_b      | rotor    | 0.1 N              | base rotor thrusts - m g / (4 N)    |

    Why: the allocation teacher's label (``train.ppo.teacher``) is, for a fixed layout, close
    to linear in the team's commanded wrench and in its shortfall, which the robot's own
    command and estimate measure; the error features vanish with the errors, and the default
    actor fitted on them explains 0.10-0.28 of its variance on fresh layouts, on these
    0.38-0.58 (``benchmarks/bench_features.py``).  Unlike the error features these do not vanish at
    hover (the base's thrusts and its estimate hold the layout's static imbalance), so a
    zero actor is still the zero residual but a nonzero one acts at the equilibrium too.

    Flown (``train/ppo_residual.py --features wrench``, two seeds, ``models/README.md``,
    session 14): closer to the teacher in the layouts it survives, the same crashes, and on
    one seed a lost steady state in paper_robust; not the default.

    Still the robot's own stream only: the command, estimate, integrators and thrusts are the
    base's state of that robot's row, computed from its own observations (``base``: an
    integral or observer controller stepped on the same observations first, as
    ``ResidualPolicy`` does; its ``last_wrench`` and ``last_thrusts`` are read).
    """

    dim: ClassVar[int] = FEATURE_DIM + 3 * WRENCH_PARTS

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Features (..., WRENCH_FEATURE_DIM) float32; advances the leaky integrals."""
        x, b = super().__call__(obs), self.base
        shape = np.shape(obs)[:-1]
        estimate = getattr(b, "estimates", None)
        estimate = np.zeros(shape + (6,)) if estimate is None else estimate
        I_p, I_R = b.integrals
        integral = np.concatenate([b.position_gains(obs) * I_p, b.integral.kiR * I_R], -1)
        y = wrench_parts(obs, b.last_wrench, estimate, integral, b.last_thrusts,
                         self.controller.gravity)
        return np.concatenate([x, attachment_products(y, np.asarray(obs, float)
                                                      [..., OBS_SLICES["attachment"]])], -1)


WRENCH_FEATURE_DIM = WrenchFeatures.dim
FEATURE_KINDS = ("own", "gated", "equilibrium", "wrench")
_MAPS = {"own": OwnErrorFeatures, "gated": GatedErrorFeatures,
         "equilibrium": EquilibriumFeatures, "wrench": WrenchFeatures}


def feature_dim(kind: str) -> int:
    """Entries per robot of the feature map ``kind`` (one of :data:`FEATURE_KINDS`)."""
    if kind not in FEATURE_KINDS:
        raise ValueError(f"features {kind!r}; allowed: {FEATURE_KINDS}")
    return _MAPS[kind].dim


def make_features(kind: str, controller: DistributedWrenchController, dt: float,
                  base: object | None = None) -> OwnErrorFeatures:
    """The feature map ``kind`` (one of :data:`FEATURE_KINDS`); ``base``: the controller the
    residual is added to (used by ``"equilibrium"`` and ``"wrench"``; the latter needs an
    integral or observer base, whose command and thrusts it reads)."""
    feature_dim(kind)
    if kind == "wrench" and not hasattr(base, "integrals"):
        raise ValueError("features 'wrench' read the base's own command, integrators and "
                         "thrusts; allowed: an integral or observer base (not the plain "
                         "controller)")
    if kind in ("equilibrium", "wrench"):
        return _MAPS[kind](controller, dt, base=base)
    return _MAPS[kind](controller, dt)
