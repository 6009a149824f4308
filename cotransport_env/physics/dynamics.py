"""Batched rigid-body dynamics of the payload assembly, eqs. (3)-(6).

The object and its rigidly attached quadrotors form one rigid body of mass ``m`` and inertia
``J`` about its centre of mass.  Every array carries a leading batch shape ``(...)`` of
independent assemblies (environments); ``N`` robots of four rotors each act on every assembly.

Frames: inertial z down (gravity ``+g e3``), body z down, ``R`` body-to-inertial.  All rotor
thrusts act along ``-R e3``.

Each equation is one compiled row function over one assembly's flat state vector ``y`` (18,):
:func:`rhs` (eqs. 3-6), :func:`rk4_substep`, :func:`motor_stages` (the motor lag at RK4's stage
times), :func:`advance` (one control period);
:func:`step_kernel` loops :func:`advance` over a batch, and :func:`derivatives` and :func:`step`
are the batched NumPy-facing functions over the same rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from cotransport_env.jit import kernel
from cotransport_env.physics.geometry import object_mixing
from cotransport_env.physics.so3 import orthonormalize_row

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


@kernel(inline=True)
def total_wrench(mixing, f, out):
    """Sum over robots of ``mixing[n] @ f[n]``: mixing (N, 4, 4), f (N, 4) N -> out (4,)."""
    for i in range(4):
        out[i] = 0.0
    for n in range(f.shape[0]):
        for i in range(4):
            s = 0.0
            for j in range(4):
                s += mixing[n, i, j] * f[n, j]
            out[i] += s


@kernel(inline=True)
def rhs(y, F, tau, m, J, Jinv, g, fext, out):
    """Eqs. (3)-(6) for one assembly: ``out = dy/dt`` (18,) for the state ``y`` (18,).

    Args:
        y: ``[h(3) m, v(3) m/s, R row-major(9), w(3) rad/s]``, inertial z down, w in body.
        F: thrust magnitude ``f_z``, N (along ``-R e3``); tau: (3,) body torque, N m.
        m: mass, kg; J, Jinv: (3, 3) inertia and its inverse, kg m^2, body frame.
        g: m/s^2 (along ``+e3``); fext: (3,) external force, N, inertial.  Modelling
            choice: it acts at the centre of mass, so it adds no torque (``docs/physics.md``).
    """
    w0, w1, w2 = y[15], y[16], y[17]
    out[0], out[1], out[2] = y[3], y[4], y[5]
    a = F / m
    out[3] = -y[8] * a + fext[0] / m  # dv = g e3 - R e3 F / m + fext / m
    out[4] = -y[11] * a + fext[1] / m
    out[5] = g - y[14] * a + fext[2] / m
    for i in range(3):  # dR = R hat(w): row i of R hat(w) is r_i x w
        r0, r1, r2 = y[6 + 3 * i], y[7 + 3 * i], y[8 + 3 * i]
        out[6 + 3 * i] = r1 * w2 - r2 * w1
        out[7 + 3 * i] = r2 * w0 - r0 * w2
        out[8 + 3 * i] = r0 * w1 - r1 * w0
    jw0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
    jw1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
    jw2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2
    m0 = tau[0] - (w1 * jw2 - w2 * jw1)  # J dw = tau - w x J w
    m1 = tau[1] - (w2 * jw0 - w0 * jw2)
    m2 = tau[2] - (w0 * jw1 - w1 * jw0)
    for i in range(3):
        out[15 + i] = Jinv[i, 0] * m0 + Jinv[i, 1] * m1 + Jinv[i, 2] * m2


@kernel(inline=True)
def rk4_substep(y, W, m, J, Jinv, g, fext, h, work):
    """One classical RK4 step of :func:`rhs` of length ``h`` (s), then R projected back onto
    SO(3); ``y`` (18,) in place, ``work`` (5, 18) scratch.

    ``W`` (3, 4): the body wrench ``(f_z, tau)`` (N, N m) at the start, the middle and the end
    of the substep (:func:`motor_stages`), so that a wrench that varies in time enters every
    stage at that stage's time and the step keeps RK4's fourth order.
    """
    # One call of rhs in a loop over the stages, not four: each inlined copy of rhs costs
    # Numba seconds of compile time, and the loop runs as fast.
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    for i in range(18):
        tmp[i] = y[i]
    for stage in range(4):  # k_s = rhs(t + c_s h, y + c_s h k_{s-1}), c = 0, 1/2, 1/2, 1
        k = work[stage]
        w = W[(stage + 1) // 2]
        rhs(tmp, w[0], w[1:], m, J, Jinv, g, fext, k)
        if stage < 3:
            c = h if stage == 2 else 0.5 * h
            for i in range(18):
                tmp[i] = y[i] + c * k[i]
    for i in range(18):
        y[i] += (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) * (h / 6.0)
    orthonormalize_row(y, 6, 2)


@kernel(inline=True)
def motor_stages(mixing, cmd, thrust, lag, h, W):
    """The first-order motor lag over one RK4 substep of length ``h`` (s), exactly.

    A rotor thrust ``f`` with time constant ``lag`` (s) follows its held command ``c`` as
    ``f(t) = c + (f(0) - c) exp(-t / lag)``; without lag (``lag <= 0``) it is ``c`` at once.
    Writes the body wrench of all robots at ``t = 0, h/2, h`` into ``W`` (3, 4) for
    :func:`rk4_substep`'s stages and advances ``thrust`` (N, 4) N to ``t = h``; ``mixing``
    (N, 4, 4), ``cmd`` (N, 4) N.

    Why at the stage times: on one ``hard`` episode replayed open loop for 5 s at 5 substeps,
    against 320, holding the end-of-substep thrust over the substep drifted 0.34 m (first
    order), holding the substep mean 6.4e-5 m (second order, 4x less per halving), the exact
    response at RK4's stage times 2.5e-7 m (fourth order, 16x; ``benchmarks/bench_motor_lag.py``).
    """
    start = 1.0 if lag > 0 else 0.0
    mid = math.exp(-0.5 * h / lag) if lag > 0 else 0.0
    end = math.exp(-h / lag) if lag > 0 else 0.0
    for r in range(3):
        for i in range(4):
            W[r, i] = 0.0
    for n in range(cmd.shape[0]):
        for i in range(4):  # per robot, then summed: the order of total_wrench
            s0, s1, s2 = 0.0, 0.0, 0.0
            for j in range(4):
                c, a = cmd[n, j], mixing[n, i, j]
                f0 = thrust[n, j] - c if lag > 0 else 0.0
                s0 += a * (c + f0 * start)
                s1 += a * (c + f0 * mid)
                s2 += a * (c + f0 * end)
            W[0, i] += s0
            W[1, i] += s1
            W[2, i] += s2
        for j in range(4):
            c = cmd[n, j]
            thrust[n, j] = c + (thrust[n, j] - c) * end if lag > 0 else c


@kernel(inline=True)
def advance(y, cmd, thrust, mixing, m, J, Jinv, g, lag, dt, substeps, fext, work, W):
    """One control period ``dt`` (s) of one assembly in ``substeps`` RK4 steps (in place).

    The commands ``cmd`` (N, 4) N are held; with a motor time constant ``lag`` (s) the rotor
    thrusts ``thrust`` (N, 4) follow them by the exact first-order response, evaluated at
    every RK4 stage (:func:`motor_stages`), else they equal the commands.  ``work`` (5, 18)
    and ``W`` (3, 4) are scratch.
    """
    h = dt / substeps
    for sub in range(substeps):
        if lag > 0 or sub == 0:  # without lag the wrench is held
            motor_stages(mixing, cmd, thrust, lag, h, W)
        rk4_substep(y, W, m, J, Jinv, g, fext, h, work)


@kernel(parallel=True)
def step_kernel(x, cmd, thrust, mixing, mass, inertia, inertia_inv, g, lag, dt, substeps,
                fext):
    """:func:`advance` for every assembly of a batch, in parallel over the batch.

    Args:
        x: (B, 18) states, updated in place.
        cmd: (B, N, 4) thrust commands, N (already saturated to [0, f_max]).
        thrust: (B, N, 4) rotor thrusts, N, updated in place.
        mixing: (B, N, 4, 4); mass (B,) kg; inertia, inertia_inv (B, 3, 3) kg m^2.
        g: m/s^2; lag: motor time constant, s (0: none); dt: control period, s;
        substeps: RK4 steps per period; fext: (B, 3) external force, N, inertial.
    """
    for b in numba.prange(x.shape[0]):
        work, W = np.empty((5, 18)), np.empty((3, 4))
        advance(x[b], cmd[b], thrust[b], mixing[b], mass[b], inertia[b], inertia_inv[b], g, lag,
                dt, substeps, fext[b], work, W)


@kernel
def _wrench_rows(mixing, thrusts, out):
    for b in range(thrusts.shape[0]):
        total_wrench(mixing[b], thrusts[b], out[b])


@kernel
def _rhs_rows(x, wrench, mass, inertia, inertia_inv, g, fext, out):
    for b in range(x.shape[0]):
        rhs(x[b], wrench[b, 0], wrench[b, 1:], mass[b], inertia[b], inertia_inv[b], g, fext[b],
            out[b])


def _rows(a: np.ndarray, batch: tuple, tail: tuple) -> np.ndarray:
    """``a`` broadcast to ``batch + tail`` as a new C-contiguous float64 (M,) + tail array."""
    out = np.broadcast_to(np.asarray(a, float), batch + tail)
    return np.array(out.reshape((-1,) + tail), order="C")


def body_wrench(mixing: np.ndarray, thrusts: np.ndarray) -> np.ndarray:
    """Total body wrench ``(f_z, tau)`` of all robots, shape (..., 4).

    Args:
        mixing: (..., N, 4, 4) from :func:`assembly_mixing`.
        thrusts: (..., N, 4) rotor thrusts, N.
    """
    thrusts = np.asarray(thrusts, float)
    batch, N = thrusts.shape[:-2], thrusts.shape[-2]
    out = np.empty((int(np.prod(batch)), 4))
    _wrench_rows(_rows(mixing, batch, (N, 4, 4)), _rows(thrusts, batch, (N, 4)), out)
    return out.reshape(batch + (4,))


def _body_rows(body: BodyParams, batch: tuple) -> tuple:
    return (_rows(body.mass, batch, ()), _rows(body.inertia, batch, (3, 3)))


def derivatives(
    state: RigidState, wrench: np.ndarray, body: BodyParams, external_force: np.ndarray,
    inertia_inv: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Right-hand side of eqs. (3)-(6) (:func:`rhs`): ``(dh, dv, dR, dw)`` with the shapes of
    the state.

    Args:
        wrench: (..., 4) body wrench ``(f_z, tau)`` about the centre of mass, N and N m.
        external_force: (..., 3) N, inertial (wind).
        inertia_inv: (..., 3, 3) inverse of ``body.inertia``.
    """
    batch = state.position.shape[:-1]
    x = _rows(state.to_vector(), batch, (STATE_DIM,))
    out = np.empty_like(x)
    mass, inertia = _body_rows(body, batch)
    _rhs_rows(x, _rows(wrench, batch, (4,)), mass, inertia, _rows(inertia_inv, batch, (3, 3)),
              float(body.gravity), _rows(external_force, batch, (3,)), out)
    d = RigidState.from_vector(out.reshape(batch + (STATE_DIM,)))
    return d.position, d.velocity, d.rotation, d.omega


def step(
    state: RigidState, thrust_command: np.ndarray, motor_thrust: np.ndarray, body: BodyParams,
    dt: float, substeps: int, external_force: np.ndarray | None = None,
) -> tuple[RigidState, np.ndarray]:
    """Advance the assemblies by one control period ``dt`` in ``substeps`` RK4 steps
    (:func:`advance` on each).

    The command is saturated to ``[0, f_max]``; with a motor time constant the rotor thrusts
    follow it by the exact first-order response, evaluated at every RK4 stage.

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
    batch = state.position.shape[:-1]
    N = np.shape(thrust_command)[-2]
    x = _rows(state.to_vector(), batch, (STATE_DIM,))
    cmd = _rows(np.clip(thrust_command, 0.0, body.f_max), batch, (N, 4))
    thrust = _rows(motor_thrust, batch, (N, 4))
    ext = np.zeros(batch + (3,)) if external_force is None else external_force
    mass, inertia = _body_rows(body, batch)
    step_kernel(x, cmd, thrust, _rows(body.mixing, batch, (N, 4, 4)), mass, inertia,
                np.linalg.inv(inertia), float(body.gravity), float(body.motor_time_constant),
                float(dt), int(substeps), _rows(ext, batch, (3,)))
    return (RigidState.from_vector(x.reshape(batch + (STATE_DIM,))),
            thrust.reshape(batch + (N, 4)))
