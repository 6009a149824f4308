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
"""

from __future__ import annotations

import numpy as np

from cotransport_env.sim.reference import ReferenceSample

OBS_FIELDS: tuple[tuple[str, int], ...] = (
    ("pos_error", 3), ("vel_error", 3), ("rotation", 9), ("omega", 3),
    ("ref_acc", 3), ("ref_jerk", 3), ("ref_snap", 3), ("heading", 2),
    ("attachment", 3), ("mass", 1), ("inertia", 6), ("num_quadrotors", 1), ("last_thrust", 4),
)


def _slices() -> dict[str, slice]:
    out, start = {}, 0
    for name, size in OBS_FIELDS:
        out[name] = slice(start, start + size)
        start += size
    return out


OBS_SLICES: dict[str, slice] = _slices()
OBS_DIM: int = sum(size for _, size in OBS_FIELDS)

_INERTIA_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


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
    for k, (i, j) in enumerate(_INERTIA_INDEX):
        J[..., i, j] = J[..., j, i] = v[..., k]
    parts["inertia"] = J
    parts["mass"] = parts["mass"][..., 0]
    parts["num_quadrotors"] = parts["num_quadrotors"][..., 0]
    return parts


def build_observations(
    position: np.ndarray, velocity: np.ndarray, rotation: np.ndarray, omega: np.ndarray,
    ref: ReferenceSample, d: np.ndarray, alpha: np.ndarray, mass: float, inertia: np.ndarray,
    last_thrust: np.ndarray,
) -> np.ndarray:
    """Assemble every robot's observation, shape (B, N, OBS_DIM), float64.

    Args:
        position, velocity: (B, N, 3) each robot's measurement, inertial, m and m/s.
        rotation: (B, N, 3, 3) each robot's measured attitude; omega: (B, N, 3) rad/s.
        ref: the broadcast reference at each environment's time, leading shape (B,).
        d, alpha: (B, N) each robot's own attachment, m and rad.
        mass: nominal m, kg; inertia: nominal J (3, 3), kg m^2.
        last_thrust: (B, N, 4) each robot's last rotor thrusts, N.
    """
    B, N = d.shape
    out = np.empty((B, N, OBS_DIM))
    S = OBS_SLICES
    out[..., S["pos_error"]] = position - ref.position[:, None]
    out[..., S["vel_error"]] = velocity - ref.velocity[:, None]
    out[..., S["rotation"]] = rotation.reshape(B, N, 9)
    out[..., S["omega"]] = omega
    out[..., S["ref_acc"]] = ref.acc[:, None]
    out[..., S["ref_jerk"]] = ref.jerk[:, None]
    out[..., S["ref_snap"]] = ref.snap[:, None]
    out[..., S["heading"]] = ref.heading[:, None]
    out[..., S["attachment"]] = np.stack([d, np.cos(alpha), np.sin(alpha)], -1)
    out[..., S["mass"]] = mass
    out[..., S["inertia"]] = [inertia[i, j] for i, j in _INERTIA_INDEX]
    out[..., S["num_quadrotors"]] = N
    out[..., S["last_thrust"]] = last_thrust
    return out
