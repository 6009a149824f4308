"""Algorithm 1: segment times under input constraints by coordinate descent (eq. 35).

``min sum_i T_i`` over the segment times of the min-snap trajectory (eq. 34) through fixed
waypoints, subject to the wrench constraints sampled densely along the whole trajectory.  As in
Algorithm 1 the constraints enter through the exterior penalty ``f(T) = sum T + r P(T)`` with
``P(T) = max(max_t delta(t), 0)``, ``r`` starting at 1 and multiplied by 10 per outer iteration,
and every coordinate is line-searched on ``[t_min, T_max]`` with ``T_j`` fixed for ``j != i``.

Our choices where the paper is silent:

- The objective is measured in units of ``T_max``, ``f(T) = sum T / T_max + r P(T)``, so
  ``r = 1`` weighs a violation of 100 % of a bound like one segment's initial duration.  In
  seconds the first pass (r = 1) collapses the times into a region coordinate descent cannot
  leave; this unit gave the shortest feasible times on our courses among those we tried
  (T_max / 50, T_max / 10, T_max, n T_max).
- ``delta`` is the violation normalised by the size of each bound (dimensionless), so thrust and
  torque violations can be compared: open loop ``(f - f_hi) / h``, ``(f_lo - f) / h`` with
  ``h = (f_hi - f_lo) / 2`` and ``(|tau| - tau_max) / tau_max``; closed loop the same with the
  bounds of eqs. (29)-(31) in place of the nominal values.
- The line search is SciPy's bounded Brent method (golden-section steps safeguarded by parabolic
  interpolation), keeping the incumbent when the search does not improve on it.
- Converged: the total time changed by less than ``rtol`` over an outer iteration at zero
  penalty.  The anytime budget is ``max_outer`` iterations and ``max_seconds`` of wall time.
- An exterior penalty converges to feasibility only in the limit, so the returned durations are
  the best zero-penalty ones seen; if the last iterate is infeasible and better, its uniform time
  scaling that restores zero penalty (bisection on the factor) is taken instead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import OptimizeResult, minimize_scalar
from tqdm.auto import tqdm

from ..feasibility import ClosedLoopParams, closed_loop_wrench_bounds
from .flatness import nominal_wrench
from .minsnap import min_snap
from .polynomial import PiecewisePolynomial


@dataclass(frozen=True)
class WrenchBox:
    """Bounds on the net wrench of the assembly: thrust in [f_lo, f_hi] N, |tau| <= tau_max N m.

    Fig. 5-7 use ``[m g - 0.5, m g + 0.5]`` N and 0.01 N m (see :func:`fig5_box`).
    """

    f_lo: float
    f_hi: float
    tau_max: float


def fig5_box(mass: float = 2.0, gravity: float = 9.8) -> WrenchBox:
    """The fixed inner approximation of Fig. 5-7: ``f in [m g - 0.5, m g + 0.5]``, 0.01 N m."""
    return WrenchBox(mass * gravity - 0.5, mass * gravity + 0.5, 0.01)


def sample_times(traj: PiecewisePolynomial, per_segment: int) -> np.ndarray:
    """``per_segment`` evenly spaced times in every segment plus the end, s, increasing."""
    tau = np.arange(per_segment) / per_segment
    t = traj.breaks[:-1, None] + traj.durations[:, None] * tau
    return np.append(t.reshape(-1), traj.duration)


def violation(traj: PiecewisePolynomial, box: WrenchBox, mass: float, inertia: np.ndarray,
              gravity: float = 9.8, mode: str = "open_loop", closed_loop: Any = None,
              per_segment: int = 64) -> np.ndarray:
    """Normalised constraint violation ``delta(t)`` at the samples (<= 0 where satisfied).

    Args:
        traj: reference, inertial, m.
        box: net-wrench bounds.
        mass, inertia, gravity: assembly mass (kg), ``J`` (kg m^2), g (m/s^2).
        mode: ``"open_loop"`` (nominal wrench from flatness) or ``"closed_loop"`` (eqs. 29-31).
        closed_loop: :class:`cotransport_env.feasibility.ClosedLoopParams` for closed loop.
        per_segment: samples per segment.

    Returns:
        Shape (n_samples,).
    """
    t = sample_times(traj, per_segment)
    nom = nominal_wrench(traj, t, mass, inertia, gravity)
    if mode == "open_loop":
        lo = hi = nom.thrust
        tau = np.linalg.norm(nom.torque, axis=-1)
    elif mode == "closed_loop":
        params = closed_loop if closed_loop is not None else ClosedLoopParams()
        cl = closed_loop_wrench_bounds(params, mass, inertia, nom.thrust, nom.jerk, nom.omega_dot)
        lo, hi, tau = cl.thrust_lo, cl.thrust_hi, cl.torque
    else:
        raise ValueError(f"mode must be 'open_loop' or 'closed_loop', got {mode!r}")
    half = 0.5 * (box.f_hi - box.f_lo)
    return np.max(np.stack([(hi - box.f_hi) / half, (box.f_lo - lo) / half,
                            (tau - box.tau_max) / box.tau_max]), axis=0)


class _Problem:
    """The penalised objective of Algorithm 1 with an evaluation counter."""

    def __init__(self, waypoints: np.ndarray, kwargs: dict[str, Any], order: int) -> None:
        self.waypoints, self.kwargs, self.order = waypoints, kwargs, order
        self.evaluations = 0
        self.time_unit = 1.0  # s, set to the initial total time

    def penalty(self, T: np.ndarray) -> float:
        self.evaluations += 1
        traj = min_snap(self.waypoints, T, order=self.order)
        delta = violation(traj, **self.kwargs)
        return max(float(np.max(delta)), 0.0) if np.all(np.isfinite(delta)) else np.inf

    def line_search(self, T: np.ndarray, i: int, r: float, bounds: tuple[float, float],
                    xatol: float) -> np.ndarray:
        def f(x: float) -> float:
            trial = T.copy()
            trial[i] = x
            return float(np.sum(trial) / self.time_unit + r * self.penalty(trial))

        res = minimize_scalar(f, bounds=bounds, method="bounded", options={"xatol": xatol})
        out = T.copy()
        if res.fun < f(T[i]):
            out[i] = res.x
        return out

    def restore(self, T: np.ndarray, factor_max: float = 64.0) -> np.ndarray | None:
        """Smallest uniform scaling of ``T`` (bisection on the factor) with zero penalty."""
        if self.penalty(T) == 0.0:
            return T
        lo, hi = 1.0, 1.25
        while self.penalty(hi * T) > 0.0:
            lo, hi = hi, 2.0 * hi
            if hi > factor_max:
                return None
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if self.penalty(mid * T) == 0.0 else (mid, hi)
        return hi * T


def optimize_durations(
    waypoints: np.ndarray,
    box: WrenchBox | None = None,
    mass: float = 2.0,
    inertia: np.ndarray = (0.17, 0.17, 0.34),
    gravity: float = 9.8,
    mode: str = "open_loop",
    closed_loop: Any = None,
    t_max: float = 10.0,
    t_min: float = 0.05,
    max_outer: int = 8,
    max_seconds: float | None = None,
    rtol: float = 1e-3,
    xatol: float = 1e-3,
    per_segment: int = 64,
    order: int = 9,
    progress: bool = True,
) -> OptimizeResult:
    """Algorithm 1: shortest segment times whose min-snap trajectory meets the wrench bounds.

    Args:
        waypoints: shape (n+1, 3) (or 4 with yaw), inertial, m, z down.
        box: net-wrench bounds (default :func:`fig5_box` for ``mass``, ``gravity``).
        mass, inertia, gravity: assembly mass (kg), ``J`` diagonal (3,) or (3, 3) kg m^2, m/s^2.
        mode: ``"open_loop"`` or ``"closed_loop"`` (see :func:`violation`).
        closed_loop: :class:`cotransport_env.feasibility.ClosedLoopParams` for closed loop.
        t_max: ``T_max`` of Algorithm 1 (s): start value and upper end of every line search.
        t_min: lower end of the line search (s), > 0 (the paper's 0).
        max_outer: outer iterations (penalty updates) at most.
        max_seconds: wall-time budget, checked after every line search; ``None`` for none.
        rtol: relative change of the total time that counts as converged.
        xatol: line-search tolerance on ``T_i``, s.
        per_segment: constraint samples per segment.
        order: polynomial order of eq. (34).
        progress: show a tqdm bar over the line searches.

    Returns:
        ``OptimizeResult`` with ``durations`` (n,) s, ``x`` (same), ``trajectory``,
        ``total_time`` s, ``initial_total_time`` s, ``penalty`` (of the returned durations),
        ``max_violation``, ``history`` (one dict per outer iteration), ``converged``,
        ``success`` (zero penalty), ``status`` and ``message``, ``nit``, ``nfev``,
        ``wall_time`` s.
    """
    waypoints = np.asarray(waypoints, float)
    n = waypoints.shape[0] - 1
    if not 0 < t_min < t_max:
        raise ValueError(f"need 0 < t_min < t_max, got t_min={t_min}, t_max={t_max}")
    box = fig5_box(mass, gravity) if box is None else box
    kwargs = dict(box=box, mass=mass, inertia=np.asarray(inertia, float), gravity=gravity,
                  mode=mode, closed_loop=closed_loop, per_segment=per_segment)
    problem = _Problem(waypoints, kwargs, order)
    T = np.full(n, float(t_max))
    problem.time_unit = float(t_max)
    start, r, history, best = time.perf_counter(), 1.0, [], None
    if problem.penalty(T) == 0.0:
        best = T.copy()
    converged, out_of_time, status = False, False, "max_outer"
    bar = tqdm(total=max_outer * n, disable=not progress, desc="Algorithm 1", leave=False)
    for outer in range(max_outer):
        previous = float(np.sum(T))
        for i in range(n):
            T = problem.line_search(T, i, r, (t_min, t_max), xatol)
            bar.update(1)
            if max_seconds is not None and time.perf_counter() - start > max_seconds:
                out_of_time = True
                break
        pen = problem.penalty(T)
        if pen == 0.0 and (best is None or np.sum(T) < np.sum(best)):
            best = T.copy()
        history.append({"outer": outer, "r": r, "total_time": float(np.sum(T)), "penalty": pen,
                        "nfev": problem.evaluations, "seconds": time.perf_counter() - start})
        bar.set_postfix(total=f"{np.sum(T):.3f}", penalty=f"{pen:.2e}")
        if out_of_time:
            status = "max_seconds"
            break
        if pen == 0.0 and abs(previous - np.sum(T)) <= rtol * previous:
            converged, status = True, "converged"
            break
        r *= 10.0
    bar.close()
    return _finish(problem, T, best, history, converged, status, start, t_max * n)


def _finish(problem: _Problem, T: np.ndarray, best: np.ndarray | None, history: list,
            converged: bool, status: str, start: float, initial: float) -> OptimizeResult:
    """Pick the returned durations (see the module docstring) and build the result."""
    if best is None or np.sum(T) < np.sum(best):
        restored = problem.restore(T)
        if restored is not None and (best is None or np.sum(restored) < np.sum(best)):
            best = restored
    final = T if best is None else best
    traj = min_snap(problem.waypoints, final, order=problem.order)
    delta = violation(traj, **problem.kwargs)
    penalty = max(float(np.max(delta)), 0.0)
    messages = {"converged": "total time converged at zero penalty",
                "max_outer": "outer-iteration budget reached",
                "max_seconds": "wall-time budget reached"}
    return OptimizeResult(
        durations=final, x=final, trajectory=traj, total_time=float(np.sum(final)),
        initial_total_time=float(initial), penalty=penalty, max_violation=float(np.max(delta)),
        history=history, converged=converged, success=penalty == 0.0, status=status,
        message=messages[status] + ("" if penalty == 0.0 else "; no zero-penalty point found"),
        nit=len(history), nfev=problem.evaluations, wall_time=time.perf_counter() - start,
    )
