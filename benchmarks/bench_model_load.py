"""Start-up cost of flying an SB3 zip against its ``.npz`` (issue 29 item 5: a zip evaluated
5-10x slower per cell than its ``.npz``).

    python benchmarks/bench_model_load.py [--repeats 5] [--model PATH_WITHOUT_SUFFIX]

Each measurement is a fresh interpreter (the cost is imports, so it must start cold): it imports
``baselines.residual`` and reads the model the way named, and reports the seconds of that read
(imports it triggers included) and whether torch got imported.  ``npz``: the policy file;
``zip``: the zip as ``ResidualPolicy.load`` and ``train/evaluate.py`` read it now
(``baselines.zip_actor.read_zip_actor``, no torch); ``zip via SB3``: ``PPO.load`` and the torch
modules, what they did before.  Then the whole command, ``train/evaluate.py`` on one cell with
``--jobs 1``, for the zip and the ``.npz``.  The runs go round-robin, so that the machine's load
affects all alike.  Prints medians and ratios and writes ``benchmarks/results/model_load.json``
with the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
READ = """
import json, sys, time
from baselines.model_file import ModelBytes, actor_of_policy
from baselines.sb3_zip import load_ppo
from baselines.zip_actor import read_actor_and_record
t = time.perf_counter()
model = ModelBytes.read(sys.argv[1])
if sys.argv[2] == "sb3":
    actor_of_policy(load_ppo(model, device="cpu").policy)
else:
    read_actor_and_record(model)
print(json.dumps({"read_s": time.perf_counter() - t, "torch": "torch" in sys.modules}))
"""
WAYS = {"npz": (".npz", "read"), "zip": (".zip", "read"), "zip via SB3": (".zip", "sb3")}


def read_once(stem: str, way: str) -> dict:
    """One cold read of ``stem + suffix`` in a fresh interpreter: its read time, torch or not,
    and the interpreter's whole wall time."""
    suffix, how = WAYS[way]
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", READ, stem + suffix, how], cwd=ROOT,
                         env=os.environ | {"PYTHONPATH": str(ROOT)}, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout) | {"process_s": time.perf_counter() - t0}


def evaluate_once(model: str, episodes: int, out: Path) -> float:
    """Wall seconds of ``train/evaluate.py`` flying ``model`` on one cell in one process."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "train/evaluate.py", "--scenario", "paper_robust",
                    "--episodes", str(episodes), "--policy", "residual", "--model", model,
                    "--jobs", "1", "--no-plots", "--no-progress-bar", "--overwrite", "--out",
                    str(out)], cwd=ROOT, env=os.environ | {"PYTHONPATH": str(ROOT)},
                   capture_output=True, check=True)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5, help="cold reads per way (default 5)")
    p.add_argument("--model", default="cotransport_env/data/models/residual_ppo",
                   help="model path without suffix: its .zip and .npz are read")
    p.add_argument("--evaluations", type=int, default=2,
                   help="train/evaluate.py runs per file (default 2; 0: none)")
    p.add_argument("--episodes", type=int, default=4, help="episodes of each evaluation")
    args = p.parse_args(argv)
    sys.path.insert(0, str(ROOT))  # benchmarks/ is not installed (as the other scripts here)
    from benchmarks.common import write_result

    load0 = os.getloadavg()
    reads: dict[str, list[dict]] = {w: [] for w in WAYS}
    for _ in range(args.repeats):
        for way in WAYS:
            reads[way].append(read_once(args.model, way))
    evals: dict[str, list[float]] = {".npz": [], ".zip": []}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.evaluations):
            for suffix in evals:
                evals[suffix].append(evaluate_once(args.model + suffix, args.episodes,
                                                   Path(tmp)))
    load1 = os.getloadavg()
    rows = {}
    print(f"{'read':<12} {'median read s':>14} {'median process s':>17} {'torch':>6}")
    for way, runs in reads.items():
        rows[way] = {"read_s": statistics.median(r["read_s"] for r in runs),
                     "process_s": statistics.median(r["process_s"] for r in runs),
                     "torch": any(r["torch"] for r in runs)}
        print(f"{way:<12} {rows[way]['read_s']:14.3f} {rows[way]['process_s']:17.2f} "
              f"{rows[way]['torch']!s:>6}")
    ratio = {w: rows[w]["process_s"] / rows["npz"]["process_s"] for w in WAYS}
    print("process time against the .npz: " + ", ".join(f"{w} {r:.2f}x" for w, r in
                                                         ratio.items()))
    whole = {s: statistics.median(t) for s, t in evals.items() if t}
    if whole:
        print(f"train/evaluate.py, paper_robust, {args.episodes} episodes, --jobs 1: "
              + ", ".join(f"{s} {t:.1f} s" for s, t in whole.items())
              + f" (zip / npz {whole['.zip'] / whole['.npz']:.2f}x)")
    print(f"load average (1 min) before {load0[0]:.1f}, after {load1[0]:.1f} on "
          f"{os.cpu_count()} CPUs")
    path = write_result("model_load", {
        "repeats": args.repeats, "model": args.model, "load_before": load0,
        "load_after": load1, "reads": rows, "process_ratio_to_npz": ratio,
        "evaluate": {"episodes": args.episodes, "runs": evals, "median_s": whole}})
    print(f"wrote {path}")
    return rows


if __name__ == "__main__":
    main()
