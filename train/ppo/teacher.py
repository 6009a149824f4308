"""A privileged teacher and its decentralised student: DAgger into the SB3 actor before PPO.

Issue 29 item 3's lever "a teacher-student split: a privileged teacher, then a student that
infers the hidden factors from its own stream" (RMA: A. Kumar, Z. Fu, D. Pathak and J. Malik,
"RMA: Rapid Motor Adaptation for Legged Robots", RSS 2021), fitted by dataset aggregation
(DAgger: S. Ross, G. Gordon and J. A. Bagnell, "A Reduction of Imitation Learning and
Structured Prediction to No-Regret Online Learning", AISTATS 2011).

## The teacher (``--teacher allocation``): the team's wrench, realised with the true layout
Robot ``i`` of a team commands its own desired team wrench ``w_i = (f_z, tau)`` (body frame,
N and N m about the object origin; the observer base's corrected command) and allocates its
``1/N`` share by eqs. (11)-(25), which assume the nominal layout of its peers: on a
centro-symmetric ring the shares add up to the team's mean command ``w = mean_i w_i``
(Proposition 1), off it they do not.  The teacher knows the true attachments ``d, alpha``
(``sim.data``, training only) and every robot's base thrusts ``f_b`` (4N,), and adds to them
the minimum-norm correction that makes the team realise ``w``::

    A = joint_mixing(d, alpha)                   (4, 4N), baselines.centralised
    f* = f_b + A^+ (w - A f_b)                   (4N,) N;  robot i's block f*_i

so ``A f* = w`` for a full-rank ``A``, and ``f* = f_b`` wherever the decentralised allocation
is already exact (the nominal ring).  (The minimum-norm allocation ``A^+ w_i`` itself is a
worse teacher: it moves the null space the paper's allocation uses, by more than the
residual's bounds, measured in ``models/README.md``.)  The label is a function of the robot's
own state and of the layout and its peers' thrusts, which its stream partly reveals.

## The target: the residual action that turns the base's thrust into the teacher's
Through the deployed residual's own operations (``ResidualPolicy.combine``): the residual
``r = s g a`` (``s`` the residual scale, times ``8 / N`` when team-scaled; ``g = 1 - gate *
fallback`` the saturation gate's factor), margin-clipped; so the target is
``a* = clip(margin_clip(f*_i - f_base) / (s g), -1, 1)`` (:func:`residual_target`), and rows
with ``g = 0`` (the residual is switched off there) carry no label.

## The student and the fit
The student is the SB3 policy's deterministic actor on the robot's own inputs (its features,
or their history): it never sees the layout.  DAgger (:func:`dagger`): roll the current
student out on the run's training mixture (iteration 0: the zero start, i.e. the base),
label every visited robot-step with the teacher, aggregate, and refit the actor by mean
squared error with Adam on minibatches (:func:`fit_actor`); the budgets are counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baselines.centralised import joint_mixing
from cotransport_env.control.actions import margin_clip


def teacher_thrusts(mixing: np.ndarray, pinv: np.ndarray, f_base: np.ndarray,
                    wrench: np.ndarray) -> np.ndarray:
    """The teacher's rotor thrusts (B, N, 4) in N, ``f* = f_b + A^+ (w - A f_b)`` per team
    (module docstring).

    Args:
        mixing: (B, 4, 4N) the true ``A`` (``baselines.centralised.joint_mixing``).
        pinv: (B, 4N, 4) its pseudo-inverse.
        f_base: (B, N, 4) N, the base's rotor thrusts.
        wrench: (B, N, 4) each robot's desired team wrench ``(f_z, tau)``, N and N m, body
            frame, about the object origin; the team's target is their mean.
    """
    f_base, wrench = np.asarray(f_base, float), np.asarray(wrench, float)
    B, N = f_base.shape[:2]
    flat = f_base.reshape(B, 4 * N)
    shortfall = wrench.mean(1) - np.einsum("bim,bm->bi", mixing, flat)
    return (flat + np.einsum("bmi,bi->bm", pinv, shortfall)).reshape(B, N, 4)


def residual_target(f_teacher: np.ndarray, f_base: np.ndarray, scale: np.ndarray,
                    gate: np.ndarray, f_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The residual action (..., 4) in [-1, 1] that moves the base's thrusts ``f_base`` to
    the teacher's ``f_teacher`` (both (..., 4) N) as far as the deployed residual can, and
    whether the row carries a label (...): the inverse of ``ResidualPolicy.combine``'s
    ``margin_clip(g s a)`` (module docstring).

    Args:
        scale: (...) N per rotor at ``|a| = 1`` (the residual scale, team-scaled if so).
        gate: (...) in [0, 1], the saturation gate's factor ``1 - gate * fallback`` (1: no
            gate); rows at 0 get action 0 and no label.
        f_max: N, the rotor limit.
    """
    gain = np.asarray(scale, float) * np.asarray(gate, float)
    labelled = gain > 0.0
    wanted = margin_clip(np.asarray(f_teacher, float) - f_base, f_base, f_max)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(labelled[..., None], wanted / gain[..., None], 0.0)
    return np.clip(a, -1.0, 1.0), labelled


def r_squared(y: np.ndarray, y_hat: np.ndarray) -> float:
    """The coefficient of determination ``1 - SS_res / SS_tot`` of predictions ``y_hat`` of
    targets ``y`` (n, k), pooled over the k outputs (each centred on its own mean)."""
    y, y_hat = np.asarray(y, float), np.asarray(y_hat, float)
    total = np.sum((y - y.mean(0)) ** 2)
    return float(1.0 - np.sum((y - y_hat) ** 2) / total) if total > 0 else float("nan")


@dataclass(frozen=True)
class FitResult:
    """What :func:`fit_actor` did: the mean squared errors (in action units squared) of the
    fitted actor on the training rows and on the held-apart rows, and their R^2."""

    train_mse: float
    held_mse: float
    train_r2: float
    held_r2: float


def fit_actor(module: object, x: np.ndarray, y: np.ndarray, epochs: int, batch: int,
              lr: float, seed: int, held_fraction: float = 0.1) -> FitResult:
    """Fit a torch module (inputs (n, D) -> actions (n, 4)) to targets ``y`` (n, 4) on inputs
    ``x`` (n, D) by mean squared error: Adam (step ``lr``) over shuffled minibatches of
    ``batch`` rows for ``epochs`` passes, on all rows but a held-apart ``held_fraction``
    (drawn with ``seed``), which measure the fit; only parameters with ``requires_grad`` move
    (the actor's frozen biases stay zero)."""
    import torch

    x, y = np.asarray(x, np.float32), np.asarray(y, np.float32)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(x))
    cut = int(round(held_fraction * len(x)))
    held, train = order[:cut], order[cut:]
    params = [p for p in module.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=lr)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y)
    gen = torch.Generator().manual_seed(int(seed))
    tr = torch.as_tensor(train)
    for _ in range(epochs):
        for idx in torch.split(tr[torch.randperm(len(tr), generator=gen)], batch):
            opt.zero_grad()
            loss = torch.mean((module(xt[idx]) - yt[idx]) ** 2)
            loss.backward()
            opt.step()

    def scored(rows: np.ndarray) -> tuple[float, float]:
        if len(rows) == 0:
            return float("nan"), float("nan")
        with torch.no_grad():
            pred = module(xt[torch.as_tensor(rows)]).numpy()
        return float(np.mean((pred - y[rows]) ** 2)), r_squared(y[rows], pred)

    (tm, tr2), (hm, hr2) = scored(train), scored(held)
    return FitResult(tm, hm, tr2, hr2)


def venv_sims(venv: object) -> list:
    """The simulators of a thrust-mode VecEnv (a ``CoTransportVecEnv`` or a
    ``MixtureVecEnv`` of them), in the order of its sub-envs."""
    return [v.task.sim for v in getattr(venv, "venvs", [venv])]


class AllocationTeacher:
    """The ``allocation`` teacher of the module docstring for the robots of the simulators
    ``sims`` (``TransportSim``, their rows in order: B x N robots each, copy-major) flown by
    ``policy`` (a ``ResidualPolicy`` on an integral or observer base, whose last commanded
    wrench, ``last_wrench``, it reads).  Reads each team's true attachments from its
    simulator's public record (``sim.data``) at every call, so copies reset in between are
    labelled with their new layout."""

    def __init__(self, sims: list, policy: object):
        self.sims = list(sims)
        self.policy = policy
        if not hasattr(policy.base, "wrench"):
            raise ValueError("the allocation teacher needs an integral or observer base (the "
                             "plain controller's wrench is inside its compiled kernel)")

    def targets(self, obs: np.ndarray, f_base: np.ndarray, fallback: np.ndarray,
                ) -> tuple[np.ndarray, np.ndarray]:
        """The residual targets (n, 4) and label flags (n,) of the step whose base thrusts
        ``f_base`` (n, 4) and fallbacks (n,) ``policy.base_and_features(obs)`` just computed
        (``obs`` (n, OBS_DIM), the simulators' robots in order)."""
        obs, f_base = np.reshape(obs, (-1, np.shape(obs)[-1])), np.reshape(f_base, (-1, 4))
        fallback = np.reshape(fallback, -1)
        wrench = np.reshape(np.nan_to_num(self.policy.base.last_wrench), (-1, 4))
        c, parts, lo = self.policy.controller, [], 0
        for sim in self.sims:
            B, N, data = sim.num_envs, sim.num_robots, sim.data
            A = joint_mixing(data.d, data.alpha, c.rotor_layout, c.moment_arm,
                             c.yaw_coefficient)
            rows = slice(lo, lo + B * N)
            parts.append(teacher_thrusts(A, np.linalg.pinv(A), f_base[rows].reshape(B, N, 4),
                                         wrench[rows].reshape(B, N, 4)).reshape(B * N, 4))
            lo += B * N
        scale = self.policy.residual(obs, np.ones((len(obs), 4)))[:, 0]
        return residual_target(np.concatenate(parts), f_base, scale,
                               self.policy.gate_factor(obs, fallback), c.f_max)


def label_rollout(venv: object, policy: object, teacher: AllocationTeacher, steps: int,
                  keep: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Fly ``policy`` (its actor the current student, None: the zero residual) for ``steps``
    control steps of the thrust-mode ``venv`` from a reset, exactly as the training env does
    (``policy.combine``), and return the student's inputs (m, D) float32 and the teacher's
    targets (m, 4) float32 of a random ``keep`` fraction of the labelled robot-steps."""
    from cotransport_env.control.policy import thrust_to_action

    xs, ys = [], []
    obs = venv.reset()
    policy.reset()
    for _ in range(steps):
        f_base, fallback, x = policy.base_and_features(obs)
        inputs = policy.history(x)
        target, labelled = teacher.targets(obs, f_base, fallback)
        a = np.zeros((len(obs), 4)) if policy.actor is None else policy.actions(inputs)
        pick = labelled & (rng.random(len(obs)) < keep)
        xs.append(inputs[pick].astype(np.float32))
        ys.append(target[pick].astype(np.float32))
        f = policy.combine(obs, f_base, fallback, a)
        obs, _, done, _ = venv.step(thrust_to_action(f, policy.controller.f_max))
        policy.reset(done)
    return np.concatenate(xs), np.concatenate(ys)


class TeacherFlight:
    """The teacher flown as a (privileged) policy of ``cotransport_env.rollout.run_episodes``:
    the base plus the residual of the teacher's targets, through ``policy.combine`` (what the
    student can at best reach).  Not a policy of the environment's setting: it reads the true
    layout (``bind``)."""

    def __init__(self, policy: object):
        self.policy, self.teacher = policy, AllocationTeacher([], policy)

    def bind(self, sim: object) -> None:
        self.teacher.sims = [sim]

    def reset(self, mask: np.ndarray | None = None) -> None:
        self.policy.reset(mask)

    def thrusts_and_fallback(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotor thrusts (K, N, 4) in N and the base's fallback flags (K, N)."""
        f_base, fallback, _ = self.policy.base_and_features(obs)
        target, _ = self.teacher.targets(obs, f_base, fallback)
        return self.policy.combine(obs, f_base, fallback, target.reshape(f_base.shape)), \
            fallback


def actor_module(policy: object) -> object:
    """The deterministic actor of an SB3 ``ActorCriticPolicy`` as one torch module (inputs
    (n, D) -> mean actions (n, 4), before clipping), sharing its parameters: what
    ``baselines.residual.policy_actor`` evaluates and the ``.npz`` holds."""
    import torch

    class Actor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.body, self.head = policy.mlp_extractor.policy_net, policy.action_net

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.head(self.body(policy.extract_features(x)))

    return Actor()


def teacher_vec_env(cfg: object, num_envs: int, seed: int, mixture: object | None) -> object:
    """The thrust-mode VecEnv the student is rolled out on: the run's mixture (or
    ``num_envs`` copies of ``cfg``) seeded ``seed``, as the training env's raw env."""
    from dataclasses import replace

    from cotransport_env.envs.sb3 import make_sb3_vec_env
    from train.runs.scenario_mix import make_mixture_vec_env

    def thrust(c: object) -> object:
        return replace(c, env=replace(c.env, action_mode="thrust"))

    if mixture is None:
        return make_sb3_vec_env(num_envs, thrust(cfg), seed=seed)
    return make_mixture_vec_env(replace(mixture, configs=tuple(thrust(c) for c in
                                                               mixture.configs)), seed)


def distil(model: object, policy: object, venv: object, iterations: int, steps: int,
           keep: float, epochs: int, batch: int, lr: float, seed: int,
           say: object = print) -> dict:
    """DAgger of ``model``'s actor (an SB3 PPO) onto the allocation teacher: ``iterations``
    rounds of ``steps`` control steps of the thrust-mode ``venv`` flown by ``policy`` (a
    ``ResidualPolicy`` of the run's options, its actor set to the current student each
    round: round 1 flies the start), labelled (:func:`label_rollout`, ``keep`` of the
    labelled robot-steps), aggregated, and the actor refitted on all rounds' labels
    (:func:`fit_actor`).  Returns the record of the run (``state.json``'s ``teacher``): the
    robot-steps flown and each round's labels and fit (``fresh_r2``: the student before the
    refit on the round's new episodes, which it was not fitted on)."""
    from dataclasses import asdict

    from baselines.residual import policy_actor

    teacher = AllocationTeacher(venv_sims(venv), policy)
    module, rng = actor_module(model.policy), np.random.default_rng(seed)
    xs, ys, rounds = [], [], []
    for k in range(iterations):
        policy.actor = policy_actor(model.policy)
        x, y = label_rollout(venv, policy, teacher, steps, keep, rng)
        fresh = r_squared(y, policy.actor(x)) if k else None
        xs.append(x)
        ys.append(y)
        fit = fit_actor(module, np.concatenate(xs), np.concatenate(ys), epochs, batch, lr,
                        seed + k)
        rounds.append({"labels": int(sum(len(v) for v in ys)), "fresh_r2": fresh}
                      | asdict(fit))
        say(f"teacher: round {k + 1}/{iterations}: {rounds[-1]['labels']} labels; R^2 of the "
            f"student on this round's fresh episodes before the refit "
            f"{'-' if fresh is None else f'{fresh:.3f}'}, after it "
            f"on all rounds' {fit.train_r2:.3f} (held-apart rows {fit.held_r2:.3f})")
    return {"robot_steps": int(iterations * steps * venv.num_envs), "rounds": rounds}
