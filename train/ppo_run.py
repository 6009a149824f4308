"""The training run of ``train/ppo_residual.py`` (its options and help are there): the run
folder (started, or resumed with every file checked), the callbacks (validation, critic warm-up,
stop), the loop.  What it trains, the VecEnv and the PPO model: ``train.ppo_model``.

Imported only after the options are parsed and checked, so that ``--help`` and bad options
answer without loading the numerical core.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np
import yaml

from baselines.integral import IntegralGains
from baselines.model_file import (
    ModelBytes,
    ModelFileError,
    actor_of_policy,
    load_ppo,
    policy_file_bytes,
)
from baselines.residual import ResidualPolicy, base_from_record, base_record, policy_actor
from cotransport_env.config import Config, ConfigError, load_config, to_dict
from cotransport_env.files import atomic_write, save_figure
from cotransport_env.rollout import Episodes, run_episodes
from train.common import VALIDATION_SEED, UsageError, parse_overrides, rounding_note, train_seed
from train.ppo_model import apply_run_hooks, build_model, minibatch_warning_off, run_env
from train.ppo_options import (
    LEGACY,
    RESUME_FLAGS,
    STRESS_KIP_Z,
    Args,
    check_args,
    flag,
    optional,
    switches,
)
from train.ppo_recipe import beats_start, relative_validation
from train.run_folder import (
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
from train.scalars import ScalarLog, validation_scalars, validation_score
from train.scenario_mix import Mixture, load_mixture, parse_mixture
from train.tune_integral import TUNED_PATH, load_gains


def resolve_config(args: Args) -> Config:
    """The scenario with ``action_mode="residual"`` and the ``--override`` entries."""
    return load_config(args.config, action_mode="residual", **parse_overrides(args.override))


def base_gains(name: str) -> IntegralGains | None:
    """The gains of ``--base`` ``name``: None (the controller), the tuned integral gains, or
    those with the vertical gain ``STRESS_KIP_Z`` (``integral_stress``, whose attitude-gain
    schedule is the switch ``saturation_scheduled``, ``train.ppo_options.switches``)."""
    if name == "controller":
        return None
    gains = load_gains(TUNED_PATH)
    return replace(gains, kip_z=STRESS_KIP_Z) if name == "integral_stress" else gains


def validation_callback(args: Args, cfg: Config, run_dir: Path, state: dict,
                        wall: Callable[[], float], every: int | None = None,
                        base: IntegralGains | None = None, cells: tuple = ()) -> object:
    """Every ``every`` robot-steps (default ``eval_freq``) and at the end of training:
    validation RMS position error of base + residual vs the base alone (``base``: None = the
    controller) on ``cfg`` and the extra ``cells``, means over cells, logged (and the
    ``train.scalars`` in ``tb/``); ``best.zip`` if the score improved (with ``--base
    controller`` and no cells: the whole-episode RMS, as before; with ``--reward log``: minus
    ARS's relative score against the base on the same episodes,
    ``train.ppo_recipe.relative_validation``, and then only a checkpoint that beats the
    run's start beyond the noise, ``ppo_recipe.beats_start``; else the mean of whole-episode
    and last-half RMS), then the ``last`` checkpoint, and only then the row of ``curve.csv``
    (so a kill cannot repeat it); the scores are also kept in ``state.json`` (``scores``)."""
    every = args.eval_freq if every is None else every
    from stable_baselines3.common.callbacks import BaseCallback

    seeds = [VALIDATION_SEED + k for k in range(args.eval_episodes)]
    cfgs = (cfg,) + tuple(cells)
    by_steady = base is not None or bool(cells)
    relative = args.reward == "log"
    options = {"base": base, "features": args.features} | switches(args)

    def episodes(make: Callable[[Config], object]) -> list[Episodes]:
        return [run_episodes(c, make(c), seeds, args.eval_steps) for c in cfgs]

    def fly(make: Callable[[Config], object]) -> tuple[float, float, list[Episodes]]:
        flown = episodes(make)
        whole, steady = np.mean([validation_score(ep) for ep in flown], 0)
        if relative:
            runs = [ep.metrics() for ep in flown]
            return float(whole), -float(np.mean([relative_validation(
                m["rms_pos"], m["ss_rms_pos"], b["rms_pos"], b["ss_rms_pos"])
                for m, b in zip(runs, base_runs, strict=True)])), flown
        return float(whole), float(steady if by_steady else whole), flown

    def better(score: float, flown: list[Episodes]) -> bool:
        """A new best: a lower score and, with the relative score, better than the run's
        first validation (its start, kept in ``state.json``) beyond the episodes' noise."""
        if not score < state.get("best_rms", np.inf):
            return False
        if not relative:
            return True
        runs = [{k: [float(v) for v in ep.metrics()[k]] for k in ("rms_pos", "ss_rms_pos")}
                for ep in flown]
        if "start_runs" not in state:
            state["start_runs"] = runs
            return True
        return beats_start(runs, state["start_runs"])

    base_flown = episodes(lambda c: ResidualPolicy(lambda x: np.zeros((len(x), 4)), c,
                                                   **options))
    base_runs = [ep.metrics() for ep in base_flown]
    reference = float(np.mean([validation_score(ep)[0] for ep in base_flown]))
    curve = run_dir / "curve.csv"
    log = ScalarLog(run_dir)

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
            rms, score, flown = fly(lambda c: ResidualPolicy(actor, c, **options))
            log.write(validation_scalars(flown), self.num_timesteps)
            self.logger.record("validation/rms_pos_residual_m", rms)
            self.logger.record("validation/rms_pos_controller_m", reference)
            self.logger.record("validation/score_m", score)
            row = f"{self.num_timesteps},{wall():.1f},{rms:.6f},{reference:.6f}"
            state.update(last_eval=self.num_timesteps, curve_row=row, wall_s=wall(),
                         scores=state.get("scores", []) + [[self.num_timesteps, score]])
            if better(score, flown):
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
    base, mixture = base_gains(args.base), run_mixture(args)
    base_text = json.dumps(base_record(base, args.features, **switches(args)), indent=1)
    atomic_write(run_dir / "base.json", lambda f: f.write(base_text.encode()))
    if mixture is not None:
        atomic_write(run_dir / "mixture.yaml", lambda f: f.write(mixture.text.encode()))
    env = run_env(args, cfg, train_seed(args.seed), base, mixture)
    model = build_model(args, env, run_dir, base)
    state = {"wall_s": 0.0, "resumes": 0}
    save_checkpoint(run_dir, model, state)
    return cfg, run_dir, model, state, base, mixture


def run_mixture(args: Args) -> Mixture | None:
    """The training mixture of ``--mixture`` (None for ``none``) with the ``--override``
    entries applied to every training entry and validation cell, as ``train/ars_residual.py``
    does (a bad one: ``ConfigError`` naming it)."""
    name = optional(args.mixture)
    if name is None:
        return None
    return load_mixture(name).with_overrides(parse_overrides(args.override))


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
                parse_overrides(saved.override))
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
            model = load_ppo(ModelBytes.read(last), env=env, device="cpu",
                             tensorboard_log=str(run_dir / "tb"))
    except ModelFileError as err:
        raise UsageError(f"{last} is unreadable (the last checkpoint: {err}){hint}") from None
    apply_run_hooks(model, saved, env)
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
        remaining = -(-(args.total_timesteps - model.num_timesteps) // rollout) * rollout
        print(rounding_note(args.total_timesteps, model.num_timesteps, args.n_steps,
                            model.get_env().num_envs), flush=True)
        batches, rest = divmod(rollout, args.batch_size)
        if rest:
            print(f"--batch-size {args.batch_size}: {batches} minibatches of {args.batch_size} "
                  f"and one of {rest} robot-steps per epoch of each rollout", flush=True)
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
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
