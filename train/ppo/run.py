"""The training run of ``train/ppo_residual.py`` (its options and help are there): the run
folder (started, or resumed with every file checked) and the loop.  What it trains, the VecEnv
and the PPO model: ``train.ppo.model``; the callbacks (validation, critic warm-up, stop):
``train.ppo.callbacks``.

Imported only after the options are parsed and checked, so that ``--help`` and bad options
answer without loading the numerical core.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np
import yaml

from baselines.integral import IntegralGains
from baselines.model_file import (
    ModelBytes,
    ModelFileError,
    actor_of_policy,
    policy_file_bytes,
)
from baselines.observer import ObserverBase
from baselines.residual import ResidualPolicy, base_from_record, base_record
from baselines.sb3_zip import load_ppo
from cotransport_env.config import Config, ConfigError, load_config, to_dict
from cotransport_env.files import atomic_write, save_figure
from train.common import UsageError, parse_overrides, rounding_note, train_seed
from train.ppo.callbacks import (
    RESULT_FILES,
    Flights,
    settle_result,
    stop_callback,
    validation_callback,
    warmup_callback,
)
from train.ppo.model import apply_run_hooks, build_model, minibatch_warning_off, run_env
from train.ppo.options import (
    LEGACY,
    NONE,
    RESUME_FLAGS,
    STRESS_KIP_Z,
    Args,
    check_args,
    flag,
    history_options,
    optional,
    switches,
)
from train.runs.folder import (
    CURVE_HEADER,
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
from train.runs.scenario_mix import Mixture, load_mixture, parse_mixture
from train.tune_integral import TUNED_PATH, load_gains
from train.tune_observer import OBSERVER_PATH, load_observer_base

TEACHER_SEED_OFFSET = 50_000
"""The teacher stage's rollouts are seeded ``train_seed(seed) + TEACHER_SEED_OFFSET``: inside
the run seed's training block, apart from the training env's (and its resumes', ``+ 1000 k``)."""
DISTILLED_FILES = ("distilled.zip", "distilled.npz")
"""The actor at the end of the teacher stage, kept whatever the selection decides."""


def run_overrides(args: Args) -> dict:
    """The ``--override`` entries, with ``--residual-scale`` as ``env.residual_scale``."""
    scale = {} if args.residual_scale is None else {"env.residual_scale": args.residual_scale}
    return parse_overrides(args.override) | scale


def resolve_config(args: Args) -> Config:
    """The scenario with ``action_mode="residual"``, the ``--override`` entries and
    ``--residual-scale``."""
    return load_config(args.config, action_mode="residual", **run_overrides(args))


def base_gains(name: str) -> IntegralGains | ObserverBase | None:
    """The gains of ``--base`` ``name``: None (the controller), the tuned integral gains,
    those with the vertical gain ``STRESS_KIP_Z`` (``integral_stress``, whose attitude-gain
    schedule is the switch ``saturation_scheduled``, ``train.ppo.options.switches``), or the
    tuned observer on its integral gains (``observer``: ``train/evaluate.py``'s
    ``observer`` row)."""
    if name == "controller":
        return None
    if name == "observer":
        return load_observer_base(OBSERVER_PATH)
    gains = load_gains(TUNED_PATH)
    return replace(gains, kip_z=STRESS_KIP_Z) if name == "integral_stress" else gains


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
    for name in RESULT_FILES + DISTILLED_FILES:  # not run_folder's files: another run's would
        (run_dir / name).unlink(missing_ok=True)  # pass for this one's
    run_dir.mkdir(parents=True, exist_ok=True)
    saved = json.dumps(asdict(args) | {"run_dir": str(run_dir), "overwrite": False}, indent=1)
    atomic_write(run_dir / "args.json", lambda f: f.write(saved.encode()))
    text = yaml.safe_dump(to_dict(cfg), sort_keys=False)
    atomic_write(run_dir / "config.yaml", lambda f: f.write(text.encode()))
    atomic_write(run_dir / "curve.csv", lambda f: f.write((CURVE_HEADER + "\n").encode()))
    base, mixture = base_gains(args.base), run_mixture(args)
    base_text = json.dumps(base_record(base, args.features, **switches(args),
                                       **history_options(args),
                                       residual_scale=cfg.env.residual_scale), indent=1)
    atomic_write(run_dir / "base.json", lambda f: f.write(base_text.encode()))
    if mixture is not None:
        atomic_write(run_dir / "mixture.yaml", lambda f: f.write(mixture.text.encode()))
    env = run_env(args, cfg, train_seed(args.seed), base, mixture)
    model = build_model(args, env, run_dir, base, cfg.env.residual_scale)
    state = {"wall_s": 0.0, "resumes": 0}
    save_checkpoint(run_dir, model, state)
    return cfg, run_dir, model, state, base, mixture


def run_mixture(args: Args) -> Mixture | None:
    """The training mixture of ``--mixture`` (None for ``none``) with the ``--override``
    entries (and ``--residual-scale``) applied to every training entry and validation cell, as
    ``train/ars_residual.py`` does (a bad one: ``ConfigError`` naming it)."""
    name = optional(args.mixture)
    if name is None:
        return None
    return load_mixture(name).with_overrides(run_overrides(args))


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
            mixture = parse_mixture(path.read_text(), str(path)).with_overrides(
                run_overrides(saved))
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
        with minibatch_warning_off():
            model = resumed_privileged(saved, env, run_dir, base, last, state,
                                       cfg.env.residual_scale) \
                if saved.privileged_critic else \
                load_ppo(ModelBytes.read(last), env=env, device="cpu",
                         tensorboard_log=str(run_dir / "tb"))
    except ModelFileError as err:
        raise UsageError(f"{last} is unreadable (the last checkpoint: {err}){hint}") from None
    if not saved.privileged_critic:
        apply_run_hooks(model, saved, env)
    repair_curve(run_dir / "curve.csv", model.num_timesteps, state.get("curve_row"))
    keep = {k: getattr(args, k) for k in ("total_timesteps", "progress_bar") if k in given}
    return replace(saved, **keep), cfg, run_dir, model, state, base, mixture


def resumed_privileged(args: Args, env: object, run_dir: Path, base: IntegralGains | None,
                       last: Path, state: dict, residual_scale: float | None = None) -> object:
    """A ``--privileged-critic`` run's model from its ``last.zip``: a fresh model of the run's
    options with the zip's weights and optimiser state (``set_parameters``, which reads the
    tensors only: ``baselines.sb3_zip.load_ppo`` takes 54-feature models alone) and the
    counter of ``state.json``."""
    model = build_model(args, env, run_dir, base, residual_scale)
    try:
        model.set_parameters(str(last), exact_match=True, device="cpu")
    except Exception as err:  # torch, zip and SB3 errors alike: not usable
        raise ModelFileError(f"{type(err).__name__}: {err}") from None
    model.num_timesteps = int(state["num_timesteps"])
    return model


def _saved_args(run_dir: Path) -> Args:
    path = run_dir / "args.json"
    saved = read_run_file(path, json.load, "the run's arguments")
    names = {f.name for f in fields(Args)}
    if not isinstance(saved, dict) or set(saved) - names:
        raise UsageError(f"{path} is unreadable (the run's arguments: unknown keys "
                         f"{sorted(set(saved) - names) if isinstance(saved, dict) else saved})")
    args = replace(Args(), **(LEGACY | saved | {"resume": str(run_dir)}))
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
                f"{flag(name)} {mine!r} does not match the run being resumed ({theirs!r} in "
                f"{run_dir / 'args.json'}); allowed: leave {flag(name)} out with --resume, or "
                f"{theirs!r}")


def teach(args: Args, cfg: Config, run_dir: Path, model: object, state: dict,
          base: IntegralGains | ObserverBase | None, mixture: Mixture | None,
          validation: object) -> None:
    """The teacher stage of ``--teacher`` before PPO: the zero start validated first (the start
    the run's result is measured against), then the DAgger fit of the actor
    (``train.ppo.teacher.distil``), its robot-steps added to the counter, the distilled actor
    saved (``distilled.zip``/``.npz``) and validated (the leader if it scores above the start),
    and a checkpoint; ``state["teacher"]`` records it, so a resume does not repeat it."""
    from stable_baselines3.common.logger import configure

    from train.ppo.teacher import distil, teacher_vec_env

    model.set_logger(configure(str(run_dir / "tb" / "teacher"), ["tensorboard"]))
    validation.init_callback(model)
    if "start_step" not in state:
        validation.validate()
    policy = ResidualPolicy(None, cfg, base=base, features=args.features, **switches(args),
                            **history_options(args))
    venv = teacher_vec_env(cfg, args.num_envs, train_seed(args.seed) + TEACHER_SEED_OFFSET,
                           mixture)
    record = distil(model, policy, venv, args.teacher_iterations, args.teacher_steps,
                    args.teacher_keep, args.teacher_epochs, args.teacher_batch,
                    args.teacher_lr, args.seed)
    venv.close()
    model.num_timesteps += record["robot_steps"]
    state["teacher"] = record
    policy_file = policy_file_bytes(actor_of_policy(model.policy), model.residual_base)
    atomic_write(run_dir / DISTILLED_FILES[0], model.save)
    atomic_write(run_dir / DISTILLED_FILES[1], lambda f: f.write(policy_file))
    validation.validate()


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


@releases_run_locks
def train(args: Args, given: set[str]) -> Path:
    """Train (or resume) with the checked options ``args`` (``given``: those the command line
    gave) and return the run folder (locked for the run's life: a second run on the same
    folder is refused); a SIGINT or SIGTERM stops at the next step, saves ``last`` and exits
    130 or 143 (``SystemExit``)."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    torch.set_num_threads(1)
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
        teaching = args.teacher != NONE and "teacher" not in state
        taught = args.teacher_iterations * args.teacher_steps * model.get_env().num_envs \
            if teaching else state.get("teacher", {}).get("robot_steps", 0)
        remaining = -(-(args.total_timesteps - model.num_timesteps - taught * teaching)
                      // rollout) * rollout
        every = min(args.eval_freq, max(rollout, remaining // 10))
        validation = validation_callback(args, cfg, run_dir, state, wall, every, base, cells)
        if teaching and not request:
            teach(args, cfg, run_dir, model, state, base, mixture, validation)
        remaining = -(-(args.total_timesteps - model.num_timesteps) // rollout) * rollout
        print(rounding_note(args.total_timesteps, model.num_timesteps, args.n_steps,
                            model.get_env().num_envs), flush=True)
        batches, rest = divmod(rollout, args.batch_size)
        if rest:
            print(f"--batch-size {args.batch_size}: {batches} minibatches of {args.batch_size} "
                  f"and one of {rest} robot-steps per epoch of each rollout", flush=True)
        status = None
        try:
            callback = CallbackList([validation, warmup_callback(args.critic_warmup + taught),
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
    if "start_step" in state:
        line = settle_result(run_dir, state, Flights(args, cfg, base, cells), optional(args.init))
        save_checkpoint(run_dir, model, state)
        print(line, flush=True)
    if (run_dir / "curve.csv").exists():
        plot_curve(run_dir / "curve.csv", run_dir / "curve.png")
    return run_dir


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
