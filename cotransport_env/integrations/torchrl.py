"""A native batched TorchRL environment: ``B`` copies of the task in one ``EnvBase``.

``CoTransportTorchEnv(num_envs=B, config=..., **overrides)`` steps one batched
:class:`~cotransport_env.envs.task.TransportTask` (``B`` environments, one compiled call per
step) and copies its arrays into tensors whole (``torch.from_numpy``, no Python loop over
environments or robots).  ``batch_size = [B]``; all N robots form one agent group (``group``,
default ``"agents"``) with a leading agent axis, as TorchRL's ``VmasEnv`` lays out its groups:

| key                              | shape         | dtype   | meaning                         |
|----------------------------------|---------------|---------|---------------------------------|
| ``(group, "observation")``       | (B, N, 44)    | float32 | each robot's own observation    |
|                                  |               |         | (``control.observation``)       |
| ``(group, "action")``            | (B, N, 4)     | float32 | in [-1, 1] (``env.action_mode``)|
| ``(group, "reward")``            | (B, N, 1)     | float32 | the copy's team reward, per     |
|                                  |               |         | robot (``envs.task``)           |
| ``(group, "info", key)``         | (B, N[, 4])   | float32,| ``parallel.INFO_KEYS``, the     |
|                                  |               | bool or | same keys, values and dtypes as |
|                                  |               | int64   | the parallel env's infos        |
| ``"state"``                      | (B, 18)       | float32 | the true payload state          |
|                                  |               |         | (``parallel_env().state()``)    |
| ``"done"``, ``"terminated"``,    | (B, 1)        | bool    | per copy: all its robots end    |
| ``"truncated"``                  |               |         | together                        |

Resets: TorchRL resets the copies whose ``done`` is set (``step_and_maybe_reset``, collectors,
``rollout``) by passing ``"_reset"`` (B, 1); only those copies start new episodes, each with its
own generator (continued, as a seedless ``reset()`` of the parallel env).  ``set_seed(s)`` gives
copy ``m`` the generator ``numpy.random.default_rng(s + m)`` from its next reset on, so that copy
``m`` flies exactly as ``parallel_env(...).reset(seed=s + m)`` with the same actions.

Actions may be any real dtype.  Non-finite entries raise ValueError naming the copy and the
robot, or are replaced by 0 and counted in ``nonfinite_replaced`` when
``env.nonfinite_action`` is ``"replace"``.
"""

from __future__ import annotations

import numbers
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from cotransport_env.config import Config
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.envs.checks import build_config, check_layout, check_seed
from cotransport_env.envs.parallel import (
    REWARD_KEYS,
    TERMINATION_KEYS,
    notify_first_compile,
)
from cotransport_env.envs.task import TERMINATIONS, StepResult, TransportTask
from cotransport_env.physics.dynamics import STATE_DIM

__all__ = ["CoTransportTorchEnv", "make_torchrl_env"]

FLOAT_INFO = ("position_error", "attitude_error", *REWARD_KEYS)
BOOL_INFO = ("feasible", "fallback", *TERMINATION_KEYS)


class CoTransportTorchEnv(EnvBase):
    """``num_envs`` copies of the task as one TorchRL env (see the module docstring).

    Args:
        num_envs: B, the batch size.
        config: a name in ``configs/``, a YAML path or a ``Config``.
        seed: if given, ``set_seed(seed)`` (copy ``m`` starts from ``seed + m``).
        device: where the tensors live (the simulation runs on the CPU).
        group: the name of the agent group.
        **overrides: config overrides, as for ``parallel_env``.
    """

    def __init__(self, num_envs: int = 1, config: str | Path | Config | None = "paper_8quad",
                 *, seed: int | None = None, device: str | torch.device = "cpu",
                 group: str = "agents", **overrides: Any):
        if (isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral)
                or num_envs < 1):
            raise ValueError(f"num_envs = {num_envs!r} ({type(num_envs).__name__}); allowed: "
                             "an integer >= 1")
        if not isinstance(group, str) or not group or group in ("state", "done", "terminated",
                                                                 "truncated", "_reset"):
            raise ValueError(f"group = {group!r}; allowed: a non-empty name other than state, "
                             "done, terminated, truncated and _reset")
        self.config, trajectory = build_config(config, **overrides)
        check_layout(self.config)
        notify_first_compile()
        self.task = TransportTask(self.config, int(num_envs), trajectory)
        super().__init__(batch_size=torch.Size([self.task.num_envs]), device=device)
        self.group = group
        self.num_agents = self.task.num_robots
        self.agent_names = [f"quad_{i}" for i in range(self.num_agents)]
        self.max_steps = self.config.sim.max_steps
        self._residual = self.task.controller is not None
        self._pending: list[np.random.Generator | None] = [None] * self.task.num_envs
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, N, g = self.task.num_envs, self.num_agents, self.group
        info = {k: Unbounded((B, N), dtype=torch.float32) for k in FLOAT_INFO}
        info |= {k: Categorical(2, (B, N), dtype=torch.bool) for k in BOOL_INFO}
        info["thrust"] = Unbounded((B, N, 4), dtype=torch.float32)
        info["nonfinite_replaced"] = Unbounded((B, N), dtype=torch.int64)
        agents = Composite(observation=Unbounded((B, N, OBS_DIM), dtype=torch.float32),
                           info=Composite(info, shape=(B, N)), shape=(B, N))
        self.observation_spec = Composite({g: agents,
                                           "state": Unbounded((B, STATE_DIM),
                                                              dtype=torch.float32)},
                                          shape=(B,))
        self.action_spec = Composite(
            {g: Composite(action=Bounded(-1.0, 1.0, (B, N, 4), dtype=torch.float32),
                          shape=(B, N))}, shape=(B,))
        self.reward_spec = Composite(
            {g: Composite(reward=Unbounded((B, N, 1), dtype=torch.float32), shape=(B, N))},
            shape=(B,))
        self.done_spec = Composite({k: Categorical(2, (B, 1), dtype=torch.bool)
                                    for k in ("done", "terminated", "truncated")}, shape=(B,))

    # ------------------------------------------------------------------ EnvBase
    def _set_seed(self, seed: int | None) -> None:
        seed = check_seed(seed)
        if seed is not None:
            self._pending = [np.random.default_rng(seed + m) for m in range(self.task.num_envs)]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        task, B, N = self.task, self.task.num_envs, self.num_agents
        mask = None if tensordict is None else tensordict.get("_reset", None)
        ids = (np.arange(B) if mask is None
               else np.flatnonzero(mask.reshape(B, -1).any(-1).cpu().numpy()))
        rngs = [task.rngs[m] if self._pending[m] is None else self._pending[m] for m in ids]
        for m in ids:
            self._pending[m] = None
        if len(ids):
            task.reset(rngs, ids)
        # Rows of copies not reset are taken from the caller's tensordict by TorchRL
        # (``_update_during_reset``): their values here are the current ones, infos zero.
        with np.errstate(over="ignore"):
            e_p, e_R = task.sim.tracking_errors()
        info = {k: torch.zeros(B, N, dtype=torch.bool) for k in BOOL_INFO}
        info |= {k: torch.zeros(B, N) for k in REWARD_KEYS}
        info["position_error"] = _per_agent(np.linalg.norm(e_p, axis=-1), N)
        info["attitude_error"] = _per_agent(np.linalg.norm(e_R, axis=-1), N)
        info["thrust"] = _tensor(task.sim.thrust, torch.float32)
        info["nonfinite_replaced"] = torch.zeros(B, N, dtype=torch.int64)
        no = torch.zeros(B, 1, dtype=torch.bool)
        return self._pack(task.obs, info, None, no, no, no)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get((self.group, "action")).detach().cpu().numpy()
        actions, replaced = self._check_actions(actions)
        res = self.task.step(actions)
        return self._pack(res.obs, self._infos(res, replaced), res.reward,
                          _tensor(res.terminated[:, None], torch.bool),
                          _tensor(res.truncated[:, None], torch.bool),
                          _tensor((res.terminated | res.truncated)[:, None], torch.bool))

    # ------------------------------------------------------------------ packing
    def _infos(self, res: StepResult, replaced: np.ndarray) -> dict[str, torch.Tensor]:
        B, N = self.task.num_envs, self.num_agents
        info = {"position_error": _per_agent(np.linalg.norm(res.e_p, axis=-1), N),
                "attitude_error": _per_agent(np.linalg.norm(res.e_R, axis=-1), N),
                "thrust": _tensor(res.thrust, torch.float32),
                "nonfinite_replaced": torch.from_numpy(replaced)}
        for key, term in zip(REWARD_KEYS, res.terms.values(), strict=True):
            info[key] = _per_agent(term, N)
        flags = res.reason[:, None] == np.array(TERMINATIONS, dtype=object)  # (B, reasons)
        for j, key in enumerate(TERMINATION_KEYS):
            info[key] = _per_agent(flags[:, j], N, torch.bool)
        no = torch.zeros(B, N, dtype=torch.bool)
        info["feasible"] = no if res.feasible is None else _tensor(res.feasible, torch.bool)
        info["fallback"] = no if res.fallback is None else _tensor(res.fallback, torch.bool)
        return info

    def _pack(self, obs: np.ndarray, info: dict, reward: np.ndarray | None,
              terminated: torch.Tensor, truncated: torch.Tensor,
              done: torch.Tensor) -> TensorDictBase:
        B, N = self.task.num_envs, self.num_agents
        with np.errstate(over="ignore"):  # a huge finite state overflows float32: inf
            state = self.task.sim.x.astype(np.float32)
        agents = {"observation": _tensor(obs, torch.float32),
                  "info": TensorDict(info, batch_size=(B, N))}
        if reward is not None:
            agents["reward"] = _per_agent(reward, N).unsqueeze(-1)
        out = TensorDict({self.group: TensorDict(agents, batch_size=(B, N)),
                          "state": torch.from_numpy(state), "done": done,
                          "terminated": terminated, "truncated": truncated}, batch_size=(B,))
        return out if self.device == torch.device("cpu") else out.to(self.device)

    def _check_actions(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions (B, N, 4) with non-finite entries raised on or replaced by 0, and the
        count of replaced entries per robot (B, N) int64."""
        B, N = self.task.num_envs, self.num_agents
        if a.shape != (B, N, 4):
            raise ValueError(f"actions {(self.group, 'action')} must have shape ({B}, {N}, 4) "
                             f"(environments, robots, rotors) with entries in [-1, 1], got "
                             f"{tuple(a.shape)}")
        bad = ~np.isfinite(a)
        if not bad.any():
            return a, np.zeros((B, N), np.int64)
        m, i = (int(v) for v in np.argwhere(bad.any(-1))[0])
        if self.config.env.nonfinite_action == "raise":
            raise ValueError(f"action of environment {m}, robot quad_{i} = {a[m, i].tolist()} "
                             "is not finite; allowed: finite entries in [-1, 1] (or set "
                             "env.nonfinite_action='replace')")
        a = np.where(bad, 0.0, a)
        return a, bad.sum(-1).astype(np.int64)


def _tensor(a: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
    """A tensor of ``a`` in ``dtype`` (one whole-array copy, none if the dtype matches)."""
    return torch.from_numpy(np.ascontiguousarray(a)).to(dtype)


def _per_agent(v: np.ndarray, N: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(B,) per-copy values as (B, N), the same value for each robot (contiguous: TorchRL
    writes into these tensors at partial resets)."""
    return _tensor(v, dtype).unsqueeze(-1).expand(-1, N).contiguous()


def make_torchrl_env(num_envs: int = 1, config: str | Path | Config | None = "paper_8quad",
                     seed: int | None = None, **overrides: Any) -> CoTransportTorchEnv:
    """:class:`CoTransportTorchEnv` of ``num_envs`` copies (see the module docstring)."""
    return CoTransportTorchEnv(num_envs, config, seed=seed, **overrides)
