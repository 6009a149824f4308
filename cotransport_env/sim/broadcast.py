"""The broadcast reference: flat outputs of a trajectory plus the paper's yaw choice.

Every robot receives the same reference: position, velocity, acceleration, jerk and snap of
``sigma(t)`` and a heading ``psi(t)``.  The paper computes ``psi`` online so that the desired
body-z angular rate is zero (Sec. III, after eq. 10); here it is integrated once, accurately, when
the reference is built (``dpsi/dt`` from :func:`cotransport_env.control.se3.heading_rate`), and
looked up by time.  All robots therefore agree on it without communicating.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.integrate import solve_ivp

from cotransport_env.control.observation import REF_ROW_FIELDS, REF_ROW_SLICES
from cotransport_env.control.se3 import heading_rate, thrust_direction_derivatives


class Trajectory(Protocol):
    """What a reference needs of a trajectory (e.g. ``trajectory.PiecewisePolynomial``)."""

    @property
    def duration(self) -> float:
        """Length in seconds; the trajectory holds its end point afterwards."""

    @property
    def n_dims(self) -> int:
        """3 (x, y, z) or 4 (plus yaw)."""

    def derivatives(self, t: np.ndarray, max_order: int) -> np.ndarray:
        """Shape (max_order + 1,) + t.shape + (n_dims,), inertial frame z down."""


@dataclass(frozen=True)
class ReferenceSample:
    """The broadcast reference at times ``t`` (leading shape of ``t``), inertial, z down.

    Attributes:
        position, velocity, acc, jerk, snap: (..., 3) in m, m/s, m/s^2, m/s^3, m/s^4.
        yaw: (...) rad, heading psi with zero desired body-z rate.
        heading: (..., 2) ``(cos psi, sin psi)``.
    """

    position: np.ndarray
    velocity: np.ndarray
    acc: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    yaw: np.ndarray
    heading: np.ndarray

    def row(self) -> np.ndarray:
        """``[position, velocity, acc, jerk, snap, heading]`` (..., REF_ROW) float64, in the
        layout ``control.observation.REF_ROW_FIELDS``: the form in which the compiled row
        functions read the reference (``observation_row``)."""
        return np.concatenate([getattr(self, name) for name, _ in REF_ROW_FIELDS], -1)

    @classmethod
    def from_row(cls, row: np.ndarray) -> ReferenceSample:
        """The sample of rows (..., REF_ROW) (:meth:`row`); ``yaw`` from the heading."""
        parts = {name: row[..., s] for name, s in REF_ROW_SLICES.items()}
        heading = parts["heading"]
        return cls(**parts, yaw=np.arctan2(heading[..., 1], heading[..., 0]))


class BroadcastReference:
    """A trajectory with its zero-body-z-rate yaw, sampled by time.

    Args:
        trajectory: anything following :class:`Trajectory`; a fourth dimension, if present,
            only sets the initial yaw (the paper integrates yaw online).
        gravity: m/s^2.
        initial_yaw: rad, used when the trajectory has no yaw dimension.
    """

    def __init__(self, trajectory: Trajectory, gravity: float, initial_yaw: float = 0.0):
        self.trajectory = trajectory
        self.gravity = float(gravity)
        if trajectory.n_dims == 4:
            initial_yaw = float(trajectory.derivatives(np.zeros(()), 0)[0, 3])
        self._yaw = self._integrate_yaw(initial_yaw)

    @property
    def duration(self) -> float:
        """Seconds of motion; the reference holds still afterwards."""
        return float(self.trajectory.duration)

    def _integrate_yaw(self, psi0: float):  # scipy's OdeSolution
        def rhs(t: float, psi: np.ndarray) -> np.ndarray:
            d = self.trajectory.derivatives(np.asarray(t), 3)[..., :3]
            b3, db3, _ = thrust_direction_derivatives(d[2], d[3], np.zeros(3), self.gravity)
            heading = np.array([np.cos(psi[0]), np.sin(psi[0])])
            return np.atleast_1d(heading_rate(b3, db3, heading))

        T = max(self.duration, 1e-9)
        sol = solve_ivp(rhs, (0.0, T), [psi0], method="DOP853", rtol=1e-11, atol=1e-12,
                        dense_output=True)
        if not sol.success:
            raise RuntimeError(f"yaw integration failed: {sol.message}")
        return sol.sol

    def sample(self, t: float | np.ndarray) -> ReferenceSample:
        """The reference at times ``t`` (s, any shape)."""
        t = np.asarray(t, float)
        d = self.trajectory.derivatives(t, 4)[..., :3]
        tc = np.clip(t, 0.0, max(self.duration, 1e-9))
        yaw = self._yaw(tc.ravel())[0].reshape(t.shape)
        heading = np.stack([np.cos(yaw), np.sin(yaw)], -1)
        return ReferenceSample(d[0], d[1], d[2], d[3], d[4], yaw, heading)
