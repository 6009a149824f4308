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
integrating :func:`heading_rate` along the reference (see ``cotransport_env.sim.broadcast``).  With
zero body-z rate the desired angular velocity in the inertial frame is ``b3 x db3`` and its
derivative ``b3 x d2b3``.

Frames: inertial z down, body z down, ``R`` body-to-inertial; ``w`` in the body frame.

Each equation is written once, as a compiled row function of one robot's (or one assembly's)
quantities in ``control.se3_rows`` (see there); the functions here are the batched
NumPy-facing API, loops over those rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cotransport_env.control.observation import INERTIA6, OBS_DIM, OBS_SLICES
from cotransport_env.control.se3_rows import (
    attitude_error_row,
    attitude_row,
    flat_attitude_row,
    rotation_entries,
    se3_row,
    thrust_direction_row,
)
from cotransport_env.jit import broadcast_rows, kernel, rows_kernel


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


@kernel(inline=True)
def _put(out, i, values):
    """The entries of ``values`` (a tuple) into the row ``out[i]`` of out (M, k)."""
    for k in range(len(values)):
        out[i, k] = values[k]


@kernel(inline=True)
def _put3(out, i, values):
    """The nine entries of ``values`` (row-major) into the matrix ``out[i]`` of out (M, 3, 3)."""
    for k in range(9):
        out[i, k // 3, k % 3] = values[k]


@kernel
def _thrust_direction_rows(acc, jerk, snap, g, out):
    for i in range(acc.shape[0]):
        _put3(out, i, thrust_direction_row(acc[i, 0], acc[i, 1], acc[i, 2], jerk[i, 0],
                                          jerk[i, 1], jerk[i, 2], snap[i, 0], snap[i, 1],
                                          snap[i, 2], g))


@kernel
def _attitude_rows(b3, heading, out):
    for i in range(b3.shape[0]):
        _put3(out, i, attitude_row(b3[i, 0], b3[i, 1], b3[i, 2], heading[i, 0], heading[i, 1]))


@kernel
def _flat_attitude_rows(acc, jerk, snap, heading, g, R, w, dw):
    for i in range(acc.shape[0]):
        Ri, wi, dwi = flat_attitude_row(acc[i, 0], acc[i, 1], acc[i, 2], jerk[i, 0], jerk[i, 1],
                                        jerk[i, 2], snap[i, 0], snap[i, 1], snap[i, 2],
                                        heading[i, 0], heading[i, 1], g)
        _put3(R, i, Ri)
        _put(w, i, wi)
        _put(dw, i, dwi)


@kernel
def _attitude_error_rows(F, heading, R, R_des, e_R):
    for i in range(F.shape[0]):
        Rd, _, e = attitude_error_row(F[i, 0], F[i, 1], F[i, 2], heading[i, 0], heading[i, 1],
                                      rotation_entries(R, 9 * i))
        _put3(R_des, i, Rd)
        _put(e_R, i, e)


@kernel
def _se3_rows(obs, kp, kv, kR, kw, g, wrench, R_des, e_R, e_w):
    for i in range(obs.shape[0] // OBS_DIM):
        W, Rd, eR, ew = se3_row(obs, i, kp, kv, kR, kw, g)
        _put(wrench, i, W)
        _put3(R_des, i, Rd)
        _put(e_R, i, eR)
        _put(e_w, i, ew)


def _batch(*arrays: tuple[np.ndarray, int]) -> tuple:
    """Broadcast batch shape of arrays whose last ``k`` axes are not batch axes."""
    return np.broadcast_shapes(*(np.shape(a)[:np.ndim(a) - k] for a, k in arrays))


def thrust_direction_derivatives(
    acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray, gravity: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal body z axis and its first two time derivatives from the flat outputs
    (:func:`thrust_direction_row` on each row).

    Args:
        acc, jerk, snap: (..., 3) reference derivatives, inertial, m/s^2, m/s^3, m/s^4.

    Returns:
        ``b3``, ``db3`` (1/s), ``d2b3`` (1/s^2), each (..., 3).
    """
    batch = _batch((acc, 1), (jerk, 1), (snap, 1))
    a, j, s = (broadcast_rows(v, batch, (3,)) for v in (acc, jerk, snap))
    out = np.empty((len(a), 3, 3))
    rows_kernel(_thrust_direction_rows, len(a))(a, j, s, float(gravity), out)
    out = out.reshape(batch + (3, 3))
    return out[..., 0, :], out[..., 1, :], out[..., 2, :]


def attitude_from_heading(b3: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) with body z axis ``b3`` (..., 3) and x axis in the plane of ``b3`` and
    ``b1c = (cos psi, sin psi, 0)``; ``heading`` is ``(cos psi, sin psi)`` (..., 2)."""
    batch = _batch((b3, 1), (heading, 1))
    b, h = broadcast_rows(b3, batch, (3,)), broadcast_rows(heading, batch, (2,))
    out = np.empty((len(b), 3, 3))
    rows_kernel(_attitude_rows, len(b))(b, h, out)
    return out.reshape(batch + (3, 3))


def heading_rate(b3: np.ndarray, db3: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """``dpsi/dt`` (rad/s, shape (...)) that keeps the desired body-z rate at zero.

    With ``R = attitude_from_heading(b3, heading)``, the body z rate is ``b2 . db1``; setting it
    to zero gives ``dpsi = (b2 . db3)(b3 . c) / (b2 . c_perp)`` with ``c = (cos psi, sin psi, 0)``
    and ``c_perp = (-sin psi, cos psi, 0)``.
    """
    heading = np.asarray(heading, float)
    b2 = attitude_from_heading(b3, heading)[..., :, 1]
    zero = np.zeros(heading.shape[:-1])
    c = np.stack([heading[..., 0], heading[..., 1], zero], -1)
    c_perp = np.stack([-heading[..., 1], heading[..., 0], zero], -1)
    dot = lambda a, b: np.sum(a * b, axis=-1)  # noqa: E731
    return dot(b2, db3) * dot(b3, c) / dot(b2, c_perp)


def flat_attitude(
    acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray, heading: np.ndarray, gravity: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal desired attitude, angular velocity and acceleration from flatness
    (:func:`flat_attitude_row` on each row).

    Args:
        acc, jerk, snap: (..., 3) reference derivatives, inertial.
        heading: (..., 2) ``(cos psi, sin psi)`` of the zero-body-z-rate yaw reference.

    Returns:
        ``R_des`` (..., 3, 3), ``w_des`` (..., 3) rad/s and ``dw_des`` (..., 3) rad/s^2, both in
        the desired body frame (their z components are zero).
    """
    batch = _batch((acc, 1), (jerk, 1), (snap, 1), (heading, 1))
    a, j, s = (broadcast_rows(v, batch, (3,)) for v in (acc, jerk, snap))
    h = broadcast_rows(heading, batch, (2,))
    M = len(a)
    R, w, dw = np.empty((M, 3, 3)), np.empty((M, 3)), np.empty((M, 3))
    rows_kernel(_flat_attitude_rows, M)(a, j, s, h, float(gravity), R, w, dw)
    return R.reshape(batch + (3, 3)), w.reshape(batch + (3,)), dw.reshape(batch + (3,))


def attitude_error(
    F_des: np.ndarray, heading: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Desired attitude (``b3_des = -F_des / |F_des|`` and the heading) and eq. (9)'s ``e_R``
    (:func:`attitude_error_row`).

    Args:
        F_des: (..., 3) desired force of eq. (7), N, inertial.
        heading: (..., 2) ``(cos psi, sin psi)``.
        R: (..., 3, 3) attitude.

    Returns:
        ``R_des`` (..., 3, 3) and ``e_R`` (..., 3).
    """
    batch = _batch((F_des, 1), (heading, 1), (R, 2))
    F, h = broadcast_rows(F_des, batch, (3,)), broadcast_rows(heading, batch, (2,))
    Rf = broadcast_rows(R, batch, (3, 3))
    M = len(F)
    R_des, e_R = np.empty((M, 3, 3)), np.empty((M, 3))
    _attitude_error_rows(F, h, Rf.reshape(M * 9), R_des, e_R)
    return R_des.reshape(batch + (3, 3)), e_R.reshape(batch + (3,))


def inertia_entries(J: np.ndarray) -> np.ndarray:
    """The six entries ``(xx, yy, zz, xy, xz, yz)`` (..., 6) of symmetric inertias (..., 3, 3)."""
    J = np.asarray(J, float)
    return np.stack([J[..., i, j] for i, j in INERTIA6], -1)


def se3_wrench(
    pos_error: np.ndarray, vel_error: np.ndarray, R: np.ndarray, omega: np.ndarray,
    acc: np.ndarray, jerk: np.ndarray, snap: np.ndarray, heading: np.ndarray,
    mass: float | np.ndarray, inertia: np.ndarray, gains: Gains, gravity: float,
) -> WrenchCommand:
    """Total SE(3) wrench of eqs. (7)-(10) for a batch of (measured) states (:func:`se3_row`).

    Args:
        pos_error: (..., 3) ``e_p = h - sigma``, m, inertial.
        vel_error: (..., 3) ``e_v = v - dsigma``, m/s, inertial.
        R: (..., 3, 3) measured attitude; omega: (..., 3) measured body rates, rad/s.
        acc, jerk, snap: (..., 3) reference derivatives, inertial.
        heading: (..., 2) ``(cos psi, sin psi)`` of the yaw reference.
        mass: kg (scalar or (...)); inertia: (3, 3) or (..., 3, 3) kg m^2, body frame.
        gravity: m/s^2.
    """
    J6 = inertia_entries(inertia)
    batch = _batch((pos_error, 1), (vel_error, 1), (R, 2), (omega, 1), (acc, 1), (jerk, 1),
                   (snap, 1), (heading, 1), (mass, 0), (J6, 1))
    fields = {"pos_error": (pos_error, (3,)), "vel_error": (vel_error, (3,)),
              "rotation": (np.reshape(R, np.shape(R)[:-2] + (9,)), (9,)),
              "omega": (omega, (3,)), "ref_acc": (acc, (3,)), "ref_jerk": (jerk, (3,)),
              "ref_snap": (snap, (3,)), "heading": (heading, (2,)), "mass": (mass, ()),
              "inertia": (J6, (6,))}
    M = int(np.prod(batch))
    obs = np.zeros((M, OBS_DIM))
    for name, (value, tail) in fields.items():
        obs[:, OBS_SLICES[name]] = broadcast_rows(value, batch, tail).reshape(M, -1)
    wrench, R_des, e_R, e_w = np.empty((M, 4)), np.empty((M, 3, 3)), np.empty((M, 3)), \
        np.empty((M, 3))
    _se3_rows(obs.reshape(-1), float(gains.kp), float(gains.kv), float(gains.kR), float(gains.kw),
              float(gravity), wrench, R_des, e_R, e_w)
    return WrenchCommand(wrench=wrench.reshape(batch + (4,)), R_des=R_des.reshape(batch + (3, 3)),
                         e_R=e_R.reshape(batch + (3,)), e_w=e_w.reshape(batch + (3,)))


def se3_from_observation(o: dict[str, np.ndarray], gains: Gains, gravity: float,
                         pos_error: np.ndarray | None = None) -> WrenchCommand:
    """:func:`se3_wrench` of observations split by ``control.observation.split_observation``.

    Every field is read by its name, so no caller passes the ten state and reference arguments
    by position.  ``pos_error``: (..., 3) m, inertial, in place of ``o["pos_error"]`` (an
    integral controller's shifted error); gravity: m/s^2.
    """
    e_p = o["pos_error"] if pos_error is None else pos_error
    return se3_wrench(e_p, o["vel_error"], o["rotation"], o["omega"], o["ref_acc"],
                      o["ref_jerk"], o["ref_snap"], o["heading"], o["mass"], o["inertia"],
                      gains, gravity)
