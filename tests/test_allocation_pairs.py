"""Proposition 1 on centro-symmetric rings: the robots' thrusts sum to N times the share
exactly in its regime, eq. (25) as printed fails for compact attachments where the derived form
holds, both agree for a large bias, and a pair saturates at ``p*`` beyond it."""

import numpy as np
import pytest

from cotransport_env.control import allocation as al
from cotransport_env.physics.geometry import object_mixing, ring_layout
from tests.allocation_problems import C_YAW, F_MAX, LAYOUTS, control_share, random_shares


def ring_trials(rng, n_robots, n_trials, layout, r, d=0.5):
    """Random phases and commands on centro-symmetric rings; returns inputs and the result."""
    phases = rng.uniform(-np.pi, np.pi, n_trials)
    layouts = [ring_layout(n_robots, d, p) for p in phases]
    dd = np.stack([lay[0] for lay in layouts])
    aa = np.stack([lay[1] for lay in layouts])
    share = random_shares(rng, n_trials, fz=(1.6, 3.0), tau=0.04, yaw=0.004)
    res = al.allocate(share[:, None, :], dd, aa, r, C_YAW, F_MAX, layout=layout)
    return share, dd, aa, res


def total_wrench(dd, aa, thrusts, layout, r):
    return np.einsum("tnij,tnj->ti", object_mixing(dd, aa, layout, r, C_YAW), thrusts)


@pytest.mark.parametrize(("layout", "r"), LAYOUTS)
@pytest.mark.parametrize("n_robots", [2, 4, 8, 16])
def test_proposition1_exact(layout, r, n_robots):
    rng = np.random.default_rng(10 * n_robots + len(layout))
    share, dd, aa, res = ring_trials(rng, n_robots, 400, layout, r)
    tau_cy = control_share(share[:, None, :], aa)[..., 2]
    regime = (res.feasible & (res.p_min < 0) & (res.p_max > 0)
              & (np.abs(tau_cy) <= res.p_star)).all(axis=1)
    assert regime.sum() >= 50
    total = total_wrench(dd, aa, res.thrusts, layout, r)
    np.testing.assert_allclose(total[regime], n_robots * share[regime], rtol=0, atol=1e-9)


def test_printed_eq25_fails_for_compact_attachment_and_derived_form_holds():
    """d f_cz < p*: the printed incapable case (tau' = tau_cy) breaks Proposition 1."""
    rng = np.random.default_rng(5)
    layout, r, d = "x", 0.1414, 0.1
    share, dd, aa, res = ring_trials(rng, 2, 300, layout, r, d=d)
    w_c = control_share(share[:, None, :], aa)
    bias = d * w_c[..., 0]
    regime = (res.feasible & (res.p_min < 0) & (res.p_max > 0)
              & (np.abs(w_c[..., 2]) <= res.p_star)).all(axis=1)
    compact = regime & (bias < res.p_star).all(axis=1)
    assert compact.sum() >= 20
    total = total_wrench(dd, aa, res.thrusts, layout, r)
    np.testing.assert_allclose(total[compact], 2 * share[compact], atol=1e-9)
    tau_cy, p_star = w_c[..., 2], res.p_star
    printed = np.where(tau_cy >= 0, 2 * tau_cy + bias - p_star, tau_cy)
    y = np.clip(printed, bias - p_star, bias + p_star)  # eq. (24) with the printed (25)
    pair_y = y[:, 0] - y[:, 1]  # the partner's y torque is negated in robot 0's control frame
    assert np.abs(pair_y - 2 * tau_cy[:, 0])[compact].max() > 1e-3


def test_printed_and_derived_eq25_agree_for_large_bias():
    rng = np.random.default_rng(6)
    share, dd, aa, res = ring_trials(rng, 8, 200, "x", 0.1414)
    w_c = control_share(share[:, None, :], aa)
    bias, tau_cy, p_star = 0.5 * w_c[..., 0], w_c[..., 2], res.p_star
    ok = res.feasible & (bias >= p_star + np.abs(tau_cy))
    assert ok.sum() > 1000
    printed = np.where(tau_cy >= 0, 2 * tau_cy + bias - p_star, tau_cy)
    lo, hi = bias + np.maximum(res.p_min, -p_star), bias + np.minimum(res.p_max, p_star)
    np.testing.assert_allclose(np.clip(printed, lo, hi)[ok], res.y_torque[ok], atol=1e-9)


@pytest.mark.parametrize(("layout", "r"), LAYOUTS)
def test_pair_saturates_beyond_p_star(layout, r):
    alpha = np.array([0.3, 0.3 - np.pi])
    d = np.full(2, 0.5)
    share = np.array([2.45, 0.02, 0.0, 0.003])
    p_star = al.allocate(share, d, alpha, r, C_YAW, F_MAX, layout=layout).p_star[0]
    ca, sa = np.cos(0.3), np.sin(0.3)
    for tau_cy in (1.5 * p_star, -3 * p_star):  # robot 0's control-frame y torque
        s = share.copy()
        s[1:3] += tau_cy * np.array([-sa, ca])  # add it along robot 0's control y axis
        res = al.allocate(s, d, alpha, r, C_YAW, F_MAX, layout=layout)
        assert res.feasible.all() and (np.abs(control_share(s, alpha)[:, 2]) > res.p_star).all()
        pair = control_share(total_wrench(d[None], alpha[None], res.thrusts[None], layout, r)[0],
                             alpha[0])
        want = 2 * control_share(s, alpha[0])
        np.testing.assert_allclose(pair[[0, 1, 3]], want[[0, 1, 3]], atol=1e-9)
        np.testing.assert_allclose(pair[2], 2 * np.sign(tau_cy) * res.p_star[0], atol=1e-9)
