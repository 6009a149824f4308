"""The centralised-information reference: what communication would buy (issue 9, item 4).

**Not a policy of this environment's setting.**  The environment's robots share no
measurements and each knows only its own attachment; this reference breaks both rules on
purpose, to give the evaluation suites an upper row: the tracking a team could reach if every
robot's measurements and the true attachment geometry were pooled in one place and all 4N
rotors were allocated jointly.  No-communication policies can approach it, not pass it
(up to noise: it shares their SE(3) gains and integral action, it is not an optimal
controller).  What it assumes, each step:

1. **Communication (fusion).**  All N robots' measurements are averaged
   (:func:`fuse_observations`): position and velocity errors and body rates by their mean, the
   attitude by the chordal mean :func:`mean_rotation` (the arithmetic mean of the N measured
   rotation matrices projected onto SO(3)).  Sensor noise is independent per robot, so the
   fused state's noise is ``1/sqrt(N)`` of one robot's.
2. **One controller.**  The SE(3) law of eqs. (7)-(10) on the fused state
   (``cotransport_env.control.se3``), with the integral action of
   :class:`baselines.integral.IntegralWrenchController` by default (one integrator pair per
   environment, not per robot; the suites pass the tuned gains of
   ``cotransport_env/data/configs/baselines/integral_tuned.yaml``), so that it is an upper bound of
   the analytic baselines.  Nominal mass and inertia, as every robot is told.
3. **True attachments, joint allocation.**  After each reset, :meth:`CentralisedReference.bind`
   reads the episode's TRUE (perturbed) attachments ``d, alpha`` from the simulator's public
   record (``SimData``) and builds ``A`` (4, 4N), all rotor thrusts -> payload body wrench
   ``(f_z, tau_x, tau_y, tau_z)`` about the object origin (eqs. 1-2, :func:`joint_mixing`).
   Rotor thrusts act along body ``-e3`` only, so the two remaining rows of a 6 x 4N map (body
   x and y force) are identically zero and are dropped.  The thrusts solve the bounded least
   squares ``min ||A f - w||^2, 0 <= f <= f_max`` (:class:`JointAllocator`).  The centre-of-mass
   offset and the mass and inertia errors of a scenario stay unknown (the integral absorbs
   them).

Frames: inertial z down, body z down, ``R`` body to inertial; wrenches in the body frame, N and
N m.  The episode runner (``cotransport_env.rollout.run_episodes``) calls ``bind`` after each
reset; elsewhere, call ``bind(sim)`` with the :class:`~cotransport_env.sim.simulator.TransportSim`
whose observations you pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from baselines.integral import IntegralGains, IntegralWrenchController
from baselines.observer import NO_INTEGRAL, ObserverGains, ObserverWrenchController
from cotransport_env.config import Config
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.observation import OBS_DIM, OBS_SLICES, split_observation
from cotransport_env.control.policy import thrust_to_action
from cotransport_env.control.se3 import se3_from_observation
from cotransport_env.physics.geometry import object_mixing
from cotransport_env.sim.simulator import TransportSim

BOX_TOL = 1e-9
"""N: a minimum-norm thrust within this of ``[0, f_max]`` counts as inside the box (clipped)."""
MEANED = ("pos_error", "vel_error", "omega", "last_thrust")
"""Observation fields fused by their mean over robots (the rotation by :func:`mean_rotation`)."""


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to each matrix ``M`` (..., 3, 3): ``U diag(1, 1,
    det(U V^T)) V^T`` of the SVD ``M = U S V^T``."""
    U, _, Vt = np.linalg.svd(np.asarray(M, float))
    D = np.ones(U.shape[:-1])
    D[..., -1] = np.sign(np.linalg.det(U @ Vt))
    return (U * D[..., None, :]) @ Vt


def mean_rotation(R: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of rotations (..., N, 3, 3) over the N axis: the rotation minimising the
    summed squared Frobenius distances, ``nearest_rotation(mean(R))`` (what
    ``scipy.spatial.transform.Rotation.mean`` computes)."""
    return nearest_rotation(np.mean(np.asarray(R, float), axis=-3))


def fuse_observations(obs: np.ndarray) -> np.ndarray:
    """One fused observation (..., OBS_DIM) of the N robots' observations (..., N, OBS_DIM).

    ``pos_error``, ``vel_error``, ``omega`` and ``last_thrust``: the mean over robots;
    ``rotation``: :func:`mean_rotation`.  The broadcast reference and the nominal ``m``, ``J``,
    ``N`` are common knowledge (robot 0's copy); the attachment is the assembly's origin
    ``(d, cos, sin) = (0, 1, 0)``.
    """
    obs = np.asarray(obs, float)
    if obs.ndim < 2 or obs.shape[-1] != OBS_DIM:
        raise ValueError(f"observations must have shape (..., N, {OBS_DIM}), got {obs.shape}")
    out = obs[..., 0, :].copy()
    for name in MEANED:
        out[..., OBS_SLICES[name]] = obs[..., OBS_SLICES[name]].mean(axis=-2)
    R = obs[..., OBS_SLICES["rotation"]].reshape(obs.shape[:-1] + (3, 3))
    out[..., OBS_SLICES["rotation"]] = mean_rotation(R).reshape(obs.shape[:-2] + (9,))
    out[..., OBS_SLICES["attachment"]] = (0.0, 1.0, 0.0)
    return out


def joint_mixing(d: np.ndarray, alpha: np.ndarray, layout: str, r: float, c: float,
                 ) -> np.ndarray:
    """``A`` (..., 4, 4N): all rotor thrusts -> payload body wrench ``(f_z, tau)`` about the
    object origin; column ``4 n + k`` is rotor ``k`` of robot ``n`` (eq. 2 applied to eq. 1,
    ``physics.geometry.object_mixing``).

    Args:
        d, alpha: (..., N) attachment distances (m) and angles (rad).
        layout, r, c: rotor layout, moment arm (m) and yaw coefficient (m).
    """
    G = object_mixing(d, alpha, layout, r, c)  # (..., N, 4, 4)
    return np.swapaxes(G, -3, -2).reshape(G.shape[:-3] + (4, -1))


@dataclass(frozen=True)
class JointAllocation:
    """Result of :meth:`JointAllocator.solve` for K problems.

    Attributes:
        thrusts: (K, 4N) N, in ``[0, f_max]``.
        residual: (K,) ``||A f - w||`` (N and N m mixed, as the objective).
        bounded: (K,) bool, the minimum-norm solution left the box and the bounded solver ran
            (or ``w`` was not finite: equal rotor thrusts ``clip(f_z / 4N, 0, f_max)``, zero
            if ``f_z`` is not finite either).
    """

    thrusts: np.ndarray
    residual: np.ndarray
    bounded: np.ndarray


class JointAllocator:
    """``min ||A_k f - w_k||^2 s.t. 0 <= f <= f_max`` for K fixed maps ``A_k`` (4, M).

    The minimum-norm least-squares solution ``pinv(A_k) w_k`` (pseudo-inverses computed once)
    is taken when it lies in the box, since it is then a minimiser; otherwise the problem goes
    to ``scipy.optimize.lsq_linear`` (``method="bvls"``, exact for this size).  With several
    minimisers (the usual case: 4N unknowns, 4 equations) the two routes may return different
    ones of equal residual.

    Args:
        A: (K, 4, M) maps; f_max: N, upper bound of every entry of ``f``.
    """

    def __init__(self, A: np.ndarray, f_max: float):
        self.A = np.asarray(A, float)
        if self.A.ndim != 3 or not np.isfinite(self.A).all():
            raise ValueError(f"A must be a finite (K, 4, M) array, got shape {self.A.shape}")
        if not f_max > 0:
            raise ValueError(f"f_max = {f_max!r}; allowed: a number > 0")
        self.f_max = float(f_max)
        self.pinv = np.linalg.pinv(self.A)  # (K, M, 4)

    def solve(self, w: np.ndarray) -> JointAllocation:
        """Thrusts (K, M) for target wrenches ``w`` (K, 4)."""
        w = np.asarray(w, float)
        if w.shape != self.A.shape[:2]:
            raise ValueError(f"w must have shape {self.A.shape[:2]}, got {w.shape}")
        ok = np.isfinite(w).all(-1)
        f = np.einsum("kmi,ki->km", self.pinv, np.where(ok[:, None], w, 0.0))
        inside = ok & (f >= -BOX_TOL).all(-1) & (f <= self.f_max + BOX_TOL).all(-1)
        f = np.clip(f, 0.0, self.f_max)
        for k in np.flatnonzero(ok & ~inside):
            x = lsq_linear(self.A[k], w[k], bounds=(0.0, self.f_max), method="bvls").x
            f[k] = np.clip(x, 0.0, self.f_max)  # bvls may leave 1 ulp outside
        M = self.A.shape[2]
        fz = w[~ok, 0]
        f[~ok] = np.where(np.isfinite(fz), np.clip(fz / M, 0.0, self.f_max), 0.0)[:, None]
        residual = np.linalg.norm(np.einsum("kim,km->ki", self.A, f) - w, axis=-1)
        return JointAllocation(f, residual, ~inside)


@dataclass
class CentralisedReference:
    """The centralised-information reference of the module docstring (needs :meth:`bind`).

    Attributes:
        base: the distributed controller of the scenario (SE(3) gains, rotor geometry, f_max,
            gravity); only its SE(3) law is used.
        integral: integral gains and clamps, or None for the SE(3) law alone.
        dt: s, control period (time between calls).
        observer: the wrench observer of :mod:`baselines.observer` on the fused observation
            (on top of the integral action), or None.  With it the reference is the
            observer's limit of information, as without it the integral's.
    """

    base: DistributedWrenchController
    integral: IntegralGains | None = None
    dt: float = 0.01
    observer: ObserverGains | None = None

    def __post_init__(self) -> None:
        if self.observer is not None:  # one observer on the fused stream (baselines.observer)
            self._pi = ObserverWrenchController(self.base, self.integral or NO_INTEGRAL,
                                                self.dt, observer=self.observer)
        else:
            self._pi = None if self.integral is None else \
                IntegralWrenchController(self.base, self.integral, self.dt)
        self.allocator: JointAllocator | None = None
        self.shape: tuple[int, int] | None = None

    @classmethod
    def from_config(cls, cfg: Config, gains: IntegralGains | None = None,
                    integral: bool = True, observer: ObserverGains | None = None,
                    ) -> CentralisedReference:
        """The reference of a scenario: integral action with ``gains`` (default
        :class:`IntegralGains`) unless ``integral`` is False, and the ``observer`` on top."""
        return cls(DistributedWrenchController.from_config(cfg),
                   (gains or IntegralGains()) if integral else None, cfg.sim.control_dt,
                   observer)

    def bind(self, sim: TransportSim) -> None:
        """Read the true attachments of the batch just reset (``sim.data.d``, ``.alpha``,
        (B, N)) and precompute the joint allocation; call after every reset."""
        b = self.base
        d, alpha = np.asarray(sim.data.d, float), np.asarray(sim.data.alpha, float)
        A = joint_mixing(d, alpha, b.rotor_layout, b.moment_arm, b.yaw_coefficient)
        self.allocator = JointAllocator(A, b.f_max)
        self.shape = d.shape

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero the integrators (all environments, or those of the boolean ``mask`` (B,))."""
        if self._pi is not None:
            self._pi.reset(mask)

    def wrench(self, obs: np.ndarray) -> np.ndarray:
        """Desired payload wrench (B, 4) ``(f_z, tau)`` of the fused observations of
        ``obs`` (B, N, OBS_DIM); advances the integrators."""
        fused = fuse_observations(obs)
        if self._pi is not None:
            return self._pi.wrench(fused)
        o = split_observation(fused)
        return se3_from_observation(o, self.base.gains, self.base.gravity).wrench

    def thrusts_and_fallback(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotor thrusts (B, N, 4) in N and flags (B, N): every robot of an environment is
        flagged in a step where its joint allocation needed the bounded solver."""
        obs = np.asarray(obs, float)
        if self.allocator is None:
            raise ValueError("CentralisedReference needs the true attachments: call bind(sim) "
                             "after each reset (run_episodes does)")
        if obs.shape != self.shape + (OBS_DIM,):
            raise ValueError(f"observations must have the bound batch's shape "
                             f"{self.shape + (OBS_DIM,)} (all robots of every environment), "
                             f"got {obs.shape}")
        alloc = self.allocator.solve(self.wrench(obs))
        B, N = self.shape
        return alloc.thrusts.reshape(B, N, 4), np.repeat(alloc.bounded[:, None], N, axis=1)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Thrust-mode actions (B, N, 4) in [-1, 1] (advances the integrators)."""
        return thrust_to_action(self.thrusts_and_fallback(obs)[0], self.base.f_max)
