"""The scenarios: the distributed controller flies paper_robust (and hard) to the end."""

import numpy as np
import pytest

import cotransport_env


def _fly(config, seed):
    env = cotransport_env.parallel_env(config, action_mode="residual")
    env.reset(seed=seed)
    errs, fallbacks, steps = [], 0, 0
    while env.agents:
        _, _, term, trunc, infos = env.step({a: np.zeros(4) for a in env.agents})
        errs.append(infos["quad_0"]["position_error"])
        fallbacks += sum(i["fallback"] for i in infos.values())
        steps += 1
    t = env.sim.time[0] - env.config.sim.control_dt * (len(errs) - 1 - np.arange(len(errs)))
    return dict(steps=steps, terminated=any(term.values()), truncated=all(trunc.values()),
                rms=float(np.sqrt(np.mean(np.square(errs)[t >= 8.0]))), fallbacks=fallbacks,
                max=float(np.max(errs)), attach=env.sim.episode.d[0].copy())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_controller_flies_every_paper_robust_episode_to_the_end(seed):
    r = _fly("paper_robust", seed)
    assert r["steps"] == 2000 and r["truncated"] and not r["terminated"]
    # the structural offset of NOTES.md (no integral action, 5 cm perturbation): centimetres
    assert r["rms"] < 0.15 and r["max"] < 0.2


def test_scenarios_draw_fresh_perturbations_per_episode():
    env = cotransport_env.parallel_env("paper_robust", max_steps=2)
    env.reset(seed=0)
    d0 = env.sim.episode.d[0].copy()
    env.reset()
    d1 = env.sim.episode.d[0].copy()
    env.reset(seed=0)
    assert not np.array_equal(d0, d1)
    np.testing.assert_array_equal(env.sim.episode.d[0], d0)
    assert np.all(np.abs(d0 - 0.5) <= 0.05)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_controller_flies_hard_episodes_to_the_end(seed):
    r = _fly("hard", seed)
    assert r["steps"] == 2000 and not r["terminated"]
    assert r["max"] < 0.5
