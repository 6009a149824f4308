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
the integral base reaches under a constant disturbance); :func:`make_features` builds one by
name (:data:`FEATURE_KINDS`).  The policy that uses them: ``baselines.residual``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.observation import OBS_SLICES, split_observation
from cotransport_env.control.policy import RobotRows
from cotransport_env.control.se3 import se3_from_observation

SCALES = (0.05, 0.1, 0.1, 0.01, 0.1, 0.02)  # e_p, e_v, I_p, e_R, e_w, I_R (table above)
IP_LIMIT, IR_LIMIT = 0.5, 0.2  # m s, s: anti-windup clamps of the integrals
ARM_SCALE = 0.5  # m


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


FEATURE_KINDS = ("own", "gated", "equilibrium")


def make_features(kind: str, controller: DistributedWrenchController, dt: float,
                  base: object | None = None) -> OwnErrorFeatures:
    """The feature map ``kind`` (one of :data:`FEATURE_KINDS`); ``base``: the controller the
    residual is added to (used by ``"equilibrium"``)."""
    if kind not in FEATURE_KINDS:
        raise ValueError(f"features {kind!r}; allowed: {FEATURE_KINDS}")
    if kind == "equilibrium":
        return EquilibriumFeatures(controller, dt, base=base)
    return (OwnErrorFeatures if kind == "own" else GatedErrorFeatures)(controller, dt)
