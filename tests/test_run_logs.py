"""One logging and override convention for the trainers (issue 22 item 3): the TensorBoard
scalars of ``train.runs.scalars`` under ``<run-dir>/tb``, read back with TensorBoard's own reader
and checked against the run's ``curve.csv`` and an independent flight; ``--override
key=value`` on every trainer and on the evaluation."""

import csv
import json

import numpy as np
import pytest

from baselines import DistributedWrenchController
from cotransport_env.config import load_config
from cotransport_env.rollout import run_episodes
from train.common import VALIDATION_SEED
from train.runs.scalars import TAGS

PLAIN = ["--mixture", "none", "--base", "controller", "--init", "none", "--actor-layers", "0",
         "--reward", "env", "--no-team-scaled", "--no-margin-clipped", "--features", "own",
         "--no-saturation-gated", "--teacher", "none", "--residual-scale", "0.1"]
"""``train/ppo_residual.py``'s plain recipe: the residual on the controller alone, zero start."""

pytest.importorskip("torch")
pytest.importorskip("tensorboard")


def read_scalars(run_dir) -> dict[str, list[tuple[int, float]]]:
    """``{tag: [(step, value), ...]}`` of the event files directly in ``<run_dir>/tb``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / "tb"))
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


def curve(run_dir) -> list[dict]:
    with (run_dir / "curve.csv").open() as f:
        return list(csv.DictReader(f))


def test_returns_are_the_parallel_envs_summed_rewards():
    """``Episodes.returns`` (the ``validation/return`` scalar) against the PettingZoo env's
    own rewards for the same seed and policy (the team reward: every agent's is the same)."""
    import cotransport_env

    cfg = load_config("paper_robust")
    ep = run_episodes(cfg, DistributedWrenchController.from_config(cfg), [7, 8], steps=30)
    for k, seed in enumerate((7, 8)):
        env = cotransport_env.parallel_env("paper_robust", max_steps=30)
        ctrl = DistributedWrenchController.from_env(env)
        obs, _ = env.reset(seed=seed)
        total = 0.0
        while env.agents:
            obs, rewards, *_ = env.step(ctrl.act(obs))
            total += rewards["quad_0"]
        assert ep.returns[k] == pytest.approx(total, rel=1e-9, abs=1e-9)


@pytest.mark.slow
def test_ppo_writes_the_scalars_of_its_curve(tmp_path, capsys):
    """3000 robot-steps in rollouts of 64 x 2 copies x 8 robots: the rounding is printed; the
    scalars are at the curve's steps with its RMS; the first validation (before any update,
    the zero residual) is the controller's own flight."""
    pytest.importorskip("stable_baselines3")
    from train import ppo_residual

    run = tmp_path / "run"
    ppo_residual.main(["--config", "paper_robust", "--total-timesteps", "3000", "--run-dir",
                       str(run), "--num-envs", "2", "--n-steps", "64", "--batch-size", "256",
                       "--n-epochs", "1", "--eval-episodes", "1", "--eval-steps", "20",
                       "--no-progress-bar", "--override", "payload.mass=2.1"] + PLAIN)
    out = capsys.readouterr().out
    assert ("--total-timesteps 3000 robot-steps: 3 rollouts of 1024 robot-steps (64 control "
            "steps x 16 robots)") in out and "3072 robot-steps in total" in out
    logged = read_scalars(run)
    assert set(TAGS) <= set(logged)
    rows = curve(run)
    assert [s for s, _ in logged["validation/rms_whole_m"]] == [int(r["timesteps"]) for r in rows]
    np.testing.assert_allclose([v for _, v in logged["validation/rms_whole_m"]],
                               [float(r["rms_pos_residual_m"]) for r in rows], atol=1e-6)
    cfg = load_config("paper_robust", **{"payload.mass": 2.1})
    alone = run_episodes(cfg, DistributedWrenchController.from_config(cfg), [VALIDATION_SEED],
                         steps=20)
    first = {t: logged[t][0][1] for t in TAGS}
    assert first["validation/rms_whole_m"] == pytest.approx(alone.rms_pos[0], rel=1e-5)
    assert first["validation/rms_steady_m"] == pytest.approx(
        alone.metrics()["ss_rms_pos"][0], rel=1e-5)
    assert first["validation/success"] == 1.0
    assert first["validation/return"] == pytest.approx(alone.returns[0], rel=1e-5)
    assert json.loads((run / "args.json").read_text())["override"] == ["payload.mass=2.1"]


@pytest.mark.parametrize("algo", ["ippo", "mappo"])
def test_ippo_and_mappo_write_the_scalars_of_their_curve(algo, tmp_path, capsys):
    import importlib

    script = importlib.import_module(f"train.{algo}")
    run = tmp_path / "run"
    script.main(["--config", "paper_8quad", "--num-envs", "2", "--n-steps", "16",
                 "--update-epochs", "1", "--eval-episodes", "1", "--eval-steps", "20",
                 "--no-progress-bar", "--total-timesteps", "300", "--eval-freq", "256",
                 "--run-dir", str(run)])
    assert ("--total-timesteps 300 robot-steps: 2 rollouts of 256 robot-steps (16 control "
            "steps x 16 robots)") in capsys.readouterr().out
    logged = read_scalars(run)
    assert set(TAGS) <= set(logged)
    rows = curve(run)
    assert [s for s, _ in logged["validation/rms_whole_m"]] == [256, 512]
    np.testing.assert_allclose([v for _, v in logged["validation/rms_whole_m"]],
                               [float(r["rms_pos_residual_m"]) for r in rows], atol=1e-6)
    for _, v in logged["validation/success"]:
        assert v in (0.0, 1.0)


def test_ars_writes_the_scalars_at_each_validation(tmp_path):
    from train import ars_residual

    run = tmp_path / "run"
    ars_residual.main(["--iterations", "2", "--directions", "2", "--top", "1", "--scenarios",
                       "1", "--episodes", "1", "--validate-every", "1",
                       "--validation-episodes", "1", "--steps", "20", "--run-dir", str(run),
                       "--override", "disturbances.gust_std=0.0"])
    logged = read_scalars(run)
    assert set(TAGS) <= set(logged)
    assert [s for s, _ in logged["validation/rms_whole_m"]] == [1, 2]
    for tag in TAGS:
        assert all(np.isfinite(v) for _, v in logged[tag])
    assert all(0 < v < 0.2 for _, v in logged["validation/rms_whole_m"])


def test_evaluate_applies_overrides_to_every_cell(capsys, tmp_path):
    from train import evaluate
    from train.evaluation import options as eval_options
    from train.evaluation import run as eval_run

    args = eval_options.parse_args(["--scenario", "paper_8quad", "paper_robust", "--policy",
                                "controller", "--override", "payload.mass=1.8",
                                "--override", "num_quadrotors=12"])
    suites, *_ = eval_run.prepare(args)
    for cell in suites[0].cells:
        cfg = cell.config()
        assert cfg.payload.mass == 1.8 and cfg.attachments.num_quadrotors == 12
    code = evaluate.cli(["--scenario", "paper_8quad", "--policy", "controller", "--override",
                         "payload.nope=1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "payload.nope" in err, err


def test_ars_applies_overrides_to_every_scenario_and_cell():
    from train.ars import options as ars_options
    from train.common import parse_overrides
    from train.runs.scenario_mix import load_mixture

    args = ars_options.parse_args(["--override", "payload.mass=1.8"])
    mixture = load_mixture(args.mixture).with_overrides(parse_overrides(args.override))
    assert len(mixture.configs) > 1 and mixture.validation
    assert {c.payload.mass for c in mixture.configs + mixture.validation} == {1.8}
    assert {c.env.action_mode for c in mixture.configs} == {"thrust"}  # the rest is kept


def test_ppo_applies_overrides_to_every_scenario_and_cell():
    """The default recipe trains on a mixture: ``--override`` reaches its every entry and
    validation cell (not only ``--config``, the first cell)."""
    from train.ppo import options as ppo_options
    from train.ppo import run as ppo_run

    args = ppo_options.parse_args(["--override", "payload.mass=1.8"])
    mixture = ppo_run.run_mixture(args)
    assert len(mixture.configs) > 1 and mixture.validation
    assert {c.payload.mass for c in mixture.configs + mixture.validation} == {1.8}
    assert ppo_run.run_mixture(ppo_options.parse_args(["--mixture", "none"])) is None


def test_rllib_env_config_carries_overrides():
    import cotransport_env
    from train.rllib import options as rllib_options
    from train.rllib.run import env_config, run_config

    args = rllib_options.parse_args(["--override", "payload.mass=1.8", "--override",
                                 "num_quadrotors=12"])
    env = cotransport_env.parallel_env(**env_config(args))
    assert len(env.possible_agents) == 12
    assert run_config(args).payload.mass == 1.8
