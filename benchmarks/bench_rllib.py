"""Env steps per second of train/rllib_ppo.py's PPO with 0, 1 and 2 RLlib env runners.

    /path/to/rllib-venv/bin/python benchmarks/bench_rllib.py [--runners 0 1 2] [--iterations 3]

Each setting builds the algorithm of ``train/rllib_ppo.py`` (residual mode, paper_robust, 8
robots, 200-step episodes, 2000 env steps per iteration, 4 SGD epochs), trains one warm-up
iteration (Numba kernels load, workers start), then ``--iterations`` timed ones.  Reported per
setting: env steps per second of whole iterations (sampling and learning; one env step moves
all 8 robots, so agent steps are 8x).  Writes ``benchmarks/results/rllib.json``.
The machine's load average is recorded next to the numbers: on a shared machine they move
with it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import write_result
from train.rllib import options as rllib_options
from train.rllib import run as rllib_run


def measure(runners: int, iterations: int, batch: int) -> dict:
    """Throughput of ``iterations`` PPO iterations with ``runners`` env runners."""
    args = rllib_options.parse_args(["--max-cycles", "200", "--train-batch-size", str(batch),
                                 "--minibatch-size", "1000", "--num-epochs", "4",
                                 "--num-env-runners", str(runners)])
    algo = rllib_run.build_config(args).build_algo()
    try:
        before = rllib_run.iteration_row(algo.train(), 0, 0.0)[1]  # warm-up
        t0 = time.perf_counter()
        for _ in range(iterations):
            result = algo.train()
        wall = time.perf_counter() - t0
        done = rllib_run.iteration_row(result, 0, 0.0)[1] - before
    finally:
        algo.stop()
    return {"env_runners": runners, "iterations": iterations, "env_steps": done,
            "wall_s": round(wall, 2), "env_steps_per_s": round(done / wall, 1),
            "load_avg_1min": round(os.getloadavg()[0], 2)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--runners", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--batch", type=int, default=2000)
    a = p.parse_args()
    import ray

    ray.init(include_dashboard=False)
    rows = []
    for n in a.runners:
        rows.append(measure(n, a.iterations, a.batch))
        print(rows[-1], flush=True)
    path = write_result("rllib", {"ray": ray.__version__, "cpus_given_to_ray":
                                  ray.cluster_resources().get("CPU"), "results": rows})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
