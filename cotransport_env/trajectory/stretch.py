"""The smallest uniform time scaling of a trajectory that meets the wrench bounds.

A min-snap trajectory keeps its path under a uniform time scaling (eq. 34 is invariant to it),
so the smallest wrench-feasible scaling (:func:`stretch_factor`) needs no re-solve: the
derivatives at the samples are computed once and rescaled (``d^k sigma / dt^k`` by ``s^-k``),
and a root finder locates the factor where the worst wrench violation of
:mod:`.constraints` (``delta(t)`` at the samples) crosses zero.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ..control.se3 import thrust_direction_derivatives
from ..control.se3_rows import thrust_direction_row
from ..jit import kernel
from .constraints import (
    Constraints,
    nominal_delta,
    sample_times,
    sampled_derivatives,
    worst_delta,
    wrench_delta,
)
from .flatness import nominal_wrench
from .polynomial import PiecewisePolynomial

FACTOR_MAX = 2.0**20  # stretch_factor looks for factors in [2^-20, 2^20]
BRENT_ITERATIONS = 100  # scipy.optimize.brentq's default maxiter
BRENT_RTOL, BRENT_XTOL = 1e-10, 1e-12  # stretch_factor's root tolerances (xtol times lo)


def scaled_wrench_max(traj: PiecewisePolynomial, c: Constraints, per_segment: int = 64,
                      samples: np.ndarray | None = None) -> Any:
    """``g(s)``: the worst wrench violation of ``traj.time_scaled(s)`` at the samples, for an
    array of factors ``s`` (K,) at once; returns (K,), ``inf`` where not finite.

    The samples sit at the same fractions of every segment for any ``s``, so the derivatives
    are computed once (or given: ``samples``, :func:`sampled_derivatives` of orders 0..4):
    ``acc / s^2``, ``jerk / s^3``, ``snap / s^4``.  An inertia that is not isotropic about z
    needs the integrated yaw, which changes with ``s``: that case re-samples the scaled
    trajectory.
    """
    if not c.isotropic:
        def g_serial(s: np.ndarray) -> np.ndarray:
            return np.array([worst_delta(nominal_delta(nominal_wrench(
                traj.time_scaled(x), sample_times(traj.time_scaled(x), per_segment), c.mass,
                c.inertia, c.gravity), c)) for x in np.atleast_1d(s)])
        return g_serial
    if c.mode == "open_loop":
        worst = _open_loop_scaled(traj, c, per_segment, samples)
        return lambda s: np.array([worst(float(x)) for x in np.atleast_1d(s)])
    d = sampled_derivatives(traj, per_segment, 4) if samples is None else samples
    d = d[2:5, :, :3]
    a = float(np.asarray(c.inertia, float).reshape(-1)[0])
    up = c.gravity * np.array([0.0, 0.0, 1.0])

    def g(s: np.ndarray) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, float))[:, None, None]
        acc, jerk, snap = d[0] / s**2, d[1] / s**3, d[2] / s**4
        b3, _, d2b3 = thrust_direction_derivatives(acc, jerk, snap, c.gravity)
        along = np.sum(b3 * d2b3, axis=-1)  # |b3 x d2b3|^2 = |d2b3|^2 - (b3 . d2b3)^2
        dw = np.sqrt(np.maximum(np.sum(d2b3 * d2b3, axis=-1) - along * along, 0.0))
        thrust = c.mass * np.sqrt(np.sum((up - acc) ** 2, axis=-1))
        delta = wrench_delta(thrust, a * dw, np.sqrt(np.sum(jerk * jerk, axis=-1)), dw, c)
        worst = np.max(delta, axis=1)
        return np.where(np.all(np.isfinite(delta), axis=1), worst, np.inf)
    return g


def _open_loop_scaled(traj: PiecewisePolynomial, c: Constraints, per_segment: int,
                      samples: np.ndarray | None) -> Any:
    """:func:`scaled_wrench_max` for one factor at a time (float to float), open loop and
    ``J`` isotropic about z: one compiled pass over the samples per call."""
    d = sampled_derivatives(traj, per_segment, 4) if samples is None else samples
    d = np.ascontiguousarray(d[2:5, :, :3].transpose(0, 2, 1)).reshape(9, -1)
    a = float(np.asarray(c.inertia, float).reshape(-1)[0])
    box = c.box
    scratch = np.empty(d.shape[1])
    return lambda s: _open_loop_worst(d, s, c.mass, a, c.gravity, box.f_lo, box.f_hi,
                                      box.tau_max, scratch)


@kernel
def _open_loop_worst(d, s, mass, a, gravity, f_lo, f_hi, tau_max, scratch):
    """Worst open-loop :func:`wrench_delta` of the samples ``d`` (9, N: acc, jerk and snap
    along x, y, z at the factor 1, each row contiguous) time-scaled by ``s``; ``inf`` if any
    is not finite.  The stretch's root finder calls it ten times or so per trial point of
    Algorithm 1.  The deltas go to ``scratch`` (N,) first and are reduced after: without a
    reduction or an exit in it, LLVM vectorises the first loop (about five times faster, the
    same operations in the same order, so the same bits)."""
    half = 0.5 * (f_hi - f_lo)
    s2 = 1.0 / (s * s)
    s3, s4 = s2 / s, s2 * s2
    for i in range(d.shape[1]):
        a0, a1, a2 = d[0, i] * s2, d[1, i] * s2, d[2, i] * s2
        b0, b1, b2, _, _, _, e0, e1, e2 = thrust_direction_row(
            a0, a1, a2, d[3, i] * s3, d[4, i] * s3, d[5, i] * s3, d[6, i] * s4,
            d[7, i] * s4, d[8, i] * s4, gravity)
        along = b0 * e0 + b1 * e1 + b2 * e2
        dw = math.sqrt(max(e0 * e0 + e1 * e1 + e2 * e2 - along * along, 0.0))
        u2 = gravity - a2
        thrust = mass * math.sqrt(a0 * a0 + a1 * a1 + u2 * u2)
        scratch[i] = max((thrust - f_hi) / half, (f_lo - thrust) / half,
                         (a * dw - tau_max) / tau_max)
    worst = -math.inf
    for i in range(d.shape[1]):
        if not math.isfinite(scratch[i]):
            return math.inf
        worst = max(worst, scratch[i])
    return worst


def stretch_factor(traj: PiecewisePolynomial, c: Constraints, per_segment: int = 64,
                   factor_max: float = FACTOR_MAX, guess: float = 1.0,
                   samples: np.ndarray | None = None) -> float:
    """Smallest uniform time factor ``s`` with zero wrench violation at the samples.

    ``traj.time_scaled(s)`` is the min-snap trajectory of the durations ``s T`` (eq. 34 is
    invariant to a common time scale), so no re-solve is needed.  The bracket grows from
    ``guess`` by factors 1.03, 1.06, 1.12, ... (a good guess, such as the factor of a nearby
    trajectory, brackets in one or two evaluations), then Brent's root finder locates the
    boundary; the returned factor meets the bounds.  ``inf`` if ``factor_max`` does not;
    ``1 / factor_max`` if that already does.  ``samples``: :func:`sampled_derivatives` of
    ``traj`` (orders 0..4) when the caller has them.
    """
    if c.isotropic and c.mode == "open_loop":
        d = sampled_derivatives(traj, per_segment, 4) if samples is None else samples
        d = np.ascontiguousarray(d[2:5, :, :3].transpose(0, 2, 1)).reshape(9, -1)
        a = float(np.asarray(c.inertia, float).reshape(-1)[0])
        return float(_open_loop_stretch(d, c.mass, a, c.gravity, c.box.f_lo, c.box.f_hi,
                                        c.box.tau_max, float(factor_max), float(guess),
                                        np.empty(d.shape[1])))
    g = scaled_wrench_max(traj, c, per_segment, samples)
    return _stretch(lambda s: float(g(np.array([s]))[0]), factor_max, guess)


def _stretch(worst: Any, factor_max: float, guess: float) -> float:
    """:func:`stretch_factor` of the function ``worst`` (factor to the worst violation) in
    Python, with SciPy's ``brentq`` (:func:`_open_loop_stretch` is the compiled twin)."""
    known: dict[float, float] = {}

    def g1(s: float) -> float:  # brentq needs finite values
        # Brent's method starts from both ends of the bracket and the last step checks its
        # root: three of the ten or so values, known already.
        if s not in known:
            known[s] = min(worst(s), 1e300)
        return known[s]

    s0 = float(np.clip(guess, 1.0 / factor_max, factor_max))
    step, ok = 1.03, g1(s0) <= 0.0
    lo, hi = (max(s0 / step, 1.0 / factor_max), s0) if ok else (s0, min(s0 * step, factor_max))
    while (g1(lo) <= 0.0) if ok else (g1(hi) > 0.0):
        if ok and lo <= 1.0 / factor_max:
            return lo
        if not ok and hi >= factor_max:
            return np.inf
        step *= step
        lo, hi = ((max(lo / step, 1.0 / factor_max), lo) if ok
                  else (hi, min(hi * step, factor_max)))
    s = brentq(g1, lo, hi, xtol=BRENT_XTOL * lo, rtol=BRENT_RTOL, maxiter=BRENT_ITERATIONS)
    for _ in range(60):  # step to the feasible side of the boundary
        if g1(s) <= 0.0:
            return float(s)
        s = min(s * (1.0 + 1e-9) + 1e-12 * lo, hi)
    return hi



@kernel
def _open_loop_stretch(d, mass, a, gravity, f_lo, f_hi, tau_max, factor_max, guess, scratch):
    """:func:`stretch_factor` of the open loop with ``J`` isotropic about z in one compiled
    call: the same bracket, SciPy's ``brentq`` (its C code, ``scipy/optimize/Zeros/brentq.c``,
    step for step) and the same last steps, on :func:`_open_loop_worst` of the samples ``d``
    (9, N); each factor's value is computed once (Brent's method starts from both ends of the
    bracket and the last step checks its root: three of the ten or so, known already)."""
    known_s = np.empty(4 * BRENT_ITERATIONS)
    known_g = np.empty(4 * BRENT_ITERATIONS)
    count = 0

    def g1(x, count):
        for i in range(count):
            if known_s[i] == x:
                return known_g[i], count
        value = min(_open_loop_worst(d, x, mass, a, gravity, f_lo, f_hi, tau_max, scratch),
                    1e300)
        if count < known_s.shape[0]:
            known_s[count], known_g[count] = x, value
            count += 1
        return value, count

    s0 = min(max(guess, 1.0 / factor_max), factor_max)
    step = 1.03
    value, count = g1(s0, count)
    ok = value <= 0.0
    if ok:
        lo, hi = max(s0 / step, 1.0 / factor_max), s0
    else:
        lo, hi = s0, min(s0 * step, factor_max)
    while True:
        value, count = g1(lo if ok else hi, count)
        if not ((value <= 0.0) if ok else (value > 0.0)):
            break
        if ok and lo <= 1.0 / factor_max:
            return lo
        if not ok and hi >= factor_max:
            return math.inf
        step *= step
        if ok:
            lo, hi = max(lo / step, 1.0 / factor_max), lo
        else:
            lo, hi = hi, min(hi * step, factor_max)
    xtol, rtol = BRENT_XTOL * lo, BRENT_RTOL
    xpre, xcur = lo, hi
    xblk, fblk, spre, scur = 0.0, 0.0, 0.0, 0.0
    fpre, count = g1(xpre, count)
    fcur, count = g1(xcur, count)
    if fpre * fcur > 0:
        raise ValueError("f(a) and f(b) must have different signs")
    root = math.nan
    if fpre == 0:
        root = xpre
    elif fcur == 0:
        root = xcur
    else:
        for _ in range(BRENT_ITERATIONS):
            if fpre != 0 and fcur != 0 and ((fpre < 0) != (fcur < 0)):
                xblk, fblk = xpre, fpre
                spre = scur = xcur - xpre
            if abs(fblk) < abs(fcur):
                xpre, xcur, xblk = xcur, xblk, xcur
                fpre, fcur, fblk = fcur, fblk, fcur
            delta = (xtol + rtol * abs(xcur)) / 2
            sbis = (xblk - xcur) / 2
            if fcur == 0 or abs(sbis) < delta:
                root = xcur
                break
            if abs(spre) > delta and abs(fcur) < abs(fpre):
                if xpre == xblk:
                    stry = -fcur * (xcur - xpre) / (fcur - fpre)
                else:
                    dpre = (fpre - fcur) / (xpre - xcur)
                    dblk = (fblk - fcur) / (xblk - xcur)
                    stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
                if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                    spre, scur = scur, stry
                else:
                    spre, scur = sbis, sbis
            else:
                spre, scur = sbis, sbis
            xpre, fpre = xcur, fcur
            if abs(scur) > delta:
                xcur += scur
            else:
                xcur += delta if sbis > 0 else -delta
            fcur, count = g1(xcur, count)
        if math.isnan(root):
            raise RuntimeError("Failed to converge after 100 iterations")
    s = root
    for _ in range(60):  # step to the feasible side of the boundary
        value, count = g1(s, count)
        if value <= 0.0:
            return s
        s = min(s * (1.0 + 1e-9) + 1e-12 * lo, hi)
    return hi
