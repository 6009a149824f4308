"""Rigid-body dynamics against closed forms and conservation laws."""

import numpy as np
import pytest

from cotransport_env.physics.dynamics import body_wrench, step
from cotransport_env.physics.geometry import ring_layout
from cotransport_env.physics.so3 import from_euler_zyx
from cotransport_env.physics.state import (
    STATE_DIM,
    STATE_OMEGA,
    STATE_POS,
    STATE_ROT,
    STATE_RZZ,
    STATE_SLICES,
    STATE_VEL,
    BodyParams,
    RigidState,
    assembly_mixing,
)
from tests.replay import record, replay

G = 9.8
J = np.diag([0.17, 0.17, 0.34])


def test_state_names_point_at_the_parts_of_the_state_vector():
    """The named offsets (what code outside ``physics`` reads the state through) against the
    layout ``to_vector`` writes, with every entry distinct."""
    R = from_euler_zyx(np.array([0.3, -0.2, 1.0]))
    h, v, w = np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0]), np.array([7.0, 8.0, 9.0])
    x = RigidState(h, v, R, w).to_vector()
    assert x.shape == (STATE_DIM,)
    for k in range(3):
        assert x[STATE_POS + k] == h[k] and x[STATE_VEL + k] == v[k]
        assert x[STATE_OMEGA + k] == w[k]
        for j in range(3):
            assert x[STATE_ROT + 3 * k + j] == R[k, j]
    assert x[STATE_RZZ] == R[2, 2]
    for name, want in (("position", h), ("velocity", v), ("rotation", R.ravel()),
                       ("omega", w)):
        np.testing.assert_array_equal(x[STATE_SLICES[name]], want)
    back = RigidState.from_vector(x)
    np.testing.assert_array_equal(back.rotation, R)
    np.testing.assert_array_equal(back.omega, w)


def _body(mixing, mass=2.0, inertia=J, lag=0.0):
    batch = mixing.shape[:-3]
    return BodyParams(mass=np.full(batch, mass), inertia=np.broadcast_to(inertia, batch + (3, 3)),
                      mixing=mixing, gravity=G, f_max=0.9, motor_time_constant=lag)


def _rest(batch=()):
    return RigidState(np.zeros(batch + (3,)), np.zeros(batch + (3,)),
                      np.broadcast_to(np.eye(3), batch + (3, 3)).copy(), np.zeros(batch + (3,)))


def _ring_mixing(n=8, layout="x"):
    d, a = ring_layout(n, 0.5)
    return assembly_mixing(d, a, layout, 0.1414, 0.02)


def test_hover_equilibrium_stays_put():
    mix = _ring_mixing()[None]
    body = _body(mix)
    f = np.full((1, 8, 4), 2.0 * G / 32)
    s = _rest((1,))
    for _ in range(500):
        s, _ = step(s, f, f, body, 0.01, 5)
    assert np.abs(s.position).max() < 1e-9  # round-off only
    assert np.abs(s.omega).max() < 1e-9


def test_free_fall_matches_g_t2_over_2():
    body = _body(_ring_mixing()[None])
    s = _rest((1,))
    zero = np.zeros((1, 8, 4))
    for _ in range(100):
        s, _ = step(s, zero, zero, body, 0.01, 5)
    np.testing.assert_allclose(s.position[0], [0, 0, 0.5 * G * 1.0**2], rtol=1e-12)
    np.testing.assert_allclose(s.velocity[0], [0, 0, G], rtol=1e-12)


@pytest.mark.slow
def test_torque_free_tumbling_conserves_momentum_energy_and_orthonormality():
    """Inertial angular momentum R J w and kinetic energy are invariants of eq. (5)-(6)."""
    inertia = np.diag([0.17, 0.25, 0.34])
    body = BodyParams(mass=np.array([2.0]), inertia=inertia[None], mixing=np.zeros((1, 1, 4, 4)),
                      gravity=0.0, f_max=0.9)
    w0 = np.array([[1.0, 2.5, -0.7]])  # near the unstable middle axis: a hard test
    s = RigidState(np.zeros((1, 3)), np.zeros((1, 3)), from_euler_zyx(np.array([[0.3, -0.2, 1]])),
                   w0)
    L0 = s.rotation[0] @ inertia @ w0[0]
    E0 = 0.5 * w0[0] @ inertia @ w0[0]
    zero = np.zeros((1, 1, 4))
    for _ in range(10_000):
        s, _ = step(s, zero, zero, body, 0.002, 1)
    R, w = s.rotation[0], s.omega[0]
    np.testing.assert_allclose(R @ inertia @ w, L0, atol=1e-7)
    np.testing.assert_allclose(0.5 * w @ inertia @ w, E0, rtol=1e-7)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert abs(np.linalg.det(R) - 1) < 1e-9


@pytest.mark.parametrize("layout", ["x", "+"])
def test_eq2_wrench_equals_cross_products(layout):
    """Sum of p_k x F_k over rotors plus drag torques, computed independently of eq. (2)."""
    rng = np.random.default_rng(0)
    d, a = rng.uniform(0.2, 1, 5), rng.uniform(-np.pi, np.pi, 5)
    com = rng.normal(size=2) * 0.05
    r, c = 0.15, 0.02
    f = rng.uniform(0, 0.9, (5, 4))
    w = body_wrench(assembly_mixing(d, a, layout, r, c, com), f)
    arm = {"x": r * np.array([[1, 1], [-1, -1], [1, -1], [-1, 1]]),
           "+": r * np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])}[layout]
    spin = np.array([1, 1, -1, -1])
    tau = np.zeros(3)
    for i in range(5):
        for k in range(4):
            p = np.array([d[i] * np.cos(a[i]) + arm[k, 0] - com[0],
                          d[i] * np.sin(a[i]) + arm[k, 1] - com[1], 0.0])
            tau += np.cross(p, [0, 0, -f[i, k]]) + [0, 0, c * spin[k] * f[i, k]]
    np.testing.assert_allclose(w, np.concatenate([[f.sum()], tau]), atol=1e-12)


def test_batched_equals_scalar():
    rng = np.random.default_rng(1)
    mix = np.stack([_ring_mixing(4), _ring_mixing(4, "+")])
    body = _body(mix, lag=0.03)
    s = RigidState(rng.normal(size=(2, 3)), rng.normal(size=(2, 3)),
                   from_euler_zyx(rng.normal(size=(2, 3)) * 0.3), rng.normal(size=(2, 3)))
    f = rng.uniform(0, 0.9, (2, 4, 4))
    out, thrust = step(s, f, np.zeros_like(f), body, 0.01, 5)
    for b in range(2):
        sb = RigidState(*(x[b:b + 1] for x in (s.position, s.velocity, s.rotation, s.omega)))
        ob, tb = step(sb, f[b:b + 1], np.zeros((1, 4, 4)), _body(mix[b:b + 1], lag=0.03), 0.01, 5)
        np.testing.assert_allclose(ob.to_vector()[0], out.to_vector()[b], atol=1e-14)
        np.testing.assert_allclose(tb[0], thrust[b], atol=1e-14)


def test_motor_lag_is_first_order():
    body = _body(_ring_mixing()[None], lag=0.05)
    f0, cmd = np.zeros((1, 8, 4)), np.full((1, 8, 4), 0.5)
    _, thrust = step(_rest((1,)), cmd, f0, body, 0.01, 5)
    np.testing.assert_allclose(thrust, 0.5 * (1 - np.exp(-0.01 / 0.05)), rtol=1e-12)


def test_lagged_vertical_climb_matches_the_closed_form():
    """From rest, level, every rotor commanded from 0 to c with lag tau: the thrust is
    ``F(t) = F_c (1 - exp(-t / tau))``, so ``v_z = g t - (F_c / m)(t - tau (1 - e))`` and
    ``z = g t^2 / 2 - (F_c / m)(t^2 / 2 - tau t + tau^2 (1 - e))`` with ``e = exp(-t / tau)``.
    What is left is RK4's (Simpson's rule's) error on the exponential, 5e-10 m/s and 1.3e-10 m;
    holding the end-of-substep thrust over the substep misses v by 1.1e-2 m/s and z by 7e-4 m,
    holding the substep mean misses z by 3.7e-6 m."""
    tau, m, dt, periods = 0.05, 2.0, 0.01, 10
    body = _body(_ring_mixing()[None], mass=m, lag=tau)
    cmd = np.full((1, 8, 4), 0.8)
    s, thrust = _rest((1,)), np.zeros((1, 8, 4))
    for _ in range(periods):
        s, thrust = step(s, cmd, thrust, body, dt, 5)
    t, F = periods * dt, 32 * 0.8
    e = np.exp(-t / tau)
    v = G * t - F / m * (t - tau * (1 - e))
    z = G * t**2 / 2 - F / m * (t**2 / 2 - tau * t + tau**2 * (1 - e))
    assert s.velocity[0, 2] == pytest.approx(v, abs=1e-9)
    assert s.position[0, 2] == pytest.approx(z, abs=1e-9)
    np.testing.assert_allclose(thrust, 0.8 * (1 - e), rtol=1e-12)


def test_motor_lag_keeps_the_step_better_than_second_order_on_hard():
    """Issue 34: the recorded commands of a 5 s ``hard`` episode (20 ms lag, wind, gusts,
    CoM offset), replayed open loop: the position drift against 80 substeps per period is at
    most 1e-4 m at the default 5 substeps and falls at least 8x per halving of the substep
    (the exact lag at RK4's stage times gives 16x).  At fourth order the reference's own
    error is 1/256 of the drift at 20 substeps: the ratios against 320 substeps (three times
    the work) agree with these to 0.4 %."""
    rec = record("hard", 500)
    np.testing.assert_array_equal(replay(rec, 5)[-1], rec.x_end)
    ref = replay(rec, 80)[:, STATE_SLICES["position"]]
    drift = [np.linalg.norm(replay(rec, n)[:, STATE_SLICES["position"]] - ref, axis=-1).max()
             for n in (5, 10, 20)]
    assert drift[0] <= 1e-4, drift
    assert drift[0] >= 8 * drift[1] and drift[1] >= 8 * drift[2], drift


def test_state_vector_round_trip():
    rng = np.random.default_rng(2)
    x = np.concatenate([rng.normal(size=6), from_euler_zyx(rng.normal(size=3)).ravel(),
                        rng.normal(size=3)])
    np.testing.assert_array_equal(RigidState.from_vector(x).to_vector(), x)
    with pytest.raises(ValueError, match="18"):
        RigidState.from_vector(np.zeros(17))
