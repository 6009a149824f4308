"""Compare the per-metric means of two ``train/evaluate.py`` result files.

Run ``python benchmarks/compare_eval.py cotransport_env/data/models/residual_hard_eval/results.json
OUT/results.json [--tol 1e-9]``: every mean of the first file (scenario, policy, metric) is
compared with the second's; prints the largest absolute difference and each one above ``tol``,
and exits with status 1 if there is any.  ``--common``: only the cells (scenarios) and policies
both files hold, the others named (a re-run of the cells a change can move).
"""

from __future__ import annotations

import argparse
import json
import math
import sys


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("reference", help="results.json whose means are the reference")
    p.add_argument("candidate", help="results.json to compare")
    p.add_argument("--tol", type=float, default=1e-9, help="largest allowed |difference|")
    p.add_argument("--common", action="store_true",
                   help="compare only the cells and policies both files hold")
    args = p.parse_args()
    with open(args.reference) as f:
        ref = json.load(f)["results"]
    with open(args.candidate) as f:
        new = json.load(f)["results"]
    worst, count, bad = 0.0, 0, []
    for scenario, r in ref.items():
        if args.common and scenario not in new:
            print("only in the reference:", scenario)
            continue
        for policy, metrics in r["summary"].items():
            if args.common and policy not in new[scenario]["summary"]:
                print("only in the reference:", scenario, policy)
                continue
            for metric, v in metrics.items():
                x, y = v["mean"], new[scenario]["summary"][policy][metric]["mean"]
                count += 1
                same = x == y or (math.isnan(x) and math.isnan(y))
                d = 0.0 if same else abs(x - y)
                worst = max(worst, d)
                if not d <= args.tol:
                    bad.append((scenario, policy, metric, x, y))
    print(f"{count} means compared, largest |difference| {worst:.3g} (tolerance {args.tol:g})")
    for row in bad:
        print("differs:", *row)
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
