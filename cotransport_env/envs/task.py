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

| name      | condition                                                        |
|-----------|------------------------------------------------------------------|
| nonfinite | a component of the true state is NaN or infinite, or R has left  |
|           | SO(3) by more than ``outcome.SO3_DEFECT`` (a diverged step)      |
| ground    | payload ``z >= env.ground_z`` (z down: at or below ground)       |
| tilt      | angle between body and inertial z axes ``> env.tilt_limit``      |
| tube      | ``|e_p| > env.tube_radius``                                      |
| collision | the assembly's disc touches a box of ``cfg.obstacles``           |

The disc (``obstacles.assembly_disc``) bounds the whole assembly: radius = largest attachment
radius + perturbation + centre-of-mass offset + rotor arm + ``payload.disc_margin``, thickness
``payload.disc_thickness``; tilted with the body (a conservative bound, ``obstacles``).  The
robots do not observe the obstacles: avoiding them is the reference's job (``planning.plan``).

Truncation: ``steps >= sim.max_steps`` without termination.

One step is one compiled call, :func:`cotransport_env.envs.step.task_step`: the controller
(residual mode), the action mapping (``control.actions``), the simulator's own step, sensing and
tracking error (``sim.simulator``), and :func:`outcome_row` (this table and the formula above).
"""

from __future__ import annotations

import numpy as np

from cotransport_env.config import Config
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.envs.outcome import (
    REWARD_TERMS,
    TERMINATIONS,
    TaskParams,
    outcome,
    termination_flags,
)
from cotransport_env.envs.step import StepResult, StepRunner
from cotransport_env.sim.reference import Trajectory
from cotransport_env.sim.simulator import TransportSim

__all__ = ["REWARD_TERMS", "TERMINATIONS", "StepResult", "TransportTask", "outcome",
           "termination_flags"]


class TransportTask:
    """``B`` copies of the task, one generator each (see the module docstring).

    Args:
        cfg: validated scenario config.
        num_envs: B.
        trajectory: follow this trajectory object instead of ``cfg.reference``.
    """

    def __init__(self, cfg: Config, num_envs: int = 1, trajectory: Trajectory | None = None):
        self.cfg = cfg
        self.sim = TransportSim(cfg, num_envs, trajectory)
        self.num_envs, self.num_robots = self.sim.num_envs, self.sim.num_robots
        self.rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(num_envs)]
        self.obs = np.zeros((num_envs, self.num_robots, 0), np.float32)
        self.controller = None
        if cfg.env.action_mode == "residual":
            self.controller = DistributedWrenchController.from_config(cfg)
        self.params = TaskParams.from_config(cfg)
        self._runner = StepRunner(self)

    def reset(self, rngs: list[np.random.Generator], env_ids: np.ndarray | None = None,
              state: np.ndarray | None = None) -> np.ndarray:
        """Start episodes in ``env_ids`` (all by default) with these generators (kept for the
        episode); returns the float32 observations (len(env_ids), N, OBS_DIM) of those."""
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids)
        rngs = list(rngs)
        self.sim.reset(rngs, ids, state)
        for k, rng in zip(ids, rngs, strict=True):
            self.rngs[k] = rng
        obs = self.sim.observe(self.rngs, None if len(ids) == self.num_envs else ids)
        obs = np.nan_to_num(obs.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        if self.obs.shape[-1] != obs.shape[-1]:
            self.obs = np.zeros((self.num_envs,) + obs.shape[1:], np.float32)
        self.obs[ids] = obs
        return obs.copy()

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every copy one control period with actions (B, N, 4) (finite, any real
        dtype), in one compiled call."""
        return self._runner.step(actions)
