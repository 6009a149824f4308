"""The wrench observer (``baselines.observer``) against hand-computed truth: a constant external
force and torque on the payload, the closed-form share of its leak, the team's shares."""

import numpy as np
import pytest

from baselines.observer import (
    NO_INTEGRAL,
    ObserverGains,
    ObserverWrenchController,
    measured_disturbance,
    observer_step,
)
from cotransport_env.config import load_config
from cotransport_env.control.observation import OBS_DIM, split_observation
from cotransport_env.physics.geometry import object_mixing
from cotransport_env.sim.simulator import TransportSim

WIND = (0.3, -0.2, 0.25)  # N, inertial, z down


def _hover(**over):
    """paper_8quad (no noise, the ring) hovering, with a constant wind and a 2 cm CoM offset."""
    return load_config("paper_8quad", **{"reference.name": "hover", "sim.max_steps": 1500,
                                         "disturbances.wind_force": list(WIND),
                                         "disturbances.com_offset": 0.02,
                                         "disturbances.com_offset_mode": "circle"} | over)


def _fly(cfg, policy, steps):
    """Fly one episode of ``cfg``; returns the sim and the true torque (3,) N m (body) that
    the CoM offset adds to the thrusts' torque about the object centre at the last step."""
    sim = TransportSim(cfg, 1)
    rngs = [np.random.default_rng(4)]
    sim.reset(rngs)
    for _ in range(steps):
        sim.step(policy.thrusts(sim.observe(rngs)[0])[None], rngs)
    q = cfg.quadrotor
    ep = sim.episode
    nominal = object_mixing(ep.d[0], ep.alpha[0], q.rotor_layout, q.moment_arm,
                            q.yaw_coefficient)
    f = sim.thrust[0]  # (N, 4) the thrusts of the last step
    true_w = np.einsum("nij,nj->i", ep.body.mixing[0], f)
    return sim, true_w[1:] - np.einsum("nij,nj->i", nominal, f)[1:]


def test_constant_force_and_torque_are_estimated_within_one_percent():
    cfg = _hover()
    policy = ObserverWrenchController.from_config(
        cfg, NO_INTEGRAL, observer=ObserverGains(cutoff_hz=2.0, leak=0.0))
    sim, torque = _fly(cfg, policy, 1500)
    assert np.linalg.norm(torque) > 0.3, "the 2 cm offset under 19.6 N is a 0.39 N m torque"
    truth = np.r_[WIND, torque]
    assert abs(torque[2]) < 1e-12, "an offset in the plane leaves the yaw torque alone"
    d_hat = policy.estimates  # (N, 6), one per robot
    np.testing.assert_allclose(d_hat[:, :5], np.broadcast_to(truth[:5], (len(d_hat), 5)),
                               rtol=0.01)
    np.testing.assert_allclose(d_hat[:, 5], 0.0, atol=1e-3)
    e_p, _ = sim.tracking_errors()
    assert np.linalg.norm(e_p) < 1e-3, "with the estimate subtracted, no steady offset"


def test_the_leak_keeps_its_closed_form_share_of_the_disturbance():
    """With leak ``lam`` the team's estimate settles at ``l / (l + lam dt)`` of ``d``."""
    cfg = _hover()
    g = ObserverGains(cutoff_hz=2.0, leak=2.0)
    policy = ObserverWrenchController.from_config(cfg, NO_INTEGRAL, observer=g)
    _, torque = _fly(cfg, policy, 1500)
    dt = cfg.sim.control_dt
    share = g.gain(dt) / (g.gain(dt) + g.leak * dt)
    assert 0.5 < share < 0.9
    d_hat = policy.estimates.mean(0)
    np.testing.assert_allclose(d_hat[:3], share * np.asarray(WIND), rtol=0.01)
    np.testing.assert_allclose(d_hat[3:5], share * torque[:2], rtol=0.01)


def test_a_constant_measurement_is_reached_at_the_low_pass_rate():
    """``observer_step`` by hand: ``d_k = d_{k-1} + l (r - d_{k-1})`` gives ``r (1 - (1-l)^k)``."""
    r = np.array([1.0, -2.0, 0.5, 0.1, -0.2, 0.01])
    d, l = np.zeros(6), 0.1
    for _ in range(30):
        d = observer_step(d, r, l, 0.0, np.full(6, 10.0))
    np.testing.assert_allclose(d, r * (1 - 0.9 ** 30), rtol=1e-12)
    clipped = observer_step(np.zeros(6), r, 1.0, 0.0, np.full(6, 0.3))
    np.testing.assert_array_equal(clipped, np.clip(r, -0.3, 0.3))


def test_measured_disturbance_of_a_free_fall_step_by_hand():
    """A body in free fall with no thrust and no torque: ``r_F = m (a - g e3)`` is zero when
    ``a = g e3``, and a rate change ``dw`` under no torque is ``J dw + w x J w``."""
    obs0, obs1 = np.zeros(OBS_DIM), np.zeros(OBS_DIM)
    for o in (obs0, obs1):
        o[6:15] = np.eye(3).ravel()
        o[32], o[33:36] = 2.0, (0.17, 0.17, 0.34)
    obs1[3:6] = (0.0, 0.0, 9.8 * 0.01)  # the velocity error grew by g dt: free fall
    obs0[15:18], obs1[15:18] = (0.0, 0.1, 0.0), (0.0, 0.1, 0.02)
    r = measured_disturbance(split_observation(obs0), split_observation(obs1), np.zeros(4),
                             0.01, 9.8)
    np.testing.assert_allclose(r[:3], 0.0, atol=1e-12)
    J, w = np.diag([0.17, 0.17, 0.34]), np.array([0.0, 0.1, 0.01])
    np.testing.assert_allclose(r[3:], J @ np.array([0, 0, 2.0]) + np.cross(w, J @ w))


def test_the_robots_shares_add_up_to_the_teams_correction():
    """On the ring (Assumption 1) the summed rotor wrenches change by exactly the correction:
    thrust by the force estimate along the body z axis, torque by minus the torque estimate."""
    cfg = load_config("paper_8quad")
    sim = TransportSim(cfg, 1)
    rngs = [np.random.default_rng(0)]
    sim.reset(rngs)
    obs = sim.observe(rngs)[0]
    b3 = split_observation(obs)["rotation"][0][:, 2]
    d_hat = np.r_[-0.4 * b3, 0.05, -0.03, 0.004]  # force along b3: the same desired attitude
    q = cfg.quadrotor
    G = object_mixing(sim.episode.d[0], sim.episode.alpha[0], q.rotor_layout, q.moment_arm,
                      q.yaw_coefficient)
    totals = []
    for estimate in (np.zeros(6), d_hat):
        policy = ObserverWrenchController.from_config(cfg, NO_INTEGRAL)
        policy.estimates = np.tile(estimate, (len(obs), 1))
        thrusts, fallback = policy.thrusts_and_fallback(obs)
        assert not fallback.any()
        totals.append(np.einsum("nij,nj->i", G, thrusts))
    change = totals[1] - totals[0]
    np.testing.assert_allclose(change, [-0.4, -0.05, 0.03, -0.004], atol=1e-9)


def test_estimates_are_checked_and_reset_per_row():
    cfg = load_config("paper_robust")
    policy = ObserverWrenchController.from_config(cfg)
    with pytest.raises(ValueError, match=r"estimates must be a finite array \(\.\.\., 6\)"):
        policy.estimates = np.zeros((8, 5))
    with pytest.raises(ValueError, match="ObserverGains.leak"):
        ObserverGains(leak=-1.0)
    sim = TransportSim(cfg, 2)
    rngs = [np.random.default_rng(k) for k in range(2)]
    sim.reset(rngs)
    for _ in range(3):
        sim.step(policy.thrusts(sim.observe(rngs)), rngs)
    mask = np.zeros((2, 8), bool)
    mask[1] = True
    before = policy.estimates
    policy.reset(mask)
    after = policy.estimates
    np.testing.assert_array_equal(after[0], before[0])
    assert not after[1].any() and before[1].any()
    # the reset row's next observation is a new episode's: no previous step, nothing updated
    sim.reset([np.random.default_rng(0), np.random.default_rng(7)])  # row 0: the same robots
    policy.thrusts(sim.observe(rngs))
    assert not policy.estimates[1].any()
    assert np.abs(policy.estimates[0] - after[0]).max() > 1e-6


def test_the_centralised_observer_row_flies_one_estimate_per_environment():
    """``CentralisedReference`` with the observer: one estimate per environment on the fused
    stream; without noise it settles on the constant wind as the decentralised one does."""
    from baselines.centralised import CentralisedReference

    cfg = _hover(**{"disturbances.com_offset": 0.0})
    ref = CentralisedReference.from_config(cfg, integral=False,
                                           observer=ObserverGains(cutoff_hz=2.0, leak=0.0))
    sim = TransportSim(cfg, 2)
    rngs = [np.random.default_rng(k) for k in range(2)]
    sim.reset(rngs)
    ref.bind(sim)
    ref.reset()
    for _ in range(800):
        sim.step(ref.thrusts_and_fallback(sim.observe(rngs))[0], rngs)
    d_hat = ref._pi.estimates
    assert d_hat.shape == (2, 6)
    np.testing.assert_allclose(d_hat[:, :3], np.broadcast_to(WIND, (2, 3)), rtol=0.01)


@pytest.mark.parametrize("seen", [True, False])
def test_observer_and_integrators_together_cancel_the_wind(seen):
    """On an integral base, at rest eq. (7)'s ``k_p e_p`` plus the integrators' force plus the
    estimate is the wind.  Measured against the whole command (``integral_seen``) the estimate
    keeps its closed-form share ``l / (l + lam dt)`` and the integrators take the rest;
    measured without the robot's own integral terms, the integrators take it all in time
    (the estimate decays) and ``e_p`` shrinks as they fill."""
    from baselines.integral import IntegralGains

    cfg = _hover(**{"disturbances.com_offset": 0.0, "sim.max_steps": 3000})
    policy = ObserverWrenchController.from_config(
        cfg, IntegralGains(kip=2.0, force_limit=2.0),
        observer=ObserverGains(cutoff_hz=2.0, leak=2.0, integral_seen=seen))
    sim, _ = _fly(cfg, policy, 3000)
    i_p, _ = policy.integrals
    obs = sim.observe()[0]
    e_p = split_observation(obs)["pos_error"]
    total = policy.estimates[:, :3] + policy.position_gains(obs) * i_p + cfg.gains.kp * e_p
    np.testing.assert_allclose(total, np.broadcast_to(WIND, total.shape), rtol=0.01)
    g = policy.observer
    share = g.gain(cfg.sim.control_dt) / (g.gain(cfg.sim.control_dt) + g.leak * cfg.sim.control_dt)
    if seen:
        np.testing.assert_allclose(policy.estimates[:, :3],
                                   np.broadcast_to(share * np.asarray(WIND), (8, 3)), rtol=0.01)
        assert np.linalg.norm(e_p, axis=-1).max() < 1e-4
    else:
        assert np.abs(policy.estimates[:, :3]).max() < 0.2 * share * np.abs(WIND).max()
        assert np.linalg.norm(e_p, axis=-1).max() < 3e-3, "within 3 mm after 30 s"


def test_measured_disturbance_of_a_turning_body_against_its_exact_motion():
    """A body spinning at 2 rad/s about body x under 20 N of thrust and a constant force
    ``d_F``, following a reference of constant jerk: its velocity change over 10 ms from the
    closed form (``R(t) e3 = (0, -sin wt, cos wt)``, integrated exactly).  ``r_F`` recovers
    ``d_F`` to the trapezoid rule's error ``f (w h)^2 / 12`` (0.7 mN); the end rotation alone
    would be off by ``f w h / 2`` (0.2 N), the end reference acceleration by ``m j h / 2``."""
    from scipy.spatial.transform import Rotation

    m, f, w, h, g = 2.0, 20.0, 2.0, 0.01, 9.8
    d_F = np.array([0.3, -0.2, 0.5])
    a0, jerk = np.array([0.5, -1.0, 0.2]), np.array([10.0, 5.0, -8.0])
    thrust_dv = -f / m * np.array([0.0, -(1 - np.cos(w * h)) / w, np.sin(w * h) / w])
    dv = g * h * np.eye(3)[2] + thrust_dv + d_F * h / m
    dv_ref = a0 * h + 0.5 * jerk * h**2
    obs = np.zeros((2, OBS_DIM))
    obs[:, 32], obs[:, 33:36] = m, (0.17, 0.17, 0.34)
    obs[:, 15:18] = (w, 0.0, 0.0)
    obs[0, 6:15] = np.eye(3).ravel()
    obs[1, 6:15] = Rotation.from_rotvec([w * h, 0, 0]).as_matrix().ravel()
    obs[0, 18:21], obs[1, 18:21] = a0, a0 + jerk * h
    obs[0, 3:6], obs[1, 3:6] = (0.1, 0.0, -0.1), np.array([0.1, 0.0, -0.1]) + dv - dv_ref
    r = measured_disturbance(split_observation(obs[0]), split_observation(obs[1]),
                             np.array([f, 0.0, 0.0, 0.0]), h, g)
    assert np.abs(r[:3] - d_F).max() < 2e-3, r[:3] - d_F
    np.testing.assert_allclose(r[3:], 0.0, atol=1e-12)  # w along a principal axis: no torque


def test_the_yaw_clamp_is_its_own():
    """``limits``: the force clamp per inertial axis, the torque clamp about body x and y,
    the yaw clamp about z; a yaw clamp of 0 keeps the yaw estimate at zero."""
    g = ObserverGains(force_limit=1.5, torque_limit=0.4, yaw_limit=0.0)
    np.testing.assert_array_equal(g.limits, [1.5, 1.5, 1.5, 0.4, 0.4, 0.0])
    d = observer_step(np.zeros(6), np.full(6, 3.0), 0.5, 0.0, g.limits)
    np.testing.assert_array_equal(d, [1.5, 1.5, 1.5, 0.4, 0.4, 0.0])


def test_the_second_tuning_stage_scales_the_first_stages_leak_and_clamp():
    """``train/tune_observer.py``'s second stage: at the first stage's best, the leak times
    0.5, 1 and 2 crossed with the estimate's torque clamp times 0.75, 1 and 1.25; nothing else
    changes."""
    import dataclasses

    from train.tune_observer import CLAMP_FACTORS, LEAK_FACTORS, refinements

    best = ObserverGains(cutoff_hz=3.0, leak=2.0, torque_limit=2.0, integral_seen=False)
    got = refinements(best)
    assert (LEAK_FACTORS, CLAMP_FACTORS) == ((0.5, 1.0, 2.0), (0.75, 1.0, 1.25))
    want = {(lk, t) for lk in (1.0, 2.0, 4.0) for t in (1.5, 2.0, 2.5)}
    assert {(r.leak, r.torque_limit) for r in got} == want and len(got) == 9
    assert all(dataclasses.replace(r, leak=best.leak, torque_limit=2.0) == best for r in got)


def test_the_integral_terms_not_seen_are_taken_out_of_the_measurement():
    """``integral_seen`` False measures the estimate against the command without the robot's
    own integral terms: after two calls from zero, the two settings' estimates differ by
    exactly ``l (k_ip I_p, k_iR I_R)``, the integrators after the first call computed here
    (``I_p = e_p dt``; ``I_R = e_R dt`` of eq. (9) at the shifted error ``e_p + k_ip / k_p
    I_p``, from ``se3_wrench``)."""
    from baselines.integral import IntegralGains
    from cotransport_env.control.se3 import se3_wrench

    cfg = load_config("paper_8quad")
    sim = TransportSim(cfg, 1)
    rngs = [np.random.default_rng(0)]
    sim.reset(rngs)
    obs0 = sim.observe(rngs)[0].copy()
    obs0[:, 0:3] = (0.05, -0.03, 0.02)  # a position error, so that the integrators move
    obs1 = obs0.copy()
    obs1[:, 3:6] += (0.01, 0.02, -0.01)
    integral = IntegralGains(kip=3.0, kiR=2.0, force_limit=10.0, torque_limit=10.0)
    wide = dict(force_limit=100.0, torque_limit=100.0, yaw_limit=100.0)
    est = {}
    for seen in (True, False):
        policy = ObserverWrenchController.from_config(
            cfg, integral, observer=ObserverGains(integral_seen=seen, **wide))
        policy.wrench(obs0)
        policy.wrench(obs1)
        est[seen] = policy.estimates
    dt = cfg.sim.control_dt
    o = split_observation(obs0)
    i_p = o["pos_error"] * dt
    c = policy.base
    cmd = se3_wrench(o["pos_error"] + 3.0 / c.gains.kp * i_p, o["vel_error"], o["rotation"],
                     o["omega"], o["ref_acc"], o["ref_jerk"], o["ref_snap"], o["heading"],
                     o["mass"], o["inertia"], c.gains, c.gravity)
    i_R = cmd.e_R * dt
    assert np.abs(i_R).max() > 1e-6
    l = ObserverGains().gain(dt)
    np.testing.assert_allclose(est[True] - est[False], l * np.c_[3.0 * i_p, 2.0 * i_R],
                               rtol=1e-9, atol=1e-15)
