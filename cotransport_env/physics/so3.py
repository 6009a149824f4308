"""Rotation helpers: one convention for the whole package.

Rotation matrices map body to inertial coordinates (``v_inertial = R @ v_body``); both frames
are z down.  Euler angles are ZYX (yaw psi, pitch theta, roll phi): ``R = Rz(psi) Ry(theta)
Rx(phi)``, returned and accepted in the order ``(phi, theta, psi)`` as the paper's state vector.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def hat(v: np.ndarray) -> np.ndarray:
    """Hat map R^3 -> so(3), ``hat(a) @ b == cross(a, b)``; (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1),
                     np.stack([-y, x, z], -1)], -2)


def vee(M: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat` on skew matrices; (..., 3, 3) -> (..., 3)."""
    return np.stack([M[..., 2, 1], M[..., 0, 2], M[..., 1, 0]], -1)


def orthonormalize(R: np.ndarray, iterations: int = 2) -> np.ndarray:
    """Project near-rotations (..., 3, 3) onto SO(3) by Newton's iteration for the polar factor.

    ``R <- R (3 I - R^T R) / 2`` converges quadratically while ``||R^T R - I|| < 1``; after an
    RK4 step the defect is about 1e-12, so two iterations reach machine precision.
    """
    for _ in range(iterations):
        R = 0.5 * R @ (3.0 * np.eye(3) - np.swapaxes(R, -1, -2) @ R)
    return R


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``(phi, theta, psi)`` in rad of rotations (..., 3, 3); shape (..., 3)."""
    R = np.asarray(R, float)
    flat = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler("ZYX")[:, ::-1]
    return flat.reshape(R.shape[:-2] + (3,))


def from_euler_zyx(angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from ZYX Euler angles ``(phi, theta, psi)`` (..., 3)."""
    angles = np.asarray(angles, float)
    flat = Rotation.from_euler("ZYX", angles.reshape(-1, 3)[:, ::-1]).as_matrix()
    return flat.reshape(angles.shape[:-1] + (3, 3))
