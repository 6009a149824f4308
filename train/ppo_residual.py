"""Train the decentralised residual (one PPO policy shared by all robots) on the controller.

    python train/ppo_residual.py                   # models/residual_ppo.zip (the default recipe)
    python train/ppo_residual.py --config hard --mixture none --base controller --init none \
        --actor-layers 0 --reward env --no-team-scaled --no-margin-clipped --gamma 0.99 \
        --learning-rate 1e-3 --batch-size 4096 --eval-freq 400000 --critic-warmup 0 \
        --total-timesteps 12000000                # models/residual_hard.zip (the first recipe)

## The default recipe (``train/ppo_recipe.py``)
PPO fine-tunes the shipped ARS residual (``--init models/residual.npz``, ``train/ars_residual.py``)
on its own base and switches (the tuned integral controller, team-scaled, margin-clipped),
across the ARS training mixture (``--mixture ars_mix``).  The actor is that linear map plus a
ReLU correction whose output layer starts at zero (one bias-free ReLU MLP,
``ppo_recipe.passthrough_layers``), so training starts exactly at the ARS residual; for the
first ``--critic-warmup`` robot-steps only the critic learns.  ``gamma = 0.999`` (a 10 s
horizon at 100 Hz, the integral base's slow mode) with GAE; the reward is
``-log(1 + (|e_p| / 2 mm)^2)`` per step (``--reward log``), which weighs a relative gain in
the steady state as much as one in the transient; ``best.zip`` is chosen by ARS's relative
score against the base on the validation cells.  With ``--init none`` the actor starts at
zero (tanh layers), as the earlier recipes did.

``--base integral_tuned`` adds the residual to the tuned integral controller
(``configs/baselines/integral_tuned.yaml``) instead of the plain controller; ``--mixture NAME``
trains across the scenario distribution of ``configs/train/NAME.yaml`` (team sizes, radii,
masses, references, wind; ``train/scenario_mix.py``) instead of ``--config`` alone, which then
is only the first validation cell; ``--features gated`` gates the features by the robot's
low-passed own position error (``baselines.residual.GatedErrorFeatures``).  Any of the three
runs the base controller in Python on thrust-mode copies
(``train.scenario_mix.base_residual_vec_env``); the saved models record their base, features
and switches (``baselines.residual.base_record``) so that ``ResidualPolicy.load`` rebuilds
them.  Run folders then also hold ``base.json`` (and ``mixture.yaml``), which ``--resume``
reads.

Every robot of every environment copy is one SB3 sub-env (``make_sb3_vec_env``, parameter
sharing); the env runs in ``action_mode="residual"``; each robot's features come from its own
observation stream (``baselines.residual.OwnErrorFeatures``).  The actor (by default linear in
the features; ``--actor-layers`` adds tanh layers) has no biases and a zero-initialised output
layer, so training starts exactly from the controller and the residual vanishes with the
robot's errors; it is bounded by ``env.residual_scale``.  Exploration is gSDE (noise held for
``--sde-sample-freq`` steps per robot): white noise at 100 Hz barely moves the payload.

Run folder (``--run-dir``, default ``runs/<config>_s<seed>_<YYYYmmdd-HHMMSS>``):
``args.json``, ``config.yaml`` (the full resolved config), ``tb/`` (TensorBoard), ``curve.csv``
(validation RMS position error vs timesteps, controller alone alongside), ``last.zip``,
``best.zip`` (with ``best.npz``, its policy file), ``vecnormalize.npz`` and ``state.json``; all
checkpoints written atomically.
``--resume RUN_DIR`` continues a run (model, reward-normalisation stats, timestep counter) and
refuses options that disagree with its ``args.json`` (only ``--total-timesteps`` and
``--progress-bar`` may change); an existing ``--run-dir`` is refused unless ``--overwrite``.

Faults: ``state.json`` is written last at every checkpoint, so a run killed at any instant
resumes from the last complete checkpoint (losing at most the steps since) with ``curve.csv``
cut back to it and without duplicate rows; SIGINT and SIGTERM save ``last`` and exit 130 and
143.  ``wall_s`` (``state.json``) and the curve's wall clock add up across resumes.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines.integral import IntegralGains, IntegralWrenchController  # noqa: E402
from baselines.model_file import (  # noqa: E402
    ModelBytes,
    ModelFileError,
    actor_of_policy,
    load_ppo,
    policy_file_bytes,
)
from baselines.residual import (  # noqa: E402
    FEATURE_DIM,
    FEATURE_KINDS,
    OwnErrorFeatures,
    ResidualPolicy,
    base_from_record,
    base_record,
    load_actor_and_options,
    make_features,
    policy_actor,
)
from cotransport_env.config import Config, ConfigError, load_config, parse_yaml, to_dict  # noqa: E402
from cotransport_env.control.distributed import DistributedWrenchController  # noqa: E402
from cotransport_env.files import atomic_write, save_figure  # noqa: E402
from train.common import (  # noqa: E402
    VALIDATION_SEED,
    Episodes,
    UsageError,
    check_integers,
    cli,
    dataclass_parser,
    explicit_flags,
    option_error,
    run_episodes,
    train_seed,
)
from train.ppo_recipe import (  # noqa: E402
    PASS,
    init_from_linear,
    log_reward_vec_env,
    position_reward_config,
    relative_validation,
)
from train.run_folder import (  # noqa: E402
    CURVE_HEADER,
    StopRequest,
    append_row,
    clear_run_dir,
    lock_run_dir,
    read_run_file,
    releases_run_locks,
    remove_stale_temporaries,
    repair_curve,
    restore_normaliser,
    save_checkpoint,
    stop_on_signals,
)
from train.scenario_mix import (  # noqa: E402
    Mixture,
    base_residual_vec_env,
    load_mixture,
    make_mixture_vec_env,
    parse_mixture,
)
from train.tune_integral import TUNED_PATH, load_gains  # noqa: E402


@dataclass
class Args:
    """Command-line arguments (``--total-timesteps`` etc.)."""

    config: str = "paper_robust"  # scenario name in configs/ or a YAML path
    total_timesteps: int = 1_200_000  # robot-steps (sub-env steps) in total
    seed: int = 0  # run seed: torch/PPO seed and training env seeds (train.common table)
    run_dir: str | None = None  # output folder (default runs/<config>_s<seed>_<time>)
    resume: str | None = None  # a run folder to continue
    num_envs: int = 16  # environment copies (x N robots = SB3 sub-envs)
    override: list[str] = field(default_factory=list)  # config overrides key=value
    n_steps: int = 128  # rollout length per sub-env
    batch_size: int = 8192
    n_epochs: int = 5
    learning_rate: float = 1e-4
    gamma: float = 0.999  # 10 s at 100 Hz: the integral base's slow mode
    gae_lambda: float = 0.95
    log_std_init: float = -3.0  # initial log exploration std (of the gSDE weights with use_sde)
    hidden: int = 64  # actor and critic widths (with --init: free actor units, see ppo_recipe)
    actor_layers: int = 1  # hidden layers of the actor (0: linear; bias-free either way)
    use_sde: bool = True  # gSDE: exploration noise held for sde_sample_freq steps per robot
    sde_sample_freq: int = 50  # control steps (0.5 s) between noise draws; -1: once per rollout
    eval_freq: int = 200_000  # robot-steps between validations
    eval_episodes: int = 4  # validation episodes (seeds VALIDATION_SEED + k)
    eval_steps: int | None = None  # control steps per validation episode (default max_steps)
    progress_bar: bool = True
    overwrite: bool = False  # replace the run files of an existing --run-dir
    base: str = "integral_tuned"  # base of the residual: controller or integral_tuned
    mixture: str = "ars_mix"  # training scenarios in configs/train/ or a path; none: --config
    features: str = "own"  # residual features (baselines.residual.FEATURE_KINDS)
    init: str = "models/residual.npz"  # linear residual to start from (+ ReLU part); none: 0
    team_scaled: bool = True  # residual x 8 / N per robot (as the ARS residual)
    margin_clipped: bool = True  # residual clipped to the base thrust's margin both ways
    reward: str = "log"  # log: -log(1 + (|e_p| / 2 mm)^2) per step (ppo_recipe); env: the env's
    critic_warmup: int = 200_000  # robot-steps at the start with the actor frozen


BASES = ("controller", "integral_tuned")
"""The base controllers ``--base`` accepts."""
REWARDS = ("log", "env")
"""The rewards ``--reward`` accepts (``train.ppo_recipe``)."""
NONE = "none"
"""``--mixture none`` and ``--init none``: no mixture (``--config`` alone), a zero start."""
RESUME_FLAGS = frozenset({"resume", "total_timesteps", "progress_bar"})
"""The options ``--resume`` takes; any other must be left out or equal the run's own."""
_MIN_INT = {"total_timesteps": 1, "seed": 0, "num_envs": 1, "n_steps": 1, "batch_size": 1,
            "n_epochs": 1, "hidden": 1, "actor_layers": 0, "sde_sample_freq": -1,
            "eval_freq": 1, "eval_episodes": 1, "critic_warmup": 0}
"""Smallest value of each integer option (``seed >= 0`` keeps the training seeds above the
validation seeds, see ``train.common``; ``sde_sample_freq = -1`` means once per rollout)."""
_PARSER = dict(description=__doc__.split("\n")[0],
               types={"run_dir": str, "resume": str, "eval_steps": int, "mixture": str},
               list_help="key=value, repeatable")


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse ``argv`` into :class:`Args`."""
    return Args(**vars(dataclass_parser(Args, **_PARSER).parse_args(argv)))


def given_options(argv: list[str] | None = None) -> set[str]:
    """The fields of :class:`Args` whose options ``argv`` gives explicitly."""
    return explicit_flags(Args, argv, **_PARSER)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_args(args: Args, source: str = "") -> None:
    """Every option against its allowed range (``source``: where they came from, if not the
    command line); raises :class:`UsageError` before anything is written."""
    def bad(name: str, allowed: str) -> UsageError:
        return option_error(args, name, allowed, source)

    check_integers(args, _MIN_INT | ({} if args.eval_steps is None else {"eval_steps": 1}),
                   source)
    for name, ok, allowed in (("learning_rate", lambda v: 0 < v < math.inf, "a number > 0"),
                              ("gamma", lambda v: 0 < v <= 1, "a number in (0, 1]"),
                              ("gae_lambda", lambda v: 0 <= v <= 1, "a number in [0, 1]"),
                              ("log_std_init", math.isfinite, "a finite number")):
        v = getattr(args, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not ok(v):
            raise bad(name, allowed)
    if args.base not in BASES:
        raise bad("base", " or ".join(BASES))
    if args.features not in FEATURE_KINDS:
        raise bad("features", " or ".join(FEATURE_KINDS))
    if args.reward not in REWARDS:
        raise bad("reward", " or ".join(REWARDS))
    if optional(args.init) is not None and args.actor_layers < 1:
        raise bad("actor_layers", f"an integer >= 1 with --init (or --init {NONE})")
    if args.resume and args.overwrite:
        raise UsageError("--overwrite cannot be combined with --resume (which continues a run)")
    parse_overrides(args.override)


def optional(value: str | None) -> str | None:
    """None for ``none`` (or None): ``--mixture none``, ``--init none``."""
    return None if value is None or value.lower() == NONE else value


def switches(args: Args) -> dict:
    """The ``ResidualPolicy`` switches of a run (``baselines.residual.SWITCHES``)."""
    return {"team_scaled": args.team_scaled, "margin_clipped": args.margin_clipped}


def parse_overrides(override: list[str]) -> dict:
    """``["payload.mass=2.5"]`` -> ``{"payload.mass": 2.5}``, values read as YAML."""
    out = {}
    for item in override:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise UsageError(f"--override {item!r} is invalid; allowed: key=value, e.g. "
                             f"payload.mass=2.5 or num_quadrotors=16")
        out[key.strip()] = parse_yaml(value, f"--override {item}")
    return out


def resolve_config(args: Args) -> Config:
    """The scenario with ``action_mode="residual"`` and the ``--override`` entries."""
    return load_config(args.config, action_mode="residual", **parse_overrides(args.override))


def base_gains(name: str) -> IntegralGains | None:
    """The base of ``--base``: None (the controller) or the tuned integral gains."""
    return None if name == "controller" else load_gains(TUNED_PATH)


def make_env(cfg: Config, num_envs: int, seed: int, base: IntegralGains | None = None,
             mixture: Mixture | None = None, features: str = "own", team_scaled: bool = False,
             margin_clipped: bool = False, reward: str = "env", gamma: float = 0.99) -> object:
    """Feature VecEnv under reward-only VecNormalize (discount ``gamma``): on the controller in
    residual mode (see :func:`feature_vec_env`) or, with an integral ``base`` or a ``mixture``
    (whose copies then replace the ``num_envs`` copies of ``cfg``), other ``features`` or a
    switch (``team_scaled``, ``margin_clipped``, as ``ResidualPolicy`` applies them), on the
    base run in Python over thrust-mode copies (``train.scenario_mix``).  ``reward="log"``:
    ``train.ppo_recipe.log_error_reward`` instead of the env's."""
    from stable_baselines3.common.vec_env import VecNormalize

    from cotransport_env.envs.sb3 import make_sb3_vec_env

    shaped = reward == "log"
    task = position_reward_config if shaped else (lambda c: c)
    if base is None and mixture is None and features == "own" and not shaped \
            and not (team_scaled or margin_clipped):
        venv = feature_vec_env(make_sb3_vec_env(num_envs, cfg, seed=seed), cfg)
    else:
        thrust_cfg = task(replace(cfg, env=replace(cfg.env, action_mode="thrust")))
        raw = make_sb3_vec_env(num_envs, thrust_cfg, seed=seed) if mixture is None else \
            make_mixture_vec_env(replace(mixture, configs=tuple(task(c) for c in
                                                                 mixture.configs)), seed)
        ctrl = DistributedWrenchController.from_config(cfg)
        policy = ctrl if base is None else IntegralWrenchController.from_config(cfg, base)
        feats = make_features(features, ctrl, cfg.sim.control_dt, policy)
        venv = base_residual_vec_env(raw, policy, feats, cfg.env.residual_scale, ctrl.f_max,
                                     team_scaled=team_scaled, margin_clipped=margin_clipped)
        if shaped:
            venv = log_reward_vec_env(venv, cfg.env.tube_radius)
    return VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=gamma)


def run_env(args: Args, cfg: Config, seed: int, base: IntegralGains | None,
            mixture: Mixture | None) -> object:
    """:func:`make_env` with the run's options."""
    return make_env(cfg, args.num_envs, seed, base, mixture, args.features, args.team_scaled,
                    args.margin_clipped, args.reward, args.gamma)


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


def linear_init(args: Args, base: IntegralGains | None) -> np.ndarray | None:
    """The linear residual W (4, 54) of ``--init`` (None for ``none``), which must be a
    bias-free linear policy file on the run's base, features and switches."""
    path = optional(args.init)
    if path is None:
        return None
    try:
        actor, options = load_actor_and_options(path)
    except ModelFileError as err:
        raise UsageError(f"--init {path}: {err}") from None
    mine = {"base": base, "features": args.features} | switches(args)
    if len(actor.weights) != 1 or np.any(actor.biases[0]) or options != mine:
        raise UsageError(f"--init {path}: a {len(actor.weights)}-layer actor with options "
                         f"{options}; allowed: a bias-free linear residual with the run's "
                         f"options {mine} (--base, --features, --team-scaled, "
                         f"--margin-clipped)")
    return actor.weights[0]


def build_model(args: Args, env: object, run_dir: Path, base: IntegralGains | None = None,
                ) -> object:
    """A fresh PPO recording its ``base`` (None: the controller): with ``--init``, the actor
    is that linear residual plus a zero-initialised ReLU correction
    (``train.ppo_recipe.init_from_linear``); else the zero-start actor (tanh layers)."""
    import torch
    from stable_baselines3 import PPO

    linear = linear_init(args, base)
    width = args.hidden if linear is None else args.hidden + PASS
    kwargs = dict(net_arch=dict(pi=[width] * args.actor_layers, vf=[args.hidden] * 2),
                  activation_fn=torch.nn.Tanh if linear is None else torch.nn.ReLU,
                  log_std_init=args.log_std_init, ortho_init=True)
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size,
                n_epochs=args.n_epochs, learning_rate=args.learning_rate, gamma=args.gamma,
                gae_lambda=args.gae_lambda, seed=args.seed, device="cpu", verbose=0,
                use_sde=args.use_sde, sde_sample_freq=args.sde_sample_freq,
                policy_kwargs=kwargs, tensorboard_log=str(run_dir / "tb"))
    with torch.no_grad():
        model.policy.action_net.weight.zero_()
    if linear is not None:
        init_from_linear(model.policy, linear, args.hidden, args.actor_layers, args.seed)
    freeze_actor_biases(model.policy)
    model.residual_base = base_record(base, args.features, **switches(args))  # in every zip
    return model


def validation_score(ep: Episodes) -> tuple[float, float]:
    """Mean whole-episode RMS and mean score ``(whole + last-half RMS) / 2`` of |e_p| (m), a
    terminated episode counted at the tube radius after its end (``Episodes.metrics``)."""
    m = ep.metrics()
    whole, steady = m["rms_pos"], m["ss_rms_pos"]
    return float(np.mean(whole)), float(np.mean((whole + steady) / 2))


def validation_callback(args: Args, cfg: Config, run_dir: Path, state: dict,
                        wall: Callable[[], float], every: int | None = None,
                        base: IntegralGains | None = None, cells: tuple = ()) -> object:
    """Every ``every`` robot-steps (default ``eval_freq``) and at the end of training:
    validation RMS position error of base + residual vs the base alone (``base``: None = the
    controller) on ``cfg`` and the extra ``cells``, means over cells, logged; ``best.zip`` if
    the score improved (with ``--base controller`` and no cells: the whole-episode RMS, as
    before; with ``--reward log``: minus ARS's relative score against the base on the same
    episodes, ``train.ppo_recipe.relative_validation``; else the mean of whole-episode and
    last-half RMS), then the ``last`` checkpoint, and only then the row of ``curve.csv`` (so a
    kill cannot repeat it); the scores are also kept in ``state.json`` (``scores``)."""
    every = args.eval_freq if every is None else every
    from stable_baselines3.common.callbacks import BaseCallback

    seeds = [VALIDATION_SEED + k for k in range(args.eval_episodes)]
    cfgs = (cfg,) + tuple(cells)
    by_steady = base is not None or bool(cells)
    relative = args.reward == "log"
    options = {"base": base, "features": args.features} | switches(args)

    def episodes(make: Callable[[Config], object]) -> list[dict]:
        return [run_episodes(c, make(c), seeds, args.eval_steps).metrics() for c in cfgs]

    def fly(make: Callable[[Config], object]) -> tuple[float, float]:
        runs = episodes(make)
        whole = float(np.mean([np.mean(m["rms_pos"]) for m in runs]))
        if relative:
            return whole, -float(np.mean([relative_validation(
                m["rms_pos"], m["ss_rms_pos"], b["rms_pos"], b["ss_rms_pos"])
                for m, b in zip(runs, base_runs, strict=True)]))
        steady = float(np.mean([np.mean((m["rms_pos"] + m["ss_rms_pos"]) / 2) for m in runs]))
        return whole, steady if by_steady else whole

    base_runs = episodes(lambda c: ResidualPolicy(lambda x: np.zeros((len(x), 4)), c,
                                                  **options))
    reference = float(np.mean([np.mean(m["rms_pos"]) for m in base_runs]))
    curve = run_dir / "curve.csv"

    class Validation(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps - state.get("last_eval", -10 ** 12) >= every:
                self._validate()
            return True

        def _on_training_end(self) -> None:  # the last update is made after the last step
            if state.get("last_eval") != self.num_timesteps:
                self._validate()

        def _validate(self) -> None:
            actor = policy_actor(self.model.policy)
            rms, score = fly(lambda c: ResidualPolicy(actor, c, **options))
            self.logger.record("validation/rms_pos_residual_m", rms)
            self.logger.record("validation/rms_pos_controller_m", reference)
            self.logger.record("validation/score_m", score)
            row = f"{self.num_timesteps},{wall():.1f},{rms:.6f},{reference:.6f}"
            state.update(last_eval=self.num_timesteps, curve_row=row, wall_s=wall(),
                         scores=state.get("scores", []) + [[self.num_timesteps, score]])
            if score < state.get("best_rms", np.inf):
                state["best_rms"] = score
                atomic_write(run_dir / "best.zip", self.model.save)
                policy_file = policy_file_bytes(actor_of_policy(self.model.policy),
                                                self.model.residual_base)
                atomic_write(run_dir / "best.npz", lambda f: f.write(policy_file))
            save_checkpoint(run_dir, self.model, state)
            append_row(curve, row)

    return Validation()


def start_run(args: Args) -> tuple[Config, Path, object, dict, IntegralGains | None,
                                   Mixture | None]:
    """A new run folder (refusing an existing one unless ``--overwrite``), its config, a fresh
    model (checkpointed at step 0 so that the run can be resumed from the start), its base and
    mixture (also written to ``base.json`` and ``mixture.yaml``)."""
    cfg = resolve_config(args)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.run_dir or f"runs/{Path(args.config).stem}_s{args.seed}_{stamp}")
    lock_run_dir(run_dir)
    clear_run_dir(run_dir, args.overwrite)
    run_dir.mkdir(parents=True, exist_ok=True)
    saved = json.dumps(asdict(args) | {"run_dir": str(run_dir), "overwrite": False}, indent=1)
    atomic_write(run_dir / "args.json", lambda f: f.write(saved.encode()))
    text = yaml.safe_dump(to_dict(cfg), sort_keys=False)
    atomic_write(run_dir / "config.yaml", lambda f: f.write(text.encode()))
    atomic_write(run_dir / "curve.csv", lambda f: f.write((CURVE_HEADER + "\n").encode()))
    name = optional(args.mixture)
    base, mixture = base_gains(args.base), load_mixture(name) if name else None
    base_text = json.dumps(base_record(base, args.features), indent=1)
    atomic_write(run_dir / "base.json", lambda f: f.write(base_text.encode()))
    if mixture is not None:
        atomic_write(run_dir / "mixture.yaml", lambda f: f.write(mixture.text.encode()))
    env = run_env(args, cfg, train_seed(args.seed), base, mixture)
    model = build_model(args, env, run_dir, base)
    state = {"wall_s": 0.0, "resumes": 0}
    save_checkpoint(run_dir, model, state)
    return cfg, run_dir, model, state, base, mixture


def run_base_and_mixture(run_dir: Path, saved: Args) -> tuple[IntegralGains | None,
                                                               Mixture | None]:
    """The base and mixture a run was started with (its ``base.json``, ``mixture.yaml``;
    runs from before they existed: the controller, no mixture)."""
    path = run_dir / "base.json"
    record = read_run_file(path, json.load, "the run's base controller") if path.is_file() \
        else None
    try:
        base = base_from_record(record)
    except ValueError as err:
        raise UsageError(f"{path}: {err}") from None
    mixture = None
    if optional(saved.mixture):
        path = run_dir / "mixture.yaml"
        if not path.is_file():
            raise UsageError(f"{path} not found (the run's scenario mixture)")
        try:
            mixture = parse_mixture(path.read_text(), str(path))
        except ConfigError as err:
            raise UsageError(str(err)) from None
    return base, mixture


def resume_run(args: Args, given: set[str]) -> tuple[Args, Config, Path, object, dict,
                                                    IntegralGains | None, Mixture | None]:
    """The run of ``args.resume``: every file checked (a bad one named) before the model is
    loaded, options compared with the run's own, ``curve.csv`` cut back to the checkpoint."""

    run_dir = Path(args.resume)
    if not run_dir.is_dir():
        raise UsageError(f"--resume {run_dir}: no such run folder")
    lock_run_dir(run_dir, "--resume")
    saved = _saved_args(run_dir)
    cfg_path = run_dir / "config.yaml"
    if not cfg_path.is_file():
        raise UsageError(f"{cfg_path} not found (the run's resolved config)")
    try:
        cfg = load_config(cfg_path)
    except ConfigError as err:
        raise UsageError(f"{cfg_path}: {err}") from None
    _check_resume_options(args, given, saved, cfg, run_dir)
    state = read_run_file(run_dir / "state.json", json.load, "the run state")
    if not isinstance(state, dict) or not isinstance(state.get("num_timesteps"), int):
        raise UsageError(f"{run_dir / 'state.json'} is unreadable (the run state: no "
                         f"integer num_timesteps)")
    last = run_dir / "last.zip"
    hint = (f"; {run_dir / 'best.zip'} is there: copy it over last.zip to resume from the best "
            f"checkpoint" if (run_dir / "best.zip").is_file() else "")
    if not last.is_file():
        raise UsageError(f"{last} not found (the last checkpoint){hint}")
    remove_stale_temporaries(run_dir)
    state["resumes"] = int(state.get("resumes", 0)) + 1
    base, mixture = run_base_and_mixture(run_dir, saved)
    env = run_env(saved, cfg, train_seed(saved.seed) + 1000 * state["resumes"], base, mixture)
    restore_normaliser(run_dir / "vecnormalize.npz", env)
    try:
        model = load_ppo(ModelBytes.read(last), env=env, device="cpu",
                         tensorboard_log=str(run_dir / "tb"))
    except ModelFileError as err:
        raise UsageError(f"{last} is unreadable (the last checkpoint: {err}){hint}") from None
    freeze_actor_biases(model.policy)
    repair_curve(run_dir / "curve.csv", model.num_timesteps, state.get("curve_row"))
    keep = {k: getattr(args, k) for k in ("total_timesteps", "progress_bar") if k in given}
    return replace(saved, **keep), cfg, run_dir, model, state, base, mixture


def _saved_args(run_dir: Path) -> Args:
    path = run_dir / "args.json"
    saved = read_run_file(path, json.load, "the run's arguments")
    names = {f.name for f in fields(Args)}
    if not isinstance(saved, dict) or set(saved) - names:
        raise UsageError(f"{path} is unreadable (the run's arguments: unknown keys "
                         f"{sorted(set(saved) - names) if isinstance(saved, dict) else saved})")
    args = replace(Args(), **(saved | {"resume": str(run_dir)}))
    check_args(args, f"{path}: ")
    return args


def _check_resume_options(args: Args, given: set[str], saved: Args, cfg: Config,
                          run_dir: Path) -> None:
    """Refuse options given with ``--resume`` that would be silently ignored."""
    if "config" in given or "override" in given:
        asked = replace(saved, **{k: getattr(args, k) for k in ("config", "override")
                                  if k in given})
        if resolve_config(asked) != cfg:
            raise UsageError(
                f"--config {asked.config} {' '.join('--override ' + o for o in asked.override)}"
                f" is not the scenario of the run being resumed ({run_dir / 'config.yaml'}, "
                f"from --config {saved.config}); allowed: leave --config and --override out "
                f"with --resume")
    for name in sorted(given - RESUME_FLAGS - {"config", "override"}):
        mine, theirs = getattr(args, name), getattr(saved, name)
        if name == "run_dir" and Path(mine).resolve() == run_dir.resolve():
            continue
        if mine != theirs:
            raise UsageError(
                f"{_flag(name)} {mine!r} does not match the run being resumed ({theirs!r} in "
                f"{run_dir / 'args.json'}); allowed: leave {_flag(name)} out with --resume, or "
                f"{theirs!r}")


def plot_curve(csv_path: Path, png_path: Path) -> None:
    """Validation RMS position error vs robot-steps, controller alone as a reference line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.atleast_2d(np.loadtxt(csv_path, delimiter=",", skiprows=1))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(data[:, 0], data[:, 2], "o-", ms=3, label="controller + residual")
    ax.plot(data[:, 0], data[:, 3], "--", label="controller alone")
    ax.set_xlabel("robot-steps (SB3 timesteps)")
    ax.set_ylabel("validation RMS |e_p| (m)")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, png_path, dpi=110)
    plt.close(fig)


def warmup_callback(steps: int) -> object:
    """A callback that freezes the actor (its weights and exploration std) for the first
    ``steps`` robot-steps, so that the critic learns the returns of the starting policy
    before any policy gradient step (a random critic's advantages would first undo the ARS
    start); biases stay frozen throughout (``freeze_actor_biases``)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Warmup(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            policy, frozen = self.model.policy, self.num_timesteps < steps
            actor = list(policy.mlp_extractor.policy_net.parameters()) + \
                list(policy.action_net.parameters()) + [policy.log_std]
            for p in actor:
                if p.ndim > 1 or p is policy.log_std:
                    p.requires_grad_(not frozen)

    return Warmup()


def stop_callback(request: StopRequest) -> object:
    """A callback that ends ``learn`` at the first step after a stop request."""
    from stable_baselines3.common.callbacks import BaseCallback

    class StopOnRequest(BaseCallback):
        def _on_step(self) -> bool:
            return not request

    return StopOnRequest()


@releases_run_locks
def main(argv: list[str] | None = None) -> Path:
    """Train (or resume) and return the run folder (locked for the run's life: a second run
    on the same folder is refused); a SIGINT or SIGTERM stops at the next
    step, saves ``last`` and exits 130 or 143 (``SystemExit``)."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    torch.set_num_threads(1)
    args, given = parse_args(argv), given_options(argv)
    check_args(args)
    with stop_on_signals() as request:
        if args.resume:
            args, cfg, run_dir, model, state, base, mixture = resume_run(args, given)
        else:
            cfg, run_dir, model, state, base, mixture = start_run(args)
        cells = () if mixture is None else mixture.validation
        start, wall0 = time.perf_counter(), float(state.get("wall_s", 0.0))

        def wall() -> float:
            return wall0 + time.perf_counter() - start

        # SB3 collects whole rollouts, so learn exactly the whole rollouts it will run (the
        # progress bar's total), and validate at least 10 times (at most once per update).
        rollout = args.n_steps * model.get_env().num_envs
        remaining = -(-(args.total_timesteps - model.num_timesteps) // rollout) * rollout
        every = min(args.eval_freq, max(rollout, remaining // 10))
        status = None
        try:
            callback = CallbackList([validation_callback(args, cfg, run_dir, state, wall, every,
                                                         base, cells),
                                     warmup_callback(args.critic_warmup),
                                     stop_callback(request)])
            if remaining > 0 and not request:
                model.learn(remaining, callback=callback, progress_bar=args.progress_bar,
                            reset_num_timesteps=False, tb_log_name="ppo")
        except KeyboardInterrupt:  # SIGINT outside stop_on_signals' reach (a callback's own)
            status = 130
        finally:
            status = request.exit_status if request else status
            if status is not None:
                print("interrupted: saving the last checkpoint", file=sys.stderr)
            state["wall_s"] = wall()
            save_checkpoint(run_dir, model, state)
    print(f"run folder: {run_dir} ({model.num_timesteps} robot-steps, {state['wall_s']:.0f} s)")
    if status is not None:
        raise SystemExit(status)
    if (run_dir / "curve.csv").exists():
        plot_curve(run_dir / "curve.csv", run_dir / "curve.png")
    return run_dir


if __name__ == "__main__":
    cli(main, "ppo_residual.py")
