"""The paper's distributed controller with integral action on position and attitude.

The analytic baseline a control engineer tries first against the structural steady offset of
NOTES.md (unbalanced band-edge torques outside Assumption 1, mass error, wind).  Each robot runs
the SE(3) law of eqs. (7)-(10) on its own observation, with two extra terms, and allocates its
1/N share by eqs. (11)-(25) exactly as :class:`DistributedWrenchController` does:

- position: ``F_des = -k_p e_p - k_v e_v - k_ip I_p - m g e3 + m acc``, ``I_p = int e_p dt``
  (implemented by handing eq. (7) the shifted error ``e_p + (k_ip / k_p) I_p``, so the desired
  attitude of eq. (9) tilts with the integral force);
- attitude: ``tau = tau_eq8 - k_iR I_R``, ``I_R = int e_R dt`` (body frame).

Still decentralised: robot ``i`` integrates only the errors it computes from its own (noisy)
observations; no robot sees another's integrator.  Anti-windup: each integral is clamped per
axis so that ``|k_ip I_p| <= force_limit`` and ``|k_iR I_R| <= torque_limit``.

Near saturation (``saturation_gain`` above 1): each robot multiplies the attitude gains
``k_R``, ``k_w`` of eq. (8) by ``1 + (saturation_gain - 1) g``, with ``g`` the
:func:`saturation_gate` of its own observation (0 below 91 % of f_max at nominal hover, 1 from
92 % on).  Beside the stress suite's saturated teams (N = 5, 6, 7 at 93.8-94.7 % hover) twice
the attitude gains cut the tuned integral's mean error by 6-45 mm with no more terminations.

Per-robot internal state: one integrator pair per robot.  ``act`` takes the dict
``{agent: obs}`` of all agents (state kept per agent name) or observations (..., OBS_DIM) with
one robot per row (state kept per row, so the rows must be the same robots in the same order on
every call of an episode); ``thrusts_and_fallback`` takes the array form.  Call :meth:`reset`
(all rows) or :meth:`reset` with a boolean ``mask`` (some rows) when episodes start.  Calling it
one robot at a time raises ``ValueError`` (``cotransport_env.control.policy.RobotRows``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cotransport_env.config import Config
from cotransport_env.control.allocation import allocate
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.observation import OBS_SLICES, split_observation
from cotransport_env.control.policy import AgentObs, RobotRows, thrust_to_action
from cotransport_env.control.se3 import se3_from_observation

SATURATION_GATE = (0.91, 0.92)  # nominal hover thrust / f_max where the gate starts and is full
SATURATION_ATTITUDE_GAIN = 2.0  # the scheduled attitude gains' factor at full gate
VERTICAL_GAIN_BAND = (0.80, 0.88)
"""Nominal hover fractions over which ``kip_z`` fades back to ``kip`` (full below, none
above): a team near saturation has no collective thrust to spare for a faster vertical
integral (beside the stress suite's saturated teams, N = 5-7 at 93-95 % hover and N = 6 at
91 %, ``kip_z`` 8 undid the scheduled base's gain there)."""


def saturation_gate(obs: np.ndarray, f_max: float, gravity: float,
                    band: tuple[float, float] = SATURATION_GATE) -> np.ndarray:
    """How near saturation a robot's team is, (...) in [0, 1], from its own observations
    (..., OBS_DIM): its nominal hover fraction ``h = m g / (4 N f_max)`` (nominal mass ``m``,
    team size ``N``; every rotor's share of a level hover) mapped linearly from 0 at
    ``band[0]`` to 1 at ``band[1]``.  ``f_max`` in N, ``gravity`` in m/s^2."""
    o = split_observation(np.asarray(obs, float))
    return band_gate(nominal_hover_fraction(o, f_max, gravity), band)


def nominal_hover_fraction(o: dict, f_max: float, gravity: float) -> np.ndarray:
    """(...) the nominal hover fraction ``m g / (4 N f_max)`` of split observations ``o``
    (``split_observation``)."""
    return o["mass"] * gravity / (4.0 * np.maximum(o["num_quadrotors"], 1.0) * f_max)


def band_gate(h: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    """``h`` mapped linearly from 0 at ``band[0]`` to 1 at ``band[1]``, clipped to [0, 1]."""
    lo, hi = band
    return np.clip((h - lo) / (hi - lo), 0.0, 1.0)


OPTIONAL_GAINS = frozenset({"kip_z"})
CLAMPS = frozenset({"force_limit", "torque_limit"})
"""The fields that are clamps (N, N m): 0 is allowed, as integral action off."""
"""``IntegralGains`` fields that records and YAML files may leave out (added later)."""


@dataclass
class IntegralGains:
    """Integral gains on the total wrench and their anti-windup limits, each a finite number
    > 0 (``ValueError`` naming the field otherwise).

    Attributes:
        kip: N/(m s), position integral gain (Routh bound for the default loop: kip < kp kv / m).
        kiR: N m/s, attitude integral gain (Routh bound: kiR < kR kw / J).
        force_limit: N, largest integral force per inertial axis.
        torque_limit: N m, largest integral torque per body axis.
        kip_z: N/(m s), the position integral gain of the vertical (inertial z) axis, or None
            for ``kip``.  A residual on top of this base adds its own stiffness, most along z (the
            collective thrust), and the integral then settles that many times slower
            (``cotransport_env/data/models/README.md``, ``residual_stress``); a larger vertical gain
            restores it. Faded back to ``kip`` in teams near saturation
            (:data:`VERTICAL_GAIN_BAND`).
    """

    kip: float = 2.0
    kiR: float = 5.0
    force_limit: float = 2.0
    torque_limit: float = 0.3
    kip_z: float | None = None

    def __post_init__(self) -> None:
        # Gains come from files too (a model's residual_base record, a tuned-gains YAML): a
        # NaN force_limit loaded and flew out of the tube after 47 steps, and "1e400" was inf.
        # A clamp of 0 keeps its integrators at zero (the observer alone, baselines.observer);
        # a gain of 0 is no controller.
        for name, value in vars(self).items():
            if value is None and name in OPTIONAL_GAINS:
                continue
            low = name in CLAMPS
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) \
                    or not (0.0 <= float(value) if low else 0.0 < float(value)) \
                    or not float(value) < np.inf:
                raise ValueError(f"{name} = {value!r}; allowed: a finite number "
                                 f"{'>= 0' if low else '> 0'}")
            setattr(self, name, float(value))

    @property
    def position_gains(self) -> np.ndarray:
        """(3,) N/(m s): ``(kip, kip, kip_z)``, inertial axes."""
        return np.array([self.kip, self.kip, self.kip if self.kip_z is None else self.kip_z])


@dataclass
class IntegralWrenchController:
    """Eqs. (7)-(25) plus integral action, one integrator pair per robot row (see module).

    Attributes:
        base: the distributed controller (gains, rotor geometry, limits, gravity).
        integral: integral gains and clamps.
        dt: s, control period (time between calls).
        saturation_gain: factor on the attitude gains of a team at full
            :func:`saturation_gate` (1: none; see the module docstring).
    """

    base: DistributedWrenchController
    integral: IntegralGains = field(default_factory=IntegralGains)
    dt: float = 0.01
    saturation_gain: float = 1.0
    _ip: np.ndarray | None = field(default=None, repr=False)  # (..., 3) m s, inertial
    _iR: np.ndarray | None = field(default=None, repr=False)  # (..., 3) s, body
    rows: RobotRows = field(default_factory=RobotRows, init=False, repr=False)
    attitude_errors: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    """``(e_R, e_w)`` (..., 3) of the last :meth:`wrench` call: eqs. (9)-(10) against this
    controller's own desired attitude (tilted by the integral force), body frame."""
    last_wrench: np.ndarray | None = field(default=None, repr=False)
    """(..., 4) ``(f_z, tau)`` N and N m, body: the team wrench the last :meth:`wrench` call
    returned (with an observer on top, its corrected command)."""
    last_thrusts: np.ndarray | None = field(default=None, repr=False)
    """(..., 4) N: the rotor thrusts of the last :meth:`thrusts_and_fallback` call."""

    @classmethod
    def from_config(cls, cfg: Config, integral: IntegralGains | None = None,
                    saturation_gain: float = 1.0) -> IntegralWrenchController:
        """The controller of a scenario config, stepping at ``cfg.sim.control_dt``."""
        return cls(DistributedWrenchController.from_config(cfg), integral or IntegralGains(),
                   cfg.sim.control_dt, saturation_gain)

    @classmethod
    def from_env(cls, env: object) -> IntegralWrenchController:
        """The controller of an environment (anything with a ``config`` attribute)."""
        return cls.from_config(env.config)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero the integrators: all (``mask`` None, also forgets the batch shape) or the rows
        where the boolean ``mask`` (batch shape) is True."""
        self.rows.reset(mask)
        if mask is None or self._ip is None:
            self._ip = self._iR = None
            return
        self._ip[mask] = 0.0
        self._iR[mask] = 0.0

    @property
    def integrals(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Copies of ``(I_p, I_R)`` (..., 3) in m s and s, or None before the first call."""
        return None if self._ip is None else (self._ip.copy(), self._iR.copy())

    def position_gains(self, obs: np.ndarray) -> np.ndarray:
        """(..., 3) N/(m s): the position integral gains of each row, ``(kip, kip, kip_z)``
        with ``kip_z`` faded back to ``kip`` over :data:`VERTICAL_GAIN_BAND` of the row's own
        nominal hover fraction (:func:`nominal_hover_fraction`)."""
        b = self.base
        o = split_observation(np.asarray(obs, float))
        return self._position_gains(nominal_hover_fraction(o, b.f_max, b.gravity))

    def _position_gains(self, h: np.ndarray) -> np.ndarray:
        """:meth:`position_gains` at hover fractions ``h`` (...)."""
        ki = self.integral
        gains = np.broadcast_to(ki.position_gains, h.shape + (3,)).copy()
        if ki.kip_z is not None and ki.kip_z != ki.kip:
            gains[..., 2] = ki.kip_z + (ki.kip - ki.kip_z) * band_gate(h, VERTICAL_GAIN_BAND)
        return gains

    def wrench(self, obs: np.ndarray, bias: np.ndarray | None = None) -> np.ndarray:
        """Total desired wrench (..., 4) ``(f_z, tau)`` in N and N m, body frame, of each row's
        observation: eqs. (7)-(10) with the integral terms of the module docstring.  Advances
        the integrators by one control period (one state per row, see the module).

        ``bias`` (..., 6), optional: a wrench the team should cancel, ``(force (3) N,
        inertial; torque (3) N m, body)``; the force is taken off eq. (7)'s ``F_des`` (so the
        desired attitude tilts with it, as with the integral force), the torque off eq. (8)'s
        ``tau`` (``baselines.observer``)."""
        obs = np.asarray(obs, float)
        self.rows.check(obs)
        if self._ip is None:
            self._ip, self._iR = np.zeros(obs.shape[:-1] + (3,)), np.zeros(obs.shape[:-1] + (3,))
        ki, b = self.integral, self.base
        o = split_observation(obs)
        h = nominal_hover_fraction(o, b.f_max, b.gravity)  # constant per row, read by both
        kip = self._position_gains(h)
        self._ip = np.clip(self._ip + o["pos_error"] * self.dt,
                           -ki.force_limit / kip, ki.force_limit / kip)
        shifted = o["pos_error"] + (kip / b.gains.kp) * self._ip
        if bias is not None:  # F_des - b = -k_p (e_p + b / k_p) - ...
            shifted = shifted + bias[..., :3] / b.gains.kp
        cmd = se3_from_observation(o, b.gains, b.gravity, pos_error=shifted)
        e_R = np.nan_to_num(cmd.e_R)
        self.attitude_errors = (e_R, np.nan_to_num(cmd.e_w))
        self._iR = np.clip(self._iR + e_R * self.dt,
                           -ki.torque_limit / ki.kiR, ki.torque_limit / ki.kiR)
        wrench = cmd.wrench.copy()
        wrench[..., 1:] -= ki.kiR * self._iR
        if bias is not None:
            wrench[..., 1:] -= bias[..., 3:]
        if self.saturation_gain != 1.0:  # eq. (8)'s feedback terms, scaled per row
            extra = (self.saturation_gain - 1.0) * band_gate(h, SATURATION_GATE)
            wrench[..., 1:] -= extra[..., None] * (b.gains.kR * self.attitude_errors[0]
                                                   + b.gains.kw * self.attitude_errors[1])
        self.last_wrench = wrench
        return wrench

    def thrusts_and_fallback(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotor thrusts (..., 4) in N and allocation-fallback flags (...); advances the
        integrators by one control period."""
        obs = np.asarray(obs, float)
        wrench, b = self.wrench(obs), self.base
        d, cos_a, sin_a = np.moveaxis(obs[..., OBS_SLICES["attachment"]], -1, 0)
        N = obs[..., OBS_SLICES["num_quadrotors"]]
        alloc = allocate(wrench / N, d, np.arctan2(sin_a, cos_a), b.moment_arm,
                         b.yaw_coefficient, b.f_max, method=b.method, layout=b.rotor_layout,
                         solver=b.solver)
        self.last_thrusts = alloc.thrusts
        return alloc.thrusts, alloc.fallback

    def thrusts(self, obs: np.ndarray) -> np.ndarray:
        """Rotor thrusts (..., 4) in N (advances the integrators)."""
        return self.thrusts_and_fallback(obs)[0]

    def act(self, obs: np.ndarray | AgentObs) -> np.ndarray | dict[str, np.ndarray]:
        """Thrust-mode actions (..., 4) in [-1, 1] for observations (..., OBS_DIM), or
        ``{agent: action}`` for the dict of all agents (advances the integrators)."""
        return self.rows.act_per_agent(
            lambda rows: thrust_to_action(self.thrusts(rows), self.base.f_max), obs)
