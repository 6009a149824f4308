"""train/ars_residual.py: the ARS update, the score, the batched population and the run folder."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from baselines.integral import IntegralWrenchController
from baselines.residual import FEATURE_DIM, ResidualPolicy
from cotransport_env.config import load_config
from cotransport_env.rollout import run_episodes
from train import ars_residual
from train.ars import run as ars
from train.common import UsageError
from train.tune_integral import load_gains


def test_ars_step_by_hand():
    theta = np.zeros(2)
    deltas = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    r_plus, r_minus = np.array([3.0, 0.0, 1.0]), np.array([1.0, 2.0, 0.0])
    # top 2 by max(r+, r-): direction 0 (3) and direction 1 (2); returns 3, 0, 1, 2 -> std
    spread = np.std([3.0, 0.0, 1.0, 2.0])
    expected = 0.5 / (2 * spread) * ((3 - 1) * deltas[0] + (0 - 2) * deltas[1])
    np.testing.assert_allclose(ars.ars_step(theta, deltas, r_plus, r_minus, 2, 0.5), expected)
    flat = np.ones(3)
    np.testing.assert_array_equal(ars.ars_step(theta, deltas, flat, flat, 2, 0.5), theta)


def test_ars_step_climbs_a_quadratic():
    target = np.array([[0.3, -0.2, 0.5], [0.1, 0.0, -0.4]])
    reward = lambda th: -np.sum((th - target) ** 2)  # noqa: E731
    theta, rng = np.zeros_like(target), np.random.default_rng(0)
    for _ in range(300):
        d = rng.standard_normal((8,) + theta.shape)
        rp = np.array([reward(theta + 0.05 * x) for x in d])
        rm = np.array([reward(theta - 0.05 * x) for x in d])
        theta = ars.ars_step(theta, d, rp, rm, 4, 0.02)
    assert np.abs(theta - target).max() < 0.03


def test_relative_score_by_hand():
    base = np.array([0.02, 0.02, 0.02])
    whole = np.array([0.02, 0.02 * np.e, np.nan])
    ss = np.array([0.02, 0.02, 0.01])
    np.testing.assert_allclose(ars.relative_score(whole, ss, base, base),
                               [0.0, -0.5, -ars.TERMINATION_PENALTY])


def test_loss_aversion_weighs_only_the_episodes_worse_than_the_base():
    base = np.array([0.02, 0.02, 0.02])
    whole = np.array([0.02 / np.e, 0.02 * np.e, np.nan])
    ss = base.copy()
    np.testing.assert_allclose(ars.relative_score(whole, ss, base, base, loss_aversion=2.0),
                               [0.5, -1.5, -3 * ars.TERMINATION_PENALTY])


def test_population_equals_members_flown_alone():
    """The batched population (one task, members side by side) against each member flown in
    its own task with its own policy: the same per-episode errors."""
    cfg = load_config("paper_robust", **{"attachments.num_quadrotors": 6})
    rng = np.random.default_rng(1)
    weights = 0.3 * rng.standard_normal((3, 4, FEATURE_DIM))
    seeds, steps, gains = [1_000_003, 1_000_004], 60, load_gains()
    whole, ss = ars.episode_scores(weights, cfg, gains, seeds, steps)
    for p, w in enumerate(weights):
        alone = ResidualPolicy(lambda x, w=w: x @ w.T, cfg, base=gains, features="own",
                               team_scaled=True, margin_clipped=True)
        m = run_episodes(cfg, alone, seeds, steps).metrics()
        np.testing.assert_allclose(whole[p], m["rms_pos"], rtol=1e-12)
        np.testing.assert_allclose(ss[p], m["ss_rms_pos"], rtol=1e-12)
    assert not np.allclose(whole[0], whole[1])  # the members do differ


def test_zip_round_trip(tmp_path):
    theta = np.random.default_rng(2).standard_normal((4, FEATURE_DIM))
    ars.ppo_zip(theta, load_gains(), tmp_path / "w.zip")
    cfg = load_config("paper_robust")
    policy = ResidualPolicy.load(tmp_path / "w.zip", cfg)
    x = np.random.default_rng(3).standard_normal((5, FEATURE_DIM)).astype(np.float32)
    np.testing.assert_allclose(policy.actor(x), x @ theta.T.astype(np.float32), rtol=1e-5,
                               atol=1e-5)
    assert policy.base is not policy.controller and policy.base.integral == load_gains()
    assert policy.team_scaled and policy.margin_clipped
    np.testing.assert_allclose(ars.initial_weights(str(tmp_path / "w.zip")), theta, atol=1e-6)


def test_team_scaling_halves_each_robots_residual_at_16_robots():
    """The same features give each robot 8/N of the unscaled residual (N its own count)."""
    actor = lambda x: np.full((len(x), 4), 0.5)  # noqa: E731
    for n, factor in ((8, 1.0), (16, 0.5), (6, 8 / 6)):
        cfg = load_config("paper_robust", **{"attachments.num_quadrotors": n})
        obs = np.asarray(_first_obs(cfg))
        plain = ResidualPolicy(actor, cfg).residual(obs)
        scaled = ResidualPolicy(actor, cfg, team_scaled=True).residual(obs)
        np.testing.assert_allclose(plain, 0.5 * cfg.env.residual_scale)
        np.testing.assert_allclose(scaled, factor * plain)


def _first_obs(cfg):
    from cotransport_env.sim.simulator import TransportSim

    sim = TransportSim(cfg, 1)
    rngs = [np.random.default_rng(0)]
    sim.reset(rngs)
    return sim.observe(rngs)[0]


SMALL = ["--iterations", "2", "--directions", "2", "--top", "1", "--scenarios", "1",
         "--episodes", "1", "--validate-every", "1", "--validation-episodes", "1",
         "--steps", "20"]


def test_resume_continues_the_same_run(tmp_path, capsys):
    straight = ars_residual.main(SMALL + ["--run-dir", str(tmp_path / "a")])
    ars_residual.main(SMALL[:1] + ["1"] + SMALL[2:] + ["--run-dir", str(tmp_path / "b")])
    (tmp_path / "b" / ".last.zip.k9x2.tmp").write_text("a kill -9 during the write")
    (tmp_path / "b" / ".backup.tmp").write_text("not ours")
    resumed = ars_residual.main(["--resume", str(tmp_path / "b"), "--iterations", "2"])
    assert not (resumed / ".last.zip.k9x2.tmp").exists() and (resumed / ".backup.tmp").exists()
    assert "to iteration 2 (--iterations)" in capsys.readouterr().out
    before = (resumed / "state.json").read_text()
    ars_residual.main(["--resume", str(resumed)])  # once ran on to the default 50
    assert "at iteration 2, to iteration 2 (its own target)" in capsys.readouterr().out
    assert (resumed / "state.json").read_text() == before
    a, b = (json.loads((d / "state.json").read_text()) for d in (straight, resumed))
    assert a["iteration"] == b["iteration"] == 2
    np.testing.assert_array_equal(a["theta"], b["theta"])
    assert np.abs(np.asarray(a["theta"])).max() > 0
    rows = (resumed / "curve.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "1"]
    assert all((resumed / f).is_file() for f in ("best.zip", "last.zip", "curve.png"))


def _run_folder(path):
    """A run folder as ``ars_residual.py`` leaves it after its start (no training needed)."""
    from dataclasses import asdict

    from train.ars.options import parse_args

    path.mkdir()
    (path / "args.json").write_text(json.dumps(asdict(parse_args(SMALL))))
    theta = np.zeros((4, FEATURE_DIM)).tolist()
    (path / "state.json").write_text(json.dumps({"iteration": 1, "theta": theta, "best": -0.5,
                                                 "best_theta": theta, "wall_s": 3.0}))
    (path / "curve.csv").write_text(ars.CURVE_HEADER + "\n0,1.0,0.1,0.2\n")
    return path


def _edited(path, name, edit):
    record = json.loads((path / name).read_text())
    edit(record)
    (path / name).write_text(json.dumps(record))


@pytest.mark.parametrize("name, edit, needle", [
    ("state.json", lambda s: s["theta"][2].__setitem__(7, float("nan")),
     r"state.json: theta = .*; allowed: finite weights of shape \(4, 54\)"),
    ("state.json", lambda s: s.__setitem__("theta", [[0.0] * 50] * 4),
     r"state.json: theta = .*; allowed: finite weights of shape \(4, 54\)"),
    ("state.json", lambda s: s.__setitem__("iteration", -5),
     r"state.json: iteration = -5; allowed: an integer in \[0, 100000\]"),
    ("state.json", lambda s: s.__setitem__("wall_s", "soon"),
     r"state.json: wall_s = 'soon'; allowed: a finite number >= 0"),
    ("args.json", lambda a: a.__setitem__("colour", "red"),
     r"args.json: unknown option\(s\) \['colour'\]; allowed: the options of"),
    ("args.json", lambda a: a.__setitem__("top", 20),
     r"args.json: --top 20 is invalid; allowed: 1 .. --directions"),
])
def test_a_corrupt_run_folder_is_refused_when_it_opens(tmp_path, name, edit, needle):
    """A NaN theta gave a ModelFileError after the run started, a theta of the wrong width
    'cannot reshape', an extra key in args.json a TypeError, iteration -5 numpy's seeding
    error: each is now one message naming the file and the field, before anything flies."""
    from train.ars.options import Args
    from train.runs import folder as run_folder

    good = _run_folder(tmp_path / "good")
    assert ars.open_run(Args(resume=str(good)))[2]["iteration"] == 1  # the folder is sound
    run_folder.release_run_locks()
    bad = _run_folder(tmp_path / "bad")
    _edited(bad, name, edit)
    curve = (bad / "curve.csv").read_text()
    with pytest.raises(UsageError, match=needle):
        ars_residual.main(["--resume", str(bad)])
    assert (bad / "curve.csv").read_text() == curve and not (bad / "last.zip").exists()


@pytest.mark.parametrize("flag, value, needle", [
    ("--top", "20", "--top 20 is invalid; allowed: 1 .. --directions (12)"),
    ("--noise", "0", "--noise 0.0 is invalid; allowed: a finite number > 0"),
    ("--episodes", "0", "--episodes 0 is invalid; allowed: an integer >= 1"),
    # 2 episodes x 3 scenarios per iteration: 16 666 iterations fill a run seed's 100 000 seeds
    ("--iterations", "16667", "--iterations 16667 is invalid; allowed: 1 .. 16666"),
])
def test_bad_options_name_the_option(tmp_path, flag, value, needle):
    with pytest.raises(UsageError, match=re.escape(needle)):
        ars_residual.main(["--run-dir", str(tmp_path / "r"), flag, value])


def test_margin_clip_is_odd_and_keeps_the_sum_in_range():
    """By hand: a 0.5 N residual on rotors at 0.2, 3.0 and 6.9 N of f_max = 7 N keeps 0.2, 0.5
    and 0.1 N; the clip is odd, the sum stays in [0, f_max] and away from the limits nothing
    changes."""
    from cotransport_env.control.actions import margin_clip

    f_base = np.array([0.2, 3.0, 6.9])
    np.testing.assert_allclose(margin_clip(np.full(3, 0.5), f_base, 7.0), [0.2, 0.5, 0.1])
    rng = np.random.default_rng(5)
    f_base, r = rng.uniform(0, 7, 1000), rng.normal(0, 2, 1000)
    clipped = margin_clip(r, f_base, 7.0)
    np.testing.assert_array_equal(margin_clip(-r, f_base, 7.0), -clipped)
    assert np.all((f_base + clipped >= 0) & (f_base + clipped <= 7.0))
    free = np.minimum(f_base, 7.0 - f_base) >= np.abs(r)
    np.testing.assert_array_equal(clipped[free], r[free])


def test_margin_clipped_policy_cuts_the_residual_symmetrically_near_saturation():
    """With the base near f_max (6 robots, hover at 91 %), a policy whose residual is +-c gives
    thrust changes of equal size both ways when margin-clipped, and not without the clip."""
    cfg = load_config("paper_robust", **{"attachments.num_quadrotors": 6})
    obs = np.asarray(_first_obs(cfg))
    out = {}
    for clipped in (False, True):
        for sign in (1.0, -1.0):
            pol = ResidualPolicy(lambda x, s=sign: np.full((len(x), 4), s), cfg,
                                 base=load_gains(), margin_clipped=clipped)
            f, _ = pol.thrusts_and_fallback(obs)
            f_base, _ = IntegralWrenchController.from_config(cfg, load_gains()) \
                .thrusts_and_fallback(obs)  # a fresh base: the policy's has advanced
            out[clipped, sign] = f - f_base
    np.testing.assert_allclose(out[True, 1.0], -out[True, -1.0], atol=1e-12)
    assert not np.allclose(out[False, 1.0], -out[False, -1.0])
