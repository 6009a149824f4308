"""The residual's design rule (issue 18, item 3): under a constant disturbance the
``"equilibrium"`` features vanish once the integral base has settled, while the ``"own"``
features hold the integrators' settled values and the tilt of the base's attitude."""


import numpy as np
import pytest

import cotransport_env
from baselines.integral import IntegralWrenchController
from baselines.residual import ResidualPolicy
from cotransport_env.config import load_config, with_overrides
from cotransport_env.package_data import MODEL_DIR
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
    for w, v in (("calm", (0.0, 0.0, 0.0)), ("wind", (0.5, 0.3, 0.0)),
                 ("vertical", (0.2, -0.2, 0.3))):
        cfg, seen = flown_observations(list(v))
        for k in ("own", "equilibrium"):
            out[k, w] = settled_feature_means(k, cfg, seen)
    return out


def test_equilibrium_features_vanish_under_a_constant_wind(means):
    """Every feature's settled mean under 0.58 N of constant horizontal wind, and under 0.41 N
    with a downward part, is within noise of its value in calm air (sensor noise alone): at
    most twice it, or 0.05 scaled units."""
    calm = means["equilibrium", "calm"]
    for case in ("wind", "vertical"):  # the stress suite's wind_0.58xy and wind_0.41xyz
        wind = means["equilibrium", case]
        assert np.all(wind <= np.maximum(2.0 * calm, 0.05)), (case, np.round(np.c_[calm, wind], 3))


def test_own_features_do_not(means):
    """The features the shipped residual uses hold the settled integrators (I_p, I_R) and the
    base's tilt (e_R): a linear residual then adds a constant the base must fight."""
    calm, wind = means["own", "calm"], means["own", "wind"]
    slots = {"I_p": slice(6, 9), "e_R": slice(9, 12)}
    for name, s in slots.items():
        assert wind[s].max() > 10 * max(calm[s].max(), 0.05), name


def hand_observations() -> np.ndarray:
    """Two robots' observations (2, OBS_DIM) filled field by field (module table of
    ``control.observation``): a 0.9 rad attitude error, different attachments (p_x != p_y)."""
    from scipy.spatial.transform import Rotation

    from cotransport_env.control.observation import OBS_DIM, OBS_SLICES

    obs = np.zeros((2, OBS_DIM))
    fill = {"pos_error": [0.03, -0.02, 0.01], "vel_error": [0.1, 0.2, -0.1],
            "rotation": Rotation.from_rotvec([0.6, -0.4, 0.5]).as_matrix().ravel(),
            "omega": [0.1, -0.2, 0.3], "heading": [1.0, 0.0], "mass": [2.0],
            "inertia": [0.17, 0.17, 0.34, 0.0, 0.0, 0.0], "num_quadrotors": [8.0]}
    for name, v in fill.items():
        obs[:, OBS_SLICES[name]] = v
    for i, (d, alpha) in enumerate([(0.5, 0.3), (0.4, 2.0)]):
        obs[i, OBS_SLICES["attachment"]] = [d, np.cos(alpha), np.sin(alpha)]
    return obs


def test_own_and_gated_features_match_their_documented_definitions():
    """The 54 features after 40 steps of a constant observation, computed here from the module
    table of ``baselines.residual``: ``x = (R^T e_p / 0.05, R^T e_v / 0.1, R^T clip(sum e_p dt,
    0.5) / 0.1, e_R / 0.01, e_w / 0.1, clip(sum e_R dt, 0.2) / 0.02)`` (eqs. 9-10 from
    ``se3_wrench``), stacked ``[x, x p_x, x p_y]`` with ``(p_x, p_y) = d (cos a, sin a) / 0.5``;
    the gated ones times ``r^2 / (1 + r^2)``, ``r = |p_f| / 0.02 m`` of the first-order filtered
    ``e_p`` (``p_f = e_p (1 - (1 - dt / 0.5)^n)`` for a constant error from zero)."""
    from baselines.features import GatedErrorFeatures, OwnErrorFeatures
    from cotransport_env.control.distributed import DistributedWrenchController
    from cotransport_env.control.observation import split_observation
    from cotransport_env.control.se3 import se3_wrench

    cfg = load_config("paper_8quad")
    obs, dt, n = hand_observations(), 0.02, 40
    o = split_observation(obs)
    c = DistributedWrenchController.from_config(cfg)
    cmd = se3_wrench(o["pos_error"], o["vel_error"], o["rotation"], o["omega"], o["ref_acc"],
                     o["ref_jerk"], o["ref_snap"], o["heading"], o["mass"], o["inertia"],
                     c.gains, c.gravity)
    i_R = np.clip(n * dt * cmd.e_R, -0.2, 0.2)
    assert np.any(np.abs(n * dt * cmd.e_R) > 0.25) and np.all(np.abs(n * dt * cmd.e_R) < 0.5)
    Rt = np.swapaxes(o["rotation"], -1, -2)
    body = lambda v: np.einsum("kij,kj->ki", Rt, v)  # noqa: E731
    x = np.concatenate([body(o["pos_error"]) / 0.05, body(o["vel_error"]) / 0.1,
                        body(np.clip(n * dt * o["pos_error"], -0.5, 0.5)) / 0.1,
                        cmd.e_R / 0.01, cmd.e_w / 0.1, i_R / 0.02], -1)
    d, alpha = np.array([0.5, 0.4]), np.array([0.3, 2.0])
    px, py = (d * np.cos(alpha) / 0.5)[:, None], (d * np.sin(alpha) / 0.5)[:, None]
    want = np.concatenate([x, x * px, x * py], -1)
    p_f = o["pos_error"] * (1 - (1 - dt / 0.5) ** n)
    r2 = np.sum(p_f**2, -1, keepdims=True) / 0.02**2
    assert np.all(np.abs(r2 - 1) > 0.5)  # a gate and its inverse differ
    for kind, expected in ((OwnErrorFeatures, want), (GatedErrorFeatures, want * r2 / (1 + r2))):
        f = kind(c, dt)
        for _ in range(n):
            got = f(obs)
        assert got.shape == (2, 54)
        np.testing.assert_allclose(got, expected, rtol=2e-6, atol=1e-6, err_msg=kind.__name__)



def test_equilibrium_features_match_their_documented_definition():
    """The 54 features after 30 steps of a constant observation, computed here from the class
    table of ``EquilibriumFeatures``: the leaky integrals ``L' = x - L / 2 s`` stepped from zero
    are ``L_n = x dt (1 - (1 - dt / 2)^n) / (dt / 2)`` of the body-frame ``R^T e_p`` and of
    ``e_R``; ``e_R``, ``e_w`` those of eqs. (9)-(10) without a base, the base's own
    ``attitude_errors`` with one."""
    from types import SimpleNamespace

    from baselines.features import EquilibriumFeatures
    from cotransport_env.control.distributed import DistributedWrenchController
    from cotransport_env.control.observation import split_observation
    from cotransport_env.control.se3 import se3_wrench

    cfg = load_config("paper_8quad")
    obs, dt, n = hand_observations(), 0.02, 30
    o = split_observation(obs)
    c = DistributedWrenchController.from_config(cfg)
    cmd = se3_wrench(o["pos_error"], o["vel_error"], o["rotation"], o["omega"], o["ref_acc"],
                     o["ref_jerk"], o["ref_snap"], o["heading"], o["mass"], o["inertia"],
                     c.gains, c.gravity)
    Rt = np.swapaxes(o["rotation"], -1, -2)
    body = lambda v: np.einsum("kij,kj->ki", Rt, v)  # noqa: E731
    assert np.abs(body(o["pos_error"]) - o["pos_error"]).max() > 0.005  # the frames differ
    gain = dt * (1 - (1 - dt / 2.0) ** n) / (dt / 2.0)
    d, alpha = np.array([0.5, 0.4]), np.array([0.3, 2.0])
    px, py = (d * np.cos(alpha) / 0.5)[:, None], (d * np.sin(alpha) / 0.5)[:, None]
    tilted = (np.array([[0.02, -0.01, 0.005]] * 2), np.array([[0.1, 0.0, -0.2]] * 2))
    for base, (e_R, e_w) in ((None, (cmd.e_R, cmd.e_w)),
                             (SimpleNamespace(attitude_errors=tilted), tilted)):
        x = np.concatenate([body(o["pos_error"]) / 0.05, body(o["vel_error"]) / 0.1,
                            gain * body(o["pos_error"]) / 0.1, e_R / 0.01, e_w / 0.1,
                            gain * e_R / 0.02], -1)
        want = np.concatenate([x, x * px, x * py], -1)
        f = EquilibriumFeatures(c, dt, base=base)
        for _ in range(n):
            got = f(obs)
        assert got.shape == (2, 54)
        np.testing.assert_allclose(got, want, rtol=2e-6, atol=1e-6, err_msg=str(base))


@pytest.mark.slow
def test_the_stress_residual_holds_height_under_a_vertical_wind():
    """The features vanish at the base's equilibrium, but a residual adds its own stiffness, and the
    base's integrator then settles that much slower: with the tuned ``k_ip`` the equilibrium
    residual still sat 3-4 mm low (high) under a steady 0.3 N push down (up) after 10-20 s, in calm
    air it does not.  ``cotransport_env/data/models/residual_stress.npz`` flies the same weights on
    the tuned base with a vertical ``kip_z`` 8 (``IntegralGains.kip_z``); its mean vertical error
    over the last half is then within 1.5 mm (fresh seeds, not the suites')."""
    from cotransport_env.rollout import run_episodes

    base = ResidualPolicy.load  # both files record their base and switches
    for push in (0.3, -0.3):
        cfg = with_overrides(load_config("paper_robust"),
                             **{"disturbances.wind_force": [0.0, 0.0, push],
                                "disturbances.gust_std": 0.0})
        z = {}
        for name in ("residual_equilibrium", "residual_stress"):
            ep = run_episodes(cfg, base(MODEL_DIR / f"{name}.npz", cfg), [8101, 8102, 8103],
                              record=True)
            e = ep.position - ep.reference
            z[name] = 1e3 * np.mean(e[:, ep.time > 0.5 * ep.time[-1], 2]) * np.sign(push)
        assert z["residual_equilibrium"] > 2.5, z  # the settled offset, along the push
        assert abs(z["residual_stress"]) < 1.5, z
