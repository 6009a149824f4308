"""Shared helpers of the benchmark scripts: machine description and result files."""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy

from cotransport_env.files import write_json

RESULTS = Path(__file__).resolve().parent / "results"


def machine_info() -> dict:
    """What the numbers were measured on."""
    return {"python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "machine": platform.machine(),
            "processor": platform.processor(), "cpus": os.cpu_count(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def median_time(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeats`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def write_result(name: str, data: dict) -> Path:
    """Write ``data`` plus machine info to ``benchmarks/results/<name>.json``."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    write_json(path, {"machine": machine_info(), **data}, indent=2)
    return path


def two_trees(description: str, rounds: int) -> tuple[dict[str, Path], int]:
    """The options of a benchmark of two checkouts, parsed: ``--before DIR`` (required),
    ``--after DIR`` (default: this checkout) and ``--rounds`` (default ``rounds``); returns
    ``({"before": dir, "after": dir}, rounds)``."""
    import argparse

    p = argparse.ArgumentParser(description=description)
    p.add_argument("--before", type=Path, required=True, help="checkout measured as before")
    p.add_argument("--after", type=Path, default=Path(__file__).resolve().parents[1],
                   help="checkout measured as after (default: this one)")
    p.add_argument("--rounds", type=int, default=rounds, help="rounds (each runs both trees)")
    args = p.parse_args()
    return {"before": args.before.resolve(), "after": args.after.resolve()}, args.rounds


def alternate(trees: dict[str, Path], rounds: int, measure: Callable[[Path], dict],
              ) -> dict[str, list[dict]]:
    """``measure(tree)`` of both trees, ``rounds`` times, the order flipping every round so
    that neither tree always runs first on a machine whose load drifts; each result printed."""
    runs: dict[str, list[dict]] = {k: [] for k in trees}
    for r in range(rounds):
        for name in (("before", "after") if r % 2 == 0 else ("after", "before")):
            runs[name].append(measure(trees[name]))
            print(f"round {r + 1} {name}: {runs[name][-1]}", flush=True)
    return runs
