"""Train the decentralised residual (one PPO policy shared by all robots) on the controller.

    python train/ppo_residual.py --config hard --total-timesteps 12000000 --seed 0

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
``best.zip``, ``vecnormalize.pkl`` and ``state.json``; all checkpoints written atomically.
``--resume RUN_DIR`` continues a run (model, reward-normalisation stats, timestep counter);
Ctrl-C saves ``last`` before exiting.
"""

from __future__ import annotations

import json
import pickle
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines.residual import (  # noqa: E402
    FEATURE_DIM,
    OwnErrorFeatures,
    ResidualPolicy,
    policy_actor,
)
from cotransport_env.config import Config, load_config, to_dict  # noqa: E402
from cotransport_env.control.distributed import DistributedWrenchController  # noqa: E402
from train.common import (  # noqa: E402
    VALIDATION_SEED,
    atomic_write,
    dataclass_parser,
    run_episodes,
    train_seed,
)


@dataclass
class Args:
    """Command-line arguments (``--total-timesteps`` etc.)."""

    config: str = "hard"  # scenario name in configs/ or a YAML path
    total_timesteps: int = 12_000_000  # robot-steps (sub-env steps) in total
    seed: int = 0  # run seed: torch/PPO seed and training env seeds (train.common table)
    run_dir: str | None = None  # output folder (default runs/<config>_s<seed>_<time>)
    resume: str | None = None  # a run folder to continue
    num_envs: int = 16  # environment copies (x N robots = SB3 sub-envs)
    override: list[str] = field(default_factory=list)  # config overrides key=value
    n_steps: int = 128  # rollout length per sub-env
    batch_size: int = 4096
    n_epochs: int = 5
    learning_rate: float = 1e-3
    gamma: float = 0.99
    gae_lambda: float = 0.95
    log_std_init: float = -3.0  # initial log exploration std (of the gSDE weights with use_sde)
    hidden: int = 64  # actor and critic widths
    actor_layers: int = 0  # hidden tanh layers of the actor (0: linear; bias-free either way)
    use_sde: bool = True  # gSDE: exploration noise held for sde_sample_freq steps per robot
    sde_sample_freq: int = 50  # control steps (0.5 s) between noise draws; -1: once per rollout
    eval_freq: int = 400_000  # robot-steps between validations
    eval_episodes: int = 4  # validation episodes (seeds VALIDATION_SEED + k)
    eval_steps: int | None = None  # control steps per validation episode (default max_steps)
    progress_bar: bool = True


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse ``argv`` into :class:`Args`."""
    p = dataclass_parser(Args, __doc__.split("\n")[0],
                         {"run_dir": str, "resume": str, "eval_steps": int},
                         list_help="key=value, repeatable")
    return Args(**vars(p.parse_args(argv)))


def resolve_config(args: Args) -> Config:
    """The scenario with ``action_mode="residual"`` and the ``--override`` entries."""
    overrides = {k: yaml.safe_load(v) for k, v in (o.split("=", 1) for o in args.override)}
    return load_config(args.config, action_mode="residual", **overrides)


def make_env(cfg: Config, num_envs: int, seed: int) -> object:
    """Feature VecEnv (see :func:`feature_vec_env`) under reward-only VecNormalize."""
    from stable_baselines3.common.vec_env import VecNormalize

    from cotransport_env.envs.sb3 import make_sb3_vec_env

    venv = feature_vec_env(make_sb3_vec_env(num_envs, cfg, seed=seed), cfg)
    return VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=0.99)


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
            for k in np.flatnonzero(done):  # terminal features, with the episode's integrators
                terminal = infos[k]["terminal_observation"]
                obs_k = obs.copy()
                obs_k[k] = terminal
                infos[k]["terminal_observation"] = self._peek(obs_k)[k]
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


def build_model(args: Args, env: object, run_dir: Path) -> object:
    """A fresh PPO with the zero-start actor."""
    import torch
    from stable_baselines3 import PPO

    kwargs = dict(net_arch=dict(pi=[args.hidden] * args.actor_layers, vf=[args.hidden] * 2),
                  activation_fn=torch.nn.Tanh, log_std_init=args.log_std_init, ortho_init=True)
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size,
                n_epochs=args.n_epochs, learning_rate=args.learning_rate, gamma=args.gamma,
                gae_lambda=args.gae_lambda, seed=args.seed, device="cpu", verbose=0,
                use_sde=args.use_sde, sde_sample_freq=args.sde_sample_freq,
                policy_kwargs=kwargs, tensorboard_log=str(run_dir / "tb"))
    with torch.no_grad():
        model.policy.action_net.weight.zero_()
    freeze_actor_biases(model.policy)
    return model


def save_checkpoint(run_dir: Path, model: object, name: str, state: dict) -> None:
    """``<name>.zip`` (model), ``vecnormalize.pkl`` and ``state.json``, each atomically."""
    atomic_write(run_dir / f"{name}.zip", model.save)
    env = model.get_env()
    atomic_write(run_dir / "vecnormalize.pkl", lambda f: pickle.dump(env, f))
    state = dict(state, num_timesteps=int(model.num_timesteps), saved=name)
    atomic_write(run_dir / "state.json", lambda f: f.write(json.dumps(state, indent=1).encode()))


def validation_callback(args: Args, cfg: Config, run_dir: Path, state: dict,
                        every: int | None = None) -> object:
    """Every ``every`` robot-steps (default ``eval_freq``) and at the end of training:
    validation RMS position error of controller + residual vs the controller alone (logged,
    appended to ``curve.csv``), saving ``best`` and ``last``."""
    every = args.eval_freq if every is None else every
    from stable_baselines3.common.callbacks import BaseCallback

    seeds = [VALIDATION_SEED + k for k in range(args.eval_episodes)]
    ctrl = DistributedWrenchController.from_config(cfg)
    base = float(np.mean(run_episodes(cfg, ctrl, seeds, args.eval_steps).rms_pos))
    curve = run_dir / "curve.csv"
    if not curve.exists():
        curve.write_text("timesteps,wall_s,rms_pos_residual_m,rms_pos_controller_m\n")

    class Validation(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps - state.get("last_eval", -10 ** 12) >= every:
                self._validate()
            return True

        def _on_training_end(self) -> None:  # the last update is made after the last step
            if state.get("last_eval") != self.num_timesteps:
                self._validate()

        def _validate(self) -> None:
            state["last_eval"] = self.num_timesteps
            pol = ResidualPolicy(policy_actor(self.model.policy), cfg)
            rms = float(np.mean(run_episodes(cfg, pol, seeds, args.eval_steps).rms_pos))
            wall = state["wall_s"] + time.perf_counter() - state["_start"]
            with curve.open("a") as f:
                f.write(f"{self.num_timesteps},{wall:.1f},{rms:.6f},{base:.6f}\n")
            self.logger.record("validation/rms_pos_residual_m", rms)
            self.logger.record("validation/rms_pos_controller_m", base)
            public = {k: v for k, v in state.items() if not k.startswith("_")}
            if rms < state.get("best_rms", np.inf):
                state["best_rms"] = rms
                save_checkpoint(run_dir, self.model, "best", public | {"best_rms": rms})
            save_checkpoint(run_dir, self.model, "last", public)

    return Validation()


def setup(args: Args) -> tuple[Args, Config, Path, object, dict]:
    """Run folder, config, model (fresh or resumed) and run state."""
    from stable_baselines3 import PPO

    if args.resume:
        run_dir = Path(args.resume)
        saved = json.loads((run_dir / "args.json").read_text())
        saved.update(total_timesteps=args.total_timesteps, progress_bar=args.progress_bar)
        args = Args(**saved)
        cfg = load_config(run_dir / "config.yaml")
        state = json.loads((run_dir / "state.json").read_text())
        state["resumes"] = state.get("resumes", 0) + 1
        env = make_env(cfg, args.num_envs, train_seed(args.seed) + 1000 * state["resumes"])
        with (run_dir / "vecnormalize.pkl").open("rb") as f:
            norm = pickle.load(f)
        norm.set_venv(env.venv)
        model = PPO.load(str(run_dir / "last.zip"), env=norm, device="cpu",
                         tensorboard_log=str(run_dir / "tb"))
        freeze_actor_biases(model.policy)
        return args, cfg, run_dir, model, state
    cfg = resolve_config(args)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.run_dir or f"runs/{Path(args.config).stem}_s{args.seed}_{stamp}")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "args.json").write_text(json.dumps(asdict(args) | {"run_dir": str(run_dir)},
                                                  indent=1))
    (run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    model = build_model(args, make_env(cfg, args.num_envs, train_seed(args.seed)), run_dir)
    return args, cfg, run_dir, model, {"wall_s": 0.0, "resumes": 0}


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
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> Path:
    """Train (or resume) and return the run folder."""
    import torch

    torch.set_num_threads(1)
    args, cfg, run_dir, model, state = setup(parse_args(argv))
    state["_start"] = time.perf_counter()
    # SB3 collects whole rollouts, so learn exactly the whole rollouts it will run (the
    # progress bar's total), and validate at least 10 times (at most once per update).
    rollout = args.n_steps * model.get_env().num_envs
    remaining = -(-(args.total_timesteps - model.num_timesteps) // rollout) * rollout
    every = min(args.eval_freq, max(rollout, remaining // 10))
    callback = validation_callback(args, cfg, run_dir, state, every)
    try:
        if remaining > 0:
            model.learn(remaining, callback=callback, progress_bar=args.progress_bar,
                        reset_num_timesteps=False, tb_log_name="ppo")
    except KeyboardInterrupt:
        print("interrupted: saving last checkpoint", file=sys.stderr)
    finally:
        state["wall_s"] += time.perf_counter() - state.pop("_start")
        save_checkpoint(run_dir, model, "last", state)
    if (run_dir / "curve.csv").exists():
        plot_curve(run_dir / "curve.csv", run_dir / "curve.png")
    print(f"run folder: {run_dir} ({model.num_timesteps} robot-steps, {state['wall_s']:.0f} s)")
    return run_dir


if __name__ == "__main__":
    main()
