"""The callbacks of ``train/ppo_residual.py``'s run (``train.ppo_run``): validation (with the
selection of ``best.zip``), the critic's warm-up, and the stop on a signal.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from baselines.integral import IntegralGains
from baselines.model_file import actor_of_policy, policy_file_bytes
from baselines.residual import ResidualPolicy, policy_actor
from cotransport_env.config import Config
from cotransport_env.files import atomic_write
from cotransport_env.rollout import Episodes, run_episodes
from train.common import VALIDATION_SEED
from train.ppo_options import Args, switches
from train.ppo_recipe import beats_start, relative_validation
from train.run_folder import StopRequest, append_row, save_checkpoint
from train.scalars import ScalarLog, validation_scalars, validation_score
from train.scenario_mix import validation_configs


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
    cfgs = validation_configs(cfg, tuple(cells))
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


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
