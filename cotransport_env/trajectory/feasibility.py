"""Section IV: closed-loop wrench bounds (Prop. 2, eqs. 27-31) and wrench output spaces (eq. 32).

Frames: inertial and body are z down; a robot's *control* frame is the body frame rotated about
z by its attachment angle ``alpha_i`` (eq. 11).  A *share* is a net wrench divided by the
number of robots ``N``: ``(f_z, tau_x, tau_y, tau_z) / N`` in N and N m.

Output space (eq. 32), membership of a control-frame share ``w_c`` of robot ``i``: the rows
1, 2, 4 of ``W_c^i f = w_c`` must have a solution with ``0 <= f <= f_max`` (the segment of
NOTES.md, from ``control.allocation.bias_torque_range``), ``p_min <= 0 <= p_max``
so that the symmetric band of eq. (22)-(23) exists (otherwise eq. (26) has no solution), and
``|tau_cy| <= 2 p*``.  Everything here is exact (closed form) except where said otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from cotransport_env.control.allocation import allocate, bias_torque_range
from cotransport_env.physics.geometry import control_mixing, control_rotation, object_mixing

TOL = 1e-9  # N m, slack on the output-space inequalities


# ---------------------------------------------------------------------------------------------
# Bounds on the SE(3) controller (Sec. IV-A)


@dataclass(frozen=True)
class ClosedLoopParams:
    """Gains and design constants of Propositions 1 and 2 (gains on the total wrench)."""

    kp: float = 4.0  # N/m
    kv: float = 6.0  # N s/m
    kR: float = 15.0  # N m/rad
    kw: float = 8.0  # N m s/rad
    psi1: float = 1e-4  # bound on the attitude error function Psi, < 1
    e_p_max: float = 0.1  # m, bound on the initial position error
    A1: float = 0.5  # constant of Prop. 1, 0 < A1 < min{...}
    A2: float = 0.1  # constant of Prop. 1 (only used by check_proposition1)


@dataclass(frozen=True)
class TrackingErrorBounds:
    """Prop. 2: ``|e_R| <= e_R``, ``|e_w| <= e_w`` (rad/s), ``|e_p|^2 + |e_v|^2 <= rho^2``."""

    e_R: float
    e_w: float
    rho: float  # m and m/s (eq. 28 bounds the sum of squares)


def _eig(inertia: np.ndarray) -> tuple[float, float]:
    J = np.asarray(inertia, float)
    lam = np.linalg.eigvalsh(np.diag(J) if J.ndim == 1 else J)
    return float(lam[0]), float(lam[-1])


def gamma(psi1: float) -> float:
    """``gamma = sqrt(psi1 (2 - psi1))`` of Prop. 1."""
    return float(np.sqrt(psi1 * (2.0 - psi1)))


def tracking_error_bounds(p: ClosedLoopParams, mass: float,
                          inertia: np.ndarray) -> TrackingErrorBounds:
    """Prop. 2, eqs. (27)-(28), for mass ``m`` (kg) and inertia ``J`` (kg m^2)."""
    lam_min, _ = _eig(inertia)
    M1 = 0.5 * np.array([[p.kp, -p.A1], [-p.A1, mass]])
    lam_m1 = float(np.linalg.eigvalsh(M1)[0])
    if lam_m1 <= 0:
        raise ValueError(f"A1 = {p.A1} makes M1 indefinite; need A1 < sqrt(kp m)")
    return TrackingErrorBounds(
        e_R=float(np.sqrt(2.0 * p.psi1)),
        e_w=float(np.sqrt(2.0 * p.kR * p.psi1 / lam_min)),
        rho=float(np.sqrt(p.kp * p.e_p_max**2 / (2.0 * lam_m1))),
    )


def check_proposition1(p: ClosedLoopParams, mass: float, inertia: np.ndarray,
                       B: float) -> dict[str, bool]:
    """The conditions on ``A1``, ``A2`` and ``D1, D12, D2`` of Prop. 1 (eqs. 36-38).

    ``B`` (N) is the largest nominal thrust.  The printed last condition uses the largest
    eigenvalue of ``D2``; we test the smallest, which is sufficient for both readings.
    """
    lmin, lmax = _eig(inertia)
    g, m = gamma(p.psi1), mass
    a1 = min(p.kv * (1 - g), np.sqrt(p.kp * m),
             4 * m * p.kp * p.kv * (1 - g) ** 2 / (p.kv**2 * (1 + g) ** 2 + 4 * m * p.kp * (1 - g)))
    a2 = min(p.kw, np.sqrt(p.kR * lmin),
             4 * p.kR * p.kw * lmin**2 / (p.kw**2 * lmax + 4 * p.kR * lmin**2))
    off1 = -p.A1 * p.kv * (1 + g) / (2 * m)
    D1 = np.array([[p.A1 * p.kp * (1 - g) / m, off1], [off1, p.kv * (1 - g) - p.A1]])
    D12 = np.array([[p.A1 * B / m, 0.0], [B + p.kp * p.e_p_max, 0.0]])
    off2 = -p.A2 * p.kw / (2 * lmin)
    D2 = np.array([[p.A2 * p.kR / lmax, off2], [off2, p.kw - p.A2]])
    l1 = float(np.linalg.eigvalsh(D1)[0])
    return {
        "psi1": 0 < p.psi1 < 1,
        "A1": 0 < p.A1 < a1,
        "A2": 0 < p.A2 < a2,
        "D": l1 > 0 and float(np.linalg.eigvalsh(D2)[0]) > 4 * np.linalg.norm(D12, 2) ** 2 / l1,
    }


@dataclass(frozen=True)
class ClosedLoopWrench:
    """Eqs. (29)-(31) along samples: net thrust range (N), torque bound (N m), ``|w_des|``."""

    thrust_lo: np.ndarray
    thrust_hi: np.ndarray
    torque: np.ndarray
    omega_des: np.ndarray


def closed_loop_wrench_bounds(p: ClosedLoopParams, mass: float, inertia: np.ndarray,
                              thrust: np.ndarray, jerk: np.ndarray,
                              omega_dot: np.ndarray) -> ClosedLoopWrench:
    """Eqs. (29)-(31) evaluated pointwise along a nominal trajectory.

    Args:
        thrust: nominal thrust ``m |g e3 - acc|``, N, shape (n,).
        jerk: ``|d^3 sigma/dt^3|`` or the vectors, m/s^3, shape (n,) or (n, 3).
        omega_dot: nominal ``|dw_des|`` or the vectors, rad/s^2, shape (n,) or (n, 3).

    The paper's ``[b, B]`` is the envelope of the sampled nominal thrust; we use the value at
    each sample, which is the same bound applied pointwise.  ``(|e_p|, |e_v|)`` lie in the disc
    of eq. (28), so every linear form ``a |e_p| + b |e_v|`` is bounded by
    ``rho sqrt(a^2 + b^2)`` (Cauchy-Schwarz).  Eq. (30) is printed with ``sqrt(lambda_max(J))``;
    ``|w x J w| <= lambda_max(J) |w|^2`` is the dimensionally consistent form we use.  The
    acceleration norm printed inside X is the jerk term ``m |d^3 sigma/dt^3|`` of
    ``dF_des/dt`` (the PDF extraction lost a dot); ``|dw_des|`` takes its nominal flatness
    value, as the paper assumes after eq. (31).
    """
    e = tracking_error_bounds(p, mass, inertia)
    _, lmax = _eig(inertia)
    g = gamma(p.psi1)
    thrust = np.asarray(thrust, float)
    jerk = np.asarray(jerk, float)
    dw = np.asarray(omega_dot, float)
    jerk = np.linalg.norm(jerk, axis=-1) if jerk.ndim == thrust.ndim + 1 else jerk
    dw = np.linalg.norm(dw, axis=-1) if dw.ndim == thrust.ndim + 1 else dw
    spread = e.rho * np.hypot(p.kp, p.kv)  # eq. (29)
    lo, hi = thrust - spread, thrust + spread
    x = (e.rho * np.hypot(p.kp * p.kv * (g + 1) / mass,
                          abs(p.kv**2 / mass - p.kp) + g * p.kv**2 / mass)
         + mass * jerk + g * p.kv * thrust / mass)  # X of Appendix I
    w_des = np.where(lo > 0, x / np.where(lo > 0, lo, 1.0), np.inf)  # eq. (31)
    tau = (p.kR * e.e_R + p.kw * e.e_w + lmax * (w_des + e.e_w) ** 2
           + lmax * (e.e_w * w_des + dw))  # eq. (30)
    return ClosedLoopWrench(thrust_lo=lo, thrust_hi=hi, torque=tau, omega_des=w_des)


# ---------------------------------------------------------------------------------------------
# Quadrotor wrench output space (Sec. IV-B, eq. 32)


@dataclass(frozen=True)
class Robot:
    """Robot ``i``: attachment ``d`` (m), ``alpha`` (rad), rotor arm ``r`` (m), yaw coefficient
    ``c`` (m), rotor limit ``f_max`` (N) and rotor layout (eq. 1).  ``d``, ``alpha`` may be
    arrays of shape (N,) to describe a whole fleet."""

    d: np.ndarray | float
    alpha: np.ndarray | float
    r: float = 0.1414
    c: float = 0.02
    f_max: float = 0.9
    layout: str = "x"


def control_to_object(w_c: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Control-frame share (..., 4) -> object-frame share (inverse of eq. 11)."""
    Rc = control_rotation(alpha)
    return np.einsum("...ji,...j->...i", Rc, np.asarray(w_c, float))


def bias_range(w_c: np.ndarray, robot: Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``p_min``, ``p_max`` (N m) and feasibility of (14) for control-frame shares ``w_c``.

    ``w_c`` shape (..., 4) ``(f_cz, tau_cx, tau_cy, tau_cz)``; ``tau_cy`` is ignored.
    """
    w_obj = control_to_object(w_c, robot.alpha)
    return bias_torque_range(w_obj, robot.d, robot.alpha, robot.r, robot.c, robot.f_max,
                             robot.layout)


def p_star(w_c: np.ndarray, robot: Robot) -> np.ndarray:
    """Eq. (23) ``p* = min(|p_min|, |p_max|)`` (N m) as a function of ``w_c`` (..., 4).

    NaN where (14) is infeasible; ``tau_cy`` (entry 2) is ignored.
    """
    p_min, p_max, _ = bias_range(w_c, robot)
    return np.minimum(np.abs(p_min), np.abs(p_max))


def output_space_margin(w_c: np.ndarray, robot: Robot) -> np.ndarray:
    """``2 p* - |tau_cy|`` (N m) for shares in eq. (32); ``-inf`` if there is no band.

    No band: (14) infeasible, or ``0`` outside ``[p_min, p_max]`` (eq. 22 cannot hold).
    """
    w_c = np.asarray(w_c, float)
    p_min, p_max, feasible = bias_range(w_c, robot)
    band = feasible & (p_min <= TOL) & (p_max >= -TOL)
    margin = 2.0 * np.minimum(np.abs(p_min), np.abs(p_max)) - np.abs(w_c[..., 2])
    return np.where(band, margin, -np.inf)


def in_output_space(w_c: np.ndarray, robot: Robot) -> np.ndarray:
    """Membership of control-frame shares ``w_c`` (..., 4) in ``W_c^i`` of eq. (32), bool."""
    return output_space_margin(w_c, robot) >= -TOL


def achievable(w_c: np.ndarray, robot: Robot) -> np.ndarray:
    """``w_c = W_c^i f`` for some ``0 <= f <= f_max`` (eq. 13); exact, ``W_c^i`` is invertible.

    This is the raw output set of the rotors, before the compensation of eqs. (22)-(25).
    """
    W = control_mixing(robot.d, robot.alpha, robot.layout, robot.r, robot.c)
    f = np.linalg.solve(W, np.asarray(w_c, float)[..., None])[..., 0]
    return np.all((f >= -TOL) & (f <= robot.f_max + TOL), axis=-1)


def hover_imbalance(thrust: float, robot: Robot) -> np.ndarray:
    """Static torque (N m) that the paper's allocation leaves at a level hover.

    Every robot allocates its share ``(thrust / N, 0, 0, 0)`` of a pure-thrust command by
    eqs. (14)-(25) (``control.allocation.allocate``); the result is the sum of the robots'
    object-frame wrenches (eq. 2 on eq. 1), torque part, about the object origin (the nominal
    centre of mass), body frame, z down.  Zero under Assumption 1 (Proposition 1); otherwise the
    torque that the SE(3) loop must hold against with an attitude error (or integral action).
    Each robot's own rotors give ``-p*`` about its control y axis and its thrust
    ``d_i thrust / N``, so the sum is
    ``sum_i (d_i thrust / N - p*_i) (-sin alpha_i, cos alpha_i, 0)``.

    Args:
        thrust: total thrust ``m g``, N.
        robot: the fleet, ``d`` and ``alpha`` of shape (..., N).

    Returns:
        (..., 3) ``(tau_x, tau_y, tau_z)``, N m.
    """
    d, alpha = np.broadcast_arrays(np.asarray(robot.d, float), np.asarray(robot.alpha, float))
    if d.ndim == 0:
        d, alpha = d[None], alpha[None]
    share = np.array([thrust / d.shape[-1], 0.0, 0.0, 0.0])
    f = allocate(share, d, alpha, robot.r, robot.c, robot.f_max, layout=robot.layout).thrusts
    wrench = np.einsum("...ij,...j->...i", object_mixing(d, alpha, robot.layout, robot.r,
                                                         robot.c), f)
    return wrench[..., 1:].sum(axis=-2)


def min_hover_fraction(thrust: float, robot: Robot) -> float:
    """Smallest largest rotor thrust, over ``f_max``, with which the fleet holds a level hover.

    The linear program ``max t`` over ``0 <= g <= 1`` (one entry per rotor, ``4N``) with
    ``sum_i G_i g_i = t (thrust, 0, 0, 0)`` (``G_i`` eq. 2 on eq. 1, about the object origin:
    thrust, no torque about any axis) gives ``f = f_max g / t``, whose largest entry is
    ``f_max / t``; the result is ``1 / (t f_max)`` in units of ``f_max``.  Any allocation,
    centralised or not, needs at least this; a centro-symmetric ring has ``thrust / (4 N f_max)``
    up to the rotors' small yaw and arm terms.  ``inf`` where no allocation exists (the origin
    outside the rotors' hull).  Solved by ``scipy.optimize.linprog`` (HiGHS).

    Args:
        thrust: total thrust ``m g``, N (> 0).
        robot: the fleet, ``d`` and ``alpha`` of shape (N,).
    """
    G = object_mixing(np.atleast_1d(robot.d), np.atleast_1d(robot.alpha), robot.layout,
                      robot.r, robot.c)
    A = np.concatenate(list(G), axis=1)
    n = A.shape[1]
    target = np.array([[thrust], [0.0], [0.0], [0.0]])
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    res = linprog(cost, A_eq=np.hstack([A, -target]), b_eq=np.zeros(4),
                  bounds=[(0.0, 1.0)] * n + [(0.0, None)], method="highs")
    t = res.x[-1] if res.status == 0 else 0.0
    return float(1.0 / (t * robot.f_max)) if t > 0 else float("inf")


def ball_polytope(radius: float, n_points: int = 200) -> np.ndarray:
    """Vertices (n_points, 3) of a polytope *containing* the ball of ``radius``.

    Fibonacci points on the sphere, scaled so that the hull's inradius is ``radius``.
    """
    k = np.arange(n_points) + 0.5
    z = 1.0 - 2.0 * k / n_points
    phi = np.pi * (1.0 + 5.0**0.5) * k
    u = np.stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z], axis=1)
    inradius = float(np.min(-ConvexHull(u).equations[:, -1]))
    return u * radius / inradius


@dataclass(frozen=True)
class BoxCheck:
    """Result of :func:`box_in_output_spaces`.

    Attributes:
        inside: sufficient test passed for every robot: all vertices of the circumscribed
            polytope (thrust ends x :func:`ball_polytope`) are members; exact for that polytope
            by convexity of eq. (32) (Appendix II), so the box is certainly inside.
        sampled_inside: necessary test: sampled points of the box's boundary (thrust ends x
            sphere) are members; ``False`` proves the box is not inside.
        inside_per_robot: shape (N,), the sufficient test per robot.
        margin: shape (N,), smallest ``2 p* - |tau_cy|`` (N m) over the sufficient vertices.
    """

    inside: bool
    sampled_inside: bool
    inside_per_robot: np.ndarray
    margin: np.ndarray


def box_in_output_spaces(f_lo: float, f_hi: float, eps_tau: float, robot: Robot,
                         n_points: int = 200) -> BoxCheck:
    """Sec. IV-B: does ``{f_z/N in [f_lo, f_hi], |tau|/N <= eps_tau}`` lie in every ``W_c^i``?

    Args:
        f_lo, f_hi: per-robot share of the net thrust, N.
        eps_tau: per-robot share of the net torque norm, N m.
        robot: the fleet (``d``, ``alpha`` of shape (N,)).
        n_points: directions sampling the torque ball.

    The rotation of eq. (11) preserves ``|tau|``, so the box is the same set in every control
    frame.  It is convex with extreme points ``{f_lo, f_hi} x sphere``.
    """
    outer = ball_polytope(eps_tau, n_points)
    sphere = outer / np.linalg.norm(outer, axis=1, keepdims=True) * eps_tau

    def points(tau: np.ndarray) -> np.ndarray:
        f = np.repeat([f_lo, f_hi], len(tau))[:, None]
        return np.concatenate([f, np.tile(tau, (2, 1))], axis=1)

    d = np.atleast_1d(np.asarray(robot.d, float))
    alpha = np.atleast_1d(np.asarray(robot.alpha, float))
    margins, sampled = [], True
    for di, ai in zip(d, alpha, strict=True):
        one = Robot(di, ai, robot.r, robot.c, robot.f_max, robot.layout)
        margins.append(float(np.min(output_space_margin(points(outer), one))))
        sampled &= bool(np.all(in_output_space(points(sphere), one)))
    margin = np.array(margins)
    per_robot = margin >= -TOL
    return BoxCheck(inside=bool(per_robot.all()), sampled_inside=sampled,
                    inside_per_robot=per_robot, margin=margin)
