"""Training and evaluation entry points: smoke run, resume, Ctrl-C, atomic checkpoints."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from cotransport_env.files import atomic_write
from cotransport_env.metrics import t_interval
from train import evaluate, ppo_residual
from train.ppo import run as ppo_run

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--teacher", "none", "--saturation-gated", "--residual-scale", "0.1",  # session 12's
         "--config", "hard", "--mixture", "none", "--num-envs", "2", "--n-steps", "64",
         "--batch-size", "256", "--n-epochs", "2",
         "--eval-freq", "2000", "--eval-episodes", "1", "--eval-steps", "40",
         "--no-progress-bar"]


def _state(run):
    return json.loads((run / "state.json").read_text())


def test_smoke_train_resume_evaluate(tmp_path):
    run = tmp_path / "run"
    ppo_residual.main(["--total-timesteps", "3000", "--run-dir", str(run)] + SMALL)
    for name in ("last.zip", "best.zip", "best.npz", "vecnormalize.npz", "config.yaml",
                 "curve.csv"):
        assert (run / name).exists(), name
    first = _state(run)["num_timesteps"]
    assert first >= 3000
    ppo_residual.main(["--resume", str(run), "--total-timesteps", "6000", "--no-progress-bar"])
    state = _state(run)
    assert state["num_timesteps"] >= 6000 > first and state["resumes"] == 1
    out = tmp_path / "eval"
    res = evaluate.main(["--model", str(run / "last.zip"), "--scenario", "paper_robust",
                         "--episodes", "2", "--steps", "40", "--out", str(out), "--no-gif"])
    summary = res["paper_robust"]["summary"]
    assert set(summary) == {"controller", "residual", "integral", "integral_tuned", "observer",
                            "centralised", "centralised_pd", "centralised_observer"}
    # default: all, the upper rows too
    assert set(res["paper_robust"]["gap_closed"]) == {"residual"}
    assert (out / "results.csv").exists() and (out / "results.json").exists()
    assert "rms_pos" in (out / "table.txt").read_text()


def test_ctrl_c_saves_last_and_exits_130(tmp_path, monkeypatch):
    from stable_baselines3.common.callbacks import BaseCallback

    class Interrupt(BaseCallback):
        def _on_step(self):
            if self.num_timesteps >= 1500:
                raise KeyboardInterrupt
            return True

    monkeypatch.setattr(ppo_run, "validation_callback", lambda *a: Interrupt())
    run = tmp_path / "run"
    with pytest.raises(SystemExit) as stop:
        ppo_residual.main(["--total-timesteps", "100000", "--run-dir", str(run)] + SMALL)
    assert stop.value.code == 130
    assert 1500 <= _state(run)["num_timesteps"] < 100000
    assert (run / "last.zip").exists()


def test_interrupted_save_keeps_the_previous_checkpoint(tmp_path):
    from stable_baselines3 import PPO

    run = tmp_path / "run"
    ppo_residual.main(["--total-timesteps", "500", "--run-dir", str(run)] + SMALL)
    path = run / "last.zip"
    before = path.read_bytes()

    def broken(f):
        f.write(before[: len(before) // 2])  # partial bytes, then the crash
        raise OSError("disk went away")

    with pytest.raises(OSError):
        atomic_write(path, broken)
    assert path.read_bytes() == before
    assert not [p for p in run.iterdir() if p.name.endswith(".tmp")]
    PPO.load(str(path), device="cpu")


def test_confidence_interval():
    m, lo, hi = t_interval(np.array([1.0, 2.0, 3.0, 4.0]))
    assert m == 2.5 and lo < m < hi and np.isclose(hi - m, 3.182446 * np.std([1, 2, 3, 4],
                                                                              ddof=1) / 2)


def test_controller_only_evaluation_needs_no_torch(tmp_path):
    code = ("import sys; from train import evaluate; "
            f"evaluate.main(['--method', 'controller', '--method', 'integral', '--episodes', "
            f"'2', '--steps', '30', '--scenario', 'hard', '--out', r'{tmp_path}', '--no-gif']);"
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, capture_output=True)
