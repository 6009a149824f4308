"""BenchMARL tasks: the scenarios of ``cotransport_env/data/configs/`` on the batched TorchRL env.

BenchMARL (``pip install -c constraints-benchmarl.txt -e ".[benchmarl]"``, in a venv of its own:
it pins torchrl < 0.12) keeps its tasks inside its own package; a third-party task is a
``TaskClass`` and a ``Task`` enum with one YAML file per task, as here, and :func:`register`
adds them to BenchMARL's registry.  The YAML files are in
``cotransport_env/integrations/conf/task/cotransport/`` (BenchMARL's ``conf/task/<env>/``
layout), loaded by :meth:`CoTransportTask.get_from_yaml` and checked against
:class:`TaskConfig` (unknown keys are errors).

| task                        | scenario                                              |
|-----------------------------|-------------------------------------------------------|
| ``CoTransportTask.PAPER_8QUAD``  | ``paper_8quad.yaml`` (nominal, Sec. VI)          |
| ``CoTransportTask.PAPER_ROBUST`` | noise, perturbed attachments, initial error      |
| ``CoTransportTask.HARD``         | those plus model mismatch, gusts and motor lag   |
| ``CoTransportTask.CLUTTERED``    | the Fig. 10 obstacle course                      |

Each task is one agent group, ``"agents"``, of N robots (:mod:`.torchrl` documents the keys):
observations (N, 44) float32, continuous actions (N, 4) in [-1, 1], the float32 ``state``
(18,) for centralised critics (MAPPO, MASAC, ...), and the infos of ``parallel.INFO_KEYS``
under ``("agents", "info")``, which BenchMARL logs as ``collection/agents/info/<key>``.
:meth:`CoTransportClass.log_info` adds episode metrics over the episodes that ended in the
batch: ``episode/position_error`` (m, at the last step), ``episode/truncated`` (the share that
ran to ``max_steps``) and ``episode/terminated_<reason>`` (the share ended by each reason).

Run an algorithm on a task with BenchMARL's own command (Hydra finds the tasks through the
search-path plugin in ``hydra_plugins/cotransport_env_tasks``, which calls :func:`register`),
or with this module's::

    python -m benchmarl.run algorithm=mappo task=cotransport/paper_robust experiment.loggers=[csv]
    python -m cotransport_env.integrations.benchmarl --algorithm mappo --task paper_robust
"""

from __future__ import annotations

import argparse
import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml
from benchmarl.environments.common import Task, TaskClass
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase

from cotransport_env.envs.parallel import TERMINATION_KEYS
from cotransport_env.integrations.torchrl import CoTransportTorchEnv

CONF_DIR = Path(__file__).resolve().parent / "conf"
"""A Hydra config folder: ``task/cotransport/<task>.yaml``, BenchMARL's layout."""
TASK_DIR = CONF_DIR / "task" / "cotransport"
GROUP = "agents"
ACTION_MODES = ("residual", "thrust")


@dataclass
class TaskConfig:
    """A task's YAML file (``conf/task/cotransport/<task>.yaml``).

    Attributes:
        scenario: a name in ``cotransport_env/data/configs/`` or a YAML path.
        action_mode: ``"residual"`` or ``"thrust"`` (``env.action_mode``).
        max_steps: episode length in control steps; None keeps the scenario's.
        overrides: further config overrides by dotted path (``{"env.tube_radius": 0.5}``).
    """

    scenario: str
    action_mode: str = "residual"
    max_steps: int | None = None
    overrides: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: dict, where: str) -> TaskConfig:
        """Checked: unknown keys, a missing scenario or a bad action_mode raise ValueError
        naming ``where`` and the field."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: {names}")
        if not isinstance(data.get("scenario"), str):
            raise ValueError(f"{where}: scenario = {data.get('scenario')!r}; allowed: a name in "
                             "cotransport_env/data/configs/ or a YAML path")
        cfg = cls(**data)
        if cfg.action_mode not in ACTION_MODES:
            raise ValueError(f"{where}: action_mode = {cfg.action_mode!r}; allowed: "
                             f"{ACTION_MODES}")
        if cfg.max_steps is not None and (isinstance(cfg.max_steps, bool)
                                          or not isinstance(cfg.max_steps, int)
                                          or cfg.max_steps < 1):
            raise ValueError(f"{where}: max_steps = {cfg.max_steps!r}; allowed: an integer >= 1 "
                             "or null")
        if not isinstance(cfg.overrides, dict):
            raise ValueError(f"{where}: overrides = {cfg.overrides!r}; allowed: a mapping of "
                             "dotted config paths to values")
        return cfg

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :class:`CoTransportTorchEnv` after ``num_envs``."""
        kw = {"action_mode": self.action_mode, **self.overrides}
        if self.max_steps is not None:
            kw["max_steps"] = self.max_steps
        return kw


class CoTransportClass(TaskClass):
    """One scenario as a BenchMARL task (see the module docstring)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        """A constructor of ``num_envs`` copies (``CoTransportTorchEnv``)."""
        if not continuous_actions:
            raise ValueError("cotransport tasks have continuous actions only; use an algorithm "
                             "for continuous actions (prefer_continuous_actions=True)")
        cfg = TaskConfig.from_dict(copy.deepcopy(self.config), f"task {self.name.lower()}")
        return lambda: CoTransportTorchEnv(num_envs, cfg.scenario, seed=seed, device=device,
                                           group=GROUP, **cfg.env_kwargs())

    def supports_continuous_actions(self) -> bool:
        """True."""
        return True

    def supports_discrete_actions(self) -> bool:
        """False: the actions are rotor thrusts (or residuals)."""
        return False

    def has_render(self, env: EnvBase) -> bool:
        """False: the batched env does not render (``parallel_env`` does)."""
        return False

    def max_steps(self, env: EnvBase) -> int:
        """The episode length of the scenario (``sim.max_steps``)."""
        return env.max_steps

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        """One group of every robot."""
        return {GROUP: list(env.agent_names)}

    def observation_spec(self, env: EnvBase) -> Composite:
        """The per-robot observations (unbatched), without the state and the infos."""
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        del spec[(GROUP, "info")]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        """``(agents, info)``: the keys of ``parallel.INFO_KEYS`` (unbatched)."""
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        del spec[(GROUP, "observation")]
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        """``state``: the true payload state (18,) float32."""
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        """``(agents, action)``: (N, 4) in [-1, 1] (unbatched)."""
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        """None: every action is allowed."""
        return None

    @staticmethod
    def env_name() -> str:
        """``cotransport``, the folder of the task YAML files."""
        return "cotransport"

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """Episode metrics over the episodes that ended in ``batch`` (module docstring)."""
        nxt = batch.get("next")
        done = nxt.get("done")[..., 0]
        if not done.any():
            return {}
        info = nxt.get((GROUP, "info"))[done][:, 0]  # robot 0: the team's values
        out = {"episode/position_error": info["position_error"].float().mean().item(),
               "episode/truncated": nxt.get("truncated")[..., 0][done].float().mean().item()}
        for key in TERMINATION_KEYS:
            out[f"episode/{key}"] = info[key].float().mean().item()
        return out


class CoTransportTask(Task):
    """The scenarios of ``cotransport_env/data/configs/`` as BenchMARL tasks (see the module
    docstring)."""

    PAPER_8QUAD = None
    PAPER_ROBUST = None
    HARD = None
    CLUTTERED = None

    @staticmethod
    def associated_class() -> type[TaskClass]:
        """:class:`CoTransportClass`."""
        return CoTransportClass

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """The task with its config from ``path`` (default: this package's
        ``conf/task/cotransport/<task>.yaml``), checked against :class:`TaskConfig`."""
        path = Path(path) if path is not None else TASK_DIR / f"{self.name.lower()}.yaml"
        data = yaml.safe_load(path.read_text()) or {}
        data.pop("defaults", None)  # hydra's schema line, as BenchMARL's loader drops it
        cfg = TaskConfig.from_dict(data, str(path))
        return self.get_task(config=vars(cfg))


def register() -> None:
    """Make the tasks known to BenchMARL's Hydra runner (``python -m benchmarl.run
    task=cotransport/<task>``): each :class:`CoTransportTask` in BenchMARL's
    ``task_config_registry`` and :class:`TaskConfig` in Hydra's ConfigStore as the schema the
    task YAML files name (``cotransport_<task>_config``).  The Hydra plugin of
    ``hydra_plugins/cotransport_env_tasks`` calls it; calling it again changes nothing."""
    from benchmarl.environments import task_config_registry
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    for task in CoTransportTask:
        name = task.name.lower()
        task_config_registry[f"{CoTransportClass.env_name()}/{name}"] = task
        store.store(name=f"{CoTransportClass.env_name()}_{name}_config", group="task",
                    node=TaskConfig)


# ---------------------------------------------------------------------- command line
def parse_overrides(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``section.key=value`` items (section: experiment, algorithm, task; value in YAML) as
    ``{section: {key: value}}``; ValueError naming the item otherwise."""
    out: dict[str, dict[str, Any]] = {"experiment": {}, "algorithm": {}, "task": {}}
    for item in items:
        key, sep, value = item.partition("=")
        section, dot, name = key.partition(".")
        if not sep or not dot or section not in out or not name:
            raise ValueError(f"--override {item!r}; allowed: section.key=value with section "
                             f"one of {sorted(out)} (for example experiment.lr=0.0003)")
        out[section][name] = yaml.safe_load(value)
    return out


def _set_fields(obj: Any, values: dict[str, Any], section: str) -> None:
    names = {f.name for f in fields(obj)}
    for key, value in values.items():
        if key not in names:
            raise ValueError(f"--override {section}.{key}: unknown field; allowed: "
                             f"{sorted(names)}")
        setattr(obj, key, value)


def build_experiment(algorithm: str, task: str, seed: int = 0, max_n_iters: int | None = None,
                     save_folder: str | None = None, overrides: Sequence[str] = ()) -> Any:
    """A BenchMARL ``Experiment`` of ``algorithm`` on ``task`` with BenchMARL's default
    experiment, algorithm and MLP model configs, changed by ``overrides``
    (``section.key=value``) and, if given, ``max_n_iters`` and ``save_folder``."""
    from benchmarl.algorithms import algorithm_config_registry
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    if algorithm not in algorithm_config_registry:
        raise ValueError(f"algorithm {algorithm!r}; allowed: {sorted(algorithm_config_registry)}")
    names = [t.name.lower() for t in CoTransportTask]
    if task not in names:
        raise ValueError(f"task {task!r}; allowed: {names}")
    sets = parse_overrides(overrides)
    exp = ExperimentConfig.get_from_yaml()
    exp.loggers = ["csv"]
    exp.render = False
    if max_n_iters is not None:
        exp.max_n_iters, exp.max_n_frames = max_n_iters, None
    if save_folder is not None:
        Path(save_folder).mkdir(parents=True, exist_ok=True)
        exp.save_folder = save_folder
    _set_fields(exp, sets["experiment"], "experiment")
    algo = algorithm_config_registry[algorithm].get_from_yaml()
    _set_fields(algo, sets["algorithm"], "algorithm")
    task_obj = CoTransportTask[task.upper()].get_from_yaml()
    cfg = TaskConfig.from_dict({**task_obj.config, **sets["task"]}, f"task {task}")
    task_obj.config = vars(cfg)
    return Experiment(task=task_obj, algorithm_config=algo, model_config=MlpConfig.get_from_yaml(),
                      critic_model_config=MlpConfig.get_from_yaml(), seed=seed, config=exp)


def main(argv: Sequence[str] | None = None) -> None:
    """Benchmark one BenchMARL algorithm on one task (see the module docstring)."""
    from benchmarl.algorithms import algorithm_config_registry

    p = argparse.ArgumentParser(description="Run a BenchMARL algorithm on a cotransport task.")
    p.add_argument("--algorithm", required=True, choices=sorted(algorithm_config_registry),
                   help="BenchMARL algorithm (continuous actions: mappo, ippo, masac, isac, "
                        "maddpg, iddpg)")
    p.add_argument("--task", default="paper_robust",
                   choices=[t.name.lower() for t in CoTransportTask],
                   help="scenario of cotransport_env/data/configs/ (default: paper_robust)")
    p.add_argument("--seed", type=int, default=0, help="experiment seed (default: 0)")
    p.add_argument("--max-n-iters", type=int, default=None,
                   help="stop after this many collection iterations (default: BenchMARL's "
                        "max_n_frames of 3 M frames)")
    p.add_argument("--save-folder", default=None,
                   help="folder for BenchMARL's run folder, CSV logs and JSON results "
                        "(default: the working directory)")
    p.add_argument("--override", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="set a field of the experiment, algorithm or task config, value in "
                        "YAML (repeatable), e.g. experiment.on_policy_collected_frames_per_batch"
                        "=2000 or task.max_steps=500")
    args = p.parse_args(argv)
    try:
        experiment = build_experiment(args.algorithm, args.task, args.seed, args.max_n_iters,
                                      args.save_folder, args.override)
    except ValueError as err:
        p.error(str(err))
    experiment.run()


if __name__ == "__main__":
    main()
