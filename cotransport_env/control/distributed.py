"""The paper's distributed wrench controller (Sec. III) as a per-robot policy.

Each robot, from its own observation only, computes the full SE(3) wrench (eqs. 7-10), takes its
1/N share and allocates it to its four rotors by eqs. (11)-(25).  The controller object holds the
gains and the parameters every robot shares (rotor geometry, limits, gravity); the robot's own
attachment, the nominal m, J and N arrive in the observation.  It keeps no per-robot state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cotransport_env import kernels
from cotransport_env.config import Config
from cotransport_env.control.allocation import AllocationResult, allocate, mixing_inverse
from cotransport_env.control.policy import AgentObs, act_per_agent, thrust_to_action
from cotransport_env.control.se3 import Gains, WrenchCommand, se3_wrench
from cotransport_env.sim.observation import OBS_DIM, OBS_SLICES, split_observation

if kernels.AVAILABLE:
    from cotransport_env.kernels.control import controller_kernel


@dataclass(frozen=True)
class ControlOutput:
    """Everything one call computes, batch shape (...) of robots."""

    thrusts: np.ndarray  # (..., 4) N
    command: WrenchCommand  # the robot's own estimate of the total SE(3) wrench
    allocation: AllocationResult


@dataclass(frozen=True)
class DistributedWrenchController:
    """Eqs. (7)-(25) for one robot at a time (or a batch of robots, each independently).

    Attributes:
        gains: SE(3) gains on the total wrench.
        moment_arm, yaw_coefficient: rotor geometry r (m) and c (m) of eq. (1).
        f_max: rotor thrust limit, N.
        rotor_layout: "x" or "+".
        gravity: m/s^2.
        method: allocation method, "analytic" or "qp".
        solver: qpsolvers solver for method "qp".
    """

    gains: Gains
    moment_arm: float
    yaw_coefficient: float
    f_max: float
    rotor_layout: str = "x"
    gravity: float = 9.8
    method: str = "analytic"
    solver: str = "osqp"

    @classmethod
    def from_config(cls, cfg: Config) -> DistributedWrenchController:
        """The controller of a scenario config (gains and common parameters only)."""
        q = cfg.quadrotor
        return cls(Gains(**vars(cfg.gains)), q.moment_arm, q.yaw_coefficient, q.f_max,
                   q.rotor_layout, cfg.payload.gravity, cfg.allocation.method,
                   cfg.allocation.solver)

    @classmethod
    def from_env(cls, env: object) -> DistributedWrenchController:
        """The controller of an environment (anything with a ``config`` attribute)."""
        return cls.from_config(env.config)

    def compute(self, obs: np.ndarray) -> ControlOutput:
        """Thrusts and intermediate results for observations (..., OBS_DIM)."""
        o = split_observation(np.asarray(obs, float))
        N = o["num_quadrotors"]
        cmd = se3_wrench(o["pos_error"], o["vel_error"], o["rotation"], o["omega"], o["ref_acc"],
                         o["ref_jerk"], o["ref_snap"], o["heading"], o["mass"], o["inertia"],
                         self.gains, self.gravity)
        d, cos_a, sin_a = np.moveaxis(o["attachment"], -1, 0)
        alloc = allocate(cmd.wrench / N[..., None], d, np.arctan2(sin_a, cos_a), self.moment_arm,
                         self.yaw_coefficient, self.f_max, method=self.method,
                         layout=self.rotor_layout, solver=self.solver)
        return ControlOutput(alloc.thrusts, cmd, alloc)

    def thrusts_and_fallback(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotor thrusts (..., 4) in N and the allocation-fallback flags (...).

        The hot path: the compiled kernel (``kernels.control``) when Numba is installed and the
        method is analytic, with the NumPy fallback of ``allocation`` for the rows whose problem
        (14) is infeasible; otherwise :meth:`compute`.  Both give the same thrusts to round-off.
        """
        obs = np.asarray(obs)
        if not (kernels.AVAILABLE and self.method == "analytic"):
            out = self.compute(obs)
            return out.thrusts, out.allocation.fallback
        if obs.shape[-1:] != (OBS_DIM,):
            raise ValueError(f"observation must have {OBS_DIM} entries, got shape {obs.shape}")
        rows = np.ascontiguousarray(obs, dtype=float).reshape(-1, OBS_DIM)
        thrusts = np.zeros((len(rows), 4))
        feasible = np.zeros(len(rows), dtype=bool)
        wrench = np.zeros((len(rows), 4))
        g = self.gains
        controller_kernel(rows, g.kp, g.kv, g.kR, g.kw, self.gravity,
                          mixing_inverse(self.rotor_layout, self.moment_arm, self.yaw_coefficient),
                          self.f_max, thrusts, feasible, wrench)
        bad = ~feasible
        if bad.any():
            self.repair(rows, thrusts, wrench, bad)
        return thrusts.reshape(obs.shape[:-1] + (4,)), bad.reshape(obs.shape[:-1])

    def repair(self, rows: np.ndarray, thrusts: np.ndarray, wrench: np.ndarray,
               bad: np.ndarray) -> None:
        """The NumPy fallback for the rows the compiled controller left (``feasible`` False).

        Args:
            rows: (M, OBS_DIM) float64 observations; wrench: (M, 4) the kernel's total wrench.
            thrusts: (M, 4) N, overwritten in the ``bad`` rows (M,).
        """
        finite = np.isfinite(rows).all(axis=-1)
        lsq = bad & finite  # infeasible (14): the allocation's fallback on the kernel's wrench
        if lsq.any():
            att = rows[lsq][:, OBS_SLICES["attachment"]]
            thrusts[lsq] = allocate(
                wrench[lsq] / rows[lsq][:, OBS_SLICES["num_quadrotors"]], att[:, 0],
                np.arctan2(att[:, 2], att[:, 1]), self.moment_arm, self.yaw_coefficient,
                self.f_max, layout=self.rotor_layout).thrusts
        if (bad & ~finite).any():  # non-finite observation: the reference path end to end
            thrusts[~finite] = self.compute(rows[~finite]).thrusts

    def thrusts(self, obs: np.ndarray) -> np.ndarray:
        """Rotor thrusts (..., 4) in N."""
        return self.thrusts_and_fallback(obs)[0]

    def act(self, obs: np.ndarray | AgentObs) -> np.ndarray | dict[str, np.ndarray]:
        """Thrust-mode actions (..., 4) in [-1, 1] for observations (..., OBS_DIM), or
        ``{agent: action}`` for ``{agent: observation}`` (one batched call)."""
        return act_per_agent(lambda rows: thrust_to_action(self.thrusts(rows), self.f_max), obs)
