"""The PettingZoo environment: official checkers, determinism, actions, reward, infos."""

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils.conversions import parallel_to_aec

import cotransport_env
from baselines import DistributedWrenchController, thrust_to_action
from cotransport_env.control.observation import OBS_DIM, split_observation
from cotransport_env.envs.outcome import REWARD_TERMS

FLEETS = [(1, 5.0), (2, 3.0), (8, 0.9)]  # (N, f_max): the fleet must lift 2 kg


def _make(n, f_max, mode, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # N = 1 is not centro-symmetric
        return cotransport_env.parallel_env(num_quadrotors=n, f_max=f_max, action_mode=mode, **kw)


def _controller_actions(ctrl, obs):
    return {a: ctrl.act(o) for a, o in obs.items()}


@pytest.mark.parametrize("mode", ["thrust", "residual"])
@pytest.mark.parametrize(("n", "f_max"), FLEETS)
def test_pettingzoo_checkers(n, f_max, mode):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(_make(n, f_max, mode, max_steps=25), num_cycles=30)
        parallel_seed_test(lambda: _make(n, f_max, mode, max_steps=25))
        api_test(parallel_to_aec(_make(n, f_max, mode, max_steps=25)), num_cycles=30)


def test_unknown_reset_options_are_said_once_per_env():
    """PettingZoo's parallel_api_test resets with ``options={"options": 1}``: one warning for
    the env however often it resets (issue 35 item 5), again for a new key or a new env."""
    def unknown(record):
        return [str(w.message) for w in record if "unknown reset option" in str(w.message)]

    env = cotransport_env.parallel_env(max_steps=25)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")  # not Python's once-per-line filter: the env's own
        parallel_api_test(env, num_cycles=5)
        for seed in range(3):
            env.reset(seed=seed, options={"options": 1})
    assert len(unknown(rec)) == 1 and "['options']" in unknown(rec)[0]
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        env.reset(options={"options": 1, "bogus": 2})  # only the new key
        cotransport_env.parallel_env(max_steps=25).reset(options={"options": 1})
    assert [m.split(" in ")[0].split("(s) ")[1] for m in unknown(rec)] == [
        "['bogus']", "['options']"]


def test_aec_factory_and_agents():
    aec = cotransport_env.env(max_steps=5)
    aec.reset(seed=1)
    assert aec.possible_agents == [f"quad_{i}" for i in range(8)]


def test_spaces_flags_and_episode_end():
    env = cotransport_env.parallel_env(max_steps=3)
    assert env.render_mode is None and env.max_steps == 3
    a = env.possible_agents[0]
    assert env.observation_space(a) is env.observation_space(a)
    assert env.action_space(a) is env.action_space(a)
    assert env.observation_space(a).dtype == np.float32 and env.state_space.dtype == np.float32
    obs, infos = env.reset(seed=0)
    assert set(infos) == set(env.agents)
    assert obs[a].dtype == np.float32 and obs[a].shape == (OBS_DIM,)
    assert env.state().shape == (18,) and env.state().dtype == np.float32
    for _ in range(3):
        obs, rew, term, trunc, infos = env.step({ag: np.zeros(4) for ag in env.agents})
        assert all(type(v) is float for v in rew.values())
        assert all(type(v) is bool for v in (*term.values(), *trunc.values()))
        assert set(infos) == set(rew)
    assert all(trunc.values()) and not any(term.values()) and env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_reward_terms_sum_to_the_reward_and_infos_are_complete():
    for mode in ("thrust", "residual"):
        env = cotransport_env.parallel_env(action_mode=mode, max_steps=20)
        obs, _ = env.reset(seed=2)
        rng = np.random.default_rng(0)
        while env.agents:
            obs, rew, _, _, infos = env.step({a: rng.uniform(-1, 1, 4) for a in env.agents})
            for a, info in infos.items():
                assert sum(info[f"reward_{k}"] for k in REWARD_TERMS) == pytest.approx(rew[a])
                assert info["thrust"].shape == (4,)
                assert np.all((0 <= info["thrust"]) & (info["thrust"] <= 0.9))
                assert info["position_error"] >= 0 and info["attitude_error"] >= 0
                assert type(info["feasible"]) is bool and type(info["fallback"]) is bool
                if mode == "thrust":
                    assert info["feasible"] is False and info["fallback"] is False


def _rollout(env, seed, steps, rng_seed=7):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(rng_seed)
    out = [np.stack(list(obs.values()))]
    for _ in range(steps):
        obs, rew, *_ = env.step({a: rng.uniform(-0.3, 0.3, 4) for a in env.agents})
        out.append(np.stack(list(obs.values())))
        out.append(np.array(list(rew.values()))[:, None] * np.ones((1, OBS_DIM)))
    return np.concatenate(out)


def test_multistep_determinism_including_reset_and_noise():
    kw = dict(config="paper_robust", action_mode="residual")
    a = _rollout(cotransport_env.parallel_env(**kw), 11, 60)
    b = _rollout(cotransport_env.parallel_env(**kw), 11, 60)
    c = _rollout(cotransport_env.parallel_env(**kw), 12, 60)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:8], c[:8]), "reset observations must depend on the seed"


def test_reset_from_a_given_state():
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    x = env.state()
    x[:3] += [0.05, -0.02, 0.01]
    env.reset(seed=0, options={"state": x})
    np.testing.assert_array_equal(env.state(), x)
    with pytest.raises(ValueError, match="18-vector"):
        env.reset(options={"state": np.zeros(5)})


@pytest.mark.parametrize(
    ("change", "match"),
    [(lambda a: a.pop("quad_3"), r"missing \['quad_3'\]"),
     (lambda a: a.update(quad_99=np.zeros(4)), r"unexpected \['quad_99'\]"),
     (lambda a: a.update(quad_2=np.zeros(3)), r"quad_2.*shape \(3,\).*\(4,\).*\[-1, 1\]"),
     (lambda a: a.update(quad_2=np.array(["a"] * 4)), r"quad_2.*dtype"),
     (lambda a: a.update(quad_5=np.array([0, np.nan, 0, 0])), r"quad_5.*not finite"),
     (lambda a: a.update(quad_5=np.array([0, 0, np.inf, 0])), r"quad_5.*not finite")],
)
def test_bad_actions_are_rejected(change, match):
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    before = env.state()
    actions = {a: np.zeros(4, np.float32) for a in env.agents}
    change(actions)
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    np.testing.assert_array_equal(env.state(), before)
    with pytest.raises(ValueError, match="dict"):
        env.step(np.zeros((8, 4)))


def test_nonfinite_actions_replaced_and_counted_when_configured():
    env = cotransport_env.parallel_env(**{"env.nonfinite_action": "replace"})
    ref = cotransport_env.parallel_env()
    env.reset(seed=0)
    ref.reset(seed=0)
    acts = {a: np.zeros(4) for a in env.agents}
    acts["quad_1"] = np.array([np.nan, 0.0, np.inf, 0.0])
    obs, _, _, _, infos = env.step(acts)
    obs_ref, *_ = ref.step({a: np.zeros(4) for a in ref.agents})
    assert infos["quad_1"]["nonfinite_replaced"] == 2 and infos["quad_0"]["nonfinite_replaced"] == 0
    np.testing.assert_array_equal(obs["quad_0"], obs_ref["quad_0"])


def test_residual_zero_reproduces_thrust_mode_with_the_controller_exactly():
    thrust = cotransport_env.parallel_env("paper_robust", max_steps=150)
    resid = cotransport_env.parallel_env("paper_robust", max_steps=150, action_mode="residual")
    ctrl = DistributedWrenchController.from_env(thrust)
    obs_t, _ = thrust.reset(seed=5)
    obs_r, _ = resid.reset(seed=5)
    while thrust.agents:
        obs_t, rew_t, *_, inf_t = thrust.step(_controller_actions(ctrl, obs_t))
        obs_r, rew_r, *_, inf_r = resid.step({a: np.zeros(4) for a in resid.agents})
        for a in obs_t:
            np.testing.assert_array_equal(obs_t[a], obs_r[a])
            np.testing.assert_array_equal(inf_t[a]["thrust"], inf_r[a]["thrust"])
        assert rew_t == rew_r
    assert not resid.agents


def test_controller_through_parallel_env_tracks_the_figure_eight_like_the_core():
    """Thrust mode, as tests/test_closed_loop.py: 0.1 m initial error, < 5 mm RMS after 8 s,
    no allocation fallbacks."""
    env = cotransport_env.parallel_env(**{"initial.position_error": 0.1})
    ctrl = DistributedWrenchController.from_env(env)
    obs, infos = env.reset(seed=4)
    assert infos["quad_0"]["position_error"] > 0.09
    errs, fallbacks, t = [], 0, []
    while env.agents:
        out = ctrl.compute(np.stack([obs[a] for a in env.agents]))
        fallbacks += int(out.allocation.fallback.sum())
        actions = dict(zip(env.agents, thrust_to_action(out.thrusts, ctrl.f_max), strict=True))
        obs, rew, term, trunc, infos = env.step(actions)
        errs.append(infos["quad_0"]["position_error"])
        t.append(env.sim.time[0])
    errs, t = np.array(errs), np.array(t)
    assert len(errs) == 2000 and not any(term.values())
    assert np.sqrt(np.mean(errs[t >= 8.0] ** 2)) < 5e-3
    assert fallbacks == 0 and errs.max() < 0.11


def test_observation_split_and_config_overrides():
    env = cotransport_env.parallel_env(attachments=[(0.5, 0.0), (0.5, np.pi - 1e-12)],
                                       f_max=3.0, reference="hover")
    obs, _ = env.reset(seed=0)
    parts = split_observation(obs["quad_1"])
    assert parts["num_quadrotors"] == 2 and parts["attachment"][0] == pytest.approx(0.5)
    assert env.config.reference.name == "hover"
    with pytest.raises(ValueError, match="env.action_mode"):
        cotransport_env.parallel_env(action_mode="torque")
    with pytest.warns(UserWarning, match="centro-symmetric"):
        cotransport_env.parallel_env(num_quadrotors=3, f_max=2.0)


def test_trajectory_object_as_reference():
    """The observation's reference terms and errors follow the given trajectory, evaluated at
    t = k dt independently, and differ from those of the default reference."""
    from baselines import DistributedWrenchController
    from cotransport_env.control.observation import split_observation
    from cotransport_env.trajectory import circle

    traj = circle(1.0, 10.0)
    env = cotransport_env.parallel_env(reference=traj, max_steps=150)
    default = cotransport_env.parallel_env(max_steps=150)  # figure-eight, same seed and actions
    ctrl = DistributedWrenchController.from_env(env)
    dt = env.config.sim.control_dt
    obs, _ = env.reset(seed=0)
    obs_default, _ = default.reset(seed=0)
    gap = 0.0
    for k in range(150):
        D = traj.derivatives(np.array(k * dt), 4)  # (5, 3): position ... snap, inertial
        x = env.state()
        o = split_observation(np.stack(list(obs.values())).astype(float))
        for name, want in (("pos_error", x[:3] - D[0]), ("vel_error", x[3:6] - D[1]),
                           ("ref_acc", D[2]), ("ref_jerk", D[3]), ("ref_snap", D[4])):
            np.testing.assert_allclose(o[name], np.broadcast_to(want, o[name].shape),
                                       rtol=1e-6, atol=1e-6, err_msg=f"{name} at step {k}")
        od = split_observation(np.stack(list(obs_default.values())).astype(float))
        gap = max(gap, np.abs(od["ref_acc"] - o["ref_acc"]).max())
        actions = ctrl.act(obs)
        obs, _, _, _, infos = env.step(actions)
        obs_default, *_ = default.step(actions)
    assert gap > 0.01, "the default reference must differ, or this test proves nothing"
    assert max(info["position_error"] for info in infos.values()) < 1e-3, "tracks the circle"


def test_64_quadrotors_run():
    env = cotransport_env.parallel_env(num_quadrotors=64, action_mode="residual", max_steps=20)
    obs, _ = env.reset(seed=0)
    assert len(obs) == 64
    while env.agents:
        obs, rew, term, trunc, infos = env.step({a: np.zeros(4) for a in env.agents})
    assert all(trunc.values()) and infos["quad_63"]["position_error"] < 0.01


@pytest.mark.parametrize(
    ("override", "field"),
    [({"env.tilt_limit": 4.0}, "env.tilt_limit"), ({"residual_scale": -1.0}, "env.residual_scale"),
     ({"env.tube_radius": 0.0}, "env.tube_radius"),
     ({"env.nonfinite_action": "ignore"}, "env.nonfinite_action")],
)
def test_env_config_validation_names_the_field(override, field):
    with pytest.raises(cotransport_env.ConfigError, match=field.replace(".", r"\.")):
        cotransport_env.parallel_env(**override)


def test_termination_ends_all_agents_together_with_the_penalty():
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    x = env.state()
    x[2], x[5] = -0.005, 1.0  # 5 mm above ground, falling
    env.reset(seed=0, options={"state": x})
    _, rew, term, trunc, infos = env.step({a: np.zeros(4) for a in env.agents})
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    assert infos["quad_3"]["terminated_ground"] is True
    assert not any(infos["quad_3"][f"terminated_{k}"] for k in ("nonfinite", "tilt", "tube"))
    assert infos["quad_3"]["reward_termination"] == -10.0
