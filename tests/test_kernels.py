"""The compiled kernels reproduce the NumPy reference implementations."""

import numpy as np
import pytest

from baselines import DistributedWrenchController
from cotransport_env import kernels
from cotransport_env.config import load_config
from cotransport_env.physics.dynamics import BodyParams, RigidState, assembly_mixing, step
from cotransport_env.physics.geometry import perturb_layout, ring_layout
from cotransport_env.physics.so3 import from_euler_zyx
from cotransport_env.sim.simulator import TransportSim

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba not installed")


@pytest.mark.parametrize("lag", [0.0, 0.03])
def test_physics_kernel_equals_numpy_step(lag):
    from cotransport_env.kernels.dynamics import step_kernel

    rng = np.random.default_rng(0)
    B, N = 6, 8
    d, a = perturb_layout(*ring_layout(N, 0.5), 0.05, rng)
    mix = np.stack([assembly_mixing(d, a, "x", 0.14, 0.02, rng.normal(size=2) * 0.02)
                    for _ in range(B)])
    J = np.diag([0.17, 0.2, 0.34]) * rng.uniform(0.9, 1.1, (B, 1, 1))
    body = BodyParams(rng.uniform(1.8, 2.2, B), J, mix, 9.8, 0.9, lag)
    s = RigidState(rng.normal(size=(B, 3)), rng.normal(size=(B, 3)),
                   from_euler_zyx(rng.normal(size=(B, 3)) * 0.5), rng.normal(size=(B, 3)))
    cmd, f0, wind = rng.uniform(0, 0.9, (B, N, 4)), rng.uniform(0, 0.9, (B, N, 4)), rng.normal(
        size=(B, 3))
    ref, thrust_ref = step(s, cmd, f0, body, 0.01, 5, wind)
    x, thrust = s.to_vector().copy(), f0.copy()
    step_kernel(x, cmd, thrust, mix, body.mass, J, np.linalg.inv(J), 9.8, lag, 0.01, 5, wind)
    np.testing.assert_allclose(x, ref.to_vector(), rtol=0, atol=1e-13)
    np.testing.assert_allclose(thrust, thrust_ref, rtol=0, atol=1e-15)


@pytest.mark.parametrize("layout", ["x", "+"])
def test_controller_kernel_equals_numpy_controller(layout):
    """Noisy, perturbed, tilted observations, some with infeasible allocations or NaN."""
    cfg = load_config(**{"quadrotor.rotor_layout": layout, "attachments.perturbation_radius": 0.05,
                         "initial.position_error": 0.1, "initial.attitude_error": 0.05,
                         "noise.position": 0.05, "noise.euler": 0.01, "noise.body_rate": 0.1})
    sim = TransportSim(cfg, 64)
    rngs = [np.random.default_rng(k) for k in range(64)]
    sim.reset(rngs)
    obs = sim.observe(rngs).reshape(-1, 44)
    obs[5, 3] = np.nan
    ctrl = DistributedWrenchController.from_config(cfg)
    ref = ctrl.compute(obs)
    thrusts, fallback = ctrl.thrusts_and_fallback(obs)
    assert 0 < fallback.sum() < len(obs), "the test must exercise both paths"
    np.testing.assert_array_equal(fallback, ref.allocation.fallback)
    np.testing.assert_allclose(thrusts, ref.thrusts, rtol=0, atol=1e-12)
    single, _ = ctrl.thrusts_and_fallback(obs[7])
    np.testing.assert_allclose(single, ref.thrusts[7], rtol=0, atol=1e-12)


def test_engine_backends_fly_the_same_trajectory():
    cfg = load_config("paper_8quad", **{"initial.position_error": 0.1,
                                        "quadrotor.motor_time_constant": 0.02})
    ctrl = DistributedWrenchController.from_config(cfg)
    traj = []
    for backend in ("numpy", "numba"):
        sim = TransportSim(cfg, 2, backend=backend)
        sim.reset([np.random.default_rng(1), np.random.default_rng(2)])
        for _ in range(300):
            sim.step(ctrl.thrusts(sim.observe()))
        traj.append(sim.x.copy())
    np.testing.assert_allclose(traj[0], traj[1], rtol=0, atol=1e-10)


@pytest.mark.parametrize("noisy", [False, True])
def test_sensing_kernels_equal_numpy(noisy):
    over = {"attachments.perturbation_radius": 0.05, "initial.position_error": 0.1,
            "initial.attitude_error": 0.2}
    if noisy:
        over.update({"noise.position": 0.02, "noise.velocity": 0.01, "noise.euler": 0.003,
                     "noise.body_rate": 0.001})
    cfg = load_config(**over)
    out = {}
    for backend in ("numpy", "numba"):
        sim = TransportSim(cfg, 5, backend=backend)
        rngs = [np.random.default_rng(k) for k in range(5)]
        sim.reset(rngs)
        sim.steps[:] = [0, 3, 7, 100, 1999]
        out[backend] = (sim.observe(rngs), *sim.tracking_errors())
    for a, b in zip(out["numpy"], out["numba"], strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


@pytest.mark.parametrize("layout", ["x", "+"])
def test_compiled_allocation_equals_numpy_closed_form(layout):
    from cotransport_env.control.allocation import allocate

    rng = np.random.default_rng(5)
    n = 3000
    w = np.stack([rng.uniform(0.5, 3.5, n), rng.normal(0, 0.1, n), rng.normal(0, 0.1, n),
                  rng.normal(0, 0.01, n)], -1).reshape(30, 100, 4)
    d, a = rng.uniform(0.05, 1.0, (30, 100)), rng.uniform(-np.pi, np.pi, (30, 100))
    w[0, :3, 1] = [np.nan, np.inf, -np.inf]
    ref = allocate(w, d, a, 0.1414, 0.02, 0.9, layout=layout, backend="numpy")
    out = allocate(w, d, a, 0.1414, 0.02, 0.9, layout=layout, backend="numba")
    assert 0 < ref.feasible.mean() < 1
    for name in ("thrusts", "p_min", "p_max", "p_star", "tau_cy_adjusted", "y_torque",
                 "residual"):
        np.testing.assert_allclose(getattr(out, name), getattr(ref, name), rtol=0, atol=1e-12,
                                   err_msg=name)
    np.testing.assert_array_equal(out.feasible, ref.feasible)
    np.testing.assert_array_equal(out.fallback, ref.fallback)


def test_compiled_box_least_squares_equals_the_numpy_enumeration():
    from cotransport_env.control.allocation import box_lsq
    from cotransport_env.kernels.allocation import box_lsq_kernel

    rng = np.random.default_rng(8)
    a, b = rng.normal(size=(500, 4, 4)), 2 * rng.normal(size=(500, 4))
    x = np.empty((500, 4))
    box_lsq_kernel(a, b, 0.9, x)
    np.testing.assert_allclose(x, box_lsq(a, b, 0.9), rtol=0, atol=1e-10)


def test_task_outcome_kernel_equals_numpy():
    """Rewards, terms, terminations and their reasons agree between the backends, including
    environments that crash (ground, tilt, tube) under random thrusts."""
    from cotransport_env.envs.task import TransportTask

    cfg = load_config("paper_robust", **{"env.tube_radius": 0.3, "env.tilt_limit": 0.5})
    results = []
    for backend in ("numpy", "numba"):
        task = TransportTask(cfg, 16, backend=backend)
        task.reset([np.random.default_rng(k) for k in range(16)])
        rng = np.random.default_rng(99)
        steps = []
        for _ in range(80):
            steps.append(task.step(rng.uniform(-1, 1, (16, 8, 4))))
        results.append(steps)
    ended = 0
    for a, b in zip(*results, strict=True):
        np.testing.assert_allclose(a.reward, b.reward, rtol=0, atol=1e-12)
        for k in a.terms:
            np.testing.assert_allclose(a.terms[k], b.terms[k], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(a.terminated, b.terminated)
        np.testing.assert_array_equal(a.reason, b.reason)
        ended += a.terminated.sum()
    assert ended > 0, "the test must see terminations"
