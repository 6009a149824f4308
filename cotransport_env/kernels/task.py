"""Compiled (Numba) terminations and reward: ``tasks.termination_flags`` and
``tasks.reward_terms`` in one pass.  Why compiled: at one environment the NumPy versions cost
about 35 us per step in a dozen whole-array calls, a sixth of the step budget."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def task_kernel(x, e_p, e_R, thrust, f_hover, f_max, weights, ground_z, cos_tilt, tube,
                flags, terms, reward):
    """Per environment: termination flags (B, 4) in ``tasks.TERMINATIONS`` order, reward terms
    (B, 5) in ``tasks.REWARD_TERMS`` order and their sum ``reward`` (B,).

    Args:
        x: (B, 18) true states; e_p, e_R: (B, 3) errors; thrust: (B, N, 4) applied, N.
        f_hover, f_max: N.  weights: (alive_bonus, position_weight, attitude_weight,
            effort_weight, termination_penalty).  ground_z: m; cos_tilt: cos of the tilt limit;
            tube: tube radius, m.
    """
    B, N = thrust.shape[0], thrust.shape[1]
    for b in range(B):
        finite = True
        for k in range(18):
            finite = finite and math.isfinite(x[b, k])
        ep = math.sqrt(e_p[b, 0] ** 2 + e_p[b, 1] ** 2 + e_p[b, 2] ** 2)
        eR = math.sqrt(e_R[b, 0] ** 2 + e_R[b, 1] ** 2 + e_R[b, 2] ** 2)
        flags[b, 0] = not finite
        flags[b, 1] = x[b, 2] >= ground_z
        flags[b, 2] = x[b, 14] < cos_tilt
        flags[b, 3] = ep > tube
        done = 1.0 if (flags[b, 0] or flags[b, 1] or flags[b, 2] or flags[b, 3]) else 0.0
        ep = ep if math.isfinite(ep) else 0.0
        eR = eR if math.isfinite(eR) else 0.0
        effort = 0.0
        for n in range(N):
            for k in range(4):
                u = (thrust[b, n, k] - f_hover) / f_max
                effort += u * u
        effort /= 4 * N
        terms[b, 0] = weights[0] * (1.0 - done)
        terms[b, 1] = -weights[1] * ep
        terms[b, 2] = -weights[2] * eR
        terms[b, 3] = -weights[3] * effort
        terms[b, 4] = -weights[4] * done
        reward[b] = terms[b, 0] + terms[b, 1] + terms[b, 2] + terms[b, 3] + terms[b, 4]
