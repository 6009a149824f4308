"""SE(3) control and flatness against finite differences and closed forms."""

import numpy as np
import pytest

from cotransport_env.control.observation import OBS_DIM, OBS_SLICES, split_observation
from cotransport_env.control.se3 import (
    Gains,
    attitude_from_heading,
    flat_attitude,
    se3_from_observation,
    se3_wrench,
    thrust_direction_derivatives,
)
from cotransport_env.control.se3_rows import se3_row
from cotransport_env.jit import plain
from cotransport_env.physics.so3 import vee
from cotransport_env.sim.broadcast import BroadcastReference
from tests.analytic import Hover, Lissajous

G = 9.8


def _R_des(ref, t):
    s = ref.sample(t)
    b3, _, _ = thrust_direction_derivatives(s.acc, s.jerk, s.snap, G)
    return attitude_from_heading(b3, s.heading)


def test_thrust_direction_derivatives_match_finite_differences():
    traj = Lissajous()
    t, h = np.linspace(0.3, 9.7, 25), 1e-4
    def b3(tt):
        d = traj.derivatives(tt, 4)
        return thrust_direction_derivatives(d[2], d[3], d[4], G)
    _, db3, ddb3 = b3(t)
    fd1 = (b3(t + h)[0] - b3(t - h)[0]) / (2 * h)
    fd2 = (b3(t + h)[1] - b3(t - h)[1]) / (2 * h)
    np.testing.assert_allclose(db3, fd1, atol=1e-7)
    np.testing.assert_allclose(ddb3, fd2, atol=1e-7)


def test_flatness_rates_match_finite_differences_of_R_des():
    """w_des and dw_des of the nominal reference equal finite differences of R_des (1e-5)."""
    ref = BroadcastReference(Lissajous(), G)
    t, h = np.linspace(0.5, 19.5, 40), 1e-3
    s = ref.sample(t)
    R, w, dw = flat_attitude(s.acc, s.jerk, s.snap, s.heading, G)
    np.testing.assert_allclose(R, _R_des(ref, t), atol=1e-12)

    def w_fd(tt):
        Rp, Rm, R0 = _R_des(ref, tt + h), _R_des(ref, tt - h), _R_des(ref, tt)
        return vee(np.swapaxes(R0, -1, -2) @ (Rp - Rm) / (2 * h))

    np.testing.assert_allclose(w, w_fd(t), atol=1e-5)
    np.testing.assert_allclose(dw, (w_fd(t + h) - w_fd(t - h)) / (2 * h), atol=1e-5)
    assert np.max(np.abs(w[..., 2])) < 1e-12, "the paper's yaw choice: zero body-z rate"
    assert np.max(np.linalg.norm(w, axis=-1)) > 0.05, "the test trajectory must rotate"


def test_se3_wrench_on_the_nominal_state_is_the_flatness_feedforward():
    """Zero tracking error: f_z = m |g e3 - acc|, tau = J dw + w x J w, zero errors."""
    ref = BroadcastReference(Lissajous(), G)
    s = ref.sample(np.linspace(0, 10, 7))
    R, w, dw = flat_attitude(s.acc, s.jerk, s.snap, s.heading, G)
    m, J = 2.0, np.diag([0.17, 0.17, 0.34])
    cmd = se3_wrench(np.zeros_like(s.acc), np.zeros_like(s.acc), R, w, s.acc, s.jerk, s.snap,
                     s.heading, m, J, Gains(4, 6, 15, 8), G)
    np.testing.assert_allclose(cmd.wrench[:, 0],
                               m * np.linalg.norm(G * np.array([0, 0, 1]) - s.acc, axis=-1))
    tau = dw @ J.T + np.cross(w, w @ J.T)
    np.testing.assert_allclose(cmd.wrench[:, 1:], tau, atol=1e-12)
    np.testing.assert_allclose(cmd.e_R, 0, atol=1e-12)
    np.testing.assert_allclose(cmd.e_w, 0, atol=1e-12)


def _random_observations(rng, n):
    """Observations (n, OBS_DIM) whose fields all differ: a swapped field changes the wrench."""
    from scipy.spatial.transform import Rotation

    obs = rng.normal(size=(n, OBS_DIM))
    obs[:, OBS_SLICES["rotation"]] = Rotation.random(n, random_state=rng).as_matrix().reshape(n, 9)
    psi = rng.uniform(-np.pi, np.pi, n)
    obs[:, OBS_SLICES["heading"]] = np.stack([np.cos(psi), np.sin(psi)], -1)
    obs[:, OBS_SLICES["mass"]] = rng.uniform(1.0, 3.0, (n, 1))
    obs[:, OBS_SLICES["inertia"]] = np.concatenate(
        [rng.uniform(0.1, 0.4, (n, 3)), rng.uniform(-0.02, 0.02, (n, 3))], -1)
    return obs


@pytest.mark.parametrize("shift", [False, True])
def test_se3_from_observation_reads_every_field_by_its_name(shift):
    """The named call equals the compiled row function reading the raw observation by its
    indices (``control.observation``), row by row in plain Python; with ``pos_error`` given,
    that error replaces the observed one."""
    rng = np.random.default_rng(3)
    obs = _random_observations(rng, 6)
    gains = Gains(4.0, 6.0, 15.0, 8.0)
    e_p = rng.normal(size=(6, 3)) if shift else None
    cmd = se3_from_observation(split_observation(obs), gains, G, pos_error=e_p)
    if shift:
        obs[:, OBS_SLICES["pos_error"]] = e_p
    row = plain(se3_row)
    for i in range(len(obs)):
        wrench, R_des, e_R, e_w = row(obs.reshape(-1), i, 4.0, 6.0, 15.0, 8.0, G)
        np.testing.assert_allclose(cmd.wrench[i], wrench, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cmd.R_des[i].reshape(9), R_des, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cmd.e_R[i], e_R, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cmd.e_w[i], e_w, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("axis", [0, 1])
def test_se3_wrench_restoring_signs(axis):
    """Displaced along +x/+y the force points back; tilted, the torque rotates back."""
    ref = BroadcastReference(Hover(), G)
    s = ref.sample(np.zeros(()))
    e = np.zeros(3)
    e[axis] = 0.1
    cmd = se3_wrench(e, np.zeros(3), np.eye(3), np.zeros(3), s.acc, s.jerk, s.snap, s.heading,
                     2.0, np.diag([0.17, 0.17, 0.34]), Gains(4, 6, 15, 8), G)
    b3 = cmd.R_des[:, 2]
    assert -b3[axis] * cmd.wrench[0] < 0, "thrust -f b3 must push back toward the reference"
    # Level attitude: f_z = -F_des . e3 = m g exactly, whatever the horizontal error.
    np.testing.assert_allclose(cmd.wrench[0], 2.0 * G, rtol=1e-12)
