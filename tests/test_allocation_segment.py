"""The per-robot allocation of Section III (eqs. 11-25) against independent formulations: the
control mixing of eq. (13) written out, the closed form of the feasible segment, and HiGHS's
LPs of eqs. (17), (18), (23)-(25), for the "x" and "+" layouts and the "+" layout's branch
whose rotors are free of the y torque."""

import numpy as np
import pytest
from scipy.optimize import linprog

from cotransport_env.control import allocation as al
from cotransport_env.physics.geometry import control_mixing
from tests.allocation_problems import (
    C_YAW,
    F_MAX,
    LAYOUTS,
    control_share,
    random_shares,
    wc_independent,
)


def lp_reference(wc_mat, w_c, d):
    """Eqs. (17), (18), (23), (25) and (24) (|.| as an epigraph) with HiGHS; None if infeasible."""
    a_eq, b_eq = wc_mat[[0, 1, 3]], w_c[[0, 1, 3]]
    g = wc_mat[2] - d * wc_mat[0]
    lo = linprog(g, A_eq=a_eq, b_eq=b_eq, bounds=(0, F_MAX), method="highs")
    if lo.status == 2:
        return None
    hi = linprog(-g, A_eq=a_eq, b_eq=b_eq, bounds=(0, F_MAX), method="highs")
    p_min, p_max = lo.fun, -hi.fun
    p_star = min(abs(p_min), abs(p_max))
    bias = d * w_c[0]
    tau_adj = bias - p_star + 2 * max(w_c[2], 0.0)  # eq. (25) as derived (module docstring)
    row = np.append(wc_mat[2], 0.0)
    eps = 1e-9  # lets the band meet the segment when they touch in one point
    a_ub = np.stack([row - [0, 0, 0, 0, 1], -row - [0, 0, 0, 0, 1], row, -row])
    b_ub = [tau_adj, -tau_adj, bias + p_star + eps, -(bias - p_star) + eps]
    a_eq5 = np.hstack([a_eq, np.zeros((3, 1))])
    opt = linprog([0, 0, 0, 0, 1.0], A_ub=a_ub, b_ub=b_ub, A_eq=a_eq5, b_eq=b_eq,
                  bounds=[(0, F_MAX)] * 4 + [(0, None)], method="highs")
    assert opt.status == 0
    return p_min, p_max, opt.fun


def test_control_mixing_matches_eq13_x():
    rng = np.random.default_rng(1)
    r, c = 0.1414, C_YAW
    for d, a in zip(rng.uniform(0.2, 1, 20), rng.uniform(-np.pi, np.pi, 20), strict=True):
        C, S = np.cos(a), np.sin(a)
        eq13 = np.array([
            [1, 1, 1, 1],
            [-r * C + r * S, r * C - r * S, r * C + r * S, -r * C - r * S],
            [d + r * C + r * S, d - r * C - r * S, d + r * C - r * S, d - r * C + r * S],
            [c, c, -c, -c],
        ])
        np.testing.assert_allclose(control_mixing(d, a, "x", r, c), eq13, atol=1e-14)
        np.testing.assert_allclose(wc_independent(d, a, "x", r), eq13, atol=1e-14)


@pytest.mark.parametrize(("layout", "r"), LAYOUTS)
def test_segment_closed_form_inverts_control_mixing(layout, r):
    rng = np.random.default_rng(2)
    w, d, a = random_shares(rng, 50), rng.uniform(0.2, 1, 50), rng.uniform(-np.pi, np.pi, 50)
    seg = al.feasible_segment(w, d, a, r, C_YAW, F_MAX, layout)
    w_c, f_base, n = seg["w_c"], seg["f_base"], seg["n"]
    y = rng.normal(size=50)
    achieved = np.einsum("kij,kj->ki", control_mixing(d, a, layout, r, C_YAW),
                         f_base + y[:, None] * n)
    np.testing.assert_allclose(achieved, np.column_stack([w_c[:, :2], y, w_c[:, 3]]), atol=1e-12)
    np.testing.assert_allclose(w_c, control_share(w, a), atol=1e-15)


@pytest.mark.parametrize(("layout", "r"), LAYOUTS)
def test_against_highs_lps(layout, r):
    rng = np.random.default_rng(3 if layout == "x" else 4)
    n, n_qp = 1000, 100  # qp route on the first 100 per layout (200 in all) to keep time down
    w, d, a = random_shares(rng, n), rng.uniform(0.2, 1, n), rng.uniform(-np.pi, np.pi, n)
    res = al.allocate(w, d, a, r, C_YAW, F_MAX, layout=layout)
    qp = al.allocate(w[:n_qp], d[:n_qp], a[:n_qp], r, C_YAW, F_MAX, method="qp", layout=layout)
    w_c = control_share(w, a)
    n_feasible = n_infeasible = 0
    for k in range(n):
        mat = wc_independent(d[k], a[k], layout, r)
        ref = lp_reference(mat, w_c[k], d[k])
        routes = [res] + ([qp] if k < n_qp else [])
        for out in routes:
            assert out.feasible[k] == (ref is not None)
            f = out.thrusts[k]
            assert np.all((f >= 0) & (f <= F_MAX))
            if ref is None:
                continue
            assert abs(out.p_min[k] - ref[0]) < 1e-6 and abs(out.p_max[k] - ref[1]) < 1e-6
            assert abs(abs(mat[2] @ f - out.tau_cy_adjusted[k]) - ref[2]) < 1e-6
        if ref is None:
            n_infeasible += 1
            continue
        n_feasible += 1
        err = np.abs(mat @ res.thrusts[k] - w_c[k])[[0, 1, 3]].max()
        assert err < 1e-9
    assert n_feasible >= 500 and n_infeasible >= 20


@pytest.mark.parametrize(("layout", "r"), LAYOUTS)
def test_segment_without_zero_takes_nearest_end(layout, r):
    rng = np.random.default_rng(7)
    n = 4000
    w = random_shares(rng, n, fz=(0.3, 3.5), tau=0.3, yaw=0.02)
    d, a = rng.uniform(0.2, 1, n), rng.uniform(-np.pi, np.pi, n)
    res = al.allocate(w, d, a, r, C_YAW, F_MAX, layout=layout)
    off = res.feasible & ((res.p_min > 1e-6) | (res.p_max < -1e-6))
    assert off.sum() >= 5
    end = np.where(res.p_min > 0, res.p_min, res.p_max)
    np.testing.assert_allclose(res.p_star[off], np.abs(end[off]), atol=1e-12)
    np.testing.assert_allclose(res.y_torque[off], (d * w[:, 0] + end)[off], atol=1e-9)
    y_axis = np.column_stack([np.zeros(n), -np.sin(a), np.cos(a), np.zeros(n)])
    for tau_cy in (-1.0, 0.0, 1.0):  # the thrusts do not depend on tau_cy there
        moved = w - control_share(w, a)[:, 2:3] * y_axis + tau_cy * y_axis
        np.testing.assert_allclose(control_share(moved, a)[:, 2], tau_cy, atol=1e-12)
        out = al.allocate(moved, d, a, r, C_YAW, F_MAX, layout=layout)
        np.testing.assert_allclose(out.thrusts[off], res.thrusts[off], atol=1e-12)


def test_plus_layout_at_zero_angle_has_rotors_free_of_y_torque():
    """A "+" quadrotor at attachment angle 0: rotors 3 and 4 sit on the control frame's y axis,
    so their thrusts do not depend on the y torque (``n = 0`` exactly) and (14) is feasible
    only if their fixed thrusts lie in ``[0, f_max]``.  A sweep of ``(f_z, tau_x)`` that
    crosses those limits, against HiGHS's LPs and the QP route."""
    r = 0.2
    # off the exact boundaries (the next test is on one)
    fz, tx = np.meshgrid(np.linspace(0.23, 3.47, 13), np.linspace(-0.237, 0.261, 13))
    w = np.column_stack([fz.ravel(), tx.ravel(), np.full(fz.size, 0.02),
                         np.full(fz.size, 0.004)])
    d = np.where(np.arange(len(w)) % 2, 0.3, 0.7)
    seg = al.feasible_segment(w, d, 0.0, r, C_YAW, F_MAX, "+")
    assert np.all(seg["n"][:, 2:] == 0.0) and np.all(seg["n"][:, :2] != 0.0)
    fixed_out = np.any((seg["f_base"][:, 2:] < 0) | (seg["f_base"][:, 2:] > F_MAX), axis=1)
    ends = np.stack([-seg["f_base"], F_MAX - seg["f_base"]])[..., :2] / seg["n"][:, :2]
    x_pair_has_room = ends.min(0).max(1) <= ends.max(0).min(1)  # the y segment of rotors 1, 2
    res = al.allocate(w, d, 0.0, r, C_YAW, F_MAX, layout="+")
    qp = al.allocate(w[::4], d[::4], 0.0, r, C_YAW, F_MAX, method="qp", layout="+")
    for k in range(len(w)):
        mat = wc_independent(d[k], 0.0, "+", r)
        ref = lp_reference(mat, w[k], d[k])
        assert res.feasible[k] == (ref is not None), k
        if k % 4 == 0:
            assert qp.feasible[k // 4] == (ref is not None), k
        if ref is None:
            continue
        assert not fixed_out[k]
        f = res.thrusts[k]
        assert np.all((f >= 0) & (f <= F_MAX))
        np.testing.assert_allclose((mat @ f - w[k])[[0, 1, 3]], 0.0, atol=1e-9)
        assert abs(res.p_min[k] - ref[0]) < 1e-6 and abs(res.p_max[k] - ref[1]) < 1e-6
        assert abs(abs(mat[2] @ f - res.tau_cy_adjusted[k]) - ref[2]) < 1e-6
    assert 40 <= res.feasible.sum() <= len(w) - 40
    assert np.sum(fixed_out & x_pair_has_room) >= 10  # the branch decides these alone


def test_a_fixed_thrust_at_zero_up_to_rounding_keeps_the_share_feasible():
    """On that branch's boundary: rotor 4's fixed thrust is exactly 0 (rounding gives
    -6e-17), and HiGHS finds (14) feasible; the analytic route must too, not fall back."""
    w, d = np.array([[1.7, -0.15, 0.02, 0.004]]), np.array([0.3])
    seg = al.feasible_segment(w, d, 0.0, 0.2, C_YAW, F_MAX, "+")
    assert seg["n"][0, 3] == 0.0 and abs(seg["f_base"][0, 3]) < 1e-15
    mat = wc_independent(0.3, 0.0, "+", 0.2)
    ref = lp_reference(mat, w[0], 0.3)
    assert ref is not None
    res = al.allocate(w, d, 0.0, 0.2, C_YAW, F_MAX, layout="+")
    assert res.feasible[0]
    f = res.thrusts[0]
    assert np.all((f >= 0) & (f <= F_MAX))
    np.testing.assert_allclose((mat @ f - w[0])[[0, 1, 3]], 0.0, atol=1e-9)
    assert abs(res.p_min[0] - ref[0]) < 1e-6 and abs(res.p_max[0] - ref[1]) < 1e-6
