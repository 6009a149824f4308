"""Certified open-loop wrench bounds of a piecewise polynomial over whole segments (Bernstein).

Why polynomials.  With ``v = g e3 - acc`` (m/s^2, inertial, z down) the nominal thrust is
``f = m |v|`` and the attitude rates of :mod:`.flatness` are ``w_I = b3 x db3 = (v x dv) / |v|^2``
and ``dw_I = d/dt w_I = (v x d2v) / |v|^2 - 2 (v . dv)(v x dv) / |v|^4`` (``db3 x db3 = 0``).
For ``J = diag(a, a, b)`` the torque is ``a dw_I``.  So, with ``q = v . v`` and
``N = q (v x d2v) - 2 (v . dv)(v x dv)``, the three constraints of a :class:`WrenchBox` are signs
of polynomials in time:

    m^2 q - f_lo^2 >= 0,     f_hi^2 - m^2 q >= 0,     tau_max^2 q^4 - a^2 |N|^2 >= 0.

A polynomial on ``[0, 1]`` lies between the smallest and the largest of its Bernstein
coefficients, and halving the interval (de Casteljau) brings them to its range quadratically.
:func:`certify` proves each sign on every segment by subdividing until every piece's
coefficients are >= 0 (proved) or a value is < 0 (violated); a piece still undecided at
``max_depth`` counts as not proved.  Products, sums, derivatives and degree elevation are done in
the Bernstein basis, whose positive weights keep the rounding at the level of the coefficients
(relative 1e-13 or so, far below the 1e-9 asked of the result).  Position order 9 gives degree 56
for the torque polynomial.

Scope: open-loop wrench with ``J`` isotropic about body z (the case of Sec. VI).  Other inertias
need the integrated yaw and are not polynomial; :func:`certified_stretch` raises for them.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from .polynomial import PiecewisePolynomial

MAX_DEPTH = 30  # halvings of a segment's time before a piece counts as unproved


@cache
def _binomials(n: int) -> np.ndarray:
    return np.array([math.comb(n, k) for k in range(n + 1)], float)


def bernstein_from_monomial(c: np.ndarray) -> np.ndarray:
    """Bernstein coefficients on [0, 1] (..., n+1) of ``sum_j c[..., j] x^j``."""
    n = c.shape[-1] - 1
    out = np.zeros_like(c, dtype=float)
    for i in range(n + 1):
        j = np.arange(i + 1)
        w = np.array([math.comb(i, k) / math.comb(n, k) for k in j])
        out[..., i] = np.sum(c[..., : i + 1] * w, axis=-1)
    return out


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bernstein coefficients of the product (..., m+n+1) of two polynomials (..., m+1) and
    (..., n+1) given by theirs."""
    m, n = a.shape[-1] - 1, b.shape[-1] - 1
    A, B = a * _binomials(m), b * _binomials(n)
    lead = np.broadcast_shapes(A.shape[:-1], B.shape[:-1])
    A, B = np.broadcast_to(A, lead + A.shape[-1:]), np.broadcast_to(B, lead + B.shape[-1:])
    out = np.zeros(lead + (m + n + 1,))
    for i in range(m + 1):
        out[..., i: i + n + 1] += A[..., i: i + 1] * B
    return out / _binomials(m + n)


def elevate(a: np.ndarray, degree: int) -> np.ndarray:
    """The same polynomial (..., n+1) written with Bernstein degree ``degree`` >= n."""
    n = a.shape[-1] - 1
    return multiply(a, np.ones(degree - n + 1)) if degree > n else a


def derivative(a: np.ndarray) -> np.ndarray:
    """Bernstein coefficients (..., n) of d/dx of a polynomial (..., n+1) on [0, 1]."""
    n = a.shape[-1] - 1
    return n * np.diff(a, axis=-1) if n > 0 else np.zeros_like(a)


def split(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """De Casteljau at x = 1/2: the coefficients (..., n+1) on [0, 1/2] and on [1/2, 1],
    each reparametrised to [0, 1]."""
    rows = [a]
    for _ in range(a.shape[-1] - 1):
        rows.append(0.5 * (rows[-1][..., :-1] + rows[-1][..., 1:]))
    left = np.stack([r[..., 0] for r in rows], axis=-1)
    right = np.stack([r[..., -1] for r in rows[::-1]], axis=-1)
    return left, right


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return sum(multiply(a[..., k, :], b[..., k, :]) for k in range(3))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack([multiply(a[..., (k + 1) % 3, :], b[..., (k + 2) % 3, :])
                     - multiply(a[..., (k + 2) % 3, :], b[..., (k + 1) % 3, :])
                     for k in range(3)], axis=-2)


def wrench_polynomials(traj: PiecewisePolynomial, f_lo: float, f_hi: float, tau_max: float,
                       mass: float, inertia_xy: float, gravity: float) -> list[np.ndarray]:
    """The three constraint polynomials of the module docstring on every segment, in the
    segment's own time scaled to [0, 1]: Bernstein coefficients (n_segments, degree+1),
    units N^2 (thrust) and N^2 m^2 s^-8... (torque; only the sign matters)."""
    T = traj.durations[:, None, None]
    pos = bernstein_from_monomial(traj.coefficients[:, :3] * T ** np.arange(traj.order + 1))
    acc = derivative(derivative(pos)) / T**2  # m/s^2, (n, 3, deg+1)
    v = -acc
    v[:, 2] += gravity
    dv = -derivative(derivative(derivative(pos))) / T**3
    d2v = -derivative(derivative(derivative(derivative(pos)))) / T**4
    q = _dot(v, v)
    N = multiply(q[:, None], _cross(v, d2v)) - 2.0 * multiply(_dot(v, dv)[:, None],
                                                             _cross(v, dv))
    q4 = multiply(multiply(q, q), multiply(q, q))
    torque = tau_max**2 * q4 - inertia_xy**2 * elevate(_dot(N, N), q4.shape[-1] - 1)
    return [mass**2 * q - f_lo**2, f_hi**2 - mass**2 * q, torque]


def nonnegative(a: np.ndarray, max_depth: int = MAX_DEPTH) -> bool:
    """Whether the polynomials with Bernstein coefficients ``a`` (n, deg+1) on [0, 1] are all
    >= 0 on the whole interval, proved by subdivision (``False`` also when not proved within
    ``max_depth`` halvings)."""
    pieces, depth = a, 0
    while len(pieces):
        if np.any(pieces[:, [0, -1]] < 0.0):
            return False  # a value of the polynomial itself is negative
        pieces = pieces[np.min(pieces, axis=1) < 0.0]
        if not len(pieces):
            return True
        if depth == max_depth:
            return False
        left, right = split(pieces)
        pieces, depth = np.concatenate([left, right]), depth + 1
    return True


def wrench_certified(traj: PiecewisePolynomial, box: object, mass: float, inertia: np.ndarray,
                     gravity: float) -> bool:
    """Whether the open-loop nominal wrench of ``traj`` is inside ``box`` (a ``WrenchBox``) at
    every time, proved (module docstring).  ``inertia`` (3,) or (3, 3) must be
    ``diag(a, a, b)``."""
    a = _isotropic_a(inertia)
    polys = wrench_polynomials(traj, box.f_lo, box.f_hi, box.tau_max, mass, a, gravity)
    return all(nonnegative(p) for p in polys)


def certified_stretch(traj: PiecewisePolynomial, box: object, mass: float, inertia: np.ndarray,
                      gravity: float, rtol: float = 1e-7) -> float:
    """Smallest uniform time factor ``s >= 1`` (to ``rtol``, on the safe side) for which
    :func:`wrench_certified` holds for ``traj.time_scaled(s)``; ``inf`` if none up to 1e3.

    Bracketing starts at ``1 + rtol`` and doubles the excess, then bisects: the factor
    returned is always one that was proved.
    """
    if wrench_certified(traj, box, mass, inertia, gravity):
        return 1.0
    lo, excess = 1.0, rtol
    while not wrench_certified(traj.time_scaled(1.0 + excess), box, mass, inertia, gravity):
        lo, excess = 1.0 + excess, 2.0 * excess
        if excess > 1e3:
            return math.inf
    hi = 1.0 + excess
    while hi - lo > rtol * lo:
        mid = 0.5 * (lo + hi)
        if wrench_certified(traj.time_scaled(mid), box, mass, inertia, gravity):
            hi = mid
        else:
            lo = mid
    return hi


def _isotropic_a(inertia: np.ndarray) -> float:
    J = np.asarray(inertia, float)
    J = np.diag(J) if J.ndim == 1 else J
    if not (np.allclose(J, np.diag(np.diag(J))) and np.isclose(J[0, 0], J[1, 1])):
        raise ValueError(f"inertia = {J.tolist()} is invalid for the certified bound; allowed: "
                         "diag(a, a, b) (isotropic about body z, kg m^2)")
    return float(J[0, 0])
