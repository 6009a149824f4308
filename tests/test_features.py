"""The residual's design rule (issue 18, item 3): under a constant disturbance the
``"equilibrium"`` features vanish once the integral base has settled, while the ``"own"``
features hold the integrators' settled values and the tilt of the base's attitude."""

import numpy as np
import pytest

import cotransport_env
from baselines.integral import IntegralWrenchController
from baselines.residual import ResidualPolicy
from cotransport_env.config import load_config, with_overrides
from train.tune_integral import load_gains

STEPS, LAST = 1800, 400  # 18 s; features averaged over the last 4 s


def flown_observations(wind: list[float]) -> list[np.ndarray]:
    """The (N, 44) observations of one episode of the tuned integral controller."""
    cfg = with_overrides(load_config("paper_robust"), **{"disturbances.wind_force": wind,
                                                         "sim.max_steps": STEPS})
    policy = IntegralWrenchController.from_config(cfg, load_gains())
    env = cotransport_env.parallel_env(cfg)
    obs, _ = env.reset(seed=3)
    seen = []
    while env.agents:
        seen.append(np.stack([obs[a] for a in env.agents]))
        obs = env.step(policy.act(obs))[0]
    return cfg, seen


def settled_feature_means(kind: str, cfg, seen) -> np.ndarray:
    """|mean| of each of the 18 error features over robots and the last 4 s, for the residual
    (zero actor, so the flight is the base's) fed the flown observations."""
    policy = ResidualPolicy(lambda x: np.zeros((len(x), 4)), cfg, base=load_gains(),
                            features=kind)
    x = []
    for obs in seen:
        policy.base.wrench(obs)  # the base (its integrators) first, as ResidualPolicy does
        x.append(policy.features(obs))
    x = np.stack(x[-LAST:])[..., :18]
    return np.abs(x.mean(axis=(0, 1)))


@pytest.fixture(scope="module")
def means():
    out = {}
    for w, v in (("calm", (0.0, 0.0, 0.0)), ("wind", (0.5, 0.3, 0.0))):
        cfg, seen = flown_observations(list(v))
        for k in ("own", "equilibrium"):
            out[k, w] = settled_feature_means(k, cfg, seen)
    return out


def test_equilibrium_features_vanish_under_a_constant_wind(means):
    """Every feature's settled mean under 0.58 N of constant wind is within noise of its value
    in calm air (sensor noise alone): at most twice it, or 0.05 scaled units."""
    calm, wind = means["equilibrium", "calm"], means["equilibrium", "wind"]
    assert np.all(wind <= np.maximum(2.0 * calm, 0.05)), np.round(np.c_[calm, wind], 3)


def test_own_features_do_not(means):
    """The features the shipped residual uses hold the settled integrators (I_p, I_R) and the
    base's tilt (e_R): a linear residual then adds a constant the base must fight."""
    calm, wind = means["own", "calm"], means["own", "wind"]
    slots = {"I_p": slice(6, 9), "e_R": slice(9, 12)}
    for name, s in slots.items():
        assert wind[s].max() > 10 * max(calm[s].max(), 0.05), name
