"""The centralised-information reference against independent truth: scipy's bounded least
squares, the SE(3) wrench in closed form, scipy's rotation mean, and the integral baseline."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear
from scipy.spatial.transform import Rotation

from baselines import CentralisedReference
from baselines.centralised import (
    JointAllocator,
    fuse_observations,
    joint_mixing,
    mean_rotation,
    nearest_rotation,
)
from baselines.integral import IntegralWrenchController
from cotransport_env.config import load_config
from cotransport_env.control.observation import OBS_SLICES, split_observation
from cotransport_env.control.se3 import se3_wrench
from cotransport_env.physics.dynamics import body_wrench
from cotransport_env.physics.geometry import perturb_layout, ring_layout
from cotransport_env.rollout import run_episodes
from cotransport_env.sim.simulator import TransportSim
from train.tune_integral import TUNED_PATH, load_gains

F_MAX = 0.9


def _maps(rng, K, N):
    d, alpha = ring_layout(N, 0.5)
    d, alpha = perturb_layout(np.tile(d, (K, 1)), np.tile(alpha, (K, 1)), 0.05, rng)
    return joint_mixing(d, alpha, "x", 0.2 / np.sqrt(2), 0.02)


def _scipy(A, w):
    """The independent solver: scipy's trust-region reflective bounded least squares."""
    return lsq_linear(A, w, bounds=(0.0, F_MAX), method="trf", tol=1e-14, lsmr_tol=None,
                      lsq_solver="exact", max_iter=10_000).x


def test_joint_mixing_is_the_sum_of_the_robots_wrenches():
    rng = np.random.default_rng(0)
    cfg = load_config("paper_robust")
    sim = TransportSim(cfg, 3)
    sim.reset([np.random.default_rng(s) for s in (1, 2, 3)])
    q = cfg.quadrotor
    A = joint_mixing(sim.data.d, sim.data.alpha, q.rotor_layout, q.moment_arm, q.yaw_coefficient)
    f = rng.uniform(0, F_MAX, (3, 8, 4))
    want = body_wrench(sim.data.mixing, f)  # the simulator's own mixing (no CoM offset here)
    np.testing.assert_allclose(np.einsum("kim,km->ki", A, f.reshape(3, -1)), want, atol=1e-12)


@pytest.mark.parametrize("N", [4, 8])
def test_allocation_matches_scipy_on_feasible_and_saturating_problems(N):
    rng = np.random.default_rng(N)
    K = 40
    A = _maps(rng, K, N)
    feasible = np.einsum("kim,km->ki", A, rng.uniform(0.05, F_MAX - 0.05, (K, 4 * N)))
    # Unreachable by construction: more thrust than 4N f_max (first half), or a roll torque
    # above 4N f_max x 1 m with every lever arm below 0.8 m (second half).
    saturating = feasible.copy()
    saturating[: K // 2, 0] = 4 * N * F_MAX * rng.uniform(1.05, 2.0, K // 2)
    saturating[K // 2:, 1] = 4 * N * F_MAX * rng.choice([-1, 1], K // 2) \
        * rng.uniform(1.0, 2.0, K // 2)
    alloc = JointAllocator(A, F_MAX)
    for w, exact in ((feasible, True), (saturating, False)):
        got = alloc.solve(w)
        assert np.all(got.thrusts >= 0) and np.all(got.thrusts <= F_MAX)
        ref = np.stack([_scipy(A[k], w[k]) for k in range(K)])
        # The achieved wrench A f (the projection of w onto the reachable set) is unique even
        # where the minimiser f is not.
        np.testing.assert_allclose(np.einsum("kim,km->ki", A, got.thrusts),
                                   np.einsum("kim,km->ki", A, ref), atol=1e-7)
        res = np.linalg.norm(np.einsum("kim,km->ki", A, ref) - w, axis=-1)
        np.testing.assert_allclose(got.residual, res, atol=1e-7)
        if exact:
            assert got.residual.max() < 1e-9
        else:
            assert got.bounded.all() and got.residual.min() > 1e-3


def test_minimum_norm_route_is_taken_inside_the_box():
    rng = np.random.default_rng(3)
    A = _maps(rng, 5, 8)
    hover = np.einsum("kim,km->ki", A, np.full((5, 32), 0.6))
    got = JointAllocator(A, F_MAX).solve(hover)
    assert not got.bounded.any()
    np.testing.assert_allclose(got.thrusts, np.einsum("kmi,ki->km", np.linalg.pinv(A), hover))


def test_allocation_of_non_finite_wrench_is_equal_thrusts():
    A = _maps(np.random.default_rng(4), 2, 8)
    got = JointAllocator(A, F_MAX).solve(np.array([[19.6, np.nan, 0, 0], [np.inf, 0, 0, 0]]))
    np.testing.assert_allclose(got.thrusts[0], 19.6 / 32)
    assert np.all(got.thrusts[1] == 0) and got.bounded.all()


def test_fusion_of_identical_observations_returns_them():
    cfg = load_config("paper_8quad")  # no sensor noise: every robot measures the same state
    sim = TransportSim(cfg, 2)
    rngs = [np.random.default_rng(s) for s in (5, 6)]
    sim.reset(rngs)
    obs = sim.observe(rngs)
    fused = fuse_observations(obs)
    keep = np.ones(obs.shape[-1], bool)
    keep[OBS_SLICES["attachment"]] = False
    np.testing.assert_allclose(fused[:, keep], obs[:, 0, keep], atol=1e-14)
    np.testing.assert_array_equal(fused[:, OBS_SLICES["attachment"]], [[0, 1, 0]] * 2)


def test_mean_rotation_is_a_rotation_and_scipys_mean():
    rng = np.random.default_rng(7)
    base = Rotation.random(4, random_state=8)
    R = np.stack([(base[k] * Rotation.from_rotvec(rng.normal(0, 0.3, (6, 3)))).as_matrix()
                  for k in range(4)])  # (4, 6, 3, 3): 4 sets of 6 rotations
    M = mean_rotation(R)
    np.testing.assert_allclose(np.swapaxes(M, -1, -2) @ M, np.tile(np.eye(3), (4, 1, 1)),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(M), 1.0)
    for k in range(4):
        np.testing.assert_allclose(M[k], Rotation.from_matrix(R[k]).mean().as_matrix(),
                                   atol=1e-9)
    reflection = np.diag([1.0, 1.0, -1.0])  # nearest rotation of a reflection is not it
    assert np.linalg.det(nearest_rotation(reflection)) == pytest.approx(1.0)


def test_nearest_rotation_of_a_matrix_with_negative_determinant():
    """``M = R1 diag(3, 2, -1) R2`` (det < 0): its SVD has ``U = R1``, ``S = (3, 2, 1)``,
    ``V^T = diag(1, 1, -1) R2``, so the reflection fix flips the smallest singular direction
    and the nearest rotation is ``R1 R2`` in closed form; scipy's ``align_vectors`` (maximises
    ``trace(R^T M)`` for vectors ``M[:, i]`` onto ``e_i``) agrees."""
    R1, R2 = Rotation.random(2, random_state=11).as_matrix()
    M = R1 @ np.diag([3.0, 2.0, -1.0]) @ R2
    assert np.linalg.det(M) < 0
    np.testing.assert_allclose(nearest_rotation(M), R1 @ R2, atol=1e-12)
    aligned, _ = Rotation.align_vectors(M.T, np.eye(3))
    np.testing.assert_allclose(nearest_rotation(M), aligned.as_matrix(), atol=1e-9)
    batch = np.stack([M, R1 @ np.diag([1.0, 0.5, 0.2]) @ R2])  # a batch, one det > 0
    np.testing.assert_allclose(nearest_rotation(batch), [R1 @ R2, R1 @ R2], atol=1e-12)


@pytest.mark.parametrize("integral", [False, True])
def test_nominal_wrench_is_the_se3_wrench(integral):
    cfg = load_config("paper_8quad")  # no noise, no perturbation: nominal geometry
    sim = TransportSim(cfg, 3)
    rngs = [np.random.default_rng(s) for s in (1, 2, 3)]
    sim.reset(rngs)
    obs = sim.observe(rngs)
    ref = CentralisedReference.from_config(cfg, integral=integral)
    ref.bind(sim)
    ref.reset()
    f, fallback = ref.thrusts_and_fallback(obs)
    assert f.shape == (3, 8, 4) and not fallback.any()
    o = split_observation(obs[:, 0])
    if integral:  # the integral law of the baseline on one robot's row (all rows are equal)
        want = IntegralWrenchController.from_config(cfg).wrench(obs[:, 0])
    else:
        want = se3_wrench(o["pos_error"], o["vel_error"], o["rotation"], o["omega"],
                          o["ref_acc"], o["ref_jerk"], o["ref_snap"], o["heading"], o["mass"],
                          o["inertia"], ref.base.gains, ref.base.gravity).wrench
    np.testing.assert_allclose(body_wrench(sim.data.mixing, f), want, atol=1e-10)


def test_needs_bind_and_the_bound_shape():
    cfg = load_config("paper_robust")
    ref = CentralisedReference.from_config(cfg)
    sim = TransportSim(cfg, 2)
    rngs = [np.random.default_rng(s) for s in (0, 1)]
    sim.reset(rngs)
    obs = sim.observe(rngs)
    with pytest.raises(ValueError, match="bind"):
        ref.thrusts_and_fallback(obs)
    ref.bind(sim)
    with pytest.raises(ValueError, match="bound batch"):
        ref.thrusts_and_fallback(obs[:1])


def test_run_episodes_binds_it_to_the_episodes_true_attachments():
    cfg = load_config("paper_robust")
    seen = {}

    class Spy(CentralisedReference):
        def bind(self, sim):
            seen["d"] = sim.data.d.copy()
            super().bind(sim)

    run_episodes(cfg, Spy.from_config(cfg), [3, 4], steps=2)
    sim = TransportSim(cfg, 2)
    sim.reset([np.random.default_rng(s) for s in (3, 4)])
    np.testing.assert_array_equal(seen["d"], sim.data.d)
    assert np.ptp(seen["d"]) > 0  # perturbed, not the nominal ring


def test_beats_the_tuned_integral_on_paper_robust():
    cfg = load_config("paper_robust")
    gains = load_gains(TUNED_PATH)
    seeds = [100_000, 100_001, 100_002]
    ref = run_episodes(cfg, CentralisedReference.from_config(cfg, gains), seeds)
    pi = run_episodes(cfg, IntegralWrenchController.from_config(cfg, gains), seeds)
    assert not ref.terminated.any()
    assert np.all(ref.rms_pos < pi.rms_pos)


@pytest.mark.slow
def test_steady_state_well_below_the_tuned_integral():
    cfg = load_config("paper_robust")
    gains = load_gains(TUNED_PATH)
    seeds = list(range(100_000, 100_020))
    runs = {name: run_episodes(cfg, pol, seeds).metrics() for name, pol in (
        ("centralised", CentralisedReference.from_config(cfg, gains)),
        ("centralised_pd", CentralisedReference.from_config(cfg, integral=False)),
        ("integral", IntegralWrenchController.from_config(cfg, gains)))}
    for name in ("centralised", "centralised_pd"):
        for m in ("rms_pos", "ss_rms_pos"):
            assert np.mean(runs[name][m]) < np.mean(runs["integral"][m])
    assert np.mean(runs["centralised_pd"]["ss_rms_pos"]) < 0.5 * np.mean(
        runs["integral"]["ss_rms_pos"])
