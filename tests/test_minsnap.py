"""Min-snap (eq. 34): KKT vs QP, constraints, and an independent SciPy minimisation."""

import numpy as np
import pytest
from numpy.polynomial import polynomial as P
from scipy.linalg import null_space
from scipy.optimize import minimize

from cotransport_env.trajectory import min_snap, snap_cost, snap_hessian


def case(n, seed=0, dims=3):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n + 1, dims)), rng.uniform(0.5, 3.0, n)


@pytest.mark.parametrize("n", [1, 2, 5, 12, 30, 50])
@pytest.mark.parametrize("seed", [0, 1])
def test_kkt_and_qp_agree(n, seed):
    W, T = case(n, seed=100 * n + seed)
    a, b = min_snap(W, T, method="kkt"), min_snap(W, T, method="qp", solver="osqp")
    t = np.linspace(0, a.duration, 2001)
    for k in range(2):  # positions and velocities to 1e-6 m, m/s
        np.testing.assert_allclose(a.evaluate(t, k), b.evaluate(t, k), atol=1e-6)
    for k in range(2, 6):  # OSQP is first order: higher derivatives to 1e-4 of their size
        ref = a.evaluate(t, k)
        np.testing.assert_allclose(b.evaluate(t, k), ref, atol=1e-4 * np.abs(ref).max())
    np.testing.assert_allclose(snap_cost(a), snap_cost(b), rtol=1e-6)


@pytest.mark.parametrize("n,dims,order", [(1, 3, 9), (4, 4, 9), (7, 3, 11)])
def test_constraints_hold(n, dims, order):
    W, T = case(n, seed=3, dims=dims)
    traj = min_snap(W, T, order=order)
    assert traj.order == order and traj.n_dims == dims
    np.testing.assert_allclose(traj.evaluate(np.concatenate([[0.0], np.cumsum(T)])), W,
                               atol=1e-9)
    # continuity of derivatives 0..5 by left/right evaluation at every junction
    eps = 1e-9
    for tj in np.cumsum(T)[:-1]:
        d_left = traj.derivatives(np.array([tj - eps]), 5)[:, 0]
        d_right = traj.derivatives(np.array([tj + eps]), 5)[:, 0]
        scale = 1 + np.abs(d_left)
        assert np.all(np.abs(d_left - d_right) / scale < 1e-5)
    left, right = traj.segment_end_derivatives(5)
    np.testing.assert_allclose(right[:, :-1], left[:, 1:], rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(left[1:5, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(right[1:5, -1], 0.0, atol=1e-9)


def test_order_below_nine_rejected():
    W, T = case(2)
    with pytest.raises(ValueError, match="order must be an integer >= 9"):
        min_snap(W, T, order=7)
    with pytest.raises(ValueError, match="durations"):
        min_snap(W, T[:1])
    with pytest.raises(ValueError, match="waypoints"):
        min_snap(W[:, :2], T)
    with pytest.raises(ValueError, match="method"):
        min_snap(W, T, method="newton")


def test_snap_hessian_matches_quadrature():
    rng = np.random.default_rng(5)
    a, T = rng.normal(size=10), 1.7
    x, w = np.polynomial.legendre.leggauss(20)
    t = 0.5 * T * (x + 1)
    snap = P.polyval(t, P.polyder(a, 4))
    assert a @ snap_hessian(9, T) @ a == pytest.approx(0.5 * T * np.sum(w * snap**2), rel=1e-12)


def _independent_two_segment(W, T, order=9):
    """Snap integral by Gauss quadrature, constraints eliminated by a null-space basis."""
    width, x, w = order + 1, *np.polynomial.legendre.leggauss(20)

    def deriv_row(seg, r, tau):
        row = np.zeros(2 * width)
        basis = np.eye(width)
        row[seg * width:(seg + 1) * width] = [P.polyval(tau, P.polyder(e, r)) for e in basis]
        return row

    rows, rhs = [], []
    for seg in range(2):
        for tau, p in ((0.0, W[seg]), (T[seg], W[seg + 1])):
            rows.append(deriv_row(seg, 0, tau))
            rhs.append(p)
    for r in range(1, 6):
        rows.append(deriv_row(0, r, T[0]) - deriv_row(1, r, 0.0))
        rhs.append(0.0)
    for r in range(1, 5):
        rows += [deriv_row(0, r, 0.0), deriv_row(1, r, T[1])]
        rhs += [0.0, 0.0]
    A, b = np.array(rows), np.array(rhs)
    x0 = np.linalg.lstsq(A, b, rcond=None)[0]
    Z = null_space(A)

    def cost(z):
        c = x0 + Z @ z
        total = 0.0
        for seg in range(2):
            t = 0.5 * T[seg] * (x + 1)
            s = P.polyval(t, P.polyder(c[seg * width:(seg + 1) * width], 4))
            total += 0.5 * T[seg] * np.sum(w * s**2)
        return total

    res = minimize(cost, np.zeros(Z.shape[1]), method="BFGS", options={"gtol": 1e-10})
    return res.fun, x0 + Z @ res.x


def test_two_segments_match_scipy_minimisation():
    W, T = case(2, seed=11)
    traj = min_snap(W, T)
    ours = snap_cost(traj)
    for d in range(3):
        cost, _ = _independent_two_segment(W[:, d], T)
        assert ours[d] == pytest.approx(cost, rel=1e-6)


def test_time_scaling_invariance():
    W, T = case(4, seed=2)
    a, b = min_snap(W, T), min_snap(W, 3.0 * T)
    t = np.linspace(0, a.duration, 301)
    np.testing.assert_allclose(b.evaluate(3.0 * t), a.evaluate(t), atol=1e-9)
