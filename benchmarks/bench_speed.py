"""Throughput against the targets of the speed issue, all measured in one run.

Run ``python benchmarks/bench_speed.py`` (about 3 minutes; ``--quick`` for a shorter pass);
prints every number and writes ``benchmarks/results/speed.json`` with machine information.

1. ``parallel_env()``, N = 8, residual mode with a zero residual (the distributed controller
   inside the env), env-steps/s, next to a dict-only ParallelEnv of 8 agents (the floor of the
   dict API) measured in the same run.
2. The SB3 VecEnv view, B = 1024 copies of N = 8 robots, controller in the loop: agent-steps/s.
   VMAS ``transport`` (8 agents) in the same run when ``vmas`` is installed.
3. Analytic allocation: robot problems per second at large batch, against OSQP called directly
   (warm-started, one robot's problem (24) per solve).
4. Scaling of one batched step in N (8 ... 256) and in B (1 ... 4096), with fitted exponents.
5. PPO (SB3) end-to-end env-steps/s with the batched view against ``SubprocVecEnv`` over the
   centralised single-agent env (``cotransport_env/CoTransport-v0``).

Every throughput is total time over many steps divided by the steps, median of repeats.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_result

import cotransport_env
from cotransport_env.config import load_config
from cotransport_env.control.allocation import allocate
from cotransport_env.envs.task import TransportTask

R, C, F_MAX = 0.1414, 0.02, 0.9


def rate(fn, steps: int, repeats: int = 3) -> float:
    """Median over repeats of steps / (time of ``steps`` calls of fn)."""
    fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        out.append(steps / (time.perf_counter() - t0))
    return float(np.median(out))


class DictFloor:
    """The plumbing of a ParallelEnv step for 8 agents and nothing else."""

    def __init__(self, n: int = 8):
        self.agents = [f"quad_{i}" for i in range(n)]
        self.obs = np.zeros((n, 44), np.float32)

    def step(self, actions: dict) -> tuple:
        a = np.stack([np.asarray(actions[k], np.float32) for k in self.agents])
        self.obs[:, :4] = a
        obs = {k: self.obs[i] for i, k in enumerate(self.agents)}
        return (obs, {k: 0.0 for k in self.agents}, {k: False for k in self.agents},
                {k: False for k in self.agents}, {k: {} for k in self.agents})


def parallel_api(steps: int) -> dict:
    env = cotransport_env.parallel_env("paper_8quad", action_mode="residual",
                                       max_steps=20_000)
    env.reset(seed=0)
    zero = {a: np.zeros(4, np.float32) for a in env.agents}
    floor = DictFloor()
    env_rate = rate(lambda: env.step(zero), steps)
    floor_rate = rate(lambda: floor.step(zero), steps * 10)
    return {"env_steps_per_s": env_rate, "dict_floor_steps_per_s": floor_rate,
            "floor_over_env": floor_rate / env_rate, "target_env_steps_per_s": 5000}


def vec_view(num_envs: int, steps: int) -> dict:
    venv = cotransport_env.make_sb3_vec_env(num_envs=num_envs, config="paper_8quad",
                                            action_mode="residual", max_steps=20_000)
    venv.seed(0)
    venv.reset()
    zero = np.zeros((venv.num_envs, 4), np.float32)
    r = rate(lambda: venv.step(zero), steps)
    return {"copies": num_envs, "agents": venv.num_envs, "vec_steps_per_s": r,
            "agent_steps_per_s": r * venv.num_envs, "target_agent_steps_per_s": 1_000_000}


def vmas_transport(num_envs: int, steps: int) -> dict | None:
    try:
        import torch
        import vmas
    except ImportError:
        return None
    env = vmas.make_env("transport", num_envs=num_envs, device="cpu", n_agents=8,
                        continuous_actions=True, seed=0)
    env.reset()
    acts = [torch.zeros(num_envs, 2) for _ in range(8)]
    r = rate(lambda: env.step(acts), steps)
    return {"copies": num_envs, "agent_steps_per_s": r * num_envs * 8}


def allocation(n: int) -> dict:
    import osqp
    import scipy.sparse as sp

    from cotransport_env.physics.geometry import control_mixing

    # Shares like the controller's in flight (8 robots, 2 kg, attachments 0.5 m +- 5 cm):
    # thrust around hover, torque shares of a few hundredths of a N m.
    rng = np.random.default_rng(0)
    w = np.stack([rng.uniform(2.0, 2.9, n), rng.normal(0, 0.02, n), rng.normal(0, 0.02, n),
                  rng.normal(0, 0.002, n)], -1)
    d, a = rng.uniform(0.45, 0.55, n), rng.uniform(-np.pi, np.pi, n)
    allocate(w, d, a, R, C, F_MAX)  # warm-up: compile, and touch the output pages once
    times, cpu = [], []
    for _ in range(5):
        t0, c0 = time.perf_counter(), time.process_time()
        res = allocate(w, d, a, R, C, F_MAX)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    analytic = n / float(np.median(times))
    # OSQP directly, warm-started: min (w3 - tau')^2 s.t. rows 1, 2, 4 of W_c f fixed, box.
    m = 300
    W = control_mixing(d[:m], a[:m], "x", R, C)
    wc = np.einsum("kij,kj->ki", W, res.thrusts[:m])
    P = sp.csc_matrix(np.outer(W[0, 2], W[0, 2]) + 1e-9 * np.eye(4))
    A = sp.csc_matrix(np.vstack([W[0][[0, 1, 3]], np.eye(4)]))
    solver = osqp.OSQP()
    solver.setup(P, np.zeros(4), A, np.zeros(7), np.ones(7), verbose=False, warm_starting=True,
                 eps_abs=1e-8, eps_rel=1e-8, polishing=False)
    t0 = time.perf_counter()
    for k in range(m):
        Ak = np.vstack([W[k][[0, 1, 3]], np.eye(4)])
        lo = np.concatenate([wc[k][[0, 1, 3]], np.zeros(4)])
        hi = np.concatenate([wc[k][[0, 1, 3]], np.full(4, F_MAX)])
        Pk = np.outer(W[k, 2], W[k, 2]) + 1e-9 * np.eye(4)
        solver.update(Px=sp.triu(sp.csc_matrix(Pk)).data, q=-2 * W[k, 2] * wc[k, 2],
                      Ax=sp.csc_matrix(Ak).data, l=lo, u=hi)
        solver.solve()
    osqp_rate = m / (time.perf_counter() - t0)
    return {"batch": n, "analytic_problems_per_s": analytic,
            "analytic_problems_per_cpu_s": n / min(cpu),  # what other jobs cannot take away
            "feasible_fraction":
            float(res.feasible.mean()), "osqp_warm_problems_per_s": osqp_rate,
            "ratio": analytic / osqp_rate, "targets": {"problems_per_s": 1e7, "ratio": 1000}}


def step_time(num_envs: int, num_quadrotors: int, steps: int) -> float:
    cfg = load_config(num_quadrotors=num_quadrotors, action_mode="residual", max_steps=20_000,
                      f_max=max(0.9, 25.0 / (4 * num_quadrotors)))
    task = TransportTask(cfg, num_envs)
    task.reset([np.random.default_rng(k) for k in range(num_envs)])
    zero = np.zeros((num_envs, num_quadrotors, 4))
    return 1.0 / rate(lambda: task.step(zero), steps)


def scaling(quick: bool) -> dict:
    Ns = (8, 16, 32, 64, 128, 256)
    Bs = (1, 4, 16, 64, 256, 1024) if quick else (1, 4, 16, 64, 256, 1024, 4096)
    tn = [step_time(64, n, 20) for n in Ns]
    tb = [step_time(b, 8, max(5, 4096 // b)) for b in Bs]

    def exponent(x, t):  # slope of log t against log x over the upper half (overhead-free)
        k = len(x) // 2
        return float(np.polyfit(np.log(x[k:]), np.log(t[k:]), 1)[0])

    return {"N": list(Ns), "step_s_vs_N_at_B64": tn, "exponent_N": exponent(Ns, tn),
            "B": list(Bs), "step_s_vs_B_at_N8": tb, "exponent_B": exponent(Bs, tb)}


def ppo_throughput(timesteps: int) -> dict:
    """PPO learning throughput with the same rollout size (4096 transitions per update), batch
    (512) and epochs (2) on both sides.  A transition of the batched view is one robot's step
    (8 copies x 8 robots); one of SubprocVecEnv (8 workers) is a whole team's step of the
    centralised env.  Transitions/s is the like-for-like number (PPO's work is per transition);
    payload steps/s is reported too."""
    import gymnasium
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import SubprocVecEnv

    out = {}
    venv = cotransport_env.make_sb3_vec_env(num_envs=8, config="paper_8quad",
                                            action_mode="residual")
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=512, n_epochs=2, seed=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(timesteps)
    wall = time.perf_counter() - t0
    out["batched"] = {"transitions_per_s": timesteps / wall,
                      "payload_steps_per_s": timesteps / 8 / wall}

    def make() -> gymnasium.Env:
        import cotransport_env as ce  # noqa: F401 (registers the id in the worker)

        return gymnasium.make("cotransport_env/CoTransport-v0", config="paper_8quad",
                              action_mode="residual")

    sub = SubprocVecEnv([make] * 8)
    model = PPO("MlpPolicy", sub, n_steps=512, batch_size=512, n_epochs=2, seed=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(timesteps)
    wall = time.perf_counter() - t0
    sub.close()
    out["subproc"] = {"transitions_per_s": timesteps / wall,
                      "payload_steps_per_s": timesteps / wall}
    ratio = out["batched"]["transitions_per_s"] / out["subproc"]["transitions_per_s"]
    out["transitions_ratio"] = ratio
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer steps and sizes")
    quick = p.parse_args().quick
    res = {"parallel_api": parallel_api(500 if quick else 3000)}
    print(f"parallel_env N=8 residual: {res['parallel_api']['env_steps_per_s']:,.0f} "
          f"env-steps/s; dict floor {res['parallel_api']['dict_floor_steps_per_s']:,.0f}; "
          f"floor/env {res['parallel_api']['floor_over_env']:.2f}")
    res["vec_view"] = vec_view(1024, 20 if quick else 100)
    print(f"SB3 VecEnv B=1024 N=8: {res['vec_view']['agent_steps_per_s']:,.0f} agent-steps/s")
    res["vmas_transport"] = vmas_transport(1024, 10 if quick else 50)
    if res["vmas_transport"]:
        print(f"VMAS transport 1024 x 8: {res['vmas_transport']['agent_steps_per_s']:,.0f} "
              "agent-steps/s")
    res["allocation"] = allocation(10**6)
    a = res["allocation"]
    print(f"allocation: {a['analytic_problems_per_s']:,.0f} problems/s "
          f"({a['analytic_problems_per_cpu_s']:,.0f} per CPU-second); OSQP warm "
          f"{a['osqp_warm_problems_per_s']:,.0f}/s; ratio {a['ratio']:,.0f}")
    res["scaling"] = scaling(quick)
    s = res["scaling"]
    for n, t in zip(s["N"], s["step_s_vs_N_at_B64"], strict=True):
        print(f"  B=64 N={n:4d}: {1e3 * t:8.3f} ms/step")
    for b, t in zip(s["B"], s["step_s_vs_B_at_N8"], strict=True):
        print(f"  N=8 B={b:5d}: {1e3 * t:8.3f} ms/step")
    print(f"scaling exponents: N {s['exponent_N']:.2f}, B {s['exponent_B']:.2f}")
    res["ppo"] = ppo_throughput(16384 if quick else 65536)
    b, sp = res["ppo"]["batched"], res["ppo"]["subproc"]
    print(f"PPO transitions/s: batched {b['transitions_per_s']:,.0f}, SubprocVecEnv "
          f"{sp['transitions_per_s']:,.0f} (x{res['ppo']['transitions_ratio']:.1f}); payload "
          f"steps/s {b['payload_steps_per_s']:,.0f} vs {sp['payload_steps_per_s']:,.0f}")
    print(f"wrote {write_result('speed', res)}")


if __name__ == "__main__":
    main()
