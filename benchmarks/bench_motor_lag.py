"""Convergence order of the step with motor lag (issue 34): open-loop replays of recorded thrusts.

One closed-loop episode of ``--scenario`` (default ``hard``: 20 ms lag, wind, gusts, CoM offset)
is recorded with the distributed controller; its thrust commands and external forces are then
replayed open loop by ``physics.dynamics.step`` at 5 .. 160 substeps per control period.  Printed
and written to ``benchmarks/results/motor_lag.json``:

- the largest position and attitude (``|R - R_ref|``, max entry) difference over the episode
  against 320 substeps, and the ratio per halving of the substep (16: fourth order);
- the 320-substep replay against an independent solution of the continuous model, the lag as
  a state beside the rigid body (``f' = (c - f) / tau``), integrated by SciPy's DOP853 at
  ``rtol = atol = 1e-12`` period by period: the limit the step converges to is the model.

Usage: ``python benchmarks/bench_motor_lag.py [--scenario hard] [--seconds 5]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from common import write_result
from scipy.integrate import solve_ivp

from cotransport_env.config import load_config

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' replay helper
from tests.replay import Recording, record, replay

REFERENCE_SUBSTEPS = 320
SUBSTEPS = (5, 10, 20, 40, 80, 160)


def continuous_model(rec: Recording) -> np.ndarray:
    """States (T + 1, 18) of the recorded commands under the continuous lag, by DOP853."""
    b = rec.body
    m, J, mix, g, tau = b.mass[0], b.inertia[0], b.mixing[0], b.gravity, b.motor_time_constant
    Jinv, N = np.linalg.inv(J), rec.thrust0.shape[0]

    def rhs(_t: float, y: np.ndarray, cmd: np.ndarray, fext: np.ndarray) -> np.ndarray:
        R, w, f = y[6:15].reshape(3, 3), y[15:18], y[18:].reshape(N, 4)
        F, *torque = np.einsum("nij,nj->i", mix, f)
        dv = np.array([0.0, 0.0, g]) - R[:, 2] * F / m + fext / m
        dw = Jinv @ (np.asarray(torque) - np.cross(w, J @ w))
        what = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        df = (cmd - f) / tau if tau > 0 else np.zeros_like(f)
        return np.concatenate([y[3:6], dv, (R @ what).ravel(), dw, df.ravel()])

    y = np.concatenate([rec.x0, rec.thrust0.ravel()])
    out = [rec.x0]
    dt = rec.cfg.sim.control_dt
    for cmd, fext in zip(rec.commands, rec.forces, strict=True):
        if tau <= 0:
            y[18:] = cmd.ravel()
        sol = solve_ivp(rhs, (0.0, dt), y, method="DOP853", rtol=1e-12, atol=1e-12,
                        args=(cmd, fext))
        y = sol.y[:, -1]
        out.append(y[:18].copy())
    return np.array(out)


def differences(a: np.ndarray, b: np.ndarray) -> dict:
    """Largest position (m) and rotation-entry differences over an episode."""
    return {"position_m": float(np.linalg.norm(a[:, :3] - b[:, :3], axis=-1).max()),
            "rotation": float(np.abs(a[:, 6:15] - b[:, 6:15]).max())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="hard")
    p.add_argument("--seconds", type=float, default=5.0, help="episode length, s")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    steps = round(args.seconds / load_config(args.scenario).sim.control_dt)
    rec = record(args.scenario, steps, args.seed)
    ref = replay(rec, REFERENCE_SUBSTEPS)
    rows = []
    for n in SUBSTEPS:
        rows.append({"substeps": n, **differences(replay(rec, n), ref)})
    for a, b in zip(rows, rows[1:], strict=False):
        b["ratio_position"] = a["position_m"] / b["position_m"]
        b["ratio_rotation"] = a["rotation"] / b["rotation"]
    model = differences(ref, continuous_model(rec))
    print(f"{args.scenario}, {args.seconds:g} s open loop, lag "
          f"{rec.body.motor_time_constant * 1e3:g} ms; against {REFERENCE_SUBSTEPS} substeps:")
    print(f"{'substeps':>8} {'position m':>11} {'ratio':>6} {'rotation':>10} {'ratio':>6}")
    for r in rows:
        print(f"{r['substeps']:>8} {r['position_m']:>11.3e} {r.get('ratio_position', np.nan):>6.1f}"
              f" {r['rotation']:>10.3e} {r.get('ratio_rotation', np.nan):>6.1f}")
    print(f"{REFERENCE_SUBSTEPS} substeps against the continuous model (DOP853, 1e-12): "
          f"position {model['position_m']:.3e} m, rotation {model['rotation']:.3e}")
    path = write_result("motor_lag", {"scenario": args.scenario, "seconds": args.seconds,
                                      "seed": args.seed, "reference_substeps": REFERENCE_SUBSTEPS,
                                      "against_reference": rows, "reference_vs_model": model})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
