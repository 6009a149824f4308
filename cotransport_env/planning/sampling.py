"""Sampling-based geometric paths for the payload centre: FMT*, OMPL's FMT*, shortcutting.

Frame and units: inertial, z down, metres.  Validity is :class:`connectivity.FreeSpace`.

Repeatability of OMPL.  OMPL seeds every ``ompl::RNG`` instance from one process-wide seed
generator; ``RNG::setSeed`` only takes effect if it is called before the first RNG exists
(afterwards OMPL warns "Random number generation already started. Changing seed now will not
lead to deterministic sampling"), and the order in which instances draw their seeds decides
what each one samples.  So :func:`ompl_fmt` runs OMPL in a fresh child process per call
(``python -m cotransport_env.planning.sampling``, arguments and path pickled through its
standard input and output), which calls ``setSeed`` before creating any OMPL object: the same
seed gives the same path in one process (any number of calls) and across processes.
"""

from __future__ import annotations

import heapq
import math
import pickle
import subprocess
import sys

import numpy as np
from scipy.spatial import cKDTree

from cotransport_env.planning.connectivity import FreeSpace

NO_LIMIT = 1e9  # s, OMPL's time limit when none is wanted


def fmt_star(start: np.ndarray, goal: np.ndarray, free: FreeSpace, n_samples: int,
             rng: np.random.Generator, radius_factor: float = 1.5,
             seeds: np.ndarray | None = None) -> np.ndarray | None:
    """FMT* (Janson et al. 2015, Alg. 2) from ``start`` to ``goal``; path (M, 3) or ``None``.

    Samples are uniform in ``free.bounds`` and rejected when not free, until ``n_samples``;
    ``seeds`` (S, 3), free points such as a voxel path (:mod:`.connectivity`),
    are added to them.  The connection radius is ``r_n = radius_factor * 2 (1/d)^(1/d)
    (mu/zeta_d)^(1/d) (log n / n)^(1/d)`` with ``d = 3``, ``mu`` the free volume estimated
    from the rejection rate and ``zeta_3 = 4 pi / 3``; ``radius_factor > 1`` is the
    asymptotic-optimality condition.  Edges are collision-checked lazily, once per candidate
    connection.
    """
    lo, hi = free.bounds
    samples, drawn = [], 0
    while sum(len(s) for s in samples) < n_samples and drawn < 50 * n_samples:
        cand = rng.uniform(lo, hi, (n_samples, 3))
        drawn += n_samples
        samples.append(cand[free.points(cand)])
    extra = [] if seeds is None else [np.asarray(seeds, float).reshape(-1, 3)]
    pts = np.vstack([start[None], np.vstack(samples)[:n_samples], *extra, goal[None]])
    n, d = len(pts), 3
    mu = float(np.prod(hi - lo)) * min(n_samples, sum(map(len, samples))) / max(drawn, 1)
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
             seed: int, seconds: float | None = None) -> np.ndarray | None:
    """OMPL's FMT* with the same validity test (needs the optional ``ompl`` package), run in a
    fresh child process so that ``seed`` decides the result (module docstring).

    ``seconds``: OMPL's time limit, ``None`` for none.  FMT* ends by itself once its
    ``n_samples`` are used; a limit that stops it earlier makes the result depend on the
    machine's speed (a 10 s limit once did: "no path" on the first call, which also loaded
    the compiled validity test, and a path on the second).
    """
    args = (np.asarray(start, float), np.asarray(goal, float), free, int(n_samples), int(seed),
            NO_LIMIT if seconds is None else float(seconds))
    done = subprocess.run([sys.executable, "-m", __name__], input=pickle.dumps(args),
                          capture_output=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"planner='ompl': the OMPL process failed: "
                           f"{done.stderr.decode(errors='replace').strip().splitlines()[-1:]}")
    return pickle.loads(done.stdout)


def _ompl_child(start: np.ndarray, goal: np.ndarray, free: FreeSpace, n_samples: int,
                seed: int, seconds: float) -> np.ndarray | None:
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as err:
        raise ImportError("planner='ompl' needs OMPL: pip install 'cotransport-env[plan]'") from err
    ou.setLogLevel(ou.LogLevel.LOG_WARN)
    ou.RNG.setSeed(seed + 1)  # before any OMPL object; OMPL treats seed 0 as "unset"
    free.points(np.asarray(start, float))  # load the compiled test before the clock runs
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


if __name__ == "__main__":  # the OMPL child of ompl_fmt
    sys.stdout.buffer.write(pickle.dumps(_ompl_child(*pickle.loads(sys.stdin.buffer.read()))))
