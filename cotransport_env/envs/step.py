"""The task's step in one compiled call, for every environment of a batch.

:func:`task_chunk` runs these phases, in this order, over a block of environments (all of a
small batch; chunks of ``CHUNK_ENVS`` in parallel for large batches,
:data:`task_step_parallel`): the distributed controller
(:func:`control.distributed.controller_block`, residual mode), the action mapping
(``control.actions``), the simulator's step (:func:`sim.record.advance_chunk`), the true
tracking error and the observations (:func:`sim.record.tracking_chunk`,
:func:`sim.record.observe_chunk`) and the reward and terminations
(:func:`envs.outcome.outcome_block`).  :class:`envs.task.StepRunner` draws the noise, checks the
actions and packs the result; it is the only caller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from cotransport_env.control.actions import residual_thrust, thrust_of_action
from cotransport_env.control.distributed import (
    LANE_ROWS,
    ROW_LANES,
    ControllerScratch,
    controller_block,
)
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.envs.outcome import OUTCOME_ROWS, outcome_block
from cotransport_env.jit import kernel
from cotransport_env.physics.state import LANES
from cotransport_env.sim.record import (
    CHUNK_ENVS,
    TRACKING_ROWS,
    advance_chunk,
    observe_chunk,
    tracking_chunk,
)


class StepOutputs(NamedTuple):
    """What :func:`task_chunk` writes, per step (fresh arrays, so results stay valid).

    Attributes:
        thrust: (B, N, 4) applied commands, N; f_ctrl: (B, N, 4) the controller's thrusts, N
            (residual mode; given when the controller is not run in the kernel).
        feasible: (B, N) bool allocation flags (residual mode).
        e_p, e_R: (B, 3) true errors; flags: (B, 5) terminations (``TERMINATIONS`` order).
        terms: (5, B) reward terms (``REWARD_TERMS`` order); reward: (B,).
        done: (2, B) bool, terminated and truncated.
        command: (B, N, 4) the commands saturated to ``[0, f_max]`` (work, not returned).
        f_rows, feasible_rows: ``f_ctrl`` and ``feasible`` viewed as (B N, 4) and (B N,) (the
            controller's rows; reshaped in the compiled code, the shape check's error message
            alone took 7 s to compile).
        scratch: (chunks, LANE_SCRATCH) float64, one row per chunk of ``CHUNK_ENVS``
            environments (one for a serial batch), the lane scratch of the tracking error and
            the outcome: kept by the caller, so that a step allocates none (at B = 1 the
            allocations were a measurable part of the step).
    """

    thrust: np.ndarray
    f_ctrl: np.ndarray
    feasible: np.ndarray
    e_p: np.ndarray
    e_R: np.ndarray
    flags: np.ndarray
    terms: np.ndarray
    reward: np.ndarray
    done: np.ndarray
    command: np.ndarray
    f_rows: np.ndarray
    feasible_rows: np.ndarray
    scratch: np.ndarray


LANE_SCRATCH = max(TRACKING_ROWS * LANES, OUTCOME_ROWS * LANES, LANE_ROWS * ROW_LANES)
"""Length of a row of ``StepOutputs.scratch``: the controller's pass, the tracking error and
then the outcome use it, one after the other."""


@kernel
def _controller_envs(rows, cp, group, r0, r1, f_ctrl, feasible, S):
    """The controller on observation rows ``r0 .. r1-1`` of the flat rows ``rows``
    (B N OBS_DIM,) float32, in groups of ``group`` robots sharing a reference: thrusts into
    ``f_ctrl`` (B N, 4) N, flags into ``feasible`` (B N,); ``S``: the chunk's lane scratch
    (at least ``LANE_ROWS * ROW_LANES``), so that the pass allocates none."""
    controller_block(rows[r0 * OBS_DIM:r1 * OBS_DIM], cp,
                     ControllerScratch(S[:LANE_ROWS * ROW_LANES]), group, f_ctrl[r0:r1],
                     feasible[r0:r1], np.empty((0, 4)))


@kernel
def task_chunk(data, sp, tp, cp, actions, noise, xi, obs, rows, out, lo, hi):
    """The task step of environments ``lo .. hi-1`` (see :data:`task_step_parallel` for the
    arguments), phase by phase
    over the block (the environments are independent).  Returns the number of environments of
    the block that terminated.

    Why each phase is its own compiled function and not inlined: inlined, this was one
    function of every equation of the package, and Numba took about 80 s (CPU, 2 cores) to
    compile it; apart, each phase compiles once, the simulator's phases are the very functions
    that ``reset`` compiled already, and a phase the call does not need (the controller in
    thrust mode: ``cp`` is None) is never compiled.  The calls cost a few reference counts per
    block of environments, nothing measurable (``benchmarks/bench_trees.py``)."""
    N = actions.shape[1]
    f_ctrl, thrust_out, cmd = out.f_ctrl, out.thrust, out.command
    if cp is not None:  # the N robots of one environment share its reference
        _controller_envs(rows, cp, N, lo * N, hi * N, out.f_rows, out.feasible_rows,
                         out.scratch[lo // CHUNK_ENVS])
    residual, f_max, scale = tp.residual, tp.f_max, tp.residual_scale
    for b in range(lo, hi):
        for n in range(N):
            for k in range(4):
                a = actions[b, n, k]
                if residual:
                    thrust = residual_thrust(a, f_ctrl[b, n, k], f_max, scale)
                else:
                    thrust = thrust_of_action(a, f_max)
                thrust_out[b, n, k] = thrust
                cmd[b, n, k] = thrust
    advance_chunk(data, sp, lo, hi, cmd, xi)
    e_p, e_R, S = out.e_p, out.e_R, out.scratch[lo // CHUNK_ENVS]
    tracking_chunk(data, sp, lo, hi, e_p, e_R, S)
    observe_chunk(data, sp, lo, hi, noise, obs)  # float32: non-finite -> 0
    steps, flags, done = data.steps, out.flags, out.done
    outcome_block(data.x, lo, hi, e_p, e_R, cmd, tp, flags, out.terms, out.reward, S)
    max_steps, ended = tp.max_steps, 0
    for b in range(lo, hi):
        term = flags[b, 0] or flags[b, 1] or flags[b, 2] or flags[b, 3] or flags[b, 4]
        done[0, b] = term
        done[1, b] = steps[b] >= max_steps and not term
        ended += 1 if term else 0
    return ended


def _task_step(data, sp, tp, cp, actions, noise, xi, obs, rows, out):
    B, ended = actions.shape[0], 0
    for chunk in numba.prange((B + CHUNK_ENVS - 1) // CHUNK_ENVS):
        ended += task_chunk(data, sp, tp, cp, actions, noise, xi, obs, rows, out,
                            chunk * CHUNK_ENVS, min(B, (chunk + 1) * CHUNK_ENVS))
    return ended


task_step_parallel = kernel(_task_step, parallel=True)
"""One task step of every environment, chunks of ``CHUNK_ENVS`` environments on all Numba
threads (batches of ``PARALLEL_MIN_ENVS`` or more; smaller ones call :func:`task_chunk` once
over all environments, ``lo, hi = 0, B``); arguments: the simulator's ``SimData`` and
``SimParams``, ``TaskParams``, ``ControllerParams`` to evaluate the controller on ``obs``
(residual mode), or None (thrust mode, or ``out.f_ctrl`` is given), actions (B, N, 4) float64,
sensor noise (B, N, 12) or (B, N, 0), gust normals (B, 3), ``obs`` (B, N, OBS_DIM) float32
(read by the controller, then overwritten with the new observations), ``rows``, the same
array viewed flat, (B N OBS_DIM,), and :class:`StepOutputs`; returns the
number of environments that terminated."""


@dataclass
class StepResult:
    """One step of a batch of B environments of N robots.

    Attributes:
        obs: (B, N, OBS_DIM) float32 observations after the step (non-finite entries -> 0).
        reward: (B,) float64; terms: its terms (see REWARD_TERMS), each (B,).
        terminated, truncated: (B,) bool; reason: (B,) name of the termination or "".
        thrust: (B, N, 4) applied thrust commands, N.
        feasible, fallback: (B, N) bool allocation flags of the controller (residual mode), or
            None in thrust mode (no allocation is solved there).
        e_p, e_R: (B, 3) true position (m) and attitude errors.
    """

    obs: np.ndarray
    reward: np.ndarray
    terms: dict
    terminated: np.ndarray
    truncated: np.ndarray
    reason: np.ndarray
    thrust: np.ndarray
    feasible: np.ndarray | None
    fallback: np.ndarray | None
    e_p: np.ndarray
    e_R: np.ndarray
