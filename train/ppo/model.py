"""What ``train/ppo_residual.py`` trains, built from its checked options: the feature VecEnv
(the controller in residual mode, or an integral base or a scenario mixture run in Python, under
reward-only normalisation) and the PPO model (a zero-start residual, or the ARS linear residual
plus a ReLU correction, ``train.ppo.recipe``).  The run around them: ``train.ppo.run``.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

from baselines.features import FEATURE_DIM, OwnErrorFeatures
from baselines.integral import IntegralGains
from baselines.model_file import ModelFileError
from baselines.residual import (
    ResidualPolicy,
    base_record,
    load_actor_and_options,
    scale_from_record,
)
from cotransport_env.config import Config
from cotransport_env.control.distributed import DistributedWrenchController
from train.common import UsageError
from train.ppo.history import history_vec_env
from train.ppo.options import Args, history_options, optional, switches
from train.ppo.privileged import mask_privileged_inputs, privileged_vec_env
from train.ppo.recipe import PASS, init_from_linear, log_reward_vec_env, position_reward_config
from train.runs.scenario_mix import Mixture, base_residual_vec_env, make_mixture_vec_env


def make_env(cfg: Config, num_envs: int, seed: int, base: IntegralGains | None = None,
             mixture: Mixture | None = None, features: str = "own", reward: str = "env",
             gamma: float = 0.99, privileged: bool = False, history: tuple[int, int] = (1, 1),
             **switches: bool) -> object:
    """Feature VecEnv under reward-only VecNormalize (discount ``gamma``): on the controller in
    residual mode (see :func:`feature_vec_env`) or, with an integral ``base`` or a ``mixture``
    (whose copies then replace the ``num_envs`` copies of ``cfg``), other ``features`` or a
    switch on (``baselines.residual.SWITCHES``), on the base run in Python over thrust-mode
    copies: the residual task of ``ResidualPolicy(cfg, base, features, switches)``
    (``train.runs.scenario_mix.base_residual_vec_env``).  ``reward="log"``:
    ``train.ppo.recipe.log_error_reward`` instead of the env's; ``history``: ``(frames,
    stride)`` of each robot's stack of its own features (``train.ppo.history``);
    ``privileged``: the team's privileged state appended to every observation
    (``train.ppo.privileged``)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from cotransport_env.envs.sb3 import make_sb3_vec_env

    shaped = reward == "log"
    task = position_reward_config if shaped else (lambda c: c)
    if base is None and mixture is None and features == "own" and not shaped \
            and not any(switches.values()):
        raw = make_sb3_vec_env(num_envs, cfg, seed=seed)
        venv = feature_vec_env(raw, cfg)
    else:
        thrust_cfg = task(replace(cfg, env=replace(cfg.env, action_mode="thrust")))
        raw = make_sb3_vec_env(num_envs, thrust_cfg, seed=seed) if mixture is None else \
            make_mixture_vec_env(replace(mixture, configs=tuple(task(c) for c in
                                                                 mixture.configs)), seed)
        policy = ResidualPolicy(None, cfg, base=base, features=features, **switches)
        venv = base_residual_vec_env(raw, policy)
        if shaped:
            venv = log_reward_vec_env(venv, cfg.env.tube_radius)
    venv = history_vec_env(venv, *history)
    if privileged:
        venv = privileged_vec_env(venv, raw)
    return VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=gamma)


def run_env(args: Args, cfg: Config, seed: int, base: IntegralGains | None,
            mixture: Mixture | None) -> object:
    """:func:`make_env` with the run's options."""
    return make_env(cfg, args.num_envs, seed, base, mixture, args.features, args.reward,
                    args.gamma, args.privileged_critic, (args.history, args.history_stride),
                    **switches(args))


def feature_vec_env(venv: object, cfg: Config) -> object:
    """Wrap a residual-mode SB3 VecEnv so that each sub-env (robot) observes its own features."""
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class FeatureVecEnv(VecEnvWrapper):
        def __init__(self) -> None:
            box = spaces.Box(-np.inf, np.inf, (FEATURE_DIM,), np.float32)
            super().__init__(venv, observation_space=box)
            self.features = OwnErrorFeatures(DistributedWrenchController.from_config(cfg),
                                             cfg.sim.control_dt)

        def reset(self) -> np.ndarray:
            self.features.reset()
            return self.features(self.venv.reset())

        def step_wait(self) -> tuple:
            obs, rew, done, infos = self.venv.step_wait()
            ended = np.flatnonzero(done)
            if len(ended):  # terminal features, with the episodes' integrators (all ended
                last = obs.copy()  # rows at once: a copy's robots end together)
                for k in ended:
                    last[k] = infos[k]["terminal_observation"]
                x = self._peek(last)
                for k in ended:
                    infos[k]["terminal_observation"] = x[k]
            self.features.reset(done)
            return self.features(obs), rew, done, infos

        def _peek(self, obs: np.ndarray) -> np.ndarray:
            saved = self.features._ip.copy(), self.features._iR.copy()
            out = self.features(obs)
            self.features._ip, self.features._iR = saved
            return out

    return FeatureVecEnv()


def freeze_actor_biases(policy: object) -> None:
    """Zero and freeze the actor's biases; zero the output layer (residual starts at 0)."""
    import torch

    with torch.no_grad():
        for m in list(policy.mlp_extractor.policy_net.modules()) + [policy.action_net]:
            if isinstance(m, torch.nn.Linear) and m.bias is not None:
                m.bias.zero_()
                m.bias.requires_grad_(False)


def freeze_linear_part(policy: object, hidden: int) -> None:
    """Keep the linear part ``W x`` of a :func:`train.ppo.recipe.init_from_linear` actor
    fixed: gradient hooks zero the gradients of every weight outside the ``hidden`` free
    units (the identity pass-through units and their output weights ``[W, -W]``), so that
    PPO trains only the ReLU correction ``V relu(U x)`` (Adam moves no weight whose gradient
    was always zero).  Hooks are not saved in a zip: a resume calls this again."""
    import torch

    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(policy.action_net)
    for i, m in enumerate(linears):
        mask = torch.zeros_like(m.weight)
        if i == len(linears) - 1:
            mask[:, :hidden] = 1.0  # V
        elif i == 0:
            mask[:hidden] = 1.0  # U
        else:
            mask[:hidden, :hidden] = 1.0
        m.weight.register_hook(lambda g, mask=mask: g * mask)


def share_team_noise(policy: object, teams: np.ndarray) -> None:
    """gSDE exploration shared by each team: every time SB3 draws the exploration matrices
    (one per sub-env, i.e. per robot), each robot gets its team's (``teams``: (num_envs,)
    team index per sub-env, ``CoTransportVecEnv.teams``).  A robot's action noise is then
    ``latent(x_i) E_team``: the team's robots perturb one shared policy the same way, as
    ARS's parameter noise does, so the team's payload feels N times one robot's
    perturbation instead of sqrt(N) times.  Each robot's action keeps its marginal
    distribution (the log-probabilities PPO uses are unchanged).  Not saved in a zip: a
    resume calls this again."""
    import torch

    index = torch.as_tensor(np.asarray(teams, np.int64))
    draw = policy.reset_noise

    def reset_noise(n_envs: int = 1) -> None:
        draw(n_envs)
        if n_envs == len(index):
            dist = policy.action_dist
            dist.exploration_matrices = dist.exploration_matrices[index]

    policy.reset_noise = reset_noise


def apply_run_hooks(model: object, args: Args, env: object) -> None:
    """What a zip does not hold, applied to a fresh model and again to a resumed one: the
    actor's biases frozen at zero, the linear part frozen with ``--no-train-linear``
    (:func:`freeze_linear_part`) and the team noise of ``--team-noise``
    (:func:`share_team_noise`, over ``env.teams``) and the actor's blindness to the privileged
    inputs (``train.ppo.privileged.mask_privileged_inputs``)."""
    freeze_actor_biases(model.policy)
    if args.privileged_critic:
        mask_privileged_inputs(model.policy)
    if optional(args.init) is not None and not args.train_linear:
        freeze_linear_part(model.policy, args.hidden)
    if args.team_noise:
        share_team_noise(model.policy, env.teams)


@contextmanager
def minibatch_warning_off() -> Iterator[None]:
    """SB3's multi-line warning that a rollout is not a multiple of ``--batch-size`` (a
    mixture's rarely is) silenced while a PPO is built or loaded: ``train.ppo.run.train``
    prints the minibatches in one line instead."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="You have specified a mini-batch size")
        yield


def linear_init(args: Args, base: IntegralGains | None, residual_scale: float | None = None,
                ) -> np.ndarray | None:
    """The linear residual W (4, 54) of ``--init`` (None for ``none``), which must be a
    bias-free linear policy file on the run's base, features, switches and ``residual_scale``
    (N per rotor; None: the default)."""
    path = optional(args.init)
    if path is None:
        return None
    try:
        actor, options = load_actor_and_options(path)
    except ModelFileError as err:
        raise UsageError(f"--init {path}: {err}") from None
    recorded = scale_from_record(base_record(None, residual_scale=residual_scale))
    mine = {"base": base, "features": args.features} | switches(args) \
        | ({} if recorded is None else {"residual_scale": recorded})
    if len(actor.weights) != 1 or np.any(actor.biases[0]) or options != mine:
        raise UsageError(f"--init {path}: a {len(actor.weights)}-layer actor with options "
                         f"{options}; allowed: a bias-free linear residual with the run's "
                         f"options {mine} (--base, --features, --team-scaled, "
                         f"--margin-clipped, --residual-scale)")
    return actor.weights[0]


def build_model(args: Args, env: object, run_dir: Path, base: IntegralGains | None = None,
                residual_scale: float | None = None) -> object:
    """A fresh PPO recording its ``base`` (None: the controller) and the ``residual_scale`` of
    its scenario (N per rotor; None: the default): with ``--init``, the actor
    is that linear residual plus a zero-initialised ReLU correction
    (``train.ppo.recipe.init_from_linear``); else the zero-start actor (tanh layers)."""
    import torch
    from stable_baselines3 import PPO

    linear = linear_init(args, base, residual_scale)
    width = args.hidden if linear is None else args.hidden + PASS
    kwargs = dict(net_arch=dict(pi=[width] * args.actor_layers, vf=[args.hidden] * 2),
                  activation_fn=torch.nn.Tanh if linear is None else torch.nn.ReLU,
                  log_std_init=args.log_std_init, ortho_init=True)
    with minibatch_warning_off():
        model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size,
                    n_epochs=args.n_epochs, learning_rate=args.learning_rate, gamma=args.gamma,
                    gae_lambda=args.gae_lambda, seed=args.seed, device="cpu", verbose=0,
                    use_sde=args.use_sde, sde_sample_freq=args.sde_sample_freq,
                    policy_kwargs=kwargs, tensorboard_log=str(run_dir / "tb"))
    with torch.no_grad():
        model.policy.action_net.weight.zero_()
    if linear is not None:
        init_from_linear(model.policy, linear, args.hidden, args.actor_layers, args.seed)
    apply_run_hooks(model, args, env)
    model.residual_base = base_record(base, args.features, **switches(args),
                                      **history_options(args),
                                      residual_scale=residual_scale)  # in every zip
    return model


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
