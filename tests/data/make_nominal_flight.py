"""Record the nominal ``paper_8quad`` flight that ``tests/test_step_lanes.py`` compares against.

Made with the scalar per-environment step (commit d863775, before the step ran in lanes of
environments, with the motor lag at RK4's stage times): the fused task step in residual mode
with zero residual (the distributed controller flying the paper's reference), one environment
(the serial path) for a whole episode and 70 (the parallel path, a batch that is not a
multiple of the lane block) for 300 steps with the authors' sensor noise, model errors,
wind, gusts and a 20 ms motor lag.  Run ``python tests/data/make_nominal_flight.py`` only to
re-record after an intended change of behaviour.
"""

from pathlib import Path

import numpy as np

from cotransport_env.config import load_config
from cotransport_env.envs.task import TransportTask

OUT = Path(__file__).with_name("nominal_flight.npz")


def fly(num_envs: int, steps: int, **overrides: object) -> np.ndarray:
    """Positions (steps, num_envs, 3), m, of the true state after each step."""
    cfg = load_config("paper_8quad", action_mode="residual", **overrides)
    task = TransportTask(cfg, num_envs)
    task.reset([np.random.default_rng(k) for k in range(num_envs)])
    zero = np.zeros((num_envs, cfg.attachments.num_quadrotors, 4))
    out = np.empty((steps, num_envs, 3))
    for t in range(steps):
        task.step(zero)
        out[t] = task.sim.data.x[:, :3]
    return out


DISTURBED = {"max_steps": 300, "noise.position": 0.02, "noise.velocity": 0.01,
             "noise.euler": 0.003, "noise.body_rate": 0.001, "disturbances.mass_error": 0.1,
             "disturbances.inertia_error": 0.1, "disturbances.com_offset": 0.02,
             "disturbances.wind_force": (0.3, -0.2, 0.0), "disturbances.gust_std": 0.5,
             "quadrotor.motor_time_constant": 0.02}
"""Overrides of the batched recording (see ``config.with_overrides``)."""

EVERY = 5
"""The batched recording keeps every fifth step (the file stays small)."""

if __name__ == "__main__":
    np.savez_compressed(OUT, single=fly(1, 2000), batch=fly(70, 300, **DISTURBED)[EVERY - 1::EVERY])
    print(f"wrote {OUT}")
