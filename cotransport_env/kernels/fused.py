"""Compiled (Numba) task step: controller, action mapping, physics, sensing and reward in one call.

``TransportTask.step`` made six kernel calls and some fifty small NumPy calls per step, about
80 us at one environment of which the arithmetic is a few.  ``task_step_kernel`` chains the
existing kernels (``control``, ``dynamics``, ``observe``, ``task``) on preallocated buffers with
the same arithmetic in the same order, so its results are bit-identical to that sequence.  The
rows whose allocation (14) is infeasible (or whose observation is not finite) still go to the
NumPy fallback: the kernel then returns ``NEEDS_FALLBACK`` before changing any state, and the
caller repairs ``f_ctrl`` and calls again with ``run_controller=False``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cotransport_env.kernels.control import controller_kernel
from cotransport_env.kernels.dynamics import step_kernel
from cotransport_env.kernels.observe import observe_kernel, tracking_kernel
from cotransport_env.kernels.task import task_kernel

DONE, DONE_TERMINATED, NEEDS_FALLBACK, TABLE_EXHAUSTED = 0, 1, 2, 3
# Entries of the parameter vector ``p`` of task_step_kernel: scalars, then the constant arrays.
(P_KP, P_KV, P_KR, P_KW, P_G, P_FMAX, P_RESIDUAL_SCALE, P_MASS, P_N, P_LAG, P_DT, P_GUST_A,
 P_GUST_C, P_FHOVER, P_GROUND_Z, P_COS_TILT, P_TUBE) = range(17)
P_WEIGHTS = 17  # p[17:22]: the reward weights of task_kernel
P_MINV = 22  # p[22:38]: the (4, 4) inverse of eq. (1), row-major
P_WIND = 38  # p[38:41]: constant wind force, N, inertial
P_INERTIA6 = 41  # p[41:47]: nominal J entries, as observe_kernel
P_NOISE_STD = 47  # p[47:51]: sensor noise standard deviations, as observe_kernel
NUM_PARAMS = 51
# Columns of the reference table: position, velocity, acc, jerk, snap (3 each), heading (2).
REF_COLUMNS = 17


def work_size(B: int, N: int) -> int:
    """Length of the float64 work buffer of ``work_views``."""
    return B * N * (44 + 4 + 4 + 44) + B * (3 + REF_COLUMNS)


@njit(cache=True)
def work_views(work, B, N):
    """The buffers inside ``work``: rows (B N, 44) float64 observations, f_ctrl (B N, 4) N and
    wrench (B N, 4) of the controller, wind (B, 3) N, ref (B, REF_COLUMNS) and obs64
    (B, N, 44) (one argument instead of six: each costs about 50 ns of dispatch)."""
    M = B * N
    rows = work[0:44 * M].reshape((M, 44))
    f_ctrl = work[44 * M:48 * M].reshape((M, 4))
    wrench = work[48 * M:52 * M].reshape((M, 4))
    o = 52 * M
    wind = work[o:o + 3 * B].reshape((B, 3))
    ref = work[o + 3 * B:o + (3 + REF_COLUMNS) * B].reshape((B, REF_COLUMNS))
    o += (3 + REF_COLUMNS) * B
    obs64 = work[o:o + 44 * M].reshape((B, N, 44))
    return rows, f_ctrl, wrench, wind, ref, obs64


@njit(cache=True)
def _clip(v, lo, hi):
    """``np.clip`` of one float (NaN propagates; ``-0.0`` clipped at 0 gives ``0.0``)."""
    if v != v:
        return v
    v = v if v > lo else lo
    return v if v < hi else hi


@njit(cache=True)
def task_step_kernel(run_controller, residual, p, substeps, max_steps, work, obs, feasible,
                     actions, thrust, x, motor, mixing, mass, inertia, inertia_inv, gust, xi,
                     steps, time, table, d, alpha, noise, e_p, e_R, flags, terms, reward, done):
    """One step of ``TransportTask`` for every environment; returns DONE (DONE_TERMINATED when
    an environment terminated), or NEEDS_FALLBACK / TABLE_EXHAUSTED with no state changed.

    Args:
        run_controller: evaluate the controller on ``obs`` (else ``f_ctrl`` in ``work`` is
            given).
        residual: residual action mode (else thrust mode; the controller is not used).
        p: (NUM_PARAMS,) parameters, see the ``P_*`` indices; substeps: RK4 steps per period;
            max_steps: truncation step count.
        work: (work_size(B, N),) float64 buffers, see ``work_views``.
        obs: (B, N, 44) float32 observations, read by the controller, then overwritten with
            the new ones (non-finite entries -> 0).
        feasible: (B, N) bool output, the allocation flags.
        actions: (B, N, 4) float64; thrust: (B, N, 4) output, applied commands, N.
        x, motor, mixing, mass, inertia, inertia_inv: the state and body of ``step_kernel``.
        gust: (B, 3) N, updated in place from the standard normals ``xi`` (B, 3) (shape (0, 3)
            without gusts).
        steps: (B,) int64 and time: (B,) s, advanced in place.
        table: (T, REF_COLUMNS) reference at every control step.
        d, alpha, noise: as ``observe_kernel``.
        e_p, e_R: (B, 3) outputs; flags, reward: outputs of ``task_kernel``; terms: (5, B)
            its reward terms, one row per term (a dict of rows costs a third of columns);
        done: (2, B) bool output, (terminated, truncated).
    """
    B, N = obs.shape[0], obs.shape[1]
    for b in range(B):
        if steps[b] + 1 >= table.shape[0]:
            return TABLE_EXHAUSTED
    rows, f_ctrl, wrench, wind, ref, obs64 = work_views(work, B, N)
    minv = p[P_MINV:P_MINV + 16].reshape((4, 4))
    f_max = p[P_FMAX]
    if residual and run_controller:
        for b in range(B):
            for n in range(N):
                for k in range(obs.shape[2]):
                    rows[b * N + n, k] = obs[b, n, k]
        flat = feasible.reshape(B * N)
        controller_kernel(rows, p[P_KP], p[P_KV], p[P_KR], p[P_KW], p[P_G], minv, f_max,
                          f_ctrl, flat, wrench)
        for i in range(B * N):
            if not flat[i]:
                return NEEDS_FALLBACK
    scale = p[P_RESIDUAL_SCALE]
    for b in range(B):
        for n in range(N):
            for k in range(4):
                a = _clip(actions[b, n, k], -1.0, 1.0)
                if residual:  # tasks.thrusts: through thrust_to_action and action_to_thrust
                    u = _clip(2.0 * f_ctrl[b * N + n, k] / f_max - 1.0, -1.0, 1.0)
                    base = _clip(0.5 * (u + 1.0) * f_max, 0.0, f_max)
                    thrust[b, n, k] = _clip(base + scale * a, 0.0, f_max)
                else:
                    thrust[b, n, k] = _clip(0.5 * (a + 1.0) * f_max, 0.0, f_max)
    for b in range(B):
        for k in range(3):
            wind[b, k] = p[P_WIND + k] + gust[b, k]
    step_kernel(x, thrust, motor, mixing, mass, inertia, inertia_inv, p[P_G], p[P_LAG], p[P_DT],
                substeps, wind)
    if xi.shape[0] > 0:
        for b in range(B):
            for k in range(3):
                gust[b, k] = p[P_GUST_A] * gust[b, k] + p[P_GUST_C] * xi[b, k]
    for b in range(B):
        steps[b] += 1
        time[b] = steps[b] * p[P_DT]
        for k in range(REF_COLUMNS):
            ref[b, k] = table[steps[b], k]
    tracking_kernel(x, ref[:, 0:3], ref[:, 3:6], ref[:, 6:9], ref[:, 15:17], p[P_MASS], p[P_KP],
                    p[P_KV], p[P_G], e_p, e_R)
    observe_kernel(x, ref[:, 0:3], ref[:, 3:6], ref[:, 6:9], ref[:, 9:12], ref[:, 12:15],
                   ref[:, 15:17], d, alpha, p[P_MASS], p[P_INERTIA6:P_INERTIA6 + 6], p[P_N], motor,
                   noise, p[P_NOISE_STD:P_NOISE_STD + 4], obs64)
    for b in range(B):
        for n in range(N):
            for k in range(obs.shape[2]):
                v = np.float32(obs64[b, n, k])  # as astype(np.float32), then nan_to_num
                obs[b, n, k] = v if math.isfinite(v) else np.float32(0.0)
    task_kernel(x, e_p, e_R, thrust, p[P_FHOVER], f_max, p[P_WEIGHTS:P_WEIGHTS + 5],
                p[P_GROUND_Z], p[P_COS_TILT], p[P_TUBE], flags, terms.T, reward)
    code = DONE
    for b in range(B):
        term = flags[b, 0] or flags[b, 1] or flags[b, 2] or flags[b, 3]
        done[0, b] = term
        done[1, b] = steps[b] >= max_steps and not term
        if term:
            code = DONE_TERMINATED
    return code
