"""The allocation teacher's labels (``train.ppo.teacher``, ``--teacher allocation``): their cost
per control step against the base's own step, and how well a student on the robot's own
features (with and without ``--history 4 --history-stride 10``) fits them.

Run ``python benchmarks/bench_teacher.py [--episodes E]``; prints the figures and writes
``benchmarks/results/teacher.json``.  The cost: medians over interleaved calls on one thread,
on the default mixture's 239 robots (``ppo_observer_mix``).  The fit: the zero start flown on
the mixture for ``E`` episodes (1250 control steps each; 5 % of the labelled robot-steps kept),
labelled, and the default actor (one bias-free tanh layer of 64; 256 beside it) fitted by
``train.ppo.teacher.fit_actor`` (10 epochs); R^2 on held-apart rows of those episodes and on 2
fresh episodes of other seeds (other layouts), which is the figure that says what a student can
learn.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import median_time, write_result

STEPS_PER_EPISODE = 1250  # control steps: paper_robust's episodes are 1200


def main() -> None:
    import torch

    from baselines.residual import ResidualPolicy
    from cotransport_env.config import load_config
    from train.ppo import teacher as T
    from train.ppo.options import Args, switches
    from train.ppo.run import base_gains
    from train.runs.scenario_mix import load_mixture

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=8, help="episodes of labels fitted on")
    episodes = p.parse_args().episodes
    torch.set_num_threads(1)
    args, mixture = Args(), load_mixture("ppo_observer_mix")
    cfg = load_config("paper_robust", action_mode="residual")
    options = dict(base=base_gains("observer"), features=args.features) | switches(args)

    def flown(history: tuple[int, int], seed: int) -> tuple[object, object, object]:
        venv = T.teacher_vec_env(cfg, 1, 5_000_000 + 7919 * seed, mixture)
        pol = ResidualPolicy(None, cfg, **options, history=history[0],
                             history_stride=history[1])
        return venv, pol, T.AllocationTeacher(T.venv_sims(venv), pol)

    venv, pol, teacher = flown((1, 1), 0)
    obs = venv.reset()
    pol.reset()
    f_base, fallback, _ = pol.base_and_features(obs)
    rounds = [(median_time(lambda: teacher.targets(obs, f_base, fallback), 10),
               median_time(lambda: pol.base_and_features(obs), 10)) for _ in range(5)]
    label_s, base_s = (float(v) for v in np.median(rounds, 0))  # peers interleaved
    out = {"robots": int(venv.num_envs), "label_ms_per_step": 1e3 * label_s,
           "base_and_features_ms_per_step": 1e3 * base_s, "fits": []}
    print(f"labels: {1e3 * label_s:.2f} ms per control step of {venv.num_envs} robots; the "
          f"base and features: {1e3 * base_s:.2f} ms")

    class Student(torch.nn.Module):
        def __init__(self, inputs: int, hidden: int) -> None:
            super().__init__()
            self.l1 = torch.nn.Linear(inputs, hidden, bias=False)
            self.l2 = torch.nn.Linear(hidden, 4, bias=False)
            torch.nn.init.orthogonal_(self.l1.weight, np.sqrt(2))
            torch.nn.init.zeros_(self.l2.weight)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.l2(torch.tanh(self.l1(x)))

    for history in ((1, 1), (4, 10)):
        data = []
        for seed, steps, keep in ((0, STEPS_PER_EPISODE * episodes, 0.05),
                                  (1, 2 * STEPS_PER_EPISODE, 0.1)):
            venv, pol, teacher = flown(history, seed)
            t0 = time.process_time()
            data.append(T.label_rollout(venv, pol, teacher, steps, keep,
                                        np.random.default_rng(seed)))
            print(f"history {history}: {len(data[-1][0])} labels from {steps} control steps in "
                  f"{time.process_time() - t0:.1f} s CPU")
        (x, y), (x_fresh, y_fresh) = data
        for hidden in (64, 256):
            torch.manual_seed(0)
            student = Student(x.shape[1], hidden)
            fit = T.fit_actor(student, x, y, epochs=10, batch=4096, lr=1e-3, seed=0)
            with torch.no_grad():
                fresh = T.r_squared(y_fresh, student(torch.as_tensor(x_fresh)).numpy())
            row = {"history": list(history), "hidden": hidden, "labels": len(x),
                   "held_apart_r2": fit.held_r2, "fresh_episodes_r2": fresh,
                   "label_mean_abs": float(np.abs(y).mean()),
                   "label_at_bound": float(np.mean(np.abs(y) > 0.999))}
            out["fits"].append(row)
            print(f"history {history}, {hidden} units: R^2 {fit.held_r2:.3f} on held-apart "
                  f"rows, {fresh:.3f} on fresh episodes")
    print(f"wrote {write_result('teacher', out)}")


if __name__ == "__main__":
    main()
