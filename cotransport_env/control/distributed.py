"""The paper's distributed wrench controller (Sec. III) as a per-robot policy.

Each robot, from its own observation only, computes the full SE(3) wrench (eqs. 7-10), takes its
1/N share and allocates it to its four rotors by eqs. (11)-(25).  The controller object holds the
gains and the parameters every robot shares (rotor geometry, limits, gravity); the robot's own
attachment, the nominal m, J and N arrive in the observation.  It keeps no per-robot state.

:func:`controller_block` is the whole computation for a block of robots' observation rows,
compiled: :func:`control.se3_rows.se3_row` on each row's fields (its reference part once per
group of rows that share a reference), then the allocation of its share
(:func:`control.allocation_rows.allocate_share_row`), in a pass over blocks of rows written
for the CPU's vector registers.  :func:`controller_kernel` runs it over chunks of rows (in
parallel for large batches) and the environments' fused step once per environment.
:meth:`DistributedWrenchController.compute` returns the intermediate results through the
batched functions of ``se3`` and ``allocation``, which loop the same rows.

Degenerate observations never raise and never give NaN: the thrusts are finite, in
``[0, f_max]`` (actions in [-1, 1]), and flagged as a fallback.  Wherever the robot's share
``w / N`` of the wrench is not finite, the allocation returns its hover share (see
``control.allocation``): equal rotor thrusts ``clip(f_z / (4 N), 0, f_max)``, no torque about
the quadrotor, and zero thrust if ``f_z / N`` itself is not finite (the same where a finite
share overflows inside the allocation, as with an attachment distance of 1e200 m).  So:

- zero thrust (action -1) when ``f_z / N`` is not finite: ``N = 0`` (an all-zero observation),
  a NaN or infinite error, reference, mass or attitude;
- ``clip(f_z / (4 N), 0, f_max)`` on every rotor when only the torque is not finite: heading
  ``(0, 0)`` (no desired attitude), a NaN or infinite angular velocity or inertia, or an error
  so large that ``|F|`` overflows (``|pos_error| >= ~1e154`` with the paper's gains).

Only malformed arrays raise ValueError (``OBS_DIM`` entries on the last axis, a real dtype).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from cotransport_env.config import Config, PayloadConfig, QuadrotorConfig
from cotransport_env.control.allocation import (
    AllocationResult,
    allocate,
    mixing_inverse,
    unit_directions,
)
from cotransport_env.control.allocation_rows import (
    allocate_row,
    hover_thrust,
    regular_direction,
    share_is_finite,
    unit_direction,
)
from cotransport_env.control.fallback import fallback_share
from cotransport_env.control.observation import (
    ATTACHMENT,
    NUM_QUADROTORS,
    OBS_DIM,
    entry,
    split_observation,
)
from cotransport_env.control.policy import AgentObs, act_per_agent, thrust_to_action
from cotransport_env.control.se3 import Gains, WrenchCommand, se3_from_observation
from cotransport_env.control.se3_rows import flat_reference_row, se3_feedback_at
from cotransport_env.jit import kernel, serial_and_parallel
from cotransport_env.physics.geometry import mixing_matrix

CHUNK = 256
"""Rows per task of the parallel :func:`controller_kernel` (scratch is allocated per chunk).
Why not 64: each chunk calls :func:`controller_block`, compiled on its own, and its record
arguments' reference counts and the scratch made 64-row chunks 12% slower per row (44 against
39 ns, one thread, 4096 rows); 256 gives 40.5 against 38.4 (the block inlined, as before)."""
PARALLEL_MIN_ROWS = 512
"""Batches of at least this many rows run :func:`controller_kernel` on all Numba threads."""


class ControllerParams(NamedTuple):
    """What every robot's controller shares: gains, rotor geometry and limits.

    Attributes:
        kp, kv, kR, kw: SE(3) gains on the total wrench (N/m, N s/m, N m/rad, N m s/rad).
        gravity: m/s^2.
        minv, mix: (4, 4) eq. (1) inverted and itself.
        r: rotor arm, m (the fallback weights); f_max: rotor limit, N.
    """

    kp: float
    kv: float
    kR: float
    kw: float
    gravity: float
    minv: np.ndarray
    mix: np.ndarray
    r: float
    f_max: float


ROW_LANES = 64
"""Robots per block of the controller's vector pass (:func:`controller_block`)."""
LANE_W_DES = OBS_DIM
"""Rows of :class:`ControllerScratch`'s ``lanes`` (lane last) after the observation's
``OBS_DIM``: ``w_des`` (3) and ``dw_des`` (3) of each lane's reference; the attachment
direction for a lane whose observed one is degenerate (2: ``cos, sin`` of ``atan2``) and 1.0
where it is set (0.0: not); then the pass's results: thrusts (4), wrench (4), the direction
used (2), the control-frame torques ``tau_cx, tau_cy`` of eq. (11) (2) and the lane's case
(``CASE_*``)."""
LANE_DW_DES, LANE_DIRECTION, LANE_DIRECTION_SET = OBS_DIM + 3, OBS_DIM + 6, OBS_DIM + 8
LANE_THRUST, LANE_WRENCH, LANE_USED, LANE_TORQUE, LANE_CASE = OBS_DIM + 9, OBS_DIM + 13, \
    OBS_DIM + 17, OBS_DIM + 19, OBS_DIM + 21
LANE_ROWS = OBS_DIM + 22
CASE_FINAL, CASE_HOVER, CASE_FALLBACK, CASE_DIRECTION = 0.0, 1.0, 2.0, 3.0
"""The lane's case after the vector pass: its thrusts are final; the hover share (a share
that is not finite, or thrusts that overflow); the fallback (problem (14) infeasible); the
attachment direction is degenerate (the pass runs again with it from ``atan2``)."""


class ControllerScratch(NamedTuple):
    """Work arrays of :func:`controller_block` (one set per thread), all whole arrays."""

    lanes: np.ndarray  # (LANE_ROWS ROW_LANES,) row k of lane l at k ROW_LANES + l (LANE_*)


@kernel(inline=True)
def new_scratch():
    """A fresh :class:`ControllerScratch`."""
    return ControllerScratch(np.empty(LANE_ROWS * ROW_LANES))


@kernel
def controller_block(obs, c, s, group, thrusts, feasible, wrench):
    """Eqs. (7)-(25) for every robot's observation row of the flat rows ``obs`` (M OBS_DIM,)
    (``control.observation.entry``; any real dtype, computed in float64): thrusts into
    ``thrusts`` (M, 4) N, ``feasible`` (M,) True where the robot's problem (14) was feasible
    (False: fallback or non-finite input), and its estimate of the total SE(3) wrench into
    ``wrench`` (M, 4) (pass shape (0, 4) to skip).

    Rows come in groups of ``group`` that observe one broadcast reference (the N robots of one
    environment; 1: every row its own), whose flat attitude
    (:func:`control.se3_rows.flat_reference_row`) is computed once per group, from its first row.
    Then, in blocks of ``ROW_LANES`` rows: the block's observations are copied into
    ``s.lanes`` transposed, in float64, one lane per row (the lane index innermost), and one
    pass over the lanes, written for the CPU's vector registers (``benchmarks/bench_vector.py``
    counts them), computes :func:`control.se3_rows.se3_feedback_at` and the analytic allocation
    (:func:`control.allocation_rows.allocate_row`) of the robot's share ``w / N``, pure
    functions whose cases are selects.  The pass gives what
    :func:`control.allocation_rows.allocate_share_row` returns, case by case (``CASE_*``): a
    lane whose attachment direction is degenerate gets the direction from ``atan2``
    (:func:`control.allocation_rows.unit_direction`) and the pass runs again; after the pass,
    a share that is not finite, or whose thrusts are not, gets the hover share
    (:func:`control.allocation_rows.hover_thrust`), and an infeasible problem (14) the
    fallback (:func:`control.fallback.fallback_share`, the only call, on those rows alone).

    Why the cases here and not a call of ``allocate_share_row`` on the rare rows: that call
    compiled the whole allocation a second time (3 s of CPU of the first step), and inlined,
    Numba copies a callee's IR once per block with every variable of its scope.

    Why one flat array for the pass's inputs and outputs, row ``k`` of lane ``l`` at
    ``k * ROW_LANES + l``: with constant offsets into one array LLVM proves that the rows do
    not overlap; reading the observation rows and writing another array, it needed more
    run-time overlap checks than it makes ("too many memory checks"), and the pass stayed
    scalar (its assembly named ``zmm`` registers 16 times, against 1357 now).

    ``c`` is a :class:`ControllerParams`, ``s`` a :class:`ControllerScratch`.  Why a block and
    not a row: the fields of the records are bound once here; read inside the loop over rows,
    each read is an atomic reference-count pair, and the controller ran twice as slowly.
    """
    kp, kv, kR, kw, g, minv, mix, r, f_max = c.kp, c.kv, c.kR, c.kw, c.gravity, c.minv, c.mix, \
        c.r, c.f_max
    S = s.lanes
    keep = wrench.shape[0] > 0
    A, NQ, L = ATTACHMENT, NUM_QUADROTORS, ROW_LANES
    W, DW, T, WR = LANE_W_DES, LANE_DW_DES, LANE_THRUST, LANE_WRENCH
    D, DS, U, TC, CASE = LANE_DIRECTION, LANE_DIRECTION_SET, LANE_USED, LANE_TORQUE, LANE_CASE
    w_des = dw_des = (0.0, 0.0, 0.0)
    M = obs.shape[0] // OBS_DIM
    for start in range(0, M, ROW_LANES):
        n = min(ROW_LANES, M - start)
        for k in range(NQ + 1):  # the fields the controller reads
            for l in range(n):
                S[k * L + l] = entry(obs, start + l, k)
        for l in range(n):
            i = start + l
            if l == 0 or i % group == 0:
                _, w_des, dw_des = flat_reference_row(obs, i - i % group, g)
            S[W * L + l], S[(W + 1) * L + l], S[(W + 2) * L + l] = w_des
            S[DW * L + l], S[(DW + 1) * L + l], S[(DW + 2) * L + l] = dw_des
            S[DS * L + l] = 0.0
        again = True
        while again:  # twice only where a lane's attachment direction is degenerate
            for l in range(n):  # the vector pass: no calls, no stores but to S
                w, _, _, _ = se3_feedback_at(S, l, L, (S[W * L + l], S[(W + 1) * L + l],
                                                       S[(W + 2) * L + l]),
                                             (S[DW * L + l], S[(DW + 1) * L + l],
                                              S[(DW + 2) * L + l]), kp, kv, kR, kw, g)
                ca, sa, regular = regular_direction(S[(A + 1) * L + l], S[(A + 2) * L + l])
                usable = regular | (S[DS * L + l] != 0.0)
                ca = ca if regular else S[D * L + l]
                sa = sa if regular else S[(D + 1) * L + l]
                d = S[A * L + l]
                q = 1.0 / S[NQ * L + l]  # the robot's share w / N
                w0, w1, w2, w3 = w[0] * q, w[1] * q, w[2] * q, w[3] * q
                ok, fa, _, tcx, tcy = allocate_row(w0, w1, w2, w3, d, ca, sa, minv, f_max)
                finite = share_is_finite(w0, w1, w2, w3, d, ca, sa)
                # written out, not a loop over k: a tuple indexed in a loop goes through
                # memory, and LLVM then saw dependences it could not rule out (the pass
                # stayed scalar)
                S[T * L + l], S[(T + 1) * L + l], S[(T + 2) * L + l], S[(T + 3) * L + l] = fa
                S[WR * L + l], S[(WR + 1) * L + l], S[(WR + 2) * L + l], \
                    S[(WR + 3) * L + l] = w
                S[U * L + l], S[(U + 1) * L + l], S[TC * L + l], S[(TC + 1) * L + l] = \
                    ca, sa, tcx, tcy
                final = ok & share_is_finite(fa[0], fa[1], fa[2], fa[3], 0.0, 0.0, 0.0)
                S[CASE * L + l] = (CASE_DIRECTION if not usable else CASE_FALLBACK
                                   if finite & (not ok) else CASE_HOVER if not final
                                   else CASE_FINAL)
            again = False
            for l in range(n):
                if S[CASE * L + l] == CASE_DIRECTION:
                    ca, sa = unit_direction(S[(A + 1) * L + l], S[(A + 2) * L + l])
                    S[D * L + l], S[(D + 1) * L + l], S[DS * L + l] = ca, sa, 1.0
                    again = True
        for l in range(n):
            i = start + l
            case = S[CASE * L + l]
            feasible[i] = case == CASE_FINAL
            if case == CASE_FINAL:
                for k in range(4):
                    thrusts[i, k] = S[(T + k) * L + l]
            else:
                q = 1.0 / S[NQ * L + l]
                w0 = S[WR * L + l] * q
                f0 = f1 = f2 = f3 = hover_thrust(w0, f_max)
                if case == CASE_FALLBACK:
                    g0, g1, g2, g3, _ = fallback_share(w0, S[TC * L + l], S[(TC + 1) * L + l],
                                                       S[(WR + 3) * L + l] * q, S[A * L + l],
                                                       S[U * L + l], S[(U + 1) * L + l], mix, r,
                                                       f_max)
                    if share_is_finite(g0, g1, g2, g3, 0.0, 0.0, 0.0):
                        f0, f1, f2, f3 = g0, g1, g2, g3
                thrusts[i, 0], thrusts[i, 1], thrusts[i, 2], thrusts[i, 3] = f0, f1, f2, f3
            if keep:
                for k in range(4):
                    wrench[i, k] = S[(WR + k) * L + l]


@kernel
def _controller_chunk(obs, c, lo, hi, thrusts, feasible, wrench):
    controller_block(obs[lo * OBS_DIM:hi * OBS_DIM], c, new_scratch(), 1, thrusts[lo:hi],
                     feasible[lo:hi], wrench[lo:hi])


def _controller_rows(obs, c, thrusts, feasible, wrench):
    M = obs.shape[0] // OBS_DIM
    for chunk in numba.prange((M + CHUNK - 1) // CHUNK):
        _controller_chunk(obs, c, chunk * CHUNK, min(M, (chunk + 1) * CHUNK), thrusts,
                          feasible, wrench)


controller_kernel, controller_kernel_parallel = serial_and_parallel(_controller_rows)
"""The controller for every row, serial and on all Numba threads: the flat rows obs
(M OBS_DIM,) float64 in; thrusts (M, 4) N, feasible (M,) and wrench (M, 4) out."""


def check_observations(obs: object) -> np.ndarray:
    """``obs`` as float64 (..., OBS_DIM), or a ValueError naming the shape or dtype (any
    finite or non-finite real values are accepted: see the module docstring)."""
    try:
        a = np.asarray(obs)
    except (TypeError, ValueError, RuntimeError) as err:
        raise ValueError(f"observations must be a real array (..., {OBS_DIM}), got "
                         f"{type(obs).__name__} ({err})") from err
    if a.dtype.kind not in "fiu" or a.shape[-1:] != (OBS_DIM,):
        raise ValueError(f"observations must be a real array (..., {OBS_DIM}), got dtype "
                         f"{a.dtype} and shape {a.shape}")
    return a.astype(float, copy=False)


@dataclass(frozen=True)
class ControlOutput:
    """Everything one call computes, batch shape (...) of robots."""

    thrusts: np.ndarray  # (..., 4) N
    command: WrenchCommand  # the robot's own estimate of the total SE(3) wrench
    allocation: AllocationResult


@dataclass(frozen=True)
class DistributedWrenchController:
    """Eqs. (7)-(25) for one robot at a time (or a batch of robots, each independently).

    Attributes:
        gains: SE(3) gains on the total wrench.
        moment_arm, yaw_coefficient: rotor geometry r (m) and c (m) of eq. (1).
        f_max: rotor thrust limit, N.
        rotor_layout: "x" or "+".
        gravity: m/s^2.
        method: allocation method, "analytic" or "qp".
        solver: qpsolvers solver for method "qp".
    """

    gains: Gains
    moment_arm: float
    yaw_coefficient: float
    f_max: float
    rotor_layout: str = QuadrotorConfig.rotor_layout
    gravity: float = PayloadConfig.gravity
    method: str = "analytic"
    solver: str = "osqp"

    @classmethod
    def from_config(cls, cfg: Config) -> DistributedWrenchController:
        """The controller of a scenario config (gains and common parameters only)."""
        q = cfg.quadrotor
        return cls(Gains(**vars(cfg.gains)), q.moment_arm, q.yaw_coefficient, q.f_max,
                   q.rotor_layout, cfg.payload.gravity, cfg.allocation.method,
                   cfg.allocation.solver)

    @classmethod
    def from_env(cls, env: object) -> DistributedWrenchController:
        """The controller of an environment (anything with a ``config`` attribute)."""
        return cls.from_config(env.config)

    @functools.cached_property
    def params(self) -> ControllerParams:
        """The compiled controller's parameters."""
        g, r, c = self.gains, float(self.moment_arm), float(self.yaw_coefficient)
        return ControllerParams(float(g.kp), float(g.kv), float(g.kR), float(g.kw),
                                float(self.gravity), mixing_inverse(self.rotor_layout, r, c),
                                mixing_matrix(self.rotor_layout, r, c), r, float(self.f_max))

    def compute(self, obs: np.ndarray) -> ControlOutput:
        """Thrusts and intermediate results for observations (..., OBS_DIM)."""
        o = split_observation(check_observations(obs))
        N = o["num_quadrotors"]
        cmd = se3_from_observation(o, self.gains, self.gravity)
        d, cos_a, sin_a = np.moveaxis(o["attachment"], -1, 0)
        with np.errstate(divide="ignore"):  # N = 0: a non-finite share (the hover share)
            q = 1.0 / N  # the share as w * (1 / N), as controller_block computes it
        alloc = allocate(cmd.wrench * q[..., None], d, np.arctan2(sin_a, cos_a),
                         self.moment_arm, self.yaw_coefficient, self.f_max, method=self.method,
                         layout=self.rotor_layout, solver=self.solver,
                         direction=unit_directions(cos_a, sin_a))
        return ControlOutput(alloc.thrusts, cmd, alloc)

    def thrusts_and_fallback(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotor thrusts (..., 4) in N and the allocation-fallback flags (...).

        The hot path: :func:`controller_kernel` for the analytic method, else :meth:`compute`.
        """
        obs = check_observations(obs)
        if self.method != "analytic":
            out = self.compute(obs)
            return out.thrusts, out.allocation.fallback
        rows = np.ascontiguousarray(obs, dtype=float).reshape(-1, OBS_DIM)
        M = len(rows)
        thrusts, feasible, wrench = np.empty((M, 4)), np.empty(M, bool), np.empty((M, 4))
        run = controller_kernel_parallel if M >= PARALLEL_MIN_ROWS else controller_kernel
        run(rows.reshape(-1), self.params, thrusts, feasible, wrench)
        return thrusts.reshape(obs.shape[:-1] + (4,)), ~feasible.reshape(obs.shape[:-1])

    def thrusts(self, obs: np.ndarray) -> np.ndarray:
        """Rotor thrusts (..., 4) in N."""
        return self.thrusts_and_fallback(obs)[0]

    def act(self, obs: np.ndarray | AgentObs) -> np.ndarray | dict[str, np.ndarray]:
        """Thrust-mode actions (..., 4) in [-1, 1] for observations (..., OBS_DIM), or
        ``{agent: action}`` for ``{agent: observation}`` (one batched call)."""
        return act_per_agent(lambda rows: thrust_to_action(self.thrusts(rows), self.f_max), obs)
