"""Episode metrics and the statistics that compare policies (pure NumPy/SciPy functions).

Per-episode metrics (:func:`episode_metrics`) from the per-step records of
``rollout.Episodes``: arrays (K, T) over K episodes and T control steps, NaN after a
termination (those steps are not flown and do not count).

| name        | unit | definition                                                            |
|-------------|------|-----------------------------------------------------------------------|
| rms_pos     | m    | RMS of ``|e_p|`` over the flown steps (whole episode)                 |
| ss_rms_pos  | m    | RMS of ``|e_p|`` over the steady-state window (:func:`steady_window`) |
| max_pos     | m    | max ``|e_p|`` over the flown steps                                    |
| rms_att     | -    | RMS of ``|e_R|`` (eq. 9) over the flown steps                         |
| settle_time | s    | :func:`settling_time` (inf if the error never stays inside the band)  |
| settled     | 0/1  | 1 if ``settle_time`` is finite                                        |
| success     | 0/1  | 1 if the episode was not terminated                                   |
| effort      | N    | RMS over flown steps of the per-step effort (thrust minus hover)      |
| fallbacks   | -    | allocation fallbacks over the episode, robot-steps                    |

Intervals (all two-sided, default 95 %):

- means of real-valued metrics: Student t (:func:`t_interval`);
- rates (success, settled): Wilson score (:func:`wilson_interval`), inside [0, 1];
- counts that cannot go negative (fallbacks): bootstrap percentile of the mean
  (:func:`bootstrap_interval`), inside [min, max] of the data;
- comparisons of two policies on the same seeds: the mean paired difference with a paired t
  interval, or a paired bootstrap (:func:`paired_difference`).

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


def episode_metrics(time: np.ndarray, pos_error: np.ndarray, att_error: np.ndarray,
                    effort: np.ndarray, fallbacks: np.ndarray, terminated: np.ndarray,
                    steady_fraction: float = 0.5, steady_start: float | None = None,
                    settle_threshold: float = SETTLE_THRESHOLD) -> dict[str, np.ndarray]:
    """The per-episode metrics of the module table, each (K,).

    Args:
        time: (T,) s; pos_error: (K, T) m; att_error: (K, T); effort: (K, T) N;
        fallbacks: (K, T) robots per step; terminated: (K,) bool.
        steady_fraction, steady_start: the window of ``ss_rms_pos`` (:func:`steady_window`).
        settle_threshold: m, band of ``settle_time``.
    """
    window = steady_window(time, steady_fraction, steady_start)
    settle = settling_time(pos_error, time, settle_threshold)
    return {
        "rms_pos": rms(pos_error),
        "ss_rms_pos": rms(pos_error, window),
        "max_pos": np.nanmax(np.where(np.isfinite(pos_error), pos_error, -np.inf), axis=-1),
        "rms_att": rms(att_error),
        "settle_time": settle,
        "settled": np.isfinite(settle).astype(float),
        "success": (~np.asarray(terminated, bool)).astype(float),
        "effort": rms(effort),
        "fallbacks": np.nansum(fallbacks, axis=-1),
    }


def t_interval(x: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t interval ``(mean, lo, hi)`` of the finite samples of ``x``."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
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
    """Rate ``p = successes / n`` and its Wilson score interval ``(p, lo, hi)`` in [0, 1].

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``z`` the normal
    quantile (Wilson 1927).
    """
    if n <= 0:
        return np.nan, np.nan, np.nan
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(p), float(max(0.0, centre - half)), float(min(1.0, centre + half))


def bootstrap_interval(x: np.ndarray, confidence: float = 0.95, resamples: int = 10_000,
                       seed: int = 0) -> tuple[float, float, float]:
    """Mean and bootstrap percentile interval ``(mean, lo, hi)`` of the finite samples of ``x``.

    The interval holds means of resamples, so it lies within [min x, max x]: never negative for
    counts.  ``seed`` fixes the resampling (``numpy.random.default_rng``).
    """
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return np.nan, np.nan, np.nan
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (resamples, len(x)))].mean(axis=1)
    lo, hi = np.percentile(means, [50 * (1 - confidence), 50 * (1 + confidence)])
    return float(np.mean(x)), float(lo), float(hi)


@dataclass(frozen=True)
class PairedDifference:
    """``a - b`` over the seeds where both are finite.

    Attributes:
        mean: mean difference; lo, hi: its interval; n: pairs used; method: "t" or "bootstrap".
        relative: ``mean(a) / mean(b) - 1`` over the same pairs.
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
    """Mean of ``a - b`` paired by episode (same seeds) with a paired interval.

    Args:
        a, b: (K,) per-episode metrics of two policies on the same seeds.
        method: "t" (Student t on the differences, as ``scipy.stats.ttest_rel``) or
            "bootstrap" (percentile interval of the mean difference, resampling pairs).
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples need equal 1-D shapes, got {a.shape} and {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok]
    if method == "t":
        m, lo, hi = t_interval(d, confidence)
    elif method == "bootstrap":
        m, lo, hi = bootstrap_interval(d, confidence, resamples, seed)
    else:
        raise ValueError(f"method must be 't' or 'bootstrap', got {method!r}")
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = float(np.mean(a[ok]) / np.mean(b[ok]) - 1.0) if ok.any() else np.nan
    return PairedDifference(m, lo, hi, int(ok.sum()), method, rel)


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
    ``settled``), plus ``median`` over all episodes (inf when half or more never settle).
    """
    out = {}
    for name, x in values.items():
        x = np.asarray(x, float)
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
