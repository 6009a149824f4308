"""The compiled task step (``kernels.fused``) reproduces the step in separate calls: bit for bit
against the numba backend's ``step_reference``, to round-off against the NumPy backend."""

import numpy as np
import pytest

from cotransport_env import kernels
from cotransport_env.config import load_config
from cotransport_env.envs.task import TransportTask

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba not installed")

FIELDS = ("obs", "reward", "terminated", "truncated", "reason", "thrust", "feasible",
          "fallback", "e_p", "e_R")


def _tasks(cfg, B, seed):
    out = []
    for backend in ("numba", "numba", "numpy"):
        task = TransportTask(cfg, B, backend=backend)
        task.reset([np.random.default_rng(seed + k) for k in range(B)])
        out.append(task)
    return out


def _fly(cfg, B=4, steps=100, seed=0):
    """Fused, reference (numba) and NumPy results of the same random residual actions."""
    fused, split, numpy = _tasks(cfg, B, seed)
    assert fused._compiled is not None and numpy._compiled is None
    rng = np.random.default_rng(seed + 1)
    fallbacks = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, (B, cfg.attachments.num_quadrotors, 4))
        r = fused.step(a), split.step_reference(a), numpy.step(a)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(r[0], name), getattr(r[1], name), name)
        for k in r[0].terms:
            np.testing.assert_array_equal(r[0].terms[k], r[1].terms[k], k)
        np.testing.assert_array_equal(fused.sim.x, split.sim.x)
        np.testing.assert_array_equal(fused.sim.thrust, split.sim.thrust)
        np.testing.assert_array_equal(fused.sim.episode.gust, split.sim.episode.gust)
        np.testing.assert_array_equal(fused.sim.time, split.sim.time)
        for name in ("obs", "reward", "thrust", "e_p", "e_R"):
            np.testing.assert_allclose(getattr(r[0], name), getattr(r[2], name), rtol=0,
                                       atol=1e-6 if name == "obs" else 1e-12, err_msg=name)
        np.testing.assert_array_equal(r[0].fallback, r[2].fallback)
        fallbacks += r[0].fallback.sum()
    np.testing.assert_allclose(fused.sim.x, numpy.sim.x, rtol=0, atol=1e-12)
    return fallbacks


@pytest.mark.parametrize("name", ["paper_robust", "hard"])
def test_fused_step_equals_the_separate_calls(name):
    cfg = load_config(name, action_mode="residual", **{"env.residual_scale": 0.05})
    _fly(cfg)


def test_fused_step_hands_infeasible_allocations_to_the_fallback():
    """Rotor limits barely above hover: some robots' problem (14) is infeasible."""
    cfg = load_config("hard", action_mode="residual", f_max=0.7,
                      **{"env.residual_scale": 0.05, "env.tube_radius": 10.0})
    assert _fly(cfg) > 0, "the test must exercise the allocation fallback"


def test_fused_step_in_thrust_mode_and_past_the_reference_table():
    """Thrust mode, terminations, and the steps beyond ``max_steps`` that leave the table
    (handed back to the separate calls with the noise draws pushed back)."""
    cfg = load_config("hard", action_mode="thrust", max_steps=5)
    fused, split, _ = _tasks(cfg, 2, 7)
    rng = np.random.default_rng(3)
    for _ in range(12):
        a = rng.uniform(-0.2, 0.2, (2, 8, 4))
        r = fused.step(a), split.step_reference(a)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(r[0], name), getattr(r[1], name), name)
        np.testing.assert_array_equal(fused.sim.x, split.sim.x)
    assert r[0].feasible is None and fused.sim.steps[0] == 12
