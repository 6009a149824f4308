"""A recorded episode replayed open loop in MuJoCo: the second simulator of ``test_mujoco.py``.

The MuJoCo model is built from the assembly's physical description, not from our equations: a
free body of the true mass and principal moments with its origin at the true centre of mass;
one site per rotor at its place (attachment point plus rotor position, minus the centre-of-mass
offset), each with a site actuator that pushes along the site's z axis and twists about it by
the rotor's drag torque (so the forces turn with the body inside every RK4 stage); the motor lag
as each actuator's first-order filter state (MuJoCo integrates it in the RK4 stages); the wind
and gust as a world-frame force at the centre of mass (``xfrc_applied``, which MuJoCo holds
fixed in the world over a step: right for the wind, wrong for a thrust); RK4 at our substep.

Frames.  Ours are z down (inertial and body), MuJoCo's z up.  :data:`Z_UP` (a rotation by pi
about x) maps one to the other, for world vectors (``Z_UP v``), body vectors (the same, since
the body frames are related the same way) and rotations (``Z_UP R Z_UP``); it is its own
inverse.  This is the one place the conversion is written.
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from cotransport_env.physics.geometry import object_mixing, rotor_geometry
from tests.replay import Recording

Z_UP = np.diag([1.0, -1.0, -1.0])
"""z-down (ours) to z-up (MuJoCo) coordinates, of world and body vectors alike."""


def to_z_up(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Our state (18,) -> MuJoCo's free-joint ``qpos`` (7,) and ``qvel`` (6,): position,
    quaternion (w, x, y, z), world linear velocity, body angular velocity."""
    R = Z_UP @ x[6:15].reshape(3, 3) @ Z_UP
    quat = Rotation.from_matrix(R).as_quat(scalar_first=True)
    return (np.concatenate([Z_UP @ x[0:3], quat]),
            np.concatenate([Z_UP @ x[3:6], Z_UP @ x[15:18]]))


def from_z_up(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's free-joint ``qpos`` (7,) -> our position (3,) m and rotation (3, 3)."""
    R = Rotation.from_quat(qpos[3:7], scalar_first=True).as_matrix()
    return Z_UP @ qpos[0:3], Z_UP @ R @ Z_UP


def com_offset(rec: Recording) -> np.ndarray:
    """The episode's centre-of-mass offset (2,) m, body frame, read off its mixing: the offset
    adds ``F (c_y, -c_x)`` to eq. (2)'s x/y torques, and eq. (2)'s thrust row is all ones."""
    q = rec.cfg.quadrotor
    about_origin = object_mixing(rec.d, rec.alpha, q.rotor_layout, q.moment_arm, q.yaw_coefficient)
    extra = rec.body.mixing[0] - about_origin
    return np.array([-extra[:, 2, :].mean(), extra[:, 1, :].mean()])


def _num(x: float) -> str:
    """A float as MJCF text, every digit kept."""
    return repr(float(x))


def assembly_xml(rec: Recording) -> str:
    """MJCF of the recorded assembly (z up), one site actuator per rotor, robot-major."""
    cfg, body = rec.cfg, rec.body
    q = cfg.quadrotor
    rotors, spins = rotor_geometry(q.rotor_layout, q.moment_arm)
    c = com_offset(rec)
    J = np.diag(body.inertia[0])
    tau = body.motor_time_constant
    h = cfg.sim.control_dt / cfg.sim.physics_substeps
    inertia = " ".join(_num(v) for v in J)
    sites, actuators = [], []
    for n in range(len(rec.d)):
        anchor = rec.d[n] * np.array([np.cos(rec.alpha[n]), np.sin(rec.alpha[n])])
        for k in range(4):
            p = Z_UP @ np.append(anchor + rotors[k] - c, 0.0)
            name = f"rotor_{n}_{k}"
            sites.append(f'<site name="{name}" pos="{_num(p[0])} {_num(p[1])} {_num(p[2])}"/>')
            # drag torque c s f about our body z (down) is -c s f about MuJoCo's (up)
            yaw = -q.yaw_coefficient * spins[k]
            dyn = f'dyntype="filter" dynprm="{_num(tau)}"' if tau > 0 else 'dyntype="none"'
            actuators.append(f'<general site="{name}" gear="0 0 1 0 0 {_num(yaw)}" {dyn} '
                             'gaintype="fixed" gainprm="1" biastype="none"/>')
    return f"""<mujoco>
  <compiler inertiafromgeom="false"/>
  <option timestep="{_num(h)}" integrator="RK4" gravity="0 0 {_num(-body.gravity)}">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="assembly">
      <freejoint/>
      <inertial pos="0 0 0" mass="{_num(body.mass[0])}" diaginertia="{inertia}"/>
      {chr(10).join(sites)}
    </body>
  </worldbody>
  <actuator>
    {chr(10).join(actuators)}
  </actuator>
</mujoco>"""


def replay_mujoco(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """Positions (T + 1, 3) m and rotations (T + 1, 3, 3), in our frames, of the recorded
    commands and forces flown open loop in MuJoCo."""
    model = mujoco.MjModel.from_xml_string(assembly_xml(rec))
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = to_z_up(rec.x0)
    if model.na:
        data.act[:] = rec.thrust0.ravel()
    body = model.body("assembly").id
    positions, rotations = [rec.x0[0:3]], [rec.x0[6:15].reshape(3, 3)]
    for cmd, force in zip(rec.commands, rec.forces, strict=True):
        data.ctrl[:] = cmd.ravel()
        data.xfrc_applied[body, :3] = Z_UP @ force
        for _ in range(rec.cfg.sim.physics_substeps):
            mujoco.mj_step(model, data)
        p, R = from_z_up(data.qpos)
        positions.append(p)
        rotations.append(R)
    return np.array(positions), np.array(rotations)
