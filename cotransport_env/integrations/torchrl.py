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
|                                  |               |         | robot (``envs.outcome``)        |
| ``(group, "info", key)``         | (B, N[, 4])   | float32,| ``parallel.INFO_KEYS``, the     |
|                                  |               | bool or | same keys, values and dtypes as |
|                                  |               | int64   | the parallel env's infos        |
| ``"state"``                      | (B, 18)       | float32 | the true payload state          |
|                                  |               |         | (``parallel_env().state()``)    |
| ``"done"``, ``"terminated"``,    | (B, 1)        | bool    | per copy: all its robots end    |
| ``"truncated"``                  |               |         | together                        |

The attributes TorchRL's multi-agent tutorials read from ``VmasEnv`` are here too, so that a
tutorial runs with only its env line changed: ``n_agents`` (N), ``num_envs`` (B), ``group_map``
(``{group: agent_names}``), ``agent_names``, ``agent_names_to_indices_map``, ``het_specs``
(False: every robot has the same specs), ``continuous_actions`` (True), and through
``EnvBase`` ``reward_key`` ``(group, "reward")``, ``action_key`` ``(group, "action")`` and
``done_keys``, laid out as VMAS lays them out.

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
from cotransport_env.envs.outcome import TERMINATIONS
from cotransport_env.envs.parallel import (
    REWARD_KEYS,
    TERMINATION_KEYS,
    notify_first_compile,
)
from cotransport_env.envs.task import TransportTask
from cotransport_env.physics.state import STATE_DIM

__all__ = ["CoTransportTorchEnv", "make_torchrl_env"]

FLOAT_INFO = ("position_error", "attitude_error", *REWARD_KEYS)
BOOL_INFO = ("feasible", "fallback", *TERMINATION_KEYS)


class CoTransportTorchEnv(EnvBase):
    """``num_envs`` copies of the task as one TorchRL env (see the module docstring).

    Args:
        num_envs: B, the batch size.
        config: a name in ``cotransport_env/data/configs/``, a YAML path or a ``Config``.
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
        self.agent_names = [f"quad_{i}" for i in range(self.n_agents)]
        self.max_steps = self.config.sim.max_steps
        self._pending: list[np.random.Generator | None] = [None] * self.task.num_envs
        self._was_reset = False
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    continuous_actions = True
    het_specs = False

    @property
    def n_agents(self) -> int:
        """N, the robots of the one agent group (``VmasEnv.n_agents``)."""
        return self.task.num_robots

    num_agents = n_agents

    @property
    def num_envs(self) -> int:
        """B, the copies stepped together (``VmasEnv.num_envs``)."""
        return self.task.num_envs

    @property
    def group_map(self) -> dict[str, list[str]]:
        """``{group: agent_names}``: one group of every robot (``VmasEnv.group_map``)."""
        return {self.group: list(self.agent_names)}

    @property
    def agent_names_to_indices_map(self) -> dict[str, int]:
        """Each robot's index on the agent axis of the group's tensors."""
        return {name: i for i, name in enumerate(self.agent_names)}

    @property
    def het_specs_map(self) -> dict[str, bool]:
        """``{group: False}``: the group's robots share one spec (``VmasEnv.het_specs_map``)."""
        return {self.group: self.het_specs}

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, N, g = self.task.num_envs, self.n_agents, self.group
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
        task, B, N = self.task, self.task.num_envs, self.n_agents
        mask = None if tensordict is None else tensordict.get("_reset", None)
        ids = (np.arange(B) if mask is None
               else np.flatnonzero(mask.reshape(B, -1).any(-1).cpu().numpy()))
        rngs = [task.rngs[m] if self._pending[m] is None else self._pending[m] for m in ids]
        for m in ids:
            self._pending[m] = None
        if len(ids):
            task.reset(rngs, ids)
        self._was_reset = True
        # Rows of copies not reset are taken from the caller's tensordict by TorchRL
        # (``_update_during_reset``): here they hold the current values and zero infos.
        with np.errstate(over="ignore"):
            e_p, e_R = task.sim.tracking_errors()
        floats = np.zeros((B, len(FLOAT_INFO)), np.float32)
        floats[:, 0], floats[:, 1] = _norm(e_p), _norm(e_R)
        no = np.zeros((B, 1), bool)
        info = _info_tensors(floats, np.zeros((B, len(TERMINATIONS)), bool), None, None,
                             task.sim.thrust, np.zeros((B, N), np.int64))
        return self._pack(task.obs.copy(), info, None, no, no, no)  # the task steps task.obs

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._was_reset:
            raise RuntimeError("step() before reset(): call reset() first")
        actions = tensordict.get((self.group, "action")).detach().cpu().numpy()
        actions, replaced = self._check_actions(actions)
        res = self.task.step(actions)
        floats = np.empty((self.task.num_envs, len(FLOAT_INFO)), np.float32)
        with np.errstate(over="ignore"):
            floats[:, 0], floats[:, 1] = _norm(res.e_p), _norm(res.e_R)
        for j, term in enumerate(res.terms.values(), start=2):
            floats[:, j] = term
        flags = np.zeros((self.task.num_envs, len(TERMINATIONS)), bool)
        ended = np.flatnonzero(res.terminated)  # reasons are names: compare only those
        flags[ended] = res.reason[ended, None] == np.array(TERMINATIONS, dtype=object)
        info = _info_tensors(floats, flags, res.feasible, res.fallback, res.thrust, replaced)
        return self._pack(res.obs, info, res.reward, res.terminated[:, None],
                          res.truncated[:, None], (res.terminated | res.truncated)[:, None])

    def _pack(self, obs: np.ndarray, info: dict, reward: np.ndarray | None,
              terminated: np.ndarray, truncated: np.ndarray, done: np.ndarray) -> TensorDictBase:
        B, N = self.task.num_envs, self.n_agents
        with np.errstate(over="ignore"):  # a huge finite state overflows float32: inf
            state = self.task.sim.x.astype(np.float32)
        agents = {"observation": torch.from_numpy(np.asarray(obs, np.float32)),
                  "info": TensorDict(info, batch_size=(B, N))}
        if reward is not None:
            agents["reward"] = torch.from_numpy(
                np.repeat(reward.astype(np.float32)[:, None, None], N, axis=1))
        out = TensorDict({self.group: TensorDict(agents, batch_size=(B, N)),
                          "state": torch.from_numpy(state), "done": torch.from_numpy(done),
                          "terminated": torch.from_numpy(terminated),
                          "truncated": torch.from_numpy(truncated)}, batch_size=(B,))
        return out if self.device == torch.device("cpu") else out.to(self.device)

    def _check_actions(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions (B, N, 4) with non-finite entries raised on or replaced by 0, and the
        count of replaced entries per robot (B, N) int64."""
        B, N = self.task.num_envs, self.n_agents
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


def _norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norms of the rows of (B, 3)."""
    return np.sqrt(np.einsum("bi,bi->b", v, v))


def _info_tensors(floats: np.ndarray, flags: np.ndarray, feasible: np.ndarray | None,
                  fallback: np.ndarray | None, thrust: np.ndarray,
                  replaced: np.ndarray) -> dict[str, torch.Tensor]:
    """The info tensors (B, N[, 4]) from per-copy floats (B, FLOAT_INFO) and termination
    flags (B, TERMINATIONS), per-robot allocation flags (B, N) (None: False) and thrusts
    (B, N, 4): one copy into one buffer per dtype, each key a view of it."""
    B, N = thrust.shape[:2]
    f = torch.from_numpy(np.repeat(floats[:, None, :], N, axis=1))
    b = np.zeros((B, N, len(BOOL_INFO)), bool)
    if feasible is not None:
        b[..., 0], b[..., 1] = feasible, fallback
    b[..., 2:] = flags[:, None, :]
    b = torch.from_numpy(b)
    info = {k: f[..., j] for j, k in enumerate(FLOAT_INFO)}
    info |= {k: b[..., j] for j, k in enumerate(BOOL_INFO)}
    info["thrust"] = torch.from_numpy(thrust.astype(np.float32))
    info["nonfinite_replaced"] = torch.from_numpy(replaced)
    return info


def make_torchrl_env(num_envs: int = 1, config: str | Path | Config | None = "paper_8quad",
                     seed: int | None = None, **overrides: Any) -> CoTransportTorchEnv:
    """:class:`CoTransportTorchEnv` of ``num_envs`` copies (see the module docstring)."""
    return CoTransportTorchEnv(num_envs, config, seed=seed, **overrides)
