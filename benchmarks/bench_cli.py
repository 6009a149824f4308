"""Wall time of every command's ``--help``, beside the interpreter's own start and beside the
same commands of another checkout (``--before DIR``, e.g. a clone of the previous release).

    python benchmarks/bench_cli.py [--repeats 5] [--before /path/to/old/checkout]

Each command runs as a fresh ``python ... --help`` subprocess with PYTHONPATH set to its
checkout; the runs go round-robin (every command once, then again), so that a change of the
machine's load affects all of them alike.  Prints median and minimum per command and writes
``benchmarks/results/cli.json`` (with the load average before and after).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {
    "python -c pass (interpreter start)": ["-c", "pass"],
    "python -c 'import numpy'": ["-c", "import numpy"],
    "train/evaluate.py": ["train/evaluate.py"],
    "train/ppo_residual.py": ["train/ppo_residual.py"],
    "train/ars_residual.py": ["train/ars_residual.py"],
    "train/ippo.py": ["train/ippo.py"],
    "train/mappo.py": ["train/mappo.py"],
    "train/rllib_ppo.py": ["train/rllib_ppo.py"],
    "train/sweep.py": ["train/sweep.py"],
    "train/tune_integral.py": ["train/tune_integral.py"],
    "train/outside.py": ["train/outside.py"],
    "train/readme_table.py": ["train/readme_table.py"],
    "python -m cotransport_env.demo": ["-m", "cotransport_env.demo"],
    "python -m cotransport_env.report.reproduce": ["-m", "cotransport_env.report.reproduce"],
    "python -m cotransport_env.trajectory.fig5_7": ["-m", "cotransport_env.trajectory.fig5_7"],
}


def run(root: Path, argv: list[str]) -> float:
    """Seconds of one ``python argv --help`` (``-c`` commands without it) in ``root``."""
    help_flag = [] if argv[0] == "-c" else ["--help"]
    env = os.environ | {"PYTHONPATH": str(root)}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, *argv, *help_flag], cwd=root, env=env,
                         capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"{root}: {' '.join(argv)} failed: {out.stderr[-500:]}")
    return dt


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="runs per command (default 5)")
    p.add_argument("--before", type=Path, default=None,
                   help="another checkout whose commands are timed alongside")
    args = p.parse_args(argv)
    sys.path.insert(0, str(ROOT))  # benchmarks/ is not installed (as the other scripts here)
    from benchmarks.common import write_result

    roots = {"this": ROOT} | ({"before": args.before.resolve()} if args.before else {})
    times: dict[str, dict[str, list[float]]] = {r: {c: [] for c in COMMANDS} for r in roots}
    load0 = os.getloadavg()
    for _ in range(args.repeats):
        for name, cmd in COMMANDS.items():
            for r, root in roots.items():
                if r == "before" and cmd[0] == "-c":
                    continue
                times[r][name].append(run(root, cmd))
    load1 = os.getloadavg()
    rows = {}
    print(f"{'command --help':<40} {'median s':>9} {'min s':>7}"
          + (f" {'before median':>14} {'before min':>11}" if "before" in roots else ""))
    for name in COMMANDS:
        t = times["this"][name]
        row = {"median_s": statistics.median(t), "min_s": min(t)}
        line = f"{name:<40} {row['median_s']:9.2f} {row['min_s']:7.2f}"
        if "before" in roots and times["before"][name]:
            b = times["before"][name]
            row |= {"before_median_s": statistics.median(b), "before_min_s": min(b)}
            line += f" {row['before_median_s']:14.2f} {row['before_min_s']:11.2f}"
        rows[name] = row
        print(line)
    print(f"load average (1 min) before {load0[0]:.1f}, after {load1[0]:.1f} on "
          f"{os.cpu_count()} CPUs")
    path = write_result("cli", {"repeats": args.repeats, "load_before": load0,
                                "load_after": load1, "commands": rows,
                                "before": str(args.before) if args.before else None})
    print(f"wrote {path}")
    return rows


if __name__ == "__main__":
    main()
