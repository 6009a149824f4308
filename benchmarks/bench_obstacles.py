"""Cost of the "collision" termination in the fused step: K boxes against K = 0.

Run ``python benchmarks/bench_obstacles.py``; prints microseconds per batched task step
(residual mode, zero residual: the distributed controller runs in the kernel) for B = 1 and
B = 1024 environments with K = 0, 3 (the Fig. 10 walls) and 30 boxes, all placed 100 m away so
that no episode ends, and the termination-and-reward rows alone (``envs.outcome.outcome``,
the same compiled ``outcome_block``) over 100 000 environments, in ns per environment; writes
``benchmarks/results/obstacles.json``.  On a loaded machine single runs scatter by +-30 %,
hence the interleaved medians; the outcome rows isolate the box test (about 5 ns per box and
environment).  Measured here: ``math.hypot`` made the test 4x slower (15 ns per box alone,
about 0.3 us per box inside the fused step); the plain square root costs nothing measurable
there at K = 30.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np

from cotransport_env.config import load_config
from cotransport_env.envs.outcome import outcome
from cotransport_env.envs.task import TransportTask
from cotransport_env.files import write_json
from cotransport_env.physics.state import RigidState
from cotransport_env.planning.worlds import fig10_course

OUT = Path(__file__).resolve().parent / "results" / "obstacles.json"


def boxes(k: int) -> np.ndarray:
    walls = fig10_course()["obstacles"] + [100.0, 0.0, 0.0]
    return np.concatenate([walls + [3.0 * j, 0.0, 0.0] for j in range(-(-k // 3))]
                          + [np.zeros((0, 2, 3))])[:k]


def step_times(B: int, ks: tuple[int, ...], steps: int, rounds: int) -> list[float]:
    """Median time per step (us) with each K.  One task; its ``params.obstacles`` is swapped
    between blocks of ``steps`` steps, K after K, round by round, so that the machine's load
    (other processes) affects all alike."""
    cfg = load_config("paper_8quad", reference="hover", action_mode="residual",
                      **{"sim.max_steps": 100_000})
    task = TransportTask(cfg, B)
    task.reset([np.random.default_rng(s) for s in range(B)])
    zero = np.zeros((B, task.num_robots, 4))
    task.step(zero)
    params = [task.params._replace(obstacles=np.ascontiguousarray(boxes(k).reshape(-1, 2, 3)))
              for k in ks]
    times: list[list[float]] = [[] for _ in ks]
    for _ in range(rounds):
        for j, p in enumerate(params):
            task.params = p
            t0 = time.perf_counter()
            for _ in range(steps):
                res = task.step(zero)
            times[j].append((time.perf_counter() - t0) / steps * 1e6)
            assert not res.terminated.any()
    return [float(np.median(t)) for t in times]


def outcome_ns(k: int, B: int = 100_000, rounds: int = 5) -> float:
    """Best ns per environment of ``outcome`` with K boxes (horizontal discs at hover)."""
    cfg = load_config("paper_8quad", obstacles=boxes(k) if k else [])
    x = RigidState(np.array([0.0, 0.0, -2.0]), np.zeros(3), np.eye(3), np.zeros(3)).to_vector()
    x = np.tile(x, (B, 1))  # hover at 2 m altitude, level
    e, f = np.zeros((B, 3)), np.full((B, 8, 4), 0.6)
    outcome(cfg, x[:2], e[:2], e[:2], f[:2])
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        outcome(cfg, x, e, e, f)
        best = min(best, (time.perf_counter() - t0) / B * 1e9)
    return best


def main() -> None:
    rows, ks = [], (0, 3, 30)
    for k in ks:
        rows.append({"outcome_rows": 100_000, "K": k, "ns_per_env": outcome_ns(k)})
        print(f"outcome rows  K = {k:3d}  {rows[-1]['ns_per_env']:8.1f} ns/env")
    for B, steps, rounds in ((1, 200, 60), (1024, 2, 30)):
        for k, us in zip(ks, step_times(B, ks, steps, rounds), strict=True):
            rows.append({"B": B, "K": k, "us_per_step": us})
            print(f"B = {B:5d}  K = {k:3d}  {us:10.1f} us/step")
    OUT.parent.mkdir(exist_ok=True)
    write_json(OUT, {"rows": rows, "platform": platform.platform(),
                     "processor": platform.processor()})


if __name__ == "__main__":
    main()
