"""The simulator's sensing and disturbances against independent truth: every observation field
recomputed from the true state and the trajectory itself, and the gust process against the
closed-form statistics of a first-order Gauss-Markov process."""

import numpy as np
import pytest
from scipy import stats

from cotransport_env.config import load_config
from cotransport_env.control.observation import split_observation
from cotransport_env.envs.task import TransportTask
from cotransport_env.sim.episodes import draw_inertia
from cotransport_env.sim.record import CHUNK_ENVS, PARALLEL_MIN_ENVS
from cotransport_env.sim.simulator import TransportSim


def test_noiseless_observation_fields_equal_the_state_and_the_reference():
    cfg = load_config("paper_robust", **{"noise.position": 0.0, "noise.velocity": 0.0,
                                         "noise.euler": 0.0, "noise.body_rate": 0.0})
    sim = TransportSim(cfg, 3)
    rngs = [np.random.default_rng(k) for k in range(3)]
    sim.reset(rngs)
    for _ in range(37):
        sim.step(np.full((3, sim.num_robots, 4), 0.6), rngs)
    o = split_observation(sim.observe(rngs))
    t = sim.time[0]
    d = sim.reference.trajectory.derivatives(np.asarray(t), 4)[..., :3]
    x = sim.x
    np.testing.assert_allclose(o["pos_error"], np.broadcast_to(x[:, None, 0:3] - d[0],
                                                               o["pos_error"].shape), atol=1e-12)
    np.testing.assert_allclose(o["vel_error"], np.broadcast_to(x[:, None, 3:6] - d[1],
                                                               o["vel_error"].shape), atol=1e-12)
    for name, k in (("ref_acc", 2), ("ref_jerk", 3), ("ref_snap", 4)):
        np.testing.assert_allclose(o[name], np.broadcast_to(d[k], o[name].shape), atol=1e-9)
    np.testing.assert_allclose(o["rotation"], np.broadcast_to(
        x[:, None, 6:15].reshape(3, 1, 3, 3), o["rotation"].shape), atol=0)
    np.testing.assert_allclose(o["omega"], np.broadcast_to(x[:, None, 15:18], o["omega"].shape))
    d_true, a_true = sim.data.d, sim.data.alpha  # each robot's own, perturbed attachment
    np.testing.assert_allclose(o["attachment"][..., 0], d_true)
    np.testing.assert_allclose(o["attachment"][..., 1], np.cos(a_true), atol=1e-15)
    np.testing.assert_allclose(o["attachment"][..., 2], np.sin(a_true), atol=1e-15)
    np.testing.assert_allclose(o["last_thrust"], sim.thrust)
    assert (o["num_quadrotors"] == sim.num_robots).all()
    np.testing.assert_allclose(o["mass"], cfg.payload.mass)


def test_gusts_have_the_stationary_std_and_the_autocorrelation_of_their_time_constant():
    sigma, tau = 0.3, 0.5
    cfg = load_config("paper_8quad", **{"disturbances.gust_std": sigma,
                                        "disturbances.gust_time_constant": tau})
    B, steps = 4000, 60
    sim = TransportSim(cfg, B)
    rngs = [np.random.default_rng(10_000 + k) for k in range(B)]
    sim.reset(rngs)
    hover = np.full((B, sim.num_robots, 4), cfg.payload.mass * 9.8 / (4 * sim.num_robots))
    g = [sim.data.gust.copy()]
    for _ in range(steps):
        sim.step(hover, rngs)
        g.append(sim.data.gust.copy())
    g = np.array(g)  # (steps + 1, B, 3); drawn from the stationary law at reset
    a = np.exp(-cfg.sim.control_dt / tau)
    std = g.std(axis=1).mean(axis=0)  # per axis, averaged over time
    np.testing.assert_allclose(std, sigma, rtol=0.05)
    lag = 10
    rho = np.mean(g[lag:] * g[:-lag]) / np.mean(g * g)
    assert abs(rho - a ** lag) < 0.03, (rho, a ** lag)


def _flat_disc_uz_cdf(z):
    """CDF of ``u_z`` for the flat nominal disc with ``error <= 1/2``: u uniform on the cube
    conditioned on ``u_x + u_y >= 2 u_z``, density ``P(u_x + u_y >= 2 z)``
    (``draw_inertia``'s docstring)."""
    z = np.asarray(z)
    return np.where(z < 0, (z + 1) - (z + 1) ** 3 / 6, 1 - (1 - z) ** 3 / 6)


def test_drawn_inertias_can_exist_and_follow_the_conditioned_uniform_law():
    """Issue 34: 2000 ``hard`` draws around the flat disc (0.17, 0.17, 0.34), +-10 %: every one
    obeys the triangle inequalities (independent draws broke ``J_x + J_y >= J_z`` in 1019 of
    2000), ``u_z`` follows the closed-form law of the conditioned uniform (KS), and ``u_x``,
    ``u_y`` have its mean 1/6."""
    cfg = load_config("hard")
    B = 2000
    sim = TransportSim(cfg, B)
    sim.reset([np.random.default_rng(40_000 + k) for k in range(B)])
    J = np.diagonal(sim.data.inertia, axis1=1, axis2=2)
    assert (J[:, 0] + J[:, 1] >= J[:, 2]).all()
    assert (J[:, 1] + J[:, 2] >= J[:, 0]).all() and (J[:, 2] + J[:, 0] >= J[:, 1]).all()
    u = (J / np.asarray(cfg.payload.inertia) - 1) / cfg.disturbances.inertia_error
    assert np.abs(u).max() <= 1 + 1e-12
    assert stats.kstest(u[:, 2], _flat_disc_uz_cdf).pvalue > 1e-3
    np.testing.assert_allclose(u[:, :2].mean(axis=0), 1 / 6, atol=0.05)  # std of a mean 0.012
    np.testing.assert_allclose(np.linalg.inv(sim.data.inertia), sim.data.inertia_inv)


def test_inertia_draws_give_up_after_their_budget_with_the_fields_named():
    """Near a rod (J_x ~ 0) with a +-90 % error almost no draw can exist (|J_y - J_z| <= J_x):
    the draw stops after ``MAX_INERTIA_DRAWS`` with an error naming both fields."""
    with pytest.raises(ValueError, match="disturbances.inertia_error.*payload.inertia"):
        draw_inertia((1e-6, 1.0, 1.0), 0.9, np.random.default_rng(0))
    J = draw_inertia((0.17, 0.17, 0.34), 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(J, (0.17, 0.17, 0.34))  # the flat disc itself can exist


def test_simulator_methods_give_the_same_environments_serially_and_in_parallel():
    """B = 2 runs the serial loops, B = 100 the parallel ones (``PARALLEL_MIN_ENVS``); the first
    two environments, with the same generators, must agree exactly."""
    cfg = load_config("hard")
    out = {}
    for B in (2, 100):
        sim = TransportSim(cfg, B)
        rngs = [np.random.default_rng(k) for k in range(B)]
        sim.reset(rngs)
        for _ in range(20):
            sim.step(np.full((B, sim.num_robots, 4), 0.6), rngs)
        out[B] = (sim.x[:2].copy(), sim.data.gust[:2].copy(), sim.steps[:2].copy(),
                  sim.observe(rngs)[:2], sim.tracking_errors()[0][:2])
    for serial, parallel in zip(out[2], out[100], strict=True):
        np.testing.assert_array_equal(serial, parallel)


@pytest.mark.parametrize("mode", ["residual", "thrust"])
def test_task_step_gives_each_environment_the_same_alone_and_in_a_parallel_batch(mode):
    """The fused task step at B = 100 (parallel, chunks of ``CHUNK_ENVS``, the last one
    partial) against each of three environments flown alone (B = 1, serial) with the same
    generators and actions: the first, one inside a later chunk and the last must agree bit
    for bit in every output, with sensor noise, gusts and random actions (``hard``)."""
    B, picks, steps = 100, (0, CHUNK_ENVS + 1, 99), 25
    assert B >= PARALLEL_MIN_ENVS and B % CHUNK_ENVS
    cfg = load_config("hard", action_mode=mode, max_steps=20)  # truncations and resets too

    def fly(ids):
        task = TransportTask(cfg, len(ids))
        task.reset([np.random.default_rng(k) for k in ids])
        acts = [np.random.default_rng(1000 + k) for k in ids]
        rows = []
        for _ in range(steps):
            a = np.stack([r.uniform(-1, 1, (task.num_robots, 4)) for r in acts])
            res = task.step(a)
            rows.append((res.obs, res.reward, np.stack(list(res.terms.values())), res.thrust,
                         res.e_p, res.e_R, res.terminated, res.truncated, res.reason,
                         res.feasible))
            ended = np.flatnonzero(res.terminated | res.truncated)
            if len(ended):
                task.reset([task.rngs[m] for m in ended], ended)
        return rows

    batch = fly(range(B))
    for k in picks:
        for t, (alone, inside) in enumerate(zip(fly([k]), batch, strict=True)):
            for name, x, y in zip(("obs", "reward", "terms", "thrust", "e_p", "e_R",
                                   "terminated", "truncated", "reason", "feasible"),
                                  alone, inside, strict=True):
                if x is None:
                    assert y is None
                    continue
                x, y = (x[:, 0], y[:, k]) if name == "terms" else (x[0], y[k])
                np.testing.assert_array_equal(x, y, err_msg=f"env {k}, step {t}, {name}")


def test_sensor_noise_has_the_configured_standard_deviation_per_field():
    cfg = load_config("paper_robust")  # noise: position 0.02 m, velocity 0.01 m/s, ...
    nz, B = cfg.noise, 400
    sim = TransportSim(cfg, B)
    rngs = [np.random.default_rng(20_000 + k) for k in range(B)]
    sim.reset(rngs)
    o = split_observation(sim.observe(rngs))  # B x N robots, each with its own draw
    x = sim.x[:, None]
    truth = {"pos_error": o["pos_error"] - (x[..., 0:3] - sim.reference_now().position[:, None]),
             "vel_error": o["vel_error"] - (x[..., 3:6] - sim.reference_now().velocity[:, None]),
             "omega": o["omega"] - x[..., 15:18]}
    for name, std in (("pos_error", nz.position), ("vel_error", nz.velocity),
                      ("omega", nz.body_rate)):
        np.testing.assert_allclose(truth[name].std(), std, rtol=0.05, err_msg=name)
    R_true = x[..., 6:15].reshape(B, 1, 3, 3)
    angle = np.arccos(np.clip((np.trace(np.swapaxes(R_true, -1, -2) @ o["rotation"],
                                        axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    # three independent N(0, s^2) Euler increments at small tilt: E[angle^2] ~= 3 s^2
    np.testing.assert_allclose(np.sqrt(np.mean(angle ** 2)), np.sqrt(3) * nz.euler, rtol=0.1)


def test_reward_terms_equal_their_formulas():
    """Each reward term of ``envs.outcome``'s formula, recomputed by hand for random errors and
    thrusts (the effort term is a penalty: never positive)."""
    from cotransport_env.config.schema import hover_thrust
    from cotransport_env.envs.outcome import outcome

    cfg = load_config("paper_robust")
    e, rng, B, N = cfg.env, np.random.default_rng(3), 16, cfg.attachments.num_quadrotors
    x = np.zeros((B, 18))
    x[:, 2], x[:, 6:15] = -1.0, np.eye(3).ravel()
    e_p, e_R = rng.normal(0, 0.05, (B, 3)), rng.normal(0, 0.01, (B, 3))
    f = rng.uniform(0, cfg.quadrotor.f_max, (B, N, 4))
    flags, terms, reward = outcome(cfg, x, e_p, e_R, f)
    assert not any(v.any() for v in flags.values())
    effort = np.mean(((f - hover_thrust(cfg)) / cfg.quadrotor.f_max) ** 2, axis=(1, 2))
    np.testing.assert_allclose(terms["effort"], -e.effort_weight * effort, rtol=1e-12)
    np.testing.assert_allclose(terms["position"], -e.position_weight * np.linalg.norm(e_p, axis=1))
    np.testing.assert_allclose(terms["attitude"], -e.attitude_weight * np.linalg.norm(e_R, axis=1))
    np.testing.assert_allclose(terms["alive"], e.alive_bonus)
    np.testing.assert_allclose(reward, sum(terms.values()), rtol=1e-12)


def test_the_reference_row_puts_each_part_where_its_name_says():
    """``ReferenceSample.row`` writes, and ``from_row`` and the observation read, each part of
    the packed reference at its named slice (``REF_ROW_SLICES``), against the trajectory's own
    derivatives."""
    from cotransport_env.control.observation import REF_ROW, REF_ROW_SLICES
    from cotransport_env.sim.broadcast import ReferenceSample

    rng = np.random.default_rng(5)
    psi = rng.uniform(-np.pi, np.pi, 4)
    parts = {name: rng.normal(size=(4, 3)) for name in ("position", "velocity", "acc", "jerk",
                                                        "snap")}
    parts["heading"] = np.stack([np.cos(psi), np.sin(psi)], -1)
    row = ReferenceSample(**parts, yaw=psi).row()
    assert row.shape == (4, REF_ROW) and REF_ROW == 17
    back = ReferenceSample.from_row(row)
    for name, s in REF_ROW_SLICES.items():
        np.testing.assert_array_equal(row[:, s], parts[name], err_msg=name)
        np.testing.assert_array_equal(getattr(back, name), parts[name], err_msg=name)
    np.testing.assert_allclose(back.yaw, psi, rtol=0, atol=1e-12)

    cfg = load_config("paper_8quad")  # no sensor noise
    sim = TransportSim(cfg, 2)
    sim.reset([np.random.default_rng(k) for k in range(2)])
    for _ in range(150):  # hover open loop while the reference moves away
        sim.step(np.full((2, sim.num_robots, 4), cfg.payload.mass * cfg.payload.gravity
                         / (4 * sim.num_robots)))
    t = sim.time
    d = sim.reference.trajectory.derivatives(np.asarray(t, float), 4)[..., :3]  # (5, B, 3)
    now = sim.reference_now()
    for k, name in enumerate(("position", "velocity", "acc", "jerk", "snap")):
        np.testing.assert_allclose(getattr(now, name), d[k], rtol=1e-12, atol=1e-12,
                                   err_msg=name)
    e_p, e_R = sim.tracking_errors()
    np.testing.assert_allclose(e_p, sim.x[:, 0:3] - d[0], atol=1e-12)
    from cotransport_env.control.se3 import attitude_error

    m, g = cfg.payload.mass, cfg.payload.gravity  # eq. (7) by hand, then eq. (9)
    F = -sim.gains.kp * e_p - sim.gains.kv * (sim.x[:, 3:6] - d[1]) + m * d[2]
    F[:, 2] -= m * g
    heading = sim.reference.sample(np.asarray(t, float)).heading
    _, want = attitude_error(F, heading, sim.x[:, 6:15].reshape(-1, 3, 3))
    np.testing.assert_allclose(e_R, want, rtol=1e-9, atol=1e-12)
    o = split_observation(sim.observe(None))
    x = sim.x[:, None]
    assert np.all(np.abs(d[:, :, :2]) > 1e-4), d  # every part moves (none is mistaken for another)
    for name, k, part in (("pos_error", 0, slice(0, 3)), ("vel_error", 1, slice(3, 6))):
        np.testing.assert_allclose(o[name], np.broadcast_to(x[..., part] - d[k][:, None],
                                                            o[name].shape), atol=1e-12)
    for k, name in ((2, "ref_acc"), (3, "ref_jerk"), (4, "ref_snap")):
        np.testing.assert_allclose(o[name], np.broadcast_to(d[k][:, None], o[name].shape),
                                   atol=1e-12, err_msg=name)
    np.testing.assert_allclose(o["heading"], np.broadcast_to(now.heading[:, None],
                                                             o["heading"].shape), atol=1e-12)
