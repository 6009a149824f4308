"""Rotation helpers: one convention for the whole package.

Rotation matrices map body to inertial coordinates (``v_inertial = R @ v_body``); both frames
are z down.  Euler angles are ZYX (yaw psi, pitch theta, roll phi): ``R = Rz(psi) Ry(theta)
Rx(phi)``, returned and accepted in the order ``(phi, theta, psi)`` as the paper's state vector.

Row functions (compiled, see ``cotransport_env.jit``) work on a rotation stored row-major in
nine consecutive entries ``y[i:i + 9]`` of a flat vector, as in the simulator's state; the
batched functions below are loops over them.  The simulator's projection works on lanes of
assemblies (:func:`orthonormalize_lanes`, the rotation down the first axis of ``y[:, l]``).
"""

from __future__ import annotations

import math

import numpy as np

from cotransport_env.jit import broadcast_rows, kernel


def vee(M: np.ndarray) -> np.ndarray:
    """The vector ``v`` of skew ``M`` (``M @ b == cross(v, b)``); (..., 3, 3) -> (..., 3)."""
    return np.stack([M[..., 2, 1], M[..., 0, 2], M[..., 1, 0]], -1)


@kernel(inline=True)
def cross(a0, a1, a2, b0, b1, b2):
    """``a x b`` of two 3-vectors given by components; returns a 3-tuple."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@kernel(inline=True)
def orthonormalize_lanes(y, i, iterations, n):
    """Newton's iteration for the polar factor on the rotations ``y[i:i+9, l]`` of lanes
    ``l < n`` (``y`` (..., L), a rotation row-major down the first axis; in place).

    ``R <- R (3 I - R^T R) / 2`` converges quadratically while ``||R^T R - I|| < 1``; after an
    RK4 step the defect is about 1e-12, so two iterations reach machine precision.
    Scalars, not (3, 3) work arrays: two allocations per call were a third of the dynamics
    step.  ``S = 3 I - R^T R`` is symmetric (products commute exactly).  Lanes innermost: the
    loop over them runs in the CPU's vector registers.
    """
    for _ in range(iterations):
        for l in range(n):
            r00, r01, r02 = y[i, l], y[i + 1, l], y[i + 2, l]
            r10, r11, r12 = y[i + 3, l], y[i + 4, l], y[i + 5, l]
            r20, r21, r22 = y[i + 6, l], y[i + 7, l], y[i + 8, l]
            s00 = -(r00 * r00 + r10 * r10 + r20 * r20) + 3.0
            s11 = -(r01 * r01 + r11 * r11 + r21 * r21) + 3.0
            s22 = -(r02 * r02 + r12 * r12 + r22 * r22) + 3.0
            s01 = -(r00 * r01 + r10 * r11 + r20 * r21)
            s02 = -(r00 * r02 + r10 * r12 + r20 * r22)
            s12 = -(r01 * r02 + r11 * r12 + r21 * r22)
            y[i, l] = 0.5 * (r00 * s00 + r01 * s01 + r02 * s02)
            y[i + 1, l] = 0.5 * (r00 * s01 + r01 * s11 + r02 * s12)
            y[i + 2, l] = 0.5 * (r00 * s02 + r01 * s12 + r02 * s22)
            y[i + 3, l] = 0.5 * (r10 * s00 + r11 * s01 + r12 * s02)
            y[i + 4, l] = 0.5 * (r10 * s01 + r11 * s11 + r12 * s12)
            y[i + 5, l] = 0.5 * (r10 * s02 + r11 * s12 + r12 * s22)
            y[i + 6, l] = 0.5 * (r20 * s00 + r21 * s01 + r22 * s02)
            y[i + 7, l] = 0.5 * (r20 * s01 + r21 * s11 + r22 * s12)
            y[i + 8, l] = 0.5 * (r20 * s02 + r21 * s12 + r22 * s22)


@kernel(inline=True)
def euler_zyx_row(y, i):
    """ZYX angles ``(phi, theta, psi)`` of the rotation ``y[i:i+9]``; returns a 3-tuple."""
    phi = math.atan2(y[i + 7], y[i + 8])
    theta = -math.asin(min(1.0, max(-1.0, y[i + 6])))
    psi = math.atan2(y[i + 3], y[i + 0])
    return phi, theta, psi


@kernel(inline=True)
def from_euler_zyx_row(phi, theta, psi, out, i):
    """``Rz(psi) Ry(theta) Rx(phi)`` into ``out[i:i+9]`` (row-major)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    out[i + 0], out[i + 1], out[i + 2] = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    out[i + 3], out[i + 4], out[i + 5] = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    out[i + 6], out[i + 7], out[i + 8] = -st, ct * sf, ct * cf


@kernel
def _euler_rows(flat, out):
    for m in range(flat.shape[0]):
        out[m, 0], out[m, 1], out[m, 2] = euler_zyx_row(flat[m], 0)


@kernel
def _from_euler_rows(angles, out):
    for m in range(angles.shape[0]):
        from_euler_zyx_row(angles[m, 0], angles[m, 1], angles[m, 2], out[m], 0)


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``(phi, theta, psi)`` in rad of rotations (..., 3, 3); shape (..., 3)."""
    R = np.asarray(R, float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotations must have shape (..., 3, 3), got {R.shape}")
    flat = broadcast_rows(R, R.shape[:-2], (3, 3)).reshape(-1, 9)
    out = np.empty((len(flat), 3))
    _euler_rows(flat, out)
    return out.reshape(R.shape[:-2] + (3,))


def from_euler_zyx(angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from ZYX Euler angles ``(phi, theta, psi)`` (..., 3)."""
    angles = np.asarray(angles, float)
    flat = broadcast_rows(angles, angles.shape[:-1], (3,))
    out = np.empty((len(flat), 9))
    _from_euler_rows(flat, out)
    return out.reshape(angles.shape[:-1] + (3, 3))
