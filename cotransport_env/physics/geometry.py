"""Rotor layouts, attachment layouts and the mixing matrices of eqs. (1), (2), (11) and (13).

Frames (used the same way everywhere in the package):

- **inertial**: z down (NED-like), gravity is ``+g e3``.
- **body**: the object's frame, z down; every quadrotor frame is aligned with it.
- **control** frame of robot ``i`` (eq. 11): the body frame rotated about z by ``alpha_i``.

Rotor thrust ``f_k >= 0`` acts along ``-e3`` of the body frame at rotor position
``rho_k = (x_k, y_k, 0)`` in the quadrotor frame, and its drag torque is ``c * s_k * f_k`` about
``e3`` with spin sign ``s_k = +-1``.  The mixing matrix of eq. (1) is derived from those positions
and spins (``rho x (-f e3) = f (-y, x, 0)``), never typed in per layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import KDTree

from cotransport_env.jit import kernel

ROTOR_LAYOUTS = ("x", "+")


def rotor_geometry(layout: str, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotor positions and spin signs of a four-rotor layout.

    Args:
        layout: ``"x"`` (the paper's eq. 1, rotors on the diagonals) or ``"+"`` (rotors on the
            body axes, as in the authors' public code).
        r: moment arm in metres: the lever of each rotor about every body axis it acts on.  For
            ``"x"`` the rotors sit at ``(+-r, +-r)`` (centre distance ``r sqrt 2``), which is the
            ``r`` of eq. (1); for ``"+"`` they sit at distance ``r`` on the axes.

    Returns:
        ``positions`` shape (4, 2) in metres (quadrotor frame, x and y), and ``spins`` shape (4,)
        of +-1, ordered as the columns of eq. (1).
    """
    if layout == "x":
        positions = r * np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]])
    elif layout == "+":
        positions = r * np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    else:
        raise ValueError(f"rotor_layout must be one of {ROTOR_LAYOUTS}, got {layout!r}")
    spins = np.array([1.0, 1.0, -1.0, -1.0])
    return positions, spins


def mixing_matrix(layout: str, r: float, c: float) -> np.ndarray:
    """Eq. (1): rotor thrusts -> quadrotor wrench ``(F, tau_x, tau_y, tau_z)`` in its frame.

    Args:
        layout: ``"x"`` or ``"+"`` (see :func:`rotor_geometry`).
        r: rotor moment arm, m.
        c: drag-torque coefficient, m (torque ``c f`` per newton of thrust).

    Returns:
        Shape (4, 4); rows are thrust (N) and torques (N m) per newton of rotor thrust.
    """
    positions, spins = rotor_geometry(layout, r)
    x, y = positions[:, 0], positions[:, 1]
    return np.stack([np.ones(4), -y, x, c * spins])


def attachment_matrix(d: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Eq. (2): quadrotor-frame wrench -> its wrench on the object, about the object origin.

    Args:
        d: attachment distance, m, shape (...).
        alpha: attachment angle from the object x-axis, rad, shape (...).

    Returns:
        Shape (..., 4, 4).
    """
    d, alpha = np.broadcast_arrays(np.asarray(d, float), np.asarray(alpha, float))
    T = np.zeros(d.shape + (4, 4))
    T[..., 0, 0] = T[..., 1, 1] = T[..., 2, 2] = T[..., 3, 3] = 1.0
    T[..., 1, 0] = -d * np.sin(alpha)
    T[..., 2, 0] = d * np.cos(alpha)
    return T


def control_rotation(alpha: np.ndarray) -> np.ndarray:
    """Eq. (11): object-frame wrench -> control-frame wrench of a robot at angle ``alpha``.

    Args:
        alpha: attachment angle, rad, shape (...).

    Returns:
        Shape (..., 4, 4), acting on ``(f_z, tau_x, tau_y, tau_z)``.
    """
    alpha = np.asarray(alpha, float)
    Rc = np.zeros(alpha.shape + (4, 4))
    ca, sa = np.cos(alpha), np.sin(alpha)
    Rc[..., 0, 0] = Rc[..., 3, 3] = 1.0
    Rc[..., 1, 1] = ca
    Rc[..., 1, 2] = sa
    Rc[..., 2, 1] = -sa
    Rc[..., 2, 2] = ca
    return Rc


def object_mixing(d: np.ndarray, alpha: np.ndarray, layout: str, r: float, c: float) -> np.ndarray:
    """Rotor thrusts of robot ``i`` -> its object-frame wrench (eq. 2 applied to eq. 1).

    Returns:
        Shape (..., 4, 4).
    """
    return attachment_matrix(d, alpha) @ mixing_matrix(layout, r, c)


@kernel(inline=True)
def control_mixing_entry(d, ca, sa, mix, m, k):
    """Eq. (13): entry ``(m, k)`` of ``W_c^i = Rc T M``, rotor thrust ``k`` -> control-frame
    wrench row ``m`` of robot ``i``; the one place the package writes eq. (13).

    ``Rc`` (eq. 11), ``T`` (eq. 2) and ``M`` = ``mix`` (4, 4) (eq. 1) multiply out to the rows
    ``M_0``, ``ca M_1 + sa M_2``, ``d M_0 - sa M_1 + ca M_2`` and ``M_3``, with ``d`` (m) the
    attachment distance and ``(ca, sa)`` the cosine and sine of the attachment angle.  Compiled
    (``cotransport_env.jit``) and inlined: the allocation rows call it with a constant ``m``.
    """
    if m == 1:
        return ca * mix[1, k] + sa * mix[2, k]
    if m == 2:
        return d * mix[0, k] - sa * mix[1, k] + ca * mix[2, k]
    return mix[m, k]


@kernel
def _control_mixing_rows(d, alpha, mix, out):
    for i in range(d.shape[0]):
        ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
        for m in range(4):
            for k in range(4):
                out[i, m, k] = control_mixing_entry(d[i], ca, sa, mix, m, k)


def control_mixing(d: np.ndarray, alpha: np.ndarray, layout: str, r: float, c: float) -> np.ndarray:
    """Eq. (13): ``W_c^i``, rotor thrusts -> wrench in robot ``i``'s control frame
    (:func:`control_mixing_entry` on every entry).

    Args:
        d: attachment distance, m, shape (...).
        alpha: attachment angle, rad, shape (...) broadcastable.
        layout, r, c: eq. (1) (see :func:`mixing_matrix`).

    Returns:
        Shape (..., 4, 4).
    """
    d, alpha = np.broadcast_arrays(np.asarray(d, float), np.asarray(alpha, float))
    out = np.empty((d.size, 4, 4))
    _control_mixing_rows(np.ascontiguousarray(d).reshape(-1),
                         np.ascontiguousarray(alpha).reshape(-1), mixing_matrix(layout, r, c), out)
    return out.reshape(d.shape + (4, 4))


# ---------------------------------------------------------------------------------------------
# Attachment layouts


def ring_layout(n: int, radius: float, phase: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` robots evenly spaced on a circle (centro-symmetric for even ``n``).

    Returns:
        ``d`` shape (n,) in m and ``alpha`` shape (n,) in rad, wrapped to [-pi, pi).
    """
    alpha = phase + 2.0 * np.pi * np.arange(n) / n
    return np.full(n, float(radius)), wrap_angle(alpha)


def perturb_layout(
    d: np.ndarray, alpha: np.ndarray, radius: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Move every attachment point uniformly within a disc of ``radius`` metres (Sec. VI).

    Returns:
        Perturbed ``(d, alpha)``, same shapes as the inputs.
    """
    d = np.asarray(d, float)
    alpha = np.asarray(alpha, float)
    rho = radius * np.sqrt(rng.uniform(size=d.shape))
    phi = rng.uniform(-np.pi, np.pi, size=d.shape)
    x = d * np.cos(alpha) + rho * np.cos(phi)
    y = d * np.sin(alpha) + rho * np.sin(phi)
    return np.hypot(x, y), np.arctan2(y, x)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Symmetry:
    """Result of :func:`centro_symmetry`.

    Attributes:
        symmetric: every robot has a partner with ``d_j = d_i`` and ``alpha_j = alpha_i - pi``
            (Assumption 1, as corrected in NOTES.md).
        pairs: tuples ``(i, j)`` of partnered robots, ``i < j``.
        unpaired: robots without a partner.
    """

    symmetric: bool
    pairs: tuple[tuple[int, int], ...]
    unpaired: tuple[int, ...]


def centro_symmetry(d: np.ndarray, alpha: np.ndarray, tol: float = 1e-9) -> Symmetry:
    """Check Assumption 1 and pair the robots whose attachment points are opposite.

    Greedy in robot order: robot ``i`` (not yet paired, ``d_i > tol``) takes, among the robots
    ``j > i`` not yet paired, the one with the smallest gap ``|p_j + p_i|`` (the lowest index
    among equal gaps), if that gap is ``<= tol``.  The candidates within ``tol`` of ``-p_i``
    come from a k-d tree (``scipy.spatial.KDTree``), so the cost is O(N log N + K) for K
    candidate pairs (K <= N when the points are more than ``tol`` apart), not O(N^2).

    Args:
        d: shape (N,), m, finite.
        alpha: shape (N,), rad, finite.
        tol: distance tolerance between ``p_j`` and ``-p_i``, m, finite and >= 0.
    """
    d = np.asarray(d, float)
    alpha = np.asarray(alpha, float)
    if d.ndim != 1 or d.shape != alpha.shape:
        raise ValueError(f"d and alpha must have the same shape (N,), got {d.shape} and "
                         f"{alpha.shape}")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(alpha))):
        raise ValueError("d (m) and alpha (rad) must be finite")
    if not (math.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol = {tol!r} is invalid; allowed: a finite number >= 0 m")
    p = np.stack([d * np.cos(alpha), d * np.sin(alpha)], axis=-1)
    # A superset of the partners within tol: the radius is widened so that the tree's own
    # rounding never drops one; the gap below decides, computed as np.linalg.norm always was.
    near = (KDTree(p).query_ball_point(-p, tol * (1 + 1e-6) + 1e-150) if len(p)
            else [])
    free = np.ones(len(p), bool)
    pairs = []
    for i in range(len(p)):
        if not free[i]:
            continue
        free[i] = False
        cands = sorted(j for j in near[i] if free[j])
        if not cands or not d[i] > tol:
            continue
        gaps = [np.linalg.norm(p[j] + p[i]) for j in cands]
        k = int(np.argmin(gaps))
        if gaps[k] <= tol:
            pairs.append((i, cands[k]))
            free[cands[k]] = False
    paired = {i for pair in pairs for i in pair}
    unpaired = tuple(i for i in range(len(d)) if i not in paired)
    return Symmetry(symmetric=not unpaired, pairs=tuple(pairs), unpaired=unpaired)
