"""The residual's saturation gate: zero residual on a robot's own fallback steps in a team near
saturation, nothing changed in a team with a margin, and still each robot's own stream only."""

import numpy as np
import pytest

from baselines.integral import SATURATION_GATE, IntegralWrenchController, saturation_gate
from baselines.residual import FEATURE_DIM, ResidualPolicy
from cotransport_env.config import load_config
from cotransport_env.control.observation import OBS_DIM, OBS_SLICES
from cotransport_env.envs.task import TransportTask
from cotransport_env.rollout import run_episodes
from train.tune_integral import load_gains

# beside the stress suite's saturated cells (N = 5 at 1.04 N, N = 6 at 0.86 N): hover 94.7 %
NEAR_SATURATION = {"attachments.num_quadrotors": 5, "quadrotor.f_max": 1.035}
OPTIONS = {"features": "equilibrium", "team_scaled": True, "margin_clipped": True}


def _actor(seed=0):
    W = np.random.default_rng(seed).normal(0, 0.3, (FEATURE_DIM, 4))
    return lambda x: np.tanh(x @ W)


def _policy(cfg, gated):
    return ResidualPolicy(_actor(), cfg, base=load_gains(), saturation_gated=gated, **OPTIONS)


def test_gate_by_hand():
    """h = m g / (4 N f_max) mapped linearly from 0 at the band's start to 1 at its end."""
    g, f_max, lo, hi = 9.81, 1.0, *SATURATION_GATE
    obs = np.zeros((5, OBS_DIM))
    obs[:, OBS_SLICES["num_quadrotors"]] = 5.0
    hover = np.array([0.5, lo, (lo + hi) / 2, hi, 0.99])  # per-rotor hover thrust / f_max
    obs[:, OBS_SLICES["mass"]] = (hover * 4 * 5 * f_max / g)[:, None]
    np.testing.assert_allclose(saturation_gate(obs, f_max, g), [0.0, 0.0, 0.5, 1.0, 1.0],
                               atol=1e-12)


@pytest.mark.parametrize("overrides", [{}, {"attachments.num_quadrotors": 6}])
def test_a_team_with_a_margin_flies_exactly_the_ungated_residual(overrides):
    """paper_robust (hover 68 %) and the generalisation suite's n6 (90.7 %, where robots do
    fall back): the gate is 0, so every step is the ungated policy's, bit for bit."""
    cfg = load_config("paper_robust", **overrides)
    eps = [run_episodes(cfg, _policy(cfg, gated), [3, 4], steps=300) for gated in (False, True)]
    np.testing.assert_array_equal(eps[0].pos_error, eps[1].pos_error)
    if overrides:
        assert np.nansum(eps[1].fallbacks) > 0


def test_near_saturation_each_robot_flies_its_base_on_its_own_fallback_steps():
    """On the steps where a robot's allocation falls back its thrusts are the integral base's
    (residual zero); on the others they are the ungated residual policy's."""
    cfg = load_config("paper_robust", **NEAR_SATURATION)
    gated, free = _policy(cfg, True), _policy(cfg, False)
    base = IntegralWrenchController.from_config(cfg, load_gains())
    task = TransportTask(cfg, 2)
    obs = task.reset([np.random.default_rng(s) for s in (11, 12)]).reshape(-1, OBS_DIM)
    seen = {True: 0, False: 0}
    for _ in range(200):
        f, fallback = gated.thrusts_and_fallback(obs)
        f_base, fb_base = base.thrusts_and_fallback(obs)
        f_free, _ = free.thrusts_and_fallback(obs)
        np.testing.assert_array_equal(fallback, fb_base)
        np.testing.assert_array_equal(f[fallback], f_base[fallback])
        np.testing.assert_array_equal(f[~fallback], f_free[~fallback])
        assert not np.allclose(f_free[fallback], f_base[fallback])  # the gate did something
        seen[True] += int(fallback.sum())
        seen[False] += int((~fallback).sum())
        action = 2.0 * f / cfg.quadrotor.f_max - 1.0
        obs = task.step(action.reshape(2, 5, 4)).obs.reshape(-1, OBS_DIM)
    assert seen[True] > 100 and seen[False] > 20  # both kinds of step were checked


def test_the_gated_robot_acts_from_its_own_observation_only():
    """Near saturation, robot 0's thrusts do not change when every other robot's
    observations do (its gate, its fallback and its integrators are its own), even when the
    others' allocations stop falling back: they are shown the first step's observations."""
    cfg = load_config("paper_robust", **NEAR_SATURATION)
    task, base = TransportTask(cfg, 1), IntegralWrenchController.from_config(cfg, load_gains())
    obs = first = task.reset([np.random.default_rng(0)])[0]
    for _ in range(100):  # into the saturated flight, where robots fall back
        f = base.thrusts(obs)
        obs = task.step((2.0 * f / cfg.quadrotor.f_max - 1.0)[None]).obs[0]
    a, b = _policy(cfg, True), _policy(cfg, True)
    rng, att = np.random.default_rng(1), OBS_SLICES["attachment"]
    fell_back, peers_differ = 0, 0
    for _ in range(20):
        other = obs.copy()
        other[1:] = first[1:] + rng.normal(0, 1e-3, first[1:].shape).astype(np.float32)
        other[1:, att] = obs[1:, att]  # the same robots in the same rows
        other[1:, OBS_SLICES["mass"]] *= 0.5  # and a lighter payload: they do not fall back
        fa, fb_a = a.thrusts_and_fallback(obs)
        fb, fb_b = b.thrusts_and_fallback(other)
        np.testing.assert_array_equal(fa[0], fb[0])
        assert not np.array_equal(fa[1:], fb[1:])
        fell_back += int(fb_a[0])
        peers_differ += int(np.any(fb_a[1:] != fb_b[1:]))
    assert fell_back > 0 and peers_differ > 0  # robot 0's gate closed; the peers' flags moved


def test_an_ars_run_records_the_gate_in_its_policy_files(tmp_path):
    """``--saturation-gated`` reaches the zip and the .npz beside it, and both load gated."""
    from train.ars import run as ars
    from train.ars.options import parse_args

    args = parse_args(["--saturation-gated", "--features", "equilibrium"])
    theta = np.random.default_rng(2).standard_normal((4, FEATURE_DIM))
    ars.ppo_zip(theta, load_gains(), tmp_path / "w.zip", ars.switches(args))
    cfg = load_config("paper_robust")
    for name in ("w.zip", "w.npz"):
        policy = ResidualPolicy.load(tmp_path / name, cfg)
        assert policy.saturation_gated and policy.team_scaled and policy.margin_clipped
    assert not ars.switches(parse_args([]))["saturation_gated"]


def test_the_scheduled_base_is_the_integral_with_twice_the_attitude_gains_near_saturation():
    """Near saturation (gate 1) the scheduled base flies exactly the integral controller of a
    config whose kR and kw are SATURATION_ATTITUDE_GAIN times larger (a second route: the
    compiled SE(3) law with those gains); with a margin (gate 0) exactly the unscheduled one."""
    from baselines.integral import SATURATION_ATTITUDE_GAIN

    for overrides, factor in ((NEAR_SATURATION, SATURATION_ATTITUDE_GAIN),
                              ({"attachments.num_quadrotors": 6}, 1.0)):
        cfg = load_config("paper_robust", **overrides)
        gains = {"gains.kR": factor * cfg.gains.kR, "gains.kw": factor * cfg.gains.kw}
        raised = load_config("paper_robust", **overrides, **gains)
        scheduled = IntegralWrenchController.from_config(cfg, load_gains(),
                                                         SATURATION_ATTITUDE_GAIN)
        plain = IntegralWrenchController.from_config(raised, load_gains())
        eps = [run_episodes(cfg, p, [5, 6], steps=300) for p in (scheduled, plain)]
        np.testing.assert_allclose(eps[0].pos_error, eps[1].pos_error, rtol=0, atol=1e-9)


def test_a_scheduled_residual_policy_records_and_rebuilds_its_base(tmp_path):
    from baselines.integral import SATURATION_ATTITUDE_GAIN
    from baselines.model_file import NumpyActor, policy_file_bytes
    from baselines.residual import base_record

    record = base_record(load_gains(), "equilibrium", saturation_scheduled=True)
    zero = NumpyActor((np.zeros((4, FEATURE_DIM), np.float32),), (np.zeros(4, np.float32),))
    (tmp_path / "z.npz").write_bytes(policy_file_bytes(zero, record))
    cfg = load_config("paper_robust", **NEAR_SATURATION)
    policy = ResidualPolicy.load(tmp_path / "z.npz", cfg)
    assert policy.base.saturation_gain == SATURATION_ATTITUDE_GAIN
    with pytest.raises(ValueError, match="saturation_scheduled True needs an integral base"):
        ResidualPolicy(_actor(), cfg, saturation_scheduled=True)
