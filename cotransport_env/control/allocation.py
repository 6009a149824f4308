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
    Each step is one compiled row function (``cotransport_env.jit``): :func:`segment_row`,
    :func:`allocate_row`, :func:`control_mixing_row`, :func:`box_lsq_row`, :func:`fallback_row`
    and :func:`allocate_share_row` (all of it for one robot); :func:`allocation_kernel` loops
    the last over a batch (on all Numba threads for large batches), and the distributed
    controller calls it for each robot.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from cotransport_env.control.compensation import adjusted_torque, deadband
from cotransport_env.control.fallback import box_lsq, fallback_row, fallback_share, fallback_weights
from cotransport_env.jit import kernel, serial_and_parallel
from cotransport_env.physics.geometry import mixing_matrix

ALLOCATION_CHUNK = 1024
"""Problems per task of the parallel allocation loop."""
PARALLEL_MIN_PROBLEMS = 8192
"""Batches of at least this many problems are allocated on all Numba threads
(``numba.set_num_threads``); smaller ones serially (thread start-up would cost more)."""
FEASIBILITY_TOL = 1e-12
"""N m: the analytic route calls (14) feasible when ``y_lo <= y_hi + FEASIBILITY_TOL``."""
__all__ = ["FEASIBILITY_TOL", "INFO", "AllocationResult", "allocate", "allocate_share_row",
           "bias_torque_range", "box_lsq", "fallback_weights", "feasible_segment",
           "mixing_inverse"]

INFO = ("p_min", "p_max", "p_star", "tau_cy_adjusted", "y_torque")
"""Columns of the ``info`` rows of :func:`allocate_row` and :func:`allocation_kernel`."""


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


@kernel(inline=True)
def segment_row(wz, tx, ty, tz, d, ca, sa, minv, f_max, fb, nv):
    """Closed-form feasible segment of (14) for one share; returns ``(y_lo, y_hi, tau_cx,
    tau_cy)`` (N m; empty when ``y_lo > y_hi``).

    ``fb`` and ``nv`` (4,) receive ``f_base`` and ``n`` with ``f(y) = f_base + y n`` solving
    ``W_c f = (f_cz, tau_cx, y, tau_cz)``; ``(ca, sa)`` is ``(cos, sin)`` of the attachment
    angle, ``minv`` (4, 4) the inverse of eq. (1).
    """
    tcx = ca * tx + sa * ty  # eq. (11)
    tcy = -sa * tx + ca * ty
    # Rc^T (f_cz, tau_cx, y, tau_cz) = q0 + y e_y in the object frame; T^{-1} adds +d(s, -c) F.
    q1, q2 = ca * tcx + d * sa * wz, sa * tcx - d * ca * wz
    lo, hi = -np.inf, np.inf
    for k in range(4):
        fb[k] = minv[k, 0] * wz + minv[k, 1] * q1 + minv[k, 2] * q2 + minv[k, 3] * tz
        nv[k] = -minv[k, 1] * sa + minv[k, 2] * ca
    for k in range(4):
        if nv[k] > 0:
            q = 1.0 / nv[k]
            lo = max(lo, -fb[k] * q)
            hi = min(hi, (f_max - fb[k]) * q)
        elif nv[k] < 0:
            q = 1.0 / nv[k]
            lo = max(lo, (f_max - fb[k]) * q)
            hi = min(hi, -fb[k] * q)
        elif not (0.0 <= fb[k] <= f_max):
            lo, hi = np.inf, -np.inf
    return lo, hi, tcx, tcy


@kernel(inline=True)
def allocate_row(wz, tx, ty, tz, d, ca, sa, minv, f_max, f, info, i, fb, nv):
    """The analytic method for one share ``(wz, tx, ty, tz)`` (N, N m); returns
    ``(feasible, tau_cx, tau_cy)``: whether (14) is feasible, and the control-frame torques of
    eq. (11).  When feasible, the thrusts of (24) go to ``f[i]`` (of an (M, 4) array) and
    ``info[i]`` (of an (M, 5) array) receives ``INFO``: ``p_min, p_max, p_star, tau_cy', y``
    (eqs. 17, 18, 23, 25, the y torque of the solution).  ``fb``, ``nv`` (4,) are scratch.

    Outputs are rows of whole arrays, written by index (see ``cotransport_env.jit``).
    """
    lo, hi, tcx, tcy = segment_row(wz, tx, ty, tz, d, ca, sa, minv, f_max, fb, nv)
    if not lo <= hi + FEASIBILITY_TOL:
        return False, tcx, tcy
    bias = d * wz
    p_min = min(lo, hi) - bias
    p_max = hi - bias
    p_star = deadband(p_min, p_max)  # eq. (23)
    tau_adj = adjusted_torque(tcy, bias, p_star)  # eq. (25)
    y = min(max(tau_adj, bias - p_star), bias + p_star)  # eq. (24): band, then segment
    y = min(max(y, lo), hi)
    for k in range(4):
        f[i, k] = min(max(fb[k] + y * nv[k], 0.0), f_max)
    info[i, 0], info[i, 1], info[i, 2], info[i, 3], info[i, 4] = p_min, p_max, p_star, tau_adj, y
    return True, tcx, tcy


@kernel(inline=True)
def hover_share_row(w0, f_max, f, info, i, w_c):
    """The allocation of a share it cannot use, at row ``i`` of f (M, 4) and info (M, 5):
    equal rotor thrusts ``clip(w0 / 4, 0, f_max)``, no torque about the quadrotor, zero if
    ``w0`` is not finite; info NaN but the y torque 0; ``w_c`` (4,) zero."""
    hover = w0 / 4.0 if math.isfinite(w0) else 0.0
    for k in range(4):
        f[i, k] = min(max(hover, 0.0), f_max)
        w_c[k] = 0.0
    for k in range(4):
        info[i, k] = np.nan
    info[i, 4] = 0.0


@kernel(inline=True)
def unit_direction(c, s):
    """``(cos a, sin a)`` of ``a = atan2(s, c)``: ``(c, s) / |(c, s)|``, without the three
    transcendental calls (a seventh of the controller's time per robot), and through
    ``atan2`` where the norm is 0, infinite or NaN (so ``(0, 0)`` gives angle 0, as before)."""
    h = math.sqrt(c * c + s * s)
    if 0.0 < h < np.inf:
        return c / h, s / h
    a = math.atan2(s, c)
    return math.cos(a), math.sin(a)


@kernel(inline=True)
def allocate_share_row(w0, w1, w2, w3, d, ca, sa, minv, mix, r, f_max, f, info, i, w_c, fb, nv):
    """The whole allocation of one robot: the analytic method, the fallback where (14) is
    infeasible, and the hover share for non-finite input (module docstring).

    Args:
        w0, w1, w2, w3: object-frame share ``(f_z, tau_x, tau_y, tau_z)``, N and N m.
        d: m; ca, sa: cosine and sine of the angle, the robot's attachment (eq. 2).
        minv, mix: (4, 4) eq. (1) and its inverse; r: rotor arm, m; f_max: N.
        f, info, i: outputs at row ``i`` of f (M, 4), the thrusts in N in [0, f_max], and of
            info (M, 5) (``INFO``), the first four NaN where (14) is infeasible and the y torque
            always that of the returned thrusts.
        w_c: (4,) output, the control-frame share of eq. (12).
        fb, nv: (4,) float scratch.

    Returns:
        ``(feasible, finite, residual)``: (14) feasible, input finite, fallback residual (N).

    Every array argument is a whole array, never a view made in the caller's loop: in a hot
    loop each view costs an atomic reference-count pair (see ``cotransport_env.jit``).
    """
    finite = (math.isfinite(d) and math.isfinite(ca) and math.isfinite(sa)
              and math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2)
              and math.isfinite(w3))
    if not finite:
        hover_share_row(w0, f_max, f, info, i, w_c)
        return False, False, 0.0
    feasible, tcx, tcy = allocate_row(w0, w1, w2, w3, d, ca, sa, minv, f_max, f, info, i, fb,
                                      nv)
    w_c[0], w_c[1], w_c[2], w_c[3] = w0, tcx, tcy, w3
    residual = 0.0
    if not feasible:
        f[i, 0], f[i, 1], f[i, 2], f[i, 3], residual = fallback_share(w0, tcx, tcy, w3, d, ca,
                                                                      sa, mix, r, f_max)
        for k in range(4):
            info[i, k] = np.nan
    for k in range(4):  # finite input whose products overflow (|d| ~ 1e200 m) ends here too
        if not math.isfinite(f[i, k]):
            hover_share_row(w0, f_max, f, info, i, w_c)
            return False, False, 0.0
    y = 0.0
    for k in range(4):  # row 3 of W_c (eq. 13): d M_1 - sin(a) M_2 + cos(a) M_3
        y += (d * mix[0, k] - sa * mix[1, k] + ca * mix[2, k]) * f[i, k]
    info[i, 4] = y
    return feasible, True, residual


@kernel
def allocation_block(w, d, alpha, direction, minv, mix, r, f_max, thrusts, feasible, finite,
                     info, w_c, residual, lo, hi):
    """:func:`allocate_share_row` for rows ``lo .. hi-1``: w (M, 4), d, alpha (M,) in, and
    the angle's (cos, sin) as direction (M, 2), or shape (0, 2) to take cos and sin of alpha;
    thrusts (M, 4), feasible, finite, residual (M,) and info (M, 5) (``INFO``) out; w_c (M, 4)
    out, or shape (0, 4) when not wanted."""
    wc, fb, nv = np.empty(4), np.empty(4), np.empty(4)
    keep_wc, given = w_c.shape[0] > 0, direction.shape[0] > 0
    for i in range(lo, hi):
        if given:
            ca, sa = direction[i, 0], direction[i, 1]
        else:
            ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
        feasible[i], finite[i], residual[i] = allocate_share_row(
            w[i, 0], w[i, 1], w[i, 2], w[i, 3], d[i], ca, sa, minv, mix, r, f_max, thrusts,
            info, i, wc, fb, nv)
        if keep_wc:
            for k in range(4):
                w_c[i, k] = wc[k]


def _allocation_rows(w, d, alpha, direction, minv, mix, r, f_max, thrusts, feasible, finite,
                     info, w_c, residual):
    M = w.shape[0]
    for chunk in numba.prange((M + ALLOCATION_CHUNK - 1) // ALLOCATION_CHUNK):
        allocation_block(w, d, alpha, direction, minv, mix, r, f_max, thrusts, feasible, finite,
                         info, w_c, residual, chunk * ALLOCATION_CHUNK,
                         min(M, (chunk + 1) * ALLOCATION_CHUNK))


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


allocation_kernel, allocation_kernel_parallel = serial_and_parallel(_allocation_rows)
""":func:`allocation_block` over all rows, serial and on all Numba threads (in chunks of
``ALLOCATION_CHUNK`` rows; :func:`allocate` takes the parallel one from
``PARALLEL_MIN_PROBLEMS`` problems on)."""


@kernel
def _segment_rows(w, d, alpha, minv, f_max, f_base, n, bounds):
    for i in range(w.shape[0]):
        ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
        bounds[i, 0], bounds[i, 1], bounds[i, 2], bounds[i, 3] = segment_row(
            w[i, 0], w[i, 1], w[i, 2], w[i, 3], d[i], ca, sa, minv, f_max, f_base[i], n[i])


@kernel
def _fallback_rows(w_c, d, alpha, mix, r, f_max, thrusts, residual):
    work, free = np.empty((4, 4, 4)), np.empty(4, np.int64)
    for i in range(w_c.shape[0]):
        residual[i] = fallback_row(w_c[i], d[i], math.cos(alpha[i]), math.sin(alpha[i]), mix, r,
                                   f_max, thrusts[i], work, free)


def _broadcast(w_share: np.ndarray, d: np.ndarray, alpha: np.ndarray) -> tuple:
    """The problems as C-contiguous rows: w (M, 4), d, alpha (M,), and the batch shape."""
    w = np.asarray(w_share, float)
    if w.shape[-1:] != (4,):
        raise ValueError(f"w_share must have shape (..., 4), got {w.shape}")
    d, alpha = np.asarray(d, float), np.asarray(alpha, float)
    shape = np.broadcast_shapes(w.shape[:-1], d.shape, alpha.shape)
    rows = (np.ascontiguousarray(np.broadcast_to(w, shape + (4,)).reshape(-1, 4)),
            np.ascontiguousarray(np.broadcast_to(d, shape).reshape(-1)),
            np.ascontiguousarray(np.broadcast_to(alpha, shape).reshape(-1)))
    return (*rows, shape)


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
    backend: str = "auto",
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
        backend: kept for compatibility; there is one implementation (``"auto"``, ``"numba"``
            and ``"numpy"`` all run it; ``NUMBA_DISABLE_JIT=1`` runs it as plain Python).
        direction: optional ``(cos alpha, sin alpha)``, shape (..., 2) broadcastable, used by
            the analytic route instead of the cosine and sine of ``alpha`` (the distributed
            controller passes the unit vector of its observation, :func:`unit_direction`).

    Returns:
        :class:`AllocationResult` over the broadcast batch shape.
    """
    if method not in ("analytic", "qp"):
        raise ValueError(f"method must be 'analytic' or 'qp', got {method!r}")
    if backend not in ("auto", "numpy", "numba"):
        raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', got {backend!r}")
    r, c, f_max = _check_params(r, c, f_max)
    w, d1, a1, shape = _broadcast(w_share, d, alpha)
    M = len(d1)
    thrusts, info = np.empty((M, 4)), np.empty((M, 5))
    w_c = np.empty((M if method == "qp" else 0, 4))
    feasible, finite, residual = np.empty(M, bool), np.empty(M, bool), np.empty(M)
    mix = mixing_matrix(layout, r, c)
    run = allocation_kernel_parallel if M >= PARALLEL_MIN_PROBLEMS else allocation_kernel
    rows = np.empty((0, 2)) if direction is None else np.ascontiguousarray(
        np.broadcast_to(np.asarray(direction, float), shape + (2,)).reshape(-1, 2))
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
            f, res = np.empty((bad.size, 4)), np.empty(bad.size)
            _fallback_rows(w_c[bad], d1[bad], a1[bad], mix, r, f_max, f, res)
            thrusts[bad], residual[bad], info[bad, :4] = f, res, np.nan
            info[bad, 4] = np.einsum("kj,kj->k", f, control_mixing_y(d1[bad], a1[bad], mix))
    return AllocationResult(
        thrusts=thrusts.reshape(shape + (4,)), feasible=feasible.reshape(shape),
        fallback=~feasible.reshape(shape), p_min=info[:, 0].reshape(shape),
        p_max=info[:, 1].reshape(shape), p_star=info[:, 2].reshape(shape),
        tau_cy_adjusted=info[:, 3].reshape(shape), y_torque=info[:, 4].reshape(shape),
        residual=residual.reshape(shape))


def control_mixing_y(d: np.ndarray, alpha: np.ndarray, mix: np.ndarray) -> np.ndarray:
    """Row 3 of ``W_c`` (eq. 13), shape (..., 4): ``d M_1 - sin(alpha) M_2 + cos(alpha) M_3``."""
    ca, sa = np.cos(alpha)[..., None], np.sin(alpha)[..., None]
    return np.asarray(d)[..., None] * mix[0] - sa * mix[1] + ca * mix[2]
