"""The BenchMARL tasks (``cotransport_env.integrations.benchmarl``), in BenchMARL's venv
(``docs/benchmarl.md``): the task specs, Hydra composing them through the search-path plugin,
and 2 iterations each of MAPPO, IPPO and MASAC through the documented command and of MAPPO
through BenchMARL's own ``python -m benchmarl.run``."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("benchmarl")

from cotransport_env.envs.parallel import INFO_KEYS, TERMINATION_KEYS
from cotransport_env.integrations.benchmarl import (
    TASK_DIR,
    CoTransportTask,
    build_experiment,
    main,
    parse_overrides,
)

# A 4-robot fleet, 40-step episodes, 160 frames per iteration on 4 copies, 2 evaluation
# episodes: the smallest run that still crosses episode ends in every iteration.
TINY = ["task.max_steps=40", "task.overrides={num_quadrotors: 4, f_max: 1.8}",
        "experiment.on_policy_collected_frames_per_batch=160",
        "experiment.on_policy_n_envs_per_worker=4", "experiment.on_policy_n_minibatch_iters=1",
        "experiment.on_policy_minibatch_size=80",
        "experiment.off_policy_collected_frames_per_batch=160",
        "experiment.off_policy_n_envs_per_worker=4", "experiment.off_policy_n_optimizer_steps=2",
        "experiment.off_policy_train_batch_size=32", "experiment.off_policy_memory_size=1000",
        "experiment.evaluation_interval=160", "experiment.evaluation_episodes=2"]


def test_every_scenario_has_a_task_and_a_yaml_file():
    assert {t.name.lower() for t in CoTransportTask} == {p.stem for p in TASK_DIR.glob("*.yaml")}
    for t in CoTransportTask:
        task = t.get_from_yaml()
        assert task.config["scenario"] == t.name.lower()


def test_task_specs_one_group_float32_state_and_the_info_keys():
    task = CoTransportTask.PAPER_ROBUST.get_task(
        {"scenario": "paper_robust", "action_mode": "residual", "max_steps": 30,
         "overrides": {"num_quadrotors": 4, "f_max": 1.8}})
    env = task.get_env_fun(3, True, 0, "cpu")()
    assert task.group_map(env) == {"agents": ["quad_0", "quad_1", "quad_2", "quad_3"]}
    assert task.max_steps(env) == 30
    assert task.observation_spec(env)["agents", "observation"].shape == (4, 44)
    assert set(task.observation_spec(env)["agents"].keys()) == {"observation"}
    state = task.state_spec(env)["state"]
    assert state.shape == (18,) and str(state.dtype) == "torch.float32"
    assert set(task.info_spec(env)["agents", "info"].keys()) == set(INFO_KEYS)
    assert task.action_spec(env)["agents", "action"].shape == (4, 4)
    td = env.rollout(70, break_when_any_done=False)
    metrics = task.log_info(td.unsqueeze(0))
    assert metrics["episode/truncated"] == 1.0  # the controller flies both episodes out
    assert {f"episode/{k}" for k in TERMINATION_KEYS} <= metrics.keys()
    with pytest.raises(ValueError, match="continuous actions only"):
        task.get_env_fun(3, False, 0, "cpu")


def test_bad_task_configs_and_overrides_name_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenario: paper_robust\nmax_step: 10\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['max_step'\]"):
        CoTransportTask.PAPER_ROBUST.get_from_yaml(str(bad))
    bad.write_text("scenario: paper_robust\naction_mode: torque\n")
    with pytest.raises(ValueError, match="action_mode = 'torque'"):
        CoTransportTask.PAPER_ROBUST.get_from_yaml(str(bad))
    with pytest.raises(ValueError, match="section.key=value"):
        parse_overrides(["lr=0.1"])
    with pytest.raises(ValueError, match="experiment.lrate: unknown field"):
        build_experiment("mappo", "paper_robust", overrides=["experiment.lrate=0.1"])
    with pytest.raises(ValueError, match="task 'nope'"):
        build_experiment("mappo", "nope")


def test_mappo_critic_reads_the_state(tmp_path):
    exp = build_experiment("mappo", "paper_robust", max_n_iters=1, save_folder=str(tmp_path),
                           overrides=TINY)
    critic = exp.losses["agents"].critic_network
    assert "state" in critic.in_keys


def _compose(*overrides: str):
    """BenchMARL's run.py config (its ``conf/``, as ``python -m benchmarl.run`` composes it)."""
    from hydra import compose, initialize_config_module

    with initialize_config_module("benchmarl.conf", version_base=None):
        return compose("config", overrides=["algorithm=mappo", *overrides])


def test_hydra_finds_every_task_through_the_plugin_with_its_schema():
    """BenchMARL's own config composes ``task=cotransport/<task>`` (the plugin appends our
    ``conf/``), the task is in BenchMARL's registry, and the schema refuses an unknown key."""
    from benchmarl.environments import task_config_registry
    from benchmarl.hydra_config import load_task_config_from_hydra
    from hydra.errors import ConfigCompositionException

    for t in CoTransportTask:
        name = f"cotransport/{t.name.lower()}"
        cfg = _compose(f"task={name}", "task.max_steps=7")
        assert task_config_registry[name] is t
        task = load_task_config_from_hydra(cfg.task, name)
        assert task.config == {**t.get_from_yaml().config, "max_steps": 7}
    with pytest.raises(ConfigCompositionException, match="max_step"):
        _compose("task=cotransport/paper_robust", "task.max_step=7")


def test_the_plugin_leaves_other_hydra_apps_alone():
    from hydra._internal.config_search_path_impl import ConfigSearchPathImpl

    from hydra_plugins.cotransport_env_tasks.cotransport_searchpath import CoTransportSearchPath

    other = ConfigSearchPathImpl()
    other.append("main", "pkg://someapp.conf")
    CoTransportSearchPath().manipulate_search_path(other)
    assert [e.provider for e in other.get_path()] == ["main"]
    ours = ConfigSearchPathImpl()
    ours.append("main", "file:///somewhere/benchmarl/conf")
    CoTransportSearchPath().manipulate_search_path(ours)
    assert [e.path for e in ours.get_path()][1] == f"file://{TASK_DIR.parents[1]}"


def _scalar(run: Path, name: str) -> list[float]:
    (path,) = run.rglob(f"scalars/{name}.csv")
    return [float(row[-1]) for row in csv.reader(path.open())]


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["mappo", "ippo", "masac"])
def test_two_iterations_of_each_algorithm(algorithm, tmp_path):
    """The command of docs/benchmarl.md, shrunk by --override: 2 iterations, with the
    infos and the episode metrics in BenchMARL's CSV logs."""
    main(["--algorithm", algorithm, "--task", "paper_robust", "--max-n-iters", "2",
          "--save-folder", str(tmp_path), *[f"--override={o}" for o in TINY]])
    assert _scalar(tmp_path, "counters_iter") == [0.0, 1.0]
    assert _scalar(tmp_path, "counters_total_frames")[-1] == 320
    for key in INFO_KEYS:
        assert _scalar(tmp_path, f"collection_agents_info_{key}")
    assert _scalar(tmp_path, "episode_truncated")


@pytest.mark.slow
def test_benchmarl_own_command_runs_a_task(tmp_path):
    """``python -m benchmarl.run algorithm=mappo task=cotransport/paper_robust``, as BenchMARL
    users run everything, with a tiny budget: 2 iterations on the 4-robot fleet."""
    tiny = [o for o in TINY if not o.startswith("task.overrides")]  # Hydra sets keys with +
    cmd = [sys.executable, "-m", "benchmarl.run", "algorithm=mappo",
           "task=cotransport/paper_robust", "experiment.loggers=[csv]",
           "experiment.max_n_iters=2", "experiment.max_n_frames=null", *tiny,
           "+task.overrides.num_quadrotors=4", "+task.overrides.f_max=1.8",
           f"hydra.run.dir={tmp_path}"]
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-3000:]
    assert _scalar(tmp_path, "counters_iter") == [0.0, 1.0]
    assert _scalar(tmp_path, "counters_total_frames")[-1] == 320
    assert _scalar(tmp_path, "collection_agents_info_position_error")
