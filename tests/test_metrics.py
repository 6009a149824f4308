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


def test_paired_difference_drops_pairs_with_a_nan_and_rejects_bad_input():
    d = metrics.paired_difference([1.0, np.nan, 3.0, 6.0], [0.0, 1.0, np.inf, 4.0])
    assert d.n == 2 and d.mean == 1.5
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
    m = metrics.episode_metrics(time, e, e, e, np.zeros_like(e), np.array([False]))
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
                           "rms_pos": np.linspace(0.01, 0.02, 50)})
    assert s["fallbacks"]["lo"] >= 0.0
    assert s["success"]["hi"] <= 1.0 and s["success"]["mean"] == 0.98
    assert np.isclose(s["rms_pos"]["mean"], 0.015)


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
