"""Mixing matrices and attachment layouts."""

import numpy as np
import pytest

from cotransport_env.physics.geometry import (
    centro_symmetry,
    control_mixing,
    mixing_matrix,
    perturb_layout,
    ring_layout,
)


def test_x_layout_is_eq1():
    r, c = 0.14, 0.02
    eq1 = np.array([[1, 1, 1, 1], [-r, r, r, -r], [r, -r, r, -r], [c, c, -c, -c]])
    np.testing.assert_array_equal(mixing_matrix("x", r, c), eq1)


def test_plus_layout_rotors_on_the_axes():
    M = mixing_matrix("+", 0.2, 0.02)
    np.testing.assert_allclose(M[1], [0, 0, -0.2, 0.2])  # tau_x = -y f
    np.testing.assert_allclose(M[2], [0.2, -0.2, 0, 0])  # tau_y = x f
    assert np.linalg.matrix_rank(M) == 4


def test_eq13_biased_row():
    """Third row of W_c carries the bias d (eq. 13) for any alpha."""
    d, a = 0.5, 0.7
    W = control_mixing(d, a, "x", 0.14, 0.02)
    np.testing.assert_allclose(W[2].mean(), d)
    np.testing.assert_allclose(W[0], 1.0)


@pytest.mark.parametrize("n", [2, 4, 8, 16, 4096])
def test_even_rings_are_centro_symmetric(n):
    d, a = ring_layout(n, 0.5, phase=0.3)
    sym = centro_symmetry(d, a)
    assert sym.symmetric and len(sym.pairs) == n // 2
    for i, j in sym.pairs:
        assert np.isclose(np.cos(a[i] - np.pi - a[j]), 1.0)


def test_odd_and_perturbed_layouts_are_not():
    d, a = ring_layout(5, 0.5)
    assert not centro_symmetry(d, a).symmetric
    d, a = ring_layout(8, 0.5)
    dp, ap = perturb_layout(d, a, 0.05, np.random.default_rng(0))
    shift = np.hypot(dp * np.cos(ap) - d * np.cos(a), dp * np.sin(ap) - d * np.sin(a))
    assert np.all(shift <= 0.05) and np.all(shift > 0)
    sym = centro_symmetry(dp, ap, tol=1e-6)
    assert not sym.symmetric and len(sym.unpaired) > 0
    assert centro_symmetry(dp, ap, tol=0.1).symmetric


def _pairwise_centro_symmetry(d, alpha, tol=1e-9):
    """The former O(N^2) pairing, kept as the reference: each robot in order takes the nearest
    free later robot (first among equal gaps) if it lies within tol of the opposite point."""
    p = np.stack([d * np.cos(alpha), d * np.sin(alpha)], axis=-1)
    free, pairs = list(range(len(d))), []
    while free:
        i = free.pop(0)
        gaps = [np.linalg.norm(p[j] + p[i]) for j in free]
        k = int(np.argmin(gaps)) if gaps else -1
        if k >= 0 and gaps[k] <= tol and d[i] > tol:
            pairs.append((i, free.pop(k)))
    paired = {i for pair in pairs for i in pair}
    return tuple(pairs), tuple(i for i in range(len(d)) if i not in paired)


def _same_as_pairwise(d, alpha, tol):
    sym = centro_symmetry(d, alpha, tol)
    pairs, unpaired = _pairwise_centro_symmetry(np.asarray(d, float), np.asarray(alpha, float),
                                                tol)
    assert (sym.pairs, sym.unpaired) == (pairs, unpaired)
    assert sym.symmetric == (not unpaired)
    return sym


def _layouts(rng):
    """Random, symmetric, perturbed-symmetric and crowded layouts (d, alpha)."""
    n = int(rng.integers(1, 25))
    yield rng.uniform(0, 1, n), rng.uniform(-np.pi, np.pi, n)
    d, a = ring_layout(2 * n, rng.uniform(0.1, 2), rng.uniform(-np.pi, np.pi))
    order = rng.permutation(2 * n)
    yield d[order], a[order]
    yield perturb_layout(d, a, 1e-7, rng)
    # few distinct sites, so that gaps tie and several robots compete for one partner
    sites = rng.integers(-2, 3, (n, 2)) * 0.25
    sites = np.concatenate([sites, -sites[rng.permutation(n)][: n // 2]])
    yield np.hypot(sites[:, 0], sites[:, 1]), np.arctan2(sites[:, 1], sites[:, 0])


def test_centro_symmetry_equals_the_pairwise_algorithm():
    """On random, symmetric, perturbed and crowded layouts, at tolerances on both sides of the
    gaps and exactly at them (a gap equal to tol pairs, the next float above does not)."""
    rng = np.random.default_rng(5)
    for _ in range(15):
        for d, a in _layouts(rng):
            p = np.stack([d * np.cos(a), d * np.sin(a)], -1)
            i, j = rng.integers(0, len(d), (2, 2))
            gaps = [float(np.linalg.norm(p[i[k]] + p[j[k]])) for k in range(2)]
            for tol in [0.0, 1e-9, 0.3] + gaps:
                _same_as_pairwise(d, a, tol)
            for tol in gaps:
                _same_as_pairwise(d, a, float(np.nextafter(tol, np.inf)))
                _same_as_pairwise(d, a, float(np.nextafter(tol, -np.inf)) if tol > 0 else 0.0)


def test_centro_symmetry_tolerance_edges():
    """Gap exactly tol pairs, one float less does not; d_i == tol cannot pair; equal gaps
    go to the lowest free index; greedy order decides a contested partner."""
    d, a = np.array([1.0, 1.0]), np.array([0.0, np.pi])
    gap = float(np.linalg.norm([np.cos(0.0) + np.cos(np.pi), np.sin(0.0) + np.sin(np.pi)]))
    assert gap > 0  # cos(pi) rounds, so the pair sits at a tiny but nonzero gap
    assert centro_symmetry(d, a, gap).pairs == ((0, 1),)
    assert centro_symmetry(d, a, float(np.nextafter(gap, 0))).pairs == ()
    d, a = np.array([0.5, -0.5]), np.zeros(2)  # exact opposites (a negative d, no rounding)
    assert centro_symmetry(d, a, 0.0).pairs == ((0, 1),)  # ... pair at tol 0
    assert centro_symmetry(d, a, 0.5).pairs == ()  # d_0 = tol: not > tol
    x = np.array([[1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    d, a = np.hypot(*x.T), np.arctan2(x[:, 1], x[:, 0])
    assert _same_as_pairwise(d, a, 1e-9).pairs == ((0, 1), (2, 3))
    x = np.array([[1.0, 0.0], [1.0, 0.1], [-1.0, -0.05]])  # 0 and 1 both 0.05 from -p_2
    d, a = np.hypot(*x.T), np.arctan2(x[:, 1], x[:, 0])
    assert _same_as_pairwise(d, a, 0.06).pairs == ((0, 2),)
    assert centro_symmetry([], [], 1e-9) == centro_symmetry(np.zeros(0), np.zeros(0))
    assert centro_symmetry([], []).symmetric


@pytest.mark.parametrize(("d", "alpha", "tol", "match"), [
    ([1.0, np.nan], [0.0, 1.0], 1e-9, "finite"),
    ([1.0, 1.0], [0.0, np.inf], 1e-9, "finite"),
    ([1.0, 1.0], [0.0], 1e-9, "same shape"),
    ([1.0, 1.0], [0.0, np.pi], -1.0, "tol = -1.0 is invalid; allowed: a finite number >= 0"),
    ([1.0, 1.0], [0.0, np.pi], np.nan, "tol = nan is invalid"),
])
def test_centro_symmetry_rejects_bad_input(d, alpha, tol, match):
    with pytest.raises(ValueError, match=match):
        centro_symmetry(d, alpha, tol)
