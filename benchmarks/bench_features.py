"""How much of the allocation teacher's labels (``train.ppo.teacher``) a student can explain from
each candidate set of the robot's own features, fitted offline.

The question (issue 29 items 3-4): the ``equilibrium`` features (``baselines.features``) are
the robot's errors and their products with its own attachment, all zero where the errors are;
the teacher's label is, for a fixed layout, close to linear in the team's commanded wrench and
in the team's shortfall, which the robot's own command and its own observer estimate measure.
So candidates add, in the same ``[x, x p_x, x p_y]`` form, quantities the robot computes from
its own stream (its base's state, never a peer's):

| candidate    | added to the 54 equilibrium features (each times ``[1, p_x, p_y]``)        |
|--------------|----------------------------------------------------------------------------|
| equilibrium  | nothing                                                                    |
| +wrench      | own commanded team wrench ``(f_z - m g, tau)`` (body; / 1 N, / 0.5 N m)     |
| +d_hat       | own observer estimate ``(R^T d_F, d_tau)`` (body; / 1 N, / 0.5 N m)         |
| +wrench+d_hat| both                                                                        |
| +integral    | both and the integral terms ``(R^T k_ip I_p, k_iR I_R)`` (/ 1 N, / 0.5 N m) |
| +thrust      | own base rotor thrusts ``f_b - m g / (4 N)`` (this step's; / 0.1 N)          |
| +all         | ``+integral`` and ``+thrust``                                              |
| +one         | ``+all`` and a constant 1 (so ``[1, p_x, p_y]`` itself: a bias that    |
|              | does not vanish with the errors, for comparison only)                      |

Data: the zero start (the observer base, DAgger's round 1) flown on the default training
mixture (``ppo_observer_mix``) for ``E`` episodes (1250 control steps, 5 % of the labelled
robot-steps kept) to fit on; fresh episodes of other seeds (other layouts) to score on: two of
the mixture and one of 16 copies of each of four held-out cells (the held-out suite's
paper_robust, ring_jitter, ring_spread, random_layout, 20 % of the robot-steps kept).  Fits: a
bias-free linear map by least squares (a ridge of 1e-6 relative), and the default actor (one
bias-free tanh layer of 64) by ``train.ppo.teacher.fit_actor`` with the run's defaults (10
epochs, batches of 4096, step 1e-3).  The score: R^2 (``train.ppo.teacher.r_squared``) of the
unclipped prediction, as the DAgger log prints it.

Run ``python benchmarks/bench_features.py [--episodes E]``; prints the table and writes
``benchmarks/results/features.json``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import write_result

STEPS_PER_EPISODE = 1250
CELLS = {"paper_robust": {},
         "ring_jitter": {"attachments.angle_jitter": 0.3},
         "ring_spread": {"attachments.radius_spread": [0.3, 0.8]},
         "random_layout": {"attachments.layout": "random",
                           "attachments.radius_spread": [0.3, 0.8]}}
"""The four held-out cells scored (the held-out suite's overrides of paper_robust:
``cotransport_env/data/models/residual_teacher_heldout/heldout.yaml``)."""
CANDIDATES = ("equilibrium", "+wrench", "+d_hat", "+wrench+d_hat", "+integral", "+thrust",
              "+all", "+one")
GROUPS = {"wrench": slice(0, 4), "d_hat": slice(4, 10), "integral": slice(10, 16),
          "thrust": slice(16, 20)}
"""The candidates' parts as columns of ``baselines.features.wrench_parts`` (its table's order
and scales)."""


def record_rollout(venv: object, policy: object, teacher: object, steps: int, keep: float,
                   rng: np.random.Generator) -> dict:
    """``train.ppo.teacher.label_rollout`` of the zero residual, keeping beside the features
    and labels what the candidates need: the observation, the base's commanded wrench, its
    observer estimate and its integral terms (all the robot's own) of each kept robot-step."""
    from cotransport_env.control.policy import thrust_to_action

    base, out = policy.base, {k: [] for k in ("x", "y", "obs", "wrench", "d_hat", "integral",
                                                "f_base")}
    obs = venv.reset()
    policy.reset()
    for _ in range(steps):
        f_base, fallback, x = policy.base_and_features(obs)
        target, labelled = teacher.targets(obs, f_base, fallback)
        pick = labelled & (rng.random(len(obs)) < keep)
        I_p, I_R = base.integrals
        integral = np.concatenate([base.position_gains(obs) * I_p, base.integral.kiR * I_R], -1)
        for name, v in (("x", x), ("y", target), ("obs", obs), ("wrench", base.last_wrench),
                        ("d_hat", base.estimates), ("integral", integral),
                        ("f_base", f_base)):
            out[name].append(np.asarray(v, float)[pick])
        f = policy.combine(obs, f_base, fallback, np.zeros((len(obs), 4)))
        obs, _, done, _ = venv.step(thrust_to_action(f, policy.controller.f_max))
        policy.reset(done)
    return {k: np.concatenate(v) for k, v in out.items()}


def candidate(name: str, d: dict, g: float) -> np.ndarray:
    """The inputs (n, D) float32 of candidate ``name`` (module table) on recorded rows ``d``
    (``g``: gravity, m/s^2)."""
    from baselines.features import attachment_products, wrench_parts
    from cotransport_env.control.observation import split_observation

    y = wrench_parts(d["obs"], d["wrench"], d["d_hat"], d["integral"], d["f_base"], g)
    wrench, d_hat, integral, thrust = (y[:, GROUPS[k]] for k in GROUPS)
    parts = {"equilibrium": [], "+wrench": [wrench], "+d_hat": [d_hat],
             "+wrench+d_hat": [wrench, d_hat], "+integral": [wrench, d_hat, integral],
             "+thrust": [thrust], "+all": [wrench, d_hat, integral, thrust],
             "+one": [wrench, d_hat, integral, thrust, np.ones((len(wrench), 1))]}[name]
    if not parts:
        return d["x"].astype(np.float32)
    extra = np.concatenate(parts, -1)
    attachment = split_observation(d["obs"])["attachment"]
    return np.concatenate([d["x"], attachment_products(extra, attachment)], -1).astype(np.float32)


def main() -> None:
    import torch

    from baselines.residual import ResidualPolicy
    from cotransport_env.config import load_config
    from cotransport_env.config.schema import PayloadConfig
    from train.ppo import teacher as T
    from train.ppo.options import Args, switches
    from train.ppo.run import base_gains
    from train.runs.scenario_mix import load_mixture

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=6, help="mixture episodes fitted on")
    episodes = p.parse_args().episodes
    torch.set_num_threads(1)
    args, mixture = Args(), load_mixture("ppo_observer_mix")
    options = dict(base=base_gains("observer"), features=args.features,
                   residual_scale=args.residual_scale) | switches(args)

    def flown(cfg: object, copies: int, seed: int, mix: object | None, steps: int,
              keep: float) -> dict:
        venv = T.teacher_vec_env(cfg, copies, 5_000_000 + 7919 * seed, mix)
        pol = ResidualPolicy(None, cfg, **options)
        t0 = time.process_time()
        d = record_rollout(venv, pol, T.AllocationTeacher(T.venv_sims(venv), pol), steps, keep,
                           np.random.default_rng(seed))
        print(f"seed {seed}: {len(d['y'])} labels from {steps} steps of {venv.num_envs} robots "
              f"in {time.process_time() - t0:.0f} s CPU", flush=True)
        return d

    cfg = load_config("paper_robust", action_mode="residual")
    train = flown(cfg, 1, 0, mixture, STEPS_PER_EPISODE * episodes, 0.05)
    fresh = {"mixture": flown(cfg, 1, 1, mixture, 2 * STEPS_PER_EPISODE, 0.1)}
    for k, (cell, overrides) in enumerate(CELLS.items()):
        fresh[cell] = flown(load_config("paper_robust", action_mode="residual", **overrides),
                            16, 2 + k, None, 1200, 0.2)
    for name, v in (("wrench", train["wrench"]), ("d_hat", train["d_hat"]),
                    ("integral", train["integral"]), ("f_base", train["f_base"])):
        print(f"std of {name} on the mixture: {np.round(v.std(0), 3)}")
    label_std = {where: float(np.sqrt(np.mean(d["y"].var(0)))) for where, d in
                 [("mixture_fit", train)] + list(fresh.items())}
    print("rms label spread (action units) " + ", ".join(f"{k} {v:.3f}" for k, v in
                                                         label_std.items()))

    class Student(torch.nn.Module):
        def __init__(self, inputs: int, hidden: int = 64) -> None:
            super().__init__()
            self.l1 = torch.nn.Linear(inputs, hidden, bias=False)
            self.l2 = torch.nn.Linear(hidden, 4, bias=False)
            torch.nn.init.orthogonal_(self.l1.weight, np.sqrt(2))
            torch.nn.init.zeros_(self.l2.weight)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.l2(torch.tanh(self.l1(x)))

    rows, y, g = [], train["y"], PayloadConfig.gravity
    for name in CANDIDATES:
        x = candidate(name, train, g)
        gram = x.T.astype(float) @ x
        W = np.linalg.solve(gram + 1e-6 * np.trace(gram) / len(gram) * np.eye(len(gram)),
                            x.T.astype(float) @ y)
        torch.manual_seed(0)
        student = Student(x.shape[1])
        fit = T.fit_actor(student, x, y, epochs=10, batch=4096, lr=1e-3, seed=0)
        row = {"candidate": name, "inputs": int(x.shape[1]), "labels": int(len(x)),
               "mlp_held_apart_r2": fit.held_r2, "linear_train_r2": T.r_squared(y, x @ W)}
        for where, d in fresh.items():
            xf = candidate(name, d, g)
            with torch.no_grad():
                mlp = student(torch.as_tensor(xf)).numpy()
            row[f"{where}_linear_r2"] = T.r_squared(d["y"], xf @ W)
            row[f"{where}_mlp_r2"] = T.r_squared(d["y"], mlp)
        rows.append(row)
        print(f"{name:14s} ({x.shape[1]:3d} inputs): " + ", ".join(
            f"{w} {row[f'{w}_linear_r2']:.3f} / {row[f'{w}_mlp_r2']:.3f}" for w in fresh)
            + "  (R^2 on fresh episodes, linear / MLP)", flush=True)
    out = {"episodes": episodes, "label_std": label_std, "fits": rows}
    print(f"wrote {write_result('features', out)}")


if __name__ == "__main__":
    main()
