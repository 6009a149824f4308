"""The callbacks of ``train/ppo_residual.py``'s run (``train.ppo.run``): validation (with the
choice of the leader), the critic's warm-up, and the stop on a signal; and the run's result
(:func:`settle_result`: the leader confirmed on fresh episodes, or the start).

The selection is two-stage because one stage cannot both choose and prove.  The validation
episodes choose the leader among tens of checkpoints, so its score there is the best of many
noisy draws: asked on those episodes, "does it beat the start?" is biased in its favour (the
winner's curse), and a strict interval on them instead keeps nothing that a few episodes
cannot show (issue 29: a from-scratch run's last policy beat the controller by 2.6 [0.9,
4.3] mm on fresh seeds, and its best.zip was the zero residual).  Fresh episodes answer it
without the bias.  The run keeps the few best-scoring checkpoints (``recipe.CANDIDATES``), not
only the leader, and confirms each on the fresh episodes, every interval at the Bonferroni level
of all the updates ever confirmed on them in this run folder, so that the proven one it keeps is
proven jointly with the others it tried (session 12: a resumed run chose an unproven leader and
lost the update it had proven).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from baselines.integral import IntegralGains
from baselines.model_file import actor_of_policy, policy_file_bytes
from baselines.residual import ResidualPolicy, load_actor, policy_actor
from cotransport_env.config import Config
from cotransport_env.files import atomic_write
from cotransport_env.rollout import Episodes, run_episodes
from train.common import VALIDATION_SEED
from train.ppo.options import Args, history_options, switches
from train.ppo.privileged import deployed_actor
from train.ppo.recipe import (
    choose_proven,
    family_confidence,
    paired_gain,
    rank_candidates,
    relative_validation,
)
from train.runs.folder import StopRequest, append_row, save_checkpoint
from train.runs.scalars import ScalarLog, validation_scalars, validation_score
from train.runs.scenario_mix import validation_configs

CONFIRM_SEED = VALIDATION_SEED + 50_000
"""First seed of the confirmation episodes (``CONFIRM_SEED + k``, ``--confirm-episodes`` spread
over the cells): inside the validation range of ``train.common`` and apart from the selection's
``VALIDATION_SEED + k``, so that the candidate is confirmed on episodes that did not choose
it."""
RESULT_FILES = ("start.zip", "start.npz", "leader.zip", "leader.npz")
"""The run files of the selection: the start and the best-scoring checkpoint so far (and the
candidates, :func:`candidate_name`)."""


def candidate_name(step: int) -> str:
    """The stem of the run files of the candidate validated at ``step`` robot-steps."""
    return f"candidate_{int(step)}"


def remove_stale_candidates(run_dir: Path, state: dict) -> None:
    """Delete candidate files that ``state.json`` does not list (a kill between the files and
    the state, or an earlier run in an overwritten folder)."""
    keep = {candidate_name(step) for step, _ in state.get("candidates", [])}
    for path in run_dir.glob("candidate_*.*"):
        if path.suffix in (".zip", ".npz") and path.stem not in keep:
            path.unlink(missing_ok=True)


def start_score(state: dict) -> float:
    """The start's validation score (runs from before ``start_score`` was kept: its entry in
    ``scores``)."""
    if "start_score" in state:
        return float(state["start_score"])
    return float(next(s for step, s in state["scores"] if step == state["start_step"]))


class Flights:
    """The validation flights of a run: its policy on the validation cells (``cfg`` and the
    mixture's ``cells``), seeded ``VALIDATION_SEED + k`` for the selection and
    ``CONFIRM_SEED + k`` for the confirmation (``--confirm-episodes`` spread over the cells), on
    the run's base, features, switches and residual scale."""

    def __init__(self, args: Args, cfg: Config, base: IntegralGains | None = None,
                 cells: tuple = ()) -> None:
        self.cfgs = validation_configs(cfg, tuple(cells))
        self.steps = args.eval_steps
        self.options = {"base": base, "features": args.features} | switches(args) \
            | history_options(args) | {"residual_scale": cfg.env.residual_scale}
        self.selection = [VALIDATION_SEED + k for k in range(args.eval_episodes)]
        per_cell = -(-args.confirm_episodes // len(self.cfgs))
        self.confirmation = [CONFIRM_SEED + k for k in range(per_cell)]

    def fly(self, actor: Callable[[np.ndarray], np.ndarray], seeds: list[int],
            ) -> list[Episodes]:
        """One :class:`Episodes` per cell of ``actor`` (features (n, 54) -> actions (n, 4))."""
        return [run_episodes(c, ResidualPolicy(actor, c, **self.options), seeds, self.steps)
                for c in self.cfgs]


def episode_errors(flown: list[Episodes]) -> list[dict]:
    """Per cell the whole-episode and last-half RMS lists (m) that ``paired_gain`` reads, as
    plain floats (they are kept in ``state.json``)."""
    return [{k: [float(v) for v in ep.metrics()[k]] for k in ("rms_pos", "ss_rms_pos")}
            for ep in flown]


def validation_callback(args: Args, cfg: Config, run_dir: Path, state: dict,
                        wall: Callable[[], float], every: int | None = None,
                        base: IntegralGains | None = None, cells: tuple = ()) -> object:
    """Every ``every`` robot-steps (default ``eval_freq``) and at the end of training:
    validation RMS position error of base + residual vs the base alone (``base``: None = the
    controller) on ``cfg`` and the extra ``cells``, means over cells, logged (and the
    ``train.runs.scalars`` in ``tb/``), the score (with ``--base controller`` and no cells: the
    whole-episode RMS; with ``--reward log``: minus ARS's relative score against the base on
    the same episodes, ``train.ppo.recipe.relative_validation``; else the mean of
    whole-episode and last-half RMS), then the ``last`` checkpoint, and only then the row of
    ``curve.csv`` (so a kill cannot repeat it); the scores are also kept in ``state.json``
    (``scores``).

    The first validation is the run's start: ``start.zip``/``.npz`` and, until the run's end
    settles it (:func:`settle_result`), ``best.zip``/``.npz``; the start is also flown on the
    confirmation episodes (``state["start_confirm"]``).  A later checkpoint with a lower score
    than every earlier one is the leader (``leader.zip``/``.npz``, ``state["leader_step"]``);
    the ``recipe.CANDIDATES`` lowest scores below the start's are the candidates
    (``candidate_<step>.zip``/``.npz``, ``state["candidates"]``, best first)."""
    every = args.eval_freq if every is None else every
    from stable_baselines3.common.callbacks import BaseCallback

    flights = Flights(args, cfg, base, cells)
    by_steady = base is not None or bool(cells)
    relative = args.reward == "log"

    def score_of(flown: list[Episodes]) -> tuple[float, float]:
        whole, steady = np.mean([validation_score(ep) for ep in flown], 0)
        if relative:
            runs = [ep.metrics() for ep in flown]
            return float(whole), -float(np.mean([relative_validation(
                m["rms_pos"], m["ss_rms_pos"], b["rms_pos"], b["ss_rms_pos"])
                for m, b in zip(runs, base_runs, strict=True)]))
        return float(whole), float(steady if by_steady else whole)

    base_flown = flights.fly(lambda x: np.zeros((len(x), 4)), flights.selection)
    base_runs = [ep.metrics() for ep in base_flown]
    reference = float(np.mean([validation_score(ep)[0] for ep in base_flown]))
    curve = run_dir / "curve.csv"
    log = ScalarLog(run_dir)
    remove_stale_candidates(run_dir, state)

    class Validation(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps - state.get("last_eval", -10 ** 12) >= every:
                self._validate()
            return True

        def _on_training_end(self) -> None:  # the last update is made after the last step
            if state.get("last_eval") != self.num_timesteps:
                self._validate()

        def _save(self, *names: str) -> None:
            actor = actor_of_policy(self.model.policy)
            policy_file = policy_file_bytes(deployed_actor(actor) if args.privileged_critic
                                            else actor, self.model.residual_base)
            for name in names:
                atomic_write(run_dir / f"{name}.zip", self.model.save)
                atomic_write(run_dir / f"{name}.npz", lambda f: f.write(policy_file))

        def validate(self) -> None:
            """Validate now, outside ``learn`` (the teacher stage, ``train.ppo.run.teach``)."""
            self.num_timesteps = self.model.num_timesteps
            self._validate()

        def _validate(self) -> None:
            actor = deployed_actor(actor_of_policy(self.model.policy)) \
                if args.privileged_critic else policy_actor(self.model.policy)
            flown = flights.fly(actor, flights.selection)
            rms, score = score_of(flown)
            log.write(validation_scalars(flown), self.num_timesteps)
            self.logger.record("validation/rms_pos_residual_m", rms)
            self.logger.record("validation/rms_pos_controller_m", reference)
            self.logger.record("validation/score_m", score)
            row = f"{self.num_timesteps},{wall():.1f},{rms:.6f},{reference:.6f}"
            state.update(last_eval=self.num_timesteps, curve_row=row, wall_s=wall(),
                         scores=state.get("scores", []) + [[self.num_timesteps, score]])
            if "start_step" not in state:
                state["start_confirm"] = episode_errors(flights.fly(actor,
                                                                    flights.confirmation))
                self._save("start", "best", "leader")
                state.update(start_step=self.num_timesteps, leader_step=self.num_timesteps,
                             leader_score=score, start_score=score, candidates=[])
            elif score < state["leader_score"]:
                self._save("leader")
                state.update(leader_step=self.num_timesteps, leader_score=score)
            before = state.get("candidates", [])
            if self.num_timesteps != state["start_step"]:
                state["candidates"] = rank_candidates(before, self.num_timesteps, score,
                                                      start_score(state))
                if any(step == self.num_timesteps for step, _ in state["candidates"]):
                    self._save(candidate_name(self.num_timesteps))
            save_checkpoint(run_dir, self.model, state)
            remove_stale_candidates(run_dir, state)
            append_row(curve, row)

    return Validation()


def settle_result(run_dir: Path, state: dict, flights: Flights, init: str | None,
                  confidence: float = 0.95) -> str:
    """Decide the run's result and return its one-line report.  The candidates (the
    best-scoring checkpoints, ``validation_callback``; runs from before them: the leader) and
    the result of an earlier settlement, if proven, each fly the confirmation episodes once (a
    candidate already flown reuses ``state["confirmed"]``), paired with the start on the same
    episodes (``train.ppo.recipe.paired_gain``) at the Bonferroni level of all the updates
    ever confirmed in the run (``family_confidence``), so that the intervals hold together at
    ``confidence``; ``best.zip``/``.npz`` become the proven candidate's with the largest gain
    (``choose_proven``), else the start's.  The figures go to ``state["result"]``, the
    flights to ``state["confirm_flights"]``; ``init``: the start's policy file, for the line
    (None: zero)."""
    start = f"its start ({init})" if init else "its start (the zero residual)"
    best = run_dir / "best.zip"
    stems = {int(step): candidate_name(step) for step, _ in state["candidates"]} \
        if "candidates" in state else {}
    if "candidates" not in state and state["leader_step"] != state["start_step"]:
        stems[int(state["leader_step"])] = "leader"
    earlier = state.get("result") or {}
    if earlier.get("file", "start") != "start":
        stems.setdefault(int(earlier.get("step", earlier["leader_step"])), "best")
    if not stems:
        state["result"] = {"file": "start", "leader_step": None}
        return f"result: {best} is {start}: no update scored above it on the validation " \
            f"episodes"
    confirmed = state.setdefault("confirmed", {})
    for step, stem in stems.items():
        if str(step) not in confirmed:
            flown = flights.fly(load_actor(run_dir / f"{stem}.npz"), flights.confirmation)
            confirmed[str(step)] = episode_errors(flown)
            state["confirm_flights"] = state.get("confirm_flights", 0) + \
                len(flights.confirmation) * len(flights.cfgs)
    tests = len(confirmed)
    level = family_confidence(confidence, tests)
    gains = {step: paired_gain(confirmed[str(step)], state["start_confirm"], level)
             for step in stems}
    chosen = choose_proven(gains)
    source = "start" if chosen is None else stems[chosen]
    for suffix in (".zip", ".npz"):
        data = (run_dir / f"{source}{suffix}").read_bytes()
        atomic_write(run_dir / f"best{suffix}", lambda f, data=data: f.write(data))
    shown = state["leader_step"] if chosen is None and state["leader_step"] in gains \
        else chosen if chosen is not None else min(gains)
    mean, lo, hi, n = gains[shown]
    state["result"] = {"file": source,
                       "step": chosen, "leader_step": state["leader_step"], "gain": mean,
                       "lo": lo, "hi": hi, "episodes": n, "confidence": level, "tests": tests,
                       "candidates": {str(k): list(v[:3]) for k, v in gains.items()}}
    confirm = f"{len(flights.confirmation)} fresh validation episodes per cell x " \
        f"{len(flights.cfgs)} cell{'s' * (len(flights.cfgs) > 1)} (seeds {CONFIRM_SEED} + k)"
    others = ", ".join(f"at {k}: {g[0]:+.4f} [{g[1]:+.4f}, {g[2]:+.4f}]"
                       for k, g in sorted(gains.items()) if k != shown)
    family = f"{tests} update{'s' * (tests > 1)} confirmed on these episodes in this run" + \
        (f", so the intervals hold together at {100 * confidence:g} % (Bonferroni)"
         if tests > 1 else "") + (f"; the others here {others}" if others else "") + \
        f"; {state['confirm_flights']} confirmation flights of updates in all"
    lower = 100 * (1 - np.exp(-mean))
    gain = f"{mean:+.4f} [{lo:+.4f}, {hi:+.4f}] (ARS's relative score: minus the log of the " \
        f"RMS ratio, here {abs(lower):.1f} % {'lower' if lower >= 0 else 'higher'} RMS; paired " \
        f"{100 * level:.3g} % t interval over {confirm}; {family})"
    if chosen is not None:
        return f"result: {best} is the update at {chosen} robot-steps: it beats {start} by {gain}"
    return f"result: {best} is {start}: the best-scoring update (at {shown} robot-steps) " \
        f"differs from it by {gain}, within the validation noise"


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
