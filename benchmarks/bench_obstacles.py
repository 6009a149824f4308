"""Cost of the "collision" termination in the fused step: K boxes against K = 0.

Run ``python benchmarks/bench_obstacles.py``; prints microseconds per batched task step
(residual mode, zero residual: the distributed controller runs in the kernel) for B = 1 and
B = 1024 environments with K = 0, 3 (the Fig. 10 walls) and 30 boxes, all placed 100 m away so
that no episode ends, and writes ``benchmarks/results/obstacles.json``.
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np

from cotransport_env.config import load_config
from cotransport_env.envs.task import TransportTask
from cotransport_env.planning import fig10_course

OUT = Path(__file__).resolve().parent / "results" / "obstacles.json"


def boxes(k: int) -> np.ndarray:
    walls = fig10_course()["obstacles"] + [100.0, 0.0, 0.0]
    return np.concatenate([walls + [3.0 * j, 0.0, 0.0] for j in range(-(-k // 3))])[:k]


def step_time(B: int, k: int, steps: int, repeats: int = 5) -> float:
    cfg = load_config("paper_8quad", reference="hover", action_mode="residual",
                      obstacles=boxes(k) if k else [], **{"sim.max_steps": 100_000})
    task = TransportTask(cfg, B)
    task.reset([np.random.default_rng(s) for s in range(B)])
    zero = np.zeros((B, task.num_robots, 4))
    for _ in range(20):
        task.step(zero)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            res = task.step(zero)
        best = min(best, (time.perf_counter() - t0) / steps)
        assert not res.terminated.any()
    return best * 1e6


def main() -> None:
    rows = []
    for B, steps in ((1, 2000), (1024, 20)):
        for k in (0, 3, 30):
            rows.append({"B": B, "K": k, "us_per_step": step_time(B, k, steps)})
            print(f"B = {B:5d}  K = {k:3d}  {rows[-1]['us_per_step']:10.1f} us/step")
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps({"rows": rows, "platform": platform.platform(),
                               "processor": platform.processor()}, indent=1))


if __name__ == "__main__":
    main()
