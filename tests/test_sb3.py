"""The single-agent Gymnasium env and the SB3 VecEnv view with parameter sharing."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

import cotransport_env
from cotransport_env.control.observation import OBS_DIM
from cotransport_env.envs.single_agent import CoTransportEnv


@pytest.mark.parametrize("mode", ["thrust", "residual"])
def test_single_agent_env_passes_gymnasium_and_sb3_checkers(mode):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(CoTransportEnv(max_steps=20, action_mode=mode))
        sb3_check_env(CoTransportEnv(max_steps=20, action_mode=mode))
    env = gymnasium.make("cotransport_env/CoTransport-v0", num_quadrotors=2, f_max=3.0,
                         max_steps=5)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2 * OBS_DIM,) and env.action_space.shape == (8,)
    _, r, term, trunc, info = env.step(env.action_space.sample())
    assert type(r) is float and type(term) is bool and info["thrust"].shape == (2, 4)


def _venv(m=3, **kw):
    kw.setdefault("max_steps", 10)
    return cotransport_env.make_sb3_vec_env(num_envs=m, config="paper_robust", **kw)


def test_vec_env_view_shapes_and_sb3_expectations():
    venv = _venv(2)
    assert isinstance(venv, VecEnv) and venv.num_envs == 16
    assert venv.seed(3) == list(range(3, 19))
    obs = venv.reset()
    assert obs.shape == (16, OBS_DIM) and obs.dtype == np.float32
    assert venv.get_attr("render_mode") == [None] * 16 and venv.has_attr("max_steps")
    assert venv.env_is_wrapped(gymnasium.Wrapper, indices=[0, 1]) == [False, False]
    assert venv.env_method("state", indices=[4])[0].shape == (2, 18)
    venv.set_attr("foo", 1)
    assert venv.get_attr("foo", indices=2) == [1]
    for _ in range(10):
        obs, rew, done, infos = venv.step(np.zeros((16, 4), np.float32))
        assert obs.shape == (16, OBS_DIM) and rew.shape == (16,) and rew.dtype == np.float32
        assert done.dtype == bool and len(infos) == 16
        assert np.all(rew[:8] == rew[0]), "the team reward is shared by a copy's robots"
    assert done.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (OBS_DIM,)
    assert not np.array_equal(infos[0]["terminal_observation"], obs[0]), "auto-reset"
    with pytest.raises(ValueError, match=r"shape \(16, 4\)"):
        venv.step(np.zeros((8, 4)))
    with pytest.raises(ValueError, match="copy 1, quad_2.*not finite"):
        venv.step(np.where(np.arange(16)[:, None] == 10, np.nan, np.zeros((16, 4))))


def test_vec_env_infos_of_running_copies_are_distinct_empty_dicts_every_step():
    """The empty infos are reused across steps: one that a caller wrote into is not."""
    venv = _venv(2)
    venv.reset()
    zero = np.zeros((16, 4), np.float32)
    _, _, _, infos = venv.step(zero)
    assert all(type(i) is dict and i == {} for i in infos)
    assert len({id(i) for i in infos}) == 16, "one dict per sub-env"
    infos[3]["mine"] = 1
    _, _, _, again = venv.step(zero)
    assert all(i == {} for i in again) and again is not infos
    assert infos[3] == {"mine": 1}, "what the caller kept is not emptied"


def test_each_copy_equals_the_parallel_env_with_its_seed_across_auto_reset():
    """Copy m with seed s + m N flies as parallel_env reset(seed=s + m N), then reset()."""
    M, N, steps = 3, 8, 25
    venv = _venv(M, action_mode="residual")
    venv.seed(100)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, M * N, 4))
    got = [venv.reset()]
    for a in actions:
        got.append(venv.step(a)[0])
    got = np.stack(got).reshape(steps + 1, M, N, OBS_DIM)
    assert not np.array_equal(got[0, 0], got[0, 1]), "copies are seeded differently"
    for m in range(M):
        env = cotransport_env.parallel_env("paper_robust", max_steps=10, action_mode="residual")
        obs, _ = env.reset(seed=100 + m * N)
        want = [np.stack(list(obs.values()))]
        for a in actions:
            if not env.agents:
                env.reset()
            obs, *_ = env.step({f"quad_{i}": a[m * N + i] for i in range(N)})
            want.append(np.stack(list(obs.values())))
        want = np.stack(want)
        k = np.arange(steps + 1) % 10 != 0  # steps where the venv returns no reset obs
        k[0] = True
        np.testing.assert_array_equal(got[k, m], want[k])


def test_ppo_runs_and_updates_its_policy_on_the_vec_env():
    """A smoke run: SB3 PPO collects rollouts through the VecEnv and takes gradient steps.
    It does not show that PPO learns the task."""
    venv = VecNormalize(VecMonitor(_venv(2, max_steps=40)))
    model = PPO("MlpPolicy", venv, seed=0, n_steps=16, batch_size=64, n_epochs=1, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(256)
    assert model.num_timesteps >= 256
    after = list(model.policy.parameters())
    assert all(bool(p.isfinite().all()) for p in after)
    assert any(not bool((a == b).all()) for a, b in zip(after, before, strict=True))


def test_staggered_auto_reset_keeps_every_copy_equal_to_its_parallel_env():
    """Copy 0 starts falling at the ground and resets alone; the others must not notice."""
    M, N, steps = 3, 8, 12
    venv = _venv(M, max_steps=50)
    probe = cotransport_env.parallel_env("paper_robust")
    probe.reset(seed=0)
    x = probe.state()
    low = x.copy()
    low[2], low[5] = -0.01, 2.0  # 1 cm above ground, falling at 2 m/s
    states = [low, x, x]
    venv.seed(7)
    venv.set_options([{"state": states[m]} for m in range(M) for _ in range(N)])
    got = [venv.reset()]
    dones = []
    for _ in range(steps):
        obs, _, done, _ = venv.step(np.zeros((M * N, 4)))
        got.append(obs)
        dones.append(done.reshape(M, N)[:, 0])
    dones = np.array(dones)
    assert dones[:, 0].any() and not dones[:, 1:].any()
    got = np.stack(got).reshape(steps + 1, M, N, OBS_DIM)
    for m in range(M):
        env = cotransport_env.parallel_env("paper_robust", max_steps=50)
        obs, _ = env.reset(seed=7 + m * N, options={"state": states[m]})
        want = [np.stack(list(obs.values()))]
        for _ in range(steps):
            obs, *_ = env.step({a: np.zeros(4) for a in env.agents})
            if not env.agents:
                obs, _ = env.reset()
            want.append(np.stack(list(obs.values())))
        np.testing.assert_array_equal(got[:, m], np.stack(want))


def test_vec_env_state_is_float32_like_the_observations():
    """Critics take ``state()`` beside the float32 observations (issue 22: a float64 state
    crashed BenchMARL's MAPPO): each copy's row is its true state rounded to float32."""
    M, N = 2, 8
    venv = _venv(M)
    probe = cotransport_env.parallel_env("paper_robust")
    probe.reset(seed=0)
    x = probe.state().astype(float)
    x2 = x.copy()
    x2[0] += 0.25
    venv.set_options([{"state": s} for s in (x, x2) for _ in range(N)])
    obs = venv.reset()
    got = venv.state()
    assert got.dtype == obs.dtype == np.float32 and got.shape == (M, 18)
    np.testing.assert_array_equal(got, np.stack([x, x2]).astype(np.float32))
