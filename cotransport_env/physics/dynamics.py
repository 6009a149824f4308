"""Batched rigid-body dynamics of the payload assembly, eqs. (3)-(6).

The object and its rigidly attached quadrotors form one rigid body of mass ``m`` and inertia
``J`` about its centre of mass.  Every array carries a leading batch shape ``(...)`` of
independent assemblies (environments); ``N`` robots of four rotors each act on every assembly.

Frames: inertial z down (gravity ``+g e3``), body z down, ``R`` body-to-inertial.  All rotor
thrusts act along ``-R e3``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cotransport_env.physics.geometry import object_mixing
from cotransport_env.physics.so3 import hat, orthonormalize

E3 = np.array([0.0, 0.0, 1.0])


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
        if x.shape[-1] != 18:
            raise ValueError(f"state vector must have 18 entries, got shape {x.shape}")
        return cls(x[..., 0:3].copy(), x[..., 3:6].copy(),
                   x[..., 6:15].reshape(x.shape[:-1] + (3, 3)).copy(), x[..., 15:18].copy())


@dataclass(frozen=True)
class BodyParams:
    """True physical parameters of a batch of assemblies (may differ from the nominal ones).

    Attributes:
        mass: (...) kg.
        inertia: (..., 3, 3) kg m^2 about the true centre of mass, body frame.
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
    since ``-(c x (-F e3)) = F (c_y, -c_x, 0)``.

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


def body_wrench(mixing: np.ndarray, thrusts: np.ndarray) -> np.ndarray:
    """Total body wrench ``(f_z, tau)`` of all robots, shape (..., 4).

    Args:
        mixing: (..., N, 4, 4) from :func:`assembly_mixing`.
        thrusts: (..., N, 4) rotor thrusts, N.
    """
    return np.einsum("...nij,...nj->...i", mixing, thrusts)


def derivatives(
    state: RigidState, wrench: np.ndarray, body: BodyParams, external_force: np.ndarray,
    inertia_inv: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Right-hand side of eqs. (3)-(6): ``(dh, dv, dR, dw)`` with the shapes of the state.

    Args:
        wrench: (..., 4) body wrench ``(f_z, tau)`` about the centre of mass, N and N m.
        external_force: (..., 3) N, inertial (wind).
        inertia_inv: (..., 3, 3) inverse of ``body.inertia`` (computed once per control step).
    """
    R, w = state.rotation, state.omega
    f_z, tau = wrench[..., 0], wrench[..., 1:]
    m = body.mass[..., None]
    dv = body.gravity * E3 - R[..., :, 2] * (f_z[..., None] / m) + external_force / m
    Jw = np.einsum("...ij,...j->...i", body.inertia, w)
    dw = np.einsum("...ij,...j->...i", inertia_inv, tau - np.cross(w, Jw))
    dR = R @ hat(w)
    return state.velocity, dv, dR, dw


def rk4_step(
    state: RigidState, wrench: np.ndarray, body: BodyParams, external_force: np.ndarray,
    dt: float, inertia_inv: np.ndarray,
) -> RigidState:
    """One classical RK4 step of eqs. (3)-(6) with the wrench held constant, then R projected
    back onto SO(3)."""

    def shifted(k: tuple, h: float) -> RigidState:
        return RigidState(state.position + h * k[0], state.velocity + h * k[1],
                          state.rotation + h * k[2], state.omega + h * k[3])

    k1 = derivatives(state, wrench, body, external_force, inertia_inv)
    k2 = derivatives(shifted(k1, dt / 2), wrench, body, external_force, inertia_inv)
    k3 = derivatives(shifted(k2, dt / 2), wrench, body, external_force, inertia_inv)
    k4 = derivatives(shifted(k3, dt), wrench, body, external_force, inertia_inv)
    incr = [(a + 2 * b + 2 * c + e) * (dt / 6) for a, b, c, e in zip(k1, k2, k3, k4, strict=True)]
    return RigidState(state.position + incr[0], state.velocity + incr[1],
                      orthonormalize(state.rotation + incr[2]), state.omega + incr[3])


def step(
    state: RigidState, thrust_command: np.ndarray, motor_thrust: np.ndarray, body: BodyParams,
    dt: float, substeps: int, external_force: np.ndarray | None = None,
) -> tuple[RigidState, np.ndarray]:
    """Advance the assemblies by one control period ``dt`` in ``substeps`` RK4 steps.

    The command is saturated to ``[0, f_max]``; with a motor time constant the rotor thrusts
    follow it by the exact first-order response, updated at every substep (zero-order hold
    within a substep).

    Args:
        state: batch of states, leading shape (...).
        thrust_command: (..., N, 4) commanded rotor thrusts, N.
        motor_thrust: (..., N, 4) current rotor thrusts, N (ignored without motor lag).
        body: true parameters.
        dt: control period, s.
        substeps: physics steps per control period.
        external_force: (..., 3) N, inertial, held over the period; None for no wind.

    Returns:
        The new state and the rotor thrusts at the end of the period, (..., N, 4).
    """
    cmd = np.clip(thrust_command, 0.0, body.f_max)
    if external_force is None:
        external_force = np.zeros(state.position.shape)
    h = dt / substeps
    lag = body.motor_time_constant
    decay = np.exp(-h / lag) if lag > 0 else 0.0
    thrust = motor_thrust
    inertia_inv = np.linalg.inv(body.inertia)
    wrench = None if lag > 0 else body_wrench(body.mixing, cmd)
    for _ in range(substeps):
        if lag > 0:
            thrust = cmd + (thrust - cmd) * decay
            wrench = body_wrench(body.mixing, thrust)
        state = rk4_step(state, wrench, body, external_force, h, inertia_inv)
    return state, (thrust if lag > 0 else cmd)
