"""The training CLIs: help texts from the field comments, list flags, validation count and the
progress bar's total, through argparse and SB3's own ProgressBarCallback."""

import csv

import pytest

pytest.importorskip("stable_baselines3")

from train import ppo_residual
from train.common import dataclass_parser
from train.evaluation import options as eval_options
from train.ppo import options as ppo_options


def test_help_shows_every_flag_with_its_description_and_default():
    text = dataclass_parser(ppo_options.Args, "x").format_help()
    flat = " ".join(text.split())
    assert "--num-envs NUM_ENVS environment copies (x N robots = SB3 sub-envs) of --config; " \
        "with a --mixture its copies instead (then unused) (default: 16)" in flat
    assert "--use-sde, --no-use-sde gSDE: exploration noise held" in flat
    assert "(default: True)" in flat and "(default: 200000)" in flat
    assert "output folder (default runs/<config>_s<seed>_<time>)" in flat


def test_list_flags_take_several_values_and_repeat():
    args = eval_options.parse_args(["--scenario", "hard", "paper_8quad", "--scenario",
                                    "paper_robust", "--method", "controller"])
    assert args.scenario == ["hard", "paper_8quad", "paper_robust"]
    assert args.method == ["controller"]
    with pytest.raises(SystemExit):
        eval_options.parse_args(["--scenario"])


def test_short_run_validates_each_update_and_the_bar_ends_at_its_total(tmp_path, monkeypatch):
    """3000 robot-steps in rollouts of 64 steps x 2 copies x 8 robots = 1024: SB3 runs 3
    rollouts (3072 steps), so the bar's total is 3072, and every policy (start, after each
    of the 3 updates) is validated once."""
    from stable_baselines3.common import callbacks

    seen = {}
    end = callbacks.ProgressBarCallback._on_training_end

    def record_end(self):
        seen["total"], seen["n"] = self.pbar.total, self.pbar.n
        end(self)

    monkeypatch.setattr(callbacks.ProgressBarCallback, "_on_training_end", record_end)
    run = tmp_path / "run"
    ppo_residual.main(["--total-timesteps", "3000", "--run-dir", str(run), "--config", "hard",
                       "--mixture", "none", "--num-envs", "2",
                       "--n-steps", "64", "--batch-size", "256", "--n-epochs", "1",
                       "--eval-episodes", "1", "--eval-steps", "20", "--progress-bar",
                       "--teacher", "none", "--saturation-gated", "--residual-scale", "0.1"])
    assert seen == {"total": 3072, "n": 3072}
    with (run / "curve.csv").open() as f:
        steps = [int(row["timesteps"]) for row in csv.DictReader(f)]
    assert len(steps) == 4 and steps[-1] == 3072 and len(set(steps)) == 4
