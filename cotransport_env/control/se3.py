"""SE(3) geometric control of the assembly (eqs. 7-10) with differential-flatness feed-forward.

This is the Lee-Leok-McClamroch controller (arXiv:1003.2005) as corrected in NOTES.md:

- eq. (7): ``F_des = -k_p e_p - k_v e_v - m g e3 + m acc_ref``, ``f_z = -F_des . (R e3)``,
  ``b3_des = -F_des / |F_des|``;
- eq. (8): ``tau = -k_R e_R - k_w e_w + w x (J w) - J (hat(w) R^T R_des w_des - R^T R_des dw_des)``;
- eqs. (9)-(10): ``e_R = vee(R_des^T R - R^T R_des) / 2``, ``e_w = w - R^T R_des w_des``.

The desired attitude is built from ``b3_des`` and a broadcast heading ``b1c = (cos psi, sin psi,
0)`` (``b2 = b3 x b1c / |.|``, ``b1 = b2 x b3``).  As the paper does after eq. (31), ``w_des`` and
``dw_des`` are their nominal values from flatness (jerk and snap of the reference).  The yaw
reference is the one with zero desired body-z rate (the paper's choice), obtained by
integrating :func:`heading_rate` along the reference (see ``cotransport_env.sim.reference``).  With
zero body-z rate the desired angular velocity in the inertial frame is ``b3 x db3`` and its
derivative ``b3 x d2b3``.

Frames: inertial z down, body z down, ``R`` body-to-inertial; ``w`` in the body frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cotransport_env.physics.so3 import vee

E3 = np.array([0.0, 0.0, 1.0])


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1, keepdims=True)


def _matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", M, v)


def _mT_v(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R^T v`` for stacks: R (..., 3, 3), v (..., 3)."""
    return np.einsum("...ji,...j->...i", R, v)


def thrust_direction_derivatives(
    acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray, gravity: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal body z axis and its first two time derivatives from the flat outputs.

    ``b3 = u / |u|`` with ``u = g e3 - acc`` (the specific thrust direction, inertial, z down).

    Args:
        acc, jerk, snap: (..., 3) reference derivatives, inertial, m/s^2, m/s^3, m/s^4.

    Returns:
        ``b3``, ``db3`` (1/s), ``d2b3`` (1/s^2), each (..., 3).
    """
    u = gravity * E3 - acc
    du, ddu = -jerk, -snap
    n = np.linalg.norm(u, axis=-1, keepdims=True)
    b3 = u / n
    dn = _dot(b3, du)
    db3 = (du - b3 * dn) / n
    ddn = _dot(db3, du) + _dot(b3, ddu)
    ddb3 = (ddu - 2.0 * db3 * dn - b3 * ddn) / n
    return b3, db3, ddb3


def attitude_from_heading(b3: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) with body z axis ``b3`` (..., 3) and x axis in the plane of ``b3`` and
    ``b1c = (cos psi, sin psi, 0)``; ``heading`` is ``(cos psi, sin psi)`` (..., 2)."""
    b1c = np.concatenate([heading, np.zeros(heading.shape[:-1] + (1,))], -1)
    b2 = np.cross(b3, b1c)
    b2 = b2 / np.linalg.norm(b2, axis=-1, keepdims=True)
    b1 = np.cross(b2, b3)
    return np.stack([b1, b2, b3], -1)


def heading_rate(b3: np.ndarray, db3: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """``dpsi/dt`` (rad/s, shape (...)) that keeps the desired body-z rate at zero.

    With ``R = attitude_from_heading(b3, heading)``, the body z rate is ``b2 . db1``; setting it
    to zero gives ``dpsi = (b2 . db3)(b3 . c) / (b2 . c_perp)`` with ``c = (cos psi, sin psi, 0)``
    and ``c_perp = (-sin psi, cos psi, 0)``.
    """
    R = attitude_from_heading(b3, heading)
    b2 = R[..., :, 1]
    c = np.concatenate([heading, np.zeros(heading.shape[:-1] + (1,))], -1)
    c_perp = np.stack([-heading[..., 1], heading[..., 0], np.zeros(heading.shape[:-1])], -1)
    return (_dot(b2, db3) * _dot(b3, c) / _dot(b2, c_perp))[..., 0]


def flat_attitude(
    acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray, heading: np.ndarray, gravity: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal desired attitude, angular velocity and acceleration from flatness.

    Args:
        acc, jerk, snap: (..., 3) reference derivatives, inertial.
        heading: (..., 2) ``(cos psi, sin psi)`` of the zero-body-z-rate yaw reference.

    Returns:
        ``R_des`` (..., 3, 3), ``w_des`` (..., 3) rad/s and ``dw_des`` (..., 3) rad/s^2, both in
        the desired body frame (their z components are zero).
    """
    b3, db3, ddb3 = thrust_direction_derivatives(acc, jerk, snap, gravity)
    R = attitude_from_heading(b3, heading)
    w = _mT_v(R, np.cross(b3, db3))
    dw = _mT_v(R, np.cross(b3, ddb3))
    return R, w, dw


@dataclass(frozen=True)
class Gains:
    """SE(3) gains on the total wrench (N/m, N s/m, N m/rad, N m s/rad)."""

    kp: float
    kv: float
    kR: float
    kw: float


@dataclass(frozen=True)
class WrenchCommand:
    """Output of :func:`se3_wrench`; leading batch shape (...).

    Attributes:
        wrench: (..., 4) ``(f_z, tau_x, tau_y, tau_z)`` in the body frame, N and N m.
        R_des: (..., 3, 3) desired attitude.
        e_R: (..., 3) attitude error, eq. (9).
        e_w: (..., 3) angular-velocity error, eq. (10), rad/s.
    """

    wrench: np.ndarray
    R_des: np.ndarray
    e_R: np.ndarray
    e_w: np.ndarray


def desired_force(
    pos_error: np.ndarray, vel_error: np.ndarray, acc: np.ndarray, mass: float | np.ndarray,
    gains: Gains, gravity: float,
) -> np.ndarray:
    """Eq. (7): ``F_des = -k_p e_p - k_v e_v - m g e3 + m acc``, (..., 3) N, inertial.

    Args:
        pos_error, vel_error: (..., 3) e_p (m) and e_v (m/s), inertial.
        acc: (..., 3) reference acceleration, m/s^2.
        mass: kg, scalar or (...).
        gains: only k_p and k_v are used.
        gravity: m/s^2.
    """
    m = np.asarray(mass, float)[..., None] if np.ndim(mass) else float(mass)
    return -gains.kp * pos_error - gains.kv * vel_error - m * gravity * E3 + m * acc


def attitude_error(
    F_des: np.ndarray, heading: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Desired attitude (``b3_des = -F_des / |F_des|`` and the heading) and eq. (9)'s ``e_R``.

    Args:
        F_des: (..., 3) desired force of eq. (7), N, inertial.
        heading: (..., 2) ``(cos psi, sin psi)``.
        R: (..., 3, 3) attitude.

    Returns:
        ``R_des`` (..., 3, 3) and ``e_R`` (..., 3).
    """
    b3_des = -F_des / np.linalg.norm(F_des, axis=-1, keepdims=True)
    R_des = attitude_from_heading(b3_des, heading)
    RtRd = np.swapaxes(R, -1, -2) @ R_des
    return R_des, 0.5 * vee(np.swapaxes(RtRd, -1, -2) - RtRd)


def se3_wrench(
    pos_error: np.ndarray, vel_error: np.ndarray, R: np.ndarray, omega: np.ndarray,
    acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray, heading: np.ndarray,
    mass: float | np.ndarray, inertia: np.ndarray, gains: Gains, gravity: float,
) -> WrenchCommand:
    """Total SE(3) wrench of eqs. (7)-(10) for a batch of (measured) states.

    Args:
        pos_error: (..., 3) ``e_p = h - sigma``, m, inertial.
        vel_error: (..., 3) ``e_v = v - dsigma``, m/s, inertial.
        R: (..., 3, 3) measured attitude; omega: (..., 3) measured body rates, rad/s.
        acc, jerk, snap: (..., 3) reference derivatives, inertial.
        heading: (..., 2) ``(cos psi, sin psi)`` of the yaw reference.
        mass: kg (scalar or (...)); inertia: (3, 3) or (..., 3, 3) kg m^2, body frame.
        gravity: m/s^2.
    """
    F_des = desired_force(pos_error, vel_error, acc, mass, gains, gravity)
    f_z = -np.sum(F_des * R[..., :, 2], axis=-1)
    R_des, e_R = attitude_error(F_des, heading, R)
    _, w_des, dw_des = flat_attitude(acc, jerk, snap, heading, gravity)
    RtRd = np.swapaxes(R, -1, -2) @ R_des
    w_ref = _matvec(RtRd, w_des)
    e_w = omega - w_ref
    J = np.asarray(inertia, float)
    # J (hat(w) R^T R_des w_des - R^T R_des dw_des), the last term of eq. (8).
    feedforward = np.cross(omega, w_ref) - np.einsum("...ij,...j->...i", RtRd, dw_des)
    tau = (-gains.kR * e_R - gains.kw * e_w + np.cross(omega, _matvec(J, omega))
           - _matvec(J, feedforward))
    wrench = np.concatenate([f_z[..., None], tau], -1)
    return WrenchCommand(wrench=wrench, R_des=R_des, e_R=e_R, e_w=e_w)
