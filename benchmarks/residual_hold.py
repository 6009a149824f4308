"""What action repeat costs the shipped residual: its actor held for k control steps.

    python benchmarks/residual_hold.py [--episodes 16] [--holds 1 2 5 10] [--model PATH]

Issue 18 item 4 lists "a residual acting at a lower rate, or action repeat" as a lever for PPO,
so that gamma covers the integral base's ~10 s slow mode in fewer decisions.  A PPO run with
action repeat k starts from its ``--init`` flown at rate 100 / k Hz, so this measures that
start before any training: the shipped policy (``train.evaluation.options.DEFAULT_MODEL``) with its
actor's output recomputed every k steps and held in between (the features and the base still
run at 100 Hz), on three cells (paper_robust, hard, a constant wind of the mixture's
validation) and fresh seeds (``SEED``, never trained or validated on).  Each row: mean
whole-episode and last-half RMS |e_p| (crashes counted at the tube radius,
``Episodes.metrics``) and the paired 95 % interval of the difference to k = 1.  Results:
``benchmarks/results/residual_hold.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from baselines.residual import ResidualPolicy  # noqa: E402
from benchmarks.common import write_result  # noqa: E402
from cotransport_env.config import load_config  # noqa: E402
from cotransport_env.metrics import paired_difference  # noqa: E402
from cotransport_env.package_data import data_relative  # noqa: E402
from cotransport_env.rollout import run_episodes  # noqa: E402
from train.evaluation.options import DEFAULT_MODEL  # noqa: E402

SEED = 2_500_000  # beyond every training and validation block of train.common
CELLS = {"paper_robust": {}, "hard": None,
         "wind_0.35x-0.15y": {"disturbances.wind_force": [0.35, -0.15, 0.0]}}


class HeldActor:
    """An actor whose output is recomputed every ``k`` calls and repeated in between (every
    row of a batch starts its episode together, as in ``run_episodes``)."""

    def __init__(self, actor: object, k: int) -> None:
        self.actor, self.k, self.calls, self.last = actor, k, 0, None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.calls % self.k == 0:
            self.last = self.actor(x)
        self.calls += 1
        return self.last


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--holds", type=int, nargs="+", default=[1, 2, 5, 10])
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    args = p.parse_args(argv)
    seeds = [SEED + k for k in range(args.episodes)]
    model = Path(args.model).resolve()
    shown = data_relative(model) or str(model)
    out: dict = {"model": shown, "seeds": [seeds[0], seeds[-1]], "cells": {}}
    for name, over in CELLS.items():
        cfg = load_config("hard") if over is None else load_config("paper_robust", **over)
        runs = {}
        for k in args.holds:
            policy = ResidualPolicy.load(args.model, cfg)
            policy.actor = HeldActor(policy.actor, k)
            runs[k] = run_episodes(cfg, policy, seeds).metrics()
        rows = {}
        for k, m in runs.items():
            row = {"whole_mm": 1e3 * float(np.mean(m["rms_pos"])),
                   "steady_mm": 1e3 * float(np.mean(m["ss_rms_pos"]))}
            for metric, key in (("whole", "rms_pos"), ("steady", "ss_rms_pos")):
                d = paired_difference(1e3 * m[key], 1e3 * runs[args.holds[0]][key])
                row[f"{metric}_vs_first_mm"] = [d.mean, d.lo, d.hi]
            rows[str(k)] = row
            print(f"{name:18s} hold {k:3d}: whole {row['whole_mm']:7.2f} mm "
                  f"steady {row['steady_mm']:6.2f} mm  steady - hold {args.holds[0]}: "
                  f"{d.mean:+.2f} [{d.lo:+.2f}, {d.hi:+.2f}] mm", flush=True)
        out["cells"][name] = rows
    print(write_result("residual_hold", out))
    return out


if __name__ == "__main__":
    main()
