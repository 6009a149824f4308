"""Reward terms and termination rules of the transport task, for one environment at a time:
:func:`outcome_row` codes the formula and the table below (``envs.task`` steps it).

Reward (shared by the team, per environment and step; weights in ``cfg.env``)::

    r = alive + position + attitude + effort + termination
      = alive_bonus * (1 - done) - position_weight * |e_p| - attitude_weight * |e_R|
        - effort_weight * mean_{i,k} ((f_ik - f_hover) / f_max)^2 - termination_penalty * done

with ``e_p`` the true position error (m), ``e_R`` the attitude error of eq. (9) against the SE(3)
desired attitude of the true state, ``f_ik`` the applied thrust commands, ``f_hover = m g / 4N``
and ``done`` the termination flag of this step.  Non-finite errors count as 0 in the terms (the
step is terminated and penalised instead).

Terminations (any ends every agent of the environment at once):

| name      | condition                                                        |
|-----------|------------------------------------------------------------------|
| nonfinite | a component of the true state is NaN or infinite, or R has left  |
|           | SO(3) by more than :data:`SO3_DEFECT` (a diverged step)          |
| ground    | payload ``z >= env.ground_z`` (z down: at or below ground)       |
| tilt      | angle between body and inertial z axes ``> env.tilt_limit``      |
| tube      | ``|e_p| > env.tube_radius``                                      |
| collision | the assembly's disc touches a box of ``cfg.obstacles``           |

The disc (``obstacles.assembly_disc``) bounds the whole assembly: radius = largest attachment
radius + perturbation + centre-of-mass offset + rotor arm + ``payload.disc_margin``, thickness
``payload.disc_thickness``; tilted with the body (a conservative bound, ``obstacles``).  The
robots do not observe the obstacles: avoiding them is the reference's job (``planning.plan``).

Truncation (``steps >= sim.max_steps`` without termination) is the caller's: ``envs.task``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cotransport_env.config import Config
from cotransport_env.config.schema import hover_thrust
from cotransport_env.jit import broadcast_rows, kernel
from cotransport_env.physics.dynamics import STATE_DIM, STATE_POS, STATE_ROT, STATE_RZZ
from cotransport_env.planning.obstacles import assembly_disc, config_corners, disc_clearance_row

SO3_DEFECT = 1e-6
"""The ``nonfinite`` termination also ends an episode whose rotation has left SO(3) by more
than this (``max |R^T R - I|``): the RK4 step has diverged (e.g. spin rates far beyond what the
control period resolves), and its numbers no longer describe a rigid body.  A healthy step
keeps the defect near 1e-15 (two Newton projections per substep)."""

TERMINATIONS = ("nonfinite", "ground", "tilt", "tube", "collision")
REWARD_TERMS = ("alive", "position", "attitude", "effort", "termination")


class TaskParams(NamedTuple):
    """Constants of the task (``cfg.env`` and the rotor limits).

    Attributes:
        residual: residual action mode (else thrust mode).
        f_hover: nominal per-rotor hover thrust ``m g / 4N``, N; f_max: N.
        residual_scale: N per unit of residual action.
        weights: (5,) ``alive_bonus, position_weight, attitude_weight, effort_weight,
            termination_penalty``.
        ground_z: m; cos_tilt: cosine of ``tilt_limit``; tube: m; max_steps: truncation.
        obstacles: (K, 2, 3) boxes of ``cfg.obstacles``, m (K = 0: no collision test);
        disc_radius, disc_thickness: the assembly's disc (``obstacles.assembly_disc``), m.
    """

    residual: bool
    f_hover: float
    f_max: float
    residual_scale: float
    weights: np.ndarray
    ground_z: float
    cos_tilt: float
    tube: float
    max_steps: int
    obstacles: np.ndarray
    disc_radius: float
    disc_thickness: float

    @classmethod
    def from_config(cls, cfg: Config) -> TaskParams:
        """The task constants of a scenario."""
        e = cfg.env
        return cls(e.action_mode == "residual", float(hover_thrust(cfg)),
                   float(cfg.quadrotor.f_max), float(e.residual_scale),
                   np.array([e.alive_bonus, e.position_weight, e.attitude_weight,
                             e.effort_weight, e.termination_penalty], float),
                   float(e.ground_z), float(math.cos(e.tilt_limit)), float(e.tube_radius),
                   int(cfg.sim.max_steps), config_corners(cfg), *assembly_disc(cfg))


@kernel(inline=True)
def outcome_row(x, b, e_p, e_R, thrust, tp, flags, terms):
    """Termination flags ``flags[b]`` (5,) in ``TERMINATIONS`` order and the reward terms
    ``terms[:, b]`` (5,) in ``REWARD_TERMS`` order of environment ``b``; returns the reward
    (their sum).

    Args:
        x: (B, 18) true states; e_p, e_R: (3,) errors (m, -) of environment ``b``;
        thrust: (N, 4) its applied commands, N; tp: :class:`TaskParams`.
        flags: (B, 5) bool and terms: (5, B) outputs.

    ``"collision"``: the assembly's disc, centred on the state's position with the body z axis
    ``R e3`` (so ``cos tilt = |R_zz|``), touches a box (``obstacles.disc_clearance_row <= 0``).
    """
    finite = True
    for k in range(STATE_DIM):
        finite = finite and math.isfinite(x[b, k])
    defect = 0.0  # max |R^T R - I|: the integrator has diverged when R leaves SO(3)
    for i in range(3):
        for j in range(3):
            dot = 0.0  # (R^T R)[i, j]
            for r in range(3):
                dot += x[b, STATE_ROT + 3 * r + i] * x[b, STATE_ROT + 3 * r + j]
            defect = max(defect, abs(dot - (1.0 if i == j else 0.0)))
    finite = finite and defect <= SO3_DEFECT
    ep = math.sqrt(e_p[0] ** 2 + e_p[1] ** 2 + e_p[2] ** 2)
    eR = math.sqrt(e_R[0] ** 2 + e_R[1] ** 2 + e_R[2] ** 2)
    flags[b, 0] = not finite
    h = STATE_POS
    flags[b, 1] = x[b, h + 2] >= tp.ground_z  # z down: at or below the ground
    flags[b, 2] = x[b, STATE_RZZ] < tp.cos_tilt  # R_zz = cos(tilt): tilt > tilt_limit
    flags[b, 3] = ep > tp.tube
    # no call without boxes (the clearance is then inf): the step's common case pays nothing
    flags[b, 4] = tp.obstacles.shape[0] > 0 and disc_clearance_row(
        x[b, h], x[b, h + 1], x[b, h + 2], abs(x[b, STATE_RZZ]), tp.disc_radius,
        tp.disc_thickness, tp.obstacles) <= 0.0
    done = 1.0 if (flags[b, 0] or flags[b, 1] or flags[b, 2] or flags[b, 3]
                   or flags[b, 4]) else 0.0
    ep = ep if math.isfinite(ep) else 0.0
    eR = eR if math.isfinite(eR) else 0.0
    effort = 0.0
    for n in range(thrust.shape[0]):
        for k in range(4):
            u = (thrust[n, k] - tp.f_hover) / tp.f_max
            effort += u * u
    effort /= 4 * thrust.shape[0]
    w = tp.weights
    terms[0, b] = w[0] * (1.0 - done)
    terms[1, b] = -w[1] * ep
    terms[2, b] = -w[2] * eR
    terms[3, b] = -w[3] * effort
    terms[4, b] = -w[4] * done
    return terms[0, b] + terms[1, b] + terms[2, b] + terms[3, b] + terms[4, b]


def termination_reasons(flags: np.ndarray) -> np.ndarray:
    """(B,) object array: the first name of ``TERMINATIONS`` whose flag is set, else "".

    Args:
        flags: (B, len(TERMINATIONS)) bool, columns in ``TERMINATIONS`` order.
    """
    reason = np.full(len(flags), "", dtype=object)
    for k in reversed(range(len(TERMINATIONS))):
        reason[flags[:, k]] = TERMINATIONS[k]
    return reason


@kernel
def _outcome_rows(x, e_p, e_R, thrust, tp, flags, terms, reward):
    for b in range(x.shape[0]):
        reward[b] = outcome_row(x, b, e_p[b], e_R[b], thrust[b], tp, flags, terms)


def outcome(cfg: Config, state_vector: np.ndarray, e_p: np.ndarray, e_R: np.ndarray,
            thrust: np.ndarray) -> tuple[dict, dict, np.ndarray]:
    """Terminations, reward terms and reward of a batch (:func:`outcome_row` on each).

    Args:
        cfg: scenario (its ``env`` section, the rotor limit and the nominal hover thrust).
        state_vector: (B, 18) true states; e_p, e_R: (B, 3) errors; thrust: (B, N, 4) N.

    Returns:
        ``{name: (B,) bool}`` in ``TERMINATIONS`` order, ``{name: (B,)}`` in ``REWARD_TERMS``
        order and the reward (B,).
    """
    x = np.ascontiguousarray(state_vector, dtype=float).reshape(-1, STATE_DIM)
    B = len(x)
    thrust = np.asarray(thrust, float)
    flags = np.empty((B, len(TERMINATIONS)), bool)
    terms, reward = np.empty((len(REWARD_TERMS), B)), np.empty(B)
    _outcome_rows(x, broadcast_rows(e_p, (B,), (3,)), broadcast_rows(e_R, (B,), (3,)),
                  broadcast_rows(thrust, (B,), thrust.shape[-2:]),
                  TaskParams.from_config(cfg), flags, terms, reward)
    return (dict(zip(TERMINATIONS, flags.T, strict=True)),
            dict(zip(REWARD_TERMS, terms, strict=True)), reward)


def termination_flags(cfg: Config, state_vector: np.ndarray, e_p: np.ndarray) -> dict:
    """The termination conditions of a batch, each a bool array (B,) (:func:`outcome`).

    Args:
        cfg: scenario (its ``env`` section).
        state_vector: (B, 18) true states; e_p: (B, 3) true position errors, m.
    """
    x = np.asarray(state_vector, float).reshape(-1, STATE_DIM)
    hover = np.full((len(x), cfg.attachments.num_quadrotors, 4), hover_thrust(cfg))
    return outcome(cfg, x, e_p, np.zeros((len(x), 3)), hover)[0]
