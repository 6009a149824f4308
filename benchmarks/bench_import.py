"""Import time of ``cotransport_env.config`` (what a command's ``--help`` loads), per checkout.

    python benchmarks/bench_import.py                       # this checkout
    python benchmarks/bench_import.py /work/main .          # two checkouts, runs interleaved

Each run is a fresh ``python -X importtime -c "import <module>"`` with ``PYTHONPATH`` set to the
checkout; the checkouts alternate run by run, so a change in the machine's load hits both.
Prints the median (and min, max) cumulative import time and the number of package modules
loaded, and writes ``benchmarks/results/import.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "import.json"


def one_run(checkout: Path, module: str) -> tuple[float, int]:
    """Cumulative import time of ``module`` (s) and the package modules it loaded."""
    code = f"import sys, {module}; print(sum(m.startswith('cotransport_env') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-X", "importtime", "-c", code], capture_output=True,
                         text=True, check=True, cwd=checkout,
                         env={**os.environ, "PYTHONPATH": str(checkout)})
    top = [ln for ln in out.stderr.splitlines() if re.search(rf"\|\s*{re.escape(module)}$", ln)]
    micros = int(top[-1].split("|")[1])
    return micros / 1e6, int(out.stdout)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkouts", nargs="*", default=["."], help="project roots")
    parser.add_argument("--module", default="cotransport_env.config")
    parser.add_argument("--runs", type=int, default=7, help="runs per checkout")
    args = parser.parse_args(argv)
    roots = [Path(c).resolve() for c in args.checkouts]
    times: dict[str, list[float]] = {str(r): [] for r in roots}
    loaded: dict[str, int] = {}
    for _ in range(args.runs):
        for r in roots:
            t, n = one_run(r, args.module)
            times[str(r)].append(t)
            loaded[str(r)] = n
    result = {"module": args.module, "runs": args.runs, "load_average": os.getloadavg()[0],
              "checkouts": {r: {"median_s": statistics.median(ts), "min_s": min(ts),
                                "max_s": max(ts), "package_modules": loaded[r]}
                            for r, ts in times.items()}}
    for r, row in result["checkouts"].items():
        print(f"{r}: import {args.module} median {row['median_s']:.3f} s (min "
              f"{row['min_s']:.3f}, max {row['max_s']:.3f}), {row['package_modules']} package "
              f"modules")
    print(f"load average at the end: {result['load_average']:.1f}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
