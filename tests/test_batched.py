"""A batch of B environments evolves exactly as B separate ones (same seeds, same actions)."""

import numpy as np
import pytest

from cotransport_env.config import load_config
from cotransport_env.envs.task import TransportTask


@pytest.mark.parametrize("B", [1, 3, 64])
def test_batched_equals_single_environments(B):
    cfg = load_config("hard", action_mode="residual", max_steps=40)
    rng = np.random.default_rng(B)
    actions = rng.uniform(-1, 1, (30, B, 8, 4))
    batch = TransportTask(cfg, B)
    batch.reset([np.random.default_rng(1000 + k) for k in range(B)])
    singles = [TransportTask(cfg, 1) for _ in range(B)]
    for k, task in enumerate(singles):
        task.reset([np.random.default_rng(1000 + k)])
    for a in actions:
        res = batch.step(a)
        for k, task in enumerate(singles):
            one = task.step(a[k:k + 1])
            np.testing.assert_array_equal(one.obs[0], res.obs[k])
            assert one.reward[0] == res.reward[k]
    for k, task in enumerate(singles):
        np.testing.assert_allclose(task.sim.x[0], batch.sim.x[k], rtol=0, atol=1e-12)


def test_resetting_some_environments_leaves_the_others_untouched():
    cfg = load_config("hard", max_steps=40)
    a = np.zeros((4, 8, 4))
    twin, task = TransportTask(cfg, 4), TransportTask(cfg, 4)
    for t in (twin, task):
        t.reset([np.random.default_rng(k) for k in range(4)])
        for _ in range(10):
            t.step(a)
    task.reset([np.random.default_rng(50)], np.array([2]))
    for _ in range(10):
        r1, r2 = twin.step(a), task.step(a)
    keep = [0, 1, 3]
    np.testing.assert_array_equal(r1.obs[keep], r2.obs[keep])
    np.testing.assert_array_equal(twin.sim.x[keep], task.sim.x[keep])
    assert not np.array_equal(twin.sim.x[2], task.sim.x[2])
