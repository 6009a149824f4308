"""Float64 extremes (|x| up to 1e300, NaN, inf) for the controller, the allocation API and reset
states (issue 12): no exception except the documented ValueErrors, thrusts finite and in
``[0, f_max]``, the documented degenerate thrusts, fallback solutions that satisfy the box
least-squares optimality conditions, and every episode either finite or cleanly terminated."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import cotransport_env
from cotransport_env.config import load_config
from cotransport_env.control.allocation import allocate
from cotransport_env.control.distributed import PARALLEL_MIN_ROWS, DistributedWrenchController
from cotransport_env.control.fallback import fallback_weights
from cotransport_env.control.observation import NUM_QUADROTORS, OBS_FIELDS
from cotransport_env.physics.geometry import mixing_matrix
from tests.extremes import extreme

pytestmark = pytest.mark.slow

R_ARM, C_YAW, F_MAX = 0.1414, 0.02, 0.9


def fuzzed_observations(rng, base, count):
    """``count`` copies of the real observations ``base`` (k, OBS_DIM), each with a random set
    of fields replaced by extremes."""
    obs = base[rng.integers(len(base), size=count)].copy()
    start = 0
    for _name, width in OBS_FIELDS:
        hit = rng.random(count) < 0.3
        obs[hit, start:start + width] = extreme(rng, (hit.sum(), width))
        start += width
    return obs


def test_controller_on_extreme_observations():
    cfg = load_config("paper_8quad")
    ctrl = DistributedWrenchController.from_config(cfg)
    env = cotransport_env.parallel_env(cfg)
    base = np.array(list(env.reset(seed=0)[0].values()), float)
    rng = np.random.default_rng(12)
    obs = fuzzed_observations(rng, base, 4 * PARALLEL_MIN_ROWS)
    f, fallback = ctrl.thrusts_and_fallback(obs)  # the parallel kernel
    assert np.isfinite(f).all() and (f >= 0).all() and (f <= ctrl.f_max).all()
    rows = obs[: PARALLEL_MIN_ROWS // 2]
    np.testing.assert_array_equal(ctrl.thrusts_and_fallback(rows)[0], f[: len(rows)])  # serial
    acts = ctrl.act(obs)
    assert np.isfinite(acts).all() and (np.abs(acts) <= 1).all()
    out = ctrl.compute(obs)  # the batched path over the same rows
    np.testing.assert_array_equal(out.thrusts, f)
    np.testing.assert_array_equal(out.allocation.fallback, fallback)
    # the documented degenerate case: a non-finite share gets the hover share (or zero)
    with np.errstate(all="ignore"):
        share = out.command.wrench * (1.0 / obs[:, [NUM_QUADROTORS]])  # w * (1/N), as computed
    bad = ~np.isfinite(share).all(axis=1)
    assert bad.sum() > 100 and (~bad).sum() > 100  # both kinds are exercised
    hover = np.where(np.isfinite(share[bad, 0]), np.clip(share[bad, 0] / 4, 0, ctrl.f_max), 0.0)
    np.testing.assert_array_equal(f[bad], np.repeat(hover[:, None], 4, axis=1))
    assert fallback[bad].all()


def control_mixing(d, alpha):
    """Eq. (13) ``W_c`` (4, 4) for one robot, written out: rows thrust, control x torque,
    ``d`` times thrust plus control y torque, yaw torque."""
    M = mixing_matrix("x", R_ARM, C_YAW)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([M[0], ca * M[1] + sa * M[2], d * M[0] - sa * M[1] + ca * M[2], M[3]])


def check_box_lsq_optimality(f, w, d, alpha):
    """KKT conditions of ``min ||S (W_c f - b)||, 0 <= f <= F_MAX`` at ``f`` for the share
    ``w``: the gradient points out of the box at active bounds and vanishes on free entries
    (evaluated scaled by ``max |b|``, so that nothing overflows)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    S = fallback_weights(R_ARM)
    A = S[:, None] * control_mixing(d, alpha)
    b = S * np.array([w[0], ca * w[1] + sa * w[2], -sa * w[1] + ca * w[2] + d * w[0], w[3]])
    s = max(1.0, np.abs(b).max())
    g = A.T @ (A @ (f / s) - b / s)
    tol = 1e-8 * np.abs(A).max() * (np.abs(A).max() * F_MAX / s + np.abs(b / s).max())
    lower, upper = f <= 1e-12 * F_MAX, f >= F_MAX * (1 - 1e-12)
    assert (g[lower] >= -tol).all() and (g[upper] <= tol).all(), (f, g, w, d, alpha)
    assert (np.abs(g[~lower & ~upper]) <= tol).all(), (f, g, w, d, alpha)


def test_allocation_on_extreme_shares():
    rng = np.random.default_rng(13)
    n = 6000
    w = extreme(rng, (n, 4))
    d = np.where(rng.random(n) < 0.9, rng.uniform(0.05, 2.0, n), extreme(rng, n))
    alpha = np.where(rng.random(n) < 0.9, rng.uniform(-np.pi, np.pi, n), extreme(rng, n))
    res = allocate(w, d, alpha, R_ARM, C_YAW, F_MAX)
    assert np.isfinite(res.thrusts).all()
    assert (res.thrusts >= 0).all() and (res.thrusts <= F_MAX).all()
    finite = np.isfinite(w).all(1) & np.isfinite(d) & np.isfinite(alpha)
    hover = np.where(np.isfinite(w[~finite, 0]), np.clip(w[~finite, 0] / 4, 0, F_MAX), 0.0)
    np.testing.assert_array_equal(res.thrusts[~finite], np.repeat(hover[:, None], 4, 1))
    # sin/cos of |alpha| >~ 1e16 are round-off; |d| <= 2 keeps W_c well scaled
    checked = np.flatnonzero(finite & res.fallback & (np.abs(d) <= 2) & (np.abs(alpha) <= 4))
    assert len(checked) > 1000
    for i in checked:
        check_box_lsq_optimality(res.thrusts[i], w[i], d[i], alpha[i])


def test_allocation_at_moderate_scales_against_the_optimality_conditions():
    """The same certificate where the quadratic term matters (|w| ~ f_max)."""
    rng = np.random.default_rng(14)
    n = 4000
    w = rng.normal(size=(n, 4)) * 10.0 ** rng.uniform(-1, 3, (n, 1))
    d, alpha = rng.uniform(0.05, 2.0, n), rng.uniform(-np.pi, np.pi, n)
    res = allocate(w, d, alpha, R_ARM, C_YAW, F_MAX)
    checked = np.flatnonzero(res.fallback)
    assert len(checked) > 1000
    for i in checked:
        check_box_lsq_optimality(res.thrusts[i], w[i], d[i], alpha[i])


@pytest.mark.parametrize("mode", ["thrust", "residual"])
def test_extreme_reset_states_step_finite_or_terminate_cleanly(mode):
    env = cotransport_env.parallel_env(action_mode=mode)
    rng = np.random.default_rng(15 + (mode == "residual"))
    for trial in range(60):
        x = np.r_[extreme(rng, 6, special=0.0),
                  Rotation.random(random_state=rng.integers(2**31)).as_matrix().ravel(),
                  extreme(rng, 3, special=0.0)]
        obs, info = env.reset(seed=trial, options={"state": x})
        np.testing.assert_array_equal(env.sim.state.to_vector()[0], x)
        assert all(np.isfinite(o).all() for o in obs.values())
        for _ in range(3):
            actions = {a: rng.uniform(-1, 1, 4) for a in env.agents}
            obs, rew, term, trunc, info = env.step(actions)
            assert all(np.isfinite(o).all() for o in obs.values()), x
            assert math.isfinite(rew["quad_0"]), x
            flags = [k for k, v in info["quad_0"].items() if k.startswith("terminated_") and v]
            assert len(flags) == term["quad_0"], (x, flags)
            if not np.isfinite(env.sim.state.to_vector()).all():
                assert flags == ["terminated_nonfinite"], x
            thrust = np.array([i["thrust"] for i in info.values()])
            assert np.isfinite(thrust).all() and (thrust >= 0).all()
            assert (thrust <= env.config.quadrotor.f_max).all()
            if not env.agents:
                break


def test_invalid_reset_states_are_rejected_and_change_nothing():
    env = cotransport_env.parallel_env()
    env.reset(seed=0)
    rng = np.random.default_rng(16)
    before = env.state()
    for _ in range(200):
        x = np.r_[extreme(rng, 6), extreme(rng, 9, special=0.1), extreme(rng, 3)]
        R = x[6:15].reshape(3, 3)
        with np.errstate(all="ignore"):
            proper = (np.isfinite(x).all() and np.abs(R.T @ R - np.eye(3)).max() <= 1e-6
                      and np.linalg.det(R) > 0)
        assert not proper  # random matrices of extreme entries are never rotations
        with pytest.raises(ValueError, match=r"options\['state'\]"):
            env.reset(options={"state": x})
        np.testing.assert_array_equal(env.state(), before)
        assert env.agents == env.possible_agents
