"""Training across a scenario distribution, on a base controller run in Python.

Two SB3 ``VecEnv`` layers used by ``train/ppo_residual.py`` (``--mixture``, ``--base``):

- :class:`MixtureVecEnv` concatenates thrust-mode task copies of *different* scenarios (team
  size N, attachment radius, payload mass, reference, wind) into one VecEnv of
  ``sum_j M_j N_j`` robots, so one shared policy meets all of them in every rollout.
- :class:`BaseResidualVecEnv` turns a thrust-mode VecEnv into the residual task on any base
  policy with per-robot state (e.g. the integral controller): each robot's action ``a`` in
  [-1, 1]^4 adds ``residual_scale * a`` N to the base thrusts computed from that robot's own
  observation, and each robot observes its own features (``baselines.residual``).

A mixture file (YAML, ``cotransport_env/data/configs/train/``) lists the copies and the validation
cells::

    name: residual_mix
    overrides: {env.attitude_weight: 0.05}   # optional: applied to every copy (the reward)
    copies:                      # each entry: a scenario, its overrides, how many copies
      - {base: paper_robust, copies: 2}
      - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}
    validation:                  # extra validation cells (besides --config)
      - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}

It is read as the scenario configs are (``config.parse_yaml``): a key given twice anywhere,
and any key other than those above, is an error.  All copies must share the controller's
parameters (gains, rotor geometry, f_max, allocation), because one base controller serves
every robot; :func:`load_mixture` checks it.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.residual import ResidualPolicy
from cotransport_env.config import (
    Config,
    ConfigError,
    check_entry,
    check_overrides,
    load_config,
    parse_yaml,
)
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.policy import thrust_to_action
from cotransport_env.envs.checks import LayoutWarning
from cotransport_env.package_data import CONFIG_DIR

MIXTURE_DIR = CONFIG_DIR / "train"


@dataclass(frozen=True)
class Mixture:
    """A resolved mixture file.

    Attributes:
        name: the file's ``name``.
        configs: one thrust-mode ``Config`` per entry of ``copies``.
        copies: task copies of each entry.
        validation: extra validation cells (thrust-mode configs).
        text: the file's text (copied into the run folder so that a resume rebuilds it).
    """

    name: str
    configs: tuple[Config, ...]
    copies: tuple[int, ...]
    validation: tuple[Config, ...]
    text: str

    def with_overrides(self, overrides: dict) -> Mixture:
        """The mixture with ``overrides`` (``--override``, parsed) applied to every training
        entry and validation cell (a bad key or value: ``ConfigError`` naming it)."""
        if not overrides:
            return self
        return dataclasses.replace(
            self, configs=tuple(load_config(c, **overrides) for c in self.configs),
            validation=tuple(load_config(c, **overrides) for c in self.validation))


def validation_configs(cfg: Config, cells: tuple[Config, ...]) -> tuple[Config, ...]:
    """``cfg`` and the extra validation ``cells``, each scenario once: a cell that flies as
    ``cfg`` does (equal once both are in thrust mode, as ``run_episodes`` flies them) is left
    out, so that validation does not fly ``--config`` twice when the mixture lists it too."""
    thrust = lambda c: load_config(c, **{"env.action_mode": "thrust"})  # noqa: E731
    out = [cfg]
    for c in cells:
        if all(thrust(c) != thrust(o) for o in out):
            out.append(c)
    return tuple(out)


def mixture_path(name: str | Path) -> Path:
    """A mixture name in ``cotransport_env/data/configs/train/`` or a YAML path."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        return p
    return MIXTURE_DIR / f"{name}.yaml"


_MIXTURE_KEYS = ("copies", "name", "overrides", "validation")


def _entry_config(entry: Any, where: str, keys: tuple[str, ...], common: dict) -> Config:
    """The thrust-mode config of one ``copies`` or ``validation`` entry."""
    if not isinstance(entry, dict) or "base" not in entry or set(entry) - set(keys):
        counted = " and 'copies' (an integer >= 1)" if "copies" in keys else ""
        raise ConfigError(f"{where}: {entry!r} is invalid; allowed: a mapping with 'base' (a "
                          f"scenario) and optional 'overrides' (key: value){counted}")
    base, overrides = check_entry(entry["base"], entry.get("overrides", {}), where)
    try:
        return load_config(base, **{"env.action_mode": "thrust", **common, **overrides})
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None


def parse_mixture(text: str, source: str = "mixture") -> Mixture:
    """A :class:`Mixture` from YAML text, read as the scenario configs are
    (``config.parse_yaml``: a key given twice anywhere is an error) and with unknown keys
    rejected; errors are one line that starts with ``source`` and names the entry and the
    allowed values."""
    data = parse_yaml(text, source)
    if not isinstance(data, dict) or not isinstance(data.get("copies"), list) \
            or not data["copies"]:
        raise ConfigError(f"{source}: 'copies' must be a non-empty list of scenario entries")
    unknown = set(data) - set(_MIXTURE_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {sorted(unknown, key=str)}; allowed: "
                          f"{list(_MIXTURE_KEYS)}")
    name = data.get("name", source)
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{source}: name = {name!r} is invalid; allowed: a non-empty string")
    common = check_overrides(data.get("overrides", {}), source)  # every copy, not validation
    entries = data.get("validation", [])
    if not isinstance(entries, list):
        raise ConfigError(f"{source}: validation = {entries!r} is invalid; allowed: a list of "
                          "scenario entries (may be empty)")
    configs, copies = [], []
    for k, entry in enumerate(data["copies"]):
        configs.append(_entry_config(entry, f"{source}: copies[{k}]",
                                     ("base", "overrides", "copies"), common))
        n = entry.get("copies", 1)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(f"{source}: copies[{k}].copies = {n!r}; allowed: an integer >= 1")
        copies.append(n)
    validation = tuple(_entry_config(e, f"{source}: validation[{k}]", ("base", "overrides"), {})
                       for k, e in enumerate(entries))
    _check_one_controller(configs, validation, source)
    robots = sum(m * c.attachments.num_quadrotors for m, c in zip(copies, configs, strict=True))
    if robots >= 1000:
        raise ConfigError(f"{source}: copies: {robots} robots in total (copies[k].copies times "
                          f"N); allowed: fewer than 1000 (the training seed ranges, "
                          f"train/common.py)")
    return Mixture(name, tuple(configs), tuple(copies), validation, text)


def _check_one_controller(configs: list[Config], validation: tuple[Config, ...],
                          source: str) -> None:
    """Every entry must share the controller's parameters with ``copies[0]``."""
    ref = DistributedWrenchController.from_config(configs[0])
    named = [(f"copies[{k}]", c) for k, c in enumerate(configs)][1:] \
        + [(f"validation[{k}]", c) for k, c in enumerate(validation)]
    for where, cfg in named:
        c = DistributedWrenchController.from_config(cfg)
        if (c.gains, c.moment_arm, c.yaw_coefficient, c.f_max, c.rotor_layout, c.gravity,
                c.method, c.solver) != (ref.gains, ref.moment_arm, ref.yaw_coefficient,
                                        ref.f_max, ref.rotor_layout, ref.gravity, ref.method,
                                        ref.solver):
            raise ConfigError(f"{source}: {where} changes the controller's parameters (gains, "
                              "rotor geometry, f_max, gravity or allocation) of copies[0]; "
                              "allowed: only the task (N, attachments, payload, reference, "
                              "noise, wind)")


def load_mixture(name: str | Path) -> Mixture:
    """:func:`parse_mixture` of a file in ``cotransport_env/data/configs/train/`` or a path."""
    path = mixture_path(name)
    if not path.is_file():
        raise ConfigError(f"mixture {str(name)!r}: no such file ({path})")
    return parse_mixture(path.read_text(), str(path))


def _vec_env_base() -> type:
    from stable_baselines3.common.vec_env import VecEnv

    return VecEnv


def make_mixture_vec_env(mixture: Mixture, seed: int) -> object:
    """A :class:`MixtureVecEnv` of every entry's copies; entry ``j`` is seeded with ``seed``
    plus the number of robots before it, so every robot's seed is distinct (train/common.py)."""
    from cotransport_env.envs.sb3 import make_sb3_vec_env

    venvs, offset = [], 0
    for j, (cfg, m) in enumerate(zip(mixture.configs, mixture.copies, strict=True)):
        with warnings.catch_warnings(record=True) as caught:  # a layout warning names its entry
            warnings.simplefilter("always", LayoutWarning)
            venvs.append(make_sb3_vec_env(m, cfg, seed=seed + offset))
        for w in caught:
            att = cfg.attachments
            named = f"mixture {mixture.name!r}, copies entry {j + 1} (N = " \
                f"{att.num_quadrotors}, radius {att.radius} m): " \
                if issubclass(w.category, LayoutWarning) else ""
            warnings.warn(f"{named}{w.message}", w.category, stacklevel=2)
        offset += m * cfg.attachments.num_quadrotors
    return MixtureVecEnv(venvs)


class MixtureVecEnv(_vec_env_base()):
    """Sub-VecEnvs (same spaces) side by side: sub-env indices run through them in order."""

    def __init__(self, venvs: list) -> None:
        self.venvs = list(venvs)
        self.bounds = np.cumsum([0] + [v.num_envs for v in self.venvs])
        super().__init__(int(self.bounds[-1]), self.venvs[0].observation_space,
                         self.venvs[0].action_space)

    def _split(self, indices: Any) -> list[tuple[object, list[int]]]:
        idx = self._get_indices(indices)
        out = []
        for j, v in enumerate(self.venvs):
            lo, hi = self.bounds[j], self.bounds[j + 1]
            local = [int(i - lo) for i in idx if lo <= i < hi]
            if local:
                out.append((v, local))
        return out

    @property
    def teams(self) -> np.ndarray:
        """(num_envs,) int: the team (task copy) of each sub-env, numbered across the
        sub-VecEnvs."""
        out, offset = [], 0
        for v in self.venvs:
            t = np.asarray(v.teams)
            out.append(t + offset)
            offset += int(t.max()) + 1
        return np.concatenate(out)

    def reset(self) -> np.ndarray:
        return np.concatenate([v.reset() for v in self.venvs])

    def step_async(self, actions: np.ndarray) -> None:
        for j, v in enumerate(self.venvs):
            v.step_async(actions[self.bounds[j]:self.bounds[j + 1]])

    def step_wait(self) -> tuple:
        outs = [v.step_wait() for v in self.venvs]
        infos = [i for o in outs for i in o[3]]
        return (np.concatenate([o[0] for o in outs]), np.concatenate([o[1] for o in outs]),
                np.concatenate([o[2] for o in outs]), infos)

    def close(self) -> None:
        for v in self.venvs:
            v.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list:
        return [x for v, loc in self._split(indices) for x in v.get_attr(attr_name, loc)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for v, loc in self._split(indices):
            v.set_attr(attr_name, value, loc)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list:
        return [x for v, loc in self._split(indices)
                for x in v.env_method(method_name, *method_args, indices=loc, **method_kwargs)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [x for v, loc in self._split(indices) for x in v.env_is_wrapped(wrapper_class, loc)]

    def seed(self, seed: int | None = None) -> list:
        return [x for j, v in enumerate(self.venvs)
                for x in v.seed(None if seed is None else seed + int(self.bounds[j]))]


def base_residual_vec_env(venv: object, policy: ResidualPolicy) -> object:
    """Wrap a thrust-mode VecEnv (one robot per sub-env, fixed order) into the residual task
    of ``policy`` (a :class:`~baselines.residual.ResidualPolicy`, whose actor is not used):
    each robot observes ``policy.features`` of its own observation, and its action is turned
    into rotor thrusts by ``policy.combine`` on the base's thrusts, exactly as the policy
    flies in evaluation (its scale, team scale, margin clip and saturation gate)."""
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class BaseResidualVecEnv(VecEnvWrapper):
        def __init__(self) -> None:
            box = spaces.Box(-np.inf, np.inf, (policy.features.dim,), np.float32)
            super().__init__(venv, observation_space=box)
            self.policy, self.features = policy, policy.features
            self._obs = self._f = self._fallback = None

        def _prepare(self, obs: np.ndarray) -> np.ndarray:
            self._obs = obs
            self._f, self._fallback, x = self.policy.base_and_features(obs)
            return x

        def reset(self) -> np.ndarray:
            self.policy.reset()
            return self._prepare(self.venv.reset())

        def step_async(self, actions: np.ndarray) -> None:
            f = self.policy.combine(self._obs, self._f, self._fallback, actions)
            self.venv.step_async(thrust_to_action(f, self.policy.controller.f_max))

        def step_wait(self) -> tuple:
            obs, rew, done, infos = self.venv.step_wait()
            ended = np.flatnonzero(done)
            if len(ended):  # terminal features, with the episodes' integrators
                last = obs.copy()
                for k in ended:
                    last[k] = infos[k]["terminal_observation"]
                saved = self.features.state
                x = self.features(last)
                self.features.state = saved
                for k in ended:
                    infos[k]["terminal_observation"] = x[k]
            self.policy.reset(done)
            return self._prepare(obs), rew, done, infos

    return BaseResidualVecEnv()


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
