"""From box obstacles to a flyable reference: FMT* waypoints, shortcuts, then Algorithm 1.

Pipeline of :func:`plan` (inertial frame, z down, metres, seconds):

1. Geometric path for the payload centre by FMT* (Janson, Schmerling, Clark and Pavone 2015,
   the planner the paper used) over ``n_samples`` uniform samples of the free workspace.  A
   point is free when the horizontal payload disc keeps more than ``clearance + corridor`` from
   every box (:func:`cotransport_env.obstacles.disc_clearance`); an edge is free when its points
   every ``step`` metres are.  ``planner="fmt"`` (default) is our NumPy/SciPy implementation
   below, seeded by ``seed``; ``planner="ompl"`` runs OMPL's FMT* (``pip install
   cotransport-env[plan]``) with the same validity test.
2. Greedy shortcutting (keep the farthest visible waypoint) removes the sampling zig-zag.
3. Algorithm 1 (:func:`cotransport_env.trajectory.optimize_durations`) on those waypoints with
   the corridor radius ``corridor`` about them and the disc clearance (tilted along the
   flatness ``b3``) in its penalty.  A min-snap curve within ``corridor`` of a polyline that
   keeps ``clearance + corridor`` keeps ``clearance`` itself (distance is 1-Lipschitz), so the
   corridor makes the clearance reachable; the clearance term covers the tilt.  Before
   Algorithm 1, while its start (length-proportional times, see ``optimize_durations``)
   violates the corridor or the clearance, the midpoint of the segment that strays farthest
   from its chord is added as a waypoint (cheap: one min-snap solve per check); so Algorithm 1
   starts feasible.  If its result still fails the fine-grid check, the same refinement and a
   new run follow.  At most ``max_refinements`` insertions in all.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.optimize import OptimizeResult
from scipy.spatial import cKDTree

from . import obstacles as obst
from .trajectory import PiecewisePolynomial, WrenchBox, fig5_box, min_snap, optimize_durations
from .trajectory.arguments import SAME_POINT, check_number, check_point, invalid
from .trajectory.optimize import (
    Constraints,
    check_options,
    initial_durations,
    stretch_factor,
    violations,
)

START_SAMPLES = 32  # per segment, for the geometric check of Algorithm 1's start
GROUND_CLEARANCE = 0.5  # m, default lowest altitude of the sampled workspace (z <= -0.5)


def default_bounds(start: np.ndarray, goal: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Sampling box (2, 3), m: start, goal and obstacles expanded by 2 m horizontally and 1 m
    vertically, with z in [lowest - 1, -GROUND_CLEARANCE] (z down, ground at z = 0)."""
    pts = np.vstack([start, goal] + ([corners.reshape(-1, 3)] if len(corners) else []))
    lo, hi = pts.min(0) - [2.0, 2.0, 1.0], pts.max(0) + [2.0, 2.0, 1.0]
    hi[2] = -GROUND_CLEARANCE
    lo[2] = min(lo[2], min(start[2], goal[2]) - 1.0)
    return np.stack([lo, hi])


class FreeSpace:
    """Validity tests for the payload centre: the horizontal disc keeps more than ``margin``.

    Args:
        corners: boxes (K, 2, 3), m.
        bounds: sampling box (2, 3), m.
        radius, thickness: payload disc, m.
        margin: required disc-to-box distance, m.
        step: edge sampling step, m.
    """

    def __init__(self, corners: np.ndarray, bounds: np.ndarray, radius: float,
                 thickness: float, margin: float, step: float = 0.02) -> None:
        self.corners, self.bounds = corners, bounds
        self.radius, self.thickness, self.margin, self.step = radius, thickness, margin, step

    def points(self, p: np.ndarray) -> np.ndarray:
        """Bool (...,): inside ``bounds`` and clear."""
        inside = np.all((p >= self.bounds[0]) & (p <= self.bounds[1]), axis=-1)
        return inside & (obst.disc_clearance(p, self.corners, self.radius, self.thickness)
                         > self.margin)

    def segment(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight move from ``a`` to ``b`` (3,) stays free."""
        n = max(int(math.ceil(float(np.linalg.norm(b - a)) / self.step)) + 1, 2)
        return bool(np.all(self.points(a + np.linspace(0, 1, n)[:, None] * (b - a))))


def fmt_star(start: np.ndarray, goal: np.ndarray, free: FreeSpace, n_samples: int,
             rng: np.random.Generator, radius_factor: float = 1.5) -> np.ndarray | None:
    """FMT* (Janson et al. 2015, Alg. 2) from ``start`` to ``goal``; path (M, 3) or ``None``.

    Samples are uniform in ``free.bounds`` and rejected when not free, until ``n_samples``.
    The connection radius is ``r_n = radius_factor * 2 (1/d)^(1/d) (mu/zeta_d)^(1/d)
    (log n / n)^(1/d)`` with ``d = 3``, ``mu`` the free volume estimated from the rejection
    rate and ``zeta_3 = 4 pi / 3``; ``radius_factor > 1`` is the asymptotic-optimality
    condition.  Edges are collision-checked lazily, once per candidate connection.
    """
    lo, hi = free.bounds
    samples, drawn = [], 0
    while sum(len(s) for s in samples) < n_samples and drawn < 50 * n_samples:
        cand = rng.uniform(lo, hi, (n_samples, 3))
        drawn += n_samples
        samples.append(cand[free.points(cand)])
    pts = np.vstack([start[None], np.vstack(samples)[:n_samples], goal[None]])
    n, d = len(pts), 3
    mu = float(np.prod(hi - lo)) * (n - 2) / max(drawn, 1)
    r = (radius_factor * 2 * (1 / d) ** (1 / d) * (mu / (4 * math.pi / 3)) ** (1 / d)
         * (math.log(n) / n) ** (1 / d))
    tree = cKDTree(pts)
    near = tree.query_ball_point(pts, r)
    cost = np.full(n, np.inf)
    parent = np.full(n, -1)
    unvisited = np.ones(n, bool)
    is_open = np.zeros(n, bool)
    cost[0], unvisited[0], is_open[0] = 0.0, False, True
    heap, z, g = [(0.0, 0)], 0, n - 1
    while z != g:
        for x in [x for x in near[z] if unvisited[x]]:
            ys = [y for y in near[x] if is_open[y]]
            c = cost[ys] + np.linalg.norm(pts[ys] - pts[x], axis=1)
            y = ys[int(np.argmin(c))]
            if free.segment(pts[y], pts[x]):
                cost[x], parent[x] = float(np.min(c)), y
                unvisited[x], is_open[x] = False, True
                heapq.heappush(heap, (cost[x], x))
        is_open[z] = False
        while heap and not is_open[heap[0][1]]:
            heapq.heappop(heap)
        if not heap:
            return None
        z = heap[0][1]
    path = [g]
    while path[-1] != 0:
        path.append(int(parent[path[-1]]))
    return pts[path[::-1]]


def ompl_fmt(start: np.ndarray, goal: np.ndarray, free: FreeSpace, n_samples: int,
             seed: int, seconds: float = 10.0) -> np.ndarray | None:
    """OMPL's FMT* with the same validity test (needs the optional ``ompl`` package)."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as err:
        raise ImportError("planner='ompl' needs OMPL: pip install 'cotransport-env[plan]'") from err
    ou.setLogLevel(ou.LogLevel.LOG_WARN)
    ou.RNG.setSeed(int(seed) + 1)  # OMPL treats seed 0 as "unset"
    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for k in range(3):
        bounds.setLow(k, float(free.bounds[0, k]))
        bounds.setHigh(k, float(free.bounds[1, k]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: bool(free.points(np.array([s[0], s[1], s[2]]))))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(free.step / float(np.max(free.bounds[1]
                                                                    - free.bounds[0])))
    a, b = space.allocState(), space.allocState()
    for k in range(3):
        a[k], b[k] = float(start[k]), float(goal[k])
    ss.setStartAndGoalStates(a, b)
    planner = og.FMT(si)
    planner.setNumSamples(int(n_samples))
    ss.setPlanner(planner)
    if not ss.solve(seconds) or not ss.haveExactSolutionPath():
        return None
    path = ss.getSolutionPath()
    return np.array([[path.getState(i)[k] for k in range(3)]
                     for i in range(path.getStateCount())])


def shortcut(path: np.ndarray, free: FreeSpace) -> np.ndarray:
    """Greedy shortcutting: from each kept waypoint jump to the farthest visible one."""
    keep, i = [0], 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not free.segment(path[i], path[j]):
            j -= 1
        keep.append(j)
        i = j
    return path[keep]


def _refine(waypoints: np.ndarray, traj: PiecewisePolynomial) -> np.ndarray:
    """Add the midpoint of the segment whose curve strays farthest from its own chord."""
    t = np.linspace(0.0, 1.0, 65)
    worst = []
    for i, (t0, T) in enumerate(zip(traj.breaks[:-1], traj.durations, strict=True)):
        p = traj.evaluate(t0 + t * T)[:, :3]
        worst.append(float(np.max(obst.polyline_distance(p, waypoints[i: i + 2]))))
    i = int(np.argmax(worst))
    return np.insert(waypoints, i + 1, 0.5 * (waypoints[i] + waypoints[i + 1]), axis=0)


def _start_trajectory(waypoints: np.ndarray, c: Constraints) -> PiecewisePolynomial | None:
    """Algorithm 1's start (length-proportional times stretched to the wrench bounds) if it
    violates the corridor or the clearance, else ``None``."""
    alpha = initial_durations(waypoints)
    traj = min_snap(waypoints, alpha)
    s = stretch_factor(traj, c, START_SAMPLES)
    traj = traj.time_scaled(s) if np.isfinite(s) else traj
    v = violations(traj, c, START_SAMPLES)
    return traj if max(v["corridor"], v["clearance"]) > 0.0 else None


def _check_arguments(start: object, goal: object, bounds: object, planner: object,
                     n_samples: object, seed: object, max_refinements: object,
                     ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`plan_path`'s own arguments (Algorithm 1's go to ``check_options``); returns
    ``start`` and ``goal`` as (3,) arrays."""
    start, goal = check_point("start", start), check_point("goal", goal)
    if np.linalg.norm(goal - start) < SAME_POINT:
        raise invalid("goal", goal, f"a point at least {SAME_POINT:g} m from start = "
                      f"{start.tolist()} (there is no path to plan)")
    if bounds is not None:
        try:
            b = np.asarray(bounds, float)
        except (TypeError, ValueError, OverflowError):
            b = np.zeros(0)
        if b.shape != (2, 3) or not (np.all(np.isfinite(b)) and np.all(b[0] < b[1])):
            raise invalid("bounds", bounds, "None or [[x, y, z] min, [x, y, z] max], finite, m, "
                          "min < max")
    if planner not in ("fmt", "ompl"):
        raise invalid("planner", planner, "'fmt' or 'ompl'")
    check_number("n_samples", n_samples, 1, integer=True)
    check_number("seed", seed, 0, integer=True)
    check_number("max_refinements", max_refinements, 0, integer=True)
    return start, goal


def plan_path(start: np.ndarray, goal: np.ndarray, obstacles: Any, box: WrenchBox | None = None,
              *, bounds: np.ndarray | None = None, payload_radius: float = 0.7,
              payload_thickness: float = 0.1, clearance: float = 0.1, corridor: float = 0.15,
              planner: str = "fmt", n_samples: int = 1500, seed: int = 0,
              max_refinements: int = 4, mass: float = 2.0,
              inertia: np.ndarray = (0.17, 0.17, 0.34), gravity: float = 9.8,
              **algorithm1: Any) -> OptimizeResult:
    """Plan from ``start`` to ``goal`` (3,) m around ``obstacles``; the full result.

    Args:
        start, goal: payload centre positions, m, inertial, z down; both must be free, and
            apart.
        obstacles: boxes, see :func:`cotransport_env.obstacles.as_corners`.
        box: net-wrench bounds for Algorithm 1 (default: Fig. 5-7's for ``mass``).
        bounds: sampling box (2, 3) m (default :func:`default_bounds`).
        payload_radius, payload_thickness: the payload disc, m.
        clearance: smallest disc-to-box distance of the trajectory, m, >= 0.
        corridor: largest distance of the trajectory from the waypoint polyline, m, > 0.
        planner: ``"fmt"`` (ours, NumPy) or ``"ompl"`` (OMPL's FMT*, optional extra ``plan``).
        n_samples: FMT* samples, >= 1.
        seed: integer >= 0, seeds the sampler (``numpy.random.default_rng(seed)``; OMPL's RNG
            for "ompl").
        max_refinements: waypoint insertions when Algorithm 1's result is not feasible,
            >= 0.
        mass, inertia, gravity: assembly model for the wrench bounds (kg > 0, kg m^2, m/s^2).
        algorithm1: further keyword arguments of ``optimize_durations`` (``t_max``,
            ``per_segment``, ``objective``, ...).

    Every argument is checked before any work: a ``ValueError`` naming it and the allowed
    values.

    Returns:
        ``OptimizeResult`` with ``trajectory`` (``None`` if no path), ``waypoints`` (m, (M, 3)),
        ``raw_path`` (FMT* vertices), ``optimization`` (Algorithm 1's last result),
        ``refinements``, ``success``, ``message``.
    """
    corners = obst.as_corners(obstacles)
    start, goal = _check_arguments(start, goal, bounds, planner, n_samples, seed,
                                   max_refinements)
    options = {"progress": False, **algorithm1}
    check_options(box=box, mass=mass, inertia=inertia, gravity=gravity, corridor=corridor,
                  payload_radius=payload_radius, payload_thickness=payload_thickness,
                  clearance=clearance, **options)
    bounds = default_bounds(start, goal, corners) if bounds is None else np.asarray(bounds,
                                                                                   float)
    free = FreeSpace(corners, bounds, payload_radius, payload_thickness, clearance + corridor)
    for name, p in (("start", start), ("goal", goal)):
        if not free.points(p):
            raise ValueError(f"{name} {p.tolist()} is not free: the payload disc must keep "
                             f"clearance + corridor = {clearance + corridor} m from every box "
                             f"and lie inside bounds {bounds.tolist()}")
    if planner == "fmt":
        raw = fmt_star(start, goal, free, n_samples, np.random.default_rng(seed))
    else:
        raw = ompl_fmt(start, goal, free, n_samples, seed)
    if raw is None:
        return OptimizeResult(trajectory=None, waypoints=None, raw_path=None, optimization=None,
                              refinements=0, success=False,
                              message=f"{planner}: no path found with {n_samples} samples")
    waypoints = shortcut(raw, free)
    user = Constraints(fig5_box(mass, gravity) if box is None else box, mass,
                       np.asarray(inertia, float), gravity, polyline=None, corridor=corridor,
                       obstacles=corners, payload_radius=payload_radius,
                       payload_thickness=payload_thickness, clearance=clearance)
    refinement = 0
    while refinement < max_refinements:  # cheap: make Algorithm 1's start feasible first
        start_traj = _start_trajectory(waypoints, replace(user, polyline=waypoints[:, :3]))
        if start_traj is None:
            break
        waypoints, refinement = _refine(waypoints, start_traj), refinement + 1
    while True:
        res = optimize_durations(waypoints, box, mass, inertia, gravity, corridor=corridor,
                                 obstacles=corners, payload_radius=payload_radius,
                                 payload_thickness=payload_thickness, clearance=clearance,
                                 **options)
        if res.success or refinement >= max_refinements:
            break
        waypoints, refinement = _refine(waypoints, res.trajectory), refinement + 1
    return OptimizeResult(trajectory=res.trajectory, waypoints=waypoints, raw_path=raw,
                          optimization=res, refinements=refinement, success=bool(res.success),
                          message=f"{len(waypoints)} waypoints, {refinement} refinements; "
                                  f"Algorithm 1: {res.message}")


def plan(start: np.ndarray, goal: np.ndarray, obstacles: Any, box: WrenchBox | None = None,
         **kwargs: Any) -> PiecewisePolynomial:
    """:func:`plan_path`'s trajectory; raises ``RuntimeError`` with the reason if it is not
    feasible (no path, or Algorithm 1's result fails the fine-grid check)."""
    res = plan_path(start, goal, obstacles, box, **kwargs)
    if not res.success:
        raise RuntimeError(f"plan: {res.message}")
    return res.trajectory


def fig10_course() -> dict[str, np.ndarray]:
    """A Fig. 10 style world (our numbers; the paper's are unpublished), m, z down.

    Two walls leave a 2.6 m wide corridor along x in [3, 7] (the workspace is closed at
    y = +-3.5), then a wall across the whole width at x in [10, 10.3] occupies altitudes
    1.6-4.5 m, so the payload must pass under it (the disc's centre at most about 1.3 m high).
    Returns ``start``, ``goal`` (3,), ``obstacles`` (3, 2, 3) and ``bounds`` (2, 3).
    """
    return {
        "start": np.array([0.0, 0.0, -2.0]),
        "goal": np.array([14.0, 0.0, -2.0]),
        "obstacles": np.array([
            [[3.0, 1.3, -4.5], [7.0, 3.5, 0.0]],
            [[3.0, -3.5, -4.5], [7.0, -1.3, 0.0]],
            [[10.0, -3.5, -4.5], [10.3, 3.5, -1.6]],
        ]),
        "bounds": np.array([[-1.0, -3.5, -4.0], [15.0, 3.5, -0.5]]),
    }


CLUTTERED_PLAN = {"clearance": 0.3, "corridor": 0.15, "payload_radius": 0.7,
                  "payload_thickness": 0.1, "per_segment": 32, "seed": 0}
"""The settings of the stored ``cluttered`` reference (``trajectory.references``): 0.3 m of
clearance leaves room for tracking errors and the 5 cm attachment perturbations of
``paper_robust`` (the disc grows to 0.75 m there)."""


def cluttered_course() -> OptimizeResult:
    """Plan the stored ``cluttered`` reference again: :func:`plan_path` on
    :func:`fig10_course` with :data:`CLUTTERED_PLAN` (about 5 s).  Its ``waypoints`` and
    ``trajectory.durations`` are ``references.CLUTTERED_WAYPOINTS`` and
    ``CLUTTERED_DURATIONS``; ``configs/cluttered.yaml`` lists the same boxes."""
    course = fig10_course()
    return plan_path(course["start"], course["goal"], course["obstacles"],
                     bounds=course["bounds"], **CLUTTERED_PLAN)


def random_course(rng: np.random.Generator, n_boxes: int = 6) -> dict[str, np.ndarray]:
    """Random boxes (0.4-2.5 m sides) in a 12 x 8 x 3.5 m hall between fixed start and goal;
    boxes that would cover the start or goal region are redrawn.  Same keys as
    :func:`fig10_course`."""
    start, goal = np.array([0.5, 0.0, -2.0]), np.array([11.5, 0.0, -2.0])
    bounds = np.array([[-0.5, -4.0, -4.0], [12.5, 4.0, -0.5]])
    boxes = []
    while len(boxes) < n_boxes:
        lo = rng.uniform([1.5, -4.0, -4.5], [10.0, 3.5, -2.5])
        box = np.stack([lo, lo + rng.uniform([0.4, 0.4, 1.0], [2.5, 2.5, 4.5])])
        box[1, 2] = min(box[1, 2], 0.0)
        if np.all(obst.disc_clearance(np.stack([start, goal]), box[None], 0.7, 0.1) > 1.0):
            boxes.append(box)
    return {"start": start, "goal": goal, "obstacles": np.array(boxes), "bounds": bounds}
