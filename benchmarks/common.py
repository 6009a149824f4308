"""Shared helpers of the benchmark scripts: machine description and result files."""

from __future__ import annotations

import os
import platform
import re
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy

from cotransport_env.files import write_json

RESULTS = Path(__file__).resolve().parent / "results"


VECTOR_LEVELS = (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX"), ("sse2", "SSE2"))
"""CPU flags (``lscpu``, ``/proc/cpuinfo``) and the vector unit each names, widest first."""


def _lscpu() -> dict[str, str]:
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        text = ""
    if not text and Path("/proc/cpuinfo").is_file():  # the same fields, other names
        names = {"model name": "Model name", "flags": "Flags"}
        text = "\n".join(f"{names[k.strip()]}: {v}" for k, _, v in
                         (line.partition(":") for line in
                          Path("/proc/cpuinfo").read_text().splitlines())
                         if k.strip() in names)
    out: dict[str, str] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        out.setdefault(key.strip(), value.strip())
    return out


def cpu_info() -> dict:
    """The CPU the numbers were measured on: ``lscpu``'s model name and its widest vector unit
    (``vector``: AVX-512, AVX2, ...), and what Numba compiles for: LLVM's name of the host CPU
    and the vector features it enables (Numba's ``CPU_NAME`` and ``CPU_FEATURES`` override
    them when set)."""
    import llvmlite.binding as llvm
    import numba

    lscpu = _lscpu()
    flags = set(lscpu.get("Flags", "").split())
    features = set(llvm.get_host_cpu_features().flatten().split(","))
    vector_features = sorted(f[1:] for f in features
                             if f.startswith("+") and re.match(r"\+(avx|sse|fma)", f))
    return {"model": lscpu.get("Model name") or platform.processor() or "unknown",
            "vector": next((name for flag, name in VECTOR_LEVELS if flag in flags), "unknown"),
            "llvm_cpu": numba.config.CPU_NAME or llvm.get_host_cpu_name(),
            "llvm_vector_features": vector_features,
            "numba_cpu_features_override": numba.config.CPU_FEATURES,
            "cores": os.cpu_count(), "hypervisor": lscpu.get("Hypervisor vendor", "")}


def machine_key(cpu: dict) -> str:
    """A folder name for one kind of machine: CPU model, LLVM's CPU name and core count (an
    "AMD EPYC" of 2 cores under KVM says little alone; ``znver5`` says which)."""
    words = f"{cpu['model']} {cpu['llvm_cpu']} {cpu['cores']}cpu"
    return re.sub(r"[^a-z0-9]+", "-", words.lower()).strip("-")


def machine_info() -> dict:
    """What the numbers were measured on."""
    return {"python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "machine": platform.machine(),
            "processor": platform.processor(), "cpus": os.cpu_count(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S"), "cpu": cpu_info()}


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


def write_result(name: str, data: dict, per_machine: bool = False) -> Path:
    """Write ``data`` plus machine info to ``benchmarks/results/<name>.json``, or with
    ``per_machine`` to ``benchmarks/results/<machine_key>/<name>.json``: figures that compare
    CPUs (peers whose speed depends on the vector units) then never overwrite, or mix with,
    those of another machine."""
    info = machine_info()
    folder = RESULTS / machine_key(info["cpu"]) if per_machine else RESULTS
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.json"
    write_json(path, {"machine": info, **data}, indent=2)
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
