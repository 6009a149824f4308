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


def _check_result(run, capsys):
    last = capsys.readouterr().out.strip().splitlines()[-1]
    state = json.loads((run / "state.json").read_text())
    assert last.startswith(f"result: {run / 'best.zip'} is ")
    assert (" is its start (the zero residual)" in last) == (state["result"]["file"] == "start")
    source = run / f"{state['result']['file']}.npz"
    assert (run / "best.npz").read_bytes() == source.read_bytes()
    on_disk = sorted(p.name for p in run.glob("candidate_*"))
    assert on_disk == sorted(f"candidate_{s}{x}" for s, _ in state["candidates"]
                             for x in (".npz", ".zip"))
    assert len(state["candidates"]) <= ppo_recipe.CANDIDATES
    assert state.get("confirm_flights", 0) == 2 * len(state.get("confirmed", {}))
    return state


def test_a_run_ends_with_its_result_line(tmp_path, capsys):
    """The command's last line is the result, and state.json records the same choice; the
    candidate files on disk are those state.json lists; resumed, the run settles again and
    flies only the candidates it has not flown (2 confirmation episodes each)."""
    run = tmp_path / "run"
    options = ["--run-dir", str(run), "--config", "hard",
               "--mixture", "none", "--num-envs", "2", "--n-steps", "64",
               "--batch-size", "256", "--n-epochs", "1", "--eval-freq", "640",
               "--eval-episodes", "1", "--confirm-episodes", "2", "--eval-steps",
               "30", "--no-progress-bar", "--init", "none", "--base", "controller",
               "--teacher", "none", "--critic-warmup", "0", "--learning-rate", "0.01"]
    ppo_residual.main(["--total-timesteps", "2000"] + options)
    first = _check_result(run, capsys)
    ppo_residual.main(["--total-timesteps", "3500", "--resume", str(run), "--no-progress-bar"])
    again = _check_result(run, capsys)
    assert set(first.get("confirmed", {})) <= set(again.get("confirmed", {}))
    assert again["result"].get("tests", 0) >= first["result"].get("tests", 0)


class _ByFile:
    """Confirmation flights whose errors depend on the policy file flown (``load_actor`` is
    patched to return the path): ``runs[stem]``; counts the flights of each file."""

    def __init__(self, runs):
        first = next(iter(runs.values()))
        self.cfgs, self.confirmation = (None,) * len(first), list(range(len(first[0]["rms_pos"])))
        self.runs, self.flown = runs, []

    def fly(self, actor, seeds):
        assert seeds == self.confirmation
        self.flown.append(actor.stem)
        return [SimpleNamespace(metrics=lambda r=r: r) for r in self.runs[actor.stem]]


def _candidate_run(tmp_path, monkeypatch, steps):
    run = _run_dir(tmp_path, monkeypatch)
    for step in steps:
        for suffix in (".zip", ".npz"):
            name = ppo_callbacks.candidate_name(step) + suffix
            (run / name).write_bytes(name.encode())
    return run


def _level(gains, level):
    g = np.asarray(gains, float)
    h = stats.t.ppf(0.5 + level / 2, len(g) - 1) * np.std(g, ddof=1) / np.sqrt(len(g))
    return g.mean() - h


# by hand (scipy, 16 episodes): lower ends at 95 / 97.5 / 98.3 % (one, two, three tests):
# [0.02, 0.06] x 8 +0.029 / +0.027 / +0.026; [0.0, 0.05] x 8 +0.011 / +0.009 / +0.008;
# [0.045, -0.035] x 8 -0.017 / -0.021 / -0.023; [0.02, -0.005] x 8 +0.0006 / -0.0005 / -0.0012.
PROVEN, SMALLER, UNPROVEN, MARGINAL = [0.02, 0.06] * 8, [0.0, 0.05] * 8, [0.045, -0.035] * 8, \
    [0.02, -0.005] * 8


def test_the_by_hand_levels():
    assert _level(PROVEN, 1 - 0.05 / 3) > 0 and _level(SMALLER, 1 - 0.05 / 3) > 0
    assert _level(UNPROVEN, 0.95) < 0
    assert _level(MARGINAL, 0.95) > 0 > _level(MARGINAL, 0.975)


def test_the_leader_unproven_and_the_runner_up_proven_keeps_the_runner_up(tmp_path,
                                                                         monkeypatch):
    """Session 12's seed 1, scripted: the best validation score (at 3.45 M) is not proven on
    the fresh episodes, the runner-up (2.08 M) is; best.zip is the runner-up's, the line names
    it with its interval at the Bonferroni level of the three confirmed updates (98.3 %), and
    the flights are counted (3 x 16)."""
    steps = [3450000, 2080256, 4040000]
    run = _candidate_run(tmp_path, monkeypatch, steps)
    start = _start(2, 8)
    state = {"start_step": 215, "leader_step": 3450000, "start_confirm": start,
             "candidates": [[3450000, -0.0148], [2080256, -0.0066], [4040000, -0.0050]]}
    flights = _ByFile({"candidate_3450000": _runs(start, UNPROVEN),
                       "candidate_2080256": _runs(start, PROVEN),
                       "candidate_4040000": _runs(start, UNPROVEN)})
    line = ppo_callbacks.settle_result(run, state, flights, None)
    for suffix in (".zip", ".npz"):
        assert (run / f"best{suffix}").read_bytes() == f"candidate_2080256{suffix}".encode()
    mean, lo, hi, _ = ppo_recipe.paired_gain(_runs(start, PROVEN), start, 1 - 0.05 / 3)
    np.testing.assert_allclose(lo, _level(PROVEN, 1 - 0.05 / 3), rtol=1e-9)
    assert line.startswith(f"result: {run / 'best.zip'} is the update at 2080256 robot-steps: "
                           f"it beats its start (the zero residual) by {mean:+.4f} [{lo:+.4f}, "
                           f"{hi:+.4f}]")
    assert "98.3 % t interval" in line and "hold together at 95 %" in line
    assert "48 confirmation flights" in line
    assert sorted(flights.flown) == sorted(f"candidate_{s}" for s in steps)
    assert state["result"]["file"] == "candidate_2080256" and state["confirm_flights"] == 48
    assert state["result"]["tests"] == 3


def test_of_two_proven_the_larger_gain_is_kept(tmp_path, monkeypatch):
    run = _candidate_run(tmp_path, monkeypatch, [10, 20])
    start = _start(2, 8)
    state = {"start_step": 1, "leader_step": 10, "start_confirm": start,
             "candidates": [[10, -0.02], [20, -0.01]]}
    flights = _ByFile({"candidate_10": _runs(start, SMALLER), "candidate_20": _runs(start, PROVEN)})
    ppo_callbacks.settle_result(run, state, flights, None)
    assert (run / "best.npz").read_bytes() == b"candidate_20.npz"


def test_all_candidates_unproven_keeps_the_start(tmp_path, monkeypatch):
    """Neither candidate is proven; one would be at 95 % alone (MARGINAL) and is not at the
    level of two tests: best.zip is the start, the line gives the leader's figures."""
    run = _candidate_run(tmp_path, monkeypatch, [10, 20])
    start = _start(2, 8)
    state = {"start_step": 1, "leader_step": 10, "start_confirm": start,
             "candidates": [[10, -0.02], [20, -0.01]]}
    flights = _ByFile({"candidate_10": _runs(start, UNPROVEN),
                       "candidate_20": _runs(start, MARGINAL)})
    assert ppo_recipe.beats_start(_runs(start, MARGINAL), start)  # alone, at 95 %
    line = ppo_callbacks.settle_result(run, state, flights, "w.npz")
    assert (run / "best.zip").read_bytes() == b"start.zip"
    assert (run / "best.npz").read_bytes() == b"start.npz"
    mean, lo, hi, _ = ppo_recipe.paired_gain(_runs(start, UNPROVEN), start, 1 - 0.05 / 2)
    assert line.startswith(f"result: {run / 'best.zip'} is its start (w.npz): the best-scoring "
                           f"update (at 10 robot-steps) differs from it by {mean:+.4f} "
                           f"[{lo:+.4f}, {hi:+.4f}]")
    assert "within the validation noise" in line and "at 20: " in line
    assert state["result"]["file"] == "start" and state["result"]["step"] is None


def test_a_resumed_run_keeps_its_proven_update_and_counts_every_test(tmp_path, monkeypatch):
    """Settled (update 10 proven), resumed, and settled again with two new unproven
    candidates that pushed 10 out of the candidates (its files gone): best.zip stays update
    10's, proven now at the level of three tests; 10 is not flown again (its errors are kept)
    and the flights add up to 3 x 16."""
    run = _candidate_run(tmp_path, monkeypatch, [10])
    start = _start(2, 8)
    state = {"start_step": 1, "leader_step": 10, "start_confirm": start,
             "candidates": [[10, -0.01]]}
    runs = {"candidate_10": _runs(start, PROVEN), "candidate_30": _runs(start, UNPROVEN),
            "candidate_40": _runs(start, UNPROVEN)}
    flights = _ByFile(runs)
    ppo_callbacks.settle_result(run, state, flights, None)
    assert (run / "best.npz").read_bytes() == b"candidate_10.npz"
    state = json.loads(json.dumps(state))  # as state.json keeps it
    for suffix in (".zip", ".npz"):
        (run / f"candidate_10{suffix}").unlink()
        for step in (30, 40):
            (run / f"candidate_{step}{suffix}").write_bytes(f"candidate_{step}{suffix}".encode())
    state.update(leader_step=30, candidates=[[30, -0.03], [40, -0.02]])
    flights.flown.clear()
    line = ppo_callbacks.settle_result(run, state, flights, None)
    assert sorted(flights.flown) == ["candidate_30", "candidate_40"]
    assert (run / "best.npz").read_bytes() == b"candidate_10.npz"
    assert line.startswith(f"result: {run / 'best.zip'} is the update at 10 robot-steps")
    assert state["result"]["tests"] == 3 and state["confirm_flights"] == 48
    mean, lo, hi, _ = ppo_recipe.paired_gain(_runs(start, PROVEN), start, 1 - 0.05 / 3)
    assert f"{mean:+.4f} [{lo:+.4f}, {hi:+.4f}]" in line


def test_rank_candidates_keeps_the_best_three_above_the_start():
    ranked = []
    for step, score in [(1, -0.01), (2, 0.02), (3, -0.03), (4, -0.02), (5, -0.01), (6, -0.04),
                        (7, -0.02)]:
        ranked = ppo_recipe.rank_candidates(ranked, step, score, start_score=0.0)
    assert ranked == [[6, -0.04], [3, -0.03], [4, -0.02]]  # 7 ties 4, the earlier stays
    assert ppo_recipe.rank_candidates([], 9, 0.0, 0.0) == []  # equal to the start: not one
    assert ppo_recipe.family_confidence(0.95, 3) == pytest.approx(1 - 0.05 / 3)


def test_stale_candidate_files_are_removed(tmp_path):
    for name in ("candidate_5.zip", "candidate_5.npz", "candidate_7.npz", "start.zip"):
        (tmp_path / name).write_bytes(b"x")
    ppo_callbacks.remove_stale_candidates(tmp_path, {"candidates": [[5, -0.1]]})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["candidate_5.npz", "candidate_5.zip",
                                                          "start.zip"]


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
