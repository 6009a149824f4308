"""The planner on the random-world family: outcome and wall time of every world.

    python benchmarks/bench_planner.py [--worlds 50] [--first 0] [--name planner_worlds]

For each ``planning.random_world(seed)`` (walls with passages 5-40 cm wider than the disc needs,
about 30 % blocked) this runs ``planning.plan_path`` with its defaults (60 s budget) and
records the certificate (status, resolution), what the geometric search tried, success, the
message and the seconds.  Prints one line per world and the time distribution (min, median,
90 %, max) of the feasible and the blocked worlds; writes ``results/<name>.json``.
The first world pays the Numba compilation unless the cache is warm.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import write_result

from cotransport_env import obstacles as ob
from cotransport_env import planning
from cotransport_env.trajectory import fig5_box, nominal_wrench


def run(seed: int) -> dict:
    w = planning.random_world(seed)
    t0 = time.perf_counter()
    res = planning.plan_path(w["start"], w["goal"], w["obstacles"], bounds=w["bounds"],
                             seed=seed)
    seconds = time.perf_counter() - t0
    dense = dense_check(res, w) if res.success else {}
    return {**dense, "seed": seed, "blocked": w["blocked"], "kinds": w["kinds"],
            "slack_m": [round(float(s), 4) for s in w["slack"]],
            "certificate": res.certificate.status, "resolution_m": res.certificate.resolution,
            "certificate_s": res.certificate.seconds, "tried": res.tried,
            "success": bool(res.success), "seconds": seconds, "message": res.message}


def dense_check(res: object, w: dict) -> dict:
    """The flown trajectory on 20 001 samples: smallest disc clearance (m, tilted disc), largest
    distance from the waypoint polyline (m), largest relative wrench violation (<= 0: met)."""
    traj = res.trajectory
    t = np.linspace(0.0, traj.duration, 20001)
    nom = nominal_wrench(traj, t, 2.0, np.array([0.17, 0.17, 0.34]), 9.8)
    p = traj.evaluate(t)
    box = fig5_box()
    half = 0.5 * (box.f_hi - box.f_lo)
    wrench = max(float(np.max((nom.thrust - box.f_hi) / half)),
                 float(np.max((box.f_lo - nom.thrust) / half)),
                 float(np.max(np.linalg.norm(nom.torque, axis=1) / box.tau_max - 1.0)))
    return {"clearance_m": float(ob.disc_clearance(p, w["obstacles"], 0.7, 0.1,
                                                   axes=nom.b3).min()),
            "corridor_m": float(ob.polyline_distance(p, res.waypoints).max()),
            "wrench_violation": wrench, "duration_s": float(traj.duration)}


def distribution(seconds: list[float]) -> dict:
    if not seconds:
        return {}
    q = np.percentile(seconds, [0, 50, 90, 100])
    return {"n": len(seconds), "min": q[0], "median": q[1], "p90": q[2], "max": q[3],
            "mean": float(np.mean(seconds))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=50, help="number of worlds")
    parser.add_argument("--first", type=int, default=0, help="first seed")
    parser.add_argument("--name", default="planner_worlds", help="results/<name>.json")
    args = parser.parse_args()
    rows = []
    for seed in range(args.first, args.first + args.worlds):
        row = run(seed)
        rows.append(row)
        print(f"world {seed:2d} {'blocked' if row['blocked'] else 'open   '} "
              f"{','.join(row['kinds']):14s} slack {row['slack_m']} -> {row['certificate']} at "
              f"{row['resolution_m']:.3g} m, success {row['success']}, {row['seconds']:.1f} s; "
              f"{row['message'][:90]}", flush=True)
    feasible = [r["seconds"] for r in rows if r["certificate"] != "disconnected"]
    blocked = [r["seconds"] for r in rows if r["certificate"] == "disconnected"]
    summary = {"feasible": distribution(feasible), "blocked": distribution(blocked),
               "found_every_feasible": all(r["success"] for r in rows
                                           if r["certificate"] != "disconnected"),
               "certified_every_blocked": all(r["certificate"] == "disconnected"
                                              for r in rows if r["blocked"]),
               "dense_checks_hold": all(r["clearance_m"] >= 0.1 and r["corridor_m"] <= 0.15
                                        and r["wrench_violation"] <= 1e-9
                                        for r in rows if r["success"]),
               "labels_agree": all((r["certificate"] == "disconnected") == r["blocked"]
                                   for r in rows)}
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
