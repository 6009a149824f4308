"""The metric code against hand-computed cases and second implementations (scipy)."""

import numpy as np
import pytest
from scipy import stats

from cotransport_env import metrics


def test_paired_t_interval_by_hand_and_against_ttest_rel():
    a = np.array([3.0, 5.0, 4.0, 7.0])
    b = np.array([2.0, 3.0, 1.0, 3.0])  # differences 1, 2, 3, 4
    d = metrics.paired_difference(a, b)
    half = 3.182446305284263 * np.sqrt(5.0 / 3.0) / 2.0  # t_0.975(3) * sd / sqrt(n)
    assert d.mean == 2.5 and d.n == 4 and d.method == "t"
    assert np.isclose(d.lo, 2.5 - half, rtol=1e-12) and np.isclose(d.hi, 2.5 + half, rtol=1e-12)
    assert np.isclose(d.relative, 19 / 9 - 1)
    rng = np.random.default_rng(3)
    x, y = rng.normal(1.0, 0.3, 37), rng.normal(1.1, 0.3, 37)
    ci = stats.ttest_rel(x, y).confidence_interval(0.9)
    d = metrics.paired_difference(x, y, confidence=0.9)
    np.testing.assert_allclose([d.lo, d.hi], [ci.low, ci.high], rtol=1e-12)
    assert d.below_zero == (ci.high < 0)


def test_paired_difference_uses_every_pair_and_rejects_bad_input():
    d = metrics.paired_difference([1.0, 2.0, 3.0, 6.0], [0.0, 1.0, 5.0, 4.0])
    assert d.n == 4 and d.mean == 0.5  # (1 + 1 - 2 + 2) / 4: no pair dropped
    for a, b in (([1.0, np.nan], [0.0, 1.0]), ([1.0, 2.0], [np.inf, 1.0])):
        for method in ("t", "bootstrap"):
            with pytest.raises(ValueError, match="1 of 2 values are not finite"):
                metrics.paired_difference(a, b, method=method)
    with pytest.raises(ValueError, match="not finite"):
        metrics.t_interval([1.0, np.nan, 2.0])
    with pytest.raises(ValueError, match="equal 1-D shapes"):
        metrics.paired_difference([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="'t' or 'bootstrap'"):
        metrics.paired_difference([1.0, 2.0], [1.0, 3.0], method="z")


def test_paired_bootstrap():
    same = metrics.paired_difference(np.arange(10.0) + 0.5, np.arange(10.0), method="bootstrap")
    assert (same.mean, same.lo, same.hi) == (0.5, 0.5, 0.5)  # a constant difference
    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 1.0, 400)
    y = x - 0.2 + rng.normal(0.0, 0.5, 400)
    t, boot = (metrics.paired_difference(x, y, method=m) for m in ("t", "bootstrap"))
    assert boot.lo < boot.mean < boot.hi
    # For 400 near-normal differences the percentile bootstrap matches the t interval.
    np.testing.assert_allclose([boot.lo, boot.hi], [t.lo, t.hi], atol=0.1 * (t.hi - t.lo))


def test_steady_window_is_the_last_half():
    time = 0.01 * np.arange(1, 2001)  # 20 s episode, samples after each step
    w = metrics.steady_window(time)
    assert w.sum() == 1000 and np.isclose(time[w][0], 10.01) and w[-1]
    assert metrics.steady_window(time, start=15.0).sum() == 500
    assert metrics.steady_window(time, fraction=0.25).sum() == 500
    e = np.where(time <= 10.0, 1.0, 0.002)[None]
    m = metrics.episode_metrics(time, e, e, e, np.zeros_like(e), np.array([False]),
                                np.array([2000]), 1.0)
    assert np.isclose(m["ss_rms_pos"][0], 0.002, rtol=1e-12)
    assert np.isclose(m["rms_pos"][0], np.sqrt((1000 + 1000 * 0.002 ** 2) / 2000), rtol=1e-12)
    assert m["max_pos"][0] == 1.0
    with pytest.raises(ValueError, match="fraction"):
        metrics.steady_window(time, fraction=0.0)
    with pytest.raises(ValueError, match="after the last sample"):
        metrics.steady_window(time, start=20.0)


def test_settling_time():
    time = 0.01 * np.arange(1, 1001)
    decay = 0.1 * np.exp(-time)  # enters the 2 cm band after ln 5 = 1.609 s
    bounce = np.where((time > 3.0) & (time <= 4.0), 0.05, 0.001)  # leaves the band in (3, 4]
    never = np.full_like(time, 0.03)
    ended = np.where(time > 5.0, np.nan, 0.001)  # terminated at 5 s: never settles
    st = metrics.settling_time(np.stack([decay, bounce, never, ended]), time)
    assert np.isclose(st[0], 1.61) and np.isclose(st[1], 4.01)
    assert st[2] == np.inf and st[3] == np.inf
    assert metrics.settling_time(np.full(5, 0.001), time[:5]) == 0.01  # inside from the start


def test_rms_ignores_unflown_steps():
    x = np.array([[3.0, 4.0, np.nan, np.nan], [np.nan] * 4])
    r = metrics.rms(x)
    assert np.isclose(r[0], np.sqrt(12.5)) and np.isnan(r[1])


def test_wilson_interval_closed_form_and_scipy():
    p, lo, hi = metrics.wilson_interval(0, 10)
    z2 = stats.norm.ppf(0.975) ** 2
    assert p == 0.0 and lo == 0.0 and np.isclose(hi, z2 / (10 + z2))  # 0.2775
    for k, n in ((7, 10), (50, 50), (1, 37), (20, 50)):
        ci = stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
        np.testing.assert_allclose(metrics.wilson_interval(k, n)[1:], [ci.low, ci.high],
                                   rtol=1e-10, atol=1e-12)


def test_count_intervals_cannot_go_negative():
    counts = np.zeros(50)
    counts[[3, 17]] = [40.0, 120.0]  # rare, large fallback bursts
    m, lo, hi = metrics.t_interval(counts)
    assert lo < 0  # the normal-theory interval crosses zero: why counts use the bootstrap
    m, lo, hi = metrics.bootstrap_interval(counts)
    assert m == 3.2 and 0.0 <= lo < m < hi <= 120.0
    s = metrics.summarise({"fallbacks": counts, "success": np.r_[np.ones(49), 0.0],
                           "rms_pos": np.linspace(0.01, 0.02, 50),
                           "settle_time": np.r_[np.full(48, np.inf), 2.0, 4.0]})
    assert s["fallbacks"]["lo"] >= 0.0
    assert s["success"]["hi"] <= 1.0 and s["success"]["mean"] == 0.98
    assert np.isclose(s["rms_pos"]["mean"], 0.015)
    # settle_time: the mean over the 2 settled episodes, the median over all 50 (never: inf)
    assert s["settle_time"]["mean"] == 3.0 and s["settle_time"]["median"] == np.inf


def test_gap_closed_by_hand_and_its_undefined_cases():
    # baseline 25 mm, reference 22 mm, policy 23.5 mm: (25 - 23.5) / (25 - 22) = 1.5 / 3 = 0.5
    assert metrics.gap_closed(23.5, 25.0, 22.0) == pytest.approx(0.5)
    assert metrics.gap_closed(25.0, 25.0, 22.0) == 0.0  # no better than the baseline
    assert metrics.gap_closed(22.0, 25.0, 22.0) == pytest.approx(1.0)  # reaches the limit
    assert metrics.gap_closed(28.0, 25.0, 22.0) == pytest.approx(-1.0)  # 3 mm worse: -3 / 3
    assert metrics.gap_closed(21.0, 25.0, 22.0) == pytest.approx(4.0 / 3.0)  # beats the limit
    # gap <= 0 (reference no better than the baseline) or non-finite input: not defined
    assert np.isnan(metrics.gap_closed(20.0, 22.0, 22.0))
    assert np.isnan(metrics.gap_closed(20.0, 22.0, 25.0))
    assert np.isnan(metrics.gap_closed(np.nan, 25.0, 22.0))
    assert np.isnan(metrics.gap_closed(20.0, np.inf, 22.0))
    got = metrics.gap_closed(np.array([4.0, 1.0, 3.0]), np.array([4.1, 4.1, 3.0]),
                             np.array([1.3, 1.3, 3.5]))
    np.testing.assert_allclose(got, [0.1 / 2.8, 3.1 / 2.8, np.nan])


TIME = 0.01 * np.arange(1, 2001)  # a 20 s horizon at 100 Hz, samples after each step


def _crashed_at_half_time(tube_radius):
    """Episode 0 flies 1000 of 2000 steps at 1 mm and |e_R| 0.01, then terminates; episode 1
    flies all 2000 at the same errors."""
    e = np.full((2, 2000), 1e-3)
    a = np.full((2, 2000), 0.01)
    e[0, 1000:] = a[0, 1000:] = np.nan
    return metrics.episode_metrics(TIME, e, a, e, np.zeros_like(e), np.array([True, False]),
                                   np.array([1000, 2000]), tube_radius)


@pytest.mark.parametrize("r", [1.0, 0.3])
def test_a_crash_at_half_time_counts_the_rest_of_the_horizon_at_the_tube_radius(r):
    m = _crashed_at_half_time(r)
    assert m["rms_pos"][0] == pytest.approx(np.sqrt((1e-3 ** 2 + r ** 2) / 2), rel=1e-12)
    assert m["ss_rms_pos"][0] == pytest.approx(r, rel=1e-12)  # the last half was not flown
    assert m["max_pos"][0] == r
    assert m["rms_att"][0] == pytest.approx(np.sqrt((0.01 ** 2 + 1.0) / 2), rel=1e-12)
    assert m["success"].tolist() == [0.0, 1.0] and m["settled"].tolist() == [0.0, 1.0]
    assert m["settle_time"][0] == np.inf
    # the episode that flew on: its own errors; effort is over the flown steps only
    assert m["rms_pos"][1] == pytest.approx(1e-3) and m["ss_rms_pos"][1] == pytest.approx(1e-3)
    assert m["effort"][0] == pytest.approx(1e-3)


def test_a_crash_is_never_cheaper_than_flying_on():
    """Any flight inside the tube, cut at any step: the crashed copy scores no better on every
    error metric than the same flight flown to the end."""
    rng = np.random.default_rng(7)
    r = 0.8
    e = rng.uniform(0.0, r, (40, 2000))
    a = rng.uniform(0.0, 1.0, (40, 2000))  # |e_R| = sin(angle) <= 1
    steps = rng.integers(1, 2001, 40)
    cut = np.arange(2000) >= steps[:, None]
    flown = metrics.episode_metrics(TIME, e, a, e, e, np.zeros(40, bool), np.full(40, 2000), r)
    crashed = metrics.episode_metrics(TIME, np.where(cut, np.nan, e), np.where(cut, np.nan, a),
                                      e, e, np.ones(40, bool), steps, r)
    for k in ("rms_pos", "ss_rms_pos", "max_pos", "rms_att"):
        assert np.all(crashed[k] >= flown[k]), k
    assert crashed["success"].sum() == 0 and crashed["settled"].sum() == 0


def test_a_nonfinite_terminating_step_counts_and_a_nonfinite_flown_step_raises():
    e = np.full((2, 4), 1e-3)
    e[0, 2:] = np.nan  # "nonfinite" at step 2 (the terminating step), unflown after
    m = metrics.episode_metrics(TIME[:4], e, e, e, e, np.array([True, False]),
                                np.array([3, 4]), 0.5)
    assert m["rms_pos"][0] == pytest.approx(np.sqrt((2e-6 + 2 * 0.25) / 4))
    e[1, 1] = np.nan  # a flown step of an episode that was not terminated: a bug
    with pytest.raises(ValueError, match="pos_error: not finite at flown step 1 of episode 1"):
        metrics.episode_metrics(TIME[:4], e, e, e, e, np.array([True, False]),
                                np.array([3, 4]), 0.5)
    with pytest.raises(ValueError, match="do not fit"):  # not terminated, yet fewer steps
        metrics.count_crashes(np.ones((1, 4)), np.array([3]), np.array([False]), 1.0)


def test_attitude_error_max_is_the_largest_e_R_of_eq_9():
    """|vee(R_d^T R - R^T R_d)| / 2 = sin(angle) over random rotations: never above 1."""
    from scipy.spatial.transform import Rotation

    Q = Rotation.random(2000, random_state=1).as_matrix()  # R_d^T R
    A = Q - np.swapaxes(Q, 1, 2)
    e_R = 0.5 * np.stack([A[:, 2, 1], A[:, 0, 2], A[:, 1, 0]], axis=-1)
    norm = np.linalg.norm(e_R, axis=-1)
    assert norm.max() <= metrics.ATT_ERROR_MAX and norm.max() > 0.99


def test_a_terminated_episode_never_settles_even_inside_the_band():
    """The unflown steps count at the tube radius; with a tube narrower than the settling
    band they would sit inside it, yet a terminated episode still never settles (module
    table; issue 21 mutant: the termination check dropped)."""
    m = _crashed_at_half_time(0.5 * metrics.SETTLE_THRESHOLD)
    assert m["settle_time"][0] == np.inf and m["settled"][0] == 0.0
    assert np.isfinite(m["settle_time"][1]) and m["settled"][1] == 1.0
