"""Compiled (Numba) RK4 physics: the same arithmetic as ``cotransport_env.physics.dynamics.step``.

Why compiled: one control step integrates ``physics_substeps`` RK4 steps of eqs. (3)-(6), some
twenty evaluations of the right-hand side, each a dozen small NumPy calls; at one environment
that is about 2 ms of interpreter overhead for microseconds of arithmetic (measured in
``benchmarks/bench_control.py``).  The kernel loops over environments and does the arithmetic
on scalars.  ``physics.dynamics`` stays the reference implementation; the tests compare
the two to round-off.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def _rhs(y, F, tau, m, J, Jinv, g, fext, out):
    """Eqs. (3)-(6) for one assembly; ``y`` = [h(3), v(3), R row-major(9), w(3)]."""
    w0, w1, w2 = y[15], y[16], y[17]
    out[0], out[1], out[2] = y[3], y[4], y[5]
    a = F / m
    out[3] = -y[8] * a + fext[0] / m
    out[4] = -y[11] * a + fext[1] / m
    out[5] = g - y[14] * a + fext[2] / m
    for i in range(3):  # row i of R hat(w) is r_i x w
        r0, r1, r2 = y[6 + 3 * i], y[7 + 3 * i], y[8 + 3 * i]
        out[6 + 3 * i] = r1 * w2 - r2 * w1
        out[7 + 3 * i] = r2 * w0 - r0 * w2
        out[8 + 3 * i] = r0 * w1 - r1 * w0
    jw0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
    jw1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
    jw2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2
    m0 = tau[0] - (w1 * jw2 - w2 * jw1)
    m1 = tau[1] - (w2 * jw0 - w0 * jw2)
    m2 = tau[2] - (w0 * jw1 - w1 * jw0)
    for i in range(3):
        out[15 + i] = Jinv[i, 0] * m0 + Jinv[i, 1] * m1 + Jinv[i, 2] * m2


@njit(cache=True)
def _orthonormalize(y):
    """Two Newton steps of the polar factor on the rotation block of ``y`` (in place)."""
    R = np.empty((3, 3))
    S = np.empty((3, 3))
    for _ in range(2):
        for i in range(3):
            for j in range(3):
                R[i, j] = y[6 + 3 * i + j]
        for i in range(3):
            for j in range(3):
                S[i, j] = -(R[0, i] * R[0, j] + R[1, i] * R[1, j] + R[2, i] * R[2, j])
            S[i, i] += 3.0
        for i in range(3):
            for j in range(3):
                y[6 + 3 * i + j] = 0.5 * (R[i, 0] * S[0, j] + R[i, 1] * S[1, j]
                                          + R[i, 2] * S[2, j])


@njit(cache=True)
def _wrench(mixing, f, out):
    """Sum over robots of ``mixing[n] @ f[n]``; mixing (N, 4, 4), f (N, 4), out (4,)."""
    for i in range(4):
        out[i] = 0.0
    for n in range(f.shape[0]):
        for i in range(4):
            s = 0.0
            for j in range(4):
                s += mixing[n, i, j] * f[n, j]
            out[i] += s


@njit(cache=True)
def step_kernel(x, cmd, thrust, mixing, mass, inertia, inertia_inv, g, lag, dt, substeps,
                fext):
    """Advance every assembly in place.

    Args:
        x: (B, 18) states [h, v, R row-major, w] (updated in place).
        cmd: (B, N, 4) saturated thrust commands, N.
        thrust: (B, N, 4) rotor thrusts, updated in place (the lagged response, or cmd).
        mixing: (B, N, 4, 4); mass (B,); inertia, inertia_inv (B, 3, 3); g m/s^2;
        lag: motor time constant, s (0: none); dt: control period, s; substeps: RK4 steps;
        fext: (B, 3) external force, N, inertial.
    """
    B = x.shape[0]
    h = dt / substeps
    decay = np.exp(-h / lag) if lag > 0 else 0.0
    k1, k2, k3, k4 = np.empty(18), np.empty(18), np.empty(18), np.empty(18)
    tmp, W = np.empty(18), np.empty(4)
    for b in range(B):
        y = x[b]
        if lag <= 0:
            thrust[b] = cmd[b]
            _wrench(mixing[b], cmd[b], W)
        for _ in range(substeps):
            if lag > 0:
                for n in range(cmd.shape[1]):
                    for j in range(4):
                        thrust[b, n, j] = cmd[b, n, j] + (thrust[b, n, j] - cmd[b, n, j]) * decay
                _wrench(mixing[b], thrust[b], W)
            F, tau = W[0], W[1:]
            J, Ji, m, fe = inertia[b], inertia_inv[b], mass[b], fext[b]
            _rhs(y, F, tau, m, J, Ji, g, fe, k1)
            for i in range(18):
                tmp[i] = y[i] + 0.5 * h * k1[i]
            _rhs(tmp, F, tau, m, J, Ji, g, fe, k2)
            for i in range(18):
                tmp[i] = y[i] + 0.5 * h * k2[i]
            _rhs(tmp, F, tau, m, J, Ji, g, fe, k3)
            for i in range(18):
                tmp[i] = y[i] + h * k3[i]
            _rhs(tmp, F, tau, m, J, Ji, g, fe, k4)
            for i in range(18):
                y[i] += (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) * (h / 6.0)
            _orthonormalize(y)
