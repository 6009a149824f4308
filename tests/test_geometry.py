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


@pytest.mark.parametrize("n", [2, 4, 8, 16])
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
