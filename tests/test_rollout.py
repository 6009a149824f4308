"""The episode runner: batch invariance, both policy conventions, terminations, records."""

import numpy as np
import pytest

from baselines import DistributedWrenchController, IntegralWrenchController
from cotransport_env.config import load_config
from cotransport_env.envs.task import TransportTask
from cotransport_env.rollout import fly, run_episodes


class ActOnly:
    """A policy with only ``act`` (the documented fallback convention)."""

    def __init__(self, policy):
        self.policy = policy

    def act(self, obs):
        return self.policy.act(obs)


class CountingResets(IntegralWrenchController):
    resets = 0

    def reset(self, mask=None):
        self.resets += 1
        super().reset(mask)


def test_batch_equals_episodes_flown_alone():
    cfg = load_config("hard")
    pol = IntegralWrenchController.from_config(cfg)  # stateful: one integrator per row
    batch = run_episodes(cfg, pol, [7, 8, 9], steps=120)
    for k, seed in enumerate((7, 8, 9)):
        alone = run_episodes(cfg, pol, [seed], steps=120)
        np.testing.assert_array_equal(batch.pos_error[k], alone.pos_error[0])
        np.testing.assert_array_equal(batch.fallbacks[k], alone.fallbacks[0])


def test_matches_a_hand_written_task_loop():
    cfg = load_config("paper_robust")
    ctrl = DistributedWrenchController.from_config(cfg)
    ep = run_episodes(cfg, ctrl, [3, 4], steps=50, record=True)
    task = TransportTask(cfg, 2)
    obs = task.reset([np.random.default_rng(s) for s in (3, 4)])
    for t in range(50):
        res = task.step(ctrl.act(obs))
        obs = res.obs
        np.testing.assert_allclose(ep.pos_error[:, t], np.linalg.norm(res.e_p, axis=-1),
                                   rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ep.position[:, -1], task.sim.state.position, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ep.position - ep.reference, axis=-1),
                               ep.pos_error, atol=1e-12)
    np.testing.assert_allclose(ep.time, 0.01 * np.arange(1, 51))


def test_act_only_policies_fly_the_same_with_unknown_fallbacks():
    cfg = load_config("hard")
    both = run_episodes(cfg, IntegralWrenchController.from_config(cfg), [1, 2], steps=100)
    act = run_episodes(cfg, ActOnly(IntegralWrenchController.from_config(cfg)), [1, 2],
                       steps=100)
    assert both.fallbacks_known and not act.fallbacks_known
    np.testing.assert_allclose(act.pos_error, both.pos_error, rtol=1e-9, atol=1e-12)
    assert np.all(act.fallbacks == 0)


def test_reset_called_once_before_the_first_step():
    cfg = load_config("paper_robust")
    pol = CountingResets.from_config(cfg)
    pol.thrusts_and_fallback(np.zeros((5, 8, 44)) + 0.1)  # a stale batch shape from elsewhere
    run_episodes(cfg, pol, [0, 1], steps=5)
    assert pol.resets == 1


def test_terminated_episodes_are_nan_afterwards():
    cfg = load_config("paper_robust", **{"env.tube_radius": 0.3})

    class Off:  # all rotors off: the payload falls out of the 0.3 m tube
        def thrusts_and_fallback(self, obs):
            return np.zeros(obs.shape[:-1] + (4,)), np.zeros(obs.shape[:-1], bool)

    ep = run_episodes(cfg, Off(), [0, 1], steps=300)
    assert ep.terminated.all() and set(ep.reason) == {"tube"}
    for k in range(2):
        n = ep.steps[k]
        assert 0 < n < 300 and np.all(np.isfinite(ep.pos_error[k, :n]))
        assert ep.pos_error[k, n - 1] > 0.3 and np.all(np.isnan(ep.pos_error[k, n:]))
    m = ep.metrics()
    assert np.all(m["success"] == 0) and np.all(m["settle_time"] == np.inf)
    # the unflown rest of the horizon counts at the tube radius, 0.3 m (metrics module)
    for k in range(2):
        n, flown = ep.steps[k], ep.pos_error[k, :ep.steps[k]]
        want = np.sqrt((np.sum(flown ** 2) + (300 - n) * 0.3 ** 2) / 300)
        assert m["rms_pos"][k] == pytest.approx(want, rel=1e-12)
        assert ep.rms_pos[k] == m["rms_pos"][k]
        assert m["ss_rms_pos"][k] == pytest.approx(0.3, rel=1e-12)  # crashed before 1.5 s
    assert ep.tube_radius == 0.3


def test_bad_arguments_are_rejected():
    cfg = load_config("paper_8quad")
    ctrl = DistributedWrenchController.from_config(cfg)
    for seeds in ([], [-1], [1.5], ["3"]):
        with pytest.raises(ValueError, match="seeds"):
            run_episodes(cfg, ctrl, seeds, steps=2)
    for steps in (0, -3, 1.5):
        with pytest.raises(ValueError, match="steps"):
            run_episodes(cfg, ctrl, [0], steps=steps)


def test_longer_than_the_scenario_and_fly():
    cfg = load_config("paper_8quad", max_steps=50)
    ctrl = DistributedWrenchController.from_config(cfg)
    ep = run_episodes(cfg, ctrl, [0], steps=80)
    assert ep.pos_error.shape == (1, 80) and np.all(np.isfinite(ep.pos_error))
    tr = fly(cfg, ctrl.thrusts_and_fallback, seed=0, steps=80)
    np.testing.assert_array_equal(tr.pos_error, ep.pos_error[0])
    assert tr.summary()["steps"] == 80
