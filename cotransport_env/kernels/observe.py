"""Compiled (Numba) sensing: per-robot observations and the true tracking errors.

Mirrors ``observation.build_observations`` (with the engine's sensor-noise model applied first:
Gaussian noise on position, velocity, ZYX Euler angles and body rates) and
``engine.TransportSim.tracking_errors``.  Why compiled: the NumPy versions cost 40-80 us per
call at one environment, most of a step's budget (``benchmarks/bench_control.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cotransport_env.kernels.control import _attitude


@njit(cache=True)
def _euler_zyx(R, i):
    """ZYX angles (phi, theta, psi) of the row-major rotation R[i:i+9]."""
    phi = math.atan2(R[i + 7], R[i + 8])
    theta = -math.asin(min(1.0, max(-1.0, R[i + 6])))
    psi = math.atan2(R[i + 3], R[i + 0])
    return phi, theta, psi


@njit(cache=True)
def _from_euler_zyx(phi, theta, psi, out, i):
    """Row-major ``Rz(psi) Ry(theta) Rx(phi)`` into out[i:i+9]."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    out[i + 0], out[i + 1], out[i + 2] = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    out[i + 3], out[i + 4], out[i + 5] = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    out[i + 6], out[i + 7], out[i + 8] = -st, ct * sf, ct * cf


@njit(cache=True)
def observe_kernel(x, ref_pos, ref_vel, ref_acc, ref_jerk, ref_snap, heading, d, alpha,
                   mass, inertia6, num_robots, last_thrust, noise, noise_std, out):
    """Every robot's observation into ``out`` (B, N, 44), see ``observation`` for the layout.

    Args:
        x: (B, 18) true states; ref_*: (B, 3) reference; heading: (B, 2).
        d, alpha: (B, N) own attachments; mass: kg; inertia6: (6,) nominal J entries.
        num_robots: N as float; last_thrust: (B, N, 4) N.
        noise: (B, N, 12) standard normals (position, velocity, Euler, rates) or (0, 0, 12) for
            none; noise_std: (4,) their standard deviations (m, m/s, rad, rad/s).
    """
    B, N = d.shape
    noisy = noise.shape[0] > 0
    for b in range(B):
        for n in range(N):
            o = out[b, n]
            for k in range(3):
                p, v, w = x[b, k], x[b, 3 + k], x[b, 15 + k]
                if noisy:
                    p += noise_std[0] * noise[b, n, k]
                    v += noise_std[1] * noise[b, n, 3 + k]
                    w += noise_std[3] * noise[b, n, 9 + k]
                o[k] = p - ref_pos[b, k]
                o[3 + k] = v - ref_vel[b, k]
                o[15 + k] = w
                o[18 + k] = ref_acc[b, k]
                o[21 + k] = ref_jerk[b, k]
                o[24 + k] = ref_snap[b, k]
            if noisy:
                phi, theta, psi = _euler_zyx(x[b], 6)
                _from_euler_zyx(phi + noise_std[2] * noise[b, n, 6],
                                theta + noise_std[2] * noise[b, n, 7],
                                psi + noise_std[2] * noise[b, n, 8], o, 6)
            else:
                for k in range(9):
                    o[6 + k] = x[b, 6 + k]
            o[27], o[28] = heading[b, 0], heading[b, 1]
            o[29], o[30], o[31] = d[b, n], math.cos(alpha[b, n]), math.sin(alpha[b, n])
            o[32] = mass
            for k in range(6):
                o[33 + k] = inertia6[k]
            o[39] = num_robots
            for k in range(4):
                o[40 + k] = last_thrust[b, n, k]


@njit(cache=True)
def tracking_kernel(x, ref_pos, ref_vel, ref_acc, heading, mass, kp, kv, g, e_p, e_R):
    """True position error ``e_p`` (B, 3) and eq. (9)'s ``e_R`` (B, 3) for the SE(3) desired
    attitude of the true state (as ``control.desired_force`` and ``control.attitude_error``)."""
    Rd, A, F = np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    for b in range(x.shape[0]):
        for k in range(3):
            e_p[b, k] = x[b, k] - ref_pos[b, k]
            F[k] = -kp * e_p[b, k] - kv * (x[b, 3 + k] - ref_vel[b, k]) + mass * ref_acc[b, k]
        F[2] -= mass * g
        nF = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
        _attitude(-F[0] / nF, -F[1] / nF, -F[2] / nF, heading[b, 0], heading[b, 1], Rd)
        for i in range(3):  # A = R^T R_des
            for j in range(3):
                A[i, j] = x[b, 6 + i] * Rd[0, j] + x[b, 9 + i] * Rd[1, j] + x[b, 12 + i] * Rd[2, j]
        e_R[b, 0] = 0.5 * (A[1, 2] - A[2, 1])
        e_R[b, 1] = 0.5 * (A[2, 0] - A[0, 2])
        e_R[b, 2] = 0.5 * (A[0, 1] - A[1, 0])
