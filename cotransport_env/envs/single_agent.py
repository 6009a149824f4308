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
| info        | ``position_error``, ``attitude_error``, ``termination``, ``reward_terms`` and |
|             | ``thrust`` (N, 4), ``feasible``/``fallback`` (N,) or None (thrust mode)      |
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cotransport_env.config import Config
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.envs.parallel import CoTransportParallelEnv


class CoTransportEnv(gym.Env):
    """The whole fleet as one agent (see the module docstring); arguments as ``parallel_env``."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(self, config: str | Path | Config | None = "paper_8quad",
                 render_mode: str | None = None, **overrides: Any):
        self.par = CoTransportParallelEnv(config, render_mode, **overrides)
        self.config = self.par.config
        self.render_mode = render_mode
        self.agents = list(self.par.possible_agents)
        n = len(self.agents)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM * n,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4 * n,), np.float32)

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode (seed and options as the parallel env's ``reset``)."""
        super().reset(seed=seed)
        obs, infos = self.par.reset(seed=seed, options=options)
        return self._concat(obs), dict(infos[self.agents[0]])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One control period; ``action`` (4 N,) in [-1, 1]."""
        a = np.asarray(action)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action has shape {a.shape}; expected {self.action_space.shape} "
                             "(4 rotor entries per robot, in [-1, 1])")
        obs, rew, term, trunc, infos = self.par.step(
            {ag: a[4 * i: 4 * i + 4] for i, ag in enumerate(self.agents)})
        first = infos[self.agents[0]]
        info = {k: first[k] for k in ("position_error", "attitude_error", "termination",
                                      "reward_terms")}
        info["thrust"] = np.stack([infos[ag]["thrust"] for ag in self.agents])
        for key in ("feasible", "fallback"):
            info[key] = None if first[key] is None else np.array([infos[ag][key]
                                                                   for ag in self.agents])
        ag = self.agents[0]
        return self._concat(obs), rew[ag], term[ag], trunc[ag], info

    def _concat(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs[a] for a in self.agents]).astype(np.float32, copy=False)

    def state(self) -> np.ndarray:
        """The true payload state (18,) float64 (see ``cotransport_env.env``)."""
        return self.par.state()

    def render(self) -> np.ndarray | None:
        """As the parallel env's ``render``."""
        return self.par.render()

    def close(self) -> None:
        """Close the rendering window, if any."""
        self.par.close()
