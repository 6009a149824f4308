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

Each equation is one compiled row function of one robot's (or one assembly's) quantities
(``*_row``, see ``cotransport_env.jit``): a pure function of scalars that returns tuples (a
rotation is its nine entries, row-major), so that LLVM can run a loop over rows that calls it in
the CPU's vector registers, one row per lane (``control.distributed.controller_block``);
:func:`se3_row` reads one robot's observation row (``control.observation``), whose inertia is
its six entries ``(xx, yy, zz, xy, xz, yz)``. The batched functions below are loops over those
rows; the distributed controller and the simulator's tracking error call the rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cotransport_env.control.observation import (
    HEADING,
    INERTIA,
    INERTIA6,
    MASS,
    OBS_DIM,
    OBS_SLICES,
    OMEGA,
    POS_ERROR,
    REF_ACC,
    REF_JERK,
    REF_SNAP,
    ROTATION,
    VEL_ERROR,
    entry,
    strided_entry,
)
from cotransport_env.jit import broadcast_rows, kernel, rows_kernel
from cotransport_env.physics.so3 import cross


@kernel(inline=True)
def thrust_direction_row(a0, a1, a2, j0, j1, j2, s0, s1, s2, g):
    """Nominal body z axis and its first two derivatives from the flat outputs (one row).

    ``b3 = u / |u|`` with ``u = g e3 - acc`` (the specific thrust direction, inertial, z down).

    Args:
        a0, a1, a2 / j0, j1, j2 / s0, s1, s2: reference acceleration (m/s^2), jerk (m/s^3) and
            snap (m/s^4), inertial.
        g: m/s^2.

    Returns:
        A 9-tuple: ``b3``, ``db3`` (1/s) and ``d2b3`` (1/s^2).
    """
    u0, u1, u2 = -a0, -a1, g - a2
    du0, du1, du2 = -j0, -j1, -j2
    dd0, dd1, dd2 = -s0, -s1, -s2
    n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    b0, b1, b2 = u0 / n, u1 / n, u2 / n
    dn = b0 * du0 + b1 * du1 + b2 * du2
    d0, d1, d2 = (du0 - b0 * dn) / n, (du1 - b1 * dn) / n, (du2 - b2 * dn) / n
    ddn = d0 * du0 + d1 * du1 + d2 * du2 + b0 * dd0 + b1 * dd1 + b2 * dd2
    return (b0, b1, b2, d0, d1, d2, (dd0 - 2.0 * d0 * dn - b0 * ddn) / n,
            (dd1 - 2.0 * d1 * dn - b1 * ddn) / n, (dd2 - 2.0 * d2 * dn - b2 * ddn) / n)


@kernel(inline=True)
def attitude_row(b30, b31, b32, h0, h1):
    """Rotation with body z axis ``b3`` and x axis in the plane of ``b3`` and ``b1c = (cos psi,
    sin psi, 0)``, heading ``(h0, h1) = (cos psi, sin psi)``: ``b2 = b3 x b1c / |.|``,
    ``b1 = b2 x b3``; returns its nine entries, row-major."""
    c0, c1, c2 = cross(b30, b31, b32, h0, h1, 0.0)
    nrm = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    c0, c1, c2 = c0 / nrm, c1 / nrm, c2 / nrm
    a0, a1, a2 = cross(c0, c1, c2, b30, b31, b32)
    return a0, c0, b30, a1, c1, b31, a2, c2, b32


@kernel(inline=True)
def flat_attitude_row(a0, a1, a2, j0, j1, j2, s0, s1, s2, h0, h1, g):
    """Nominal desired attitude ``R`` (nine entries, row-major), angular velocity ``w_des``
    rad/s and acceleration ``dw_des`` rad/s^2 (3-tuples, desired body frame) from flatness,
    for the reference derivatives of :func:`thrust_direction_row` and the heading
    ``(h0, h1)``; returns ``(R, w_des, dw_des)``.  With zero body-z rate, ``w`` is
    ``b3 x db3`` and ``dw`` is ``b3 x d2b3`` (inertial), rotated into the desired body frame."""
    B = thrust_direction_row(a0, a1, a2, j0, j1, j2, s0, s1, s2, g)
    R = attitude_row(B[0], B[1], B[2], h0, h1)
    wi = cross(B[0], B[1], B[2], B[3], B[4], B[5])
    dwi = cross(B[0], B[1], B[2], B[6], B[7], B[8])
    w = (R[0] * wi[0] + R[3] * wi[1] + R[6] * wi[2],  # R^T wi
         R[1] * wi[0] + R[4] * wi[1] + R[7] * wi[2],
         R[2] * wi[0] + R[5] * wi[1] + R[8] * wi[2])
    dw = (R[0] * dwi[0] + R[3] * dwi[1] + R[6] * dwi[2],
          R[1] * dwi[0] + R[4] * dwi[1] + R[7] * dwi[2],
          R[2] * dwi[0] + R[5] * dwi[1] + R[8] * dwi[2])
    return R, w, dw


@kernel(inline=True)
def desired_force_row(e0, e1, e2, v0, v1, v2, a0, a1, a2, m, kp, kv, g):
    """Eq. (7): ``F = -k_p e_p - k_v e_v - m g e3 + m acc``, N, inertial (a 3-tuple), for
    the position error ``(e0, e1, e2)`` m, velocity error ``(v0, v1, v2)`` m/s and reference
    acceleration ``(a0, a1, a2)`` m/s^2."""
    return (-kp * e0 - kv * v0 + m * a0, -kp * e1 - kv * v1 + m * a1,
            -kp * e2 - kv * v2 + m * a2 - m * g)


@kernel(inline=True)
def attitude_error_row(F0, F1, F2, h0, h1, R):
    """Desired attitude ``R_des`` from ``b3_des = -F / |F|`` and the heading ``(h0, h1)``,
    and eq. (9)'s ``e_R`` for the attitude ``R`` (nine entries, row-major); returns
    ``(R_des, A, e_R)`` with ``A = R^T R_des`` (row-major 9-tuples) and ``e_R`` a 3-tuple."""
    nF = math.sqrt(F0 * F0 + F1 * F1 + F2 * F2)
    Rd = attitude_row(-F0 / nF, -F1 / nF, -F2 / nF, h0, h1)
    # R^T R_des entry by entry, constant indices only: a tuple indexed by a variable keeps
    # an IndexError path, a call in a cached kernel, and the loop over lanes stays scalar
    A = (R[0] * Rd[0] + R[3] * Rd[3] + R[6] * Rd[6], R[0] * Rd[1] + R[3] * Rd[4] + R[6] * Rd[7],
         R[0] * Rd[2] + R[3] * Rd[5] + R[6] * Rd[8], R[1] * Rd[0] + R[4] * Rd[3] + R[7] * Rd[6],
         R[1] * Rd[1] + R[4] * Rd[4] + R[7] * Rd[7], R[1] * Rd[2] + R[4] * Rd[5] + R[7] * Rd[8],
         R[2] * Rd[0] + R[5] * Rd[3] + R[8] * Rd[6], R[2] * Rd[1] + R[5] * Rd[4] + R[8] * Rd[7],
         R[2] * Rd[2] + R[5] * Rd[5] + R[8] * Rd[8])
    e_R = (0.5 * (A[5] - A[7]), 0.5 * (A[6] - A[2]), 0.5 * (A[1] - A[3]))  # vee(Rd^T R - A) / 2
    return Rd, A, e_R


@kernel(inline=True)
def rotation_entries(y, i):
    """The nine entries ``y[i:i+9]`` of a rotation stored row-major, as a tuple."""
    return (y[i], y[i + 1], y[i + 2], y[i + 3], y[i + 4], y[i + 5], y[i + 6], y[i + 7],
            y[i + 8])


@kernel(inline=True)
def _o3(x, base, step, k):
    """Entries ``k .. k+2`` of the observation at ``x[base + j * step]``
    (``control.observation.strided_entry``) as a 3-tuple of float64."""
    return (strided_entry(x, base, step, k), strided_entry(x, base, step, k + 1),
            strided_entry(x, base, step, k + 2))


@kernel(inline=True)
def se3_row(obs, i, kp, kv, kR, kw, g):
    """Eqs. (7)-(10) for the observation row ``i`` of one robot (``control.observation``) of
    the flat rows ``obs`` (M OBS_DIM,) (any real dtype, computed in float64): returns
    ``(wrench, R_des, e_R, e_w)``, the total wrench ``(f_z, tau)`` N and N m, the desired
    attitude (row-major) and the errors of eqs. (9)-(10).  ``kp, kv, kR, kw`` are the gains
    and ``g`` gravity.

    It is :func:`flat_reference_row` (what depends only on the broadcast reference) followed
    by :func:`se3_feedback_row` (what depends on the robot's measurement).
    """
    _, w_des, dw_des = flat_reference_row(obs, i, g)
    return se3_feedback_row(obs, i, w_des, dw_des, kp, kv, kR, kw, g)


@kernel(inline=True)
def flat_reference_row(obs, i, g):
    """The part of eqs. (7)-(10) that depends on the broadcast reference only: the nominal
    ``(R, w_des, dw_des)`` of :func:`flat_attitude_row` from the reference fields of the
    observation row ``i`` of the flat rows ``obs``.  The same for every robot that observes the
    same reference."""
    b = i * OBS_DIM
    a, j, s = _o3(obs, b, 1, REF_ACC), _o3(obs, b, 1, REF_JERK), _o3(obs, b, 1, REF_SNAP)
    return flat_attitude_row(a[0], a[1], a[2], j[0], j[1], j[2], s[0], s[1], s[2],
                             entry(obs, i, HEADING), entry(obs, i, HEADING + 1), g)


@kernel(inline=True)
def se3_feedback_row(obs, i, w_des, dw_des, kp, kv, kR, kw, g):
    """Eqs. (7)-(10) for the observation row ``i`` of the flat rows ``obs`` given the nominal
    ``w_des``, ``dw_des`` (3-tuples) of its reference (:func:`flat_reference_row`); returns
    ``(wrench, R_des, e_R, e_w)`` as :func:`se3_row` (:func:`se3_feedback_at` on the row)."""
    return se3_feedback_at(obs, i * OBS_DIM, 1, w_des, dw_des, kp, kv, kR, kw, g)


@kernel(inline=True)
def se3_feedback_at(x, base, step, w_des, dw_des, kp, kv, kR, kw, g):
    """:func:`se3_feedback_row` for the observation laid out at ``x[base + j * step]``
    (entry ``j``; ``control.observation.strided_entry``): a row (``step = 1``) or one lane
    of a block of observations transposed, lane last (``base`` the lane, ``step`` the
    block's lanes), the layout in which a loop over lanes runs in the CPU's vector registers
    (``control.distributed.controller_block``).

    A pure function of scalars (the observation is read, in float64, never copied)."""
    m = strided_entry(x, base, step, MASS)
    e, v = _o3(x, base, step, POS_ERROR), _o3(x, base, step, VEL_ERROR)
    a = _o3(x, base, step, REF_ACC)
    F = desired_force_row(e[0], e[1], e[2], v[0], v[1], v[2], a[0], a[1], a[2], m, kp, kv, g)
    R = (_o3(x, base, step, ROTATION) + _o3(x, base, step, ROTATION + 3)
         + _o3(x, base, step, ROTATION + 6))
    f_z = -(F[0] * R[2] + F[1] * R[5] + F[2] * R[8])  # -F_des . R e3
    R_des, A, e_R = attitude_error_row(F[0], F[1], F[2], strided_entry(x, base, step, HEADING),
                                       strided_entry(x, base, step, HEADING + 1), R)
    w0, w1, w2 = _o3(x, base, step, OMEGA)
    r0 = A[0] * w_des[0] + A[1] * w_des[1] + A[2] * w_des[2]  # w_ref = R^T R_des w_des
    r1 = A[3] * w_des[0] + A[4] * w_des[1] + A[5] * w_des[2]
    r2 = A[6] * w_des[0] + A[7] * w_des[1] + A[8] * w_des[2]
    e_w = (w0 - r0, w1 - r1, w2 - r2)
    c0, c1, c2 = cross(w0, w1, w2, r0, r1, r2)
    # hat(w) R^T R_des w_des - R^T R_des dw_des, the bracket of eq. (8)'s last term
    ff0 = c0 - (A[0] * dw_des[0] + A[1] * dw_des[1] + A[2] * dw_des[2])
    ff1 = c1 - (A[3] * dw_des[0] + A[4] * dw_des[1] + A[5] * dw_des[2])
    ff2 = c2 - (A[6] * dw_des[0] + A[7] * dw_des[1] + A[8] * dw_des[2])
    J = INERTIA
    (Jxx, Jyy, Jzz), (Jxy, Jxz, Jyz) = _o3(x, base, step, J), _o3(x, base, step, J + 3)
    jw0 = Jxx * w0 + Jxy * w1 + Jxz * w2
    jw1 = Jxy * w0 + Jyy * w1 + Jyz * w2
    jw2 = Jxz * w0 + Jyz * w1 + Jzz * w2
    g0, g1, g2 = cross(w0, w1, w2, jw0, jw1, jw2)
    wrench = (f_z,
              -kR * e_R[0] - kw * e_w[0] + g0 - (Jxx * ff0 + Jxy * ff1 + Jxz * ff2),
              -kR * e_R[1] - kw * e_w[1] + g1 - (Jxy * ff0 + Jyy * ff1 + Jyz * ff2),
              -kR * e_R[2] - kw * e_w[2] + g2 - (Jxz * ff0 + Jyz * ff1 + Jzz * ff2))
    return wrench, R_des, e_R, e_w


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
