"""The pieces of ``train/ppo_residual.py``'s recipes: the log reward and the validation score of
every run, and the start on a linear residual of ``--init``.

The shipped residual (``cotransport_env/data/models/residual_stress.npz``: a linear map ``a = W x``
of the robot's own equilibrium features, trained by ARS, on the tuned integral base with ``kip_z``
and the saturation switches) wins all three suites; PPO at 100 Hz from zero on that base did not
(``cotransport_env/data/models/README.md``).  With ``--init`` PPO starts from it (or from any
bias-free linear policy file) and learns a nonlinear correction (the default recipe instead
starts at zero on the wrench observer, ``train/ppo_residual.py``):

    a(x) = W x + V relu(U x)            (W: 4 x 54 from ARS; U: H x 54; V: 4 x H, V = 0 at start)

written as one bias-free ReLU MLP, so that the policy file (``baselines/model_file.py``) and
SB3's ``MlpPolicy`` hold it unchanged: since ``x = relu(x) - relu(-x)``, the hidden layer is
``[U; I; -I] x`` (H + 108 units) and the output layer ``[V, W, -W]``; further hidden layers
pass the 108 identity units through (``relu`` of a non-negative value is itself).  At the
start the actor's action equals the ARS residual's exactly (:func:`init_from_linear`), and PPO
trains every weight, the ARS part included (``--no-train-linear``: the correction alone,
``train.ppo.model.freeze_linear_part``).  Exploration is gSDE with one draw per team
(``train.ppo.model.share_team_noise``).

Reward (:class:`LogErrorReward`): ``-log(1 + (|e_p| / E0)^2)`` per step, from the true payload
error (the env's reward with every weight but the position one at zero is ``-|e_p|``).  It
weighs a relative improvement equally at 3 mm (the steady state) and at 30 mm (the transient),
as the evaluation's pair of metrics and ARS's log-ratio score do; a linear ``-|e_p|`` term
makes the steady state worth a tenth of the transient.  A termination costs
``TERMINATION_STEPS`` steps at the tube radius.

Validation (:func:`relative_validation`): ARS's score ``-(log(rms / rms_base) + log(ss /
ss_base)) / 2`` per episode against the base alone on the same seeds, loss-averse, averaged
over the mixture's validation cells, so that the candidate is chosen by the metric of the
verdict and not by the error in metres (which the large errors of wind cells dominate).  It
replaces the start as ``best.zip`` only if it also beats the start beyond the noise on fresh
episodes (:func:`beats_start`, ``train.ppo.callbacks.settle_result``); the run keeps the
:data:`CANDIDATES` best-scoring checkpoints (:func:`rank_candidates`), confirms each at the
family's level (:func:`family_confidence`) and keeps the best proven one
(:func:`choose_proven`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from baselines.features import FEATURE_DIM
from baselines.model_file import NumpyActor
from cotransport_env.config import Config

E0 = 0.002  # m: the error below which the log reward turns quadratic
TERMINATION_STEPS = 100  # a termination costs this many steps at the tube radius
PASS = 2 * FEATURE_DIM  # identity units relu(x), relu(-x) of each hidden layer


def position_reward_config(cfg: Config) -> Config:
    """``cfg`` with the env's reward equal to ``-|e_p|`` (m): every weight but position 0."""
    e = replace(cfg.env, alive_bonus=0.0, position_weight=1.0, attitude_weight=0.0,
                effort_weight=0.0, termination_penalty=0.0)
    return replace(cfg, env=e)


def log_error_reward(error: np.ndarray, terminated: np.ndarray, tube: float) -> np.ndarray:
    """Per-step reward (float32) of payload errors ``error`` (m) and termination flags (same
    shape): ``-log(1 + (e / E0)^2)``, minus ``TERMINATION_STEPS`` times its value at ``tube``
    (m) where the episode terminated."""
    cost = np.log1p((np.asarray(error, float) / E0) ** 2)
    cost = cost + np.where(terminated, TERMINATION_STEPS * np.log1p((tube / E0) ** 2), 0.0)
    return (-cost).astype(np.float32)


def log_reward_vec_env(venv: object, tube: float) -> object:
    """Replace the rewards of ``venv`` (whose env reward is ``-|e_p|``, see
    :func:`position_reward_config`) by :func:`log_error_reward`; truncations are not
    terminations (``TimeLimit.truncated``)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class LogErrorReward(VecEnvWrapper):
        def reset(self) -> np.ndarray:
            return self.venv.reset()

        def step_wait(self) -> tuple:
            obs, rew, done, infos = self.venv.step_wait()
            terminated = np.array([bool(d) and not info.get("TimeLimit.truncated", False)
                                   for d, info in zip(done, infos, strict=True)])
            return obs, log_error_reward(-np.asarray(rew, float), terminated, tube), done, infos

    return LogErrorReward(venv)


def passthrough_layers(linear: np.ndarray, hidden: int, layers: int,
                       rng: np.random.Generator) -> NumpyActor:
    """The bias-free ReLU MLP ``a = W x + V relu(U x)`` with ``V = 0`` (module docstring):
    ``linear`` W (4, 54); ``layers`` >= 1 hidden layers of ``hidden + 108`` units, the
    ``hidden`` free units drawn orthogonal (gain sqrt(2)) from ``rng``."""
    W = np.asarray(linear, np.float32)
    if W.shape != (4, FEATURE_DIM):
        raise ValueError(f"linear part has shape {W.shape}; allowed: (4, {FEATURE_DIM})")
    eye = np.eye(FEATURE_DIM, dtype=np.float32)

    def ortho(rows: int, cols: int) -> np.ndarray:
        q, r = np.linalg.qr(rng.standard_normal((max(rows, cols), min(rows, cols))))
        q = q * np.sign(np.diag(r))
        return (np.sqrt(2.0) * (q if rows >= cols else q.T)).astype(np.float32)

    weights = [np.concatenate([ortho(hidden, FEATURE_DIM), eye, -eye])]
    for _ in range(layers - 1):
        w = np.zeros((hidden + PASS, hidden + PASS), np.float32)
        w[:hidden, :hidden] = ortho(hidden, hidden)
        w[hidden:, hidden:] = np.eye(PASS, dtype=np.float32)
        weights.append(w)
    weights.append(np.concatenate([np.zeros((4, hidden), np.float32), W, -W], 1))
    return NumpyActor(tuple(weights), tuple(np.zeros(len(w), np.float32) for w in weights),
                      "relu")


def init_from_linear(policy: object, linear: np.ndarray, hidden: int, layers: int,
                     seed: int) -> None:
    """Set the actor of an SB3 ``ActorCriticPolicy`` (ReLU, ``layers`` hidden layers of
    ``hidden + 108`` units) to :func:`passthrough_layers` of ``linear``; inputs after the 54
    features (``--privileged-critic``'s) get weight zero."""
    import torch

    actor = passthrough_layers(linear, hidden, layers, np.random.default_rng(seed))
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(policy.action_net)
    extra = linears[0].weight.shape[1] - FEATURE_DIM  # inputs beyond the features: weight 0
    if extra > 0:
        first = np.pad(actor.weights[0], ((0, 0), (0, extra)))
        actor = NumpyActor((first,) + actor.weights[1:], actor.biases, actor.activation)
    if [tuple(m.weight.shape) for m in linears] != [w.shape for w in actor.weights]:
        raise ValueError(f"actor layers {[tuple(m.weight.shape) for m in linears]}; expected "
                         f"{[w.shape for w in actor.weights]}")
    with torch.no_grad():
        for m, w in zip(linears, actor.weights, strict=True):
            m.weight.copy_(torch.as_tensor(w))
            if m.bias is not None:
                m.bias.zero_()


def relative_validation(whole: np.ndarray, steady: np.ndarray, whole_base: np.ndarray,
                        steady_base: np.ndarray, loss_aversion: float = 2.0) -> float:
    """Mean ARS score (``train.ars.run.relative_score``) of per-episode RMS errors
    against the base's on the same episodes; higher is better, 0 = the base."""
    from train.ars.run import relative_score

    return float(np.mean(relative_score(whole, steady, whole_base, steady_base,
                                        loss_aversion)))


def paired_gain(runs: list[dict], start: list[dict], confidence: float = 0.95,
                ) -> tuple[float, float, float, int]:
    """How much a candidate beats the run's starting policy on the same validation episodes:
    per episode (every cell's, pooled) ARS's score of the candidate's whole-episode and
    last-half RMS against the start's (``train.ars.run.relative_score``, no loss aversion:
    ``log`` of the RMS ratio, so 0.03 is about 3 % lower RMS), as ``(mean, lo, hi, n)`` with
    the ``confidence`` Student-t interval over the ``n`` episodes.  ``runs``, ``start``: per
    cell, the ``Episodes.metrics()`` (or their ``rms_pos`` and ``ss_rms_pos`` lists)."""
    from cotransport_env.metrics import t_interval
    from train.ars.run import relative_score

    r = np.concatenate([relative_score(np.asarray(m["rms_pos"], float),
                                       np.asarray(m["ss_rms_pos"], float),
                                       np.asarray(s["rms_pos"], float),
                                       np.asarray(s["ss_rms_pos"], float))
                        for m, s in zip(runs, start, strict=True)])
    mean, lo, hi = t_interval(r, confidence)
    return mean, lo, hi, len(r)


def beats_start(runs: list[dict], start: list[dict], confidence: float = 0.95) -> bool:
    """Whether a candidate is better than the run's start beyond the episodes' noise: the
    lower end of :func:`paired_gain`'s interval above zero (at least two episodes).  On the
    episodes that chose the candidate this is biased in its favour (the best of many noisy
    scores); ``train.ppo.callbacks.settle_result`` asks it on fresh episodes."""
    _, lo, _, n = paired_gain(runs, start, confidence)
    return proves_gain(lo, n)


def proves_gain(lo: float, n: int) -> bool:
    """The selection's rule on :func:`paired_gain`'s lower end ``lo`` over ``n`` episodes."""
    return n > 1 and lo > 0.0


CANDIDATES = 3
"""How many checkpoints the run keeps on disk to confirm (the best validation scores above the
start's).  More than one because the choosing episodes rank near-equal updates by noise (issue 29
session 12: seed 1's 3.45 M leader scored +0.0148 there and was not proven, the 2.08 M update it
displaced was); three, because Bonferroni over three widens the confirmation interval by a quarter
(t 2.45 against 1.99 over 70 episodes) and costs three confirmation blocks, where ten would
widen it by half."""


def rank_candidates(candidates: list, step: int, score: float, start_score: float,
                    k: int = CANDIDATES) -> list:
    """The candidates ``[[step, score], ...]`` (best first; lower score is better) after a
    validation of ``step`` with ``score``: it enters only if it scores below the start's
    ``start_score``, and only the ``k`` best stay (among equal scores the earlier)."""
    if not score < start_score:
        return [list(c) for c in candidates]
    ranked = sorted([*map(list, candidates), [int(step), float(score)]], key=lambda c: c[1])
    return ranked[:k]


def family_confidence(confidence: float, tests: int) -> float:
    """The level of each interval so that ``tests`` of them hold together at ``confidence``
    (Bonferroni: each misses with probability ``(1 - confidence) / tests``)."""
    return 1.0 - (1.0 - confidence) / max(int(tests), 1)


def choose_proven(gains: dict) -> int | None:
    """Of ``{step: (mean, lo, hi, n)}`` (:func:`paired_gain` at the family's level), the
    proven candidate (:func:`proves_gain`) with the largest mean gain, or None.  Choosing among
    intervals that hold jointly keeps the chosen one's interval honest."""
    proven = [s for s, (_, lo, _, n) in gains.items() if proves_gain(lo, n)]
    return max(proven, key=lambda s: (gains[s][0], -s)) if proven else None


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
