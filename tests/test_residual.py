"""The learned residual: per-robot, zero residual is the controller, training = deployment."""

import numpy as np
import pytest

from baselines import DistributedWrenchController, Policy
from baselines.features import OwnErrorFeatures
from baselines.residual import FEATURE_DIM, ResidualPolicy
from cotransport_env.config import load_config
from cotransport_env.control.observation import OBS_SLICES
from cotransport_env.envs.task import TransportTask
from cotransport_env.rollout import run_episodes


def _linear_actor(seed=0):
    W = np.random.default_rng(seed).normal(0, 0.3, (FEATURE_DIM, 4))
    return lambda x: np.tanh(x @ W)


def _task(cfg, seed=0):
    task = TransportTask(cfg, 1)
    obs = task.reset([np.random.default_rng(seed)])[0]
    return task, obs


def test_protocol_and_bounds():
    cfg = load_config("paper_robust")
    pol = ResidualPolicy(_linear_actor(), cfg)
    assert isinstance(pol, Policy)
    _, obs = _task(cfg)
    res = pol.residual(obs)
    assert res.shape == (8, 4) and np.all(np.abs(res) <= cfg.env.residual_scale)


def test_each_robot_acts_from_its_own_observation():
    cfg = load_config("paper_robust")
    _, obs = _task(cfg)
    a, b = ResidualPolicy(_linear_actor(), cfg), ResidualPolicy(_linear_actor(), cfg)
    rng = np.random.default_rng(1)
    att = OBS_SLICES["attachment"]
    peers = obs[1:, att] + rng.normal(0, 0.05, obs[1:, att].shape)  # other robots, fixed
    for _ in range(10):  # the integrators too: robot 0's stream is all that matters
        other = obs.copy()
        other[1:] += rng.normal(0, 0.05, other[1:].shape).astype(np.float32)
        other[1:, att] = peers
        np.testing.assert_array_equal(a.act(obs)[0], b.act(other)[0])
        assert not np.array_equal(a.act(obs)[1:], b.act(other)[1:])


def test_zero_residual_reproduces_the_controller_exactly():
    cfg = load_config("hard")
    ctrl = DistributedWrenchController.from_config(cfg)
    zero = ResidualPolicy(lambda x: np.zeros((len(x), 4)), cfg)
    _, obs = _task(cfg)
    np.testing.assert_array_equal(zero.act(obs), ctrl.act(obs))
    s0, s1 = (run_episodes(cfg, p, [5, 6], steps=150) for p in (ctrl, zero))
    np.testing.assert_array_equal(s0.pos_error, s1.pos_error)


def test_features_vanish_with_the_errors():
    cfg = load_config("paper_8quad")
    ctrl = DistributedWrenchController.from_config(cfg)
    f = OwnErrorFeatures(ctrl, cfg.sim.control_dt)
    _, obs = _task(cfg)
    x = f(obs)  # paper_8quad starts on the reference at the flat attitude
    assert x.shape == (8, FEATURE_DIM) and np.max(np.abs(x)) < 1e-4


def test_deployment_matches_the_training_env():
    """The residual-mode env fed the actor's actions gives the policy's thrusts."""
    cfg = load_config("paper_robust", action_mode="residual")
    actor = _linear_actor(2)
    pol = ResidualPolicy(actor, cfg)
    feats = OwnErrorFeatures(DistributedWrenchController.from_config(cfg), cfg.sim.control_dt)
    task = TransportTask(cfg, 1)
    obs = task.reset([np.random.default_rng(4)])
    for _ in range(30):
        expected, _ = pol.thrusts_and_fallback(obs[0])
        res = task.step(actor(feats(obs[0]))[None])
        np.testing.assert_allclose(res.thrust[0], expected, atol=1e-12)
        obs = res.obs


@pytest.mark.parametrize("name", ["hard"])
def test_fresh_ppo_policy_is_the_controller(name, tmp_path):
    pytest.importorskip("stable_baselines3")
    from train.ppo.model import build_model, make_env
    from train.ppo.options import parse_args
    from train.ppo.run import resolve_config

    args = parse_args(["--num-envs", "1", "--n-steps", "8", "--batch-size", "8", "--config",
                       name, "--base", "controller", "--mixture", "none", "--init", "none",
                       "--actor-layers", "0", "--reward", "env", "--no-team-scaled",
                       "--no-margin-clipped", "--features", "own", "--no-saturation-gated"])
    # the plain recipe (before the ARS start)
    cfg = resolve_config(args)
    model = build_model(args, make_env(cfg, 1, 0), tmp_path)
    from baselines.residual import policy_actor

    pol = ResidualPolicy(policy_actor(model.policy), load_config(name))
    ctrl = DistributedWrenchController.from_config(load_config(name))
    _, obs = _task(load_config(name))
    np.testing.assert_array_equal(pol.act(obs), ctrl.act(obs))


def test_equilibrium_features_read_the_bases_errors_of_the_same_step():
    """base_and_features steps the base first: the e_R and e_w slots (9:12, 12:15) of the
    equilibrium features are the base's attitude errors of that very step, scaled."""
    from baselines.features import SCALES
    from baselines.integral import IntegralGains
    from cotransport_env.control.policy import thrust_to_action
    from cotransport_env.envs.task import TransportTask

    cfg = load_config("hard")
    pol = ResidualPolicy(lambda x: np.zeros((len(x), 4)), cfg, base=IntegralGains(),
                         features="equilibrium")
    task = TransportTask(cfg, 1)
    obs = task.reset([np.random.default_rng(4)])[0]
    pol.reset()
    for _ in range(30):
        f, fallback, x = pol.base_and_features(obs)
        e_R, e_w = pol.base.attitude_errors
        np.testing.assert_allclose(x[:, 9:12], np.nan_to_num(e_R) / SCALES[3], rtol=1e-5,
                                   atol=1e-5)
        np.testing.assert_allclose(x[:, 12:15], np.nan_to_num(e_w) / SCALES[4], rtol=1e-5,
                                   atol=1e-5)
        obs = task.step(thrust_to_action(f, pol.controller.f_max)[None]).obs[0]
