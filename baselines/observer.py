"""A decentralised wrench observer on top of the integral controller (issue 29, item 1).

The field's analytic answer to disturbances on multirotors is to measure them: incremental
nonlinear dynamic inversion (INDI; E. J. J. Smeur, G. C. H. E. de Croon and Q. Chu, "Cascaded
incremental nonlinear dynamic inversion for MAV disturbance rejection", Control Engineering
Practice 73, 2018) and nonlinear disturbance observers (NDOB; W.-H. Chen, "Disturbance
observer based control for nonlinear systems", IEEE/ASME Trans. Mechatronics 9(4), 2004) both
compare the measured acceleration with the one the applied input explains and feed the
difference back.  Here the plant is the rigid assembly of eqs. (3)-(6), which every robot
observes, so each robot can estimate the whole team's wrench shortfall from its own stream.

## Equations (robot ``i``, control period ``dt``, step ``k``)
Nominal model with an unknown wrench ``d = (d_F, d_tau)`` (force inertial, torque body)::

    m dv = m g e3 - f R e3 + d_F,        J dw = tau - w x (J w) + d_tau.

From two consecutive observations of its own (:func:`measured_disturbance`)::

    a     = (e_v[k] - e_v[k-1]) / dt + (acc_ref[k] + acc_ref[k-1]) / 2   (the reference's
            velocity change by the trapezoid rule: the observation carries no reference velocity)
    r_F   = m a - m g e3 + f[k-1] (R[k-1] e3 + R[k] e3) / 2
    r_tau = J (w[k] - w[k-1]) / dt + wm x (J wm) - tau[k-1],      wm = (w[k] + w[k-1]) / 2

with ``(f, tau)[k-1]`` the team wrench the robot itself commanded at ``k-1`` (eqs. 7-10 with
the integral terms and its correction).  The estimate is a first-order low-pass of ``r`` with a
leak (:func:`observer_step`)::

    d_hat[k] = clip(d_hat[k-1] + l (r[k] - d_hat[k-1]) - lam dt d_hat[k-1], +-limit),
    l = 1 - exp(-2 pi f_c dt),

and the robot commands eq. (7) with ``F_des - d_hat_F`` (the desired attitude tilts with it)
and eq. (8) with ``tau - d_hat_tau``, then allocates its 1/N share by eqs. (11)-(25) as the
paper's controller does.  Below the observer, the integral controller of
:mod:`baselines.integral` keeps its integrators (the tuned rows use the tuned gains).

## Why the prototype's estimates grew, and the leak
Write ``c_i = W_i - d_hat_i`` for robot ``i``'s corrected command and ``u`` for what the team
applied (``u = mean_j c_j`` when the allocation realises every share).  Robot ``i`` sees
``r_i = u + d - c_i``; split the estimates into their mean ``m`` and the deviations
``delta_i = d_hat_i - m`` (``sum_i delta_i = 0``), and with ``lam = 0``::

    m[k]       = m + l (d - m)                      the team's estimate: converges to d
    delta_i[k] = delta_i - l (W_i - mean_j W_j)     a pure integrator

The deviations change no total wrench, so nothing in the plant pulls them back: they integrate
each robot's private share of the commanded wrench, which with independent sensor noise is
white noise (``k_p`` times 2 cm position noise, ``k_R`` times the desired-attitude noise ...).
So they random-walk, ``l sigma_W sqrt(k)``; at 5 Hz (``l = 0.27``) and ``sigma_W ~ 0.1 N m``
that is about 1.2 N m after 20 s, what the prototype saw (1.4-2.8 N m), and each robot's
torque share then leaves what its rotors can produce: the allocation falls back.  The same
argument holds for any per-robot integrator (a robot cannot tell its own part of ``u`` from
the team's); the integral controller's random walk is small only because its gain is
(``k_ip = 1`` N/(m s) against this observer's ``l k_p / dt ~ 100``).

The fix is the leak ``lam``: with it the deviations decay at ``lam`` (stationary spread
``l sigma_W / sqrt(2 lam dt)`` per step units), at the price of a team estimate of
``l / (l + lam dt)`` of ``d``; the integral controller below takes the rest, so constant
disturbances still leave no steady offset.  Without noise and with every share realised,
``delta_i`` stays zero and ``lam = 0`` estimates ``d`` exactly (``tests/test_observer.py``).

The same holds for anything private in ``W_i``: the integrators below the observer are
per robot, and their own drift (small: ``k_ip`` is small) enters ``delta_i`` amplified by
``l / (lam dt)``.  With ``integral_seen`` False the robot subtracts its SE(3) command without
its own integral terms (``r_i - I_i``), so that the integrators' drift no longer feeds the
deviations; the team's estimate then holds what the integrators have not yet taken.

Still decentralised: robot ``i`` uses only its own observations (its own measured state, the
broadcast reference and the nominal ``m``, ``J``, ``N``) and its own previous command; no
robot sees another's estimate.  State is kept per row, as in
:class:`~baselines.integral.IntegralWrenchController` (``reset``, ``reset(mask)``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from baselines.integral import IntegralGains, IntegralWrenchController
from cotransport_env.config import Config
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.observation import split_observation


@dataclass(frozen=True)
class ObserverGains:
    """The observer's bandwidth, leak and clamps.

    Attributes:
        cutoff_hz: Hz, the low-pass cut-off ``f_c`` of the estimate.
        leak: 1/s, ``lam``: rate at which the estimate decays (the robots' estimates drift
            apart without it, see the module docstring); 0: exact, undamped.
        force_limit: N, largest estimated force per inertial axis.
        torque_limit: N m, largest estimated torque about body x and y.
        yaw_limit: N m, largest estimated torque about body z (0: the yaw channel is off; the
            team's yaw authority is the rotors' drag torque, and spending it costs thrust).
        integral_seen: whether the command the estimate is measured against holds the
            robot's own integral terms (module docstring).
    """

    cutoff_hz: float = 2.0
    leak: float = 1.0
    force_limit: float = 2.0
    torque_limit: float = 0.5
    yaw_limit: float = 0.05
    integral_seen: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "integral_seen":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0 \
                    or not math.isfinite(v):
                raise ValueError(f"ObserverGains.{f.name} = {v!r}; allowed: a finite number >= 0")

    def gain(self, dt: float) -> float:
        """``l = 1 - exp(-2 pi f_c dt)``, the low-pass gain per step of ``dt`` seconds."""
        return 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)

    @property
    def limits(self) -> np.ndarray:
        """(6,) the clamps: force (N) per inertial axis, torque (N m) per body axis."""
        f, t = self.force_limit, self.torque_limit
        return np.array([f, f, f, t, t, self.yaw_limit])


@dataclass(frozen=True)
class ObserverBase:
    """The observer as the base of a learned residual (``baselines.residual``): the integral
    gains below it and its own (the ``observer`` row of ``train/evaluate.py`` flies the tuned
    pair)."""

    integral: IntegralGains
    observer: ObserverGains

    def controller(self, cfg: Config, saturation_gain: float = 1.0) -> ObserverWrenchController:
        """The :class:`ObserverWrenchController` of these gains on scenario ``cfg``."""
        return ObserverWrenchController.from_config(cfg, self.integral, saturation_gain,
                                                    observer=self.observer)

    def record(self) -> dict:
        """The JSON-ready gains (``baselines.residual.base_record``)."""
        return {"gains": {k: float(v) for k, v in vars(self.integral).items() if v is not None},
                "observer": asdict(self.observer)}

    @classmethod
    def from_record(cls, gains: dict, observer: object) -> ObserverBase:
        """Inverse of :meth:`record` (a bad entry: ``ValueError`` naming it)."""
        names = {f.name for f in fields(ObserverGains)}
        if not isinstance(observer, dict) or set(observer) != names \
                or not isinstance(observer["integral_seen"], bool):
            raise ValueError(f"residual_base observer {observer!r}; allowed: a mapping of "
                             f"exactly {sorted(names)} (integral_seen true or false)")
        try:
            watched = ObserverGains(**observer)
        except ValueError as err:
            raise ValueError(f"residual_base observer: {err}") from None
        return cls(IntegralGains(**gains), watched)


NO_INTEGRAL = IntegralGains(kip=1.0, kiR=1.0, force_limit=0.0, torque_limit=0.0)
"""Integral gains whose clamps keep the integrators at zero: the observer alone."""


def measured_disturbance(prev: dict, now: dict, applied: np.ndarray, dt: float,
                         gravity: float) -> np.ndarray:
    """The wrench ``r`` (..., 6) the nominal model leaves unexplained over one step (module
    docstring): force (3) N, inertial; torque (3) N m, body.

    Args:
        prev, now: split observations (``split_observation``) at steps ``k-1`` and ``k``.
        applied: (..., 4) ``(f_z, tau)`` N and N m, body: the team wrench commanded at ``k-1``.
        dt: s, the time between the two observations; gravity: m/s^2.
    """
    m, J = now["mass"][..., None], now["inertia"]
    acc = (now["vel_error"] - prev["vel_error"]) / dt + 0.5 * (now["ref_acc"] + prev["ref_acc"])
    b3 = 0.5 * (prev["rotation"][..., :, 2] + now["rotation"][..., :, 2])
    force = m * acc + applied[..., :1] * b3
    force[..., 2] -= m[..., 0] * gravity
    w = 0.5 * (now["omega"] + prev["omega"])
    Jw = np.einsum("...ij,...j->...i", J, w)
    dw = (now["omega"] - prev["omega"]) / dt
    torque = np.einsum("...ij,...j->...i", J, dw) + np.cross(w, Jw) - applied[..., 1:]
    return np.concatenate([force, torque], -1)


def observer_step(estimate: np.ndarray, measured: np.ndarray, gain: float, leak_step: float,
                  limits: np.ndarray) -> np.ndarray:
    """One step of the leaky low-pass of the module docstring: ``clip(d + l (r - d) -
    lam dt d, -limits, limits)`` for estimates and measurements (..., 6); ``gain`` is ``l``,
    ``leak_step`` is ``lam dt``, ``limits`` (6,)."""
    new = estimate + gain * (measured - estimate) - leak_step * estimate
    return np.clip(new, -limits, limits)


@dataclass
class ObserverWrenchController(IntegralWrenchController):
    """The integral controller with the wrench observer of the module docstring on top.

    Attributes (beyond :class:`IntegralWrenchController`'s):
        observer: bandwidth, leak and clamps.
    """

    observer: ObserverGains = field(default_factory=ObserverGains)
    _d_hat: np.ndarray | None = field(default=None, repr=False)  # (..., 6)
    _prev: np.ndarray | None = field(default=None, repr=False)  # (..., OBS_DIM), NaN: none
    _applied: np.ndarray | None = field(default=None, repr=False)  # (..., 4)
    _integral: np.ndarray | None = field(default=None, repr=False)  # (..., 6)

    @classmethod
    def from_config(cls, cfg: Config, integral: IntegralGains | None = None,
                    saturation_gain: float = 1.0, observer: ObserverGains | None = None,
                    ) -> ObserverWrenchController:
        """The controller of a scenario config, stepping at ``cfg.sim.control_dt``."""
        return cls(DistributedWrenchController.from_config(cfg), integral or IntegralGains(),
                   cfg.sim.control_dt, saturation_gain, observer=observer or ObserverGains())

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the estimates and the integrators (all rows, or the rows of ``mask``)."""
        super().reset(mask)
        if mask is None or self._d_hat is None:
            self._d_hat = self._prev = self._applied = None
            return
        self._d_hat[mask] = 0.0
        self._prev[mask] = np.nan

    @property
    def estimates(self) -> np.ndarray | None:
        """Each row's estimate ``d_hat`` (..., 6): force (3) N, inertial; torque (3) N m,
        body; None before the first call."""
        return None if self._d_hat is None else self._d_hat.copy()

    @estimates.setter
    def estimates(self, value: np.ndarray) -> None:
        """Start every row from the estimate ``value`` (..., 6) (the rows' batch shape), as if
        an episode had just begun with it (the next call updates nothing: no previous step)."""
        value = np.array(value, float)
        if value.shape[-1:] != (6,) or not np.isfinite(value).all():
            raise ValueError(f"estimates must be a finite array (..., 6), got shape "
                             f"{value.shape}")
        self._d_hat, self._prev = value, None

    def wrench(self, obs: np.ndarray, bias: np.ndarray | None = None) -> np.ndarray:
        """The corrected team wrench (..., 4) of each row; advances the observer and the
        integrators by one control period.  ``bias`` (..., 6) is added to the estimate."""
        obs = np.asarray(obs, float)
        self.rows.check(obs)  # before the state is touched (the integral checks again)
        if self._d_hat is None:
            self._d_hat = np.zeros(obs.shape[:-1] + (6,))
        if self._prev is None:
            self._prev = np.full_like(obs, np.nan)
            self._applied = np.zeros(obs.shape[:-1] + (4,))
            self._integral = np.zeros(obs.shape[:-1] + (6,))
        o = self.observer
        have = np.isfinite(self._prev).all(-1)
        if have.any():
            r = measured_disturbance(split_observation(self._prev[have]),
                                     split_observation(obs[have]), self._applied[have],
                                     self.dt, self.base.gravity)
            if not o.integral_seen:
                r = r - self._integral[have]
            self._d_hat[have] = observer_step(self._d_hat[have], np.nan_to_num(r),
                                              o.gain(self.dt), o.leak * self.dt, o.limits)
        total = self._d_hat if bias is None else self._d_hat + bias
        out = super().wrench(obs, total)
        self._prev = obs.copy()
        self._applied = np.nan_to_num(out)
        kip = self.position_gains(obs)
        self._integral = np.concatenate([kip * self._ip, self.integral.kiR * self._iR], -1)
        return out
