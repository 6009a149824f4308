"""Tests against independent truth that a bug made the same way in every copy of an equation
cannot pass: closed forms, conservation laws, a second solver (vertex enumeration and HiGHS),
and the documented termination rules at their exact boundaries.

Written against the public APIs (``se3_wrench``, ``dynamics.derivatives``/``step``,
``allocate``, ``OwnErrorFeatures``, ``termination_flags``) and, where the environment runs a
second (compiled) copy of an equation, through that path too.
"""

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from baselines import DistributedWrenchController
from baselines.features import IP_LIMIT, IR_LIMIT, SCALES, OwnErrorFeatures
from baselines.integral import IntegralWrenchController
from baselines.residual import ResidualPolicy
from cotransport_env.config import load_config
from cotransport_env.control.allocation import allocate
from cotransport_env.control.observation import OBS_DIM, OBS_SLICES
from cotransport_env.control.se3 import Gains, se3_wrench
from cotransport_env.envs.outcome import termination_flags
from cotransport_env.physics.dynamics import derivatives, step
from cotransport_env.physics.geometry import object_mixing
from cotransport_env.physics.so3 import from_euler_zyx
from cotransport_env.physics.state import BodyParams, RigidState
from cotransport_env.sim.simulator import TransportSim

GAINS = Gains(kp=4.0, kv=3.0, kR=2.0, kw=0.7)
J_FULL = np.array([[0.17, 0.012, -0.02], [0.012, 0.25, 0.031], [-0.02, 0.031, 0.34]])  # kg m^2
G = 9.8


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# --------------------------------------------------------------------------- SE(3) torque, eq. (8)
def test_torque_is_the_gyroscopic_term_minus_damping_at_hover_with_a_body_rate():
    """Hover reference (w_des = dw_des = 0), on it (e_p = e_v = 0, R = R_des = I, heading 0):
    eq. (8) reduces to ``tau = -k_w w + w x J w`` and ``f_z = m g``."""
    w = np.array([0.8, -1.3, 0.6])
    zero = np.zeros(3)
    cmd = se3_wrench(zero, zero, np.eye(3), w, zero, zero, zero, np.array([1.0, 0.0]), 2.0,
                     J_FULL, GAINS, G)
    np.testing.assert_allclose(cmd.R_des, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(cmd.e_R, 0.0, atol=1e-15)
    np.testing.assert_allclose(cmd.wrench[0], 2.0 * G, rtol=1e-15)
    np.testing.assert_allclose(cmd.wrench[1:], -GAINS.kw * w + np.cross(w, J_FULL @ w),
                               rtol=1e-13, atol=1e-15)


def _b3(acc, g=G):
    u = g * np.array([0.0, 0.0, 1.0]) - acc
    return u / np.linalg.norm(u)


def test_torque_equals_gyroscopic_term_on_a_turning_reference():
    """A reference with jerk orthogonal to ``u = g e3 - acc`` and zero snap has ``dw_des = 0``
    and ``w_des != 0``.  On it (``R = R_des``, ``w = w_ref``, so ``e_R = e_w = 0``) eq. (8) is
    ``tau = w x J w - J (w x w_ref) = w x J w`` and ``f_z = m |u|``.  ``R_des`` and ``w_des``
    are built here from their definitions, ``w_des`` by central differences of ``b3(t)``."""
    acc = np.array([1.2, -0.7, -0.9])
    u = G * np.array([0.0, 0.0, 1.0]) - acc
    jerk = np.cross(u, [0.3, 1.0, -0.4])  # orthogonal to u
    psi = 0.4
    heading = np.array([np.cos(psi), np.sin(psi)])
    b3 = _b3(acc)
    b2 = np.cross(b3, [heading[0], heading[1], 0.0])
    b2 /= np.linalg.norm(b2)
    R_des = np.stack([np.cross(b2, b3), b2, b3], -1)
    h = 1e-5
    db3 = (_b3(acc + h * jerk) - _b3(acc - h * jerk)) / (2 * h)
    w_des = R_des.T @ np.cross(b3, db3)  # zero body-z rate: w = b3 x db3 in the inertial frame
    assert np.linalg.norm(w_des) > 0.05
    zero = np.zeros(3)
    m = 2.0
    cmd = se3_wrench(zero, zero, R_des, w_des, acc, jerk, zero, heading, m, J_FULL, GAINS, G)
    np.testing.assert_allclose(cmd.R_des, R_des, atol=1e-12)
    np.testing.assert_allclose(cmd.e_R, 0.0, atol=1e-12)
    np.testing.assert_allclose(cmd.e_w, 0.0, atol=1e-8)  # finite-difference error
    np.testing.assert_allclose(cmd.wrench[0], m * np.linalg.norm(u), rtol=1e-13)
    np.testing.assert_allclose(cmd.wrench[1:], np.cross(w_des, J_FULL @ w_des), atol=1e-8)
    # off the desired rate, e_w = w - w_des: tau = -k_w e_w + w x J w - J (w x w_des)
    w = w_des + np.array([0.4, -0.25, 0.3])
    cmd = se3_wrench(zero, zero, R_des, w, acc, jerk, zero, heading, m, J_FULL, GAINS, G)
    np.testing.assert_allclose(cmd.e_w, w - w_des, atol=1e-8)
    np.testing.assert_allclose(cmd.wrench[1:], -GAINS.kw * (w - w_des) + np.cross(w, J_FULL @ w)
                               - J_FULL @ np.cross(w, w_des), atol=1e-8)


# ------------------------------------------------------------------- rigid body, eqs. (5)-(6)
def _body(inertia, batch=(1,)):
    return BodyParams(mass=np.full(batch, 2.0), inertia=np.broadcast_to(inertia, batch + (3, 3)),
                      mixing=np.zeros(batch + (1, 4, 4)), gravity=G, f_max=0.9)


def test_torque_free_derivatives_conserve_momentum_and_energy_exactly():
    """With zero torque, ``d/dt (R J w) = R (hat(w) J w + J dw) = 0`` and
    ``d/dt (w.J w / 2) = w.J dw = 0`` at every state, for a full (non-diagonal) J."""
    rng = np.random.default_rng(0)
    B = 16
    R = from_euler_zyx(rng.uniform(-1, 1, (B, 3)))
    w = rng.normal(0, 2, (B, 3))
    s = RigidState(np.zeros((B, 3)), np.zeros((B, 3)), R, w)
    wrench = np.zeros((B, 4))
    _, _, dR, dw = derivatives(s, wrench, _body(J_FULL, (B,)), np.zeros((B, 3)),
                               np.broadcast_to(np.linalg.inv(J_FULL), (B, 3, 3)))
    L_rate = np.einsum("bij,bj->bi", dR, w @ J_FULL.T) + np.einsum("bij,bj->bi", R, dw @ J_FULL.T)
    np.testing.assert_allclose(L_rate, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("bi,bi->b", w @ J_FULL.T, dw), 0.0, atol=1e-12)
    np.testing.assert_allclose(dR, R @ np.cross(w[:, None, :], -np.eye(3)[None]), atol=1e-15)


def test_simulator_tumbling_conserves_momentum_and_energy():
    """The simulator with zero thrust, a non-symmetric inertia and a fast
    tumble about no principal axis: gravity acts at the centre of mass, so the inertial angular
    momentum ``R J w`` and the rotational energy stay constant (RK4 error only)."""
    cfg = load_config("paper_8quad", **{"payload.inertia": (0.17, 0.25, 0.34),
                                        "sim.max_steps": 200})
    sim = TransportSim(cfg, 1)
    w0 = np.array([1.0, 2.5, -0.7])
    R0 = from_euler_zyx(np.array([0.3, -0.2, 1.0]))
    sim.reset([np.random.default_rng(0)], state=np.concatenate([np.zeros(6), R0.ravel(), w0]))
    J = np.diag(cfg.payload.inertia)
    L0, E0 = R0 @ J @ w0, 0.5 * w0 @ J @ w0
    for _ in range(200):  # 2 s
        sim.step(np.zeros((1, 8, 4)))
    R, w = sim.state.rotation[0], sim.state.omega[0]
    np.testing.assert_allclose(R @ J @ w, L0, atol=1e-6)
    np.testing.assert_allclose(0.5 * w @ J @ w, E0, rtol=1e-7)
    assert np.linalg.norm(w - w0) > 0.1, "the tumble must change w, or this proves nothing"


def test_simulator_free_fall_in_wind_is_uniformly_accelerated():
    """Zero thrust, constant wind F: ``h(t) = h0 + (g e3 + F / m) t^2 / 2`` exactly (RK4 is
    exact for a constant acceleration), whatever the attitude does."""
    F = (0.6, -0.35, 0.2)
    cfg = load_config("paper_8quad", **{"disturbances.wind_force": F, "sim.max_steps": 50})
    sim = TransportSim(cfg, 1)
    sim.reset([np.random.default_rng(0)])
    h0 = sim.state.position[0].copy()
    for _ in range(50):
        sim.step(np.zeros((1, 8, 4)))
    a = G * np.array([0.0, 0.0, 1.0]) + np.array(F) / cfg.payload.mass
    t = 50 * cfg.sim.control_dt
    np.testing.assert_allclose(sim.state.position[0], h0 + 0.5 * a * t**2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sim.state.velocity[0], a * t, rtol=1e-12, atol=1e-12)


def test_simulator_keeps_the_attitude_on_so3_in_a_fast_tumble():
    """A 25 rad/s tumble for 4 s: RK4 alone drifts off SO(3) by ~1e-7; the re-projection after
    every substep keeps ``R^T R = I`` to round-off."""
    cfg = load_config("paper_8quad", **{"payload.inertia": (0.17, 0.25, 0.34),
                                        "sim.max_steps": 400})
    sim = TransportSim(cfg, 1)
    w0 = np.array([14.0, 18.0, -9.0])
    sim.reset([np.random.default_rng(0)], state=np.concatenate([np.zeros(6), np.eye(3).ravel(),
                                                                w0]))
    for _ in range(400):
        sim.step(np.zeros((1, 8, 4)))
    R = sim.state.rotation[0]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-13)


def test_step_tumbling_with_full_inertia_conserves_momentum_and_energy():
    inertia = J_FULL
    body = BodyParams(mass=np.array([2.0]), inertia=inertia[None], mixing=np.zeros((1, 1, 4, 4)),
                      gravity=0.0, f_max=0.9)
    w0 = np.array([[1.0, 2.5, -0.7]])
    s = RigidState(np.zeros((1, 3)), np.zeros((1, 3)), from_euler_zyx(np.array([[0.3, -0.2, 1]])),
                   w0)
    L0, E0 = s.rotation[0] @ inertia @ w0[0], 0.5 * w0[0] @ inertia @ w0[0]
    zero = np.zeros((1, 1, 4))
    for _ in range(1000):
        s, _ = step(s, zero, zero, body, 0.01, 5)
    np.testing.assert_allclose(s.rotation[0] @ inertia @ s.omega[0], L0, atol=1e-8)
    np.testing.assert_allclose(0.5 * s.omega[0] @ inertia @ s.omega[0], E0, rtol=1e-8)


# --------------------------------------------------------------------------- allocation boundary
R_ARM, C_YAW, F_MAX = 0.1414, 0.02, 0.9


def _rows(d, alpha, layout):
    """Rows of problem (14)'s equalities, object frame: ``A f = (f_z, tau_cx, tau_z)``."""
    Gm = object_mixing(np.array(d), np.array(alpha), layout, R_ARM, C_YAW)
    return np.stack([Gm[0], np.cos(alpha) * Gm[1] + np.sin(alpha) * Gm[2], Gm[3]])


def _yaw_range(w0, d, alpha, layout):
    """Exact extremes of the yaw torque ``s`` (N m, replacing ``w0``'s) that keep (14) feasible,
    by enumerating the vertices of ``{(f, s): A f = b(w0) + s e3, 0 <= f <= f_max}`` (two rotors at
    a bound, the rest solved), cross-checked against HiGHS."""
    A = _rows(d, alpha, layout)
    b = np.array([w0[0], np.cos(alpha) * w0[1] + np.sin(alpha) * w0[2], 0.0])
    K = np.hstack([A, -np.array([[0.0], [0.0], [1.0]])])  # unknowns (f, s): A f = b + s e3
    found = []
    for pair in itertools.combinations(range(4), 2):
        free = [j for j in range(5) if j not in pair]
        for vals in itertools.product((0.0, F_MAX), repeat=2):
            rhs = b - K[:, list(pair)] @ np.array(vals)
            try:
                x_free = np.linalg.solve(K[:, free], rhs)
            except np.linalg.LinAlgError:
                continue
            f = np.zeros(5)
            f[list(pair)], f[free] = vals, x_free
            if np.all(f[:4] >= -1e-12) and np.all(f[:4] <= F_MAX + 1e-12):
                found.append(f[4])
    lo, hi = min(found), max(found)
    for sign, want in ((-1.0, hi), (1.0, lo)):
        lp = linprog([0, 0, 0, 0, sign], A_eq=K, b_eq=b, bounds=[(0, F_MAX)] * 4 + [(None, None)],
                     method="highs")
        assert lp.status == 0 and abs(lp.x[4] - want) < 1e-7
    return lo, hi


def _problems(seed, layout):
    rng = np.random.default_rng(seed)
    d, alpha = rng.uniform(0.3, 0.8), rng.uniform(-np.pi, np.pi)
    f0 = rng.uniform(0.2, 0.7, 4)
    w0 = object_mixing(np.array(d), np.array(alpha), layout, R_ARM, C_YAW) @ f0  # feasible
    return w0, d, alpha


@pytest.mark.parametrize("layout", ["x", "+"])
def test_feasibility_at_the_boundary_agrees_with_an_independent_lp(layout):
    """Problems 1e-8 N m (yaw torque) past the boundary of (14) are infeasible, problems 1e-8
    and 1e-11 N m inside it feasible, with thrusts meeting the equalities.  The tolerance
    (``FEASIBILITY_TOL`` = 1e-12 N m on the y-torque interval) promises no more than this:
    within ~1e-11 N m outside the boundary a problem may be called feasible, and then its
    thrusts meet the equality rows to ~1e-11 N m."""
    for seed in range(6):
        w0, d, alpha = _problems(seed, layout)
        A = _rows(d, alpha, layout)
        for edge, out in zip(_yaw_range(w0, d, alpha, layout), (-1.0, 1.0), strict=True):
            for delta, expect in ((1e-8, False), (-1e-8, True), (-1e-11, True), (1e-11, None)):
                w = np.r_[w0[:3], edge + out * delta]
                res = allocate(w, d, alpha, R_ARM, C_YAW, F_MAX, layout=layout)
                where = f"seed {seed}, {'upper' if out > 0 else 'lower'} edge {delta:+.0e}"
                if expect is not None:
                    assert bool(res.feasible) == expect, where
                if res.feasible:
                    b = np.array([w[0], np.cos(alpha) * w[1] + np.sin(alpha) * w[2], w[3]])
                    np.testing.assert_allclose(A @ res.thrusts, b, atol=2e-11, err_msg=where)


# --------------------------------------------------------------------------- integral features
def _constant_obs(cfg, e_p, R):
    """One robot's observation (OBS_DIM,) on the hover reference at heading 0."""
    o = np.zeros(OBS_DIM)
    S = OBS_SLICES
    o[S["pos_error"]], o[S["rotation"]] = e_p, R.ravel()
    o[S["heading"]] = [1.0, 0.0]
    o[S["attachment"]] = [0.5, 1.0, 0.0]
    o[S["mass"]], o[S["num_quadrotors"]] = cfg.payload.mass, 8
    o[S["inertia"]] = list(cfg.payload.inertia) + [0.0, 0.0, 0.0]
    return o


@pytest.mark.parametrize("k", [1, 7, 40, 300])
def test_residual_integral_features_after_k_constant_observations(k):
    """A vertical position error keeps ``R_des = I``, so with ``R = Rx(theta)`` the attitude
    error is ``e_R = (sin theta, 0, 0)`` exactly; after k calls the integral features are
    ``R^T clip(k dt e_p) / 0.1`` and ``clip(k dt e_R) / 0.02`` (clamps 0.5 m s and 0.2 s), and
    ``reset()`` zeroes them (the next call shows one step's worth)."""
    cfg = load_config("paper_8quad")
    dt = cfg.sim.control_dt
    theta = 0.05
    e_p, R = np.array([0.0, 0.0, 0.2]), _rot_x(theta)
    obs = np.stack([_constant_obs(cfg, e_p, R)] * 2)  # two robots, same stream
    feats = OwnErrorFeatures(DistributedWrenchController.from_config(cfg), dt)
    for _ in range(k):
        x = feats(obs)
    I_p = R.T @ np.clip(k * dt * e_p, -IP_LIMIT, IP_LIMIT) / SCALES[2]
    I_R = np.clip(k * dt * np.array([np.sin(theta), 0.0, 0.0]), -IR_LIMIT, IR_LIMIT) / SCALES[5]
    np.testing.assert_allclose(x[:, 6:9], np.broadcast_to(I_p, (2, 3)), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(x[:, 15:18], np.broadcast_to(I_R, (2, 3)), rtol=1e-6, atol=1e-6)
    feats.reset()
    x = feats(obs)
    np.testing.assert_allclose(x[:, 6:9], np.broadcast_to(R.T @ (dt * e_p) / SCALES[2], (2, 3)),
                               rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(x[:, 15:18], np.broadcast_to(
        [dt * np.sin(theta) / SCALES[5], 0, 0], (2, 3)), rtol=1e-6, atol=1e-7)


def test_residual_policy_reset_zeroes_its_integrators_and_masks_rows():
    cfg = load_config("paper_8quad")
    obs = np.stack([_constant_obs(cfg, np.array([0.0, 0.0, 0.2]), _rot_x(0.05))] * 2)

    def actor(x):  # reads the I_p features and the x entry of e_R
        return x[:, 6:10]

    pol, fresh = ResidualPolicy(actor, cfg), ResidualPolicy(actor, cfg)
    for _ in range(20):
        pol.act(obs)
    assert not np.array_equal(pol.act(obs), fresh.act(obs))
    pol.reset(np.array([True, False]))
    a = pol.act(obs)
    fresh.reset()
    np.testing.assert_array_equal(a[0], fresh.act(obs)[0])
    assert not np.array_equal(a[1], a[0])


def test_integral_controller_integrals_after_k_constant_observations():
    cfg = load_config("paper_8quad")
    dt = cfg.sim.control_dt
    theta, e_p = 0.05, np.array([0.0, 0.0, 0.2])
    obs = _constant_obs(cfg, e_p, _rot_x(theta))[None]
    pol = IntegralWrenchController.from_config(cfg)
    g = pol.integral
    for k in (1, 30, 400):
        pol.reset()
        for _ in range(k):
            pol.act(obs)
        ip, iR = pol.integrals
        np.testing.assert_allclose(ip[0], np.clip(k * dt * e_p, -g.force_limit / g.kip,
                                                  g.force_limit / g.kip), atol=1e-15)
        np.testing.assert_allclose(iR[0], np.clip(k * dt * np.array([np.sin(theta), 0, 0]),
                                                  -g.torque_limit / g.kiR, g.torque_limit / g.kiR),
                                   atol=1e-15)


# --------------------------------------------------------------------------- termination rules
def _state(z=-1.0, tilt=0.0):
    x = np.zeros((1, 18))
    x[0, 2] = z
    x[0, 6:15] = _rot_x(tilt).ravel()
    return x


def test_tilt_terminates_strictly_beyond_the_limit():
    """``tilt > tilt_limit`` terminates; equality (R_zz = cos(limit) exactly) does not."""
    cfg = load_config("paper_8quad")
    lim = cfg.env.tilt_limit
    zero = np.zeros((1, 3))
    at = _state(tilt=lim)
    assert at[0, 14] == np.cos(lim)
    assert not termination_flags(cfg, at, zero)["tilt"][0]
    past = at.copy()
    past[0, 14] = np.nextafter(np.cos(lim), -np.inf)
    assert termination_flags(cfg, past, zero)["tilt"][0]
    assert termination_flags(cfg, _state(tilt=lim + 1e-9), zero)["tilt"][0]
    assert not termination_flags(cfg, _state(tilt=lim - 1e-9), zero)["tilt"][0]


def test_ground_terminates_at_the_ground_and_tube_strictly_outside():
    cfg = load_config("paper_8quad", **{"env.ground_z": 0.25, "env.tube_radius": 0.5})
    zero = np.zeros((1, 3))
    flags = lambda x, e=zero: termination_flags(cfg, x, e)  # noqa: E731
    assert flags(_state(z=0.25))["ground"][0], "z = ground_z is on the ground (z down)"
    assert not flags(_state(z=np.nextafter(0.25, -np.inf)))["ground"][0]
    on = np.array([[0.0, 0.5, 0.0]])
    assert np.linalg.norm(on) == 0.5
    assert not flags(_state(), on)["tube"][0], "|e_p| = tube_radius stays inside"
    assert flags(_state(), np.array([[0.0, np.nextafter(0.5, 1.0), 0.0]]))["tube"][0]
    assert not any(v[0] for v in flags(_state()).values())
