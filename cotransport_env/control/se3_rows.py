"""The compiled row functions of the SE(3) controller (eqs. 7-10) and its flatness feed-forward.

The method (the equations as corrected in NOTES.md, the desired attitude from ``b3_des`` and
the broadcast heading, the frames) is described in the docstring of ``control.se3``, which is
the batched NumPy-facing API over these functions.

Each equation is one compiled row function of one robot's (or one assembly's) quantities
(``*_row``, see ``cotransport_env.jit``): a pure function of scalars that returns tuples (a
rotation is its nine entries, row-major), so that LLVM can run a loop over rows that calls it in
the CPU's vector registers, one row per lane (``control.distributed.controller_block``);
:func:`se3_row` reads one robot's observation row (``control.observation``), whose inertia is
its six entries ``(xx, yy, zz, xy, xz, yz)``. The batched functions of ``control.se3`` are
loops over those rows; the distributed controller and the simulator's tracking error call
the rows.
"""

from __future__ import annotations

import math

from cotransport_env.control.observation import (
    HEADING,
    INERTIA,
    MASS,
    OBS_DIM,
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
from cotransport_env.jit import kernel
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
