"""The recipes of train/ppo_residual.py: by default a residual on the wrench observer from a
zero start; with --init, PPO on top of the ARS residual (train/ppo/recipe.py)."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.model_file import FEATURE_DIM
from baselines.residual import (
    ResidualPolicy,
    load_actor,
    load_actor_and_options,
)
from cotransport_env.config import load_config
from cotransport_env.package_data import MODEL_DIR
from cotransport_env.rollout import run_episodes
from train import ppo_residual
from train.ppo import model as ppo_model
from train.ppo import options as ppo_options
from train.ppo import recipe as ppo_recipe
from train.ppo import run as ppo_run

ARS = MODEL_DIR / "residual.npz"


@pytest.mark.parametrize("layers", [1, 2])
def test_passthrough_mlp_is_the_linear_map_at_the_start(layers):
    """relu(x) - relu(-x) = x: the MLP with V = 0 is exactly W x, for any x."""
    rng = np.random.default_rng(1)
    W = rng.standard_normal((4, FEATURE_DIM)).astype(np.float32)
    actor = ppo_recipe.passthrough_layers(W, 16, layers, rng)
    assert [w.shape for w in actor.weights] == [(124, 54)] + [(124, 124)] * (layers - 1) + \
        [(4, 124)] and actor.activation == "relu"
    x = 5 * rng.standard_normal((300, FEATURE_DIM)).astype(np.float32)
    np.testing.assert_allclose(actor(x), x @ W.T, rtol=1e-5, atol=1e-4)
    assert np.all(actor(np.zeros((1, FEATURE_DIM))) == 0)  # bias-free: zero errors, zero action


def test_log_reward_by_hand():
    e0, tube = ppo_recipe.E0, 1.0
    r = ppo_recipe.log_error_reward(np.array([0.0, e0, 3 * e0, e0]),
                                    np.array([False, False, False, True]), tube)
    cost_tube = ppo_recipe.TERMINATION_STEPS * np.log(1 + (tube / e0) ** 2)
    np.testing.assert_allclose(r, [0.0, -np.log(2), -np.log(10), -np.log(2) - cost_tube],
                               rtol=1e-6)


def _observations(cfg, steps=60):
    """Observations (K, N, 44) of a few steps of the tuned-integral flight (3 episodes)."""
    from cotransport_env.envs.task import TransportTask

    task = TransportTask(cfg, 3)
    obs = task.reset([np.random.default_rng(s) for s in (5, 6, 7)])
    pol = ResidualPolicy.load(ARS, cfg)
    pol.reset()
    out = []
    for _ in range(steps):
        out.append(obs.copy())
        f, _ = pol.thrusts_and_fallback(obs)
        from cotransport_env.control.policy import thrust_to_action

        obs = task.step(thrust_to_action(f, pol.controller.f_max)).obs
    return out


PPO_ALONE = ["--teacher", "none", "--saturation-gated", "--residual-scale", "0.1"]
"""PPO without the teacher stage, saturation-gated, at the scenario's scale: the default until
session 13."""
SHIPPED = MODEL_DIR / "residual_stress.npz"
STRESS_OPTIONS = ["--init", str(SHIPPED), "--base", "integral_stress", *PPO_ALONE]
"""The options of a run on the shipped ARS residual (the default recipe until issue 29)."""
ARS_OPTIONS = ["--init", str(ARS), "--features", "own", "--base", "integral_tuned",
               "--no-saturation-gated", "--teacher", "none", "--residual-scale", "0.1"]
"""The options of a run on cotransport_env/data/models/residual.npz (own features, no vertical
gain or switches)."""
SCHEDULED = ["--saturation-scheduled", *PPO_ALONE]
"""A zero start on the observer base with its attitude gains scheduled near saturation."""
REBASED = MODEL_DIR / "residual_stress_observer.npz"
OBSERVER_ARS = ["--init", str(REBASED), "--saturation-scheduled", *PPO_ALONE]
"""Session 12's recipe (models/README.md): the shipped ARS residual's W on the scheduled
observer base."""


def _team(scenario):
    six = {"attachments.num_quadrotors": 6}
    return load_config("paper_robust", **six) if scenario == "n6" else \
        load_config("paper_robust", **six, **{"quadrotor.f_max": 0.86}) \
        if scenario == "n6_saturated" else load_config(scenario)


@pytest.mark.parametrize("start", ["default", "shipped", "ars", "scheduled", "observer_ars"])
@pytest.mark.parametrize("scenario", ["paper_robust", "n6", "n6_saturated"])
def test_recipe_starts_exactly_at_its_init(scenario, start, tmp_path):
    """At initialisation the actor's thrusts are those of its start, through ResidualPolicy
    on the options the zip records: by default (a zero residual on ``--base observer``) the
    ``observer`` row of train/evaluate.py, built by its own code; with ``--init`` the policy
    file (the shipped policy, with its base, features and saturation switches, or the first
    ARS residual); with ``--saturation-scheduled`` the tuned observer whose attitude gains are
    scheduled (``SATURATION_ATTITUDE_GAIN``), built directly; on the paper's team, N = 6 (91 %
    hover: the margin clip acts) and the stress suite's n6_saturated (95 %: the saturation
    gate and the gain schedule act too)."""
    from baselines.integral import SATURATION_ATTITUDE_GAIN
    from baselines.observer import ObserverWrenchController
    from train.evaluation.run import make_policies
    from train.tune_observer import load_observer_base

    args = ppo_options.parse_args(["--mixture", "none", "--n-steps", "4", "--batch-size", "32",
                                   "--num-envs", "1"] + {"default": [],
                                                         "shipped": STRESS_OPTIONS,
                                                         "ars": ARS_OPTIONS,
                                                         "scheduled": SCHEDULED,
                                                         "observer_ars": OBSERVER_ARS}[start])
    cfg = _team(scenario)
    base = ppo_run.base_gains(args.base)
    env = ppo_model.run_env(args, ppo_run.resolve_config(args), 0, base, None)
    model = ppo_model.build_model(args, env, tmp_path, base)
    model.save(tmp_path / "m.zip")
    ppo = ResidualPolicy.load(tmp_path / "m.zip", cfg)
    row = make_policies(["observer"], {})["observer"]
    observer = row(cfg)  # the unscheduled row, flown beside the reference
    ref = {"default": row(cfg),
           "scheduled": ObserverWrenchController.from_config(
               cfg, load_observer_base().integral, SATURATION_ATTITUDE_GAIN,
               observer=load_observer_base().observer),
           "shipped": ResidualPolicy.load(SHIPPED, cfg) if start == "shipped" else None,
           "ars": ResidualPolicy.load(ARS, cfg) if start == "ars" else None,
           "observer_ars": ResidualPolicy.load(REBASED, cfg)}[start]
    assert ppo.saturation_gated == (start not in ("ars", "default"))  # the default: no gate
    ppo.reset(), ref.reset(), observer.reset()
    moved = 0.0
    for obs in _observations(cfg):
        f_ppo, f_ref = ppo.thrusts_and_fallback(obs)[0], ref.thrusts_and_fallback(obs)[0]
        np.testing.assert_allclose(f_ppo, f_ref, rtol=0, atol=1e-5)  # N
        moved = max(moved, float(np.abs(f_ref - observer.thrusts_and_fallback(obs)[0]).max()))
    if start == "scheduled":  # the schedule acts on the saturated team only
        assert (moved > 1e-3) == (scenario == "n6_saturated")


def test_rebased_file_is_the_shipped_ars_residual_on_the_scheduled_observer():
    """residual_stress_observer.npz holds residual_stress.npz's weights unchanged and the
    record of a run with --saturation-scheduled on the default (observer) base, so that
    --init accepts it there; its base is the tuned observer row's, scheduled."""
    from train.tune_observer import load_observer_base

    rebased, options = load_actor_and_options(REBASED)
    shipped = load_actor(SHIPPED)
    assert len(rebased.weights) == 1
    np.testing.assert_array_equal(rebased.weights[0], shipped.weights[0])
    np.testing.assert_array_equal(rebased.biases[0], 0.0)
    assert options == {"base": load_observer_base(),
                       "features": "equilibrium", "team_scaled": True, "margin_clipped": True,
                       "saturation_gated": True, "saturation_scheduled": True}
    args = ppo_options.parse_args(OBSERVER_ARS)
    W = ppo_model.linear_init(args, ppo_run.base_gains(args.base))
    np.testing.assert_array_equal(W, shipped.weights[0])


@pytest.mark.parametrize("init", [SHIPPED, ARS])
def test_training_env_applies_the_residual_as_the_policy_does(init):
    """The training env's thrusts equal those of the policy file flown by ResidualPolicy for
    the same actions, on a team near saturation (N = 6) where every switch acts; the env of
    session 8 applied no saturation gate, so a PPO start on the shipped policy flew another
    policy than the one it was initialised from."""
    from train.runs.scenario_mix import base_residual_vec_env

    cfg = _team("n6")
    actor, options = load_actor_and_options(init)
    ref = ResidualPolicy(actor, cfg, **options)
    ref.reset()
    sent = []

    class Raw:  # a thrust-mode VecEnv replaying fixed observations, recording the actions
        num_envs, observation_space, action_space = 6, None, None

        def __init__(self, frames):
            self.frames, self.t = frames, 0
            import gymnasium

            self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (44,))
            self.action_space = gymnasium.spaces.Box(-1, 1, (4,))
            self.render_mode = None

        def reset(self):
            self.t = 0
            return self.frames[0]

        def step_async(self, a):
            sent.append(np.array(a))

        def step_wait(self):
            self.t += 1
            return self.frames[self.t], np.zeros(6), np.zeros(6, bool), [{}] * 6

    frames = [o[0] for o in _observations(cfg, 30)]
    from cotransport_env.control.policy import thrust_to_action

    env = base_residual_vec_env(Raw(frames), ResidualPolicy(None, cfg, **options))
    x = env.reset()
    gated = 0
    for t in range(len(frames) - 1):
        env.step_async(actor(x))
        f, fallback = ref.thrusts_and_fallback(frames[t])
        gated += int(np.any(fallback))
        np.testing.assert_allclose(sent[-1], thrust_to_action(f, ref.controller.f_max),
                                   atol=1e-5)
        x = env.step_wait()[0]
    assert gated > 0  # the saturation gate had steps to act on


def test_frozen_linear_part_moves_only_the_correction(tmp_path):
    """With --no-train-linear a PPO update changes U and V (the ReLU correction) and leaves
    every weight of the linear part W x (pass-through units, output [W, -W]) as it was."""
    args = ppo_options.parse_args(["--mixture", "none", "--n-steps", "8", "--batch-size", "64",
                                   "--num-envs", "1", "--n-epochs", "2", "--no-train-linear",
                                   "--learning-rate", "1e-2", "--hidden", "8"]
                                  + STRESS_OPTIONS)
    base = ppo_run.base_gains(args.base)
    env = ppo_model.run_env(args, ppo_run.resolve_config(args), 0, base, None)
    model = ppo_model.build_model(args, env, tmp_path, base)
    before = [w.copy() for w in load_actor(_saved(model, tmp_path / "a.zip")).weights]
    model.learn(64)
    after = load_actor(_saved(model, tmp_path / "b.zip")).weights
    h = args.hidden
    np.testing.assert_array_equal(after[0][h:], before[0][h:])
    np.testing.assert_array_equal(after[-1][:, h:], before[-1][:, h:])
    assert not np.array_equal(after[-1][:, :h], before[-1][:, :h])  # V moved
    assert not np.array_equal(after[0][:h], before[0][:h])  # U moved


def _saved(model, path):
    model.save(path)
    return path


@pytest.mark.slow
def test_default_recipe_trains_a_few_hundred_steps_and_resumes(tmp_path, capsys):
    """The plain command's recipe (the observer mixture, a zero start on the observer, log
    reward, critic warm-up), shrunk: it trains, validates against the base by the relative
    score, resumes, and its best.npz is a tanh actor whose record rebuilds the tuned
    observer base, flyable by ResidualPolicy.load."""
    from baselines.observer import ObserverBase
    from train.tune_observer import load_observer_base

    run = tmp_path / "run"
    small = ["--n-steps", "2", "--batch-size", "167", "--n-epochs", "1", "--eval-freq", "300",
             "--eval-episodes", "1", "--eval-steps", "30", "--critic-warmup", "300",
             "--confirm-episodes", "8", "--teacher-iterations", "1", "--teacher-steps", "2",
             "--no-progress-bar"]
    ppo_residual.main(["--total-timesteps", "300", "--run-dir", str(run)] + small)
    state = json.loads((run / "state.json").read_text())
    assert state["num_timesteps"] >= 300 and len(state["scores"]) >= 1
    capsys.readouterr()
    ppo_residual.main(["--resume", str(run), "--total-timesteps", "700", "--no-progress-bar"])
    state = json.loads((run / "state.json").read_text())
    assert state["num_timesteps"] >= 700 and state["resumes"] == 1
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith(f"result: {run / 'best.zip'} is ")
    assert (" is its start (the zero residual)" in last) == (state["result"]["file"] == "start")
    steps = [s for s, _ in state["scores"]]
    assert steps == sorted(set(steps))
    actor, options = load_actor_and_options(run / "best.npz")
    assert actor.activation == "tanh" and len(actor.weights) == 2
    assert isinstance(options["base"], ObserverBase) and not options["saturation_gated"]
    assert options["base"] == load_observer_base()
    cfg = load_config("paper_robust")
    ep = run_episodes(cfg, ResidualPolicy.load(run / "best.npz", cfg), [3], 20)
    assert not ep.terminated.any()


def test_team_noise_shares_one_draw_per_team_and_keeps_each_robots_marginal(tmp_path):
    """--team-noise: after every gSDE draw the robots of one task copy hold the same
    exploration matrix and robots of different copies do not (a mixture of N = 8 and N = 6
    teams); each matrix is still one N(0, std^2) draw, so a robot's action keeps its
    marginal: over many draws the entries' standard deviation is the policy's std."""
    import torch

    mix = tmp_path / "mix.yaml"
    mix.write_text("copies:\n  - {base: paper_robust, copies: 2}\n"
                   "  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}\n")
    args = ppo_options.parse_args(["--mixture", str(mix), "--n-steps", "8", "--batch-size",
                                   "64", "--team-noise"])
    base = ppo_run.base_gains(args.base)
    env = ppo_model.run_env(args, ppo_run.resolve_config(args), 0, base,
                            ppo_run.run_mixture(args))
    assert env.num_envs == 22 and env.teams.tolist() == [0] * 8 + [1] * 8 + [2] * 6
    model = ppo_model.build_model(args, env, tmp_path, base)
    draws = []
    for _ in range(200):
        model.policy.reset_noise(env.num_envs)
        E = model.policy.action_dist.exploration_matrices
        for team in (range(8), range(8, 16), range(16, 22)):
            assert all(torch.equal(E[i], E[team[0]]) for i in team)
        assert not torch.equal(E[0], E[8]) and not torch.equal(E[8], E[16])
        draws.append(E[0].detach().numpy().copy())
    std = model.policy.action_dist.get_std(model.policy.log_std).detach().numpy()
    ratio = np.std(draws, axis=0) / std
    assert abs(np.median(ratio) - 1) < 0.05


def test_a_checkpoint_replaces_the_start_only_beyond_the_noise():
    """beats_start by hand: per episode the score is -(log(w / w0) + log(s / s0)) / 2; equal
    episodes do not beat the start, 10 % lower RMS on every episode does (score log(1/0.9)
    each, zero spread), and a mean gain carried by half the episodes against losses on the
    other half does not (its t interval straddles zero)."""
    rng = np.random.default_rng(0)
    start = [{"rms_pos": rng.uniform(0.02, 0.05, 6), "ss_rms_pos": rng.uniform(0.002, 0.005, 6)}
             for _ in range(3)]

    def scaled(f):
        return [{k: m[k] * f for k in m} for m in start]

    assert not ppo_recipe.beats_start(scaled(1.0), start)
    assert ppo_recipe.beats_start(scaled(0.9), start)
    mixed = scaled(np.array([0.7, 1.15] * 3))  # mean score +0.11, but half the episodes lose
    r = -np.log([0.7, 1.15] * 9)
    assert r.mean() > 0
    assert not ppo_recipe.beats_start(mixed, start)
    assert not ppo_recipe.beats_start(scaled(1.05), start)


def test_a_resumed_run_keeps_what_its_zip_does_not_hold(tmp_path):
    """No zip holds the frozen linear part, the frozen biases or the team noise: a resumed run
    has them again (gradients reach V only, biases take none, one draw per team)."""
    import torch

    run = tmp_path / "run"
    small = ["--mixture", "none", "--num-envs", "2", "--n-steps", "4", "--batch-size", "32",
             "--eval-episodes", "1", "--eval-steps", "5", "--critic-warmup", "0", "--hidden",
             "8", "--no-train-linear", "--no-progress-bar"] + STRESS_OPTIONS
    ppo_residual.main(["--total-timesteps", "64", "--run-dir", str(run)] + small)
    argv = ["--resume", str(run)]
    model = ppo_run.resume_run(ppo_options.parse_args(argv), ppo_options.given_options(argv))[3]
    policy = model.policy
    policy.reset_noise(16)
    E = policy.action_dist.exploration_matrices
    assert all(torch.equal(E[i], E[0]) for i in range(8)) and not torch.equal(E[0], E[8])
    x = torch.randn(5, FEATURE_DIM)
    policy.action_net(policy.mlp_extractor.forward_actor(x)).sum().backward()
    grad = policy.action_net.weight.grad
    assert grad[:, :8].abs().max() > 0 and grad[:, 8:].abs().max() == 0  # V only, not [W, -W]
    assert not any(m.bias.requires_grad for m in [policy.action_net] + [
        m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)])


def test_saturation_schedule_needs_an_integral_base():
    """--saturation-scheduled raises the attitude gains of an integral (or observer) base; with
    --base controller it is refused before anything is built, naming the option."""
    from train.common import UsageError

    with pytest.raises(UsageError, match=r"--saturation-scheduled True is invalid; allowed: "
                                         r"False with --base controller"):
        ppo_options.check_args(ppo_options.parse_args(["--base", "controller", "--teacher",
                                                       "none", "--saturation-scheduled"]))
    for base in ("integral_tuned", "observer"):
        args = ppo_options.parse_args(["--base", base, "--saturation-scheduled"])
        ppo_options.check_args(args)
        assert ppo_options.switches(args)["saturation_scheduled"]
    assert not ppo_options.switches(ppo_options.parse_args([]))["saturation_scheduled"]
    assert ppo_options.switches(ppo_options.parse_args(["--base", "integral_stress"])
                                )["saturation_scheduled"]
