"""No peer information: robot i's observation depends on nothing that belongs to robot j."""

import warnings

import numpy as np
import pytest

import cotransport_env
from cotransport_env.control.observation import split_observation


class _RowSwap:
    """A generator whose sensor-noise draws (..., N, 12) have robot ``j``'s rows replaced."""

    def __init__(self, rng, j):
        self.rng, self.j = rng, j

    def standard_normal(self, size=None):
        x = self.rng.standard_normal(size)
        if np.shape(x) and np.shape(x)[-1] == 12:
            x[..., self.j, :] = 5.0  # robot j (the leading axes, if any, are steps)
        return x

    def __getattr__(self, name):
        return getattr(self.rng, name)


LAYOUTS = {  # the ring of paper_robust and the layouts drawn per episode (the stress suite)
    "ring": {},
    "jitter": {"attachments.angle_jitter": 0.3},
    "spread": {"attachments.radius_spread": [0.3, 0.8]},
    "random": {"attachments.layout": "random", "attachments.radius_spread": [0.3, 0.8]},
}


def _env(layout="ring", **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # drawn layouts warn about Assumption 1 (test_layouts)
        return cotransport_env.parallel_env("paper_robust", **LAYOUTS[layout], **kwargs)


def _pair(seed=3, layout="ring"):
    """Two paper_robust envs in the same true state with the same reference time."""
    envs = [_env(layout, action_mode="residual") for _ in "ab"]
    x = None
    for env in envs:
        env.reset(seed=seed)
        x = env.state() if x is None else x
        env.reset(seed=seed, options={"state": x})
    return envs


def _observe(env):
    task = env._task
    return task.sim.observe(task.rngs)[0]


@pytest.mark.parametrize("layout", list(LAYOUTS))
@pytest.mark.parametrize("what", ["attachment", "thrust", "noise"])
def test_other_robots_leave_my_observation_unchanged(what, layout):
    i, j = 2, 5
    a, b = _pair(layout=layout)
    sim = b.sim
    if what == "attachment":
        sim.episode.d[0, j] += 0.1
        sim.episode.alpha[0, j] += 0.3
    elif what == "thrust":
        sim.thrust[0, j] = [0.0, 0.9, 0.1, 0.5]
    if what == "noise":
        # the same episode, but robot j's sensor-noise draws differ from the first reset on
        x = a.state()
        oa = np.stack(list(a.reset(seed=3, options={"state": x})[0].values()))
        b._rng = _RowSwap(np.random.default_rng(3), j)
        ob = np.stack(list(b.reset(options={"state": x})[0].values()))
    else:
        oa, ob = _observe(a), _observe(b)
    np.testing.assert_array_equal(oa[i], ob[i])
    for k in set(range(8)) - {j}:
        np.testing.assert_array_equal(oa[k], ob[k])
    assert not np.array_equal(oa[j], ob[j]), "the change must show in robot j's own view"


def test_noise_is_independent_per_robot_and_peers_are_absent():
    env = cotransport_env.parallel_env("paper_robust")
    obs, _ = env.reset(seed=0)
    parts = split_observation(np.stack(list(obs.values())))
    assert np.unique(parts["pos_error"][:, 0]).size == 8, "each robot has its own noise draw"
    np.testing.assert_array_equal(parts["ref_acc"], parts["ref_acc"][:1].repeat(8, 0))
    assert np.unique(parts["attachment"][:, 0]).size == 8, "own perturbed attachment only"


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_each_robot_observes_its_own_drawn_attachment(layout):
    """The drawn layout replaces the nominal one in each robot's own observation: robot i sees
    exactly (d_i, cos alpha_i, sin alpha_i) of the episode's draw, and nothing of the others'."""
    env = _env(layout)
    obs, _ = env.reset(seed=11)
    att = split_observation(np.stack([obs[a] for a in env.agents]))["attachment"]
    ep = env.sim.episode
    d, alpha = ep.d[0], ep.alpha[0]
    own = np.stack([d, np.cos(alpha), np.sin(alpha)], -1)
    np.testing.assert_allclose(att, own, rtol=1e-6, atol=1e-7)  # float32 observations
    assert np.unique(att[:, 0]).size == 8
    if layout in ("spread", "random"):
        assert np.ptp(d) > 0.1, "radii drawn over 0.3-0.8 m, not the ring's 0.5 m +- 5 cm"
