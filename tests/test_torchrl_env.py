"""The native batched TorchRL env (``cotransport_env.integrations.torchrl``): TorchRL's own spec
checker, each copy against the PettingZoo env with the same seed (including partial resets),
bad actions, the attributes TorchRL's tutorials read from ``VmasEnv``, and TorchRL's multi-agent
PPO tutorial: its loop, and (slow) its own code with only the env line changed."""

import runpy
import warnings
from pathlib import Path

import numpy as np
import pytest

import cotransport_env
from cotransport_env.envs.parallel import INFO_KEYS

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from cotransport_env.integrations.torchrl import CoTransportTorchEnv  # noqa: E402

SMALL = {"num_quadrotors": 4, "f_max": 1.8}  # 4 robots that lift the 2 kg payload
TUTORIAL = Path(__file__).resolve().parent / "tutorials" / "torchrl_multiagent_ppo.py"


@pytest.mark.parametrize("mode", ["thrust", "residual"])
def test_check_env_specs_and_rollout_truncates_at_max_steps(mode):
    env = CoTransportTorchEnv(3, "paper_robust", seed=0, action_mode=mode, max_steps=12,
                              **SMALL)
    check_env_specs(env)
    assert env.batch_size == (3,) and env.reset_keys == ["_reset"]
    assert env.full_observation_spec["state"].dtype == torch.float32
    first = env.reset()
    kept = first.clone()
    td = env.rollout(30, break_when_any_done=False)
    assert (first == kept).all(), "a step changed the tensors of an earlier reset"
    assert td["next", "agents", "observation"].shape == (3, 30, 4, 44)
    assert set(td["next", "agents", "info"].keys()) == set(INFO_KEYS)
    assert td["next", "state"].dtype == torch.float32
    if mode == "residual":  # the controller flies all 12 steps: truncated twice, in step
        ends = td["next", "truncated"][..., 0]
        assert [row.nonzero().flatten().tolist() for row in ends] == [[11, 23]] * 3
        assert not td["next", "terminated"].any()


def _run_both(mode, B, steps, seed, max_steps):
    """Step the batched env and B PettingZoo envs (seeds seed + m) with the same random
    actions; yield per step the TorchRL data and the PettingZoo results of every copy."""
    env = CoTransportTorchEnv(B, "paper_robust", seed=seed, action_mode=mode,
                              max_steps=max_steps, **SMALL)
    pars = [cotransport_env.parallel_env("paper_robust", action_mode=mode,
                                         max_steps=max_steps, **SMALL) for _ in range(B)]
    first = [p.reset(seed=seed + m) for m, p in enumerate(pars)]
    td = env.reset()
    yield None, td, first, pars
    rng = np.random.default_rng(1)
    for _ in range(steps):
        a = rng.uniform(-1, 1, (B, 4, 4)).astype(np.float32)
        td["agents", "action"] = torch.from_numpy(a)
        out, td = env.step_and_maybe_reset(td)
        results = []
        for m, p in enumerate(pars):
            res = p.step({ag: a[m, i] for i, ag in enumerate(p.agents)})
            restart = p.reset() if not p.agents else None  # seedless: continues the generator
            results.append((res, restart))
        yield out, td, results, pars


@pytest.mark.parametrize("mode", ["thrust", "residual"])
def test_each_copy_flies_as_the_parallel_env_seeded_seed_plus_m(mode):
    """Copy m of the batch, reset partially by TorchRL whenever it ends, matches a PettingZoo
    env reset with seed 100 + m (and seedlessly after each end) under the same actions."""
    B, partial = 4, 0
    # thrust mode: random thrusts drop the payload out of the tube at steps 83-90, one copy
    # at a time; residual mode: the controller flies, truncated every 15 steps
    steps, max_steps = (100, 200) if mode == "thrust" else (40, 15)
    runs = _run_both(mode, B, steps=steps, seed=100, max_steps=max_steps)
    _, td, first, pars = next(runs)
    for m, (obs, _) in enumerate(first):
        np.testing.assert_array_equal(td["agents", "observation"][m].numpy(),
                                      np.stack(list(obs.values())))
        np.testing.assert_array_equal(td["state"][m].numpy(), pars[m].state())
    for out, td, results, pars in runs:
        nxt = out["next"]
        done = nxt["done"][:, 0].numpy()
        partial += bool(done.any() and not done.all())
        for m, ((obs, rew, term, trunc, infos), restart) in enumerate(results):
            np.testing.assert_array_equal(nxt["agents", "observation"][m].numpy(),
                                          np.stack(list(obs.values())))
            np.testing.assert_allclose(nxt["agents", "reward"][m, :, 0].numpy(),
                                       list(rew.values()), rtol=1e-6)
            assert bool(nxt["terminated"][m, 0]) == term["quad_0"]
            assert bool(nxt["truncated"][m, 0]) == trunc["quad_0"]
            info = nxt["agents", "info"][m]
            for key in INFO_KEYS:
                want = np.array([i[key] for i in infos.values()])
                np.testing.assert_allclose(info[key].numpy(), want, rtol=1e-6, err_msg=key)
            if restart is None:
                np.testing.assert_array_equal(nxt["state"][m].numpy(), pars[m].state())
            else:  # the root of the next step is the new episode's first observation
                np.testing.assert_array_equal(td["agents", "observation"][m].numpy(),
                                              np.stack(list(restart[0].values())))
                np.testing.assert_array_equal(td["state"][m].numpy(), pars[m].state())
                assert not td["done"][m].any()
    if mode == "thrust":  # random thrusts crash the copies at different steps
        assert partial >= 2, "no partial reset happened: the test proves nothing about them"


def test_nonfinite_actions_raise_or_are_replaced_and_counted():
    env = CoTransportTorchEnv(2, "paper_8quad", seed=0, **SMALL)
    td = env.reset()
    a = torch.zeros(2, 4, 4)
    a[1, 2, 3] = float("nan")
    td["agents", "action"] = a
    with pytest.raises(ValueError, match=r"environment 1, robot quad_2.*not finite"):
        env.step(td)
    env = CoTransportTorchEnv(2, "paper_8quad", seed=0, **{"env.nonfinite_action": "replace"},
                              **SMALL)
    td = env.reset()
    td["agents", "action"] = a
    replaced = env.step(td)["next", "agents", "info", "nonfinite_replaced"]
    assert replaced.tolist() == [[0, 0, 0, 0], [0, 0, 1, 0]]


def test_step_before_reset_is_refused():
    env = CoTransportTorchEnv(2, "paper_8quad", **SMALL)
    with pytest.raises(RuntimeError, match=r"reset\(\) first"):
        env.step(env.full_action_spec.zero())


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="num_envs = 0"):
        CoTransportTorchEnv(0)
    with pytest.raises(ValueError, match="group = 'state'"):
        CoTransportTorchEnv(1, group="state")
    with pytest.raises(ValueError, match="seed = -1"):
        CoTransportTorchEnv(1, seed=-1)


def test_multi_agent_ppo_tutorial_loop_trains():
    """TorchRL's multi-agent PPO tutorial (MultiAgentMLP actor and centralised critic,
    ClipPPOLoss with GAE) runs on the batched env: finite losses, the weights move, and the
    collected batches have the env's shapes with truncations at max_steps."""
    from tensordict.nn import TensorDictModule
    from tensordict.nn.distributions import NormalParamExtractor
    from torch import nn
    try:
        from torchrl.collectors import Collector
    except ImportError:  # torchrl < 0.12 (BenchMARL's venv)
        from torchrl.collectors import SyncDataCollector as Collector
    from torchrl.data.replay_buffers import ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.data.replay_buffers.storages import LazyTensorStorage
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.manual_seed(0)
    B, T, iters = 8, 10, 3
    env = CoTransportTorchEnv(B, "paper_robust", seed=0, action_mode="residual",
                              max_steps=15, **SMALL)
    n_obs = env.observation_spec["agents", "observation"].shape[-1]
    n_act = env.full_action_spec["agents", "action"].shape[-1]
    actor_net = nn.Sequential(
        MultiAgentMLP(n_agent_inputs=n_obs, n_agent_outputs=2 * n_act, n_agents=env.n_agents,
                      centralised=False, share_params=True, depth=2, num_cells=32,
                      activation_class=nn.Tanh),
        NormalParamExtractor())
    actor = TensorDictModule(actor_net, in_keys=[("agents", "observation")],
                             out_keys=[("agents", "loc"), ("agents", "scale")])
    spec = env.full_action_spec["agents", "action"]
    policy = ProbabilisticActor(actor, spec=env.action_spec,
                                in_keys=[("agents", "loc"), ("agents", "scale")],
                                out_keys=[("agents", "action")], distribution_class=TanhNormal,
                                distribution_kwargs={"low": spec.space.low[0, 0],
                                                     "high": spec.space.high[0, 0]},
                                return_log_prob=True)
    critic = TensorDictModule(
        MultiAgentMLP(n_agent_inputs=n_obs, n_agent_outputs=1, n_agents=env.n_agents,
                      centralised=True,
                      share_params=True, depth=2, num_cells=32, activation_class=nn.Tanh),
        in_keys=[("agents", "observation")], out_keys=[("agents", "state_value")])
    collector = Collector(env, policy, frames_per_batch=B * T, total_frames=B * T * iters)
    buffer = ReplayBuffer(storage=LazyTensorStorage(B * T),
                          sampler=SamplerWithoutReplacement(), batch_size=B * T // 2)
    loss_module = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=0.2,
                              entropy_coeff=1e-3, normalize_advantage=False)
    loss_module.set_keys(reward=("agents", "reward"), action=("agents", "action"),
                         value=("agents", "state_value"), done=("agents", "done"),
                         terminated=("agents", "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss_module.parameters(), 3e-4)
    before = [p.detach().clone() for p in loss_module.parameters()]
    truncations = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for data in collector:
            assert data.batch_size == (B, T)
            shape = data.get_item_shape(("next", "agents", "reward"))
            for key in ("done", "terminated"):
                data.set(("next", "agents", key),
                         data.get(("next", key)).unsqueeze(-1).expand(shape))
            truncations += int(data["next", "truncated"].sum())
            with torch.no_grad():
                loss_module.value_estimator(data, params=loss_module.critic_network_params,
                                            target_params=loss_module.target_critic_network_params)
            buffer.extend(data.reshape(-1))
            for _ in range(2):
                for _ in range(2):
                    loss = loss_module(buffer.sample())
                    total = loss["loss_objective"] + loss["loss_critic"] + loss["loss_entropy"]
                    assert torch.isfinite(total)
                    optim.zero_grad()
                    total.backward()
                    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
                    optim.step()
            collector.update_policy_weights_()
    collector.shutdown()
    assert truncations == B * (T * iters // 15), "each copy truncated every 15 steps"
    moved = [not torch.equal(a, p) for a, p in zip(before, loss_module.parameters(),
                                                   strict=True)]
    assert all(moved)


def test_the_attributes_vmas_env_gives_tutorials():
    """What TorchRL's multi-agent tutorials read from ``VmasEnv``, with its layout: one group
    ``agents`` of every robot, reward (B, N, 1) and action (B, N, 4) under it, done flags (B, 1)
    per copy; through a ``TransformedEnv`` too, as the tutorials wrap it."""
    from torchrl.envs import RewardSum, TransformedEnv

    env = CoTransportTorchEnv(3, "paper_robust", max_steps=5, **SMALL)
    assert (env.n_agents, env.num_envs) == (4, 3)
    assert env.group_map == {"agents": ["quad_0", "quad_1", "quad_2", "quad_3"]}
    assert env.agent_names_to_indices_map == {f"quad_{i}": i for i in range(4)}
    assert not env.het_specs and env.het_specs_map == {"agents": False}
    assert env.continuous_actions
    assert env.reward_key == ("agents", "reward") and env.action_key == ("agents", "action")
    assert env.full_reward_spec[env.reward_key].shape == (3, 4, 1)
    assert env.full_action_spec[env.action_key].shape == (3, 4, 4)
    assert env.full_action_spec_unbatched[env.action_key].shape == (4, 4)
    assert set(env.done_keys) >= {"done", "terminated"}
    assert all(env.full_done_spec[k].shape == (3, 1) for k in env.done_keys)
    wrapped = TransformedEnv(env, RewardSum(in_keys=[env.reward_key],
                                            out_keys=[("agents", "episode_reward")]))
    assert wrapped.n_agents == 4 and wrapped.group_map == env.group_map
    assert CoTransportTorchEnv(1, "paper_robust", group="quads", **SMALL).group_map == {
        "quads": ["quad_0", "quad_1", "quad_2", "quad_3"]}


@pytest.mark.slow
def test_torchrl_multi_agent_ppo_tutorial_runs_with_only_the_env_line_changed():
    """TorchRL's tutorial file as written (``tests/tutorials/``, its docstring says which
    lines differ): 2 iterations of 60 team frames on 6 copies of 8 robots.  The logged episode
    reward is the sum of the rewards of the episode (every copy flies exactly one 10-step
    episode per batch), and Adam took every step the loop asks for."""
    import matplotlib

    matplotlib.use("Agg")
    if not hasattr(__import__("torchrl.collectors").collectors, "Collector"):
        pytest.skip("the tutorial for torchrl 0.15 uses Collector (torchrl >= 0.12)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ns = runpy.run_path(str(TUTORIAL), run_name="tutorial")
    env, data = ns["env"], ns["tensordict_data"]
    assert env.n_agents == 8 and data.batch_size == (6, 10)
    rewards = data["next", "agents", "reward"]
    assert rewards.shape == (6, 10, 8, 1) and torch.isfinite(rewards).all()
    done = data["next", "agents", "done"]
    assert done[:, -1].all() and not done[:, :-1].any(), "each copy truncates at step 10"
    torch.testing.assert_close(data["next", "agents", "episode_reward"][done],
                               rewards.sum(1).expand(6, 8, 1)[done[:, -1]])
    assert len(ns["episode_reward_mean_list"]) == 2
    assert all(np.isfinite(ns["episode_reward_mean_list"]))
    steps = 2 * 2 * (60 // 30)  # n_iters x num_epochs x minibatches per epoch
    params = list(ns["loss_module"].parameters())
    assert all(int(ns["optim"].state[p]["step"]) == steps for p in params)
