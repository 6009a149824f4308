"""Issue 12: degenerate numbers end an episode cleanly instead of raising, and an env stays
usable or says why after a reset that fails, a call before ``reset()``, a pickle or a step from
a second thread."""

import math
import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test

import cotransport_env
from cotransport_env.config import load_config
from cotransport_env.envs.outcome import SO3_DEFECT
from cotransport_env.envs.single_agent import CoTransportEnv


def test_divergent_flight_ends_nonfinite_without_raising():
    """The issue's case: huge limits, control_dt 0.05 and alternating full/zero rotors."""
    cfg = load_config("paper_8quad", max_steps=2000, **{
        "sim.control_dt": 0.05, "env.tube_radius": 1e9, "env.tilt_limit": math.pi,
        "env.ground_z": 1e9})
    env = cotransport_env.parallel_env(cfg)
    env.reset(seed=0)
    for step in range(2000):  # noqa: B007 (read after the loop)
        obs, rew, term, trunc, info = env.step({a: np.array([1.0, -1, 1, -1])
                                                for a in env.agents})
        assert all(np.isfinite(o).all() for o in obs.values())
        assert all(math.isfinite(r) for r in rew.values())
        if not env.agents:
            break
    assert step < 1999 and term["quad_0"] and not trunc["quad_0"]
    flags = [k for k, v in info["quad_0"].items() if k.startswith("terminated_") and v]
    assert flags == ["terminated_nonfinite"]
    x = env.sim.state.to_vector()[0]  # the reason is true of the state: not finite, or R has
    # left SO(3)
    R = x[6:15].reshape(3, 3)
    assert not np.isfinite(x).all() or np.abs(R.T @ R - np.eye(3)).max() > SO3_DEFECT
    assert step < 400, "a diverged rotation must end the episode before it turns into NaN"


def test_a_reset_that_fails_half_way_leaves_an_env_that_asks_for_reset(monkeypatch):
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    original = env.sim.reset

    def overwrite_then_fail(*args, **kwargs):
        original(*args, **kwargs)
        raise RuntimeError("injected failure after the state was written")

    monkeypatch.setattr(env.sim, "reset", overwrite_then_fail)
    with pytest.raises(RuntimeError, match="injected"):
        env.reset(seed=1)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: np.zeros(4) for a in env.possible_agents})
    monkeypatch.setattr(env.sim, "reset", original)
    env.reset(seed=1)
    assert env.agents == env.possible_agents


def test_checked_aec_env_passes_the_pettingzoo_api_test():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        api_test(cotransport_env.env(max_steps=25), num_cycles=30)


def test_render_before_reset_says_to_reset():
    env = cotransport_env.parallel_env(render_mode="rgb_array")
    with pytest.raises(RuntimeError, match=r"render\(\) before reset\(\)"):
        env.render()
    env.reset(seed=0)
    assert env.render().ndim == 3


def test_state_before_reset_raises_as_step_does():
    """``state()`` before ``reset()`` returned zeros."""
    env = cotransport_env.parallel_env()
    with pytest.raises(RuntimeError, match=r"state\(\) before reset\(\).*call reset\(\) first"):
        env.state()
    with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
        env.step({})
    env.reset(seed=0)
    np.testing.assert_array_equal(env.state()[:3], env.sim.state.position[0].astype(np.float32))


@pytest.mark.parametrize("make", [cotransport_env.parallel_env, CoTransportEnv])
def test_an_env_pickled_after_a_step_continues_as_the_original(make):
    """Pickling after the first step raised ``cannot pickle '_dynfunc._Closure'``."""
    import pickle

    env = make()
    env.reset(seed=3)
    parallel = not isinstance(env, CoTransportEnv)
    act = ({a: np.full(4, 0.1) for a in env.agents} if parallel
           else np.full(env.action_space.shape, 0.1, np.float32))
    env.step(act)
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        mine, theirs = env.step(act), twin.step(act)
        flat = [np.concatenate([np.ravel(v) for v in r.values()]) if isinstance(r, dict)
                else np.ravel(r) for r in (mine[0], theirs[0])]
        np.testing.assert_array_equal(*flat)  # noise drawn from the pickled generators
    np.testing.assert_array_equal(env.state(), twin.state())


def test_a_step_from_a_second_thread_during_a_step_is_refused(monkeypatch):
    """One env stepped from two threads once gave ``zip() argument 2 is longer``."""
    import threading

    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    act = {a: np.zeros(4) for a in env.agents}
    inside, release = threading.Event(), threading.Event()
    step = env._task.step

    def slow_step(actions):
        inside.set()
        release.wait(30)
        return step(actions)

    monkeypatch.setattr(env._task, "step", slow_step)
    first = threading.Thread(target=env.step, args=(act,))
    first.start()
    assert inside.wait(30)
    try:
        with pytest.raises(RuntimeError, match="not thread-safe; use one env per thread"):
            env.step(act)
    finally:
        release.set()
        first.join()
    monkeypatch.undo()
    env.step(act)  # the flag is down again after the first step ended
