"""Fly a scenario with a thrust-producing policy and record what the paper plots."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cotransport_env.config import Config
from cotransport_env.physics.so3 import euler_zyx
from cotransport_env.sim.reference import Trajectory
from cotransport_env.sim.simulator import TransportSim

ThrustPolicy = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""Observations (B, N, OBS_DIM) -> (rotor thrusts (B, N, 4) in N, fallback flags (B, N))."""


@dataclass(frozen=True)
class Trace:
    """One environment's recorded flight, T control steps (after each step).

    Attributes:
        time: (T,) s.
        position, reference: (T, 3) m, true and desired position, inertial z down.
        euler: (T, 3) rad, true ZYX Euler angles (phi, theta, psi).
        pos_error, att_error: (T,) m and (-), ``|e_p|`` and ``|e_R|`` of eq. (9).
        fallbacks: (T,) number of robots whose allocation (14) was infeasible that step.
        wall_time: s spent in the loop.
    """

    time: np.ndarray
    position: np.ndarray
    reference: np.ndarray
    euler: np.ndarray
    pos_error: np.ndarray
    att_error: np.ndarray
    fallbacks: np.ndarray
    wall_time: float

    def summary(self, settle: float = 0.0) -> dict[str, float]:
        """RMS and max errors over ``time >= settle`` and totals over the whole flight."""
        k = self.time >= settle
        return {
            "rms_position_error_m": float(np.sqrt(np.mean(self.pos_error[k] ** 2))),
            "max_position_error_m": float(np.max(self.pos_error[k])),
            "max_attitude_error": float(np.max(self.att_error[k])),
            "allocation_fallbacks": int(np.sum(self.fallbacks)),
            "steps": int(len(self.time)),
            "wall_time_s": float(self.wall_time),
        }


def fly(cfg: Config, policy: ThrustPolicy, seed: int = 0, steps: int | None = None,
        trajectory: Trajectory | None = None) -> Trace:
    """Fly one episode of ``cfg`` with ``policy`` and record it.

    Args:
        cfg: scenario; its randomness (attachments, mismatch, initial error, noise, gusts) is
            drawn from ``numpy.random.default_rng(seed)``.
        policy: see :data:`ThrustPolicy`.
        seed: episode seed.
        steps: control steps (default ``cfg.sim.max_steps``).
        trajectory: follow this instead of ``cfg.reference``.
    """
    sim = TransportSim(cfg, 1, trajectory)
    rng = [np.random.default_rng(seed)]
    sim.reset(rng)
    steps = cfg.sim.max_steps if steps is None else steps
    rec = {k: [] for k in ("time", "position", "reference", "euler", "pos_error", "att_error",
                           "fallbacks")}
    start = time.perf_counter()
    for _ in range(steps):
        thrusts, fallback = policy(sim.observe(rng))
        sim.step(thrusts, rng)
        e_p, e_R = sim.tracking_errors()
        rec["time"].append(sim.time[0])
        rec["position"].append(sim.state.position[0].copy())
        rec["reference"].append(sim.state.position[0] - e_p[0])
        rec["euler"].append(euler_zyx(sim.state.rotation[0]))
        rec["pos_error"].append(np.linalg.norm(e_p[0]))
        rec["att_error"].append(np.linalg.norm(e_R[0]))
        rec["fallbacks"].append(int(np.sum(fallback)))
    wall = time.perf_counter() - start
    return Trace(**{k: np.asarray(v) for k, v in rec.items()}, wall_time=wall)
