"""PiecewisePolynomial evaluation and the named references."""

import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from cotransport_env.config import ReferenceConfig
from cotransport_env.trajectory import (
    ORIGIN,
    PiecewisePolynomial,
    circle,
    circle_curve,
    compose,
    figure_eight,
    figure_eight_curve,
    hover,
    line,
    phase,
    reference_from_config,
)


def random_traj(rng, n_seg=3, n_dims=3, order=7):
    return PiecewisePolynomial(
        rng.normal(size=(n_seg, n_dims, order + 1)), rng.uniform(0.5, 2.0, n_seg)
    )


@pytest.mark.parametrize("n_dims,order", [(3, 9), (4, 5), (3, 0), (4, 12)])
def test_matches_numpy_polynomial(n_dims, order):
    rng = np.random.default_rng(0)
    traj = random_traj(rng, 4, n_dims, order)
    t = rng.uniform(0, traj.duration, size=(7, 5))
    d = traj.derivatives(t, 6)
    assert d.shape == (7, 7, 5, n_dims)
    seg = np.searchsorted(traj.breaks, t, side="right") - 1
    local = t - traj.breaks[seg]
    for k in range(7):
        np.testing.assert_allclose(traj.evaluate(t, k), d[k], atol=1e-12)
        for idx in np.ndindex(t.shape):
            for dim in range(n_dims):
                c = P.polyder(traj.coefficients[seg[idx], dim], k) if k <= order else [0.0]
                expect = P.polyval(local[idx], c)
                assert d[(k,) + idx + (dim,)] == pytest.approx(expect, rel=1e-10, abs=1e-10)


def test_derivatives_match_finite_differences():
    rng = np.random.default_rng(1)
    traj = random_traj(rng, 3, 4, 9)
    t = np.linspace(0.05, traj.duration - 0.05, 50)
    t = t[np.min(np.abs(t[:, None] - traj.breaks[None]), axis=1) > 1e-3]  # off the junctions
    h = 1e-6
    for k in range(5):
        fd = (traj.evaluate(t + h, k) - traj.evaluate(t - h, k)) / (2 * h)
        np.testing.assert_allclose(fd, traj.evaluate(t, k + 1), rtol=1e-6, atol=1e-5)


def test_hold_before_and_after():
    rng = np.random.default_rng(2)
    traj = random_traj(rng)
    start, end = traj.evaluate(0.0), traj.evaluate(traj.duration)
    np.testing.assert_allclose(traj.evaluate(np.array([-3.0, -1e-9])), [start, start])
    np.testing.assert_allclose(traj.evaluate(np.array([traj.duration + 1, 1e6])), [end, end])
    for k in range(1, 7):
        assert np.all(traj.evaluate(np.array([-1.0, traj.duration + 0.5]), k) == 0.0)
    assert traj.evaluate(0.3, 0).shape == (3,)
    assert traj.evaluate(np.zeros((2, 0)), 2).shape == (2, 0, 3)
    assert np.all(traj.evaluate(np.ones(3), 8) == 0.0)  # beyond the order


@pytest.mark.parametrize(
    "coefficients,durations,word",
    [
        (np.zeros((2, 3)), [1.0, 1.0], "coefficients"),
        (np.zeros((2, 2, 4)), [1.0, 1.0], "n_dims"),
        (np.zeros((2, 3, 4)), [1.0], "durations"),
        (np.zeros((2, 3, 4)), [1.0, 0.0], "durations"),
        (np.zeros((2, 3, 4)), [1.0, np.nan], "durations"),
        (np.full((1, 3, 4), np.inf), [1.0], "coefficients"),
    ],
)
def test_validation_names_argument(coefficients, durations, word):
    with pytest.raises(ValueError, match=word):
        PiecewisePolynomial(coefficients, durations)


def test_bad_derivative_order():
    traj = hover()
    with pytest.raises(ValueError, match="derivative"):
        traj.evaluate(0.0, -1)
    with pytest.raises(ValueError, match="max_order"):
        traj.derivatives(0.0, 1.5)


def test_time_scaled_is_same_path():
    rng = np.random.default_rng(3)
    traj = random_traj(rng)
    slow = traj.time_scaled(2.0)
    t = np.linspace(0, traj.duration, 11)
    np.testing.assert_allclose(slow.evaluate(2 * t), traj.evaluate(t), atol=1e-10)
    np.testing.assert_allclose(slow.evaluate(2 * t, 2), traj.evaluate(t, 2) / 4, atol=1e-9)


@pytest.mark.parametrize("kind", ["circle", "figure_eight"])
@pytest.mark.parametrize("laps", [1, 2])
def test_hermite_references_match_analytic(kind, laps):
    scale, period, height = 1.5, 8.0, 0.3
    build, curve = {"circle": (circle, circle_curve),
                    "figure_eight": (figure_eight, figure_eight_curve)}[kind]
    traj = build(scale, period, height, laps=laps)
    assert traj.duration == pytest.approx(laps * period + period / 2)
    t = np.linspace(0.0, traj.duration, 4001)
    exact = compose(curve(scale, height), phase(t, period, laps))
    d = traj.derivatives(t, 4)
    assert np.max(np.abs(d[0] - exact[0])) < 1e-6
    for k in range(1, 5):
        assert np.max(np.abs(d[k] - exact[k])) < 1e-6 * 10**k
    # C^4 at every junction
    left, right = traj.segment_end_derivatives(4)
    np.testing.assert_allclose(right[:, :-1], left[:, 1:], rtol=1e-7, atol=1e-7)


def test_phase_is_consistent_with_its_derivatives():
    t = np.linspace(0.01, 24.99, 3000)
    th = phase(t, 10.0, 2)
    for k in range(4):
        np.testing.assert_allclose(np.gradient(th[k], t)[2:-2], th[k + 1][2:-2], atol=2e-3)
    assert phase(np.array([0.0, 25.0]), 10.0, 2)[0] == pytest.approx([0, 4 * np.pi])


@pytest.mark.parametrize(
    "traj",
    [hover(3.0), line(2.0, 5.0, 3), circle(1.0, 10.0, 0.2), figure_eight(1.0, 10.0, 0.5, 2)],
    ids=["hover", "line", "circle", "figure_eight"],
)
def test_named_references_start_and_end_at_rest(traj):
    d = traj.derivatives(np.array([0.0, traj.duration]), 4)
    np.testing.assert_allclose(d[0, 0], ORIGIN, atol=1e-9)
    np.testing.assert_allclose(d[1:], 0.0, atol=1e-8)


def test_figure_eight_geometry():
    traj = figure_eight(2.0, 10.0, 0.4, laps=2)
    p = traj.evaluate(np.linspace(0, traj.duration, 5001))
    assert np.max(p[:, 0]) == pytest.approx(ORIGIN[0] + 2.0, abs=1e-6)
    assert np.min(p[:, 0]) == pytest.approx(ORIGIN[0] - 2.0, abs=1e-6)
    assert np.max(np.abs(p[:, 2] - ORIGIN[2])) == pytest.approx(0.4, abs=1e-6)
    # one lap per period while cruising
    v = traj.evaluate(np.array([6.0, 16.0]), 1)
    np.testing.assert_allclose(v[0], v[1], atol=1e-6)
    assert np.linalg.norm(v[0]) > 0.1


@pytest.mark.parametrize("name", ["hover", "line", "circle", "figure_eight"])
@pytest.mark.parametrize("duration", [3.0, 27.0])
def test_reference_from_config_covers_duration(name, duration):
    traj = reference_from_config(ReferenceConfig(name=name, period=6.0, height=0.2), duration)
    assert traj.duration >= duration
    np.testing.assert_allclose(traj.evaluate(0.0), ORIGIN, atol=1e-9)


def test_reference_from_config_unknown_name():
    with pytest.raises(ValueError, match="unknown"):
        reference_from_config(ReferenceConfig(name="spiral"), 5.0)


@pytest.mark.parametrize("name", ["waypoints", "fig5", "cluttered"])
def test_waypoint_courses(name):
    from cotransport_env.trajectory import COURSES

    traj = reference_from_config(ReferenceConfig(name=name), 5.0)
    waypoints, durations = COURSES[name]
    np.testing.assert_allclose(traj.evaluate(np.concatenate([[0.0], np.cumsum(durations)])),
                               waypoints, atol=1e-9)
    d = traj.derivatives(np.array([0.0, traj.duration]), 4)
    np.testing.assert_allclose(d[1:], 0.0, atol=1e-9)
    np.testing.assert_allclose(d[0, 0], ORIGIN)
