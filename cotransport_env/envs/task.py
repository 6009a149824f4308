"""The transport task over a batch of ``B`` environments: actions, reward, terminations.

Plain NumPy over the simulator core (no gymnasium or pettingzoo): the PettingZoo environment
(``B = 1``), the centralised Gymnasium environment and the SB3 vector view (``B = M``) all step
a :class:`TransportTask`, so an environment copy evolves identically alone or in a batch (one
generator per copy drives its episode draws, sensor noise and gusts, in the order of
``rollout.fly``).

Reward (shared by the team, per environment and step; weights in ``cfg.env``)::

    r = alive + position + attitude + effort + termination
      = alive_bonus * (1 - done) - position_weight * |e_p| - attitude_weight * |e_R|
        - effort_weight * mean_{i,k} ((f_ik - f_hover) / f_max)^2 - termination_penalty * done

with ``e_p`` the true position error (m), ``e_R`` the attitude error of eq. (9) against the SE(3)
desired attitude of the true state, ``f_ik`` the applied thrust commands, ``f_hover = m g / 4N``
and ``done`` the termination flag of this step.  Non-finite errors count as 0 in the terms (the
step is terminated and penalised instead).

Terminations (any ends every agent of the environment at once):

| name      | condition                                                   |
|-----------|-------------------------------------------------------------|
| nonfinite | a component of the true state is NaN or infinite            |
| ground    | payload ``z >= env.ground_z`` (z down: at or below ground)  |
| tilt      | angle between body and inertial z axes ``> env.tilt_limit`` |
| tube      | ``|e_p| > env.tube_radius``                                 |

Truncation: ``steps >= sim.max_steps`` without termination.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cotransport_env import kernels
from cotransport_env.config import Config
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.policy import action_to_thrust as linear_thrust
from cotransport_env.control.policy import thrust_to_action
from cotransport_env.sim.reference import Trajectory
from cotransport_env.sim.simulator import TransportSim, hover_thrust

if kernels.AVAILABLE:
    from cotransport_env.kernels import fused
    from cotransport_env.kernels.task import task_kernel

TERMINATIONS = ("nonfinite", "ground", "tilt", "tube")
Flags = np.ndarray | None
REWARD_TERMS = ("alive", "position", "attitude", "effort", "termination")


def termination_flags(cfg: Config, state_vector: np.ndarray, e_p: np.ndarray) -> dict:
    """Termination conditions of the table above, each a bool array (B,).

    Args:
        cfg: scenario (its ``env`` section).
        state_vector: (B, 18) true states (``RigidState.to_vector``).
        e_p: (B, 3) true position errors, m.
    """
    e = cfg.env
    with np.errstate(invalid="ignore"):
        return {
            "nonfinite": ~np.all(np.isfinite(state_vector), axis=-1),
            "ground": state_vector[:, 2] >= e.ground_z,
            "tilt": state_vector[:, 14] < np.cos(e.tilt_limit),  # R_zz = cos(tilt)
            "tube": np.linalg.norm(e_p, axis=-1) > e.tube_radius,
        }


def termination_reasons(flags: np.ndarray) -> np.ndarray:
    """(B,) object array: the first name of ``TERMINATIONS`` whose flag is set, else "".

    Args:
        flags: (B, len(TERMINATIONS)) bool, columns in ``TERMINATIONS`` order.
    """
    reason = np.full(len(flags), "", dtype=object)
    for k in reversed(range(len(TERMINATIONS))):
        reason[flags[:, k]] = TERMINATIONS[k]
    return reason


def reward_terms(cfg: Config, e_p: np.ndarray, e_R: np.ndarray, thrust: np.ndarray,
                 terminated: np.ndarray) -> dict:
    """The reward terms of the module formula, each (B,) float64; they sum to the reward.

    Args:
        cfg: scenario (``env`` weights, nominal mass, ``f_max``).
        e_p, e_R: (B, 3) position (m) and attitude errors.
        thrust: (B, N, 4) applied thrust commands, N.
        terminated: (B,) bool.
    """
    e, q = cfg.env, cfg.quadrotor
    f_hover = hover_thrust(cfg)
    done = terminated.astype(float)
    pos = np.nan_to_num(np.linalg.norm(e_p, axis=-1), nan=0.0, posinf=0.0)
    att = np.nan_to_num(np.linalg.norm(e_R, axis=-1), nan=0.0, posinf=0.0)
    effort = np.mean(((thrust - f_hover) / q.f_max) ** 2, axis=(1, 2))
    return {
        "alive": e.alive_bonus * (1.0 - done),
        "position": -e.position_weight * pos,
        "attitude": -e.attitude_weight * att,
        "effort": -e.effort_weight * effort,
        "termination": -e.termination_penalty * done,
    }


def action_to_thrust(actions: np.ndarray, f_max: float) -> np.ndarray:
    """Thrust mode: actions (..., 4), clipped to [-1, 1], -> thrusts in [0, f_max] N."""
    return np.clip(linear_thrust(np.clip(actions, -1.0, 1.0), f_max), 0.0, f_max)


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


class TransportTask:
    """``B`` copies of the task, one generator each (see the module docstring).

    Args:
        cfg: validated scenario config.
        num_envs: B.
        trajectory: follow this trajectory object instead of ``cfg.reference``.
        backend: the simulator backend (see ``engine.TransportSim``).
    """

    def __init__(self, cfg: Config, num_envs: int = 1, trajectory: Trajectory | None = None,
                 backend: str = "auto"):
        self.cfg = cfg
        self.sim = TransportSim(cfg, num_envs, trajectory, backend)
        self.num_envs, self.num_robots = self.sim.num_envs, self.sim.num_robots
        self.rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(num_envs)]
        self.obs = np.zeros((num_envs, self.num_robots, 0), np.float32)
        self.controller = None
        if cfg.env.action_mode == "residual":
            self.controller = DistributedWrenchController.from_config(cfg)
        self._compiled = _CompiledStep(self) if _CompiledStep.applies(self) else None

    def reset(self, rngs: list[np.random.Generator], env_ids: np.ndarray | None = None,
              state: np.ndarray | None = None) -> np.ndarray:
        """Start episodes in ``env_ids`` (all by default) with these generators (kept for the
        episode); returns the float32 observations (len(env_ids), N, OBS_DIM) of those."""
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids)
        for k, rng in zip(ids, rngs, strict=True):
            self.rngs[k] = rng
        self.sim.reset(list(rngs), ids, state)
        obs = self._observe(self.rngs, None if len(ids) == self.num_envs else ids)
        if self.obs.shape[-1] != obs.shape[-1]:
            self.obs = np.zeros((self.num_envs,) + obs.shape[1:], np.float32)
        self.obs[ids] = obs
        return obs.copy()

    def _observe(self, rngs: list[np.random.Generator], ids: np.ndarray | None = None
                 ) -> np.ndarray:
        """float32 observations of ``ids`` (all by default); only those draw sensor noise."""
        obs = self.sim.observe(rngs, ids).astype(np.float32)
        if not np.all(np.isfinite(obs)):
            obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
        return obs

    def thrusts(self, actions: np.ndarray) -> tuple[np.ndarray, Flags, Flags]:
        """Thrust commands (B, N, 4) and the controller's (feasible, fallback) flags (B, N)
        (None in thrust mode) for actions (B, N, 4) (finite, any real dtype)."""
        f_max = self.cfg.quadrotor.f_max
        a = np.asarray(actions, float)
        if self.controller is None:
            return action_to_thrust(a, f_max), None, None
        ctrl = self.controller
        if hasattr(ctrl, "thrusts_and_fallback"):  # the path of ctrl.act(), compiled if possible
            f_ctrl, fallback = ctrl.thrusts_and_fallback(self.obs)
            feasible = ~fallback
        else:
            out = ctrl.compute(self.obs)
            alloc = out.allocation
            f_ctrl, feasible, fallback = out.thrusts, alloc.feasible, alloc.fallback
        # Through the same action mapping as thrust mode, so that a zero residual gives exactly
        # the thrusts of thrust mode driven by ``controller.act``.
        base = action_to_thrust(thrust_to_action(f_ctrl, f_max), f_max)
        res = self.cfg.env.residual_scale * np.clip(a, -1.0, 1.0)
        thrust = np.clip(base + res, 0.0, f_max)
        return thrust, feasible, fallback

    def _outcome(self, e_p: np.ndarray, e_R: np.ndarray, thrust: np.ndarray) -> tuple:
        """Terminations, their reasons, reward terms and reward of the step just taken."""
        cfg, B = self.cfg, self.num_envs
        if self.sim.backend == "numba":
            e = cfg.env
            flags, terms, reward = np.empty((B, 4), bool), np.empty((B, 5)), np.empty(B)
            weights = np.array([e.alive_bonus, e.position_weight, e.attitude_weight,
                                e.effort_weight, e.termination_penalty])
            task_kernel(self.sim.x, e_p, e_R, np.ascontiguousarray(thrust), hover_thrust(cfg),
                        cfg.quadrotor.f_max, weights, e.ground_z, np.cos(e.tilt_limit),
                        e.tube_radius, flags, terms, reward)
            flag = dict(zip(TERMINATIONS, flags.T, strict=True))
            term = dict(zip(REWARD_TERMS, terms.T, strict=True))
            terminated = flags.any(axis=1)
        else:
            flag = termination_flags(cfg, self.sim.state.to_vector(), e_p)
            terminated = np.logical_or.reduce([flag[k] for k in TERMINATIONS])
            term = reward_terms(cfg, e_p, e_R, thrust, terminated)
            reward = np.sum([term[k] for k in REWARD_TERMS], axis=0)
        reason = termination_reasons(np.stack([flag[k] for k in TERMINATIONS], -1)) \
            if terminated.any() else np.full(B, "", dtype=object)
        return terminated, reason, term, reward

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every copy one control period with actions (B, N, 4).

        With the numba backend one compiled call (``kernels.fused``) does the whole step;
        :meth:`step_reference` is the same step in separate calls (the NumPy backend, other
        controllers, and the rare cases the compiled step hands back)."""
        if self._compiled is not None and self.controller is self._compiled.controller:
            res = self._compiled.step(actions)
            if res is not None:
                return res
        return self.step_reference(actions)

    def step_reference(self, actions: np.ndarray) -> StepResult:
        """:meth:`step` through ``thrusts``, ``sim.step``, ``sim.observe`` and the outcome."""
        thrust, feasible, fallback = self.thrusts(actions)
        self.sim.step(thrust, self.rngs)
        with np.errstate(invalid="ignore", over="ignore"):
            e_p, e_R = self.sim.tracking_errors()
        self.obs = self._observe(self.rngs)
        terminated, reason, terms, reward = self._outcome(e_p, e_R, thrust)
        truncated = (self.sim.steps >= self.cfg.sim.max_steps) & ~terminated
        return StepResult(self.obs.copy(), reward, terms, terminated, truncated, reason, thrust,
                          feasible, fallback, e_p, e_R)


class _CompiledStep:
    """Constants and buffers of ``kernels.fused.task_step_kernel`` for one task (numba
    backend, thrust mode or the analytic distributed controller); see :meth:`step`."""

    @staticmethod
    def applies(task: TransportTask) -> bool:
        """Whether the compiled step reproduces ``task.step_reference`` for this task."""
        ctrl = task.controller
        return task.sim.backend == "numba" and (ctrl is None or (
            type(ctrl) is DistributedWrenchController and ctrl.method == "analytic"))

    def __init__(self, task: TransportTask):
        from cotransport_env.control.allocation import mixing_inverse

        self.task, self.controller = task, task.controller
        cfg, sim = task.cfg, task.sim
        B, N = sim.num_envs, sim.num_robots
        e, q, dist, dt = cfg.env, cfg.quadrotor, cfg.disturbances, cfg.sim.control_dt
        p = np.zeros(fused.NUM_PARAMS)
        p[fused.P_KP], p[fused.P_KV] = sim.gains.kp, sim.gains.kv
        p[fused.P_KR], p[fused.P_KW] = sim.gains.kR, sim.gains.kw
        p[fused.P_G], p[fused.P_FMAX] = cfg.payload.gravity, q.f_max
        p[fused.P_RESIDUAL_SCALE] = e.residual_scale
        p[fused.P_MASS], p[fused.P_N] = float(sim.nominal_mass), float(N)
        p[fused.P_LAG], p[fused.P_DT] = q.motor_time_constant, dt
        self.gusts = dist.gust_std > 0
        if self.gusts:  # the arithmetic of TransportSim.step
            a = np.exp(-dt / dist.gust_time_constant)
            p[fused.P_GUST_A], p[fused.P_GUST_C] = a, dist.gust_std * np.sqrt(1 - a * a)
        p[fused.P_FHOVER] = hover_thrust(cfg)
        p[fused.P_GROUND_Z], p[fused.P_COS_TILT] = e.ground_z, np.cos(e.tilt_limit)
        p[fused.P_TUBE] = e.tube_radius
        p[fused.P_WEIGHTS:fused.P_WEIGHTS + 5] = (e.alive_bonus, e.position_weight,
                                                  e.attitude_weight, e.effort_weight,
                                                  e.termination_penalty)
        ctrl = self.controller
        if ctrl is not None:
            p[fused.P_MINV:fused.P_MINV + 16] = mixing_inverse(
                ctrl.rotor_layout, ctrl.moment_arm, ctrl.yaw_coefficient).ravel()
        p[fused.P_WIND:fused.P_WIND + 3] = dist.wind_force
        p[fused.P_INERTIA6:fused.P_INERTIA6 + 6] = sim._inertia6
        p[fused.P_NOISE_STD:fused.P_NOISE_STD + 4] = sim._noise_std
        self.p = p
        nz = cfg.noise
        self.noisy = bool(nz.position or nz.velocity or nz.euler or nz.body_rate)
        t = sim._table
        self.table = np.ascontiguousarray(
            np.concatenate([t.position, t.velocity, t.acc, t.jerk, t.snap, t.heading], -1))
        self.shape = (B, N, 4)
        self.work = np.zeros(fused.work_size(B, N))
        self.rows, self.f_ctrl, self.wrench = fused.work_views(self.work, B, N)[:3]
        self.no_xi = np.zeros((0, 3))
        self.no_reason = np.full(B, "", dtype=object)
        self.flags = np.zeros((B, len(TERMINATIONS)), bool)

    def step(self, actions: np.ndarray) -> StepResult | None:
        """``task.step_reference(actions)``, bit for bit, or None (nothing changed) when the
        actions are not (B, N, 4) or the step would leave the tabulated reference."""
        task = self.task
        sim, ep, obs = task.sim, task.sim.episode, task.obs
        a = actions
        if not (type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous):
            a = np.ascontiguousarray(actions, dtype=float)
        if a.shape != self.shape or ep is None or obs.shape[-1] != 44:
            return None
        B, N = self.shape[0], self.shape[1]
        xi = sim._gust_noise.next(task.rngs) if self.gusts else self.no_xi
        noise = sim._sensor_noise.next(task.rngs) if self.noisy else sim._no_noise
        residual = self.controller is not None
        thrust, feasible = np.empty(self.shape), np.empty((B, N), bool)
        e_p, e_R, reward = np.empty((B, 3)), np.empty((B, 3)), np.empty(B)
        terms, done = np.empty((len(REWARD_TERMS), B)), np.empty((2, B), bool)
        flags = self.flags  # only read here, for the reasons
        args = (self.p, task.cfg.sim.physics_substeps, task.cfg.sim.max_steps, self.work, obs,
                feasible, a, thrust, sim.x, sim.thrust, ep.body.mixing, ep.body.mass,
                ep.body.inertia, sim._inertia_inv, ep.gust, xi, sim.steps, sim.time, self.table,
                ep.d, ep.alpha, noise, e_p, e_R, flags, terms, reward, done)
        code = fused.task_step_kernel(True, residual, *args)
        if code == fused.NEEDS_FALLBACK:
            self.controller.repair(self.rows, self.f_ctrl, self.wrench, ~feasible.ravel())
            code = fused.task_step_kernel(False, residual, *args)
        if code == fused.TABLE_EXHAUSTED:
            if self.gusts:
                sim._gust_noise.unread()
            if self.noisy:
                sim._sensor_noise.unread()
            return None
        reason = termination_reasons(flags) if code == fused.DONE_TERMINATED else \
            self.no_reason.copy()
        return StepResult(obs.copy(), reward, dict(zip(REWARD_TERMS, terms, strict=True)),
                          done[0], done[1], reason, thrust, feasible if residual else None,
                          ~feasible if residual else None, e_p, e_R)
