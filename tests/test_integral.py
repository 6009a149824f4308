"""The integral baseline: Policy protocol, decentralised, anti-windup, removes the offset."""

import numpy as np

from baselines import DistributedWrenchController, Policy
from baselines.integral import IntegralGains, IntegralWrenchController
from cotransport_env.config import load_config
from cotransport_env.control.observation import OBS_SLICES
from cotransport_env.rollout import fly
from cotransport_env.sim.simulator import TransportSim


def _obs(cfg, seed=0):
    sim = TransportSim(cfg, 1)
    rng = [np.random.default_rng(seed)]
    sim.reset(rng)
    return sim.observe(rng)[0]  # (N, OBS_DIM)


def test_protocol_and_action_range():
    cfg = load_config("paper_robust")
    pol = IntegralWrenchController.from_config(cfg)
    assert isinstance(pol, Policy)
    a = pol.act(_obs(cfg))
    assert a.shape == (8, 4) and np.all(np.abs(a) <= 1.0)
    pol.reset()
    assert pol.integrals is None


def test_decentralised_rows_do_not_interact():
    cfg = load_config("paper_robust")
    obs = _obs(cfg)
    a, b = IntegralWrenchController.from_config(cfg), IntegralWrenchController.from_config(cfg)
    rng = np.random.default_rng(3)
    att = OBS_SLICES["attachment"]
    peers = obs[1:, att] + rng.normal(0, 0.05, obs[1:, att].shape)  # other robots, fixed
    for _ in range(20):
        other = obs.copy()
        other[1:] += rng.normal(0, 0.05, other[1:].shape)  # peers see something else
        other[1:, att] = peers
        np.testing.assert_array_equal(a.act(obs)[0], b.act(other)[0])


def test_anti_windup_clamp():
    cfg = load_config("paper_8quad")
    g = IntegralGains(kip=2.0, kiR=5.0, force_limit=0.5, torque_limit=0.1)
    pol = IntegralWrenchController.from_config(cfg, g)
    obs = _obs(cfg)
    obs[:, OBS_SLICES["pos_error"]] = [0.3, 0.0, 0.0]
    for _ in range(1000):  # 10 s of a 0.3 m error: unclamped I_p = 3 m s
        pol.act(obs)
    ip, _ = pol.integrals
    np.testing.assert_allclose(ip[:, 0], g.force_limit / g.kip)


def test_matches_controller_when_errors_vanish():
    cfg = load_config("paper_8quad")
    obs = _obs(cfg)
    obs[:, OBS_SLICES["pos_error"]] = 0.0
    ctrl = DistributedWrenchController.from_config(cfg)
    pol = IntegralWrenchController.from_config(cfg)
    ip, iR = pol.thrusts(obs), ctrl.compute(obs).thrusts
    np.testing.assert_allclose(ip, iR, atol=1e-6)  # e_R ~ 0 at the flat attitude


def test_removes_steady_offset_of_perturbed_attachments():
    """paper_robust's 5 cm attachment perturbation, without sensor noise, hovering: the
    controller settles centimetres off, the integral variant removes the offset."""
    cfg = load_config("paper_robust", reference="hover", **{
        "noise.position": 0.0, "noise.velocity": 0.0, "noise.euler": 0.0,
        "noise.body_rate": 0.0})
    steps, tail = 1500, slice(-200, None)  # 15 s, measure the last 2 s
    offsets = {}
    for name, make in (("controller", DistributedWrenchController.from_config),
                       ("integral", IntegralWrenchController.from_config)):
        offsets[name] = [np.mean(fly(cfg, make(cfg).thrusts_and_fallback, seed=s, steps=steps)
                                 .pos_error[tail]) for s in (1, 2)]
    assert min(offsets["controller"]) > 0.01  # the structural offset: centimetres
    assert max(np.array(offsets["integral"]) / np.array(offsets["controller"])) < 0.2


def test_vertical_integral_gain_acts_on_z_alone():
    """``kip_z`` is the z entry of the position integral gain: with the error on one axis the
    controller equals the one whose scalar ``kip`` is that axis's gain, and the clamp is the
    force limit over that gain."""
    cfg = load_config("paper_8quad")
    base = _obs(cfg)

    def run(gains, axis, steps=50):
        pol = IntegralWrenchController.from_config(cfg, gains)
        obs = base.copy()
        obs[:, OBS_SLICES["pos_error"]] = 0.0
        obs[:, OBS_SLICES["pos_error"].start + axis] = 0.02
        for _ in range(steps):
            out = pol.wrench(obs)
        return out, pol.integrals[0]

    split = IntegralGains(kip=2.0, kiR=5.0, kip_z=8.0)
    for axis, same in ((0, IntegralGains(kip=2.0, kiR=5.0)), (2, IntegralGains(kip=8.0, kiR=5.0))):
        np.testing.assert_array_equal(run(split, axis)[0], run(same, axis)[0])
    assert not np.allclose(run(split, 2)[0], run(IntegralGains(kip=2.0, kiR=5.0), 2)[0])
    _, ip = run(IntegralGains(kip=2.0, kiR=5.0, force_limit=0.5, kip_z=8.0), 2, steps=3000)
    np.testing.assert_allclose(ip[:, 2], 0.5 / 8.0)
    np.testing.assert_array_equal(IntegralGains(kip=3.0).position_gains, [3.0, 3.0, 3.0])


def test_policy_files_record_the_vertical_gain_and_older_files_load():
    from baselines.residual import base_from_record, base_record

    g = IntegralGains(kip=2.0, kiR=14.0, force_limit=1.0, torque_limit=0.6, kip_z=8.0)
    assert base_from_record(base_record(g)) == g
    old = base_record(IntegralGains(1.0, 14.0, 1.0, 0.6))
    assert "kip_z" not in old["gains"] and base_from_record(old).kip_z is None
    bad = {"name": "integral", "gains": {"kip": 1.0, "kip_z": 2.0}}
    try:
        base_from_record(bad)
    except ValueError as err:
        assert "kip_z optional" in str(err)
    else:
        raise AssertionError("a record without kiR must be refused")


def test_vertical_gain_fades_back_near_saturation():
    """``kip_z`` applies in full below VERTICAL_GAIN_BAND's start, not at all above its end,
    linearly between, each row by its own nominal hover fraction m g / (4 N f_max)."""
    from baselines.integral import VERTICAL_GAIN_BAND

    lo, hi = VERTICAL_GAIN_BAND
    g = IntegralGains(kip=1.0, kiR=5.0, kip_z=8.0)
    for fraction, expected in ((lo - 0.05, 8.0), (hi + 0.01, 1.0), ((lo + hi) / 2, 4.5)):
        cfg = load_config("paper_8quad")
        m, grav, n = cfg.payload.mass, cfg.payload.gravity, cfg.attachments.num_quadrotors
        f_max = m * grav / (4 * n * fraction)
        cfg = load_config("paper_8quad", **{"quadrotor.f_max": f_max})
        pol = IntegralWrenchController.from_config(cfg, g)
        gains = pol.position_gains(_obs(cfg))
        np.testing.assert_allclose(gains[:, :2], 1.0)
        np.testing.assert_allclose(gains[:, 2], expected, rtol=1e-9)
