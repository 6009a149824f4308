"""The planner on the random-world family: outcome and wall time of every world.

    python benchmarks/bench_planner.py [--worlds 50] [--first 0] [--name planner_worlds]

For each ``planning.random_world(seed)`` (walls with passages 5-40 cm wider than the disc needs,
about 30 % blocked) this runs ``planning.plan_path`` with its defaults (count budgets, no
time limit) and records the certificate (status, resolution), what the geometric search
tried, success, the message and the seconds.  Prints one line per world and the time
distribution (min, median, 90 %, max) of the feasible and the blocked worlds; writes
``results/<name>.json``.
The first world pays the Numba compilation unless the cache is warm.  The rows and the summary
are ``cotransport_env.tables``' (``python -m cotransport_env.tables`` makes the same rows as a
table, with Algorithm 1's).
"""

from __future__ import annotations

import argparse

from common import write_result

from cotransport_env.tables import planner_summary, planner_world


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=50, help="number of worlds")
    parser.add_argument("--first", type=int, default=0, help="first seed")
    parser.add_argument("--name", default="planner_worlds", help="results/<name>.json")
    args = parser.parse_args()
    rows = []
    for seed in range(args.first, args.first + args.worlds):
        row = planner_world(seed)
        rows.append(row)
        print(f"world {seed:2d} {'blocked' if row['blocked'] else 'open   '} "
              f"{','.join(row['kinds']):14s} slack {row['slack_m']} -> {row['certificate']} at "
              f"{row['resolution_m']:.3g} m, success {row['success']}, {row['seconds']:.1f} s; "
              f"{row['message'][:90]}", flush=True)
    summary = planner_summary(rows)
    for name in ("feasible", "blocked"):
        d = summary[name]
        if d:
            print(f"{name}: {d['n']} worlds, s: min {d['min']:.1f}, median {d['median']:.1f}, "
                  f"90% {d['p90']:.1f}, max {d['max']:.1f}")
    print({k: v for k, v in summary.items() if k not in ("feasible", "blocked")})
    path = write_result(args.name, {"summary": summary, "worlds": rows})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
