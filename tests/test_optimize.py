"""Algorithm 1 (eq. 35) and the flatness quantities it constrains."""

import numpy as np
import pytest

from cotransport_env.feasibility import ClosedLoopParams, closed_loop_wrench_bounds
from cotransport_env.trajectory import (
    CLUTTERED_DURATIONS,
    CLUTTERED_WAYPOINTS,
    FIG5_DURATIONS,
    FIG5_HANDPICKED_DURATIONS,
    FIG5_WAYPOINTS,
    WrenchBox,
    fig5_box,
    min_snap,
    nominal_wrench,
    optimize_durations,
    sample_times,
    violation,
    waypoint_course,
)
from cotransport_env.trajectory.flatness import body_frames

M, J, G = 2.0, np.array([0.17, 0.17, 0.34]), 9.8


def test_flatness_rates_match_finite_differences():
    traj = waypoint_course("fig5", FIG5_HANDPICKED_DURATIONS)
    t = np.linspace(0.5, traj.duration - 0.5, 4001)
    nom = nominal_wrench(traj, t, M, J, G)
    dt = t[1] - t[0]
    db3 = np.gradient(nom.b3, dt, axis=0)
    np.testing.assert_allclose(np.cross(nom.b3, db3)[5:-5], nom.omega[5:-5], atol=1e-5)
    np.testing.assert_allclose(np.gradient(nom.omega, dt, axis=0)[5:-5], nom.omega_dot[5:-5],
                               atol=1e-5)
    np.testing.assert_allclose(nom.thrust, M * np.linalg.norm(G * np.eye(3)[2] - nom.acc, axis=1))
    # zero body-z rate along the yaw-integrated frame: R^T dR = hat(w_B), w_B(z) = 0
    R = body_frames(traj, t, G)
    skew = np.einsum("nji,njk->nik", R, np.gradient(R, dt, axis=0))
    np.testing.assert_allclose(skew[5:-5, 0, 1], 0.0, atol=1e-5)
    wb = np.einsum("nji,nj->ni", R, nom.omega)
    np.testing.assert_allclose(skew[5:-5, 2, 1], wb[5:-5, 0], atol=1e-5)


def test_non_isotropic_inertia_integrates_yaw():
    traj = waypoint_course("fig5", FIG5_HANDPICKED_DURATIONS)
    t = sample_times(traj, 200)
    iso = nominal_wrench(traj, t, M, J, G)
    near = nominal_wrench(traj, t, M, np.diag([0.17, 0.17 * (1 + 1e-4), 0.34]), G)
    np.testing.assert_allclose(np.linalg.norm(near.torque, axis=1),
                               np.linalg.norm(iso.torque, axis=1), rtol=1e-3, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(iso.torque, axis=1),
                               0.17 * np.linalg.norm(iso.omega_dot, axis=1))


def test_handpicked_times_violate_and_stored_times_satisfy():
    box = fig5_box(M, G)
    hand = violation(min_snap(FIG5_WAYPOINTS, FIG5_HANDPICKED_DURATIONS), box, M, J, G)
    assert hand.max() > 0
    for W, T in ((FIG5_WAYPOINTS, FIG5_DURATIONS), (CLUTTERED_WAYPOINTS, CLUTTERED_DURATIONS)):
        assert violation(min_snap(W, T), box, M, J, G).max() <= 0


def test_algorithm1_on_reproduction_waypoints():
    t_max = 10.0
    res = optimize_durations(FIG5_WAYPOINTS, mass=M, inertia=J, gravity=G, t_max=t_max,
                             progress=False)
    assert res.success and res.penalty == 0.0
    assert res.total_time < len(FIG5_DURATIONS) * t_max == res.initial_total_time
    assert res.history and res.nfev > 0 and res.status in ("converged", "max_outer")
    traj = res.trajectory
    np.testing.assert_allclose(traj.durations, res.durations)
    nom = nominal_wrench(traj, sample_times(traj, 64), M, J, G)
    box = fig5_box(M, G)
    assert np.all((nom.thrust >= box.f_lo) & (nom.thrust <= box.f_hi))
    assert np.all(np.linalg.norm(nom.torque, axis=1) <= box.tau_max)
    # denser sampling than the optimiser's: at most a hair over the bound
    dense = nominal_wrench(traj, sample_times(traj, 1000), M, J, G)
    assert np.max(np.abs(dense.thrust - M * G)) <= 0.5 * (1 + 1e-2)
    assert np.max(np.linalg.norm(dense.torque, axis=1)) <= 0.01 * (1 + 1e-2)


def test_anytime_budget_returns_a_result():
    res = optimize_durations(FIG5_WAYPOINTS, max_outer=1, progress=False)
    assert res is not None and res.nit == 1 and res.status in ("max_outer", "converged")
    assert res.penalty == 0.0  # restored or best feasible
    res = optimize_durations(FIG5_WAYPOINTS, max_seconds=0.0, progress=False)
    assert res.status == "max_seconds" and res.nit == 1 and not res.converged
    assert res.total_time <= res.initial_total_time


def test_closed_loop_mode():
    params = ClosedLoopParams(psi1=1e-7, e_p_max=0.01)
    box = WrenchBox(16.0, 23.2, 0.08)  # 8 robots x the per-robot box of test_feasibility
    res = optimize_durations(FIG5_WAYPOINTS, box=box, mode="closed_loop", closed_loop=params,
                             t_max=10.0, max_outer=4, progress=False)
    assert res.penalty == 0.0 and res.total_time < res.initial_total_time
    traj = res.trajectory
    nom = nominal_wrench(traj, sample_times(traj, 64), M, J, G)
    cl = closed_loop_wrench_bounds(params, M, J, nom.thrust, nom.jerk, nom.omega_dot)
    assert np.all(cl.thrust_lo >= box.f_lo) and np.all(cl.thrust_hi <= box.f_hi)
    assert np.all(cl.torque <= box.tau_max)


def test_bad_arguments():
    with pytest.raises(ValueError, match="t_min"):
        optimize_durations(FIG5_WAYPOINTS, t_min=0.0, progress=False)
    with pytest.raises(ValueError, match="mode"):
        violation(min_snap(FIG5_WAYPOINTS, FIG5_DURATIONS), fig5_box(), M, J, mode="open")


@pytest.mark.slow
def test_algorithm1_cluttered_course():
    res = optimize_durations(CLUTTERED_WAYPOINTS, t_max=20.0, progress=False)
    assert res.penalty == 0.0 and res.total_time < res.initial_total_time
