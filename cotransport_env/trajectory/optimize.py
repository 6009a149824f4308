"""Algorithm 1: segment times under input and path constraints by coordinate descent (eq. 35).

``min J(T)`` over the segment times of the min-snap trajectory (eq. 34) through fixed waypoints,
with ``J = sum_i T_i`` (the paper) or ``J = snap(T) + rho sum_i T_i`` (the snap-and-time aim the
paper states, in the form of Richter, Bry and Roy 2016), subject to constraints sampled densely
along the whole trajectory.  As in Algorithm 1 they enter through the exterior penalty
``f(T) = J(T) / J(T0) + r P(T)``, ``r`` starting at 1 and multiplied by 10 per outer iteration,
and every coordinate is line-searched with ``T_j`` fixed for ``j != i``.

``P(T) = max(max_t delta(t), 0)`` over the normalised (dimensionless) violations:

- wrench (speed dependent): open loop ``(f - f_hi) / h``, ``(f_lo - f) / h`` with
  ``h = (f_hi - f_lo) / 2`` and ``(|tau| - tau_max) / tau_max``; closed loop the same with the
  bounds of eqs. (29)-(31) in place of the nominal values;
- corridor (geometric): ``(d - radius) / radius``, ``d`` the distance of the position from the
  waypoint polyline;
- clearance (geometric): ``(margin - c) / R`` with ``c`` the distance of the payload disc
  (radius ``R``, tilted along the flatness ``b3``) from the boxes
  (:mod:`cotransport_env.obstacles`).

Where the paper is silent (and why):

- Start (robustness).  Times proportional to the segment lengths, scaled uniformly to the
  smallest factor with zero wrench penalty (bisection on the factor).  A min-snap path does not
  change under a uniform time scaling, so this start is feasible for the wrench and keeps the
  shape of the length-proportional path (which stays near the polyline).  The paper's start
  ``T_i = T_max`` made the result depend on ``T_max`` (22.2, 24.6, 27.5 s for 8, 10, 12 on the
  Fig. 5 course) and left the waypoints by 10 m.
- Line search: SciPy's bounded Brent method on ``[T_i / 2, 2 T_i]`` clipped to
  ``[t_min, T_max]``, keeping the incumbent unless the search improves on it.  The bracket is
  local, so ``T_max`` only matters where it binds.
- Every outer iterate is stretched uniformly to zero wrench penalty (bisection again); the best
  such point with zero total penalty is the incumbent.  Converged: the incumbent's objective
  changed by less than ``rtol`` over an outer iteration and the iterate itself needs a
  stretch of less than ``1 + rtol`` (a larger ``r`` would not move it).
- The corridor radius and the clearance are tightened by ``GEOMETRY_MARGIN`` (5 mm) while
  optimising, so that an active geometric constraint met at the samples is still met between
  them (the sag between samples is about 0.3 mm at 32 samples per segment on our courses).
- Final check on a grid ``fine_factor`` times finer than the optimisation's: a last uniform
  stretch makes the wrench exactly feasible there (by bisection), and the geometric violations
  there are reported (``fine_violation``); ``success`` means all of them are <= 0 and no segment
  exceeds ``T_max``.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.optimize import OptimizeResult, brentq, minimize_scalar
from tqdm.auto import tqdm

from .. import obstacles as obst
from ..feasibility import ClosedLoopParams, closed_loop_wrench_bounds
from .arguments import check_algorithm1
from .flatness import NominalWrench, nominal_wrench
from .minsnap import min_snap, snap_cost
from .polynomial import PiecewisePolynomial

BRACKET = 2.0  # line search on [T_i / BRACKET, BRACKET T_i]
T_MAX_HEADROOM = 0.01  # projected: the penalty keeps T <= T_max / 1.01 for the final stretch
GEOMETRY_MARGIN = 0.005  # m, corridor and clearance tightened while optimising (see below)
GEOMETRIC = ("corridor", "clearance")  # constraint families a time scaling cannot change
STATUS = {0: "converged: the objective changed by less than rtol over an outer iteration at a "
             "nearly feasible iterate",
          1: "stopped at max_outer outer iterations before converging",
          2: "stopped at the max_seconds wall-time budget before converging"}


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


@dataclass(frozen=True)
class Constraints:
    """Everything ``delta(t)`` needs.  Wrench part: bounds, model and mode; geometric part:
    corridor radius about the waypoint polyline and the box obstacles for the payload disc.

    Attributes:
        box: net-wrench bounds.
        mass, inertia, gravity: kg, ``J`` (3,) diagonal or (3, 3) kg m^2, m/s^2.
        mode: ``"open_loop"`` or ``"closed_loop"`` (eqs. 29-31 with ``closed_loop`` params).
        polyline: waypoint positions (n+1, 3), m, inertial.
        corridor: largest distance from ``polyline``, m, or ``None`` for no corridor.
        obstacles: boxes (K, 2, 3), m, inertial, z down (:func:`obstacles.as_corners`).
        payload_radius, payload_thickness: the disc, m.
        clearance: smallest allowed disc-to-box distance, m.
    """

    box: WrenchBox
    mass: float = 2.0
    inertia: np.ndarray = field(default_factory=lambda: np.array([0.17, 0.17, 0.34]))
    gravity: float = 9.8
    mode: str = "open_loop"
    closed_loop: ClosedLoopParams | None = None
    polyline: np.ndarray | None = None
    corridor: float | None = None
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    payload_radius: float = 0.7
    payload_thickness: float = 0.1
    clearance: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in ("open_loop", "closed_loop"):
            raise ValueError(f"mode must be 'open_loop' or 'closed_loop', got {self.mode!r}")
        if self.corridor is not None and not self.corridor > 0:
            raise ValueError(f"corridor must be > 0 m or None, got {self.corridor}")
        if not self.clearance >= 0:
            raise ValueError(f"clearance must be >= 0 m, got {self.clearance}")


def sample_times(traj: PiecewisePolynomial, per_segment: int) -> np.ndarray:
    """``per_segment`` evenly spaced times in every segment plus the end, s, increasing."""
    tau = np.arange(per_segment) / per_segment
    t = traj.breaks[:-1, None] + traj.durations[:, None] * tau
    return np.append(t.reshape(-1), traj.duration)


def _wrench_delta(nom: NominalWrench, c: Constraints) -> np.ndarray:
    if c.mode == "open_loop":
        lo = hi = nom.thrust
        tau = np.linalg.norm(nom.torque, axis=-1)
    else:
        params = c.closed_loop if c.closed_loop is not None else ClosedLoopParams()
        cl = closed_loop_wrench_bounds(params, c.mass, c.inertia, nom.thrust, nom.jerk,
                                       nom.omega_dot)
        lo, hi, tau = cl.thrust_lo, cl.thrust_hi, cl.torque
    half = 0.5 * (c.box.f_hi - c.box.f_lo)
    return np.max(np.stack([(hi - c.box.f_hi) / half, (c.box.f_lo - lo) / half,
                            (tau - c.box.tau_max) / c.box.tau_max]), axis=0)


def violation(traj: PiecewisePolynomial, box: WrenchBox, mass: float, inertia: np.ndarray,
              gravity: float = 9.8, mode: str = "open_loop", closed_loop: Any = None,
              per_segment: int = 64) -> np.ndarray:
    """Normalised wrench violation ``delta(t)`` at the samples (<= 0 where satisfied).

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
    c = Constraints(box, mass, np.asarray(inertia, float), gravity, mode, closed_loop)
    t = sample_times(traj, per_segment)
    return _wrench_delta(nominal_wrench(traj, t, mass, c.inertia, gravity), c)


def violations(traj: PiecewisePolynomial, c: Constraints, per_segment: int = 64,
               ) -> dict[str, float]:
    """Worst normalised violation of each constraint family at the samples (<= 0: met).

    Returns:
        ``{"wrench", "corridor", "clearance"}`` (dimensionless, see the module docstring;
        ``-inf`` for an absent family) and ``"corridor_m"`` (largest distance from the
        polyline, m) and ``"clearance_m"`` (smallest disc-to-box distance, m).
    """
    t = sample_times(traj, per_segment)
    nom = nominal_wrench(traj, t, c.mass, c.inertia, c.gravity)
    wrench = _wrench_delta(nom, c)
    out = {"wrench": float(np.max(wrench)) if np.all(np.isfinite(wrench)) else np.inf,
           "corridor": -np.inf, "clearance": -np.inf, "corridor_m": 0.0, "clearance_m": np.inf}
    pos = traj.evaluate(t)[:, :3]
    if c.polyline is not None:
        out["corridor_m"] = float(np.max(obst.polyline_distance(pos, c.polyline)))
        if c.corridor is not None:
            out["corridor"] = (out["corridor_m"] - c.corridor) / c.corridor
    if len(c.obstacles):
        gap = obst.disc_clearance(pos, c.obstacles, c.payload_radius, c.payload_thickness,
                                  axes=nom.b3)
        out["clearance_m"] = float(np.min(gap))
        out["clearance"] = (c.clearance - out["clearance_m"]) / c.payload_radius
    return out


def penalty_of(v: dict[str, float], families: tuple[str, ...] = ("wrench", "corridor",
                                                                  "clearance")) -> float:
    """``P = max(max over the families, 0)`` of a :func:`violations` dict."""
    return max(max(v[k] for k in families), 0.0)


def _wrench_max(traj: PiecewisePolynomial, c: Constraints, per_segment: int) -> float:
    nom = nominal_wrench(traj, sample_times(traj, per_segment), c.mass, c.inertia, c.gravity)
    d = _wrench_delta(nom, c)
    return float(np.max(d)) if np.all(np.isfinite(d)) else np.inf


def stretch_factor(traj: PiecewisePolynomial, c: Constraints, per_segment: int = 64,
                   factor_max: float = 1e3) -> float:
    """Smallest uniform time factor ``s`` with zero wrench violation at the samples.

    ``traj.time_scaled(s)`` is the min-snap trajectory of the durations ``s T`` (eq. 34 is
    invariant to a common time scale), so no re-solve is needed.  The bracket grows by doubling
    (or shrinks by halving) from 1, then Brent's root finder (bisection-safeguarded) locates the
    boundary; the returned factor meets the bounds.  ``inf`` beyond ``factor_max``.
    """
    def g(s: float) -> float:
        return _wrench_max(traj.time_scaled(s), c, per_segment)

    if g(1.0) <= 0.0:
        hi, lo = 1.0, 0.5
        while g(lo) <= 0.0:
            hi, lo = lo, 0.5 * lo
            if hi < 1.0 / factor_max:
                return hi
    else:
        lo, hi = 1.0, 2.0
        while g(hi) > 0.0:
            lo, hi = hi, 2.0 * hi
            if hi > factor_max:
                return np.inf
    s = brentq(g, lo, hi, xtol=1e-12, rtol=1e-10)
    for _ in range(60):  # step to the feasible side of the boundary
        if g(s) <= 0.0:
            return float(s)
        s = min(s * (1.0 + 1e-9) + 1e-12, hi)
    return float(hi)


class _Problem:
    """The penalised objective of Algorithm 1 with an evaluation counter."""

    def __init__(self, waypoints: np.ndarray, c: Constraints, order: int, per_segment: int,
                 objective: str, rho: float, t_max: float, projected: bool) -> None:
        self.waypoints, self.c, self.order, self.per_segment = waypoints, c, order, per_segment
        self.objective, self.rho, self.t_max, self.projected = objective, rho, t_max, projected
        self.evaluations = 0
        self.unit = 1.0  # J(T0), set once T0 is known

    def trajectory(self, T: np.ndarray) -> PiecewisePolynomial:
        self.evaluations += 1
        return min_snap(self.waypoints, T, order=self.order)

    def evaluate(self, T: np.ndarray, per_segment: int | None = None) -> dict[str, float]:
        return violations(self.trajectory(T), self.c, per_segment or self.per_segment)

    def cost(self, T: np.ndarray, traj: PiecewisePolynomial | None = None) -> float:
        """``J(T)``: s (``"time"``) or m^2/s^7 (``"snap_time"``, rho in m^2/s^8)."""
        if self.objective == "time":
            return float(np.sum(T))
        traj = self.trajectory(T) if traj is None else traj
        return float(np.sum(snap_cost(traj)[:3]) + self.rho * np.sum(T))

    def stretch(self, T: np.ndarray, per_segment: int | None = None) -> float:
        return stretch_factor(self.trajectory(T), self.c, per_segment or self.per_segment)

    def merit(self, T: np.ndarray, r: float) -> float:
        """``J / J(T0) + r P``; projected: measured at the wrench-feasible stretch of ``T``."""
        traj = self.trajectory(T)
        if not self.projected:
            return self.cost(T, traj) / self.unit + r * penalty_of(
                violations(traj, self.c, self.per_segment))
        s = stretch_factor(traj, self.c, self.per_segment)
        if self.objective == "snap_time":
            s = max(s, 1.0)  # slower than the wrench boundary may pay off; faster may not
        if not np.isfinite(s):
            return np.inf
        traj, T = traj.time_scaled(s), s * T
        P = max(penalty_of(violations(traj, self.c, self.per_segment), GEOMETRIC),
                float(np.max(T)) / self.t_max - 1.0)
        return self.cost(T, traj) / self.unit + r * P

    def line_search(self, T: np.ndarray, i: int, r: float, bounds: tuple[float, float],
                    xatol: float) -> np.ndarray:
        def f(x: float) -> float:
            trial = T.copy()
            trial[i] = x
            return self.merit(trial, r)

        res = minimize_scalar(f, bounds=bounds, method="bounded", options={"xatol": xatol})
        out = T.copy()
        if res.fun < f(T[i]):
            out[i] = res.x
        return out


def initial_durations(waypoints: np.ndarray) -> np.ndarray:
    """Times proportional to the segment lengths (s per m, before scaling), shape (n,).

    Segments shorter than a tenth of the mean length get a tenth of the mean.
    """
    length = np.linalg.norm(np.diff(waypoints[:, :3], axis=0), axis=1)
    return np.maximum(length, 0.1 * max(float(np.mean(length)), 1e-3))


def optimize_durations(
    waypoints: np.ndarray,
    box: WrenchBox | None = None,
    mass: float = 2.0,
    inertia: np.ndarray = (0.17, 0.17, 0.34),
    gravity: float = 9.8,
    mode: str = "open_loop",
    closed_loop: Any = None,
    t_max: float | None = None,
    t_min: float = 0.05,
    *,
    corridor: float | None = 1.0,
    obstacles: Any = None,
    payload_radius: float = 0.7,
    payload_thickness: float = 0.1,
    clearance: float = 0.0,
    objective: str = "time",
    rho: float = 1.0,
    method: str = "projected",
    max_outer: int = 8,
    max_seconds: float | None = None,
    rtol: float = 1e-3,
    xatol: float = 1e-3,
    per_segment: int = 64,
    fine_factor: int = 16,
    order: int = 9,
    progress: bool = True,
) -> OptimizeResult:
    """Algorithm 1: shortest segment times whose min-snap trajectory meets the constraints.

    Args:
        waypoints: shape (n+1, 3) (or 4 with yaw), inertial, m, z down; consecutive positions
            at least ``arguments.SAME_POINT`` (1e-6 m) apart.
        box: net-wrench bounds (default :func:`fig5_box` for ``mass``, ``gravity``).
        mass, inertia, gravity: assembly mass (kg, > 0), ``J`` diagonal (3,) or (3, 3) kg m^2
            (positive definite), g (m/s^2, > 0).
        mode: ``"open_loop"`` or ``"closed_loop"`` (see :func:`violation`).
        closed_loop: :class:`cotransport_env.feasibility.ClosedLoopParams` for closed loop.
        t_max: largest segment time ``T_max`` (s), ``None`` for none.
        t_min: smallest segment time (s), > 0 (the paper's 0).
        corridor: largest distance from the waypoint polyline (m), ``None`` for none.
        obstacles: boxes, see :func:`cotransport_env.obstacles.as_corners`.
        payload_radius, payload_thickness: the payload disc for the clearance, m.
        clearance: smallest allowed distance from the disc to a box, m, >= 0.
        objective: ``"time"`` (``J = sum T``) or ``"snap_time"`` (``J = snap + rho sum T``).
        rho: time weight of ``"snap_time"``, m^2/s^8 (snap cost per second of flight), > 0.
        method: ``"projected"`` (default: every trial point of a line search is first stretched
            uniformly to zero wrench violation, so the penalty carries only the corridor,
            clearance and ``T_max``) or ``"penalty"`` (the paper's: every constraint in the
            penalty, line searches clipped to ``T_max``).
        max_outer: outer iterations (penalty updates) at most, >= 1.
        max_seconds: wall-time budget, checked after every line search; ``None`` for none.
        rtol: relative change of the objective that counts as converged.
        xatol: line-search tolerance on ``T_i``, s.
        per_segment: constraint samples per segment during the optimisation, >= 1.
        fine_factor: the final check uses ``fine_factor * per_segment`` samples, >= 16.
        order: polynomial order of eq. (34), >= 9.
        progress: show a tqdm bar over the line searches.

    Every argument is checked first (``trajectory.arguments.check_algorithm1``): a
    ``ValueError`` naming it and the allowed values.

    Returns:
        ``OptimizeResult`` with ``durations`` (n,) s (also ``x``), ``trajectory``,
        ``total_time`` s, ``initial_durations`` (n,) s (the scaled start), ``fun`` (``J``),
        ``violation`` and ``fine_violation`` (dicts of :func:`violations` at the optimisation
        samples and on the fine grid), ``penalty`` (on the fine grid), ``fine_stretch`` (the
        last uniform factor), ``history`` (one dict per outer iteration), ``converged``,
        ``success`` (every constraint met on the fine grid and ``T <= T_max``), ``status``
        (0 converged, 1 max_outer, 2 max_seconds), ``message``, ``nit``, ``nfev``,
        ``wall_time`` s.
    """
    check_algorithm1(locals())  # every argument, before any work
    waypoints = np.asarray(waypoints, float)
    t_max = np.inf if t_max is None else float(t_max)
    user = Constraints(fig5_box(mass, gravity) if box is None else box, mass,
                       np.asarray(inertia, float), gravity, mode, closed_loop,
                       polyline=waypoints[:, :3], corridor=corridor,
                       obstacles=obst.as_corners(obstacles), payload_radius=payload_radius,
                       payload_thickness=payload_thickness, clearance=clearance)
    c = replace(user, clearance=clearance + GEOMETRY_MARGIN, corridor=None if corridor is None
                else max(corridor - GEOMETRY_MARGIN, 0.5 * corridor))
    problem = _Problem(waypoints, c, order, per_segment, objective, rho,
                       t_max / (1.0 + T_MAX_HEADROOM), method == "projected")
    top = np.inf if method == "projected" else t_max  # projected: T_max in the penalty
    start = time.perf_counter()
    alpha = initial_durations(waypoints)
    T0 = np.minimum(np.maximum(problem.stretch(alpha) * alpha, t_min), t_max)
    problem.unit = problem.cost(T0)
    T, r, history = T0.copy(), 1.0, []
    least = (penalty_of(problem.evaluate(T0)), T0.copy())  # fallback if nothing is feasible
    best = T0.copy() if least[0] == 0.0 else None
    status, n = 1, len(T0)
    bar = tqdm(total=max_outer * n, disable=not progress, desc="Algorithm 1", leave=False)
    for outer in range(max_outer):
        previous = None if best is None else problem.cost(best)
        T = T if best is None else best.copy()  # restart from the feasible incumbent
        for i in range(n):
            bounds = (max(t_min, T[i] / BRACKET), min(top, BRACKET * T[i]))
            T = problem.line_search(T, i, r, bounds, xatol)
            bar.update(1)
            if max_seconds is not None and time.perf_counter() - start > max_seconds:
                status = 2
                break
        raw = problem.trajectory(T)
        iterate = penalty_of(violations(raw, c, per_segment))  # raw iterate, every family
        factor = stretch_factor(raw, c, per_segment)
        factor = max(factor, 1.0) if objective == "snap_time" else factor
        candidate = factor * T
        pen = (penalty_of(violations(raw.time_scaled(factor), c, per_segment))
               if np.isfinite(factor) else np.inf)
        if pen < least[0]:
            least = (pen, candidate)
        if (pen == 0.0 and np.all(candidate <= t_max)
                and (best is None or problem.cost(candidate) < problem.cost(best))):
            best = candidate
        history.append({"outer": outer, "r": r, "iterate_total_time": float(np.sum(T)),
                        "iterate_penalty": iterate, "stretch": factor,
                        "stretched_total_time": float(np.sum(candidate)),
                        "best_total_time": _total(best), "nfev": problem.evaluations,
                        "seconds": time.perf_counter() - start})
        bar.set_postfix(best_total=f"{_total(best):.3f}", iterate_penalty=f"{iterate:.1e}")
        if status == 2:
            break
        if (previous is not None and best is not None and factor <= 1.0 + rtol
                and abs(previous - problem.cost(best)) <= rtol * previous):
            status = 0
            break
        r *= 10.0
    bar.close()
    return _finish(problem, user, T0, least[1] if best is None else best, history, status,
                   start, t_max, fine_factor)


def check_options(**options: Any) -> None:
    """Check keyword arguments of :func:`optimize_durations` (all but ``waypoints``, which may
    not exist yet) before any work: one-line ``ValueError`` naming the argument."""
    signature = inspect.signature(optimize_durations)
    try:
        bound = signature.bind(None, **options)
    except TypeError as err:
        allowed = ", ".join(list(signature.parameters)[1:])
        raise ValueError(f"Algorithm 1 options: {err}; allowed: {allowed}") from None
    bound.apply_defaults()
    check_algorithm1(bound.arguments)


def _total(T: np.ndarray | None) -> float:
    return float("nan") if T is None else float(np.sum(T))


def _finish(problem: _Problem, user: Constraints, T0: np.ndarray, T: np.ndarray,
            history: list, status: int, start: float, t_max: float,
            fine_factor: int) -> OptimizeResult:
    """Fine-grid check and last uniform stretch; build the result (module docstring)."""
    fine = fine_factor * problem.per_segment
    traj = problem.trajectory(T)
    factor = stretch_factor(traj, problem.c, fine)
    if np.isfinite(factor) and factor > 1.0:
        traj = traj.time_scaled(factor)
    T = np.array(traj.durations)
    coarse = violations(traj, user, problem.per_segment)
    checked = violations(traj, user, fine)
    pen = penalty_of(checked)
    failed = [k for k in ("wrench", "corridor", "clearance") if checked[k] > 0.0]
    long = bool(np.any(T > t_max * (1 + 1e-12)))
    message = STATUS[status]
    if failed or long:
        message += "; NOT feasible: " + ", ".join(
            [f"{k} violated by {checked[k]:.3g} on the fine grid" for k in failed]
            + ([f"a segment exceeds T_max = {t_max:g} s"] if long else []))
    else:
        message += f"; feasible on a {fine}-samples-per-segment grid"
    return OptimizeResult(
        durations=T, x=T, trajectory=traj, total_time=float(np.sum(T)), fun=problem.cost(T),
        initial_durations=T0, initial_total_time=float(np.sum(T0)), violation=coarse,
        fine_violation=checked, penalty=pen, max_violation=float(checked["wrench"]),
        fine_stretch=float(max(factor, 1.0)) if np.isfinite(factor) else np.inf,
        history=history, converged=status == 0,
        success=not failed and not long, status=status, message=message, nit=len(history),
        nfev=problem.evaluations, wall_time=time.perf_counter() - start,
    )
