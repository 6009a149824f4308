"""Recorded episodes replayed open loop: the thrust commands and external forces of one
closed-loop episode, flown again by the rigid-body step alone (or by a second simulator)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cotransport_env.config import load_config
from cotransport_env.config.schema import Config
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.physics.dynamics import step
from cotransport_env.physics.state import BodyParams, RigidState
from cotransport_env.sim.simulator import TransportSim


@dataclass(frozen=True)
class Recording:
    """One environment's episode under the paper's controller (inertial frame z down).

    Attributes:
        cfg: the scenario.
        x0: (18,) true initial state (``RigidState.to_vector``).
        thrust0: (N, 4) N, rotor thrusts at reset.
        body: the true parameters drawn at reset, batch shape (1,).
        d, alpha: (N,) m and rad, the true attachment points (object frame).
        commands: (T, N, 4) N, saturated thrust commands of every control period.
        forces: (T, 3) N, inertial, wind plus gust held over every period.
        x_end: (18,) the simulator's state after the T periods.
    """

    cfg: Config
    x0: np.ndarray
    thrust0: np.ndarray
    body: BodyParams
    d: np.ndarray
    alpha: np.ndarray
    commands: np.ndarray
    forces: np.ndarray
    x_end: np.ndarray


def record(scenario: str, steps: int, seed: int = 0, **overrides: object) -> Recording:
    """Fly ``steps`` control periods of ``scenario`` with the distributed controller."""
    cfg = load_config(scenario, **overrides)
    sim = TransportSim(cfg, 1)
    rngs = [np.random.default_rng(seed)]
    sim.reset(rngs)
    ctrl = DistributedWrenchController.from_config(cfg)
    x0, thrust0, b = sim.x[0].copy(), sim.thrust[0].copy(), sim.body
    body = BodyParams(b.mass.copy(), b.inertia.copy(), b.mixing.copy(), b.gravity, b.f_max,
                      b.motor_time_constant)
    wind = np.asarray(cfg.disturbances.wind_force, float)
    commands, forces = [], []
    for _ in range(steps):
        thrusts = ctrl.thrusts_and_fallback(sim.observe(rngs))[0]
        commands.append(np.clip(thrusts[0], 0.0, cfg.quadrotor.f_max))
        forces.append(wind + sim.data.gust[0])
        sim.step(thrusts, rngs)
    return Recording(cfg, x0, thrust0, body, sim.data.d[0].copy(), sim.data.alpha[0].copy(),
                     np.array(commands), np.array(forces), sim.x[0].copy())


def replay(rec: Recording, substeps: int) -> np.ndarray:
    """States (T + 1, 18) of the recorded commands flown open loop by
    :func:`~cotransport_env.physics.dynamics.step` with ``substeps`` RK4 steps per period."""
    state, thrust = RigidState.from_vector(rec.x0[None]), rec.thrust0[None]
    out = [rec.x0]
    for cmd, force in zip(rec.commands, rec.forces, strict=True):
        state, thrust = step(state, cmd[None], thrust, rec.body, rec.cfg.sim.control_dt,
                             substeps, force[None])
        out.append(state.to_vector()[0])
    return np.array(out)
