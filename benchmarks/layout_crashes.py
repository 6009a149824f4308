"""Which random layouts crash, and why: the static hover torque imbalance of each held-out
random_layout episode against the torque the observer base can cancel.

Every robot allocates its share as if its peers sat on the nominal ring, so a drawn layout
leaves a static torque at hover (``cotransport_env.trajectory.feasibility.hover_imbalance``:
tau_x, tau_y, body, N m).  The observer base cancels it with its estimate and its integrators,
each clamped per body axis (the tuned ``observer_tuned.yaml`` torque limit plus the tuned
integral's ``torque_limit``).  This prints the episodes sorted by the larger per-axis
imbalance, with the crashes (``X``) of:
- the observer flown here on the same 50 episodes (seeds 3 100 000 + k, the held-out block),
  with its tuned clamps and with both torque clamps widened;
- the policies of a ``train/evaluate.py`` results file of the held-out suite
  ``cotransport_env/data/models/residual_teacher_heldout/heldout.yaml`` (``--results``; its
  random_layout cell, same seeds).

Run ``python benchmarks/layout_crashes.py [--results R.json] [--wide 2 4]``; writes
``benchmarks/results/layout_crashes.json``.
"""

from __future__ import annotations

import argparse
import json
import warnings
from dataclasses import replace

import numpy as np

from benchmarks.common import write_result

SEEDS = list(range(3_100_000, 3_100_050))
CELL = {"attachments.layout": "random", "attachments.radius_spread": [0.3, 0.8]}


def main() -> None:
    from baselines.observer import ObserverWrenchController
    from cotransport_env.config import load_config
    from cotransport_env.envs.checks import LayoutWarning
    from cotransport_env.envs.task import TransportTask
    from cotransport_env.rollout import run_episodes
    from cotransport_env.trajectory.feasibility import Robot, hover_imbalance
    from train.ppo.run import base_gains

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--results", help="a train/evaluate.py results.json of heldout.yaml")
    p.add_argument("--wide", type=float, nargs="+", default=[2.0, 4.0],
                   help="N m: each torque clamp (observer and integral) of the widened bases")
    args = p.parse_args()
    warnings.simplefilter("ignore", LayoutWarning)
    cfg = load_config("paper_robust", **CELL)
    task = TransportTask(cfg, len(SEEDS))
    task.reset([np.random.default_rng(s) for s in SEEDS])
    q = cfg.quadrotor
    robot = Robot(task.sim.data.d, task.sim.data.alpha, q.moment_arm, q.yaw_coefficient,
                  q.f_max, q.rotor_layout)
    tau = hover_imbalance(cfg.payload.mass * cfg.payload.gravity, robot)
    axis = np.abs(tau[..., :2]).max(-1)
    order = np.argsort(axis)
    base = base_gains("observer")
    clamp = base.observer.torque_limit + base.integral.torque_limit
    bases = [("observer", base)] + [
        (f"observer, torque clamps {w:g} N m", replace(
            base, observer=replace(base.observer, torque_limit=w),
            integral=replace(base.integral, torque_limit=w))) for w in args.wide]
    crashes, rms = {}, {}
    for name, b in bases:
        ep = run_episodes(cfg, ObserverWrenchController.from_config(cfg, b.integral,
                                                                    observer=b.observer), SEEDS)
        crashes[name], rms[name] = ep.terminated, 1e3 * ep.rms_pos
        below = axis <= clamp
        print(f"{name}: whole-episode RMS, crashes charged, {rms[name].mean():.1f} mm "
              f"(episodes at or below {clamp:g} N m: {rms[name][below].mean():.1f} mm)")
    if args.results:
        episodes = json.load(open(args.results))["results"]["random_layout"]["episodes"]
        crashes |= {f"{k} ({args.results})": ~np.array(v["success"], bool)
                    for k, v in episodes.items()}
    print(f"per-axis hover imbalance, N m, sorted (the tuned clamps cancel {clamp:g} N m):")
    print(" ".join(f"{v:.2f}" for v in axis[order]))
    out = {"clamp_n_m": clamp, "imbalance_n_m": axis.tolist(), "crashes": {},
           "rms_pos_mm": {k: v.tolist() for k, v in rms.items()}}
    for name, c in crashes.items():
        c = np.asarray(c, bool)
        print("".join("X" if c[k] else "." for k in order),
              f"{name}: {int(c.sum())} crashes, {int(c[axis <= clamp].sum())} of them at or "
              f"below {clamp:g} N m; smallest crashed {axis[c].min() if c.any() else np.nan:.2f}")
        out["crashes"][name] = c.tolist()
    above = int((axis > clamp).sum())
    print(f"{above} of {len(SEEDS)} episodes need more than {clamp:g} N m on an axis")
    print(f"wrote {write_result('layout_crashes', out | {'above_clamp': above})}")


if __name__ == "__main__":
    main()
