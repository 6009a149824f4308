"""Cold start: import to first step of ``parallel_env()`` with an empty Numba cache.

    python benchmarks/bench_cold_start.py                     # this checkout, 1 run
    python benchmarks/bench_cold_start.py /work/main . --runs 2   # two checkouts, interleaved

Each run is a fresh ``python`` process with ``PYTHONPATH`` set to the checkout and
``NUMBA_CACHE_DIR`` and ``XDG_CACHE_HOME`` pointing to a new empty temporary folder, so every
kernel compiles.  The child times, in wall and user CPU seconds (the CPU time is the fairer
figure on a loaded machine), ``import cotransport_env.envs.parallel``, ``parallel_env()``
(``--action-mode`` thrust or residual, whose first step compiles the distributed controller
too), ``reset`` and
the first ``step`` (zero actions), records every Numba compilation (``numba.core.event``,
``numba:compile``: the dispatcher, its signature, inclusive seconds and seconds excluding the
compilations nested in it), and counts the compiled signatures per dispatcher of the package.
Checkouts alternate run by run, so a change in load hits both.  Prints the phases and the
slowest compilations, and writes ``benchmarks/results/cold_start.json`` (with the load average
before and after each run).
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

RESULTS = Path(__file__).resolve().parent / "results" / "cold_start.json"
PHASES = ("import", "parallel_env", "reset", "first_step")

CHILD = r'''
import json, resource, sys, time

def cpu():
    return resource.getrusage(resource.RUSAGE_SELF).ru_utime

marks = [("start", time.perf_counter(), cpu())]
import numba.core.event as ev

events = []  # (kind, status, dispatcher name, signature, time)

class Listener(ev.Listener):
    def on_start(self, event):
        d = event.data["dispatcher"]
        events.append(("start", d.py_func.__module__ + "." + d.py_func.__qualname__,
                       str(event.data["args"]), time.perf_counter()))

    def on_end(self, event):
        events.append(("end", None, None, time.perf_counter()))

ev.register("numba:compile", Listener())
import cotransport_env.envs.parallel as par
marks.append(("import", time.perf_counter(), cpu()))
env = par.parallel_env(CONFIG, action_mode=MODE)
marks.append(("parallel_env", time.perf_counter(), cpu()))
env.reset(seed=0)
marks.append(("reset", time.perf_counter(), cpu()))
import numpy as np
env.step({a: np.zeros(4, np.float32) for a in env.agents})
marks.append(("first_step", time.perf_counter(), cpu()))

compiles, stack = [], []
for kind, name, sig, t in events:
    if kind == "start":
        stack.append([name, sig, t, 0.0])
    else:
        name, sig, t0, nested = stack.pop()
        total = t - t0
        if stack:
            stack[-1][3] += total
        phase = next(m[0] for m in marks[1:] if m[1] >= t)
        compiles.append({"kernel": name, "signature": sig, "inclusive_s": total,
                         "exclusive_s": total - nested, "phase": phase,
                         "called_from": stack[-1][0] if stack else None})
import numba
signatures = {}
for mod_name, mod in list(sys.modules.items()):
    if not mod_name.startswith("cotransport_env"):
        continue
    for attr, obj in vars(mod).items():
        if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.signatures \
                and obj.py_func.__module__ == mod_name:
            signatures[mod_name + "." + obj.py_func.__qualname__] = len(obj.signatures)
phases = {}
for (_, t0, c0), (name, t1, c1) in zip(marks, marks[1:]):
    phases[name] = {"wall_s": t1 - t0, "user_cpu_s": c1 - c0}
print(json.dumps({"phases": phases, "compiles": compiles, "signatures": signatures}))
'''


def one_run(checkout: Path, config: str, mode: str = "thrust") -> dict:
    """One cold process of ``checkout``: its phases, compilations and signature counts."""
    with tempfile.TemporaryDirectory(prefix="cold-start-") as tmp:
        env = {**os.environ, "PYTHONPATH": str(checkout), "NUMBA_CACHE_DIR": tmp,
               "XDG_CACHE_HOME": tmp}
        load = os.getloadavg()[0]
        out = subprocess.run([sys.executable, "-W", "ignore", "-c",
                              CHILD.replace("CONFIG", repr(config)).replace("MODE", repr(mode))],
                             capture_output=True, text=True, cwd=checkout, env=env)
        if out.returncode:
            raise RuntimeError(f"child failed in {checkout}:\n{out.stderr}")
        row = json.loads(out.stdout.strip().splitlines()[-1])
    row["load_average"] = [load, os.getloadavg()[0]]
    return row


def totals(row: dict) -> dict:
    """``parallel_env()`` to first step, and import to first step (wall and CPU)."""
    ph = row["phases"]
    env = [p for p in PHASES if p != "import"]
    return {"env_to_step_wall_s": sum(ph[p]["wall_s"] for p in env),
            "env_to_step_cpu_s": sum(ph[p]["user_cpu_s"] for p in env),
            "import_to_step_wall_s": sum(ph[p]["wall_s"] for p in PHASES),
            "import_to_step_cpu_s": sum(ph[p]["user_cpu_s"] for p in PHASES)}


def report(checkout: str, row: dict, top: int) -> None:
    ph, tot = row["phases"], totals(row)
    print(f"{checkout} (load {row['load_average'][0]:.1f} -> {row['load_average'][1]:.1f})")
    for p in PHASES:
        print(f"  {p:14s} wall {ph[p]['wall_s']:7.2f} s   user CPU {ph[p]['user_cpu_s']:7.2f} s")
    print(f"  parallel_env() to first step: wall {tot['env_to_step_wall_s']:.2f} s, user CPU "
          f"{tot['env_to_step_cpu_s']:.2f} s; import to first step: wall "
          f"{tot['import_to_step_wall_s']:.2f} s, CPU {tot['import_to_step_cpu_s']:.2f} s")
    outer = row["compiles"]
    print(f"  {len(outer)} compilations, {sum(row['signatures'].values())} signatures in "
          f"{len(row['signatures'])} dispatchers; slowest (exclusive s, inclusive s):")
    for c in sorted(outer, key=lambda c: -c["exclusive_s"])[:top]:
        print(f"    {c['exclusive_s']:7.2f} {c['inclusive_s']:7.2f}  {c['kernel']} "
              f"({c['phase']}, from {c['called_from']})")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkouts", nargs="*", default=["."], help="project roots")
    parser.add_argument("--config", default="paper_8quad", help="scenario (default: %(default)s)")
    parser.add_argument("--action-mode", default="thrust", choices=("thrust", "residual"),
                        help="residual: the first step compiles the controller too "
                             "(default: %(default)s)")
    parser.add_argument("--runs", type=int, default=1, help="runs per checkout")
    parser.add_argument("--top", type=int, default=12, help="slowest compilations to print")
    parser.add_argument("--out", type=Path, default=RESULTS, help="result file")
    args = parser.parse_args(argv)
    roots = [Path(c).resolve() for c in args.checkouts]
    runs: dict[str, list[dict]] = {str(r): [] for r in roots}
    for _ in range(args.runs):
        for r in roots:
            row = one_run(r, args.config, args.action_mode)
            runs[str(r)].append(row)
            report(str(r), row, args.top)
            result = write(args, runs)  # after every run: a long session keeps what it has
    print("median over runs:")
    for r, s in result["summary"].items():
        print(f"  {r}: parallel_env() to first step wall {s['env_to_step_wall_s']:.2f} s, "
              f"CPU {s['env_to_step_cpu_s']:.2f} s; import to first step wall "
              f"{s['import_to_step_wall_s']:.2f} s, CPU {s['import_to_step_cpu_s']:.2f} s")
    print(f"wrote {args.out}")
    return result


def write(args: argparse.Namespace, runs: dict[str, list[dict]]) -> dict:
    """The result so far (medians over the runs done), written to ``args.out``."""
    summary = {r: {k: statistics.median(totals(row)[k] for row in rows)
                   for k in totals(rows[0])} for r, rows in runs.items() if rows}
    result = {"config": args.config, "action_mode": args.action_mode, "runs": args.runs,
              "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d %H:%M:%S"),
              "summary": summary, "raw": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
