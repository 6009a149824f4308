"""Cost of one closed-loop control step: sensing, the distributed controller, the physics.

Run ``python benchmarks/bench_control.py``; prints a table and writes
``benchmarks/results/control.json``.  One step is: every robot's observation, every robot's
SE(3) wrench and allocation (eqs. 7-25), and ``physics_substeps`` RK4 steps of eqs. (3)-(6).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import median_time, write_result

from baselines import DistributedWrenchController
from cotransport_env.config import load_config
from cotransport_env.sim.simulator import TransportSim


def measure(num_envs: int, num_quadrotors: int = 8, repeats: int = 200) -> dict:
    cfg = load_config(num_quadrotors=num_quadrotors, **{"initial.position_error": 0.1})
    sim = TransportSim(cfg, num_envs)
    rngs = [np.random.default_rng(k) for k in range(num_envs)]
    sim.reset(rngs)
    ctrl = DistributedWrenchController.from_config(cfg)
    obs = sim.observe()
    thrusts = ctrl.thrusts(obs)
    parts = {
        "observe_s": median_time(sim.observe, repeats),
        "controller_s": median_time(lambda: ctrl.thrusts(obs), repeats),
        "physics_s": median_time(lambda: sim.step(thrusts), repeats),
    }

    def full_step() -> None:
        sim.step(ctrl.thrusts(sim.observe()))

    sim.reset(rngs)  # the physics timing above flew open loop; start the closed loop afresh
    total = median_time(full_step, repeats)
    agents = num_envs * num_quadrotors
    return {"backend": sim.backend, "num_envs": num_envs, "num_quadrotors": num_quadrotors,
            "step_s": total, "env_steps_per_s": num_envs / total,
            "agent_steps_per_s": agents / total, **parts}


def main() -> None:
    rows = [measure(1), measure(64, repeats=50),
            measure(1024, repeats=10)]
    print(f"{'physics':>8} {'B':>6} {'N':>3} {'step [ms]':>10} {'observe':>9} {'control':>9} "
          f"{'physics':>9} {'env-steps/s':>12} {'agent-steps/s':>14}")
    for r in rows:
        print(f"{r['backend']:>8} {r['num_envs']:6d} {r['num_quadrotors']:3d} "
              f"{1e3 * r['step_s']:10.3f} "
              f"{1e3 * r['observe_s']:9.3f} {1e3 * r['controller_s']:9.3f} "
              f"{1e3 * r['physics_s']:9.3f} {r['env_steps_per_s']:12.0f} "
              f"{r['agent_steps_per_s']:14.0f}")
    print(f"wrote {write_result('control', {'closed_loop_step': rows})}")


if __name__ == "__main__":
    main()
