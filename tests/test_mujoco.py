"""The simulator against a second one: recorded thrusts replayed open loop in MuJoCo (issue 34).

``tests/mujoco_replay.py`` builds the MuJoCo model from the assembly's physical description
(mass, principal moments, rotor sites, drag torques, motor filters, wind at the centre of mass)
and holds the frame conversion; here both simulators fly the same recorded commands for 5 s.
"""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from tests.mujoco_replay import com_offset, replay_mujoco
from tests.replay import record, replay

STEPS = 500  # 5 s at 100 Hz


def _compare(rec):
    ours = replay(rec, rec.cfg.sim.physics_substeps)
    np.testing.assert_array_equal(ours[-1], rec.x_end)  # the replay is the simulator's step
    positions, rotations = replay_mujoco(rec)
    dp = np.linalg.norm(positions - ours[:, 0:3], axis=-1).max()
    dR = np.abs(rotations.reshape(-1, 9) - ours[:, 6:15]).max()
    return dp, dR


@pytest.mark.slow
def test_paper_8quad_flies_the_same_in_mujoco():
    """The nominal assembly (its inertia on J_x + J_y = J_z, which MuJoCo accepts), no lag,
    no wind: position and attitude agree to 1e-6 over 5 s (measured: 1e-13 m)."""
    dp, dR = _compare(record("paper_8quad", STEPS))
    assert dp <= 1e-6 and dR <= 1e-6, (dp, dR)


@pytest.mark.slow
def test_lag_wind_and_com_offset_fly_the_same_in_mujoco():
    """``hard`` with its offset exactly 2 cm from the centre ("circle"): 20 ms motor lag, mean
    wind and gusts, mass and inertia errors.  MuJoCo integrates the lag as a filter state in its
    RK4 stages, we take its exact response at the stage times; both agree with the continuous
    model to fourth order, and with each other to 1e-6 over 5 s (measured: 1.7e-7 m)."""
    rec = record("hard", STEPS, **{"disturbances.com_offset_mode": "circle"})
    assert np.linalg.norm(com_offset(rec)) == pytest.approx(0.02, abs=1e-12)
    assert rec.body.motor_time_constant > 0 and rec.forces[:, 0].mean() > 0.1  # the mean wind
    dp, dR = _compare(rec)
    assert dp <= 1e-6 and dR <= 1e-6, (dp, dR)
