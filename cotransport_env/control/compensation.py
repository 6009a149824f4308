"""The pairwise torque compensation of Sec. III (eqs. 22-25), shared by both allocation routes.

A robot cannot know its partner's command, so it keeps its bias torque ``g = w(3) - d f_cz``
inside a symmetric band ``[-p*, p*]`` that its partner can mirror (eq. 23), and moves to the
point of the band that makes the pair's sum exact (eq. 25, as corrected in
``control.allocation``).  Both are scalar functions, compiled (``cotransport_env.jit``) and
usable on floats or arrays of one shape.
"""

from __future__ import annotations

import numpy as np

from cotransport_env.jit import kernel


@kernel(inline=True)
def deadband(p_min, p_max):
    """Eq. (23): ``p* = min(|p_min|, |p_max|)``, N m, from the bias range of eqs. (17)-(18)."""
    return np.minimum(np.abs(p_min), np.abs(p_max))


@kernel(inline=True)
def adjusted_torque(tau_cy, bias, p_star):
    """Eq. (25) as corrected in the module docstring: ``bias - p* + 2 max(tau_cy, 0)``.

    Args:
        tau_cy: control-frame y-torque share, N m; bias: ``d f_cz``, N m; p_star: eq. (23),
            N m (floats, or arrays of one shape).

    Returns:
        ``tau_cy'``, N m.
    """
    return bias - p_star + 2.0 * np.maximum(tau_cy, 0.0)
