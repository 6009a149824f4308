"""Per-robot wrench allocation of Section III (eqs. 11-25): analytic closed form and QP route.

Every robot ``i`` receives the share ``w_share = (f_z, tau_x, tau_y, tau_z) / N`` of the SE(3)
command in the object (body) frame, z down, N and N m.  Rotated into its control frame
(eqs. 11-12) it reads ``w_c = (f_cz, tau_cx, tau_cy, tau_cz)``; the achieved control-frame wrench
is ``w = W_c f`` (eq. 13) for rotor thrusts ``0 <= f <= f_max``.

Analytic method
    Problem (14) fixes rows 1, 2 and 4 of ``W_c f``, so its feasible set is a segment.  It is
    parameterised by the achieved control-frame y-torque ``y = w(3)``:
    ``f(y) = W_c^{-1} (f_cz, tau_cx, y, tau_cz) = f_base + y n`` with
    ``W_c^{-1} = M^{-1} T^{-1} Rc^T`` (``M^{-1}`` one constant 4x4 inverse per layout; ``T^{-1}``
    is ``T`` with its off-diagonal entries negated; ``Rc^{-1} = Rc^T``).  The box gives
    ``y in [y_lo, y_hi]``; (14) is feasible iff ``y_lo <= y_hi``.  Since ``g(f) = w(3) - d f_cz``
    on the segment, ``p_min = y_lo - d f_cz`` and ``p_max = y_hi - d f_cz`` (eqs. 17-18),
    ``p* = min(|p_min|, |p_max|)`` (eq. 23), and (24) is a clip of ``tau'`` to the band
    ``[d f_cz - p*, d f_cz + p*]`` intersected with the segment.

Eq. (25), as used here (a deviation from the printed cases, verified in the tests)
    ``tau' = d f_cz - p* + 2 max(tau_cy, 0)``.  For the capable robot (``tau_cy >= 0``) this is
    the printed ``2 tau_cy + d f_cz - p*``.  For the incapable robot the printed value is
    ``tau_cy``, which the band clips to its lower end ``d f_cz - p*`` only when
    ``tau_cy <= d f_cz - p*``.  That holds when the bias ``d f_cz`` exceeds ``p*`` (``d`` well
    above the rotor arm), but for compact attachments (``d f_cz < p*``, e.g. ``d = 0.1 m`` with
    the "x" layout of the paper's numbers) the printed rule leaves the incapable robot inside the
    band, the pair no longer sums to the command, and ``tau'`` jumps at ``tau_cy = 0``.  Both
    robots must sit at ``p = -p* + 2 max(tau_cy, 0)`` so that ``p_i - p_j = 2 tau_cy^i``
    (Proposition 1); the form above says exactly that, is continuous in ``tau_cy`` and coincides
    with the printed rule wherever the printed rule works.

Outside the regime of Proposition 1
    - ``p_min >= 0`` or ``p_max <= 0`` (the segment does not contain ``p = 0``): ``p*`` is the
      distance from ``p = 0`` to the nearer segment end, the band of (24) meets the segment in
      that end point only, and the thrusts are that end point whatever ``tau_cy``
      (``feasible`` stays True: (14) is feasible; the pair does not sum to the command in y).
    - ``|tau_cy| > p*``: the capable robot saturates at ``d f_cz + p*``, the incapable one sits
      at ``d f_cz - p*``; the pair delivers ``2 p* sign(tau_cy)`` instead of ``2 tau_cy`` about
      the control y axis, every other row exactly.

QP route (``method="qp"``, the cross-check)
    (17)-(18) are LPs and (24) a QP (``min (w(3) - tau')^2``, same minimiser as ``|.|``) solved
    one robot at a time through qpsolvers; OSQP runs tight (``eps 1e-10``, polishing) and is
    retried looser if it stalls, and an LP is retried as the equivalent QP of
    :func:`allocation_qp._extreme`.  When the band meets the segment in one point the LP vertex
    is that point.  A problem the solver cannot solve to ``allocation_qp.QP_TOL`` is reported
    infeasible (then the fallback).

Fallback (``feasible`` False, ``fallback`` True; never an exception, never NaN thrusts)
    - Problem (14) infeasible: box-constrained weighted least squares
      ``min ||S (W_c f - w_target)||^2, 0 <= f <= f_max`` with
      ``w_target = (f_cz, tau_cx, d f_cz + tau_cy, tau_cz)`` (a centro-symmetric partner solves the
      mirror image, so the pair sums to the command whenever the residual is zero), solved
      exactly by enumerating the 3^4 active-set patterns.  ``S = diag(1, 1/r, 1/r, 1/r)``
      measures a torque error in newtons of rotor force at the arm ``r``: thrust and roll/pitch
      torque are then on the scale on which rotors trade them, while a yaw error, which costs
      ``1/c`` newtons of thrust difference per N m, counts ``c/r`` (~0.14) times less than its
      thrust cost, so yaw (the usual cause of infeasibility) is sacrificed first, as standard
      quadrotor mixers do.  ``S W_c`` is invertible, so the minimiser is unique.
    - Non-finite ``w_share``, ``d`` or ``alpha``: equal rotor thrusts ``clip(f_cz / 4, 0, f_max)``
      (a hover share: pure thrust, no torque about the quadrotor), zero if ``f_cz`` itself is
      not finite.  The same where finite input overflows on the way (``|d| ~ 1e200``): such a
      row is reported as non-finite input (``finite`` False, not sent to the QP).
    ``p_min``, ``p_max``, ``p_star`` and ``tau_cy_adjusted`` are NaN wherever (14) is infeasible.
    A problem whose numbers are too large for squares to be finite (``|w| ~ 1e155``) is solved
    on the scaled problem ``b / s``, ``ub / s`` (the minimiser scales exactly), so the thrusts
    stay in ``[0, f_max]`` whatever the input.

Implementation
    Each step is one compiled row function (``cotransport_env.jit``) in
    ``control.allocation_rows`` (``segment_row`` and ``allocate_row``, pure functions of
    scalars whose cases are selects, and ``allocate_share_row``, all of it for one robot) and
    ``control.fallback`` (``box_lsq_row``, ``fallback_row``); the distributed controller calls
    ``allocate_row`` once per lane of a vector pass over its robots and ``allocate_share_row``
    for the rows that need more, and this module's batched functions loop the same rows
    (``allocation_kernel``, on all Numba threads for large batches).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from cotransport_env.control.allocation_rows import (
    PARALLEL_MIN_PROBLEMS,
    allocation_kernel,
    allocation_kernel_parallel,
    segment_row,
    unit_direction,
)
from cotransport_env.control.fallback import fallback_row
from cotransport_env.jit import broadcast_rows, kernel
from cotransport_env.physics.geometry import control_mixing_entry, mixing_matrix

__all__ = ["AllocationResult", "allocate", "bias_torque_range", "feasible_segment",
           "mixing_inverse", "unit_directions"]

@dataclass(frozen=True)
class AllocationResult:
    """Solution of (14)/(24) for a batch of robots; batch shape ``(...)``.

    Attributes:
        thrusts: rotor thrusts, N, shape (..., 4), always finite and in ``[0, f_max]``.
        feasible: problem (14) feasible (and the inputs finite), shape (...).
        fallback: the weighted least-squares or hover fallback was used, shape (...).
        p_min, p_max: eqs. (17)-(18), N m, shape (...); NaN where infeasible.
        p_star: eq. (23), N m, shape (...); NaN where infeasible.
        tau_cy_adjusted: eq. (25) as corrected in the module docstring, N m, shape (...).
        y_torque: achieved control-frame y-torque ``w(3)``, N m, shape (...).
        residual: fallback cost ``||S (W_c f - w_target)||``, N, shape (...); 0 where feasible.
    """

    thrusts: np.ndarray
    feasible: np.ndarray
    fallback: np.ndarray
    p_min: np.ndarray
    p_max: np.ndarray
    p_star: np.ndarray
    tau_cy_adjusted: np.ndarray
    y_torque: np.ndarray
    residual: np.ndarray


@functools.lru_cache(maxsize=16)
def mixing_inverse(layout: str, r: float, c: float) -> np.ndarray:
    """``M^{-1}`` of eq. (1), shape (4, 4), computed once per (layout, r, c)."""
    inv = np.linalg.inv(mixing_matrix(layout, r, c))
    inv.setflags(write=False)
    return inv


@kernel
def _unit_rows(c, s, out):
    for i in range(c.shape[0]):
        out[i, 0], out[i, 1] = unit_direction(c[i], s[i])


def unit_directions(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """:func:`unit_direction` of every entry: ``c``, ``s`` (...) -> (..., 2) ``(cos, sin)``."""
    c, s = np.broadcast_arrays(np.asarray(c, float), np.asarray(s, float))
    out = np.empty((c.size, 2))
    _unit_rows(np.ascontiguousarray(c).reshape(-1), np.ascontiguousarray(s).reshape(-1), out)
    return out.reshape(c.shape + (2,))


@kernel
def _segment_rows(w, d, alpha, minv, f_max, f_base, n, bounds):
    for i in range(w.shape[0]):
        ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
        bounds[i, 0], bounds[i, 1], bounds[i, 2], bounds[i, 3], fb, nv = segment_row(
            w[i, 0], w[i, 1], w[i, 2], w[i, 3], d[i], ca, sa, minv, f_max)
        for k in range(4):
            f_base[i, k], n[i, k] = fb[k], nv[k]


@kernel
def _fallback_rows(w_c, d, alpha, mix, r, f_max, thrusts, residual, y):
    """:func:`fallback_row` on every row; ``y`` (M,) receives the achieved control-frame
    y torque (row 3 of eq. 13 times the thrusts), N m."""
    work, free = np.empty((4, 4, 4)), np.empty(4, np.int64)
    for i in range(w_c.shape[0]):
        ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
        residual[i] = fallback_row(w_c[i], d[i], ca, sa, mix, r, f_max, thrusts[i], work, free)
        y[i] = 0.0
        for k in range(4):
            y[i] += control_mixing_entry(d[i], ca, sa, mix, 2, k) * thrusts[i, k]


def _broadcast(w_share: np.ndarray, d: np.ndarray, alpha: np.ndarray) -> tuple:
    """The problems as C-contiguous rows: w (M, 4), d, alpha (M,), and the batch shape."""
    w = np.asarray(w_share, float)
    if w.shape[-1:] != (4,):
        raise ValueError(f"w_share must have shape (..., 4), got {w.shape}")
    d, alpha = np.asarray(d, float), np.asarray(alpha, float)
    shape = np.broadcast_shapes(w.shape[:-1], d.shape, alpha.shape)
    return (broadcast_rows(w, shape, (4,)), broadcast_rows(d, shape),
            broadcast_rows(alpha, shape), shape)


def _check_params(r: float, c: float, f_max: float) -> tuple[float, float, float]:
    if not all(np.isfinite([r, c, f_max])) or min(r, f_max) <= 0:
        raise ValueError(f"need finite r > 0, c and f_max > 0, got {r}, {c}, {f_max}")
    return float(r), float(c), float(f_max)


def feasible_segment(w_share: np.ndarray, d: np.ndarray, alpha: np.ndarray, r: float,
                     c: float, f_max: float, layout: str = "x") -> dict[str, np.ndarray]:
    """The feasible segment of (14) (:func:`segment_row`) for a batch of shares.

    Returns:
        ``f_base``, ``n`` (..., 4) with ``f(y) = f_base + y n``, the y-torque interval ``y_lo``,
        ``y_hi`` (...) N m (empty when ``y_lo > y_hi``) and the control-frame share ``w_c``
        (..., 4) of eqs. (11)-(12).
    """
    r, c, f_max = _check_params(r, c, f_max)
    w, d1, a1, shape = _broadcast(w_share, d, alpha)
    M = len(d1)
    f_base, n, bounds = np.empty((M, 4)), np.empty((M, 4)), np.empty((M, 4))
    _segment_rows(w, d1, a1, mixing_inverse(layout, r, c), f_max, f_base, n, bounds)
    w_c = np.column_stack([w[:, 0], bounds[:, 2], bounds[:, 3], w[:, 3]])
    return {"f_base": f_base.reshape(shape + (4,)), "n": n.reshape(shape + (4,)),
            "y_lo": bounds[:, 0].reshape(shape), "y_hi": bounds[:, 1].reshape(shape),
            "w_c": w_c.reshape(shape + (4,))}


def bias_torque_range(
    w_share: np.ndarray,
    d: np.ndarray,
    alpha: np.ndarray,
    r: float,
    c: float,
    f_max: float,
    layout: str = "x",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. (17)-(18): range of ``g(f) = w(3) - d f_cz`` over the feasible set of (14).

    Args:
        w_share: object-frame share ``(f_z, tau_x, tau_y, tau_z) / N``, N and N m, shape (..., 4).
        d: attachment distance, m, shape (...) broadcastable.
        alpha: attachment angle, rad, shape (...) broadcastable.
        r: rotor moment arm, m (eq. 1).
        c: yaw-torque coefficient, m (eq. 1).
        f_max: rotor thrust limit, N.
        layout: ``"x"`` or ``"+"`` (see ``geometry.rotor_geometry``).

    Returns:
        ``p_min``, ``p_max`` (N m, NaN where infeasible) and ``feasible`` (bool), shape (...).
    """
    res = allocate(w_share, d, alpha, r, c, f_max, layout=layout)
    return res.p_min, res.p_max, res.feasible


def allocate(
    w_share: np.ndarray,
    d: np.ndarray,
    alpha: np.ndarray,
    r: float,
    c: float,
    f_max: float,
    method: str = "analytic",
    layout: str = "x",
    solver: str = "osqp",
    direction: np.ndarray | None = None,
) -> AllocationResult:
    """Rotor thrusts of eq. (24) with the compensation of eq. (25), and the fallback.

    Args:
        w_share: object-frame share ``(f_z, tau_x, tau_y, tau_z) / N`` of the SE(3) command,
            z down, N and N m, shape (..., 4).
        d: attachment distance, m, shape (...) broadcastable.
        alpha: attachment angle, rad, shape (...) broadcastable.
        r: rotor moment arm, m (eq. 1).
        c: yaw-torque coefficient, m (eq. 1).
        f_max: rotor thrust limit, N.
        method: ``"analytic"`` (closed form, compiled) or ``"qp"`` (qpsolvers, one problem at
            a time; the cross-check).
        layout: ``"x"`` or ``"+"`` (see ``geometry.rotor_geometry``).
        solver: qpsolvers solver name for ``method="qp"``.
        direction: optional ``(cos alpha, sin alpha)``, shape (..., 2) broadcastable, used by
            the analytic route instead of the cosine and sine of ``alpha`` (the distributed
            controller passes the unit vector of its observation, :func:`unit_direction`).

    Returns:
        :class:`AllocationResult` over the broadcast batch shape.
    """
    if method not in ("analytic", "qp"):
        raise ValueError(f"method must be 'analytic' or 'qp', got {method!r}")
    r, c, f_max = _check_params(r, c, f_max)
    w, d1, a1, shape = _broadcast(w_share, d, alpha)
    M = len(d1)
    thrusts, info = np.empty((M, 4)), np.empty((M, 5))
    w_c = np.empty((M if method == "qp" else 0, 4))
    feasible, finite, residual = np.empty(M, bool), np.empty(M, bool), np.empty(M)
    mix = mixing_matrix(layout, r, c)
    run = allocation_kernel_parallel if M >= PARALLEL_MIN_PROBLEMS else allocation_kernel
    rows = np.empty((0, 2)) if direction is None else broadcast_rows(direction, shape, (2,))
    run(w, d1, a1, rows, mixing_inverse(layout, r, c), mix, r, f_max, thrusts, feasible, finite,
        info, w_c, residual)
    if method == "qp" and finite.any():
        from cotransport_env.control.allocation_qp import solve_qp  # qpsolvers only if asked

        ok = np.flatnonzero(finite)
        qp = solve_qp(w_c[ok], d1[ok], a1[ok], layout, r, c, f_max, solver)
        feasible[ok], residual[ok] = qp["feasible"], 0.0
        info[ok] = np.column_stack([qp[k] for k in ("p_min", "p_max", "p_star", "tau_adj",
                                                    "y")])
        thrusts[ok] = qp["thrusts"]
        bad = ok[~qp["feasible"]]
        if bad.size:
            f, res, y = np.empty((bad.size, 4)), np.empty(bad.size), np.empty(bad.size)
            _fallback_rows(w_c[bad], d1[bad], a1[bad], mix, r, f_max, f, res, y)
            thrusts[bad], residual[bad], info[bad, :4], info[bad, 4] = f, res, np.nan, y
    return AllocationResult(
        thrusts=thrusts.reshape(shape + (4,)), feasible=feasible.reshape(shape),
        fallback=~feasible.reshape(shape), p_min=info[:, 0].reshape(shape),
        p_max=info[:, 1].reshape(shape), p_star=info[:, 2].reshape(shape),
        tau_cy_adjusted=info[:, 3].reshape(shape), y_torque=info[:, 4].reshape(shape),
        residual=residual.reshape(shape))

