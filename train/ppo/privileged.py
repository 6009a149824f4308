"""The asymmetric actor-critic of ``train/ppo_residual.py --privileged-critic``: the critic
reads what no robot knows, the actor only the robot's own features.

Each SB3 sub-env (robot) observes ``[x (54), p (PRIVILEGED_DIM)]``: its own features ``x``
(``baselines.features``) and the privileged vector ``p`` of its team, read from the simulator
(:func:`privileged_state`).  The actor's weights on ``p`` are zero and take no gradient
(:func:`mask_privileged_inputs`), so the actor is exactly a function of ``x``: it is exported
and flown on ``x`` alone (:func:`deployed_actor`), while the critic's value (and so PPO's
advantages) can use the team's true error, the true disturbance and the true layout.  That
removes from the advantages what a robot's own stream cannot explain (Pinto et al.,
"Asymmetric actor critic for image-based robot learning", RSS 2018).

| index | name | unit (scale) |
|---|---|---|
| 0-2 | true payload position error ``x - x_ref``, inertial | m (/ 0.05) |
| 3-5 | true velocity error ``v - v_ref``, inertial | m/s (/ 0.2) |
| 6-8 | true body rate, body | rad/s (/ 0.5) |
| 9-11 | true rotation's third column (the body z axis) minus (0, 0, 1) | 1 (/ 0.05) |
| 12-14 | wind plus the current gust, inertial | N (/ 0.5) |
| 15-17 | torque of equal hover thrusts about the true CoM (layout, CoM offset) | N m (/ 0.2) |
| 18 | true mass over nominal, minus 1 | 1 (/ 0.1) |
| 19 | team size N | 1 (/ 10) |
| 20 | time since reset over the episode | 1 |

Not the team's wrench or rotor thrusts: they show the exploration noise that gSDE holds for 50
steps, and a value that sees the current action's noise is no baseline.

**Measured so far, worse than the plain critic** (``models/README.md``, issue 29): from scratch
on the controller (seeds 0 and 1) every version (with the wrench, without it as here, with
only the per-episode entries) made the policy worse where the plain critic's runs improved;
on the shipped policy it drifted below its start as the plain critic does.  Why is not known.
Kept as an option for that reason: the lever the issue names, tested, with its measurement.

A finished episode's terminal observation (the critic's bootstrap at a time limit) carries the
privileged vector of the step before its end: the simulator has already reset that copy.
"""

from __future__ import annotations

import numpy as np

from baselines.features import FEATURE_DIM
from baselines.model_file import NumpyActor

PRIVILEGED_DIM = 21
_SCALE = np.array([0.05] * 3 + [0.2] * 3 + [0.5] * 3 + [0.05] * 3 + [0.5] * 3
                  + [0.2] * 3 + [0.1, 10.0, 1.0])


def team_privileged(venv: object) -> np.ndarray:
    """(M, PRIVILEGED_DIM) float64, the table's entries of each copy of one
    ``CoTransportVecEnv`` ``venv`` (unscaled)."""
    sim, cfg = venv.task.sim, venv.config
    state, ref = sim.state, sim.reference_now()
    g = sim.params.gravity
    mg = sim.nominal_mass * g
    mixing = sim.data.mixing  # (M, N, 4, 4): rotor thrusts -> body wrench about the true CoM
    hover = np.full(mixing.shape[:3], mg / (4 * sim.num_robots))
    imbalance = np.einsum("mnij,mnj->mi", mixing, hover)[:, 1:]
    z_axis = state.rotation[:, :, 2] - np.array([0.0, 0.0, 1.0])
    M = sim.num_envs
    return np.concatenate([
        state.position - ref.position, state.velocity - ref.velocity, state.omega, z_axis,
        sim.params.wind + sim.data.gust, imbalance,
        (sim.data.mass / sim.nominal_mass - 1)[:, None], np.full((M, 1), sim.num_robots),
        (sim.data.steps / cfg.sim.max_steps)[:, None]], axis=1)


def privileged_state(raw: object) -> np.ndarray:
    """(num_envs, PRIVILEGED_DIM) float32: each robot's row is its team's
    :func:`team_privileged`, scaled; ``raw`` is a ``CoTransportVecEnv`` or a
    ``train.runs.scenario_mix.MixtureVecEnv`` of them."""
    parts = []
    for venv in getattr(raw, "venvs", [raw]):
        rows = team_privileged(venv) / _SCALE
        parts.append(np.repeat(rows, venv.num_robots, axis=0))
    return np.nan_to_num(np.concatenate(parts)).astype(np.float32)


def privileged_vec_env(venv: object, raw: object) -> object:
    """``venv`` (features of ``raw``'s robots) with :func:`privileged_state` appended to every
    observation."""
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class PrivilegedObs(VecEnvWrapper):
        def __init__(self) -> None:
            box = spaces.Box(-np.inf, np.inf, (FEATURE_DIM + PRIVILEGED_DIM,), np.float32)
            super().__init__(venv, observation_space=box)
            self._last = None

        def reset(self) -> np.ndarray:
            obs = self.venv.reset()
            self._last = privileged_state(raw)
            return np.concatenate([obs, self._last], 1)

        def step_wait(self) -> tuple:
            obs, rew, done, infos = self.venv.step_wait()
            for k in np.flatnonzero(done):
                infos[k]["terminal_observation"] = np.concatenate(
                    [infos[k]["terminal_observation"], self._last[k]])
            self._last = privileged_state(raw)
            return np.concatenate([obs, self._last], 1), rew, done, infos

    return PrivilegedObs()


def _first_actor_layer(policy: object) -> object:
    import torch

    layers = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    return layers[0] if layers else policy.action_net


def mask_privileged_inputs(policy: object) -> None:
    """Zero the actor's first-layer weights on the privileged inputs and keep them zero (a
    gradient hook zeroes their gradients, so Adam never moves them).  Hooks are not saved in
    a zip: a resume calls this again."""
    import torch

    layer = _first_actor_layer(policy)
    if layer.weight.shape[1] != FEATURE_DIM + PRIVILEGED_DIM:
        raise ValueError(f"actor input {layer.weight.shape[1]}; expected "
                         f"{FEATURE_DIM + PRIVILEGED_DIM} (features and privileged state)")
    mask = torch.zeros_like(layer.weight)
    mask[:, :FEATURE_DIM] = 1.0
    with torch.no_grad():
        layer.weight.mul_(mask)
    layer.weight.register_hook(lambda g: g * mask)


def deployed_actor(actor: NumpyActor) -> NumpyActor:
    """The actor of a privileged-critic policy on the features alone: its first layer
    without the (zero) privileged columns; any other actor unchanged."""
    W = actor.weights[0]
    if W.shape[1] == FEATURE_DIM:
        return actor
    if W.shape[1] != FEATURE_DIM + PRIVILEGED_DIM or np.any(W[:, FEATURE_DIM:]):
        raise ValueError(f"actor input {W.shape[1]} with nonzero privileged weights; a "
                         f"deployable actor reads the {FEATURE_DIM} features only")
    return NumpyActor((W[:, :FEATURE_DIM],) + tuple(actor.weights[1:]), actor.biases,
                      actor.activation)


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
