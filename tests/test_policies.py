"""Every shipped policy conforms to the one protocol and acts on each robot's row alone."""

from pathlib import Path

import numpy as np
import pytest

from baselines import (
    DistributedWrenchController,
    IntegralWrenchController,
    Policy,
    StatefulPolicy,
)
from cotransport_env.config import load_config
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.sim.simulator import TransportSim

MODEL = Path(__file__).resolve().parent.parent / "models" / "residual_hard.zip"


def _policies(cfg):
    out = {"distributed": DistributedWrenchController.from_config(cfg),
           "integral": IntegralWrenchController.from_config(cfg)}
    if MODEL.exists():
        from baselines.residual import ResidualPolicy

        out["residual"] = ResidualPolicy.load(MODEL, cfg)
    return out


def _observations(cfg, steps=5):
    sim = TransportSim(cfg, 2)
    rngs = [np.random.default_rng(k) for k in range(2)]
    sim.reset(rngs)
    ctrl = DistributedWrenchController.from_config(cfg)
    obs = []
    for _ in range(steps):
        o = sim.observe(rngs)
        obs.append(o.reshape(-1, OBS_DIM))
        sim.step(ctrl.thrusts(o), rngs)
    return obs


@pytest.mark.parametrize("name", ["distributed", "integral", "residual"])
def test_policy_protocol_bounds_and_row_independence(name):
    cfg = load_config("hard")
    policies = _policies(cfg)
    if name not in policies:
        pytest.skip("no shipped model")
    policy = policies[name]
    assert isinstance(policy, Policy)
    stream = _observations(cfg)
    # the same policy fed a batch in which every other row is scrambled at every step
    twin = _policies(cfg)[name]
    rng = np.random.default_rng(0)
    for obs in stream:
        a = policy.act(obs)
        assert a.shape == (len(obs), 4) and np.all(np.abs(a) <= 1 + 1e-12)
        scrambled = obs.copy()
        scrambled[1:] += rng.normal(scale=0.05, size=scrambled[1:].shape)
        np.testing.assert_array_equal(twin.act(scrambled)[0], a[0])
    if isinstance(policy, StatefulPolicy):
        policy.reset()
        twin.reset()
        np.testing.assert_array_equal(policy.act(stream[0]), twin.act(stream[0]))
