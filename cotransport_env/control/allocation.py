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
      not finite.
    ``p_min``, ``p_max``, ``p_star`` and ``tau_cy_adjusted`` are NaN wherever (14) is infeasible.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import numpy as np

from cotransport_env import kernels
from cotransport_env.physics.geometry import control_mixing, mixing_matrix

FEASIBILITY_TOL = 1e-12
"""N m: the analytic route calls (14) feasible when ``y_lo <= y_hi + FEASIBILITY_TOL``."""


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


def fallback_weights(r: float) -> np.ndarray:
    """Row weights ``S`` of the fallback, shape (4,): thrust 1, torques ``1/r`` (1/m)."""
    return np.array([1.0, 1.0 / r, 1.0 / r, 1.0 / r])


def _broadcast(w_share: np.ndarray, d: np.ndarray, alpha: np.ndarray) -> tuple:
    w = np.asarray(w_share, float)
    d = np.asarray(d, float)
    alpha = np.asarray(alpha, float)
    if w.shape[-1:] != (4,):
        raise ValueError(f"w_share must have shape (..., 4), got {w.shape}")
    shape = np.broadcast_shapes(w.shape[:-1], d.shape, alpha.shape)
    w = np.broadcast_to(w, shape + (4,))
    return w, np.broadcast_to(d, shape), np.broadcast_to(alpha, shape)


def _segment(w: np.ndarray, d: np.ndarray, alpha: np.ndarray, minv: np.ndarray, f_max: float):
    """Closed-form feasible segment of (14).

    Returns:
        ``w_c`` (..., 4) control-frame share (eq. 12), ``f_base`` and ``n`` (..., 4) with
        ``f(y) = f_base + y n`` solving ``W_c f = (f_cz, tau_cx, y, tau_cz)``, and the y-torque
        interval ``y_lo``, ``y_hi`` (...), N m (empty when ``y_lo > y_hi``).
    """
    ca, sa = np.cos(alpha), np.sin(alpha)
    f_cz, tau_x, tau_y, tau_z = np.moveaxis(w, -1, 0)
    tau_cx = ca * tau_x + sa * tau_y  # eq. (11)
    tau_cy = -sa * tau_x + ca * tau_y
    w_c = np.stack([f_cz, tau_cx, tau_cy, tau_cz := tau_z], axis=-1)
    # Rc^T (f_cz, tau_cx, y, tau_cz) = q0 + y e_y in the object frame; T^{-1} adds +d(s, -c) F.
    q0 = np.stack([f_cz, ca * tau_cx + d * sa * f_cz, sa * tau_cx - d * ca * f_cz, tau_cz], -1)
    qn = np.stack([np.zeros_like(ca), -sa, ca, np.zeros_like(ca)], axis=-1)
    f_base = q0 @ minv.T
    n = qn @ minv.T
    with np.errstate(divide="ignore", invalid="ignore"):
        a = -f_base / n
        b = (f_max - f_base) / n
    inside = (f_base >= 0.0) & (f_base <= f_max)
    lo = np.where(n > 0, a, np.where(n < 0, b, np.where(inside, -np.inf, np.inf)))
    hi = np.where(n > 0, b, np.where(n < 0, a, np.where(inside, np.inf, -np.inf)))
    return w_c, f_base, n, lo.max(axis=-1), hi.min(axis=-1)


def adjusted_torque(tau_cy: np.ndarray, bias: np.ndarray, p_star: np.ndarray) -> np.ndarray:
    """Eq. (25) as corrected in the module docstring: ``bias - p* + 2 max(tau_cy, 0)``.

    Args:
        tau_cy: control-frame y-torque share, N m, shape (...).
        bias: ``d f_cz``, N m, shape (...).
        p_star: eq. (23), N m, shape (...).

    Returns:
        ``tau_cy'``, N m, shape (...).
    """
    return bias - p_star + 2.0 * np.maximum(tau_cy, 0.0)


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
    w, d, alpha = _broadcast(w_share, d, alpha)
    finite = _finite(w, d, alpha)
    out = _solve_analytic(*_sanitise(w, d, alpha, finite), layout, r, c, f_max)
    feasible = finite & out["feasible"]
    p_min, p_max = (np.where(feasible, out[key], np.nan) for key in ("p_min", "p_max"))
    return p_min, p_max, feasible


def _finite(w: np.ndarray, d: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    return np.isfinite(w).all(axis=-1) & np.isfinite(d) & np.isfinite(alpha)


def _sanitise(w: np.ndarray, d: np.ndarray, alpha: np.ndarray, finite: np.ndarray) -> tuple:
    """Replace non-finite problems by a harmless one so no warning or NaN propagates."""
    if finite.all():
        return w, d, alpha
    keep = finite[..., None]
    return np.where(keep, w, 0.0), np.where(finite, d, 0.0), np.where(finite, alpha, 0.0)


def box_lsq(a: np.ndarray, b: np.ndarray, ub: float) -> np.ndarray:
    """Exact ``min ||a x - b||^2`` s.t. ``0 <= x <= ub`` for a batch of full-rank 4x4 problems.

    Enumerates the 3^4 active-set patterns (each variable at 0, at ``ub`` or free), solves each
    reduced least-squares problem in batch and keeps the feasible candidate of least residual;
    the unconstrained optimum of the true active set is among them, so the result is exact.

    Args:
        a: shape (k, 4, 4). b: shape (k, 4). ub: upper bound.

    Returns:
        ``x`` shape (k, 4).
    """
    k = a.shape[0]
    best = np.zeros((k, 4))
    best_cost = np.full(k, np.inf)
    for n_free in range(5):
        for free in itertools.combinations(range(4), n_free):
            fixed = [j for j in range(4) if j not in free]
            values = ub * np.array(list(itertools.product((0.0, 1.0), repeat=len(fixed))))
            x = np.zeros((k, len(values), 4))
            x[:, :, fixed] = values
            if free:
                af = a[:, :, list(free)]
                rhs = b[:, :, None] - a[:, :, fixed] @ values.T  # (k, 4, n_values)
                sol = np.linalg.solve(np.swapaxes(af, 1, 2) @ af, np.swapaxes(af, 1, 2) @ rhs)
                x[:, :, list(free)] = np.swapaxes(sol, 1, 2)
            ok = ((x >= -1e-12) & (x <= ub + 1e-12)).all(axis=-1)
            x = np.clip(x, 0.0, ub)
            cost = np.where(ok, ((x @ np.swapaxes(a, 1, 2) - b[:, None]) ** 2).sum(-1), np.inf)
            j = cost.argmin(axis=1)
            c = cost[np.arange(k), j]
            better = c < best_cost
            best[better] = x[np.arange(k), j][better]
            best_cost[better] = c[better]
    return best


def _fallback(
    w_c: np.ndarray, d: np.ndarray, alpha: np.ndarray, layout: str, r: float, c: float,
    f_max: float, compiled: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted box least squares of the module docstring on k problems (inputs (k, ...));
    ``compiled`` solves it with ``kernels.allocation.box_lsq_kernel`` (same enumeration)."""
    s = fallback_weights(r)
    target = w_c.copy()
    target[:, 2] += d * w_c[:, 0]
    a = s[:, None] * control_mixing(d, alpha, layout, r, c)
    if compiled:
        from cotransport_env.kernels.allocation import box_lsq_kernel

        f = np.empty((len(d), 4))
        box_lsq_kernel(np.ascontiguousarray(a), np.ascontiguousarray(s * target), f_max, f)
    else:
        f = box_lsq(a, s * target, f_max)
    res = np.linalg.norm(np.einsum("kij,kj->ki", a, f) - s * target, axis=-1)
    return f, res


def _solve_analytic(w: np.ndarray, d: np.ndarray, alpha: np.ndarray, layout: str, r: float,
                    c: float, f_max: float) -> dict[str, np.ndarray]:
    """Closed form of (14), (17), (18), (23)-(25) over any batch shape (finite inputs)."""
    w_c, f_base, n, y_lo, y_hi = _segment(w, d, alpha, mixing_inverse(layout, r, c), f_max)
    feasible = y_lo <= y_hi + FEASIBILITY_TOL
    bias = d * w_c[..., 0]
    with np.errstate(invalid="ignore"):
        p_min = np.minimum(y_lo, y_hi) - bias
        p_max = y_hi - bias
        p_star = np.minimum(np.abs(p_min), np.abs(p_max))  # eq. (23)
        tau_adj = adjusted_torque(w_c[..., 2], bias, p_star)  # eq. (25)
        # eq. (24): clip into the band, then into the segment (exact when they meet in a point)
        y = np.clip(np.clip(tau_adj, bias - p_star, bias + p_star), y_lo, y_hi)
        f = f_base + np.where(feasible, y, 0.0)[..., None] * n
    return {"w_c": w_c, "feasible": feasible, "p_min": p_min, "p_max": p_max,
            "p_star": p_star, "tau_adj": tau_adj, "y": y, "thrusts": np.clip(f, 0.0, f_max)}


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
        method: ``"analytic"`` (closed form, vectorised) or ``"qp"`` (qpsolvers, one problem at
            a time; the cross-check).
        layout: ``"x"`` or ``"+"`` (see ``geometry.rotor_geometry``).
        solver: qpsolvers solver name for ``method="qp"``.
        backend: for ``method="analytic"``: ``"numpy"`` (this module's closed form, the
            reference), ``"numba"`` (``kernels.allocation``, the same arithmetic compiled) or
            ``"auto"`` (numba when installed).  The fallback is this module's in both.

    Returns:
        :class:`AllocationResult` over the broadcast batch shape.
    """
    if method not in ("analytic", "qp"):
        raise ValueError(f"method must be 'analytic' or 'qp', got {method!r}")
    if not all(np.isfinite([r, c, f_max])) or min(r, f_max) <= 0:
        raise ValueError(f"need finite r > 0, c and f_max > 0, got {r}, {c}, {f_max}")
    if backend not in ("auto", "numpy", "numba"):
        raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', got {backend!r}")
    r, c, f_max = float(r), float(c), float(f_max)
    w, d, alpha = _broadcast(w_share, d, alpha)
    if method == "analytic" and backend != "numpy" and (kernels.AVAILABLE or backend == "numba"):
        return _allocate_compiled(w, d, alpha, layout, r, c, f_max)
    finite = _finite(w, d, alpha)
    w, d, alpha = _sanitise(w, d, alpha, finite)
    if method == "analytic":
        out = _solve_analytic(w, d, alpha, layout, r, c, f_max)
    else:
        from cotransport_env.control.allocation_qp import solve_qp  # qpsolvers only when asked for

        out = solve_qp(w, d, alpha, layout, r, c, f_max, solver)
    feasible = out["feasible"] & finite
    thrusts = out["thrusts"].copy()
    residual = np.zeros(d.shape)
    bad = ~out["feasible"] & finite
    if bad.any():
        thrusts[bad], residual[bad] = _fallback(out["w_c"][bad], d[bad], alpha[bad], layout, r,
                                                c, f_max)
    hover = np.clip(np.nan_to_num(np.asarray(w_share, float)[..., 0], nan=0.0, posinf=0.0,
                                  neginf=0.0) / 4.0, 0.0, f_max)
    thrusts = np.where(finite[..., None], thrusts, np.broadcast_to(hover, d.shape)[..., None])
    undefined = lambda x: np.where(feasible, x, np.nan)  # noqa: E731
    return AllocationResult(
        thrusts=thrusts, feasible=feasible, fallback=~feasible,
        p_min=undefined(out["p_min"]), p_max=undefined(out["p_max"]),
        p_star=undefined(out["p_star"]), tau_cy_adjusted=undefined(out["tau_adj"]),
        y_torque=np.einsum("...j,...j->...", thrusts, _y_row(d, alpha, layout, r, c)),
        residual=residual,
    )


def _allocate_compiled(w: np.ndarray, d: np.ndarray, alpha: np.ndarray, layout: str, r: float,
                       c: float, f_max: float) -> AllocationResult:
    """The analytic method through ``kernels.allocation``, with this module's fallback."""
    from cotransport_env.kernels.allocation import allocate_kernel

    shape = d.shape
    w2 = np.ascontiguousarray(w, dtype=float).reshape(-1, 4)
    d1 = np.ascontiguousarray(d, dtype=float).reshape(-1)
    a1 = np.ascontiguousarray(alpha, dtype=float).reshape(-1)
    M = d1.size
    thrusts, w_c, out = np.empty((M, 4)), np.empty((M, 4)), np.empty((M, 5))
    feasible, finite = np.empty(M, bool), np.empty(M, bool)
    allocate_kernel(w2, d1, a1, mixing_inverse(layout, r, c), mixing_matrix(layout, r, c),
                    f_max, thrusts, feasible, finite, out, w_c)
    residual = np.zeros(M)
    bad = np.flatnonzero(~feasible & finite)
    if bad.size:
        thrusts[bad], residual[bad] = _fallback(w_c[bad], d1[bad], a1[bad], layout, r, c, f_max,
                                                compiled=True)
        out[bad, 4] = np.einsum("kj,kj->k", thrusts[bad], _y_row(d1[bad], a1[bad], layout, r, c))
    return AllocationResult(
        thrusts=thrusts.reshape(shape + (4,)), feasible=feasible.reshape(shape),
        fallback=~feasible.reshape(shape), p_min=out[:, 0].reshape(shape),
        p_max=out[:, 1].reshape(shape), p_star=out[:, 2].reshape(shape),
        tau_cy_adjusted=out[:, 3].reshape(shape), y_torque=out[:, 4].reshape(shape),
        residual=residual.reshape(shape),
    )


def _y_row(d: np.ndarray, alpha: np.ndarray, layout: str, r: float, c: float) -> np.ndarray:
    """Row 3 of ``W_c`` (eq. 13), shape (..., 4): ``d M_1 - sin(alpha) M_2 + cos(alpha) M_3``."""
    m = mixing_matrix(layout, r, c)
    ca, sa = np.cos(alpha)[..., None], np.sin(alpha)[..., None]
    return d[..., None] * m[0] - sa * m[1] + ca * m[2]
