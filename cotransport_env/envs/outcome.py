"""Reward terms and termination rules of the transport task, per environment:
:func:`outcome_block` codes the formula and the table below over a block of environments
(``envs.step`` steps it).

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
from cotransport_env.physics.state import (
    LANES,
    STATE_DIM,
    STATE_POS,
    STATE_ROT,
    STATE_RZZ,
    lane_index,
)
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


# Rows of the lane scratch of :func:`outcome_block` (row ``k`` of lane ``l`` at ``k LANES + l``):
# the state, the errors, the effort, the collision flag, then the results.
_X, _EP, _ER = 0, STATE_DIM, STATE_DIM + 3
_EFFORT, _COLLISION = STATE_DIM + 6, STATE_DIM + 7
_FLAGS = STATE_DIM + 8  # TERMINATIONS, 1.0 where set
_TERMS = _FLAGS + len(TERMINATIONS)  # REWARD_TERMS
_REWARD = _TERMS + len(REWARD_TERMS)
OUTCOME_ROWS = _REWARD + 1
"""Rows of the scratch of :func:`outcome_block`: pass ``np.empty(OUTCOME_ROWS * LANES)``."""


@kernel(inline=True)
def outcome_block(x, lo, hi, e_p, e_R, thrust, tp, flags, terms, reward, S):
    """Termination flags ``flags[b]`` (5,) in ``TERMINATIONS`` order, the reward terms
    ``terms[:, b]`` (5,) in ``REWARD_TERMS`` order and the reward ``reward[b]`` (their sum) of
    environments ``lo .. hi-1``.

    Args:
        x: (B, 18) true states; e_p, e_R: (B, 3) errors (m, -);
        thrust: (B, N, 4) applied commands, N; tp: :class:`TaskParams`.
        flags: (B, 5) bool, terms: (5, B) and reward: (B,) outputs.
        S: (OUTCOME_ROWS LANES,) float64 scratch.

    ``"collision"``: the assembly's disc, centred on the state's position with the body z axis
    ``R e3`` (so ``cos tilt = |R_zz|``), touches a box (``obstacles.disc_clearance_row <= 0``).

    Why lanes: in blocks of ``LANES`` environments, the inputs are copied into ``S`` with the
    environment (lane) innermost, and one pass over the lanes that reads and writes ``S`` alone
    at constant offsets runs in the vector registers (the reasons of
    ``control.distributed.controller_block``).  Row by row, the effort's sum over 4N thrusts
    was one chain of dependent additions per environment; over lanes, each lane keeps its own
    chain, in the same order, so the sums are bitwise those of a row.
    """
    L, N = LANES, thrust.shape[1]
    f_hover, f_max, ground_z, cos_tilt, tube = tp.f_hover, tp.f_max, tp.ground_z, tp.cos_tilt, \
        tp.tube
    w = tp.weights
    w0, w1, w2, w3, w4 = w[0], w[1], w[2], w[3], w[4]
    boxes, radius, thickness, corners = tp.obstacles.shape[0] > 0, tp.disc_radius, \
        tp.disc_thickness, tp.obstacles
    h, rzz = STATE_POS, STATE_RZZ
    for start in range(lo, hi, L):
        n = min(L, hi - start)
        for l in range(n):
            b = start + l
            for k in range(STATE_DIM):
                S[lane_index(_X + k, l)] = x[b, k]
            for k in range(3):
                S[lane_index(_EP + k, l)] = e_p[b, k]
                S[lane_index(_ER + k, l)] = e_R[b, k]
            S[lane_index(_EFFORT, l)] = 0.0
            # no call without boxes (the clearance is then inf): the common case pays nothing
            S[lane_index(_COLLISION, l)] = 1.0 if boxes and disc_clearance_row(
                x[b, h], x[b, h + 1], x[b, h + 2], abs(x[b, rzz]), radius, thickness,
                corners) <= 0.0 else 0.0
        for r in range(N):
            for k in range(4):
                for l in range(n):
                    u = (thrust[start + l, r, k] - f_hover) / f_max
                    S[lane_index(_EFFORT, l)] += u * u
        for l in range(n):  # the vector pass: no calls, no stores but to S
            finite = True
            for k in range(STATE_DIM):
                finite = finite & math.isfinite(S[lane_index(_X + k, l)])
            defect = 0.0  # max |R^T R - I|: the integrator has diverged when R leaves SO(3)
            for i in range(3):
                for j in range(3):
                    dot = 0.0  # (R^T R)[i, j]
                    for q in range(3):
                        dot += S[lane_index(_X + STATE_ROT + 3 * q + i, l)] * \
                            S[lane_index(_X + STATE_ROT + 3 * q + j, l)]
                    defect = max(defect, abs(dot - (1.0 if i == j else 0.0)))
            finite = finite & (defect <= SO3_DEFECT)
            e0, e1, e2 = S[lane_index(_EP, l)], S[lane_index(_EP + 1, l)], S[lane_index(_EP + 2, l)]
            ep = math.sqrt(e0 ** 2 + e1 ** 2 + e2 ** 2)
            e0, e1, e2 = S[lane_index(_ER, l)], S[lane_index(_ER + 1, l)], S[lane_index(_ER + 2, l)]
            eR = math.sqrt(e0 ** 2 + e1 ** 2 + e2 ** 2)
            nonfinite = not finite
            ground = S[lane_index(_X + h + 2, l)] >= ground_z  # z down: at or below the ground
            tilt = S[lane_index(_X + rzz, l)] < cos_tilt  # R_zz = cos(tilt): tilt > tilt_limit
            off_tube = ep > tube
            collision = S[lane_index(_COLLISION, l)] != 0.0
            S[lane_index(_FLAGS, l)] = 1.0 if nonfinite else 0.0
            S[lane_index(_FLAGS + 1, l)] = 1.0 if ground else 0.0
            S[lane_index(_FLAGS + 2, l)] = 1.0 if tilt else 0.0
            S[lane_index(_FLAGS + 3, l)] = 1.0 if off_tube else 0.0
            done = 1.0 if (nonfinite or ground or tilt or off_tube or collision) else 0.0
            ep = ep if math.isfinite(ep) else 0.0
            eR = eR if math.isfinite(eR) else 0.0
            effort = S[lane_index(_EFFORT, l)] / (4 * N)
            t0, t1, t2, t3, t4 = w0 * (1.0 - done), -w1 * ep, -w2 * eR, -w3 * effort, -w4 * done
            S[lane_index(_TERMS, l)], S[lane_index(_TERMS + 1, l)] = t0, t1
            S[lane_index(_TERMS + 2, l)], S[lane_index(_TERMS + 3, l)] = t2, t3
            S[lane_index(_TERMS + 4, l)] = t4
            S[lane_index(_REWARD, l)] = t0 + t1 + t2 + t3 + t4
        for l in range(n):
            b = start + l
            for k in range(4):
                flags[b, k] = S[lane_index(_FLAGS + k, l)] != 0.0
            flags[b, 4] = S[lane_index(_COLLISION, l)] != 0.0
            for k in range(len(REWARD_TERMS)):
                terms[k, b] = S[lane_index(_TERMS + k, l)]
            reward[b] = S[lane_index(_REWARD, l)]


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
    outcome_block(x, 0, x.shape[0], e_p, e_R, thrust, tp, flags, terms, reward,
                  np.empty(OUTCOME_ROWS * LANES))


def outcome(cfg: Config, state_vector: np.ndarray, e_p: np.ndarray, e_R: np.ndarray,
            thrust: np.ndarray) -> tuple[dict, dict, np.ndarray]:
    """Terminations, reward terms and reward of a batch (:func:`outcome_block`).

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
