"""Batched rigid-body dynamics of the payload assembly, eqs. (3)-(6).

The assembly, its state and parameters and their lane layout: ``physics.state``.  All rotor
thrusts act along ``-R e3`` (inertial z down, body z down, ``R`` body-to-inertial).

Each equation is one compiled lane function over a block of assemblies laid out as structure
of arrays, the assembly (lane) index last, so that the loops over lanes run in the CPU's
vector registers (``physics.state.Lanes``; a state is the column ``y[:, l]`` (18,)):
:func:`rhs_lanes` (eqs. 3-6), :func:`rk4_lanes`, :func:`motor_stages_lanes` (the motor lag at
RK4's stage times), :func:`advance_lanes` (one control period).
:func:`step_kernel` runs :func:`advance_lanes` over the blocks of a batch, and
:func:`derivatives`, :func:`body_wrench` and :func:`step` are the batched NumPy-facing
functions over the same lanes.

Loop order: a loop over lanes holds the short fixed loops (rows of a state, rotors, wrench
components) inside it wherever a lane is worked on alone (copies, sums per lane, zeroing);
with the fixed loop outside, LLVM unrolls it fully into one vector loop per row, each with
its own checks, remainder and epilogue, and the dynamics compiled to twice the code (10289
against about 5900 lines of assembly for ``sim.record.advance_chunk``, the same arithmetic).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from cotransport_env.jit import broadcast_rows, kernel
from cotransport_env.physics.so3 import orthonormalize_lanes
from cotransport_env.physics.state import (
    LANES,
    STATE_DIM,
    STATE_ROT,
    BodyParams,
    RigidState,
    load_lanes,
    new_lanes,
    store_lanes,
)


@kernel(inline=True)
def total_wrench_lanes(mixing, f, out, n):
    """Sum over robots of ``mixing[r] @ f[r]`` for lanes ``l < n``: mixing (N, 4, 4, L),
    f (N, 4, L) N -> out (4, L)."""
    for l in range(n):
        for i in range(4):
            out[i, l] = 0.0
    for r in range(f.shape[0]):
        for l in range(n):
            for i in range(4):
                s = 0.0
                for j in range(4):
                    s += mixing[r, i, j, l] * f[r, j, l]
                out[i, l] += s


@kernel(inline=True)
def rhs_lanes(y, W, m, J, Jinv, g, fext, out, n):
    """Eqs. (3)-(6) for the assemblies of lanes ``l < n``: ``out = dy/dt`` (18, L) for the
    states ``y`` (18, L).

    Args:
        y: rows ``[h(3) m, v(3) m/s, R row-major(9), w(3) rad/s]``, inertial z down, w in body.
        W: (4, L) body wrench: thrust magnitude ``f_z``, N (along ``-R e3``), and torque, N m.
        m: (L,) mass, kg; J, Jinv: (3, 3, L) inertia and its inverse, kg m^2, body frame.
        g: m/s^2 (along ``+e3``); fext: (3, L) external force, N, inertial.  Modelling
            choice: it acts at the centre of mass, so it adds no torque (``docs/physics.md``).
    """
    for l in range(n):
        w0, w1, w2 = y[15, l], y[16, l], y[17, l]
        out[0, l], out[1, l], out[2, l] = y[3, l], y[4, l], y[5, l]
        ml = m[l]
        a = W[0, l] / ml
        out[3, l] = -y[8, l] * a + fext[0, l] / ml  # dv = g e3 - R e3 F / m + fext / m
        out[4, l] = -y[11, l] * a + fext[1, l] / ml
        out[5, l] = g - y[14, l] * a + fext[2, l] / ml
        for i in range(3):  # dR = R hat(w): row i of R hat(w) is r_i x w
            r0, r1, r2 = y[6 + 3 * i, l], y[7 + 3 * i, l], y[8 + 3 * i, l]
            out[6 + 3 * i, l] = r1 * w2 - r2 * w1
            out[7 + 3 * i, l] = r2 * w0 - r0 * w2
            out[8 + 3 * i, l] = r0 * w1 - r1 * w0
        jw0 = J[0, 0, l] * w0 + J[0, 1, l] * w1 + J[0, 2, l] * w2
        jw1 = J[1, 0, l] * w0 + J[1, 1, l] * w1 + J[1, 2, l] * w2
        jw2 = J[2, 0, l] * w0 + J[2, 1, l] * w1 + J[2, 2, l] * w2
        m0 = W[1, l] - (w1 * jw2 - w2 * jw1)  # J dw = tau - w x J w
        m1 = W[2, l] - (w2 * jw0 - w0 * jw2)
        m2 = W[3, l] - (w0 * jw1 - w1 * jw0)
        for i in range(3):
            out[15 + i, l] = Jinv[i, 0, l] * m0 + Jinv[i, 1, l] * m1 + Jinv[i, 2, l] * m2


@kernel(inline=True)
def rk4_lanes(y, W, m, J, Jinv, g, fext, h, work, tmp, n):
    """One classical RK4 step of :func:`rhs_lanes` of length ``h`` (s), then R projected back
    onto SO(3); ``y`` (18, L) in place, ``work`` (4, 18, L) and ``tmp`` (18, L) scratch
    (separate arrays: see :class:`Lanes`).

    ``W`` (3, 4, L): the body wrench ``(f_z, tau)`` (N, N m) at the start, the middle and the
    end of the substep (:func:`motor_stages_lanes`), so that a wrench that varies in time
    enters every stage at that stage's time and the step keeps RK4's fourth order.
    """
    # One call of rhs in a loop over the stages, not four: each inlined copy of rhs costs
    # Numba seconds of compile time, and the loop runs as fast.
    for l in range(n):
        for i in range(STATE_DIM):
            tmp[i, l] = y[i, l]
    for stage in range(4):  # k_s = rhs(t + c_s h, y + c_s h k_{s-1}), c = 0, 1/2, 1/2, 1
        k = work[stage]
        rhs_lanes(tmp, W[(stage + 1) // 2], m, J, Jinv, g, fext, k, n)
        if stage < 3:
            c = h if stage == 2 else 0.5 * h
            for l in range(n):
                for i in range(STATE_DIM):
                    tmp[i, l] = y[i, l] + c * k[i, l]
    k1, k2, k3, k4 = work[0], work[1], work[2], work[3]
    for l in range(n):
        for i in range(STATE_DIM):
            y[i, l] += (k1[i, l] + 2.0 * k2[i, l] + 2.0 * k3[i, l] + k4[i, l]) * (h / 6.0)
    orthonormalize_lanes(y, STATE_ROT, 2, n)


@kernel(inline=True)
def motor_stages_lanes(mixing, cmd, thrust, lag, h, W, n):
    """The first-order motor lag over one RK4 substep of length ``h`` (s), exactly, for the
    assemblies of lanes ``l < n``.

    A rotor thrust ``f`` with time constant ``lag`` (s) follows its held command ``c`` as
    ``f(t) = c + (f(0) - c) exp(-t / lag)``; without lag (``lag <= 0``) it is ``c`` at once.
    Writes the body wrench of all robots at ``t = 0, h/2, h`` into ``W`` (3, 4, L) for
    :func:`rk4_lanes`'s stages and advances ``thrust`` (N, 4, L) N to ``t = h``; ``mixing``
    (N, 4, 4, L), ``cmd`` (N, 4, L) N.

    Why at the stage times: on one ``hard`` episode replayed open loop for 5 s at 5 substeps,
    against 320, holding the end-of-substep thrust over the substep drifted 0.34 m (first
    order), holding the substep mean 6.4e-5 m (second order, 4x less per halving), the exact
    response at RK4's stage times 2.5e-7 m (fourth order, 16x; ``benchmarks/bench_motor_lag.py``).
    """
    if lag <= 0:  # the thrusts are the commands: one wrench for the three stage times
        for q in range(cmd.shape[0]):
            for l in range(n):
                for j in range(4):
                    thrust[q, j, l] = cmd[q, j, l]
        total_wrench_lanes(mixing, thrust, W[0], n)
        for l in range(n):
            for i in range(4):
                W[1, i, l] = W[2, i, l] = W[0, i, l]
        return
    start = 1.0
    mid = math.exp(-0.5 * h / lag)
    end = math.exp(-h / lag)
    for l in range(n):
        for i in range(4):
            W[0, i, l] = W[1, i, l] = W[2, i, l] = 0.0
    for q in range(cmd.shape[0]):
        for l in range(n):
            for i in range(4):  # per robot, then summed: the order of total_wrench_lanes
                s0, s1, s2 = 0.0, 0.0, 0.0
                for j in range(4):
                    c, a = cmd[q, j, l], mixing[q, i, j, l]
                    f0 = thrust[q, j, l] - c
                    s0 += a * (c + f0 * start)
                    s1 += a * (c + f0 * mid)
                    s2 += a * (c + f0 * end)
                W[0, i, l] += s0
                W[1, i, l] += s1
                W[2, i, l] += s2
            for j in range(4):
                c = cmd[q, j, l]
                thrust[q, j, l] = c + (thrust[q, j, l] - c) * end


@kernel(inline=True)
def advance_lanes(s, g, lag, dt, substeps, n):
    """One control period ``dt`` (s) of the assemblies of lanes ``l < n`` of ``s``
    (:class:`Lanes`) in ``substeps`` RK4 steps (in place).

    The commands ``s.cmd`` are held; with a motor time constant ``lag`` (s) the rotor
    thrusts ``s.thrust`` follow them by the exact first-order response, evaluated at every
    RK4 stage (:func:`motor_stages_lanes`), else they equal the commands.
    """
    y, W, work = s.y, s.W, s.work
    h = dt / substeps
    for sub in range(substeps):
        if lag > 0 or sub == 0:  # without lag the wrench is held
            motor_stages_lanes(s.mixing, s.cmd, s.thrust, lag, h, W, n)
        rk4_lanes(y, W, s.m, s.J, s.Jinv, g, s.fext, h, work, s.ys, n)


@kernel
def _step_block(x, cmd, thrust, mixing, mass, inertia, inertia_inv, g, lag, dt, substeps, fext,
                lo, n):
    s = new_lanes(cmd.shape[1])
    load_lanes(s, x, cmd, thrust, mixing, mass, inertia, inertia_inv, lo, n)
    for l in range(n):
        for k in range(3):
            s.fext[k, l] = fext[lo + l, k]
    advance_lanes(s, g, lag, dt, substeps, n)
    store_lanes(s, x, thrust, lo, n)


@kernel(parallel=True)
def step_kernel(x, cmd, thrust, mixing, mass, inertia, inertia_inv, g, lag, dt, substeps,
                fext):
    """:func:`advance_lanes` for every assembly of a batch, blocks of ``LANES`` in parallel.

    Args:
        x: (B, 18) states, updated in place.
        cmd: (B, N, 4) thrust commands, N (already saturated to [0, f_max]).
        thrust: (B, N, 4) rotor thrusts, N, updated in place.
        mixing: (B, N, 4, 4); mass (B,) kg; inertia, inertia_inv (B, 3, 3) kg m^2.
        g: m/s^2; lag: motor time constant, s (0: none); dt: control period, s;
        substeps: RK4 steps per period; fext: (B, 3) external force, N, inertial.
    """
    B = x.shape[0]
    for c in numba.prange((B + LANES - 1) // LANES):  # a call: see sim.record on prange
        _step_block(x, cmd, thrust, mixing, mass, inertia, inertia_inv, g, lag, dt, substeps,
                    fext, c * LANES, min(LANES, B - c * LANES))


def body_wrench(mixing: np.ndarray, thrusts: np.ndarray) -> np.ndarray:
    """Total body wrench ``(f_z, tau)`` of all robots, shape (..., 4).

    Args:
        mixing: (..., N, 4, 4) from :func:`assembly_mixing`.
        thrusts: (..., N, 4) rotor thrusts, N.
    """
    thrusts = np.asarray(thrusts, float)
    batch, N = thrusts.shape[:-2], thrusts.shape[-2]
    M = int(np.prod(batch))
    out = np.empty((4, M))
    _wrench_lanes(_lanes(mixing, batch, (N, 4, 4)), _lanes(thrusts, batch, (N, 4)), out)
    return out.T.reshape(batch + (4,))


def _lanes(a: np.ndarray, batch: tuple, tail: tuple) -> np.ndarray:
    """``a`` broadcast to ``batch + tail`` as a new C-contiguous float64 ``tail + (M,)``
    array: the lane layout (:class:`Lanes`) of all M assemblies at once."""
    rows = broadcast_rows(a, batch, tail)
    return np.ascontiguousarray(np.moveaxis(rows, 0, -1))


@kernel
def _wrench_lanes(mixing, thrusts, out):
    total_wrench_lanes(mixing, thrusts, out, thrusts.shape[-1])


@kernel
def _rhs_all(y, W, m, J, Jinv, g, fext, out):
    rhs_lanes(y, W, m, J, Jinv, g, fext, out, y.shape[1])


def _body_rows(body: BodyParams, batch: tuple) -> tuple:
    return (broadcast_rows(body.mass, batch), broadcast_rows(body.inertia, batch, (3, 3)))


def derivatives(
    state: RigidState, wrench: np.ndarray, body: BodyParams, external_force: np.ndarray,
    inertia_inv: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Right-hand side of eqs. (3)-(6) (:func:`rhs_lanes`): ``(dh, dv, dR, dw)`` with the
    shapes of the state.

    Args:
        wrench: (..., 4) body wrench ``(f_z, tau)`` about the centre of mass, N and N m.
        external_force: (..., 3) N, inertial (wind).
        inertia_inv: (..., 3, 3) inverse of ``body.inertia``.
    """
    batch = state.position.shape[:-1]
    y = _lanes(state.to_vector(), batch, (STATE_DIM,))
    out = np.empty_like(y)
    _rhs_all(y, _lanes(wrench, batch, (4,)), _lanes(body.mass, batch, ()),
             _lanes(body.inertia, batch, (3, 3)), _lanes(inertia_inv, batch, (3, 3)),
             float(body.gravity), _lanes(external_force, batch, (3,)), out)
    d = RigidState.from_vector(out.T.reshape(batch + (STATE_DIM,)))
    return d.position, d.velocity, d.rotation, d.omega


def step(
    state: RigidState, thrust_command: np.ndarray, motor_thrust: np.ndarray, body: BodyParams,
    dt: float, substeps: int, external_force: np.ndarray | None = None,
) -> tuple[RigidState, np.ndarray]:
    """Advance the assemblies by one control period ``dt`` in ``substeps`` RK4 steps
    (:func:`advance_lanes` on each).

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
    x = broadcast_rows(state.to_vector(), batch, (STATE_DIM,))
    cmd = broadcast_rows(np.clip(thrust_command, 0.0, body.f_max), batch, (N, 4))
    thrust = broadcast_rows(motor_thrust, batch, (N, 4))
    ext = np.zeros(batch + (3,)) if external_force is None else external_force
    mass, inertia = _body_rows(body, batch)
    step_kernel(x, cmd, thrust, broadcast_rows(body.mixing, batch, (N, 4, 4)), mass, inertia,
                np.linalg.inv(inertia), float(body.gravity), float(body.motor_time_constant),
                float(dt), int(substeps), broadcast_rows(ext, batch, (3,)))
    return (RigidState.from_vector(x.reshape(batch + (STATE_DIM,))),
            thrust.reshape(batch + (N, 4)))
