"""Throughput of the analytic allocation (eqs. 14-25) against the OSQP route.

Run ``python benchmarks/bench_allocation.py``; prints a table and writes
``benchmarks/results/allocation.json`` with platform and NumPy information.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np
import scipy

from cotransport_env.control.allocation import allocate
from cotransport_env.files import write_json

R, C, F_MAX = 0.1414, 0.02, 0.9  # m, m, N (config.QuadrotorConfig, paper_8quad)
OUT = Path(__file__).resolve().parent / "results" / "allocation.json"


def problems(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random near-hover 1/N shares (8 robots, 2 kg) at random attachments."""
    rng = np.random.default_rng(seed)
    w = np.stack([rng.uniform(1.6, 3.0, n), rng.normal(0, 0.05, n), rng.normal(0, 0.05, n),
                  rng.normal(0, 0.005, n)], axis=-1)
    return w, rng.uniform(0.2, 1.0, n), rng.uniform(-np.pi, np.pi, n)


def time_analytic(n: int, repeats: int) -> dict:
    w, d, a = problems(n)
    allocate(w, d, a, R, C, F_MAX)  # warm-up (caches M^{-1})
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = allocate(w, d, a, R, C, F_MAX)
        times.append(time.perf_counter() - t0)
    med = float(np.median(times))
    return {"batch": n, "repeats": repeats, "median_s": med, "problems_per_s": n / med,
            "per_problem_s": med / n, "feasible_fraction": float(res.feasible.mean())}


def time_qp(n: int) -> dict:
    w, d, a = problems(n, seed=1)
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        allocate(w[k], d[k], a[k], R, C, F_MAX, method="qp")
        times.append(time.perf_counter() - t0)
    return {"problems": n, "median_per_problem_s": float(np.median(times)),
            "mean_per_problem_s": float(np.mean(times))}


def main() -> None:
    analytic = [time_analytic(n, reps) for n, reps in ((1, 200), (100, 100), (10**4, 20),
                                                        (10**6, 5))]
    qp = time_qp(100)
    ratio = qp["median_per_problem_s"] / analytic[-1]["per_problem_s"]
    result = {
        "analytic": analytic,
        "qp_osqp": qp,
        "speedup_at_1e6_per_problem": ratio,
        "platform": {"python": platform.python_version(), "machine": platform.machine(),
                     "processor": platform.processor(), "system": platform.platform(),
                     "numpy": np.__version__, "scipy": scipy.__version__},
    }
    for row in analytic:
        print(f"analytic batch {row['batch']:>8}: {row['problems_per_s']:12.0f} problems/s "
              f"({row['per_problem_s'] * 1e6:9.3f} us/problem)")
    print(f"qp (OSQP) median {qp['median_per_problem_s'] * 1e3:.3f} ms/problem over "
          f"{qp['problems']} problems")
    print(f"speed-up per problem at batch 1e6: {ratio:.0f}x")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_json(OUT, result, indent=2)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
