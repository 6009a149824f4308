"""The task's step in one compiled call, for every environment of a batch.

:func:`task_step` composes the row functions of the layers below, in this order, per
environment (in parallel over environments for large batches): the distributed controller
(:func:`control.distributed.controller_row`, residual mode), the action mapping
(``control.actions``), the simulator's step (:func:`sim.simulator.advance_env`), the true
tracking error and the observations (:func:`sim.simulator.tracking_env`,
:func:`sim.simulator.observe_env`) and the reward and terminations
(:func:`envs.outcome.outcome_row`).  :class:`StepRunner` draws the noise, checks the actions and
packs the result; it is the only caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numba
import numpy as np

from cotransport_env.control.actions import residual_thrust, thrust_of_action
from cotransport_env.control.distributed import (
    ControllerScratch,
    DistributedWrenchController,
    controller_block,
    new_scratch,
)
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.envs.outcome import (
    REWARD_TERMS,
    TERMINATIONS,
    outcome_row,
    termination_reasons,
)
from cotransport_env.jit import entry_point, kernel, serial_and_parallel
from cotransport_env.physics.dynamics import STATE_DIM
from cotransport_env.sim.simulator import PARALLEL_MIN_ENVS, advance_env, observe_env, tracking_env

if TYPE_CHECKING:
    from cotransport_env.envs.task import TransportTask

CHUNK_ENVS = 8
"""Environments per task of the parallel loop (scratch arrays are allocated per chunk)."""


class StepOutputs(NamedTuple):
    """What :func:`task_step` writes, per step (fresh arrays, so results stay valid).

    Attributes:
        thrust: (B, N, 4) applied commands, N; f_ctrl: (B, N, 4) the controller's thrusts, N
            (residual mode; given when the controller is not run in the kernel).
        feasible: (B, N) bool allocation flags (residual mode).
        e_p, e_R: (B, 3) true errors; flags: (B, 5) terminations (``TERMINATIONS`` order).
        terms: (5, B) reward terms (``REWARD_TERMS`` order); reward: (B,).
        done: (2, B) bool, terminated and truncated.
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


class EnvScratch(NamedTuple):
    """Work arrays of :func:`task_env` (one set per thread), all whole arrays."""

    ctrl: ControllerScratch
    obs64: np.ndarray  # (N, OBS_DIM)
    cmd: np.ndarray  # (N, 4)
    work: np.ndarray  # (5, STATE_DIM)
    W: np.ndarray  # (4,)
    fext: np.ndarray  # (3,)
    meas: np.ndarray  # (STATE_DIM,)
    no_wrench: np.ndarray  # (0, 4): the controller's wrench is not kept
    e_p: np.ndarray  # (3,)
    e_R: np.ndarray  # (3,)
    F: np.ndarray  # (3,)
    R_des: np.ndarray  # (3, 3)
    A: np.ndarray  # (3, 3)


@kernel(inline=True)
def env_scratch(N):
    """A fresh :class:`EnvScratch` for N robots."""
    v3, m3 = lambda: np.empty(3), lambda: np.empty((3, 3))  # noqa: E731
    return EnvScratch(new_scratch(), np.empty((N, OBS_DIM)), np.empty((N, 4)),
                      np.empty((5, STATE_DIM)), np.empty(4), v3(), np.empty(STATE_DIM),
                      np.empty((0, 4)), v3(), v3(), v3(), m3(), m3())


@kernel
def task_env(data, sp, tp, cp, run_controller, actions, noise, xi, obs, out, b, s):
    """The task step of environment ``b`` (see :data:`task_step`); ``s`` is its
    :class:`EnvScratch`."""
    N = actions.shape[1]
    # Fields bound once: each read of a record field inside a loop is a reference-count pair.
    cmd, obs64 = s.cmd, s.obs64
    f_ctrl, thrust_out = out.f_ctrl, out.thrust
    if tp.residual and run_controller:  # the robots of one environment share its reference
        controller_block(obs[b], cp, s.ctrl, True, f_ctrl[b], out.feasible[b], s.no_wrench)
    residual, f_max, scale = tp.residual, tp.f_max, tp.residual_scale
    for n in range(N):
        for k in range(4):
            a = actions[b, n, k]
            if residual:
                thrust = residual_thrust(a, f_ctrl[b, n, k], f_max, scale)
            else:
                thrust = thrust_of_action(a, f_max)
            thrust_out[b, n, k] = thrust
            cmd[n, k] = thrust
    e_p, e_R = s.e_p, s.e_R
    advance_env(data, sp, b, cmd, xi[b], s.work, s.W, s.fext)
    tracking_env(data, sp, b, e_p, e_R, s.F, s.R_des, s.A)
    for k in range(3):
        out.e_p[b, k], out.e_R[b, k] = e_p[k], e_R[k]
    observe_env(data, sp, b, noise[b], obs64, s.meas)
    for n in range(N):
        for k in range(OBS_DIM):
            v = np.float32(obs64[n, k])  # as astype(np.float32), then nan_to_num
            obs[b, n, k] = v if math.isfinite(v) else np.float32(0.0)
    flags = out.flags
    out.reward[b] = outcome_row(data.x, b, e_p, e_R, cmd, tp, flags, out.terms)
    term = flags[b, 0] or flags[b, 1] or flags[b, 2] or flags[b, 3] or flags[b, 4]
    out.done[0, b] = term
    out.done[1, b] = data.steps[b] >= tp.max_steps and not term


def _task_step(data, sp, tp, cp, run_controller, actions, noise, xi, obs, out):
    B, N = actions.shape[0], actions.shape[1]
    for chunk in numba.prange((B + CHUNK_ENVS - 1) // CHUNK_ENVS):
        s = env_scratch(N)
        for b in range(chunk * CHUNK_ENVS, min(B, (chunk + 1) * CHUNK_ENVS)):
            task_env(data, sp, tp, cp, run_controller, actions, noise, xi, obs, out, b, s)


task_step, task_step_parallel = serial_and_parallel(_task_step)
"""One task step of every environment (serial); arguments: the simulator's ``SimData`` and
``SimParams``, ``TaskParams``, ``ControllerParams``, ``run_controller`` (evaluate the
controller on ``obs``, else ``out.f_ctrl`` is given), actions (B, N, 4) float64, sensor noise
(B, N, 12) or (B, N, 0), gust normals (B, 3), ``obs`` (B, N, OBS_DIM) float32 (read by the
controller, then overwritten with the new observations) and :class:`StepOutputs`; the parallel
variant runs chunks of ``CHUNK_ENVS`` environments on all Numba threads."""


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



class StepRunner:
    """The step of one :class:`~cotransport_env.envs.task.TransportTask`: checks the actions,
    draws the noise, calls :data:`task_step` and packs a :class:`StepResult`."""

    def __init__(self, task: TransportTask):
        self.task = task
        B, N = task.num_envs, task.num_robots
        self.shape = (B, N, 4)
        ctrl = task.controller
        self.run_controller = ctrl is not None and ctrl.method == "analytic"
        self.ctrl_params = (ctrl if ctrl is not None else _default_controller(task)).params
        self.kernel = task_step if B < PARALLEL_MIN_ENVS else task_step_parallel
        self.call = None  # the compiled entry point, once the argument types are known
        self.no_reason = np.full(B, "", dtype=object)
        self.actions = np.zeros(self.shape)
        self.f_ctrl = np.zeros(self.shape)  # not returned
        self.flags = np.zeros((B, len(TERMINATIONS)), bool)
        self.steps_bound = 0  # >= every copy's step count (resets only lower them)

    def _outputs(self) -> StepOutputs:
        B, N = self.shape[0], self.shape[1]
        return StepOutputs(np.empty(self.shape), self.f_ctrl, np.ones((B, N), bool),
                           np.empty((B, 3)), np.empty((B, 3)), self.flags,
                           np.empty((len(REWARD_TERMS), B)), np.empty(B),
                           np.empty((2, B), bool))

    def step(self, actions: np.ndarray) -> StepResult:
        """:meth:`TransportTask.step` (see there)."""
        task = self.task
        sim, residual = task.sim, task.controller is not None
        a = np.asarray(actions)
        if a.shape != self.shape:
            raise ValueError(f"actions must have shape {self.shape} (environments, robots, "
                             f"rotors), got {a.shape}")
        self.steps_bound += 1
        if self.steps_bound + 1 > len(sim.params.reference):
            self.steps_bound = int(sim.data.steps.max()) + 1
            sim.ensure_reference(self.steps_bound + 1)
        np.copyto(self.actions, a, casting="unsafe")
        out = self._outputs()
        if residual and not self.run_controller:
            f_ctrl, fallback = task.controller.thrusts_and_fallback(task.obs)
            out.f_ctrl[:], out.feasible[:] = f_ctrl, ~fallback
        xi = sim.gust_noise(task.rngs)
        noise = sim.sensor_noise(task.rngs)
        args = (sim.data, sim.params, task.params, self.ctrl_params, self.run_controller,
                self.actions, noise, xi, task.obs, out)
        if self.call is None:
            self.call = entry_point(self.kernel, *args)
        self.call(*args)
        terminated, truncated = out.done[0], out.done[1]
        reason = termination_reasons(out.flags) if terminated.any() else self.no_reason.copy()
        return StepResult(task.obs.copy(), out.reward, dict(zip(REWARD_TERMS, out.terms,
                                                                strict=True)),
                          terminated, truncated, reason, out.thrust,
                          out.feasible if residual else None,
                          ~out.feasible if residual else None, out.e_p, out.e_R)


def _default_controller(task: TransportTask) -> DistributedWrenchController:
    """The scenario's controller (its parameters are passed, unused, in thrust mode)."""
    return DistributedWrenchController.from_config(task.cfg)
