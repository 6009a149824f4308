"""The action units shared by policies and environments: one rotor's command in ``[-1, 1]``.

| mode                | rotor thrust command (N)                                                |
|---------------------|-------------------------------------------------------------------------|
| thrust              | ``f = clip((clip(a, -1, 1) + 1) / 2 f_max, 0, f_max)``                  |
| residual            | ``f = clip(f_ctrl + residual_scale clip(a, -1, 1), 0, f_max)``          |

``f_ctrl`` in residual mode passes through the thrust-mode mapping of its own action
(``thrust_of_action(action_of_thrust(f_ctrl))``), so that a zero residual gives exactly the
thrusts of thrust mode driven by the controller's ``act``.  NaN propagates through every clip
(the environments reject non-finite actions before they get here).
"""

from __future__ import annotations

import numpy as np

from cotransport_env.jit import kernel


@kernel(inline=True)
def clip(v, lo, hi):
    """``np.clip`` of one float: NaN stays NaN, and ``-0.0`` clipped at 0 gives ``0.0``."""
    if v != v:
        return v
    v = v if v > lo else lo
    return v if v < hi else hi


@kernel(inline=True)
def thrust_of_action(a, f_max):
    """Thrust mode: one action in [-1, 1] (clipped) -> rotor thrust in [0, f_max] N."""
    return clip(0.5 * (clip(a, -1.0, 1.0) + 1.0) * f_max, 0.0, f_max)


@kernel(inline=True)
def action_of_thrust(f, f_max):
    """One rotor thrust in [0, f_max] N -> its thrust-mode action in [-1, 1] (linear)."""
    return 2.0 * f / f_max - 1.0


@kernel(inline=True)
def residual_thrust(a, f_ctrl, f_max, scale):
    """Residual mode: the controller's thrust ``f_ctrl`` (N) plus ``scale`` (N) times the
    action ``a`` clipped to [-1, 1], in [0, f_max]."""
    base = thrust_of_action(action_of_thrust(f_ctrl, f_max), f_max)
    return clip(base + scale * clip(a, -1.0, 1.0), 0.0, f_max)


def margin_clip(residual: np.ndarray, f_base: np.ndarray, f_max: float) -> np.ndarray:
    """A thrust residual (N, any shape) clipped per rotor to ``+-min(f_base, f_max - f_base)``,
    the margin the rotor has both ways from its base thrust ``f_base`` (N, same shape, in
    [0, f_max]).

    Clipping ``f_base + residual`` to [0, f_max] alone truncates a residual on one side only
    when the rotor is near a limit, so a zero-mean correction (noise-driven, say) turns into a
    biased one that the base's integrators must then fight.  With this clip the sum stays in
    [0, f_max] and the clipped residual is odd in the residual: ``margin_clip(-r) ==
    -margin_clip(r)``.
    """
    f_base = np.asarray(f_base, float)
    margin = np.maximum(np.minimum(f_base, f_max - f_base), 0.0)
    return np.clip(np.asarray(residual, float), -margin, margin)


@kernel
def _thrusts_of_actions(a, f_max, out):
    for i in range(a.shape[0]):
        out[i] = thrust_of_action(a[i], f_max)


@kernel
def _actions_of_thrusts(f, f_max, out):
    for i in range(f.shape[0]):
        out[i] = action_of_thrust(f[i], f_max)


def action_to_thrust(action: np.ndarray, f_max: float) -> np.ndarray:
    """Thrust-mode actions (any shape) -> rotor thrusts in [0, f_max] N
    (:func:`thrust_of_action` on each)."""
    a = np.asarray(action, float)
    out = np.empty(a.size)
    _thrusts_of_actions(np.ascontiguousarray(a.reshape(-1)), float(f_max), out)
    return out.reshape(a.shape)


def thrust_to_action(thrusts: np.ndarray, f_max: float) -> np.ndarray:
    """Rotor thrusts in [0, f_max] N (any shape) -> thrust-mode actions in [-1, 1]
    (:func:`action_of_thrust` on each)."""
    f = np.asarray(thrusts, float)
    out = np.empty(f.size)
    _actions_of_thrusts(np.ascontiguousarray(f.reshape(-1)), float(f_max), out)
    return out.reshape(f.shape)
