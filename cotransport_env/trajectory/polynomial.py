"""Piecewise polynomial trajectories (eq. 33), the common type of every reference.

Segment ``i`` is ``sigma_i(t_i) = sum_j a_ij t_i^j`` for segment-local time ``0 <= t_i <= T_i``
(eq. 33), one polynomial per dimension.  Dimensions are the inertial-frame position
``(x, y, z)`` in metres (z down, gravity ``+g e3``) and optionally the yaw ``psi`` in rad.
Time ``t`` is measured in seconds from the start of the first segment.
"""

from __future__ import annotations

import math

import numpy as np

MAX_CACHED_ORDER = 6  # derivative orders whose coefficient tables are built up front


def falling_factorial(order: int, k: int) -> np.ndarray:
    """``j! / (j - k)!`` for ``j = 0..order`` (zero where ``j < k``), shape (order+1,)."""
    j = np.arange(order + 1)
    out = np.ones(order + 1)
    for m in range(k):
        out *= j - m
    return np.where(j >= k, out, 0.0)


class PiecewisePolynomial:
    """A trajectory made of polynomial segments of equal order (eq. 33).

    Args:
        coefficients: shape (n_segments, n_dims, order+1), increasing powers of the
            segment-local time in seconds; units m/s^j (rad/s^j for yaw).  ``n_dims`` is 3
            (inertial ``x, y, z``, z down) or 4 (plus yaw).
        durations: shape (n_segments,), segment durations ``T_i > 0`` in seconds.

    Before ``t = 0`` the start point is held and after the end the end point is held: there
    position is constant and every derivative of order >= 1 is zero.  Continuity between
    segments is whatever the coefficients give; at a junction the right segment is used.
    """

    def __init__(self, coefficients: np.ndarray, durations: np.ndarray) -> None:
        c = np.array(coefficients, dtype=float)
        T = np.array(durations, dtype=float).reshape(-1)
        if c.ndim != 3:
            raise ValueError(
                f"coefficients must have shape (n_segments, n_dims, order+1), got {c.shape}"
            )
        if c.shape[1] not in (3, 4):
            raise ValueError(f"coefficients: n_dims must be 3 or 4, got {c.shape[1]}")
        if c.shape[0] < 1 or c.shape[2] < 1:
            raise ValueError(f"coefficients needs >= 1 segment and >= 1 power, got {c.shape}")
        if T.shape != (c.shape[0],):
            raise ValueError(
                f"durations must have shape ({c.shape[0]},) to match coefficients, got {T.shape}"
            )
        if not (np.all(np.isfinite(T)) and np.all(T > 0)):
            raise ValueError(f"durations must be finite and > 0, got {T}")
        if not np.all(np.isfinite(c)):
            raise ValueError("coefficients must be finite")
        c.setflags(write=False)
        T.setflags(write=False)
        self._c = c
        self._T = T
        self._breaks = np.concatenate([[0.0], np.cumsum(T)])
        self._cached_table: np.ndarray | None = None  # built on the first evaluation

    @property
    def _table(self) -> np.ndarray:
        """:meth:`_derivative_table` up to :data:`MAX_CACHED_ORDER`, built once (lazily: many
        trajectories of Algorithm 1's line searches are never evaluated this way)."""
        if self._cached_table is None:
            self._cached_table = self._derivative_table(min(MAX_CACHED_ORDER, self.order))
        return self._cached_table

    def _derivative_table(self, max_order: int) -> np.ndarray:
        """Coefficients of derivatives 0..max_order, shape (max_order+1, S, D, order+1).

        Entry ``[k, ..., j]`` multiplies ``t^j`` in the ``k``-th derivative.
        """
        K = self.order
        table = np.zeros((max_order + 1,) + self._c.shape)
        for k in range(max_order + 1):
            table[k, ..., : K + 1 - k] = (self._c * falling_factorial(K, k))[..., k:]
        return table

    @property
    def coefficients(self) -> np.ndarray:
        """Shape (n_segments, n_dims, order+1), read-only."""
        return self._c

    @property
    def durations(self) -> np.ndarray:
        """Segment durations, s, shape (n_segments,), read-only."""
        return self._T

    @property
    def breaks(self) -> np.ndarray:
        """Segment start times and the end time, s, shape (n_segments+1,)."""
        return self._breaks.copy()

    @property
    def duration(self) -> float:
        """Total duration, s."""
        return float(self._breaks[-1])

    @property
    def n_dims(self) -> int:
        """3 (x, y, z) or 4 (x, y, z, yaw)."""
        return int(self._c.shape[1])

    @property
    def n_segments(self) -> int:
        """Number of polynomial segments."""
        return int(self._c.shape[0])

    @property
    def order(self) -> int:
        """Polynomial order (highest power)."""
        return int(self._c.shape[2] - 1)

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Segment index, clipped local time and the 'inside' mask for flat times ``t``."""
        seg = np.searchsorted(self._breaks, t, side="right") - 1
        seg = np.clip(seg, 0, self.n_segments - 1)
        local = np.clip(t - self._breaks[seg], 0.0, self._T[seg])
        inside = (t >= 0.0) & (t <= self.duration)
        return seg, local, inside

    def derivatives(self, t: np.ndarray | float, max_order: int) -> np.ndarray:
        """Derivatives ``0..max_order`` at times ``t`` in one pass.

        Args:
            t: times, s, any shape.
            max_order: highest derivative order, >= 0.

        Returns:
            Shape (max_order+1,) + t.shape + (n_dims,); entry ``k`` is the ``k``-th derivative
            in m/s^k (rad/s^k for yaw).  Orders above the polynomial order are zero.
        """
        if int(max_order) != max_order or max_order < 0:
            raise ValueError(f"max_order must be an integer >= 0, got {max_order}")
        max_order = int(max_order)
        t = np.asarray(t, dtype=float)
        flat = t.reshape(-1)
        if not np.all(np.isfinite(flat)):
            raise ValueError("t must be finite")
        table = self._table
        if max_order >= table.shape[0] and self.order >= table.shape[0]:
            table = self._derivative_table(min(max_order, self.order))
        n_avail = min(max_order, table.shape[0] - 1) + 1
        seg, local, inside = self._locate(flat)
        powers = local[:, None] ** np.arange(self.order + 1)
        out = np.zeros((max_order + 1, flat.size, self.n_dims))
        out[:n_avail] = np.einsum("kndj,nj->knd", table[:n_avail, seg], powers)
        out[1:, ~inside] = 0.0
        return out.reshape((max_order + 1,) + t.shape + (self.n_dims,))

    def evaluate(self, t: np.ndarray | float, derivative: int = 0) -> np.ndarray:
        """The ``derivative``-th derivative at times ``t``.

        Args:
            t: times, s, any shape.
            derivative: order >= 0; 0 is position (m) / yaw (rad).

        Returns:
            Shape t.shape + (n_dims,).
        """
        if int(derivative) != derivative or derivative < 0:
            raise ValueError(f"derivative must be an integer >= 0, got {derivative}")
        t = np.asarray(t, dtype=float)
        if derivative > self.order:
            if not np.all(np.isfinite(t)):
                raise ValueError("t must be finite")
            return np.zeros(t.shape + (self.n_dims,))
        return self.derivatives(t, int(derivative))[int(derivative)]

    __call__ = evaluate

    def segment_end_derivatives(self, max_order: int) -> tuple[np.ndarray, np.ndarray]:
        """Left and right limits of derivatives at every segment boundary.

        Returns:
            ``(left, right)`` each shape (max_order+1, n_segments, n_dims): ``left[k, i]`` is the
            ``k``-th derivative at the start of segment ``i``, ``right[k, i]`` at its end
            (evaluated on segment ``i`` itself, so junction continuity is
            ``right[:, i] == left[:, i+1]``).
        """
        K = self.order
        left = np.zeros((max_order + 1, self.n_segments, self.n_dims))
        right = np.zeros_like(left)
        for k in range(min(max_order, K) + 1):
            ck = (self._c * falling_factorial(K, k))[..., k:]
            left[k] = ck[..., 0]
            right[k] = np.sum(ck * self._T[:, None, None] ** np.arange(K + 1 - k), axis=-1)
        return left, right

    def time_scaled(self, factor: float) -> PiecewisePolynomial:
        """The same path flown ``factor`` times slower (durations multiplied by ``factor``)."""
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"factor must be finite and > 0, got {factor}")
        scale = float(factor) ** -np.arange(self.order + 1)
        return PiecewisePolynomial(self._c * scale, self._T * factor)

    def __repr__(self) -> str:
        return (
            f"PiecewisePolynomial(n_segments={self.n_segments}, n_dims={self.n_dims}, "
            f"order={self.order}, duration={self.duration:.6g} s)"
        )


def concatenate(pieces: list[PiecewisePolynomial]) -> PiecewisePolynomial:
    """Join trajectories in time (orders are padded to the highest one)."""
    if not pieces:
        raise ValueError("pieces must be a non-empty list")
    order = max(p.order for p in pieces)
    dims = {p.n_dims for p in pieces}
    if len(dims) != 1:
        raise ValueError(f"pieces must share n_dims, got {sorted(dims)}")
    coeffs = [np.pad(p.coefficients, ((0, 0), (0, 0), (0, order - p.order))) for p in pieces]
    durations = np.concatenate([p.durations for p in pieces])
    return PiecewisePolynomial(np.concatenate(coeffs), durations)
