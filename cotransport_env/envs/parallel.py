"""The PettingZoo ``ParallelEnv``: N quadrotors carry one payload with no peer communication.

This module only packs and unpacks dictionaries; the task (actions, reward, terminations) is
``cotransport_env.envs.task`` and the physics ``cotransport_env.sim.simulator``.

## Agents
``quad_0 ... quad_{N-1}``, any ``N >= 1``.  A nominal layout that is not centro-symmetric (odd N,
explicit points) is allowed with a warning: Assumption 1, and with it Proposition 1, fails.

## Observation space
``Box(-inf, inf, (44,), float32)`` per agent: only that robot's own (noisy) measurement of the
payload, the broadcast reference, its own attachment, the nominal m, J, N and its own last
thrusts.  The layout table is in ``cotransport_env.control.observation`` (``OBS_FIELDS``);
``cotransport_env.control.observation.split_observation(obs)`` returns named parts.

## State space (centralised critics)
``state()``: ``Box(-inf, inf, (18,), float32)``, the true payload state
``[position(3) m, velocity(3) m/s, R row-major(9), body angular velocity(3) rad/s]``, inertial
frame z down (``RigidState.to_vector``), in float32 like the observations, since critics take
both in one dtype (a finite state beyond float32's range reads as inf).  The exact float64
state is ``env.sim.state.to_vector()[0]``; either is accepted as ``options={"state": x}``.

## Action space
``Box(-1, 1, (4,), float32)`` per agent, one entry per rotor of that robot (values outside are
clipped; any real dtype is accepted).

| ``env.action_mode`` | rotor thrust command (N)                                              |
|---------------------|-----------------------------------------------------------------------|
| ``"thrust"``        | ``f = (a + 1) / 2 * f_max``                                           |
| ``"residual"``      | ``f = clip(f_ctrl + residual_scale * a, 0, f_max)``, ``f_ctrl`` from  |
|                     | ``baselines.DistributedWrenchController`` on the agent's observation  |

A zero residual reproduces thrust mode driven by the controller's ``act`` exactly.

## Reward, termination, truncation
One shared team reward (the same Python float for every agent), its formula and the
termination rules in ``cotransport_env.envs.outcome``; all agents terminate together;
truncation when ``sim.max_steps`` steps have passed (attribute ``max_steps``; the argument
``max_cycles=``, the PettingZoo name, sets it too).  After either, ``agents`` is empty.

## Infos (per agent, the same keys and types at ``reset`` and after every ``step``)
Numbers only (Python float/bool/int or a float64 array), so that TorchRL, RLlib and loggers can
build a fixed spec from the reset infos (``INFO_KEYS``):

| key                   | type         | value (at ``reset``)                                  |
|-----------------------|--------------|-------------------------------------------------------|
| ``position_error``    | float        | ``|e_p|`` true, m                                     |
| ``attitude_error``    | float        | ``|e_R|`` of eq. (9)                                  |
| ``thrust``            | (4,) float64 | applied thrust commands, N (reset: the rotors'        |
|                       |              | initial thrust, hover ``m g / 4N``)                   |
| ``feasible``          | bool         | residual mode: problem (14) of this robot feasible;   |
|                       |              | thrust mode and at reset: False (nothing solved)      |
| ``fallback``          | bool         | residual mode: the allocation fell back to least      |
|                       |              | squares; thrust mode and at reset: False              |
| ``nonfinite_replaced``| int          | entries of this action replaced by 0 (reset: 0)       |
| ``reward_<term>``     | float        | per term of ``outcome.REWARD_TERMS``                  |
|                       |              | (``reward_alive``, ..., ``reward_termination``);      |
|                       |              | sum = reward (reset: 0)                               |
| ``terminated_<name>`` | bool         | per name of ``outcome.TERMINATIONS``                  |
|                       |              | (``terminated_tube``, ...): True for the first reason |
|                       |              | that ended the episode                                |

## Arguments of ``parallel_env(config="paper_8quad", render_mode=None, **overrides)``
| argument      | meaning                                                                 |
|---------------|-------------------------------------------------------------------------|
| ``config``    | a name in ``cotransport_env/data/configs/``, a YAML path or a ``Config`` |
| ``render_mode`` | None, ``"rgb_array"`` (uint8 image) or ``"human"`` (a window)         |
| overrides     | dotted paths or aliases (``num_quadrotors``, ``action_mode``,            |
|               | ``max_steps`` or its PettingZoo alias ``max_cycles``, ``f_max``, ...),   |
|               | ``attachments=[(d, alpha), ...]``, ``reference=`` a name or a trajectory |
|               | object                                                                   |

## Rendering
``render()`` draws in ``render_mode``; ``render(mode)`` (as RLlib's ``ParallelPettingZooEnv``
calls it) draws in ``mode`` instead, None meaning ``render_mode``.  ``metadata["render_fps"]`` is
``1 / sim.control_dt`` (100 at 100 Hz): one frame per step plays in simulated time.

## First use
The compiled kernels (Numba) are built on the first step of a process whose kernel cache is
cold, once: 13 s on 2 cores at a load of 3 (50-170 s measured on a busy machine);
the first environment built then says so (``NumbaCompileWarning``).  Only what the call needs
is compiled: the serial step below 64 copies, the controller in residual mode only.
``python -m cotransport_env.precompile`` builds them ahead, with a progress bar.

## Reset
``reset(seed=s)`` seeds the environment's one generator, ``numpy.random.default_rng(s)``, which
draws every perturbation, sensor-noise sample and gust of the episodes that follow (a reset
without a seed continues it).  ``options``: ``{"state": x}`` starts from the 18-vector ``x`` of
``state()`` instead of the sampled initial error (other episode draws are unchanged); unknown
keys are ignored with a warning.  ``seed`` must be None or an integer >= 0, ``options`` None or a
dict, and ``x`` finite with a proper rotation block (``sim.episodes.check_states``); a bad one
raises ValueError before anything changes.  A finite but huge state (``|x| = 1e160``) is
accepted and ends the first step cleanly (``terminated_tube``, or ``terminated_nonfinite``).

## Errors
Bad input raises ValueError naming the input and what is allowed, before any state changes:
the config (``parallel_env(5)``), seeds, options, actions (shape, dtype, non-finite entries,
Python ints beyond float64, torch tensors that require grad or are bfloat16).  The AEC env
(``envs.aec.env``) checks each action at its own agent's turn.  ``render()`` and ``state()``
before the first ``reset()`` raise RuntimeError, as ``step()`` does.

## Threads and pickling
An env is not thread-safe: step it from one thread at a time (one env per thread).  A
``step()`` that starts while another ``step()`` of the same env runs raises RuntimeError (a
flag, not a lock: it catches the usual overlap, not every one).  An env pickles before and
after its first step, and the copy continues exactly as the original would.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from cotransport_env.config import Config
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.envs.checks import (
    ACTION_EXPECTED,
    action_row,
    build_config,
    check_layout,
    check_reset_options,
    check_seed,
    nonfinite_message,
)
from cotransport_env.envs.outcome import REWARD_TERMS, TERMINATIONS
from cotransport_env.envs.step import StepResult, task_chunk
from cotransport_env.envs.task import TransportTask
from cotransport_env.jit import is_cached
from cotransport_env.physics.state import STATE_DIM

__all__ = ["INFO_KEYS", "TERMINATION_FLAGS", "TERMINATION_KEYS", "CoTransportParallelEnv",
           "NumbaCompileWarning", "frames_per_second", "kernels_cached", "notify_first_compile",
           "parallel_env"]
RENDER_MODES = ("human", "rgb_array")
REWARD_KEYS = tuple(f"reward_{k}" for k in REWARD_TERMS)
TERMINATION_KEYS = tuple(f"terminated_{k}" for k in TERMINATIONS)
INFO_KEYS = ("position_error", "attitude_error", "thrust", "feasible", "fallback",
             "nonfinite_replaced", *REWARD_KEYS, *TERMINATION_KEYS)
# The terminated_<reason> flags of each reason of ``StepResult.reason`` ("" = none).
TERMINATION_FLAGS = {r: {k: r == name for k, name in zip(TERMINATION_KEYS, TERMINATIONS,
                                                            strict=True)}
                     for r in ("", *TERMINATIONS)}


class NumbaCompileWarning(UserWarning):
    """The compiled kernels are about to be built (once; they are cached on disk after)."""


_compile_notice_given = False
COMPILE_TIME = "12 s on 2 idle cores, 50-170 s on a busy machine"
"""``parallel_env()`` to first step on an empty cache, as ``benchmarks/bench_cold_start.py``
measures it (the figures: ``benchmarks/results/design_measurements.md``)."""


def kernels_cached() -> bool:
    """Whether the compiled task step is already built in this process or cached on disk."""
    return is_cached(task_chunk)


def notify_first_compile() -> None:
    """Warn once per process, before the first step of a cold kernel cache, that Numba compiles
    the kernels now (see :data:`COMPILE_TIME`; once: later processes load them from the cache)."""
    global _compile_notice_given
    if _compile_notice_given:
        return
    _compile_notice_given = True
    if not kernels_cached():
        warnings.warn(
            f"cotransport_env: Numba compiles the simulation kernels before the first step "
            f"({COMPILE_TIME}; once: they are cached on disk for later runs). "
            f"'python -m cotransport_env.precompile' builds them ahead, with a progress bar",
            NumbaCompileWarning, stacklevel=3)


class CoTransportParallelEnv(ParallelEnv):
    """Cooperative transport, one agent per quadrotor (see the module docstring)."""

    metadata = {"name": "cotransport_v0", "render_modes": list(RENDER_MODES),
                "render_fps": 100, "is_parallelizable": True}  # per instance: 1 / control_dt

    def __init__(self, config: str | Path | Config | None = "paper_8quad",
                 render_mode: str | None = None, **overrides: Any):
        if render_mode not in (None, *RENDER_MODES):
            raise ValueError(f"render_mode {render_mode!r}; allowed: None, 'human', 'rgb_array'")
        self.config, trajectory = build_config(config, **overrides)
        check_layout(self.config)
        self.render_mode = render_mode
        self.max_steps = self.config.sim.max_steps
        self.metadata = dict(type(self).metadata, render_fps=frames_per_second(self.config))
        notify_first_compile()
        self._task = TransportTask(self.config, 1, trajectory)
        n = self._task.num_robots
        self.possible_agents = [f"quad_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.observation_spaces = {a: spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
                                   for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (4,), np.float32)
                              for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
        self._rng = np.random.default_rng()
        self._warned_options: set[str] = set()  # unknown reset-option keys already warned of
        self._renderers: dict[str, object] = {}
        self._trail: list[np.ndarray] = []
        self._was_reset = False
        self._stepping = False  # inside step(): a second, concurrent step() is refused
        self.last_result: StepResult | None = None

    # ------------------------------------------------------------------ spaces
    # Built once in __init__ and returned by identity (PettingZoo's parallel_test checks it).
    def observation_space(self, agent: str) -> spaces.Box:
        """The float32 Box of ``agent``'s observation (the same object on every call)."""
        return self.observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        """The [-1, 1]^4 Box of ``agent``'s action (the same object on every call)."""
        return self.action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return agent

    @property
    def sim(self):  # noqa: ANN201 (TransportSim, for tests and tools)
        """The underlying ``TransportSim`` (one environment)."""
        return self._task.sim

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None,
              options: dict | None = None) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start an episode; see the module docstring for ``seed`` and ``options``."""
        seed = check_seed(seed)  # every input checked before anything changes
        state = check_reset_options(options, warned=self._warned_options)
        rng = self._rng if seed is None else np.random.default_rng(seed)
        self.agents = []  # should the reset fail half-way, the env asks for a new reset
        with np.errstate(over="ignore"):  # a huge finite start state overflows float32 obs
            obs = self._task.reset([rng], None, state)[0]
            e_p, e_R = self._task.sim.tracking_errors()
        self._rng = rng
        self.agents = list(self.possible_agents)
        self._trail = [self._task.sim.state.position[0].copy()]
        self._was_reset = True
        self.last_result = None
        info = {"position_error": math.hypot(*e_p[0].tolist()),  # no overflow at 1e160
                "attitude_error": math.hypot(*e_R[0].tolist()), "feasible": False,
                "fallback": False, "nonfinite_replaced": 0, **dict.fromkeys(REWARD_KEYS, 0.0),
                **TERMINATION_FLAGS[""]}
        thrust = self._task.sim.thrust[0]
        return ({a: obs[i] for i, a in enumerate(self.agents)},
                {a: info | {"thrust": thrust[i].copy()} for i, a in enumerate(self.agents)})

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One control period for every agent; actions ``{agent: (4,) in [-1, 1]}``."""
        if not self.agents:
            raise RuntimeError("the episode has ended (or reset() was never called): "
                               "call reset() first")
        if self._stepping:
            raise RuntimeError("step() while another step() of this env runs (from another "
                               "thread?): an env is not thread-safe; use one env per thread")
        self._stepping = True
        try:
            return self._step(actions)
        finally:
            self._stepping = False

    def _step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        stacked, replaced = self._stack_actions(actions)
        res = self._task.step(stacked[None])
        self.last_result = res
        self._trail.append(self._task.sim.state.position[0].copy())
        agents = self.agents
        reward, term, trunc = res.reward.item(0), res.terminated.item(0), res.truncated.item(0)
        obs = dict(zip(agents, res.obs[0], strict=True))
        infos = self._infos(res, replaced)
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return (obs, dict.fromkeys(agents, reward), dict.fromkeys(agents, term),
                dict.fromkeys(agents, trunc), infos)

    def _infos(self, res: StepResult, replaced: np.ndarray) -> dict[str, dict]:
        # tolist() of the whole (1, k) arrays, [0] after: no array view per call (B = 1
        # steps are ~30 us, and each view costs ~0.1 us)
        base = {"position_error": math.hypot(*res.e_p.tolist()[0]),  # |e_p| without overflow
                "attitude_error": math.hypot(*res.e_R.tolist()[0])}
        for key, term in zip(REWARD_KEYS, res.terms.values(), strict=True):
            base[key] = term.item(0)
        base.update(TERMINATION_FLAGS[res.reason[0]])
        n = len(self.agents)
        feasible = [False] * n if res.feasible is None else res.feasible.tolist()[0]
        fallback = [False] * n if res.fallback is None else res.fallback.tolist()[0]
        # dict(base, **keys): a third cheaper than base | {...}
        return {a: dict(base, thrust=f, feasible=ok, fallback=fb, nonfinite_replaced=r)
                for a, f, ok, fb, r in zip(self.agents, res.thrust[0].copy(), feasible,
                                           fallback, replaced.tolist(), strict=True)}

    def _stack_actions(self, actions: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """Validated actions (N, 4) float64 and the count of replaced entries per agent."""
        expect = ACTION_EXPECTED
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: {expect}}} for agents "
                             f"{self.agents}, got {type(actions).__name__}")
        agents = self.agents
        if actions.keys() != set(agents):
            missing = [a for a in agents if a not in actions]
            extra = [k for k in actions if k not in agents]
            raise ValueError(f"actions must have exactly the live agents {agents}; "
                             f"missing {missing}, unexpected {extra}")
        values = [actions[a] for a in agents]
        try:  # the common case in one conversion; the loop below only to name the culprit
            out = np.array(values, dtype=float)
            ok = out.shape == (len(agents), 4) and (
                all(type(v) is np.ndarray and v.dtype.kind in "fiu" for v in values)
                or all(np.asarray(v).dtype.kind in "fiu" for v in values))
        except (TypeError, ValueError, OverflowError, RuntimeError):
            ok = False
        if not ok:
            out = np.array([action_row(agent, actions[agent]) for agent in agents])
        replaced = np.zeros(len(agents), dtype=np.int64)
        if np.count_nonzero(np.isfinite(out)) < out.size:  # half the cost of .all() here
            bad = ~np.isfinite(out)
            i = int(np.flatnonzero(bad.any(axis=1))[0])
            if self.config.env.nonfinite_action == "raise":
                raise ValueError(nonfinite_message(agents[i], out[i]))
            replaced = bad.sum(axis=1)
            out[bad] = 0.0
        return out, replaced

    def check_action(self, agent: str, action: Any) -> np.ndarray:
        """``agent``'s action as float64 (4,), or the ValueError :meth:`step` would raise for it
        (non-finite entries are kept when ``env.nonfinite_action`` is ``"replace"``)."""
        if agent not in self.agents:
            raise ValueError(f"{agent!r} is not a live agent; live agents: {self.agents}")
        a = action_row(agent, action)
        if self.config.env.nonfinite_action == "raise" and not np.isfinite(a).all():
            raise ValueError(nonfinite_message(agent, a))
        return a

    def state(self) -> np.ndarray:
        """The true payload state, float32 (18,) (see the module docstring)."""
        if not self._was_reset:
            raise RuntimeError("state() before reset(): there is no episode yet; call reset() "
                               "first")
        with np.errstate(over="ignore"):
            return self._task.sim.x[0].astype(np.float32)

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """An RGB uint8 image (``"rgb_array"``), a window update (``"human"``) or None.

        Args:
            mode: draw in this mode instead of ``render_mode`` (None: ``render_mode``).
        """
        mode = self.render_mode if mode is None else mode
        if not self._was_reset:
            raise RuntimeError("render() before reset(): there is no episode to draw; call "
                               "reset() first")
        if mode is None:
            warnings.warn("render() called with render_mode=None", UserWarning, stacklevel=2)
            return None
        if mode not in RENDER_MODES:
            raise ValueError(f"render mode {mode!r}; allowed: None, 'human', 'rgb_array'")
        from cotransport_env.envs.render import TransportRenderer

        if mode not in self._renderers:
            self._renderers[mode] = TransportRenderer(self._task.sim, human=mode == "human")
        return self._renderers[mode].draw(np.asarray(self._trail))

    def close(self) -> None:
        """Close the rendering window or figure, if any."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()


def frames_per_second(cfg: Config) -> int | float:
    """``render_fps`` of one frame per control step, ``1 / sim.control_dt`` (an int if whole)."""
    fps = 1.0 / cfg.sim.control_dt
    return round(fps) if abs(fps - round(fps)) < 1e-9 * fps else fps


def parallel_env(config: str | Path | Config | None = "paper_8quad",
                 render_mode: str | None = None, **overrides: Any) -> CoTransportParallelEnv:
    """The PettingZoo parallel environment (see the module docstring for the arguments)."""
    return CoTransportParallelEnv(config, render_mode, **overrides)
