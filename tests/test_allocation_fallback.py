"""The allocation where problem (14) is infeasible or its input is not: the fallback against
SciPy's bounded least squares (``box_lsq`` as well, at an interior optimum), non-finite inputs
that give finite thrusts, and the direction of ``atan2`` where its arguments degenerate."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from cotransport_env.control import allocation as al
from tests.allocation_problems import (
    C_YAW,
    F_MAX,
    LAYOUTS,
    control_share,
    infeasible_problems,
    wc_independent,
)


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
