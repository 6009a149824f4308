"""The state and parameters of a batch of payload assemblies, as records and as lanes.

The object and its rigidly attached quadrotors form one rigid body of mass ``m`` and inertia
``J`` about its centre of mass.  Every array carries a leading batch shape ``(...)`` of
independent assemblies (environments); ``N`` robots of four rotors each act on every assembly.
Frames: inertial z down (gravity ``+g e3``), body z down, ``R`` body-to-inertial.

NumPy code holds a batch as records (:class:`RigidState`, :class:`BodyParams`; the state
vector's parts by name, ``STATE_*``).  Compiled code works on blocks of ``LANES`` assemblies
laid out as structure of arrays, the assembly (lane) index last (:class:`Lanes`, filled from
and written back to the batch arrays by :func:`load_lanes` and :func:`store_lanes`), so that
the loops over lanes of ``physics.dynamics`` run in the CPU's vector registers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cotransport_env.jit import kernel
from cotransport_env.physics.geometry import object_mixing

# The state vector ``y`` (18,) of one assembly, ``[h(3), v(3), R row-major(9), w(3)]``
# (``RigidState.to_vector``): where each part starts, for the compiled row functions (Numba
# freezes module integers) and NumPy code alike.  Code outside ``physics`` reads the state
# through these names, never through bare indices.
STATE_POS = 0
"""Position ``h`` (3,), m, inertial, z down: ``y[STATE_POS + 2]`` is the height's negative."""
STATE_VEL = 3
"""Velocity ``v`` (3,), m/s, inertial."""
STATE_ROT = 6
"""Attitude ``R`` (9,), body to inertial, row-major: ``R[i, j]`` is ``y[STATE_ROT + 3 i + j]``."""
STATE_OMEGA = 15
"""Body angular velocity ``w`` (3,), rad/s, body frame."""
STATE_RZZ = STATE_ROT + 8
"""``R[2, 2] = e3 . R e3``: the cosine of the angle between the body and inertial z axes."""
STATE_DIM = 18
"""Length of a state vector."""
STATE_SLICES = {"position": slice(STATE_POS, STATE_POS + 3),
                "velocity": slice(STATE_VEL, STATE_VEL + 3),
                "rotation": slice(STATE_ROT, STATE_ROT + 9),
                "omega": slice(STATE_OMEGA, STATE_OMEGA + 3)}
"""The four parts as slices of the last axis (NumPy code)."""


@dataclass(frozen=True)
class RigidState:
    """State of a batch of assemblies (true centre of mass, inertial frame z down).

    Attributes:
        position: (..., 3) m, inertial.
        velocity: (..., 3) m/s, inertial.
        rotation: (..., 3, 3) body-to-inertial rotation matrix.
        omega: (..., 3) rad/s, body-frame angular velocity.
    """

    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    omega: np.ndarray

    def to_vector(self) -> np.ndarray:
        """``[position(3), velocity(3), rotation row-major(9), omega(3)]``, shape (..., 18)."""
        batch = self.position.shape[:-1]
        return np.concatenate(
            [self.position, self.velocity, self.rotation.reshape(batch + (9,)), self.omega], -1
        )

    @classmethod
    def from_vector(cls, x: np.ndarray) -> RigidState:
        """Inverse of :meth:`to_vector`; ``x`` shape (..., 18)."""
        x = np.asarray(x, float)
        if x.shape[-1] != STATE_DIM:
            raise ValueError(f"state vector must have {STATE_DIM} entries, got shape {x.shape}")
        s = STATE_SLICES
        return cls(x[..., s["position"]].copy(), x[..., s["velocity"]].copy(),
                   x[..., s["rotation"]].reshape(x.shape[:-1] + (3, 3)).copy(),
                   x[..., s["omega"]].copy())


@dataclass(frozen=True)
class BodyParams:
    """True physical parameters of a batch of assemblies (may differ from the nominal ones).

    Attributes:
        mass: (...) kg.
        inertia: (..., 3, 3) kg m^2 about the true centre of mass, body frame.  Modelling
            choice: the simulator puts the drawn principal moments here as they are, with no
            parallel-axis shift for the centre-of-mass offset (``docs/physics.md``).
        mixing: (..., N, 4, 4) rotor thrusts of robot i -> its body wrench
            ``(F, tau_x, tau_y, tau_z)`` about the true centre of mass (eqs. 1-2).
        gravity: m/s^2.
        f_max: N, rotor thrust limit.
        motor_time_constant: s, first-order motor lag (0: thrust follows the command).
    """

    mass: np.ndarray
    inertia: np.ndarray
    mixing: np.ndarray
    gravity: float
    f_max: float
    motor_time_constant: float = 0.0


def assembly_mixing(
    d: np.ndarray, alpha: np.ndarray, layout: str, r: float, c: float,
    com_offset: np.ndarray | None = None,
) -> np.ndarray:
    """Per-robot map from rotor thrusts to the body wrench about the true centre of mass.

    Eq. (2) gives the wrench about the object origin; a centre of mass displaced by
    ``com_offset = (c_x, c_y)`` (body frame, m) adds ``F (c_y, -c_x)`` to the x/y torques,
    since ``-(c x (-F e3)) = F (c_y, -c_x, 0)``.  Modelling choice: the offset lies in the
    body x-y plane, the plane of the attachments (``docs/physics.md``).

    Args:
        d, alpha: (..., N) attachment distances (m) and angles (rad).
        layout, r, c: rotor layout, moment arm (m) and yaw coefficient (m), see geometry.
        com_offset: (..., 2) m, or None.

    Returns:
        (..., N, 4, 4).
    """
    G = object_mixing(d, alpha, layout, r, c)
    if com_offset is not None:
        off = np.asarray(com_offset, float)[..., None, :]
        G = G.copy()
        G[..., 1, :] += off[..., 1:2] * G[..., 0, :]
        G[..., 2, :] -= off[..., 0:1] * G[..., 0, :]
    return G


LANES = 64
"""Assemblies per block of the lane functions below (the lane axis, last, of every work
array): enough for the vector loops over lanes (8 doubles per AVX-512 register, unrolled
four times) to run their full width; fewer are still correct, more cost cache."""


@kernel(inline=True)
def lane_index(k, l):
    """Index of row ``k`` of lane ``l`` in a flat lane scratch (``k LANES + l``), unsigned: no
    negative-index wrap, so that LLVM can bound the addresses of a loop over lanes and
    vectorise it (signed, it "cannot identify array bounds")."""
    return np.uint64(k * LANES + l)


class Lanes(NamedTuple):
    """Work arrays of ``physics.dynamics.advance_lanes`` for a block of up to ``L = LANES``
    assemblies of N robots, structure of arrays with the lane (assembly) last.

    Attributes:
        y: (18, L) states (``STATE_*`` rows); cmd, thrust: (N, 4, L) commands and rotor
            thrusts, N; mixing: (N, 4, 4, L); m: (L,) kg; J, Jinv: (3, 3, L) kg m^2 and its
            inverse; fext: (3, L) N, inertial; W: (3, 4, L) the body wrench ``(f_z, tau)`` at
            the start, middle and end of a substep (``physics.dynamics.motor_stages_lanes``);
            work: (4, 18, L) the RK4 slopes; ys: (18, L) the state of an RK4 stage (apart
            from ``work``: in one array with the slopes LLVM could not tell the stage's
            stores from the slopes' loads, and a loop over lanes doing all 18 rows ran
            scalar).
    """

    y: np.ndarray
    cmd: np.ndarray
    thrust: np.ndarray
    mixing: np.ndarray
    m: np.ndarray
    J: np.ndarray
    Jinv: np.ndarray
    fext: np.ndarray
    W: np.ndarray
    work: np.ndarray
    ys: np.ndarray


@kernel(inline=True)
def new_lanes(N):
    """A fresh :class:`Lanes` for N robots per assembly."""
    L = LANES
    return Lanes(np.empty((STATE_DIM, L)), np.empty((N, 4, L)), np.empty((N, 4, L)),
                 np.empty((N, 4, 4, L)), np.empty(L), np.empty((3, 3, L)), np.empty((3, 3, L)),
                 np.empty((3, L)), np.empty((3, 4, L)), np.empty((4, STATE_DIM, L)),
                 np.empty((STATE_DIM, L)))


@kernel(inline=True)
def load_lanes(s, x, cmd, thrust, mixing, mass, inertia, inertia_inv, lo, n):
    """Assemblies ``lo .. lo+n-1`` of the batch arrays (``physics.dynamics.step_kernel``'s)
    into lanes ``0 .. n-1`` of ``s`` (:class:`Lanes`; ``fext`` is the caller's)."""
    y, c, f, G, m, J, Ji = s.y, s.cmd, s.thrust, s.mixing, s.m, s.J, s.Jinv
    for l in range(n):
        b = lo + l
        for k in range(STATE_DIM):
            y[k, l] = x[b, k]
        for r in range(cmd.shape[1]):
            for j in range(4):
                c[r, j, l] = cmd[b, r, j]
                f[r, j, l] = thrust[b, r, j]
                for k in range(4):
                    G[r, j, k, l] = mixing[b, r, j, k]
        m[l] = mass[b]
        for i in range(3):
            for j in range(3):
                J[i, j, l] = inertia[b, i, j]
                Ji[i, j, l] = inertia_inv[b, i, j]


@kernel(inline=True)
def store_lanes(s, x, thrust, lo, n):
    """The states and rotor thrusts of lanes ``0 .. n-1`` of ``s`` back to assemblies
    ``lo .. lo+n-1`` of ``x`` (B, 18) and ``thrust`` (B, N, 4)."""
    y, f = s.y, s.thrust
    for l in range(n):
        for k in range(STATE_DIM):
            x[lo + l, k] = y[k, l]
        for r in range(thrust.shape[1]):
            for j in range(4):
                thrust[lo + l, r, j] = f[r, j, l]
