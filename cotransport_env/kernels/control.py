"""Compiled (Numba) distributed wrench controller: eqs. (7)-(25) for one robot per row.

The same arithmetic as ``control.se3_wrench`` followed by the analytic branch of
``allocation.allocate`` (segment form of (14), eqs. 23-25 with the corrected eq. 25), on scalars,
one observation row at a time.  Rows whose problem (14) is infeasible, or whose inputs are not
finite, are flagged and left to the NumPy fallback of ``allocation`` (rare, and exact there).
Why compiled: see ``kernels/dynamics.py``; at one environment the NumPy controller spends
about 0.5 ms in interpreter overhead per step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FEASIBILITY_TOL = 1e-12  # the same tolerance as allocation.FEASIBILITY_TOL


@njit(cache=True)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def _attitude(b30, b31, b32, h0, h1, R):
    """``control.attitude_from_heading`` into R (3, 3)."""
    c0, c1, c2 = _cross(b30, b31, b32, h0, h1, 0.0)
    nrm = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    c0, c1, c2 = c0 / nrm, c1 / nrm, c2 / nrm
    a0, a1, a2 = _cross(c0, c1, c2, b30, b31, b32)
    R[0, 0], R[1, 0], R[2, 0] = a0, a1, a2
    R[0, 1], R[1, 1], R[2, 1] = c0, c1, c2
    R[0, 2], R[1, 2], R[2, 2] = b30, b31, b32


@njit(cache=True)
def _flat_rates(o, g, Rn, w_des, dw_des):
    """``control.flat_attitude``: nominal w_des, dw_des (desired body frame)."""
    u0, u1, u2 = -o[18], -o[19], g - o[20]
    du0, du1, du2 = -o[21], -o[22], -o[23]
    dd0, dd1, dd2 = -o[24], -o[25], -o[26]
    n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    b0, b1, b2 = u0 / n, u1 / n, u2 / n
    dn = b0 * du0 + b1 * du1 + b2 * du2
    d0, d1, d2 = (du0 - b0 * dn) / n, (du1 - b1 * dn) / n, (du2 - b2 * dn) / n
    ddn = d0 * du0 + d1 * du1 + d2 * du2 + b0 * dd0 + b1 * dd1 + b2 * dd2
    e0 = (dd0 - 2.0 * d0 * dn - b0 * ddn) / n
    e1 = (dd1 - 2.0 * d1 * dn - b1 * ddn) / n
    e2 = (dd2 - 2.0 * d2 * dn - b2 * ddn) / n
    _attitude(b0, b1, b2, o[27], o[28], Rn)
    wi = _cross(b0, b1, b2, d0, d1, d2)
    dwi = _cross(b0, b1, b2, e0, e1, e2)
    for i in range(3):
        w_des[i] = Rn[0, i] * wi[0] + Rn[1, i] * wi[1] + Rn[2, i] * wi[2]
        dw_des[i] = Rn[0, i] * dwi[0] + Rn[1, i] * dwi[1] + Rn[2, i] * dwi[2]


@njit(cache=True)
def _se3(o, kp, kv, kR, kw, g, scratch, out):
    """``control.se3_wrench`` for one observation row ``o``; the total wrench into ``out``.

    ``scratch`` is a (4, 3, 3) work array (no allocation per row)."""
    m = o[32]
    Rd, Rn, A, v = scratch[0], scratch[1], scratch[2], scratch[3]
    F0 = -kp * o[0] - kv * o[3] + m * o[18]
    F1 = -kp * o[1] - kv * o[4] + m * o[19]
    F2 = -kp * o[2] - kv * o[5] + m * o[20] - m * g
    f_z = -(F0 * o[8] + F1 * o[11] + F2 * o[14])  # -F_des . R e3
    nF = math.sqrt(F0 * F0 + F1 * F1 + F2 * F2)
    _attitude(-F0 / nF, -F1 / nF, -F2 / nF, o[27], o[28], Rd)
    w_des, dw_des, w_ref = v[0], v[1], v[2]
    _flat_rates(o, g, Rn, w_des, dw_des)
    for i in range(3):  # A = R^T R_des
        for j in range(3):
            A[i, j] = o[6 + i] * Rd[0, j] + o[9 + i] * Rd[1, j] + o[12 + i] * Rd[2, j]
    eR0 = 0.5 * (A[1, 2] - A[2, 1])
    eR1 = 0.5 * (A[2, 0] - A[0, 2])
    eR2 = 0.5 * (A[0, 1] - A[1, 0])
    for i in range(3):
        w_ref[i] = A[i, 0] * w_des[0] + A[i, 1] * w_des[1] + A[i, 2] * w_des[2]
    w0, w1, w2 = o[15], o[16], o[17]
    c0, c1, c2 = _cross(w0, w1, w2, w_ref[0], w_ref[1], w_ref[2])
    ff0 = c0 - (A[0, 0] * dw_des[0] + A[0, 1] * dw_des[1] + A[0, 2] * dw_des[2])
    ff1 = c1 - (A[1, 0] * dw_des[0] + A[1, 1] * dw_des[1] + A[1, 2] * dw_des[2])
    ff2 = c2 - (A[2, 0] * dw_des[0] + A[2, 1] * dw_des[1] + A[2, 2] * dw_des[2])
    Jxx, Jyy, Jzz, Jxy, Jxz, Jyz = o[33], o[34], o[35], o[36], o[37], o[38]
    jw0 = Jxx * w0 + Jxy * w1 + Jxz * w2
    jw1 = Jxy * w0 + Jyy * w1 + Jyz * w2
    jw2 = Jxz * w0 + Jyz * w1 + Jzz * w2
    g0, g1, g2 = _cross(w0, w1, w2, jw0, jw1, jw2)
    out[0] = f_z
    out[1] = -kR * eR0 - kw * (w0 - w_ref[0]) + g0 - (Jxx * ff0 + Jxy * ff1 + Jxz * ff2)
    out[2] = -kR * eR1 - kw * (w1 - w_ref[1]) + g1 - (Jxy * ff0 + Jyy * ff1 + Jyz * ff2)
    out[3] = -kR * eR2 - kw * (w2 - w_ref[2]) + g2 - (Jxz * ff0 + Jyz * ff1 + Jzz * ff2)


@njit(cache=True)
def _allocate(wz, tx, ty, tz, d, ca, sa, minv, f_max, f, fb, nv, info):
    """Analytic branch of ``allocation.allocate`` for one share; True when (14) is feasible.

    Writes the thrusts into ``f`` (4,) and ``(p_min, p_max, p_star, tau_cy', y, tau_cx,
    tau_cy)`` into ``info`` (7,); ``fb``, ``nv`` are (4,) work arrays.
    """
    tcx = ca * tx + sa * ty
    tcy = -sa * tx + ca * ty
    info[5], info[6] = tcx, tcy
    q1, q2 = ca * tcx + d * sa * wz, sa * tcx - d * ca * wz
    lo, hi = -np.inf, np.inf
    for k in range(4):
        fb[k] = minv[k, 0] * wz + minv[k, 1] * q1 + minv[k, 2] * q2 + minv[k, 3] * tz
        nv[k] = -minv[k, 1] * sa + minv[k, 2] * ca
    for k in range(4):
        if nv[k] > 0:
            lo = max(lo, -fb[k] / nv[k])
            hi = min(hi, (f_max - fb[k]) / nv[k])
        elif nv[k] < 0:
            lo = max(lo, (f_max - fb[k]) / nv[k])
            hi = min(hi, -fb[k] / nv[k])
        elif not (0.0 <= fb[k] <= f_max):
            lo, hi = np.inf, -np.inf
    if not lo <= hi + FEASIBILITY_TOL:
        return False
    bias = d * wz
    p_min = min(lo, hi) - bias
    p_max = hi - bias
    p_star = min(abs(p_min), abs(p_max))  # eq. (23)
    tau_adj = bias - p_star + 2.0 * max(tcy, 0.0)  # eq. (25) as corrected in allocation
    y = min(max(tau_adj, bias - p_star), bias + p_star)  # eq. (24): band, then segment
    y = min(max(y, lo), hi)
    for k in range(4):
        f[k] = min(max(fb[k] + y * nv[k], 0.0), f_max)
    info[0], info[1], info[2], info[3], info[4] = p_min, p_max, p_star, tau_adj, y
    return True


@njit(cache=True)
def controller_kernel(obs, kp, kv, kR, kw, g, minv, f_max, thrusts, feasible, wrench):
    """Distributed controller for every row of ``obs`` (M, OBS_DIM), float64.

    Writes ``thrusts`` (M, 4) in N, ``feasible`` (M,) and the robot's total SE(3) ``wrench``
    (M, 4); rows with ``feasible`` False (infeasible (14) or non-finite input) are left for the
    NumPy fallback.
    """
    scratch = np.empty((4, 3, 3))
    fb, nv, info = np.empty(4), np.empty(4), np.empty(7)
    for i in range(obs.shape[0]):
        o = obs[i]
        ok = True
        for j in range(o.shape[0]):
            if not math.isfinite(o[j]):
                ok = False
        if not ok:
            feasible[i] = False
            continue
        _se3(o, kp, kv, kR, kw, g, scratch, wrench[i])
        N = o[39]
        alpha = math.atan2(o[31], o[30])
        feasible[i] = _allocate(wrench[i, 0] / N, wrench[i, 1] / N, wrench[i, 2] / N,
                                wrench[i, 3] / N, o[29], math.cos(alpha), math.sin(alpha),
                                minv, f_max, thrusts[i], fb, nv, info)
