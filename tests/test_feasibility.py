"""Wrench output spaces (eq. 32) and the closed-loop bounds of Prop. 2 and eqs. (29)-(31)."""

import numpy as np
import pytest
from scipy.optimize import linprog

from cotransport_env.control import allocation
from cotransport_env.physics.geometry import control_mixing, perturb_layout, ring_layout
from cotransport_env.trajectory.feasibility import (
    ClosedLoopParams,
    Robot,
    achievable,
    bias_range,
    box_in_output_spaces,
    check_proposition1,
    closed_loop_wrench_bounds,
    control_to_object,
    in_output_space,
    output_space_margin,
    p_star,
    tracking_error_bounds,
)

J = np.array([0.17, 0.17, 0.34])


@pytest.fixture(params=["x", "+"])
def robot(request):
    d, alpha = perturb_layout(*ring_layout(8, 0.5), 0.05, np.random.default_rng(0))
    return Robot(d[3], alpha[3], layout=request.param)


def random_thrusts(robot, n, seed=0):
    return np.random.default_rng(seed).uniform(0.0, robot.f_max, size=(n, 4))


def test_random_thrusts_are_achievable(robot):
    W = control_mixing(robot.d, robot.alpha, robot.layout, robot.r, robot.c)
    w = random_thrusts(robot, 500) @ W.T
    assert np.all(achievable(w, robot))
    p_min, p_max, feasible = bias_range(w, robot)
    assert np.all(feasible)
    g = w[:, 2] - robot.d * w[:, 0]
    assert np.all((p_min - 1e-9 <= g) & (g <= p_max + 1e-9))


def test_points_outside_the_motor_box_are_not_members(robot):
    W = control_mixing(robot.d, robot.alpha, robot.layout, robot.r, robot.c)
    rng = np.random.default_rng(1)
    f = random_thrusts(robot, 400, seed=1)
    k = rng.integers(0, 4, 400)
    f[np.arange(400), k] = np.where(rng.uniform(size=400) < 0.5, -0.05, robot.f_max + 0.05)
    assert not np.any(achievable(f @ W.T, robot))
    # eq. (32): thrust beyond what four rotors can give, or negative, is never a member
    w = f @ W.T
    w[:, 0] = np.where(rng.uniform(size=400) < 0.5, -0.01, 4 * robot.f_max + 0.01)
    assert not np.any(in_output_space(w, robot))


def test_compensated_band_members(robot):
    W = control_mixing(robot.d, robot.alpha, robot.layout, robot.r, robot.c)
    w = random_thrusts(robot, 500, seed=2) @ W.T
    w[:, 0] = np.clip(w[:, 0], 0.4 * 4 * robot.f_max, 0.6 * 4 * robot.f_max)
    w[:, 1] *= 0.1
    w[:, 3] *= 0.1
    p_min, p_max, feasible = bias_range(w, robot)
    ok = feasible & (p_min < 0) & (p_max > 0)
    assert ok.mean() > 0.5
    ps = p_star(w, robot)
    u = np.random.default_rng(3).uniform(-1, 1, 500)
    inside, outside = w.copy(), w.copy()
    inside[:, 2] = 2 * ps * u
    outside[:, 2] = 2 * ps * np.sign(u) * 1.01 + np.sign(u) * 1e-6
    assert np.all(in_output_space(inside[ok], robot))
    assert not np.any(in_output_space(outside[ok], robot))


def test_p_star_matches_allocation_and_linprog(robot):
    W = control_mixing(robot.d, robot.alpha, robot.layout, robot.r, robot.c)
    w = random_thrusts(robot, 30, seed=4) @ W.T
    res = allocation.allocate(control_to_object(w, robot.alpha), robot.d, robot.alpha,
                              robot.r, robot.c, robot.f_max, layout=robot.layout)
    np.testing.assert_allclose(p_star(w, robot), res.p_star, atol=1e-9)
    for wk, ps in zip(w[:8], p_star(w[:8], robot), strict=True):
        rows = W[[0, 1, 3]]
        gvec = W[2] - robot.d * W[0]
        ends = [linprog(s * gvec, A_eq=rows, b_eq=wk[[0, 1, 3]], bounds=[(0, robot.f_max)] * 4,
                        method="highs") for s in (1.0, -1.0)]
        lo, hi = ends[0].fun, -ends[1].fun
        assert ps == pytest.approx(min(abs(lo), abs(hi)), abs=1e-7)


def test_margin_is_minus_inf_without_band(robot):
    w = np.array([[4 * robot.f_max + 1, 0.0, 0.0, 0.0]])
    assert output_space_margin(w, robot)[0] == -np.inf


def test_box_check_small_and_large():
    d, alpha = ring_layout(8, 0.5)
    fleet = Robot(d, alpha)
    small = box_in_output_spaces(2.3, 2.6, 0.005, fleet)
    assert small.inside and small.sampled_inside and small.inside_per_robot.shape == (8,)
    large = box_in_output_spaces(1.0, 3.5, 0.05, fleet)
    assert not large.inside and not large.sampled_inside
    # sufficient implies necessary
    for eps in (0.002, 0.008, 0.012, 0.02):
        check = box_in_output_spaces(2.0, 2.9, eps, fleet, n_points=100)
        assert check.sampled_inside or not check.inside


def test_tracking_error_bounds_closed_form():
    p = ClosedLoopParams(psi1=0.02, e_p_max=0.1, A1=0.5)
    e = tracking_error_bounds(p, 2.0, J)
    assert e.e_R == pytest.approx(0.2)
    assert e.e_w == pytest.approx(np.sqrt(2 * 15 * 0.02 / 0.17))
    lam = np.linalg.eigvalsh(0.5 * np.array([[4.0, -0.5], [-0.5, 2.0]]))[0]
    assert e.rho == pytest.approx(np.sqrt(4 * 0.01 / (2 * lam)))
    with pytest.raises(ValueError, match="A1"):
        tracking_error_bounds(ClosedLoopParams(A1=3.0), 2.0, J)


def test_closed_loop_bounds_contain_nominal_and_grow_with_errors():
    thrust, jerk, dw = np.array([19.6, 20.0]), np.array([0.1, 0.3]), np.array([0.01, 0.05])
    small = closed_loop_wrench_bounds(ClosedLoopParams(psi1=1e-5, e_p_max=0.01), 2.0, J,
                                      thrust, jerk, dw)
    big = closed_loop_wrench_bounds(ClosedLoopParams(psi1=1e-3, e_p_max=0.1), 2.0, J,
                                    thrust, jerk, dw)
    assert np.all(small.thrust_lo < thrust) and np.all(small.thrust_hi > thrust)
    assert np.all(big.thrust_lo < small.thrust_lo) and np.all(big.torque > small.torque)
    assert np.all(small.torque > 0.17 * dw)


def test_proposition1_conditions():
    ok = check_proposition1(ClosedLoopParams(psi1=1e-3, A1=0.5, A2=0.05), 2.0, J, B=20.0)
    assert ok["psi1"] and ok["A1"] and ok["A2"]
    bad = check_proposition1(ClosedLoopParams(A1=10.0), 2.0, J, B=20.0)
    assert not bad["A1"]
