"""Nominal thrust, attitude rates and torque along a reference, from differential flatness.

The reference ``sigma(t)`` is the inertial position (z down, gravity ``+g e3``).  Thrust acts
along ``-R e3``, so ``m acc = m g e3 - f R e3`` gives the nominal thrust (eq. 7 with zero error)
``f = m |g e3 - acc|`` and body z axis ``b3 = R e3 = (g e3 - acc) / |g e3 - acc|``.  The yaw is
chosen so that the body-z rate is zero (NOTES.md, Appendix I), hence

    w_I = b3 x db3,        dw_I = b3 x d2b3        (inertial frame, rad/s and rad/s^2)

and the body components ``w_B = R^T w_I``, ``dw_B = R^T dw_I`` have zero z entry.  The nominal
torque is ``tau_B = J dw_B + w_B x (J w_B)`` (the open-loop torque of Sec. V).

If ``J = diag(a, a, b)`` (isotropic about body z, as in Sec. VI) then ``J v = a v`` for every
``v`` with zero z entry, so ``w_B x J w_B = 0`` and ``tau = a dw``: the torque is returned in
the inertial frame, ``tau_I = a dw_I``, and no yaw is needed.  For any other ``J`` the body x axis
follows the broadcast reference's yaw (zero body-z rate, integrated from yaw 0, see
``cotransport_env.sim.broadcast``); the torque is then returned in the body frame.  ``|tau|`` is
the same in both frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cotransport_env.control.se3 import flat_attitude, thrust_direction_derivatives
from cotransport_env.sim.broadcast import BroadcastReference

from .polynomial import PiecewisePolynomial

E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class NominalWrench:
    """Flatness quantities along the samples (leading shape (n,) of the times).

    Attributes:
        thrust: ``f = m |g e3 - acc|``, N, shape (n,).
        torque: nominal torque, N m, shape (n, 3); inertial frame if ``J`` is isotropic about
            z, body frame otherwise (see the module docstring); ``|torque|`` is frame free.
        b3: desired body z axis, inertial, shape (n, 3).
        omega: ``w_I``, rad/s, inertial, shape (n, 3).
        omega_dot: ``dw_I``, rad/s^2, inertial, shape (n, 3).
        jerk: ``d^3 sigma / dt^3``, m/s^3, inertial, shape (n, 3).
        acc: ``d^2 sigma / dt^2``, m/s^2, inertial, shape (n, 3).
    """

    thrust: np.ndarray
    torque: np.ndarray
    b3: np.ndarray
    omega: np.ndarray
    omega_dot: np.ndarray
    jerk: np.ndarray
    acc: np.ndarray


def attitude_rates(acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray,
                   gravity: float) -> tuple[np.ndarray, ...]:
    """``b3``, ``|g e3 - acc|`` (m/s^2), ``w_I`` and ``dw_I`` from acc, jerk, snap (..., 3).

    The derivatives of ``b3`` are those of the controller (``control``), so planner and
    controller agree on the nominal rates.
    """
    b3, db3, d2b3 = thrust_direction_derivatives(acc, jerk, snap, gravity)
    n = np.linalg.norm(gravity * E3 - acc, axis=-1)
    return b3, n, np.cross(b3, db3), np.cross(b3, d2b3)


def is_isotropic_about_z(inertia: np.ndarray) -> bool:
    """``J = diag(a, a, b)``: the torque then needs no yaw (see the module docstring)."""
    J = np.asarray(inertia, float)
    J = np.diag(J) if J.ndim == 1 else J
    return bool(np.allclose(J, np.diag(np.diag(J))) and np.isclose(J[0, 0], J[1, 1]))


def body_frames(traj: PiecewisePolynomial, t: np.ndarray, gravity: float) -> np.ndarray:
    """Desired attitudes ``R`` (n, 3, 3) along ``traj`` with zero body-z rate: the broadcast
    reference's integrated yaw (``reference.BroadcastReference``), starting at yaw 0."""
    ref = BroadcastReference(traj, gravity).sample(t)
    return flat_attitude(ref.acc, ref.jerk, ref.snap, ref.heading, gravity)[0]


def nominal_wrench(traj: PiecewisePolynomial, t: np.ndarray, mass: float,
                   inertia: np.ndarray, gravity: float) -> NominalWrench:
    """Open-loop thrust and torque along ``traj`` at times ``t`` (Sec. V, NOTES.md).

    Args:
        traj: reference position (first three dimensions used), inertial, m.
        t: sample times, s, shape (n,).
        mass: assembly mass ``m``, kg.
        inertia: ``J``, kg m^2, shape (3,) diagonal or (3, 3), body frame.
        gravity: m/s^2.
    """
    t = np.asarray(t, float).reshape(-1)
    d = traj.derivatives(t, 4)[..., :3]
    J = np.asarray(inertia, float)
    J = np.diag(J) if J.ndim == 1 else J
    if is_isotropic_about_z(J):
        return nominal_from_derivatives(d[2], d[3], d[4], mass, J, gravity)
    b3, n, w, dw = attitude_rates(d[2], d[3], d[4], gravity)
    R = body_frames(traj, t, gravity)
    wb = np.einsum("nji,nj->ni", R, w)
    dwb = np.einsum("nji,nj->ni", R, dw)
    torque = dwb @ J.T + np.cross(wb, wb @ J.T)
    return NominalWrench(thrust=mass * n, torque=torque, b3=b3, omega=w, omega_dot=dw,
                         jerk=d[3], acc=d[2])


def nominal_from_derivatives(acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray,
                             mass: float, inertia: np.ndarray, gravity: float,
                             ) -> NominalWrench:
    """:func:`nominal_wrench` from the reference's acc, jerk and snap (n, 3) (m/s^2, m/s^3,
    m/s^4) for ``J = diag(a, a, b)`` (isotropic about body z: the torque is ``a dw_I``,
    inertial, and needs no yaw)."""
    b3, n, w, dw = attitude_rates(acc, jerk, snap, gravity)
    a = float(np.asarray(inertia, float).reshape(-1)[0])
    return NominalWrench(thrust=mass * n, torque=a * dw, b3=b3, omega=w, omega_dot=dw,
                         jerk=jerk, acc=acc)
