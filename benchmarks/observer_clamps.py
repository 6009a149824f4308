"""The shipped observer against a retuned one (``train/tune_observer.py --out``), paired on
the same episodes of every cell of a suite.

``train/evaluate.py``'s ``observer`` row always flies the shipped ``observer_tuned.yaml``;
this flies a candidate YAML beside it without touching it.  Both are read by
``train.tune_observer.load_observer_base`` (the ``observer`` section on the ``integral``
section's gains, or on ``integral_tuned.yaml``'s for a YAML without one).  Both fly
``run_episodes`` on seeds ``--seed + k``, one process, one thread.  Per cell: whole-episode
and steady-state RMS of ``|e_p|`` (mm, crashes charged at the tube radius as everywhere), the
paired difference candidate - shipped with its Student t 95 % interval
(``metrics.paired_difference``), and success (not terminated).

    python benchmarks/observer_clamps.py CANDIDATE.yaml --suite SUITE.yaml [--episodes 50]
        [--seed 3100000] [--cells a b] [--tag T]

Writes ``benchmarks/results/observer_clamps.json`` (``observer_clamps_T.json`` with a tag).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from benchmarks.common import write_result


def main() -> None:
    from baselines.observer import ObserverWrenchController
    from cotransport_env.envs.checks import LayoutWarning
    from cotransport_env.metrics import paired_difference
    from cotransport_env.rollout import run_episodes
    from train.evaluation.suite import load_suite
    from train.tune_observer import OBSERVER_PATH, load_observer_base

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("candidate", help="a train/tune_observer.py YAML (--out)")
    p.add_argument("--suite", required=True, help="suite name or YAML path")
    p.add_argument("--cells", nargs="+", help="cells of the suite (default: all)")
    p.add_argument("--episodes", type=int, default=50, help="per cell (default 50)")
    p.add_argument("--seed", type=int, default=3_100_000, help="episode k flies seed + k")
    p.add_argument("--tag", default="", help="suffix of the result file's name")
    args = p.parse_args()
    if args.episodes < 2:
        p.error(f"--episodes {args.episodes}; allowed: an integer >= 2 (a paired interval)")
    suite = load_suite(args.suite)
    names = [c.name for c in suite.cells]
    for n in args.cells or []:
        if n not in names:
            p.error(f"--cells {n!r}; allowed: cells of {args.suite}, {names}")
    cells = [c for c in suite.cells if not args.cells or c.name in args.cells]
    warnings.simplefilter("ignore", LayoutWarning)
    seeds = [args.seed + k for k in range(args.episodes)]
    rows = {name: (base.integral, base.observer) for name, base in
            (("shipped", load_observer_base(OBSERVER_PATH)),
             ("candidate", load_observer_base(args.candidate)))}
    for name, (ki, g) in rows.items():
        print(f"{name}: observer {g}; integral torque_limit {ki.torque_limit:g} N m")
    out: dict = {"candidate": args.candidate, "suite": args.suite, "seeds":
                 f"{seeds[0]} .. {seeds[-1]}",
                 "gains": {k: {"integral": vars(ki), "observer": vars(g)}
                           for k, (ki, g) in rows.items()}, "cells": {}}
    print("| cell | shipped whole / steady mm (success) | candidate | whole diff [95 % t] |"
          " steady diff [95 % t] |\n|---|---|---|---|---|")
    for cell in cells:
        cfg = cell.config()
        m = {}
        for name, (ki, g) in rows.items():
            ep = run_episodes(cfg, ObserverWrenchController.from_config(cfg, ki, observer=g),
                              seeds)
            m[name] = ep.metrics(suite.steady_fraction, settle_threshold=suite.settle_threshold)
        rec = {name: {"rms_mm": (1e3 * v["rms_pos"]).tolist(),
                      "ss_rms_mm": (1e3 * v["ss_rms_pos"]).tolist(),
                      "success": v["success"].tolist()} for name, v in m.items()}
        diffs = {key: paired_difference(1e3 * m["candidate"][key], 1e3 * m["shipped"][key])
                 for key in ("rms_pos", "ss_rms_pos")}
        rec["difference_mm"] = {k: {"mean": d.mean, "lo": d.lo, "hi": d.hi}
                                for k, d in diffs.items()}
        out["cells"][cell.name] = rec
        text = {name: f"{1e3 * np.mean(v['rms_pos']):.1f} / {1e3 * np.mean(v['ss_rms_pos']):.2f}"
                      f" ({100 * np.mean(v['success']):.0f} %)" for name, v in m.items()}
        span = {k: f"{d.mean:+.1f} [{d.lo:+.1f}, {d.hi:+.1f}]" for k, d in diffs.items()}
        print(f"| {cell.name} | {text['shipped']} | {text['candidate']} | {span['rms_pos']} | "
              f"{span['ss_rms_pos']} |", flush=True)
    name = f"observer_clamps_{args.tag}" if args.tag else "observer_clamps"
    print(f"wrote {write_result(name, out)}")


if __name__ == "__main__":
    main()
