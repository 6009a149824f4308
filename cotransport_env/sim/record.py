"""The simulator's record and the compiled functions that advance and read it.

:class:`SimData` is the state of ``B`` assemblies of ``N`` robots (every array with its shape
and unit), :class:`SimParams` the constants of a scenario.  :func:`advance_chunk`,
:func:`observe_envs` and :func:`tracking_envs` (over a block of environments) are the
simulator's step, sensing and true tracking error; the loops below run them over chunks of
``CHUNK_ENVS`` environments, serially or on all Numba threads, and the task's fused step
(``envs.step``) calls the same functions.  ``sim.simulator.TransportSim`` owns the record
and is its only writer through these functions.

Sensor noise and gusts: see ``sim.simulator``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from cotransport_env.control.observation import (
    OBS_DIM,
    REF_ROW_ACC,
    REF_ROW_HEADING,
    REF_ROW_POS,
    REF_ROW_VEL,
    observation_row,
)
from cotransport_env.control.se3_rows import (
    attitude_error_row,
    desired_force_row,
)
from cotransport_env.jit import kernel
from cotransport_env.physics.dynamics import advance_lanes
from cotransport_env.physics.so3 import euler_zyx_row, from_euler_zyx_row
from cotransport_env.physics.state import (
    LANES,
    STATE_DIM,
    STATE_OMEGA,
    STATE_POS,
    STATE_ROT,
    STATE_VEL,
    lane_index,
    load_lanes,
    new_lanes,
    store_lanes,
)

PARALLEL_MIN_ENVS = 64
"""Batches of at least this many environments run the compiled loops over environments on all
Numba threads (``numba.set_num_threads``); smaller ones run serially (thread start-up would
cost more than it saves)."""


class SimData(NamedTuple):
    """The simulator's state: B assemblies of N robots, owned by :class:`TransportSim` and
    advanced in place by its row functions.  Frames: inertial z down, body z down.

    Attributes:
        x: (B, 18) true states ``[h m, v m/s, R row-major (body to inertial), w rad/s body]``.
        motor: (B, N, 4) rotor thrusts, N (lagging the commands with a motor time constant).
        steps: (B,) int64 control steps since the environment's reset.
        time: (B,) s, ``steps * control_dt``.
        gust: (B, 3) N, current gust force, inertial.
        d, alpha: (B, N) true attachment distance (m) and angle (rad); each robot knows its own.
        direction: (B, N, 2) ``(cos alpha, sin alpha)``, set with ``alpha`` at reset (each
            robot's observation carries it: two libm calls per robot and step were a third of
            the observation's time at 1024 x 8).
        mass: (B,) kg, true mass.
        inertia, inertia_inv: (B, 3, 3) kg m^2, true inertia about the true centre of mass.
        mixing: (B, N, 4, 4) rotor thrusts of each robot -> body wrench about the true centre of
            mass (eqs. 1-2 with the centre-of-mass offset).
    """

    x: np.ndarray
    motor: np.ndarray
    steps: np.ndarray
    time: np.ndarray
    gust: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    direction: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    inertia_inv: np.ndarray
    mixing: np.ndarray


class SimParams(NamedTuple):
    """Constants of a simulator, from its config (and the tabulated reference).

    Attributes:
        gravity: m/s^2; f_max: rotor thrust limit, N; motor_time_constant: s (0: none).
        control_dt: s; substeps: RK4 steps per control period.
        wind: (3,) constant wind force, N, inertial.
        gust_decay, gust_gain: ``a`` and ``c`` of the gust update (module docstring).
        nominal_mass: kg; nominal_inertia6: (6,) kg m^2 (``control.observation.INERTIA6``): what the
            robots are told (observation) and what the tracking error uses.
        noise_std: (4,) sensor noise of position (m), velocity (m/s), Euler angles (rad) and
            body rates (rad/s).
        num_robots: N (float, as observed).
        kp, kv: the eq. (7) gains of the desired attitude in the true tracking error.
        reference: (T, REF_ROW) the broadcast reference at control steps ``0 .. T-1``
            (``ReferenceSample.row``).
    """

    gravity: float
    f_max: float
    motor_time_constant: float
    control_dt: float
    substeps: int
    wind: np.ndarray
    gust_decay: float
    gust_gain: float
    nominal_mass: float
    nominal_inertia6: np.ndarray
    noise_std: np.ndarray
    num_robots: float
    kp: float
    kv: float
    reference: np.ndarray


@kernel(inline=True)
def sense_row(x, noise, std, meas):
    """One robot's measurement ``meas`` (18,) of the true state ``x`` (18,): noise (12,)
    standard normals (position, velocity, Euler angles, rates) scaled by ``std`` (4,), or
    the exact state when ``noise`` is empty."""
    for k in range(STATE_DIM):
        meas[k] = x[k]
    if noise.shape[0] == 0:
        return
    for k in range(3):
        meas[STATE_POS + k] += std[0] * noise[k]
        meas[STATE_VEL + k] += std[1] * noise[3 + k]
        meas[STATE_OMEGA + k] += std[3] * noise[9 + k]
    phi, theta, psi = euler_zyx_row(x, STATE_ROT)
    from_euler_zyx_row(phi + std[2] * noise[6], theta + std[2] * noise[7],
                       psi + std[2] * noise[8], meas, STATE_ROT)


@kernel(inline=True)
def observe_envs(data, p, lo, hi, noise, out, finite_only, meas, row):
    """Every robot's observation of environments ``lo .. hi-1`` into ``out[b]`` (of (B, N,
    OBS_DIM), float64 or float32: each entry rounded to ``out``'s dtype, then, with
    ``finite_only``, replaced by 0 where that is not finite), with its own sensor noise
    ``noise[b]`` (of (B, N, 12); shape (B, N, 0) for none); ``meas`` (18,) and ``row``
    (OBS_DIM,) float64 scratch.  Fields bound once per block (see :func:`advance_chunk`)."""
    x, d, direction, motor, steps = data.x, data.d, data.direction, data.motor, data.steps
    std, reference, J6 = p.noise_std, p.reference, p.nominal_inertia6
    mass, N = p.nominal_mass, p.num_robots
    for b in range(lo, hi):
        xb, ref = x[b], reference[steps[b]]
        for n in range(out.shape[1]):
            sense_row(xb, noise[b, n], std, meas)
            observation_row(meas[STATE_POS:STATE_POS + 3], meas[STATE_VEL:STATE_VEL + 3],
                            meas[STATE_ROT:STATE_ROT + 9], meas[STATE_OMEGA:STATE_OMEGA + 3],
                            ref, d[b, n], direction[b, n, 0], direction[b, n, 1], mass, J6, N,
                            motor[b, n], row)
            for k in range(OBS_DIM):
                out[b, n, k] = row[k]
                if finite_only and not math.isfinite(out[b, n, k]):
                    out[b, n, k] = 0.0


# Rows of the lane scratch of :func:`tracking_envs` (row ``k`` of lane ``l`` at ``k LANES + l``):
# the true state, the reference's position, velocity, acceleration and heading, the errors.
_T_X, _T_POS, _T_VEL, _T_ACC, _T_HEADING = 0, STATE_DIM, STATE_DIM + 3, STATE_DIM + 6, \
    STATE_DIM + 9
_T_EP, _T_ER = STATE_DIM + 11, STATE_DIM + 14
TRACKING_ROWS = STATE_DIM + 17
"""Rows of the scratch of :func:`tracking_envs`: ``np.empty(TRACKING_ROWS * LANES)``."""


@kernel(inline=True)
def tracking_envs(data, p, lo, hi, e_p, e_R, S):
    """True position errors ``e_p[b]`` (of (B, 3)) m and eq. (9)'s ``e_R[b]`` (of (B, 3)) of
    environments ``lo .. hi-1``, against the SE(3) desired attitude of the true state (nominal
    mass, ``kp``, ``kv``); ``S`` (TRACKING_ROWS LANES,) float64 scratch.

    In blocks of ``LANES`` environments: the state and reference copied into ``S``, the
    environment (lane) innermost, then one pass over the lanes that reads and writes ``S``
    alone at constant offsets, so that it runs in the vector registers (the reasons of
    ``control.distributed.controller_block``)."""
    x, ref, steps = data.x, p.reference, data.steps
    mass, kp, kv, g = p.nominal_mass, p.kp, p.kv, p.gravity
    L, X = LANES, _T_X
    for start in range(lo, hi, L):
        n = min(L, hi - start)
        for l in range(n):
            b = start + l
            t = steps[b]
            for k in range(STATE_DIM):
                S[lane_index(X + k, l)] = x[b, k]
            for k in range(3):
                S[lane_index(_T_POS + k, l)] = ref[t, REF_ROW_POS + k]
                S[lane_index(_T_VEL + k, l)] = ref[t, REF_ROW_VEL + k]
                S[lane_index(_T_ACC + k, l)] = ref[t, REF_ROW_ACC + k]
            for k in range(2):
                S[lane_index(_T_HEADING + k, l)] = ref[t, REF_ROW_HEADING + k]
        for l in range(n):  # the vector pass: no calls, no stores but to S
            for k in range(3):
                hk, rk = S[lane_index(X + STATE_POS + k, l)], S[lane_index(_T_POS + k, l)]
                S[lane_index(_T_EP + k, l)] = hk - rk
            v, rv, ra = X + STATE_VEL, _T_VEL, _T_ACC
            x0, x1, x2 = S[lane_index(v, l)], S[lane_index(v + 1, l)], S[lane_index(v + 2, l)]
            r0, r1, r2 = S[lane_index(rv, l)], S[lane_index(rv + 1, l)], \
                S[lane_index(rv + 2, l)]
            F = desired_force_row(
                S[lane_index(_T_EP, l)], S[lane_index(_T_EP + 1, l)],
                S[lane_index(_T_EP + 2, l)], x0 - r0, x1 - r1, x2 - r2, S[lane_index(ra, l)],
                S[lane_index(ra + 1, l)], S[lane_index(ra + 2, l)], mass, kp, kv, g)
            q = X + STATE_ROT
            R = (S[lane_index(q, l)], S[lane_index(q + 1, l)], S[lane_index(q + 2, l)],
                 S[lane_index(q + 3, l)], S[lane_index(q + 4, l)], S[lane_index(q + 5, l)],
                 S[lane_index(q + 6, l)], S[lane_index(q + 7, l)], S[lane_index(q + 8, l)])
            _, _, e = attitude_error_row(F[0], F[1], F[2], S[lane_index(_T_HEADING, l)],
                                         S[lane_index(_T_HEADING + 1, l)], R)
            S[lane_index(_T_ER, l)], S[lane_index(_T_ER + 1, l)], S[lane_index(_T_ER + 2, l)] = e
        for l in range(n):
            for k in range(3):
                e_p[start + l, k] = S[lane_index(_T_EP + k, l)]
                e_R[start + l, k] = S[lane_index(_T_ER + k, l)]


CHUNK_ENVS = LANES
"""Environments per task of the loops over environments (scratch is allocated per chunk): one
block of lanes of the dynamics (``physics.state.LANES``)."""


@kernel
def advance_chunk(data, p, lo, hi, cmd, xi):
    """One control period of environments ``lo .. hi-1``: the commands ``cmd[b]`` (of (B, N,
    4), N), saturated to ``[0, f_max]`` in place, held over the period with the wind and the
    current gust; then the gust update with the standard normals ``xi[b]`` (of (B, 3);
    ignored when ``gust_gain`` is 0) and the clock.  The environments run in blocks of up to
    ``LANES`` lanes of one :class:`~cotransport_env.physics.state.Lanes`
    (:func:`~cotransport_env.physics.dynamics.advance_lanes`).

    A block of environments, not one: the record's fields are bound once here (each read of
    a field is an atomic reference-count pair; per environment they cost a fifth of the step).
    The loop is this kernel's own body, not an inlined function of its own: Numba's inliner
    deep-copies the inlined IR with its whole scope once per block, a cost that grows with
    the square of the callee, and one level less of inlining the dynamics was about 2 of this
    kernel's 8 s of compilation (``benchmarks/bench_cold_start.py``).
    """
    s = new_lanes(cmd.shape[1])
    x, motor, mixing, mass, inertia, inertia_inv = data.x, data.motor, data.mixing, data.mass, \
        data.inertia, data.inertia_inv
    gust, steps, time = data.gust, data.steps, data.time
    wind, f_max, gravity, lag, dt = p.wind, p.f_max, p.gravity, p.motor_time_constant, \
        p.control_dt
    substeps, decay, gain = p.substeps, p.gust_decay, p.gust_gain
    fext = s.fext
    for b in range(lo, hi):
        for n in range(cmd.shape[1]):
            for k in range(4):
                c = cmd[b, n, k]
                cmd[b, n, k] = c if c != c else min(max(c, 0.0), f_max)  # np.clip: NaN stays
    for start in range(lo, hi, LANES):
        n = min(LANES, hi - start)
        load_lanes(s, x, cmd, motor, mixing, mass, inertia, inertia_inv, start, n)
        for l in range(n):
            for k in range(3):
                fext[k, l] = wind[k] + gust[start + l, k]
        advance_lanes(s, gravity, lag, dt, substeps, n)
        store_lanes(s, x, motor, start, n)
    for b in range(lo, hi):
        if gain > 0:
            for k in range(3):
                gust[b, k] = decay * gust[b, k] + gain * xi[b, k]
        steps[b] += 1
        time[b] = steps[b] * dt


@kernel
def observe_chunk(data, p, lo, hi, noise, out):
    """:func:`observe_envs` with its own scratch; non-finite entries are 0 in a float32 ``out``
    (the task's observations, in its reset and its step: one compiled signature) and kept in a
    float64 one.  (A flag argument would not do: the step's constant ``True`` is typed as a
    literal, a second signature to compile.)"""
    observe_envs(data, p, lo, hi, noise, out, out.itemsize == 4, np.empty(STATE_DIM),
                 np.empty(OBS_DIM))


@kernel
def tracking_chunk(data, p, lo, hi, e_p, e_R, S):
    """:func:`tracking_envs` with the caller's scratch ``S`` (at least ``TRACKING_ROWS LANES``
    float64): the task's step passes one it keeps, so a step allocates none."""
    tracking_envs(data, p, lo, hi, e_p, e_R, S)


# The bodies of the loops over chunks are calls of non-inlined functions: inlined into a
# prange body, writes through the record's fields (data.steps[b] += 1, data.gust[b, k] = ...)
# were lost in the parallel variant (Numba 0.68; tests/test_sim_truth.py catches it).
def _advance_all(data, p, cmd, xi):
    B = data.x.shape[0]
    for c in numba.prange((B + CHUNK_ENVS - 1) // CHUNK_ENVS):
        advance_chunk(data, p, c * CHUNK_ENVS, min(B, (c + 1) * CHUNK_ENVS), cmd, xi)


def _observe_all(data, p, noise, out):
    B = data.x.shape[0]
    for c in numba.prange((B + CHUNK_ENVS - 1) // CHUNK_ENVS):
        observe_chunk(data, p, c * CHUNK_ENVS, min(B, (c + 1) * CHUNK_ENVS), noise, out)


def _tracking_all(data, p, e_p, e_R):
    B = data.x.shape[0]
    for c in numba.prange((B + CHUNK_ENVS - 1) // CHUNK_ENVS):
        tracking_chunk(data, p, c * CHUNK_ENVS, min(B, (c + 1) * CHUNK_ENVS), e_p, e_R,
                       np.empty(TRACKING_ROWS * LANES))


# Serial callers (B < PARALLEL_MIN_ENVS) call the chunk functions once over all environments
# (``lo, hi = 0, B``; the environments are independent, so the result is the same): a serial
# loop over chunks would be one more function to compile on a first run.
advance_parallel = kernel(_advance_all, parallel=True)
observe_parallel = kernel(_observe_all, parallel=True)
tracking_parallel = kernel(_tracking_all, parallel=True)
