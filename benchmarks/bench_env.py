"""Environment throughput: the PettingZoo API and the SB3 VecEnv view, against a dict floor.

Run ``python benchmarks/bench_env.py``; prints a table and writes
``benchmarks/results/env.json`` with platform information.  Measured:

- parallel API, N = 8, residual mode with a zero residual (the distributed controller runs
  inside the env on every robot's float32 observation), env steps/s;
- parallel API, N = 8, thrust mode with ``DistributedWrenchController.act`` outside the env;
- a trivial ParallelEnv that only moves dicts for 8 agents (the dict-API floor), and the ratio;
- the SB3 VecEnv view (residual mode, zero residual), agent-steps/s for M copies x 8 robots;
- building ``parallel_env(num_quadrotors=N)`` for N = 8 ... 4096 (the validation limit), s,
  median of 3, and the fitted exponent of the time in N over 512 ... 4096 (1 is linear; the
  former pairwise centro-symmetry check made it 2: 12 s at N = 2000).
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numba
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

import cotransport_env
from baselines import DistributedWrenchController
from cotransport_env.files import write_json

OUT = Path(__file__).resolve().parent / "results" / "env.json"


class DictFloor(ParallelEnv):
    """Moves dicts for 8 agents and nothing else: the cost of the PettingZoo API itself."""

    metadata = {"name": "dict_floor"}

    def __init__(self, n: int = 8):
        self.possible_agents = [f"quad_{i}" for i in range(n)]
        self.render_mode = None
        self._obs = np.zeros((n, 44), np.float32)
        self.observation_spaces = {a: spaces.Box(-np.inf, np.inf, (44,))
                                   for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(-1, 1, (4,)) for a in self.possible_agents}

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        return {a: self._obs[i] for i, a in enumerate(self.agents)}, {a: {} for a in self.agents}

    def step(self, actions):
        acts = np.stack([np.asarray(actions[a]) for a in self.agents])
        obs = {a: self._obs[i] for i, a in enumerate(self.agents)}
        r = float(acts.sum() * 0.0)
        return (obs, {a: r for a in self.agents}, {a: False for a in self.agents},
                {a: False for a in self.agents}, {a: {} for a in self.agents})


def time_parallel(env, policy, steps: int) -> float:
    obs, _ = env.reset(seed=0)
    for _ in range(20):  # warm-up (Numba compilation, caches)
        obs, *_ = env.step(policy(obs))
        if not env.agents:
            obs, _ = env.reset()
    start = time.perf_counter()
    for _ in range(steps):
        obs, *_ = env.step(policy(obs))
        if not env.agents:
            obs, _ = env.reset()
    return steps / (time.perf_counter() - start)


def time_vec(m: int, steps: int) -> float:
    venv = cotransport_env.make_sb3_vec_env(num_envs=m, action_mode="residual", seed=0)
    venv.reset()
    zero = np.zeros((venv.num_envs, 4), np.float32)
    for _ in range(10):
        venv.step(zero)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(zero)
    return steps * venv.num_envs / (time.perf_counter() - start)


BUILD_NS = (8, 64, 512, 1024, 2048, 4096)


def build_seconds(n: int, repeats: int = 3) -> float:
    """Median wall time, s, of ``parallel_env(num_quadrotors=n)`` (config, layout checks,
    simulator and the per-agent spaces; no reset, so no kernel compilation)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        cotransport_env.parallel_env(num_quadrotors=n)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    zero = {f"quad_{i}": np.zeros(4, np.float32) for i in range(8)}
    residual = cotransport_env.parallel_env(action_mode="residual")
    thrust = cotransport_env.parallel_env()
    ctrl = DistributedWrenchController.from_env(thrust)

    def act(obs):
        a = ctrl.act(np.stack(list(obs.values())))
        return dict(zip(obs, a, strict=True))

    res = {
        "parallel_residual_zero_steps_per_s": time_parallel(residual, lambda o: zero, 3000),
        "parallel_thrust_controller_outside_steps_per_s": time_parallel(thrust, act, 3000),
        "dict_floor_steps_per_s": time_parallel(DictFloor(), lambda o: zero, 20000),
    }
    res["floor_over_env_ratio"] = res["dict_floor_steps_per_s"] / res[
        "parallel_residual_zero_steps_per_s"]
    for m in (1, 16, 64):
        res[f"sb3_vec_M{m}_agent_steps_per_s"] = time_vec(m, 1000 if m < 64 else 300)
    build = {n: build_seconds(n) for n in BUILD_NS}
    res |= {f"parallel_env_build_N{n}_s": t for n, t in build.items()}
    big = [n for n in BUILD_NS if n >= 512]
    res["parallel_env_build_exponent_in_N"] = float(np.polyfit(
        np.log(big), np.log([build[n] for n in big]), 1)[0])
    result = {
        "results": res,
        "config": "paper_8quad, N = 8 (the build rows: N as named)",
        "numba_threads": numba.get_num_threads(),
        "platform": {"python": platform.python_version(), "machine": platform.machine(),
                     "processor": platform.processor(), "system": platform.platform(),
                     "cpus": os.cpu_count(), "numpy": np.__version__},
    }
    for k, v in res.items():
        print(f"{k:48s} {v:12.3f}" if k.startswith("parallel_env_build") else
              f"{k:48s} {v:12.1f}")
    OUT.parent.mkdir(exist_ok=True)
    write_json(OUT, result, indent=2)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
