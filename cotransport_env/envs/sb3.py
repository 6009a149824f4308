"""The Stable-Baselines3 ``VecEnv`` view with parameter sharing: one sub-env per robot.

``M`` copies of the task run as one batched ``TransportTask`` (``B = M``) with one generator per
copy, so copy ``m`` evolves exactly as ``parallel_env(...)`` reset with the same seed.  Every
robot of every copy is one sub-environment, index ``k = m * N + i`` (copy ``m``, robot ``quad_i``):

| VecEnv item     | meaning                                                                  |
|-----------------|--------------------------------------------------------------------------|
| observation     | (M N, 44) float32, each robot's own observation (``observation.py``)     |
| action          | (M N, 4) in [-1, 1], the robot's action (``env.action_mode``)            |
| reward          | (M N,) float32, the copy's shared team reward, repeated for its robots   |
| done            | (M N,) bool, the copy terminated or was truncated (all its robots)       |
| infos[k]        | ``{}`` while flying; at the end of an episode ``terminal_observation``,    |
|                 | ``TimeLimit.truncated`` (truncated and not terminated) and the bools     |
|                 | ``terminated_<reason>`` of the parallel env (``parallel.TERMINATION_KEYS``)|

A finished copy is reset at once with its own generator (continued, as a seedless ``reset()``
of the parallel env would), and its robots' observations are those of the new episode.
``seed(s)`` gives sub-env ``k`` the seed ``s + k`` (SB3's convention); copy ``m`` uses the seed of
its robot 0, ``s + m N``, at the next ``reset()``.  ``set_options({"state": x})`` works per copy
in the same way (the options of robot 0 of each copy are used); ``set_options`` checks them at
once, as the parallel env's ``reset`` does (finite state with a proper rotation, unknown keys
ignored with a warning), and ``seed`` takes None or an integer >= 0.

``render_mode="rgb_array"`` makes ``get_images()`` return one picture per sub-env (the copy's
scene, the same array for every robot of a copy, drawn once per call) and ``render()`` SB3's
tiling of them (``render("human")`` shows that tiling through OpenCV, as SB3 does).
"""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from cotransport_env.config import Config
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.envs.checks import (
    build_config,
    check_layout,
    check_reset_options,
    check_seed,
    real_array,
)
from cotransport_env.envs.parallel import (
    TERMINATION_FLAGS,
    frames_per_second,
    notify_first_compile,
)
from cotransport_env.envs.task import TransportTask


class CoTransportVecEnv(VecEnv):
    """``num_envs`` copies x N robots as ``num_envs * N`` SB3 sub-environments.

    Args:
        num_envs: M, copies of the task.
        config: a name in ``cotransport_env/data/configs/``, a path or a ``Config``.
        render_mode: None or ``"rgb_array"`` (see the module docstring).
        **overrides: as for ``parallel_env`` (including ``reference=`` a trajectory object).
    """

    def __init__(self, num_envs: int = 1, config: str | Path | Config | None = "paper_8quad",
                 render_mode: str | None = None, **overrides: Any):
        if (isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral)
                or num_envs < 1):
            raise ValueError(f"num_envs = {num_envs!r} ({type(num_envs).__name__}); allowed: "
                             "an integer >= 1")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}; allowed: None, 'rgb_array' "
                             "(SB3 shows 'rgb_array' images in a window with render('human'))")
        self.config, trajectory = build_config(config, **overrides)
        check_layout(self.config)
        notify_first_compile()
        self.render_mode = render_mode
        self.max_steps = self.config.sim.max_steps
        self.num_copies = int(num_envs)
        self.task = TransportTask(self.config, self.num_copies, trajectory)
        self.num_robots = self.task.num_robots
        self._actions: np.ndarray | None = None
        self._renderers: dict[int, object] = {}
        self._trails: list[list[np.ndarray]] = [[] for _ in range(self.num_copies)]
        self._warned_options: set[str] = set()  # unknown reset-option keys already warned of
        self._flying: list[dict] = []  # the empty infos of the robots of running copies
        super().__init__(self.num_copies * self.num_robots,
                         spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
                         spaces.Box(-1.0, 1.0, (4,), np.float32))
        self.metadata["render_fps"] = frames_per_second(self.config)

    @property
    def teams(self) -> np.ndarray:
        """(num_envs,) int: the task copy (team) that each sub-env (robot) belongs to."""
        return np.repeat(np.arange(self.num_copies), self.num_robots)

    # ------------------------------------------------------------------ stepping
    def reset(self) -> VecEnvObs:
        """Reset every copy (with the seeds and options set by ``seed``/``set_options``)."""
        N = self.num_robots
        rngs, states = [], []
        for m in range(self.num_copies):
            s = self._seeds[m * N]
            rngs.append(self.task.rngs[m] if s is None else np.random.default_rng(s))
            x = check_reset_options(self._options[m * N], 1, f"options of sub-env {m * N}",
                                    warned=self._warned_options)  # set_options warned
            states.append(None if x is None else x[0])
        state = None
        if any(x is not None for x in states):
            if any(x is None for x in states):
                raise ValueError("options['state'] must be given for every copy or for none")
            state = np.stack(states)
        obs = self.task.reset(rngs, None, state)
        self._restart_trails(range(self.num_copies))
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.reshape(self.num_envs, OBS_DIM)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions (M N, 4) for :meth:`step_wait`."""
        self._actions = self._check_actions(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy; auto-reset the finished ones (see the module docstring)."""
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        M, N = self.num_copies, self.num_robots
        res = self.task.step(self._actions.reshape(M, N, 4))
        self._actions = None
        obs = res.obs.reshape(self.num_envs, OBS_DIM)
        done_copy = res.terminated | res.truncated
        # The empty infos are handed out again at every step (a fresh dict for each of
        # M N sub-envs was a third of the VecEnv's own time per step at 1024 x 8), and made
        # anew when a caller has written into one, so that each step's infos of running
        # copies are empty dicts as SB3's own VecEnvs give.
        if len(self._flying) != self.num_envs or any(self._flying):
            self._flying = [{} for _ in range(self.num_envs)]
        infos = self._flying.copy()
        ended = np.flatnonzero(done_copy)
        for m in ended:
            for k in range(m * N, (m + 1) * N):
                infos[k] = {"terminal_observation": obs[k].copy(),
                            "TimeLimit.truncated": bool(res.truncated[m]),
                            **TERMINATION_FLAGS[res.reason[m]]}
        if self.render_mode is not None:
            for m, p in enumerate(self.task.sim.state.position):
                self._trails[m].append(p.copy())
        if len(ended):
            fresh = self.task.reset([self.task.rngs[m] for m in ended], ended)
            obs = obs.reshape(M, N, OBS_DIM)
            obs[ended] = fresh
            obs = obs.reshape(self.num_envs, OBS_DIM)
            self._restart_trails(ended)
        reward = np.repeat(res.reward, N).astype(np.float32)
        return obs, reward, np.repeat(done_copy, N), infos

    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        expect = f"a real array of shape ({self.num_envs}, 4) with entries in [-1, 1]"
        a = real_array("actions (one row per sub-env)", actions, (self.num_envs, 4))
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.flatnonzero(bad.any(-1))[0])
            if self.config.env.nonfinite_action == "raise":
                raise ValueError(f"action of sub-env {k} (copy {k // self.num_robots}, quad_"
                                 f"{k % self.num_robots}) = {a[k].tolist()} is not finite; "
                                 f"expected {expect}")
            a[bad] = 0.0
        return a

    def state(self) -> np.ndarray:
        """True payload states of the copies (M, 18) float32, like the observations (layout
        and rounding of ``parallel_env().state()``: critics take it beside them)."""
        with np.errstate(over="ignore"):
            return self.task.sim.state.to_vector().astype(np.float32)

    def _restart_trails(self, copies: Sequence[int] | np.ndarray) -> None:
        if self.render_mode is not None:
            for m in copies:
                self._trails[m] = [self.task.sim.state.position[m].copy()]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One RGB uint8 image (H, W, 3) per sub-env: copy ``m``'s scene for its N robots."""
        if self.render_mode != "rgb_array":
            warnings.warn(f"get_images() needs render_mode='rgb_array' (this VecEnv has "
                          f"{self.render_mode!r}); returning None per sub-env", UserWarning,
                          stacklevel=2)
            return [None] * self.num_envs
        from cotransport_env.envs.render import TransportRenderer

        images = []
        for m in range(self.num_copies):
            if m not in self._renderers:
                self._renderers[m] = TransportRenderer(self.task.sim, env_index=m)
            images.append(self._renderers[m].draw(np.asarray(self._trails[m])))
        return [images[k // self.num_robots] for k in range(self.num_envs)]

    def close(self) -> None:
        """Close the figures of ``get_images``, if any."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    # ------------------------------------------------------------------ attributes
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of every indexed sub-env (they share this object's attributes)."""
        value = getattr(self, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set a shared attribute (every sub-env sees it, whatever ``indices`` says)."""
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of this object once per indexed sub-env."""
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """Sub-envs are never wrapped in Gymnasium wrappers."""
        return [False for _ in self._get_indices(indices)]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds ``seed + k`` for sub-env ``k``, used at the next :meth:`reset`; ``seed`` None
        or an integer >= 0 (ValueError otherwise)."""
        return super().seed(check_seed(seed))

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Reset options for the next :meth:`reset`, one dict for every sub-env or a list of
        ``num_envs`` dicts, checked now as the parallel env checks them (ValueError naming the
        sub-env; unknown keys are ignored with a warning) and stored only if all are valid."""
        each = [options] * self.num_envs if options is None or isinstance(options, dict) \
            else options
        if not isinstance(each, Sequence) or len(each) != self.num_envs:
            raise ValueError(f"options must be None, a dict or a list of {self.num_envs} dicts "
                             f"(one per sub-env), got {type(options).__name__}"
                             + (f" of length {len(each)}" if isinstance(each, Sequence) else ""))
        if isinstance(options, dict):
            check_reset_options(options, 1, "options", 3, self._warned_options)
        else:
            for k, o in enumerate(each):
                check_reset_options(o, 1, f"options[{k}]", 3, self._warned_options)
        super().set_options(options)


def make_sb3_vec_env(num_envs: int = 1, config: str | Path | Config | None = "paper_8quad",
                     seed: int | None = None, render_mode: str | None = None,
                     **overrides: Any) -> CoTransportVecEnv:
    """An SB3 ``VecEnv`` of ``num_envs`` copies x N robots (see the module docstring).

    Args:
        num_envs: M copies.
        config: a name in ``cotransport_env/data/configs/``, a path or a ``Config``.
        seed: if given, ``venv.seed(seed)`` is called (copy ``m`` starts from ``seed + m N``).
        render_mode: None or ``"rgb_array"`` (``get_images``, ``render``).
        **overrides: config overrides, as for ``parallel_env``.
    """
    venv = CoTransportVecEnv(num_envs, config, render_mode, **overrides)
    if seed is not None:
        venv.seed(seed)
    return venv
