"""A centralised single-agent Gymnasium view: one agent commands every rotor of the fleet.

Registered as ``cotransport_env/CoTransport-v0``
(``gymnasium.make("cotransport_env/CoTransport-v0", config="paper_robust", num_quadrotors=4)``).
It wraps the PettingZoo environment of ``cotransport_env.env`` (same dynamics, reward,
terminations, seeding and reset options) and concatenates in agent order:

| item        | space / value                                                                |
|-------------|------------------------------------------------------------------------------|
| observation | ``Box(-inf, inf, (44 N,), float32)``: robot i's observation at ``44 i : 44 (i+1)`` |
| action      | ``Box(-1, 1, (4 N,), float32)``: robot i's action at ``4 i : 4 (i+1)``          |
| reward      | the team reward (Python float)                                               |
| info        | the keys of the parallel env's infos (``parallel.INFO_KEYS``), the same at   |
|             | reset and every step: the team's scalars once, and per robot ``thrust``      |
|             | (N, 4) float64, ``feasible``/``fallback`` (N,) bool (False in thrust mode),  |
|             | ``nonfinite_replaced`` (N,) int                                              |

``gymnasium.make`` sets ``spec.max_episode_steps`` to the scenario's ``sim.max_steps`` (the env
truncates there itself), and ``metadata["render_fps"]`` is ``1 / sim.control_dt``, so that
``RecordVideo`` plays one frame per step in simulated time.  Gymnasium >= 1.0 reads no plugin
entry points: ``gymnasium.make("cotransport_env:cotransport_env/CoTransport-v0")`` imports the
package itself; the bare id needs ``import cotransport_env`` first.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cotransport_env.config import Config
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.envs.checks import check_seed, real_array
from cotransport_env.envs.parallel import CoTransportParallelEnv, frames_per_second


class CoTransportEnv(gym.Env):
    """The whole fleet as one agent (see the module docstring); arguments as ``parallel_env``."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}  # per instance

    PER_ROBOT = ("thrust", "feasible", "fallback", "nonfinite_replaced")

    def __init__(self, config: str | Path | Config | None = "paper_8quad",
                 render_mode: str | None = None, **overrides: Any):
        self._spec = None
        self.par = CoTransportParallelEnv(config, render_mode, **overrides)
        self.config = self.par.config
        self.render_mode = render_mode
        self.max_steps = self.par.max_steps
        self.metadata = dict(type(self).metadata, render_fps=frames_per_second(self.config))
        self.agents = list(self.par.possible_agents)
        n = len(self.agents)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM * n,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4 * n,), np.float32)

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode (seed and options as the parallel env's ``reset``)."""
        super().reset(seed=check_seed(seed))
        obs, infos = self.par.reset(seed=seed, options=options)
        return self._concat(obs), self._merge(infos)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One control period; ``action`` (4 N,) in [-1, 1]."""
        a = real_array("action (4 rotor entries per robot)", action, self.action_space.shape)
        obs, rew, term, trunc, infos = self.par.step(
            {ag: a[4 * i: 4 * i + 4] for i, ag in enumerate(self.agents)})
        ag = self.agents[0]
        return self._concat(obs), rew[ag], term[ag], trunc[ag], self._merge(infos)

    def _merge(self, infos: dict[str, dict]) -> dict:
        """The team's scalars of robot 0 and the per-robot entries stacked in agent order."""
        info = dict(infos[self.agents[0]])
        for key in self.PER_ROBOT:
            info[key] = np.array([infos[ag][key] for ag in self.agents])
        return info

    @property
    def spec(self) -> gym.envs.registration.EnvSpec | None:
        """The ``EnvSpec`` of ``gymnasium.make``, with ``max_episode_steps = max_steps``."""
        return self._spec

    @spec.setter
    def spec(self, value: gym.envs.registration.EnvSpec | None) -> None:
        # gymnasium.make stores a spec without max_episode_steps; the limit is the config's.
        self._spec = None if value is None else replace(value,
                                                        max_episode_steps=self.max_steps)

    def _concat(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs[a] for a in self.agents]).astype(np.float32, copy=False)

    def state(self) -> np.ndarray:
        """The true payload state (18,) float32 (see ``cotransport_env.envs.parallel``)."""
        return self.par.state()

    def render(self) -> np.ndarray | None:
        """As the parallel env's ``render``."""
        return self.par.render(self.render_mode)

    def close(self) -> None:
        """Close the rendering window, if any."""
        self.par.close()
