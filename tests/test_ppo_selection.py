"""How train/ppo_residual.py chooses its result (train.ppo.callbacks.settle_result): the
leader, chosen on the validation episodes, replaces the start only if it beats the start on
fresh episodes beyond their noise; the run's last line says which and by how much."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

pytest.importorskip("stable_baselines3")

from train import ppo_residual
from train.ppo import callbacks as ppo_callbacks
from train.ppo import recipe as ppo_recipe


def _runs(start, gains):
    """Per cell the errors of a candidate whose per-episode relative score against ``start``
    is ``gains`` (both RMS scaled by exp(-gain), so the score is exactly the gain)."""
    g = np.asarray(gains, float).reshape(len(start), -1)
    return [{k: np.asarray(s[k]) * np.exp(-gi) for k in ("rms_pos", "ss_rms_pos")}
            for s, gi in zip(start, g, strict=True)]


def _start(cells, episodes, seed=0):
    rng = np.random.default_rng(seed)
    return [{"rms_pos": rng.uniform(0.02, 0.07, episodes).tolist(),
             "ss_rms_pos": rng.uniform(0.002, 0.06, episodes).tolist()} for _ in range(cells)]


def test_paired_gain_is_the_t_interval_of_the_log_ratios_by_hand():
    """Scores 0.02 and 0.06 alternating over 16 episodes (2 cells x 8): mean 0.04, sample std
    0.0207, half-width t(0.975, 15) std / 4, from scipy here."""
    gains = [0.02, 0.06] * 8
    start = _start(2, 8)
    mean, lo, hi, n = ppo_recipe.paired_gain(_runs(start, gains), start)
    h = stats.t.ppf(0.975, 15) * np.std(gains, ddof=1) / 4
    assert n == 16
    np.testing.assert_allclose([mean, lo, hi], [0.04, 0.04 - h, 0.04 + h], rtol=1e-9)


def test_a_real_gain_that_four_episodes_cannot_show_is_kept_on_sixteen():
    """The issue's case: a gain of 4 % (of the size of the from-scratch run's 2.6 mm of 66)
    with an episode spread of 5 %.  Four episodes (the choosing ones) cannot prove it: the
    lower end is 0.04 - 3.18 x 0.055 / 2 < 0; sixteen fresh ones with the same spread do."""
    pattern = [0.10, -0.02, 0.08, 0.0]
    start4, start16 = _start(1, 4), _start(1, 16, seed=1)
    assert not ppo_recipe.beats_start(_runs(start4, pattern), start4)
    assert ppo_recipe.beats_start(_runs(start16, pattern * 4), start16)


def test_choosing_and_proving_on_the_same_episodes_keeps_noise():
    """The winner's curse, simulated: 30 checkpoints whose true gain is zero, each scored on
    its 4 x 8 choosing episodes with 5 % noise per episode.  Asking "beats the start?" of
    every checkpoint that sets a new best on those episodes (the rule before issue 29) keeps
    noise in most runs; asking it once, of the leader, on 16 x 8 fresh episodes keeps it at
    about the test's one-sided level (2.5 %)."""
    rng = np.random.default_rng(7)
    start, fresh = _start(8, 4), _start(8, 16, seed=2)
    kept_old = kept_new = 0
    runs = 200
    for _ in range(runs):
        scores = rng.normal(0.0, 0.05, (30, 32))
        best, old = -np.inf, False
        for s in scores:
            if s.mean() > best:
                best = s.mean()
                old |= ppo_recipe.beats_start(_runs(start, s), start)
        kept_old += old
        kept_new += ppo_recipe.beats_start(_runs(fresh, rng.normal(0.0, 0.05, 128)), fresh)
    assert kept_old / runs > 0.2
    assert kept_new / runs < 0.06


class _Flights:
    """Stands in for ``train.ppo.callbacks.Flights``: the confirmation flights give ``runs``."""

    def __init__(self, runs):
        self.cfgs, self.confirmation = (None,) * len(runs), list(range(len(runs[0]["rms_pos"])))
        self.runs = runs

    def fly(self, actor, seeds):
        assert seeds == self.confirmation
        return [SimpleNamespace(metrics=lambda r=r: r) for r in self.runs]


def _run_dir(tmp_path, monkeypatch):
    for name in ppo_callbacks.RESULT_FILES:
        (tmp_path / name).write_bytes(name.encode())
    (tmp_path / "best.zip").write_bytes(b"start.zip")
    monkeypatch.setattr(ppo_callbacks, "load_actor", lambda path: path)
    return tmp_path


@pytest.mark.parametrize("gains, proven", [([0.02, 0.06] * 8, True),
                                           ([0.05, -0.05] * 8, False),
                                           ([0.10, -0.06] * 8, False)])  # mean > 0 > lo
def test_settle_result_keeps_the_leader_only_if_fresh_episodes_prove_it(
        tmp_path, monkeypatch, gains, proven):
    """best.zip and best.npz become the leader's bytes when the fresh episodes' interval lies
    above zero, else the start's; the line names best.zip, the leader's step and the interval
    of paired_gain (computed by hand above)."""
    run = _run_dir(tmp_path, monkeypatch)
    start = _start(2, 8)
    state = {"start_step": 215, "leader_step": 400545, "start_confirm": start}
    line = ppo_callbacks.settle_result(run, state, _Flights(_runs(start, gains)), "w.npz")
    source = "leader" if proven else "start"
    for suffix in (".zip", ".npz"):
        assert (run / f"best{suffix}").read_bytes() == f"{source}{suffix}".encode()
    mean, lo, hi, _ = ppo_recipe.paired_gain(_runs(start, gains), start)
    assert line.startswith(f"result: {run / 'best.zip'} is ")
    assert f"{mean:+.4f} [{lo:+.4f}, {hi:+.4f}]" in line and "400545" in line
    assert ("beats its start (w.npz)" in line) == proven
    assert ("within the validation noise" in line) != proven
    assert state["result"]["file"] == source and state["result"]["episodes"] == 16


def test_settle_result_of_a_run_whose_leader_is_its_start(tmp_path, monkeypatch):
    run = _run_dir(tmp_path, monkeypatch)
    state = {"start_step": 215, "leader_step": 215}
    line = ppo_callbacks.settle_result(run, state, None, None)
    assert line == f"result: {run / 'best.zip'} is its start (the zero residual): no update " \
        "scored above it on the validation episodes"
    assert (run / "best.zip").read_bytes() == b"start.zip"


def test_a_run_ends_with_its_result_line(tmp_path, capsys):
    """The command's last line is the result, and state.json records the same choice."""
    run = tmp_path / "run"
    ppo_residual.main(["--total-timesteps", "2000", "--run-dir", str(run), "--config", "hard",
                       "--mixture", "none", "--num-envs", "2", "--n-steps", "64",
                       "--batch-size", "256", "--n-epochs", "1", "--eval-freq", "1000",
                       "--eval-episodes", "1", "--confirm-episodes", "2", "--eval-steps",
                       "30", "--no-progress-bar", "--init", "none", "--base", "controller",
                       "--teacher", "none",
                       "--critic-warmup", "0", "--learning-rate", "0.01"])
    last = capsys.readouterr().out.strip().splitlines()[-1]
    state = json.loads((run / "state.json").read_text())
    assert last.startswith(f"result: {run / 'best.zip'} is ")
    assert (" is its start (the zero residual)" in last) == (state["result"]["file"] == "start")
    source = run / f"{state['result']['file']}.npz"
    assert (run / "best.npz").read_bytes() == source.read_bytes()


def test_one_episode_proves_no_gain():
    """A single paired episode has no spread, so its t interval is the point itself (lower
    end = the score): however large, it proves nothing; two episodes of equal gain do."""
    start = _start(1, 1)
    mean, lo, hi, n = ppo_recipe.paired_gain(_runs(start, [0.5]), start)
    assert n == 1 and lo > 0.0
    assert not ppo_recipe.proves_gain(lo, n)
    assert not ppo_recipe.beats_start(_runs(start, [0.5]), start)
    start2 = _start(1, 2)
    assert ppo_recipe.beats_start(_runs(start2, [0.5, 0.5]), start2)
