"""train/rllib_ppo.py on a local Ray instance: two PPO iterations, a checkpoint, a resume, and
the trained module behind the Policy protocol flying exactly as the env's residual mode.

The slow tests need the ``rllib`` extra (its own venv, see docs/rllib.md); without ray they skip.
"""

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import cotransport_env
from cotransport_env.control.policy import Policy
from train import rllib_ppo
from train.common import UsageError
from train.rllib import options as rllib_options
from train.rllib import run as rllib_run

TINY = ["--config", "paper_robust", "--max-cycles", "40", "--train-batch-size", "200",
        "--minibatch-size", "100", "--num-epochs", "1", "--hidden", "16", "--checkpoint-every",
        "1", "--seed", "3"]


def test_action_mode_is_a_choice_of_the_parser(capsys):
    with pytest.raises(SystemExit) as stop:
        rllib_options.parse_args(["--action-mode", "torque"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1
    assert "--action-mode: invalid choice: 'torque' (choose from 'residual', 'thrust')" in err


@pytest.mark.parametrize("flag, value, allowed", [
    ("--num-env-runners", "-1", "integer >= 0"),
    ("--train-batch-size", "0", "integer >= 1"),
    ("--hidden", "x", "integers >= 1"),
    ("--lr", "0", "float > 0"),
])
def test_bad_flags_are_refused_by_name(flag, value, allowed):
    with pytest.raises(UsageError, match=f"{flag} .*allowed: .*{allowed}"):
        rllib_options.parse_args([flag, value])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    pytest.importorskip("ray.rllib")
    import ray

    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True)
    run_dir = tmp_path_factory.mktemp("rllib") / "run"
    rllib_ppo.main(TINY + ["--total-timesteps", "400", "--run-dir", str(run_dir)])
    yield run_dir
    ray.shutdown()


def _progress(run_dir):
    with open(run_dir / "progress.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_validation_scalars_at_each_checkpoint(run):
    """``train.runs.scalars`` in ``<run>/tb`` at the env steps of each checkpoint (every
    iteration here), read back with TensorBoard's reader (before the resume adds more)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from train.runs.scalars import TAGS

    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    assert set(TAGS) <= set(acc.Tags()["scalars"])
    steps = [int(r["env_steps"]) for r in _progress(run)][:2]
    for tag in TAGS:
        assert [e.step for e in acc.Scalars(tag)][:2] == steps
        assert all(np.isfinite(e.value) for e in acc.Scalars(tag))
    assert all(e.value in (0.0, 1.0) for e in acc.Scalars("validation/success"))


@pytest.mark.slow
def test_two_iterations_checkpoint_and_resume(run):
    rows = _progress(run)
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    steps = [int(r["env_steps"]) for r in rows]
    assert steps[0] >= 200 and steps[1] >= steps[0] + 200  # one batch of env steps each
    assert (run / "checkpoint" / "learner_group").is_dir()
    assert json.loads((run / "state.json").read_text())["iterations"] == 2

    with open(run / "progress.csv", "a") as f:  # as a run killed after its checkpoint leaves it
        f.write("3,999999,0.0,40.0,99.0\n")
    with pytest.raises(UsageError, match="--lr 0.1 disagrees with the run's 0.0003"):
        rllib_ppo.main(["--resume", str(run), "--lr", "0.1"])
    # the resumed run samples on a remote env runner instead of the driver
    rllib_ppo.main(["--resume", str(run), "--total-timesteps", str(steps[1] + 1),
                    "--num-env-runners", "1"])
    rows = _progress(run)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    assert steps[1] + 200 <= int(rows[2]["env_steps"]) < 999_999  # on from the checkpoint
    state = json.loads((run / "state.json").read_text())
    assert state["iterations"] == 3 and state["wall_s"] >= float(rows[1]["wall_s"])


@pytest.mark.slow
def test_policy_flies_as_the_envs_residual_mode(run):
    """The adapter's thrust-mode actions reproduce, step for step, the env's own residual mode
    driven by the module's raw actions (two environments, one seed)."""
    policy = rllib_run.RLlibPolicy.load(run)
    assert isinstance(policy, Policy) and policy.action_mode == "residual"
    residual = cotransport_env.parallel_env("paper_robust", action_mode="residual")
    thrust = cotransport_env.parallel_env("paper_robust", action_mode="thrust")
    obs_r, _ = residual.reset(seed=11)
    obs_t, _ = thrust.reset(seed=11)
    moved = 0.0
    for _ in range(30):
        a = {k: policy.module_action(o) for k, o in obs_r.items()}
        moved = max(moved, max(np.abs(v).max() for v in a.values()))
        obs_r, *_ = residual.step(a)
        obs_t, *_ = thrust.step(policy.act(obs_t))
        for agent in obs_r:
            np.testing.assert_allclose(obs_t[agent], obs_r[agent], rtol=0, atol=1e-6)
    assert moved > 1e-3  # the module's residual is not zero, so the comparison means something
    rows = np.stack(list(obs_t.values()))
    np.testing.assert_array_equal(np.stack(list(policy.act(obs_t).values())), policy.act(rows))


def test_sweep_trials_are_ppo_residual_command_lines():
    from train import sweep
    from train.ppo import options as ppo_options

    args = sweep.parse_args(["--seeds", "4", "--learning-rate", "2e-4", "--total-timesteps", "64"])
    assert (args.seeds, args.learning_rate) == ([4], [2e-4])
    parsed = ppo_options.parse_args(sweep.trial_argv(args, 4, 2e-4, "somewhere"))
    assert (parsed.seed, parsed.learning_rate, parsed.total_timesteps, parsed.run_dir) == \
        (4, 2e-4, 64, "somewhere")
    with pytest.raises(UsageError, match="--learning-rate .*allowed: floats > 0"):
        sweep.parse_args(["--learning-rate", "0"])


@pytest.mark.slow
def test_sweep_two_trials_one_table(run, tmp_path):
    """Two trials (one seed, two learning rates) through Ray Tune; the table's numbers are
    those of each trial's own curve.csv."""
    from train import sweep

    rows = sweep.main(["--seeds", "0", "--learning-rate", "1e-3", "3e-4", "--config",
                       "paper_robust", "--total-timesteps", "256", "--out", str(tmp_path)])
    assert sorted(r["learning_rate"] for r in rows) == [3e-4, 1e-3]
    with open(tmp_path / "results.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 2 and (tmp_path / "table.txt").is_file()
    for r in table:
        curve = sweep.curve_summary(sweep.Path(r["run_dir"]) / "curve.csv")
        assert curve["timesteps"] >= 256
        assert float(r["rms_pos_final_m"]) == pytest.approx(curve["rms_pos_final_m"])
        args = json.loads((sweep.Path(r["run_dir"]) / "args.json").read_text())
        assert args["learning_rate"] == float(r["learning_rate"])


@pytest.mark.slow
def test_policy_runs_in_the_evaluation_suite(run):
    """The RLlib policy flies the suite's paired episodes beside the controller baseline."""
    from cotransport_env.control.distributed import DistributedWrenchController
    from train.evaluation.scoring import evaluate_suite
    from train.evaluation.suite import scenario_suite

    policies = {"controller": DistributedWrenchController.from_config,
                "rllib": lambda cfg: rllib_run.RLlibPolicy.load(run, cfg)}
    results, runs = evaluate_suite(scenario_suite(["paper_robust"], episodes=2), policies,
                                   steps=50, baselines=("controller",), progress=False)
    summary = results["paper_robust"]["summary"]
    assert set(summary) == {"controller", "rllib"}
    assert np.isfinite(summary["rllib"]["rms_pos"]["mean"])


@pytest.mark.slow
def test_evaluate_cli_flies_an_rllib_run(run, tmp_path):
    from train import evaluate

    results = evaluate.main(["--scenario", "paper_robust", "--policy", "controller", "--rllib",
                             f"ppo={run}", "--episodes", "2", "--steps", "50", "--out",
                             str(tmp_path), "--no-plots", "--no-progress-bar"])
    assert set(results["paper_robust"]["summary"]) == {"controller", "ppo"}
    meta = json.loads((tmp_path / "results.json").read_text())
    assert meta["models"]["ppo"]["path"].endswith("module_state.pkl")
    assert meta["args"]["rllib"] == [f"ppo={meta['models']['ppo']['path']}"]


def _eval_rllib(run_dir, out, capsys):
    from train import evaluate

    code = evaluate.cli(["--scenario", "paper_8quad", "--policy", "controller", "--rllib",
                         f"r={run_dir}", "--episodes", "1", "--steps", "5", "--no-plots",
                         "--no-progress-bar", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and str(run_dir) in err, err
    assert not out.exists()
    return err


def test_evaluate_checks_an_rllib_folder_before_ray(tmp_path, capsys):
    """--rllib r=DIR: the folder, its args.json and its checkpoint are checked first, each
    failure one line naming it, whether or not Ray is installed (issue 19 item 14)."""
    run_dir = tmp_path / "run"
    assert "no such run folder" in _eval_rllib(run_dir, tmp_path / "o", capsys)
    run_dir.mkdir()
    assert "args.json not found" in _eval_rllib(run_dir, tmp_path / "o", capsys)
    (run_dir / "args.json").write_text('{"config": "paper_8quad"}')
    assert "not the args.json of a train/rllib_ppo.py run" in _eval_rllib(
        run_dir, tmp_path / "o", capsys)
    (run_dir / "args.json").write_text('{"config": "paper_8quad", "action_mode": "thrust"}')
    assert "no RLlib checkpoint of policy 'shared'" in _eval_rllib(run_dir, tmp_path / "o",
                                                                    capsys)


def test_evaluate_without_ray_names_the_venv_and_extra(tmp_path, capsys):
    """A complete-looking run folder in an environment without Ray: one line saying which
    venv and extra it needs (docs/rllib.md's), not a ModuleNotFoundError."""
    if importlib.util.find_spec("ray") is not None:
        pytest.skip("Ray is installed here")
    run_dir = tmp_path / "run"
    rllib_run.module_dir(run_dir).mkdir(parents=True)
    (run_dir / "args.json").write_text('{"config": "paper_8quad", "action_mode": "thrust"}')
    err = _eval_rllib(run_dir, tmp_path / "o", capsys)
    assert f"the RLlib run {run_dir} needs Ray RLlib" in err
    assert rllib_options.RLLIB_SETUP in err
    assert ('python -m venv .venv-rllib && . .venv-rllib/bin/activate && pip install -c '
            'constraints-rllib.txt -e ".[rllib,train]"') in err
    page = (Path(__file__).resolve().parents[1] / "docs" / "rllib.md").read_text()
    assert 'pip install -c constraints-rllib.txt -e ".[rllib,train]"' in page
    assert "python -m venv .venv-rllib" in page
