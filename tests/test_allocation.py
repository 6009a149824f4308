"""Allocation of Section III (eqs. 11-25) against independent formulations and Proposition 1."""

import numpy as np
import pytest
from scipy.optimize import linprog, lsq_linear

from cotransport_env.control import allocation as al
from cotransport_env.physics.geometry import control_mixing, object_mixing, ring_layout

C_YAW = 0.02  # m
F_MAX = 0.9  # N
LAYOUTS = [("x", 0.1414), ("+", 0.2)]  # (layout, moment arm m): config.QuadrotorConfig
ROTORS = {  # rotor positions / r and spin signs, typed here from eq. (1) and the "+" layout
    "x": (np.array([[1, 1], [-1, -1], [1, -1], [-1, 1]], float), np.array([1, 1, -1, -1.0])),
    "+": (np.array([[1, 0], [-1, 0], [0, 1], [0, -1]], float), np.array([1, 1, -1, -1.0])),
}


def wc_independent(d, alpha, layout, r):
    """W_c = Rc T M of eqs. (1), (2), (11), built here without the package, shape (4, 4)."""
    pos, spin = ROTORS[layout]
    m = np.stack([np.ones(4), -r * pos[:, 1], r * pos[:, 0], C_YAW * spin])
    t = np.eye(4)
    t[1, 0], t[2, 0] = -d * np.sin(alpha), d * np.cos(alpha)
    ca, sa = np.cos(alpha), np.sin(alpha)
    rc = np.array([[1, 0, 0, 0], [0, ca, sa, 0], [0, -sa, ca, 0], [0, 0, 0, 1.0]])
    return rc @ t @ m


def random_shares(rng, n, fz=(1.0, 3.4), tau=0.1, yaw=0.012):
    """Object-frame 1/N shares near hover (8 robots, 2 kg: 2.45 N), shape (n, 4)."""
    return np.stack([rng.uniform(*fz, n), rng.normal(0, tau, n), rng.normal(0, tau, n),
                     rng.normal(0, yaw, n)], axis=-1)


def control_share(w, alpha):
    """Eqs. (11)-(12), typed here; broadcasts w (..., 4) against alpha (...)."""
    w = np.broadcast_to(w, np.broadcast_shapes(w.shape, np.shape(alpha) + (4,)))
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.stack([w[..., 0], ca * w[..., 1] + sa * w[..., 2], -sa * w[..., 1] + ca * w[..., 2],
                     w[..., 3]], axis=-1)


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


def infeasible_problems(rng, n, layout, r):
    w = random_shares(rng, 4 * n, fz=(2.5, 3.8), tau=0.3, yaw=0.04)
    d, a = rng.uniform(0.2, 1, 4 * n), rng.uniform(-np.pi, np.pi, 4 * n)
    bad = ~al.bias_torque_range(w, d, a, r, C_YAW, F_MAX, layout=layout)[2]
    return w[bad][:n], d[bad][:n], a[bad][:n]


@pytest.mark.parametrize(("layout", "r"), LAYOUTS)
def test_fallback_matches_lsq_linear(layout, r):
    rng = np.random.default_rng(8)
    w, d, a = infeasible_problems(rng, 60, layout, r)
    assert len(d) == 60
    res = al.allocate(w, d, a, r, C_YAW, F_MAX, layout=layout)
    qp = al.allocate(w[:10], d[:10], a[:10], r, C_YAW, F_MAX, method="qp", layout=layout)
    assert not res.feasible.any() and res.fallback.all() and qp.fallback.all()
    np.testing.assert_allclose(qp.thrusts, res.thrusts[:10], atol=1e-12)
    s = np.array([1, 1 / r, 1 / r, 1 / r])
    w_c = control_share(w, a)
    for k in range(len(d)):
        mat = s[:, None] * wc_independent(d[k], a[k], layout, r)
        target = s * (w_c[k] + [0, 0, d[k] * w_c[k, 0], 0])
        ref = lsq_linear(mat, target, bounds=(0, F_MAX), method="bvls", tol=1e-14)
        cost = 0.5 * np.sum((mat @ res.thrusts[k] - target) ** 2)
        assert abs(cost - ref.cost) < 1e-8 * max(1.0, ref.cost)
        assert abs(res.residual[k] - np.sqrt(2 * ref.cost)) < 1e-6


@pytest.mark.parametrize("method", ["analytic", "qp"])
def test_non_finite_inputs_give_finite_thrusts(method):
    w = np.array([[2.4, 0, 0, 0], [np.nan, 0, 0, 0], [2.4, np.inf, 0, 0], [2.0, 0, 0, 0]])
    d = np.array([0.5, 0.5, 0.5, np.nan])
    res = al.allocate(w, d, 0.2, 0.1414, C_YAW, F_MAX, method=method)
    assert np.isfinite(res.thrusts).all()
    assert res.feasible.tolist() == [True, False, False, False]
    np.testing.assert_allclose(res.thrusts[1:], [[0] * 4, [0.6] * 4, [0.5] * 4])


@pytest.mark.parametrize("method", ["analytic", "qp"])
@pytest.mark.parametrize(("layout", "r"), LAYOUTS)
def test_batched_equals_scalar(method, layout, r):
    rng = np.random.default_rng(9)
    w = np.concatenate([random_shares(rng, 4), infeasible_problems(rng, 2, layout, r)[0]])
    w = w.reshape(2, 3, 4)
    d, a = rng.uniform(0.2, 1, (2, 3)), rng.uniform(-np.pi, np.pi, (2, 3))
    res = al.allocate(w, d, a, r, C_YAW, F_MAX, method=method, layout=layout)
    assert res.thrusts.shape == (2, 3, 4) and res.feasible.shape == (2, 3)
    assert not res.feasible.all()
    for i, j in np.ndindex(2, 3):
        one = al.allocate(w[i, j], d[i, j], a[i, j], r, C_YAW, F_MAX, method=method,
                          layout=layout)
        assert one.thrusts.shape == (4,) and one.feasible == res.feasible[i, j]
        np.testing.assert_allclose(one.thrusts, res.thrusts[i, j], rtol=0, atol=1e-13)
        np.testing.assert_allclose(one.p_star, res.p_star[i, j], rtol=0, atol=1e-13)


def test_bias_torque_range_matches_allocate_and_broadcasts():
    rng = np.random.default_rng(11)
    w = random_shares(rng, 30).reshape(5, 6, 4)
    p_min, p_max, feasible = al.bias_torque_range(w, 0.5, np.linspace(-3, 3, 6), 0.1414,
                                                  C_YAW, F_MAX)
    res = al.allocate(w, 0.5, np.linspace(-3, 3, 6), 0.1414, C_YAW, F_MAX)
    assert p_min.shape == (5, 6)
    np.testing.assert_array_equal(feasible, res.feasible)
    np.testing.assert_allclose(p_min, res.p_min, rtol=0, atol=1e-13)  # NaN where infeasible
    np.testing.assert_allclose(p_max, res.p_max, rtol=0, atol=1e-13)
    assert np.isnan(p_min[~feasible]).all()


def test_large_batches_on_all_threads_equal_small_serial_batches():
    """From PARALLEL_MIN_PROBLEMS problems on, allocate() runs on all Numba threads; the same
    problems in serial slices give the same bits (fallback rows included)."""
    from cotransport_env.control.allocation_rows import PARALLEL_MIN_PROBLEMS

    rng = np.random.default_rng(11)
    n = PARALLEL_MIN_PROBLEMS + 1500
    w = np.column_stack([rng.uniform(0.5, 3.5, n), rng.normal(0, 0.3, (n, 2)),
                         rng.normal(0, 0.05, n)])
    d, a = rng.uniform(0.1, 1.0, n), rng.uniform(-np.pi, np.pi, n)
    whole = al.allocate(w, d, a, 0.1414, 0.02, 0.9)
    assert 0 < whole.fallback.sum() < n
    for lo in range(0, n, 1000):
        part = al.allocate(w[lo:lo + 1000], d[lo:lo + 1000], a[lo:lo + 1000], 0.1414, 0.02, 0.9)
        np.testing.assert_array_equal(part.thrusts, whole.thrusts[lo:lo + 1000])
        np.testing.assert_array_equal(part.p_star, whole.p_star[lo:lo + 1000])


def test_unit_direction_is_the_direction_of_atan2():
    """(c, s) / |(c, s)| against (cos, sin) of atan2(s, c), and atan2's answers where the norm
    is 0, infinite or NaN."""
    import math

    from cotransport_env.control.allocation_rows import unit_direction

    rng = np.random.default_rng(12)
    for c, s in rng.normal(0, 1, (200, 2)) * 10.0 ** rng.uniform(-6, 6, (200, 1)):
        a = math.atan2(s, c)
        np.testing.assert_allclose(unit_direction(c, s), (math.cos(a), math.sin(a)), rtol=0,
                                   atol=4e-16)
    assert unit_direction(0.0, 0.0) == (1.0, 0.0)
    np.testing.assert_allclose(unit_direction(np.inf, 1.0), (1.0, 0.0))
    assert all(math.isnan(v) for v in unit_direction(np.nan, 1.0))


def test_box_lsq_with_an_interior_optimum_matches_lsq_linear():
    """Problems whose optimum has no active bound (``b = A x*``, ``x*`` strictly inside the
    box): only the all-free active-set pattern reaches it; ``box_lsq`` must return ``x*``, as
    scipy's bounded least squares does, with zero residual.  A second batch with bounds
    active checks the same against ``lsq_linear``."""
    from cotransport_env.control.fallback import box_lsq

    rng = np.random.default_rng(21)
    a = rng.normal(size=(8, 4, 4)) + 3 * np.eye(4)
    x_star = rng.uniform(0.2, 0.8, (8, 4)) * F_MAX
    b = np.einsum("kij,kj->ki", a, x_star)
    x = box_lsq(a, b, F_MAX)
    for k in range(8):
        ref = lsq_linear(a[k], b[k], bounds=(0, F_MAX), method="bvls", tol=1e-14)
        np.testing.assert_allclose(ref.x, x_star[k], atol=1e-9)
        np.testing.assert_allclose(x[k], ref.x, atol=1e-9)
    b_out = b + rng.normal(0, 3 * F_MAX, b.shape)  # most optima now on the bounds
    x = box_lsq(a, b_out, F_MAX)
    for k in range(8):
        ref = lsq_linear(a[k], b_out[k], bounds=(0, F_MAX), method="bvls", tol=1e-14)
        cost = 0.5 * np.sum((a[k] @ x[k] - b_out[k]) ** 2)
        assert abs(cost - ref.cost) < 1e-8 * max(1.0, ref.cost)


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
