"""Compiled (Numba) analytic allocation over a batch: ``allocation.allocate`` without the
fallback, which stays in NumPy (exact, and needed only for the infeasible rows).

Why compiled: the NumPy closed form spends about 1 us per problem in some forty whole-array
passes (``benchmarks/bench_allocation.py``); one pass over the rows costs a few tens of ns.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cotransport_env.kernels.control import _allocate


@njit(cache=True)
def allocate_kernel(w, d, alpha, minv, mix, f_max, thrusts, feasible, finite, out, w_c):
    """Eqs. (11)-(25) for every row.

    Args:
        w: (M, 4) object-frame shares; d, alpha: (M,) attachments (m, rad).
        minv: (4, 4) inverse of eq. (1); mix: (4, 4) eq. (1) itself (for the y-torque row).
        f_max: rotor limit, N.
        thrusts: (M, 4) output, N; feasible, finite: (M,) outputs.
        out: (M, 5) output ``(p_min, p_max, p_star, tau_cy', y_torque)``, NaN where (14) is
            infeasible (y_torque always the achieved one of the returned thrusts).
        w_c: (M, 4) output, the control-frame share (eq. 12).
    """
    fb, nv, info = np.empty(4), np.empty(4), np.empty(7)
    for i in range(w.shape[0]):
        ok = math.isfinite(d[i]) and math.isfinite(alpha[i])
        for k in range(4):
            ok = ok and math.isfinite(w[i, k])
        finite[i] = ok
        if not ok:  # a hover share: equal rotor thrusts, no torque about the quadrotor
            h = w[i, 0] / 4.0 if math.isfinite(w[i, 0]) else 0.0
            for k in range(4):
                thrusts[i, k] = min(max(h, 0.0), f_max)
            feasible[i] = False
            for k in range(4):
                out[i, k] = np.nan
                w_c[i, k] = 0.0
            out[i, 4] = 0.0
            continue
        ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
        feasible[i] = _allocate(w[i, 0], w[i, 1], w[i, 2], w[i, 3], d[i], ca, sa, minv, f_max,
                                thrusts[i], fb, nv, info)
        w_c[i, 0], w_c[i, 1], w_c[i, 2], w_c[i, 3] = w[i, 0], info[5], info[6], w[i, 3]
        y = 0.0
        for k in range(4):  # row 3 of W_c (eq. 13): d M_1 - sin(a) M_2 + cos(a) M_3
            y += (d[i] * mix[0, k] - sa * mix[1, k] + ca * mix[2, k]) * thrusts[i, k]
        out[i, 4] = y
        for k in range(4):
            out[i, k] = info[k] if feasible[i] else np.nan


@njit(cache=True)
def _solve_small(G, h, n):
    """Solve the leading n x n system G x = h in place (Gaussian elimination, partial
    pivoting); the solution overwrites h[:n]."""
    for col in range(n):
        piv = col
        for r in range(col + 1, n):
            if abs(G[r, col]) > abs(G[piv, col]):
                piv = r
        if piv != col:
            for k in range(n):
                G[col, k], G[piv, k] = G[piv, k], G[col, k]
            h[col], h[piv] = h[piv], h[col]
        for r in range(col + 1, n):
            f = G[r, col] / G[col, col]
            for k in range(col, n):
                G[r, k] -= f * G[col, k]
            h[r] -= f * h[col]
    for col in range(n - 1, -1, -1):
        s = h[col]
        for k in range(col + 1, n):
            s -= G[col, k] * h[k]
        h[col] = s / G[col, col]


@njit(cache=True)
def box_lsq_kernel(a, b, ub, x_out):
    """``allocation.box_lsq`` compiled: exact ``min ||a x - b||^2, 0 <= x <= ub`` for a batch
    of full-rank 4x4 problems by enumerating the 3^4 active-set patterns.

    Args:
        a: (k, 4, 4); b: (k, 4); ub: upper bound; x_out: (k, 4) output.
    """
    G, h, x, free = np.empty((4, 4)), np.empty(4), np.empty(4), np.empty(4, np.int64)
    for i in range(a.shape[0]):
        A, bi = a[i], b[i]
        best = np.inf
        for p in range(81):
            code, nf = p, 0
            for k in range(4):  # digit 0: at 0, 1: at ub, 2: free
                dig = code % 3
                code //= 3
                x[k] = ub if dig == 1 else 0.0
                if dig == 2:
                    free[nf] = k
                    nf += 1
            if nf > 0:
                for r in range(nf):
                    for s in range(nf):
                        acc = 0.0
                        for m in range(4):
                            acc += A[m, free[r]] * A[m, free[s]]
                        G[r, s] = acc
                    acc = 0.0
                    for m in range(4):
                        res = bi[m]
                        for k in range(4):
                            res -= A[m, k] * x[k]  # free entries of x are 0 here
                        acc += A[m, free[r]] * res
                    h[r] = acc
                _solve_small(G, h, nf)
                ok = True
                for r in range(nf):
                    if h[r] < -1e-12 or h[r] > ub + 1e-12:
                        ok = False
                    x[free[r]] = min(max(h[r], 0.0), ub)
                if not ok:
                    continue
            cost = 0.0
            for m in range(4):
                res = -bi[m]
                for k in range(4):
                    res += A[m, k] * x[k]
                cost += res * res
            if cost < best:
                best = cost
                for k in range(4):
                    x_out[i, k] = x[k]
