"""The per-robot observation: what one robot knows, and nothing about its peers.

One flat vector per robot, documented here and nowhere else:

| index | name           | frame    | unit   | meaning                                  |
|-------|----------------|----------|--------|------------------------------------------|
| 0:3   | pos_error      | inertial | m      | measured position minus reference, e_p   |
| 3:6   | vel_error      | inertial | m/s    | measured velocity minus reference, e_v   |
| 6:15  | rotation       | b -> i   | -      | measured attitude R, row-major           |
| 15:18 | omega          | body     | rad/s  | measured body angular velocity           |
| 18:21 | ref_acc        | inertial | m/s^2  | broadcast reference acceleration         |
| 21:24 | ref_jerk       | inertial | m/s^3  | broadcast reference jerk                 |
| 24:27 | ref_snap       | inertial | m/s^4  | broadcast reference snap                 |
| 27:29 | heading        | inertial | -      | (cos psi, sin psi) of the yaw reference  |
| 29:32 | attachment     | body     | m, -   | own (d_i, cos alpha_i, sin alpha_i)      |
| 32    | mass           | -        | kg     | nominal assembly mass m                  |
| 33:39 | inertia        | body     | kg m^2 | nominal J: xx, yy, zz, xy, xz, yz        |
| 39    | num_quadrotors | -        | -      | N                                        |
| 40:44 | last_thrust    | -        | N      | own four rotor thrusts of the last step  |

Frames: inertial z down; body z down; ``R`` maps body to inertial (b -> i).
Measurements are each robot's own (with independent noise when configured); the reference and
the nominal m, J, N are common knowledge; the attachment and last thrusts are the robot's own.
The attachment is the robot's true point as drawn for the episode (the ring or explicit point,
or a layout drawn per episode, then the perturbation: ``sim.layouts.draw_attachments``): each
robot knows where it is attached, never where the others are.
"""

from __future__ import annotations

import numpy as np

from cotransport_env.jit import kernel

OBS_FIELDS: tuple[tuple[str, int], ...] = (
    ("pos_error", 3), ("vel_error", 3), ("rotation", 9), ("omega", 3),
    ("ref_acc", 3), ("ref_jerk", 3), ("ref_snap", 3), ("heading", 2),
    ("attachment", 3), ("mass", 1), ("inertia", 6), ("num_quadrotors", 1), ("last_thrust", 4),
)


def _slices(fields: tuple[tuple[str, int], ...]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in fields:
        out[name] = slice(start, start + size)
        start += size
    return out


OBS_SLICES: dict[str, slice] = _slices(OBS_FIELDS)
OBS_DIM: int = sum(size for _, size in OBS_FIELDS)

REF_ROW_FIELDS: tuple[tuple[str, int], ...] = (
    ("position", 3), ("velocity", 3), ("acc", 3), ("jerk", 3), ("snap", 3), ("heading", 2),
)
"""The packed broadcast reference row (``sim.broadcast.ReferenceSample.row``, the attribute
names of ``ReferenceSample``), inertial, z down: m, m/s, m/s^2, m/s^3, m/s^4 and
``(cos psi, sin psi)``.  Written here, below ``sim``, because the observation reads it."""
REF_ROW_SLICES: dict[str, slice] = _slices(REF_ROW_FIELDS)
REF_ROW: int = sum(size for _, size in REF_ROW_FIELDS)
"""Length of a reference row."""
# First index of each part of the row, for the compiled row functions (and NumPy code): code
# reads the reference row through these names, never through bare indices.
(REF_ROW_POS, REF_ROW_VEL, REF_ROW_ACC, REF_ROW_JERK, REF_ROW_SNAP, REF_ROW_HEADING) = (
    REF_ROW_SLICES[name].start for name, _ in REF_ROW_FIELDS)

INERTIA6 = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
"""Matrix entries of the six ``inertia`` entries ``(xx, yy, zz, xy, xz, yz)``."""

# First index of each field, for the compiled row functions (Numba freezes module integers).
(POS_ERROR, VEL_ERROR, ROTATION, OMEGA, REF_ACC, REF_JERK, REF_SNAP, HEADING, ATTACHMENT, MASS,
 INERTIA, NUM_QUADROTORS, LAST_THRUST) = (OBS_SLICES[name].start for name, _ in OBS_FIELDS)


def split_observation(obs: np.ndarray) -> dict[str, np.ndarray]:
    """Named views of observations (..., OBS_DIM).

    ``rotation`` and ``inertia`` come back as (..., 3, 3) matrices, ``mass`` and
    ``num_quadrotors`` as (...), every other part as (..., k) in the units of the table above.
    """
    obs = np.asarray(obs)
    if obs.shape[-1] != OBS_DIM:
        raise ValueError(f"observation must have {OBS_DIM} entries, got shape {obs.shape}")
    parts = {name: obs[..., s] for name, s in OBS_SLICES.items()}
    parts["rotation"] = parts["rotation"].reshape(obs.shape[:-1] + (3, 3))
    v = parts["inertia"]
    J = np.empty(obs.shape[:-1] + (3, 3), obs.dtype)
    for k, (i, j) in enumerate(INERTIA6):
        J[..., i, j] = J[..., j, i] = v[..., k]
    parts["inertia"] = J
    parts["mass"] = parts["mass"][..., 0]
    parts["num_quadrotors"] = parts["num_quadrotors"][..., 0]
    return parts


@kernel(inline=True)
def entry(obs, i, k):
    """Entry ``k`` of observation row ``i`` of the flat rows ``obs`` (M OBS_DIM,) (a 2-D
    array of rows, reshaped), as float64 whatever their dtype.

    Why flat rows and an unsigned index: a constant row stride (``OBS_DIM``) and no
    negative-index wrap let LLVM compute the entries' addresses without bounds or wrap
    checks.  The controller's vector pass does not read rows in place, though: it copies a
    block of them, transposed, into its own scratch first (``control.distributed.
    controller_block`` says why).
    """
    return strided_entry(obs, i * OBS_DIM, 1, k)


@kernel(inline=True)
def strided_entry(x, base, step, k):
    """Entry ``k`` of an observation laid out at ``x[base + j * step]`` (entry ``j``), as
    float64: a row of flat rows (``base = i * OBS_DIM``, ``step = 1``: :func:`entry`), or
    lane ``l`` of a block of observations transposed, lane last (``base = l``, ``step`` the
    block's lanes: ``control.distributed.controller_block``)."""
    return np.float64(x[np.uint64(base + k * step)])


@kernel(inline=True)
def observation_row(h, v, R, w, ref, d, ca, sa, mass, inertia6, num_robots, last_thrust, out):
    """One robot's observation into ``out`` (OBS_DIM,), the layout of the module table.

    Args:
        h, v: (3,) the robot's measured position (m) and velocity (m/s), inertial.
        R: (9,) its measured attitude, row-major; w: (3,) its measured body rates, rad/s.
        ref: (REF_ROW,) the broadcast reference row (``REF_ROW_FIELDS``).
        d, ca, sa: its own attachment, m, and ``(cos, sin)`` of its angle (the simulator's
            ``math.cos`` and ``math.sin`` of it); mass: nominal kg; inertia6: (6,) nominal J
            entries (``INERTIA6``); num_robots: N; last_thrust: (4,) its own, N.
    """
    for k in range(3):
        out[POS_ERROR + k] = h[k] - ref[REF_ROW_POS + k]
        out[VEL_ERROR + k] = v[k] - ref[REF_ROW_VEL + k]
        out[OMEGA + k] = w[k]
        out[REF_ACC + k] = ref[REF_ROW_ACC + k]
        out[REF_JERK + k] = ref[REF_ROW_JERK + k]
        out[REF_SNAP + k] = ref[REF_ROW_SNAP + k]
    for k in range(9):
        out[ROTATION + k] = R[k]
    out[HEADING], out[HEADING + 1] = ref[REF_ROW_HEADING], ref[REF_ROW_HEADING + 1]
    out[ATTACHMENT] = d
    out[ATTACHMENT + 1], out[ATTACHMENT + 2] = ca, sa
    out[MASS] = mass
    for k in range(6):
        out[INERTIA + k] = inertia6[k]
    out[NUM_QUADROTORS] = num_robots
    for k in range(4):
        out[LAST_THRUST + k] = last_thrust[k]

