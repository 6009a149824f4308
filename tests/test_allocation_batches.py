"""The allocation over batches: any leading shape against one problem at a time, the bias
torque range against ``allocate`` with broadcasting, and all Numba threads against serial
slices, bit for bit (fallback rows included)."""

import numpy as np
import pytest

from cotransport_env.control import allocation as al
from tests.allocation_problems import C_YAW, F_MAX, LAYOUTS, infeasible_problems, random_shares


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
