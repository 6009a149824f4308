"""CPU time of one warm step, two checkouts interleaved with alternating order.

    python benchmarks/bench_step_cpu.py --before DIR [--after DIR] [--rounds 4]

Each round runs a fresh interpreter per checkout (the order flips every round, so that neither
tree always runs first on a machine whose load drifts) and measures, as CPU seconds per call
(min over 7 repeats; the cache must be warm): ``parallel_env()`` residual mode with a zero
residual (N = 8), and ``TransportTask.step`` at B = 1 and B = 1024 (residual mode, the
controller in the kernel; B = 1024 runs on all Numba threads, whose CPU time adds up).
Prints min and median per checkout and the after/before ratios, and writes
``benchmarks/results/step_cpu.json``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from common import alternate, two_trees

RESULTS = Path(__file__).resolve().parent / "results" / "step_cpu.json"
PROBE = r"""
import json, time
import numpy as np
import cotransport_env
from cotransport_env.config import load_config, with_overrides
from cotransport_env.envs.task import TransportTask


def cpu_us(fn, calls, repeats=7):
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(calls):
            fn()
        best = min(best, (time.process_time() - t0) / calls)
    return 1e6 * best


out = {}
env = cotransport_env.parallel_env("paper_8quad", action_mode="residual", max_steps=100000)
env.reset(seed=0)
zero = {a: np.zeros(4, np.float32) for a in env.agents}
out["parallel_env_residual_us"] = cpu_us(lambda: env.step(zero), 1500)
cfg = with_overrides(load_config("paper_8quad"), action_mode="residual", max_steps=100000)
for B, calls in ((1, 2000), (1024, 20)):
    task = TransportTask(cfg, B)
    task.reset([np.random.default_rng(k) for k in range(B)])
    a = np.zeros((B, task.num_robots, 4))
    out[f"task_B{B}_us"] = cpu_us(lambda: task.step(a), calls)
print(json.dumps(out))
"""


def measure(tree: Path) -> dict:
    """One fresh-interpreter measurement of ``tree``."""
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=tree, capture_output=True,
                         text=True, env=os.environ | {"PYTHONPATH": str(tree)})
    if out.returncode:
        raise RuntimeError(f"{tree}: {out.stderr[-1500:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> dict:
    trees, rounds = two_trees(__doc__.splitlines()[0], 4)
    load0 = os.getloadavg()[0]
    runs = alternate(trees, rounds, measure)
    keys = list(runs["before"][0])
    table = {k: {name: {"min": min(m[k] for m in ms), "median": statistics.median(m[k] for m in ms)}
                 for name, ms in runs.items()} for k in keys}
    print(f"{'CPU us per step':<26} {'before min':>11} {'median':>9} {'after min':>10} "
          f"{'median':>9} {'after/before (median)':>22}")
    for k, row in table.items():
        b, a = row["before"], row["after"]
        row["after_over_before_median"] = a["median"] / b["median"]
        print(f"{k:<26} {b['min']:11.1f} {b['median']:9.1f} {a['min']:10.1f} "
              f"{a['median']:9.1f} {row['after_over_before_median']:22.3f}")
    result = {"trees": {k: str(v) for k, v in trees.items()}, "rounds": rounds,
              "load_average": [load0, os.getloadavg()[0]], "table": table, "runs": runs}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {RESULTS}")
    return result


if __name__ == "__main__":
    main()
