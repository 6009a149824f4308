"""Every shipped policy conforms to the one protocol, acts on each robot's row alone, and its
easy path (dict in, dict out) is the batched path; stateful ones refuse robot-by-robot calls."""

import numpy as np
import pytest

from baselines import DistributedWrenchController, Policy, StatefulPolicy
from cotransport_env.config import load_config
from cotransport_env.control.observation import OBS_DIM, OBS_SLICES
from cotransport_env.sim.simulator import TransportSim
from tests.shipped import NAMES, make_policy

STATEFUL = ("integral", "observer", "residual", "residual_mix")


@pytest.fixture(scope="module")
def cfg():
    return load_config("hard")


@pytest.fixture(scope="module")
def stream(cfg):
    """Five steps of the two-copy hard scenario under the controller, (2 N, OBS_DIM) each."""
    sim = TransportSim(cfg, 2)
    rngs = [np.random.default_rng(k) for k in range(2)]
    sim.reset(rngs)
    ctrl = DistributedWrenchController.from_config(cfg)
    obs = []
    for _ in range(5):
        o = sim.observe(rngs)
        obs.append(o.reshape(-1, OBS_DIM))
        sim.step(ctrl.thrusts(o), rngs)
    return obs


@pytest.mark.parametrize("name", NAMES)
def test_policy_protocol_bounds_and_row_independence(name, cfg, stream):
    policy = make_policy(name, cfg)
    assert isinstance(policy, Policy)
    assert isinstance(policy, StatefulPolicy) == (name in STATEFUL)
    # the same policy fed a batch in which every other row is scrambled at every step
    twin = make_policy(name, cfg)
    rng = np.random.default_rng(0)
    att = OBS_SLICES["attachment"]  # a robot's identity: perturbed once, not per step
    other_robots = rng.normal(scale=0.05, size=(len(stream[0]) - 1, 3))
    for obs in stream:
        a = policy.act(obs)
        assert a.shape == (len(obs), 4) and np.all(np.abs(a) <= 1 + 1e-12)
        scrambled = obs + np.r_[np.zeros((1, OBS_DIM)),
                                rng.normal(scale=0.05, size=(len(obs) - 1, OBS_DIM))]
        scrambled[1:, att] = obs[1:, att] + other_robots
        np.testing.assert_array_equal(twin.act(scrambled)[0], a[0])
    if name in STATEFUL:
        policy.reset()
        twin.reset()
        np.testing.assert_array_equal(policy.act(stream[0]), twin.act(stream[0]))


@pytest.mark.parametrize("name", NAMES)
def test_dict_in_dict_out_equals_the_stacked_path(name, cfg, stream):
    agents = [f"quad_{i}" for i in range(len(stream[0]))]
    by_dict, stacked = make_policy(name, cfg), make_policy(name, cfg)
    for obs in stream:
        # keys in another order than the first call: state is kept per agent name
        d = dict(zip(agents, obs, strict=True)) if obs is stream[0] else {
            a: obs[i] for i, a in reversed(list(enumerate(agents)))}
        got = by_dict.act(d)
        assert list(got) == list(d)
        want = stacked.act(obs)
        for i, a in enumerate(agents):
            np.testing.assert_array_equal(got[a], want[i])


@pytest.mark.parametrize("name", STATEFUL)
def test_stateful_policy_refuses_to_mix_robots(name, cfg, stream):
    obs = stream[0]
    policy = make_policy(name, cfg)
    with pytest.raises(ValueError, match="now come from another robot"):
        for row in obs:  # the old README loop: one robot at a time
            policy.act(row)
    policy.reset()
    policy.act(obs)
    with pytest.raises(ValueError, match=r"batch shape \(16,\).*got batch shape \(\)"):
        policy.act(obs[0])  # a lone robot after the batch
    with pytest.raises(ValueError, match="got batch shape"):
        policy.act(obs[:8])
    with pytest.raises(ValueError, match="now come from another robot"):
        policy.act(obs[::-1])  # the rows permuted
    policy.reset()
    agents = {f"quad_{i}": o for i, o in enumerate(obs)}
    policy.act(agents)
    with pytest.raises(ValueError, match="has seen agents"):
        policy.act({a: agents[a] for a in list(agents)[:3]})
    policy.reset(np.arange(16) < 8)  # new episodes for the first copy: new robots allowed there
    moved = obs.copy()
    moved[:8] = obs[8:]
    policy.act(moved)
