"""Time min-snap solves (eq. 34, both methods) and Algorithm 1 on the Fig. 5-7 waypoints.

Usage: ``python benchmarks/bench_trajectory.py [--repeats 20]``; prints a table and writes
``benchmarks/results/trajectory.json``.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import qpsolvers
import scipy

from cotransport_env.files import write_json
from cotransport_env.trajectory import FIG5_WAYPOINTS, min_snap, optimize_durations

OUT = Path(__file__).resolve().parent / "results" / "trajectory.json"


def time_min_snap(n: int, method: str, repeats: int) -> float:
    """Median seconds per ``min_snap`` solve of ``n`` random 3D segments."""
    rng = np.random.default_rng(n)
    waypoints = np.cumsum(rng.normal(size=(n + 1, 3)), axis=0)
    durations = rng.uniform(1.0, 3.0, n)
    min_snap(waypoints, durations, method=method)  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        min_snap(waypoints, durations, method=method)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    results = {"platform": {"python": platform.python_version(), "machine": platform.machine(),
                            "processor": platform.processor(), "system": platform.platform(),
                            "numpy": np.__version__, "scipy": scipy.__version__,
                            "qpsolvers": qpsolvers.__version__},
               "min_snap_seconds": {}}
    print(f"{'segments':>8} {'kkt ms':>10} {'qp ms':>10}")
    for n in (5, 10, 50):
        row = {m: time_min_snap(n, m, args.repeats) for m in ("kkt", "qp")}
        results["min_snap_seconds"][str(n)] = row
        print(f"{n:>8} {1e3 * row['kkt']:>10.3f} {1e3 * row['qp']:>10.3f}")
    start = time.perf_counter()
    res = optimize_durations(FIG5_WAYPOINTS, t_max=10.0, progress=False)
    wall = time.perf_counter() - start
    results["algorithm1_fig5"] = {
        "wall_seconds": wall, "total_time_before": res.initial_total_time,
        "total_time_after": res.total_time, "penalty": res.penalty, "status": res.status,
        "nfev": res.nfev, "durations": res.durations.tolist(),
    }
    print(f"Algorithm 1 (fig5): {wall:.2f} s wall, total time {res.initial_total_time:.2f} -> "
          f"{res.total_time:.3f} s, penalty {res.penalty}, {res.status}, {res.nfev} evaluations")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_json(OUT, results, indent=2)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
