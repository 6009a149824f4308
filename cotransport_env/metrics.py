"""Episode metrics and the statistics that compare policies (pure NumPy/SciPy functions).

Per-episode metrics (:func:`episode_metrics`) from the per-step records of
``rollout.Episodes``: arrays (K, T) over K episodes and T control steps of the horizon, NaN
after a termination (those steps were not flown).

A crash is never cheaper than flying (every episode counts over the whole horizon):

- position: every step of the horizon after a termination counts at ``env.tube_radius``, the
  largest error a flying episode can have (a larger one ends it with ``"tube"``);
- attitude: those steps count at :data:`ATT_ERROR_MAX` = 1, the largest value ``|e_R|`` of
  eq. (9) takes (``|e_R| = sin`` of the angle between R and R_des: 1 at 90 degrees, beyond
  the tilt limit of every scenario);
- the terminating step itself counts as recorded; where its record is not finite (a
  ``"nonfinite"`` termination) it counts at the same values;
- a terminated episode never settles, and it fails (``success`` 0).

So ``rms_pos``, ``ss_rms_pos``, ``max_pos`` and ``rms_att`` are finite for every episode, and
a non-finite error at a flown step is a bug: :func:`episode_metrics` raises.  ``effort`` and
``fallbacks`` describe what was flown (flown steps only); they are not scores.

| name        | unit | definition                                                            |
|-------------|------|-----------------------------------------------------------------------|
| rms_pos     | m    | RMS of ``|e_p|`` over the horizon (whole episode), crashes counted     |
| ss_rms_pos  | m    | the same over the steady-state window (:func:`steady_window`)         |
| max_pos     | m    | max ``|e_p|`` over the horizon, crashes counted                       |
| rms_att     | -    | RMS of ``|e_R|`` (eq. 9) over the horizon, crashes counted            |
| settle_time | s    | :func:`settling_time` (inf if the error never stays inside the band)  |
| settled     | 0/1  | 1 if ``settle_time`` is finite                                        |
| success     | 0/1  | 1 if the episode was not terminated                                   |
| effort      | N    | RMS over flown steps of the per-step effort (thrust minus hover)      |
| fallbacks   | -    | allocation fallbacks over the flown steps, robot-steps                |

Intervals (all two-sided, default 95 %):

- means of real-valued metrics: Student t (:func:`t_interval`);
- rates (success, settled): Wilson score (:func:`wilson_interval`), inside [0, 1];
- counts that cannot go negative (fallbacks): bootstrap percentile of the mean
  (:func:`bootstrap_interval`), inside [min, max] of the data;
- comparisons of two policies on the same seeds: the mean paired difference with a paired t
  interval, or a paired bootstrap (:func:`paired_difference`), over every episode.

The intervals take every value given: a non-finite one raises (episode metrics are finite by
construction, so it would be a bug upstream), except where a definition says otherwise
(``settle_time``'s mean is over the settled episodes, :func:`summarise`).

Share of the gap closed (:func:`gap_closed`), per cell and metric, from the means of a learned
policy ``p``, the better analytic baseline ``b`` and the centralised-information reference
``c`` (``baselines.centralised``, the limit a no-communication policy can approach):
``(b - p) / (b - c)``.  0 means no better than the baseline, 1 means as good as the reference
(above 1: better than it, below 0: worse than the baseline); not defined (NaN) when the gap
``b - c`` is not positive (the reference is no better than the baseline) or any mean is not
finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

SETTLE_THRESHOLD = 0.02  # m, the settling band of |e_p|
ATT_ERROR_MAX = 1.0  # the largest |e_R| of eq. (9): sin(90 deg); unflown steps count at it
RATES = ("success", "settled")
COUNTS = ("fallbacks",)


def rms(x: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """RMS over the last axis, ignoring NaN (unflown steps); NaN where nothing is left.

    Args:
        x: (..., T).
        mask: (T,) bool, only these steps (default all).
    """
    x = np.asarray(x, float)
    if mask is not None:
        x = x[..., np.asarray(mask, bool)]
    sq = x ** 2
    n = np.sum(np.isfinite(sq), axis=-1)
    total = np.nansum(sq, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.sqrt(total / np.maximum(n, 1)), np.nan)


def steady_window(time: np.ndarray, fraction: float = 0.5, start: float | None = None
                  ) -> np.ndarray:
    """(T,) bool mask of the steady-state window: ``time > start``.

    Args:
        time: (T,) s, increasing sample times (after each step).
        fraction: the last ``fraction`` of the episode, ``start = (1 - fraction) time[-1]``
            (0.5: the last half; with samples at dt, 2 dt, ..., T dt it holds T/2 samples).
        start: s, explicit window start (overrides ``fraction``).
    """
    time = np.asarray(time, float)
    if start is None:
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"steady fraction must be in (0, 1], got {fraction}")
        start = (1.0 - fraction) * time[-1]
    mask = time > start
    if not mask.any():
        raise ValueError(f"steady-state window start {start} s is after the last sample "
                         f"{time[-1]} s")
    return mask


def settling_time(error: np.ndarray, time: np.ndarray, threshold: float = SETTLE_THRESHOLD
                  ) -> np.ndarray:
    """First time after which ``error`` stays below ``threshold`` up to the last sample.

    Args:
        error: (..., T) m, NaN after a termination (a terminated episode never settles).
        time: (T,) s.
        threshold: m.

    Returns:
        (...) s: ``time[k]`` for the smallest k with ``error[k:] < threshold`` all true; inf if
        the last sample is outside the band (or NaN).
    """
    error = np.asarray(error, float)
    with np.errstate(invalid="ignore"):
        inside = error < threshold  # NaN compares False: outside
    # Index of the last sample outside the band, -1 if none.
    outside = ~inside
    T = error.shape[-1]
    last_out = np.where(outside.any(-1), T - 1 - np.argmax(outside[..., ::-1], axis=-1), -1)
    k = last_out + 1
    t = np.asarray(time, float)
    return np.where(k < T, t[np.minimum(k, T - 1)], np.inf)


def count_crashes(error: np.ndarray, steps: np.ndarray, terminated: np.ndarray,
                  value: float, name: str = "error") -> np.ndarray:
    """A per-step error over the whole horizon, the unflown steps counted at ``value``.

    Args:
        error: (K, T) per-step error, NaN after a termination.
        steps: (K,) int, steps flown (the terminating one included; T if not terminated).
        terminated: (K,) bool.
        value: what each step after a termination counts (module docstring), and the
            terminating step where its record is not finite.
        name: the record's name in the error message.

    Returns:
        (K, T), finite everywhere.

    Raises:
        ValueError: a flown step (other than a terminating one) is not finite, or ``steps``
            does not fit ``terminated`` (an episode that was not terminated flies all T steps).
    """
    error = np.asarray(error, float)
    steps, terminated = np.asarray(steps), np.asarray(terminated, bool)
    K, T = error.shape
    if steps.shape != (K,) or terminated.shape != (K,) or np.any(steps < 1) \
            or np.any(steps > T) or np.any(steps[~terminated] != T):
        raise ValueError(f"{name}: steps {steps.tolist()} and terminated "
                         f"{terminated.tolist()} do not fit {K} episodes of {T} steps")
    t = np.arange(T)
    unflown = t >= steps[:, None]
    last = terminated[:, None] & (t == steps[:, None] - 1) & ~np.isfinite(error)
    bad = ~unflown & ~last & ~np.isfinite(error)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise ValueError(f"{name}: not finite at flown step {j} of episode {k} "
                         f"({int(bad.sum())} such steps); a flown step always has a value")
    return np.where(unflown | last, float(value), error)


def episode_metrics(time: np.ndarray, pos_error: np.ndarray, att_error: np.ndarray,
                    effort: np.ndarray, fallbacks: np.ndarray, terminated: np.ndarray,
                    steps: np.ndarray, tube_radius: float, steady_fraction: float = 0.5,
                    steady_start: float | None = None,
                    settle_threshold: float = SETTLE_THRESHOLD) -> dict[str, np.ndarray]:
    """The per-episode metrics of the module table, each (K,), crashes counted.

    Args:
        time: (T,) s; pos_error: (K, T) m; att_error: (K, T); effort: (K, T) N;
        fallbacks: (K, T) robots per step, all NaN after a termination;
        terminated: (K,) bool; steps: (K,) int, steps flown (:func:`count_crashes`).
        tube_radius: m, ``env.tube_radius``: what an unflown step's ``|e_p|`` counts.
        steady_fraction, steady_start: the window of ``ss_rms_pos`` (:func:`steady_window`).
        settle_threshold: m, band of ``settle_time``.
    """
    terminated = np.asarray(terminated, bool)
    pos = count_crashes(pos_error, steps, terminated, tube_radius, "pos_error")
    att = count_crashes(att_error, steps, terminated, ATT_ERROR_MAX, "att_error")
    window = steady_window(time, steady_fraction, steady_start)
    settle = np.where(terminated, np.inf, settling_time(pos, time, settle_threshold))
    return {
        "rms_pos": rms(pos),
        "ss_rms_pos": rms(pos, window),
        "max_pos": np.max(pos, axis=-1),
        "rms_att": rms(att),
        "settle_time": settle,
        "settled": np.isfinite(settle).astype(float),
        "success": (~terminated).astype(float),
        "effort": rms(effort),
        "fallbacks": np.nansum(fallbacks, axis=-1),
    }


def _finite(x: np.ndarray, what: str) -> np.ndarray:
    """``x`` as a float array, every value finite (else a ValueError: every episode counts)."""
    x = np.asarray(x, float)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{what}: {int(np.sum(~np.isfinite(x)))} of {x.size} values are not "
                         "finite; every episode must count (a bug upstream)")
    return x


def t_interval(x: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t interval ``(mean, lo, hi)`` of the samples ``x`` (all finite, else a
    ValueError); NaN for no samples."""
    x = _finite(x, "t_interval")
    if len(x) == 0:
        return np.nan, np.nan, np.nan
    m = float(np.mean(x))
    if len(x) < 2:
        return m, m, m
    h = float(stats.t.ppf(0.5 + confidence / 2, len(x) - 1) * np.std(x, ddof=1)
              / np.sqrt(len(x)))
    return m, m - h, m + h


def wilson_interval(successes: float, n: int, confidence: float = 0.95
                    ) -> tuple[float, float, float]:
    """Rate ``p = successes / n`` and its Wilson score interval ``(p, lo, hi)`` in [0, 1]
    (Wilson 1927; ``scipy.stats.binomtest(...).proportion_ci(method="wilson")``).

    Args:
        successes: a whole number in [0, n]; n: trials (NaN for none).
    """
    if n <= 0:
        return np.nan, np.nan, np.nan
    k = int(round(successes))
    if k != successes or not 0 <= k <= n:
        raise ValueError(f"successes = {successes!r}; allowed: a whole number in [0, {n}]")
    ci = stats.binomtest(k, int(n)).proportion_ci(confidence, method="wilson")
    return k / n, float(ci.low), float(ci.high)


def bootstrap_interval(x: np.ndarray, confidence: float = 0.95, resamples: int = 10_000,
                       seed: int = 0) -> tuple[float, float, float]:
    """Mean and bootstrap percentile interval ``(mean, lo, hi)`` of the samples ``x`` (all
    finite, else a ValueError); NaN for no samples.

    The interval holds means of resamples, so it lies within [min x, max x]: never negative for
    counts.  ``seed`` fixes the resampling (``numpy.random.default_rng``).
    """
    x = _finite(x, "bootstrap_interval")
    if len(x) == 0:
        return np.nan, np.nan, np.nan
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (resamples, len(x)))].mean(axis=1)
    lo, hi = np.percentile(means, [50 * (1 - confidence), 50 * (1 + confidence)])
    return float(np.mean(x)), float(lo), float(hi)


@dataclass(frozen=True)
class PairedDifference:
    """``a - b`` over every pair of episodes (same seeds).

    Attributes:
        mean: mean difference; lo, hi: its interval; n: pairs used (every episode);
        method: "t" or "bootstrap"; relative: ``mean(a) / mean(b) - 1``.
    """

    mean: float
    lo: float
    hi: float
    n: int
    method: str
    relative: float

    @property
    def below_zero(self) -> bool:
        """Whether the whole interval is below zero (``a`` smaller than ``b``)."""
        return bool(self.hi < 0)


def paired_difference(a: np.ndarray, b: np.ndarray, confidence: float = 0.95,
                      method: str = "t", resamples: int = 10_000, seed: int = 0
                      ) -> PairedDifference:
    """Mean of ``a - b`` paired by episode (same seeds) with a paired interval, over all K
    pairs.

    Args:
        a, b: (K,) per-episode metrics of two policies on the same seeds, all finite (a
            non-finite value raises a ValueError: no pair is ever dropped).
        method: "t" (Student t on the differences, as ``scipy.stats.ttest_rel``) or
            "bootstrap" (percentile interval of the mean difference, resampling pairs).
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples need equal 1-D shapes, got {a.shape} and {b.shape}")
    if method not in ("t", "bootstrap"):
        raise ValueError(f"method must be 't' or 'bootstrap', got {method!r}")
    a, b = _finite(a, "paired_difference a"), _finite(b, "paired_difference b")
    d = a - b
    if method == "t":
        m, lo, hi = t_interval(d, confidence)
    else:
        m, lo, hi = bootstrap_interval(d, confidence, resamples, seed)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = float(np.mean(a) / np.mean(b) - 1.0) if len(a) else np.nan
    return PairedDifference(m, lo, hi, len(d), method, rel)


def gap_closed(policy: np.ndarray | float, baseline: np.ndarray | float,
               reference: np.ndarray | float) -> np.ndarray | float:
    """Share of the gap closed, ``(baseline - policy) / (baseline - reference)``, elementwise
    (module docstring); NaN where ``baseline - reference <= 0`` or an input is not finite.

    Args:
        policy, baseline, reference: means of one lower-is-better metric (same unit), e.g. the
            whole-episode RMS of a learned policy, of the better analytic baseline and of the
            centralised reference in one cell; arrays broadcast.
    """
    p, b, c = (np.asarray(x, float) for x in (policy, baseline, reference))
    gap = b - c
    ok = np.isfinite(p) & np.isfinite(gap) & (gap > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(ok, (b - p) / np.where(ok, gap, 1.0), np.nan)
    return float(out) if out.ndim == 0 else out


def summarise(values: dict[str, np.ndarray], confidence: float = 0.95
              ) -> dict[str, dict[str, float]]:
    """``{metric: {mean, lo, hi}}`` with the interval of the module docstring per metric.

    ``settle_time``: mean and t interval over the settled episodes only (their rate is
    ``settled``; NaN if none), plus ``median`` over all episodes (inf when half or more never
    settle).  Every other metric takes every episode (a non-finite value raises).
    """
    out = {}
    for name, x in values.items():
        x = np.asarray(x, float)
        if name == "settle_time":
            x = x[np.isfinite(x)]
        if name in RATES:
            m, lo, hi = wilson_interval(float(np.sum(x)), len(x), confidence)
        elif name in COUNTS:
            m, lo, hi = bootstrap_interval(x, confidence)
        else:
            m, lo, hi = t_interval(x, confidence)
        out[name] = {"mean": m, "lo": lo, "hi": hi}
    if "settle_time" in values:
        out["settle_time"]["median"] = float(np.median(values["settle_time"]))
    return out
