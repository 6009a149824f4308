"""The QP route of the allocation (``allocate(..., method="qp")``): eqs. (17), (18) and (24)
solved one robot at a time with qpsolvers (OSQP by default), the cross-check of the closed form.

OSQP is a first-order solver; on these small LPs it occasionally stalls at its iteration limit
or polishes to a wrong vertex, so every solve is accepted only when qpsolvers' optimality check
passes to ``QP_TOL``, with looser retries and an equivalent QP form before a problem is declared
infeasible (and handed to the fallback of ``allocation``).
"""

from __future__ import annotations

import warnings

import numpy as np
import qpsolvers
import scipy.sparse as sp

from cotransport_env.control.compensation import adjusted_torque, deadband
from cotransport_env.physics.geometry import control_mixing

QP_TOL = 1e-7
"""qp route: a solve counts only if qpsolvers' ``is_optimal(QP_TOL)`` holds (primal and dual
residuals and duality gap); (14) is infeasible when no solve of the LPs (17)-(18) counts."""
_OSQP_TIGHT = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 20_000}
_OSQP_TRIES = (  # tight first; looser runs whose polished vertex still passes the QP_TOL check
    _OSQP_TIGHT,
    {**_OSQP_TIGHT, "eps_abs": 1e-7, "eps_rel": 1e-7},
    {**_OSQP_TIGHT, "eps_abs": 1e-5, "eps_rel": 1e-5, "rho": 1.0, "adaptive_rho": False},
)



def _solve(problem: qpsolvers.Problem, solver: str) -> np.ndarray | None:
    """Solve with ``solver``; None unless optimal to ``QP_TOL`` (residuals, gap) after retries."""
    for settings in _OSQP_TRIES if solver == "osqp" else ({},):
        with warnings.catch_warnings():  # infeasibility is reported by the result, not warned
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(problem, solver=solver, **settings)
        if sol.found and np.all(np.isfinite(sol.x)) and sol.is_optimal(QP_TOL):
            return sol.x
        if solver == "osqp" and sol.extras["info"].status == "primal infeasible":
            return None
    return None


def _qp(p: np.ndarray, q: np.ndarray, g: np.ndarray | None, h: np.ndarray | None,
        a_eq: np.ndarray, b_eq: np.ndarray, f_max: float, solver: str) -> np.ndarray | None:
    """One QP/LP over the four thrusts with the equality rows of (14) and the box."""
    problem = qpsolvers.Problem(sp.csc_matrix(p), q, None if g is None else sp.csc_matrix(g), h,
                                sp.csc_matrix(a_eq), b_eq, np.zeros(4), np.full(4, f_max))
    x = _solve(problem, solver)
    return None if x is None else np.clip(x, 0.0, f_max)


def _extreme(g_row: np.ndarray, a_eq: np.ndarray, b_eq: np.ndarray, f_max: float,
             solver: str) -> np.ndarray | None:
    """Minimiser of the LP ``min g f`` (eq. 17; eq. 18 with ``-g``) over the constraints of (14).

    OSQP occasionally stalls on these LPs; the QP ``min (g f + L)^2`` with
    ``L = f_max sum|g| + 1 > -min g f`` has the same minimiser (the square is increasing where
    ``g f + L > 0``) and is tried next.
    """
    x = _qp(np.zeros((4, 4)), g_row, None, None, a_eq, b_eq, f_max, solver)
    if x is None:
        lift = f_max * np.abs(g_row).sum() + 1.0
        x = _qp(2.0 * np.outer(g_row, g_row), 2.0 * lift * g_row, None, None, a_eq, b_eq, f_max,
                solver)
    return x


def _qp_single(w_c: np.ndarray, wc_matrix: np.ndarray, d: float, f_max: float,
               solver: str) -> dict[str, float | bool | np.ndarray]:
    """Eqs. (17), (18) as LPs and (24) as a QP for one robot (finite inputs)."""
    a_eq, b_eq = wc_matrix[[0, 1, 3]], w_c[[0, 1, 3]]
    g_row = wc_matrix[2] - d * wc_matrix[0]  # g(f) of eqs. (17)-(18)
    f_lo = _extreme(g_row, a_eq, b_eq, f_max, solver)
    f_hi = None if f_lo is None else _extreme(-g_row, a_eq, b_eq, f_max, solver)
    nan = float("nan")
    failed = {"feasible": False, "p_min": nan, "p_max": nan, "p_star": nan, "tau_adj": nan,
              "y": nan, "thrusts": np.zeros(4)}
    if f_hi is None:
        return failed
    p_min, p_max = float(g_row @ f_lo), float(g_row @ f_hi)
    p_star = float(deadband(p_min, p_max))
    bias = d * w_c[0]
    tau_adj = float(adjusted_torque(float(w_c[2]), bias, p_star))
    row = wc_matrix[2]
    slack = QP_TOL / 100
    if p_min >= -slack or p_max <= slack:  # (24)'s feasible set is the end nearest p = 0
        f = f_lo if abs(p_min) <= abs(p_max) else f_hi
    else:  # the band of (24), widened by ``slack`` against the LP round-off
        band = np.array([bias + p_star + slack, -(bias - p_star) + slack])
        f = _qp(2.0 * np.outer(row, row), -2.0 * tau_adj * row, np.stack([row, -row]), band,
                a_eq, b_eq, f_max, solver)
    if f is None:  # solver failure: reported as infeasible, so the fallback takes over
        return failed
    return {"feasible": True, "p_min": p_min, "p_max": p_max, "p_star": p_star,
            "tau_adj": tau_adj, "y": float(row @ f), "thrusts": f}


def solve_qp(w_c: np.ndarray, d: np.ndarray, alpha: np.ndarray, layout: str, r: float, c: float,
             f_max: float, solver: str) -> dict[str, np.ndarray]:
    """Loop of :func:`_qp_single` over k problems (finite inputs): control-frame shares
    ``w_c`` (k, 4) of eq. (12), attachments ``d``, ``alpha`` (k,); the keys ``feasible``,
    ``p_min``, ``p_max``, ``p_star``, ``tau_adj``, ``y`` (k,) and ``thrusts`` (k, 4)."""
    mats = control_mixing(d, alpha, layout, r, c).reshape(-1, 4, 4)
    rows = [_qp_single(w_c[k], mats[k], float(d[k]), f_max, solver) for k in range(len(d))]
    out = {key: np.array([row[key] for row in rows], bool if key == "feasible" else float)
           for key in ("feasible", "p_min", "p_max", "p_star", "tau_adj", "y")}
    out["thrusts"] = np.array([row["thrusts"] for row in rows], float).reshape(-1, 4)
    return out
