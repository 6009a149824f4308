"""Before/after speed of two source trees of this project, interleaved in one run.

Run ``python benchmarks/bench_trees.py --before DIR [--after DIR] [--rounds 3]``, where each DIR
is a checkout (``git worktree add /tmp/before <commit>``).  Every round measures, for each tree
in turn and each in a fresh interpreter, the three speed targets of ``bench_speed.py`` with that
tree's own ``bench_speed`` functions: ``parallel_env`` N = 8 against the dict-only floor (the
same process), the SB3 VecEnv at 1024 x 8, and the analytic allocation at 10^6 problems; and,
as CPU time (min over repeats, robust to other jobs on the machine), the ``parallel_env`` step
and the allocation.
Alternating the trees, in an order that flips every round, spreads the machine's load over
both; medians over rounds and the after/before ratios are printed and written to
``benchmarks/results/trees.json``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import alternate, two_trees, write_result

PROBE = """
import json, sys, time
sys.path[:0] = [{tree!r}, {tree!r} + "/benchmarks"]
import numpy as np
import bench_speed as b
import cotransport_env
from cotransport_env.control.allocation import allocate


def cpu_per_call(fn, calls, repeats=7):  # min over repeats of CPU seconds per call
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(calls):
            fn()
        best = min(best, (time.process_time() - t0) / calls)
    return best


p = b.parallel_api(2000)
v = b.vec_view(1024, 30)
a = b.allocation(10**6)
env = cotransport_env.parallel_env("paper_8quad", action_mode="residual", max_steps=20_000)
env.reset(seed=0)
zero = {{k: np.zeros(4, np.float32) for k in env.agents}}
rng = np.random.default_rng(0)
n = 10**6
w = np.stack([rng.uniform(2.0, 2.9, n), rng.normal(0, 0.02, n), rng.normal(0, 0.02, n),
              rng.normal(0, 0.002, n)], -1)
d, al = rng.uniform(0.45, 0.55, n), rng.uniform(-np.pi, np.pi, n)
print(json.dumps({{"parallel_env_steps_per_s": p["env_steps_per_s"],
                  "dict_floor_over_env": p["floor_over_env"],
                  "vec_1024x8_agent_steps_per_s": v["agent_steps_per_s"],
                  "allocation_problems_per_s": a["analytic_problems_per_s"],
                  "parallel_env_cpu_us_per_step": 1e6 * cpu_per_call(lambda: env.step(zero), 2000),
                  "allocation_problems_per_cpu_s": n / cpu_per_call(
                      lambda: allocate(w, d, al, b.R, b.C, b.F_MAX), 1, 5)}}))
"""


def measure(tree: Path) -> dict:
    """One fresh-interpreter measurement of ``tree`` (its working directory is the tree)."""
    out = subprocess.run([sys.executable, "-c", PROBE.format(tree=str(tree))], cwd=tree,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    trees, rounds = two_trees(__doc__.splitlines()[0], 3)
    for tree in trees.values():  # compile (and cache) both trees' kernels before timing
        measure(tree)
    runs = alternate(trees, rounds, measure)
    med = {name: {k: float(np.median([m[k] for m in ms])) for k in ms[0]}
           for name, ms in runs.items()}
    ratio = {k: med["after"][k] / med["before"][k] for k in med["after"]}
    print(f"{'median':<32} {'before':>14} {'after':>14} {'after/before':>13}")
    for k in med["after"]:
        print(f"{k:<32} {med['before'][k]:14,.2f} {med['after'][k]:14,.2f} {ratio[k]:13.2f}")
    write_result("trees", {"trees": {k: str(v) for k, v in trees.items()}, "runs": runs,
                           "median": med, "after_over_before": ratio})


if __name__ == "__main__":
    main()
