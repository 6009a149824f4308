"""A batch of ``B`` payload assemblies of ``N`` robots: episode sampling, sensing, stepping.

This is the framework-free simulator that the PettingZoo environment (``B = 1``) and the
batched vector environment share.  It owns the true state and the true (possibly mismatched)
physical parameters, published as one record, :class:`SimData` (every array with its shape and
unit), and the constants of the scenario as another, :class:`SimParams`.  It hands out
per-robot observations (see ``observation``) and takes rotor thrusts.  Randomness comes only
from the generators passed in, one per environment, so that an environment evolves identically
whether it is simulated alone or in a batch.  Each episode's attachment layout is drawn by
``sim.layouts``, the rest of what it draws (true body, gust, initial error) by ``sim.episodes``.

The functions :func:`advance_chunk`, :func:`observe_envs` and :func:`tracking_envs` (over a
block of environments, in ``sim.record`` with the record itself) are the simulator's step,
sensing and true tracking error; its methods run them over chunks of the batch, and the task's
fused step (``envs.step``) calls the same functions.
Nobody else writes the record.

Sensor noise (per robot, independent): Gaussian on position (m), velocity (m/s), the ZYX Euler
angles (rad) and the body rates (rad/s), standard deviations in ``cfg.noise``.  Gusts: a
first-order Gauss-Markov force per environment, ``gust <- a gust + c xi`` with
``a = exp(-dt / tau)`` and ``c = sigma sqrt(1 - a^2)`` (stationary standard deviation ``sigma``).

Modelling choices of the true body, each lifted as ``docs/physics.md`` says: the centre-of-mass
offset lies in the body x-y plane; the inertia is the drawn one about the true centre of mass,
with no parallel-axis shift; the wind and the gusts act at the centre of mass, with no torque.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from cotransport_env.config import Config, ReferenceConfig
from cotransport_env.config.schema import hover_thrust
from cotransport_env.config.validation import check_num_envs
from cotransport_env.control.observation import OBS_DIM, REF_ROW
from cotransport_env.control.se3 import Gains, flat_attitude, inertia_entries
from cotransport_env.physics.state import (
    LANES,
    STATE_DIM,
    STATE_SLICES,
    BodyParams,
    RigidState,
    assembly_mixing,
)
from cotransport_env.sim.broadcast import BroadcastReference, ReferenceSample, Trajectory
from cotransport_env.sim.episodes import check_states, draw_episode
from cotransport_env.sim.record import (
    PARALLEL_MIN_ENVS,
    TRACKING_ROWS,
    SimData,
    SimParams,
    advance_chunk,
    advance_parallel,
    observe_chunk,
    observe_parallel,
    tracking_chunk,
    tracking_parallel,
)
from cotransport_env.sim.streams import NormalStream
from cotransport_env.trajectory.references import reference_from_config

__all__ = ["TABLE_CHUNK", "Episode", "TransportSim", "gust_coefficients", "make_reference"]

TABLE_CHUNK = 4096
"""The reference is tabulated at the control steps in chunks of this many rows as episodes
advance, so that setup time and memory do not grow with ``max_steps``."""


def make_reference(cfg: Config, trajectory: Trajectory | None = None) -> BroadcastReference:
    """The broadcast reference of a config, or of a given trajectory object.

    A named reference is built once per (reference config, duration, gravity) and shared: its
    yaw integration takes about half a second, and references are read-only.
    """
    if trajectory is not None:
        return BroadcastReference(trajectory, cfg.payload.gravity)
    return _named_reference(cfg.reference, cfg.sim.max_steps * cfg.sim.control_dt,
                            cfg.payload.gravity)


@functools.lru_cache(maxsize=32)
def _named_reference(ref: ReferenceConfig, duration: float, gravity: float
                     ) -> BroadcastReference:
    return BroadcastReference(reference_from_config(ref, duration), gravity)


def gust_coefficients(cfg: Config) -> tuple[float, float]:
    """``(a, c)`` of the gust update ``gust <- a gust + c xi`` (module docstring)."""
    dist = cfg.disturbances
    if dist.gust_std <= 0:
        return 1.0, 0.0
    a = math.exp(-cfg.sim.control_dt / dist.gust_time_constant)
    return a, dist.gust_std * math.sqrt(1.0 - a * a)


def attachment_directions(alpha: np.ndarray) -> np.ndarray:
    """``(cos alpha, sin alpha)`` (..., 2) of attachment angles (...) rad, each through
    ``math.cos`` and ``math.sin``, the C library's functions that compiled code calls (NumPy's
    own vectorised ones may differ in the last bit)."""
    a = np.asarray(alpha, float)
    flat = [(math.cos(v), math.sin(v)) for v in a.ravel().tolist()]
    return np.array(flat, float).reshape(a.shape + (2,))


class TransportSim:
    """``B`` independent assemblies following one broadcast reference.

    Attributes:
        data: :class:`SimData`, the state (read it; only this class's methods advance it).
        params: :class:`SimParams`, the scenario's constants.

    Args:
        cfg: a validated config.
        num_envs: ``B``, an integer >= 1 with ``B * N`` at most
            :data:`cotransport_env.config.validation.MAX_ROBOT_ROWS` (the memory bound).
        trajectory: a trajectory object to follow instead of ``cfg.reference``.

    There is one implementation, compiled by Numba; ``NUMBA_DISABLE_JIT=1`` runs it as plain
    Python, and ``backend`` says which of the two runs (``"numba"`` or ``"python"``).
    """

    def __init__(self, cfg: Config, num_envs: int = 1, trajectory: Trajectory | None = None):
        self.backend = "python" if os.environ.get("NUMBA_DISABLE_JIT") == "1" else "numba"
        self.cfg = cfg
        self.num_robots = cfg.attachments.num_quadrotors
        self.num_envs = check_num_envs(num_envs, self.num_robots)
        self.reference = make_reference(cfg, trajectory)
        self.nominal_mass = cfg.payload.mass
        self.nominal_inertia = np.diag(cfg.payload.inertia)
        self.gains = Gains(**vars(cfg.gains))
        B, N = self.num_envs, self.num_robots
        x = np.zeros((B, STATE_DIM))
        x[:, STATE_SLICES["rotation"]] = np.eye(3).ravel()
        eye = np.tile(np.eye(3), (B, 1, 1))
        self.data = SimData(x=x, motor=np.zeros((B, N, 4)), steps=np.zeros(B, np.int64),
                            time=np.zeros(B), gust=np.zeros((B, 3)), d=np.zeros((B, N)),
                            alpha=np.zeros((B, N)),
                            direction=attachment_directions(np.zeros((B, N))),
                            mass=np.full(B, cfg.payload.mass),
                            inertia=eye.copy(), inertia_inv=eye.copy(),
                            mixing=np.zeros((B, N, 4, 4)))
        q, nz = cfg.quadrotor, cfg.noise
        a, c = gust_coefficients(cfg)
        self.params = SimParams(
            gravity=float(cfg.payload.gravity), f_max=float(q.f_max),
            motor_time_constant=float(q.motor_time_constant), control_dt=float(cfg.sim.control_dt),
            substeps=int(cfg.sim.physics_substeps),
            wind=np.asarray(cfg.disturbances.wind_force, float), gust_decay=a, gust_gain=c,
            nominal_mass=float(self.nominal_mass),
            nominal_inertia6=inertia_entries(self.nominal_inertia),
            noise_std=np.array([nz.position, nz.velocity, nz.euler, nz.body_rate], float),
            num_robots=float(N), kp=float(self.gains.kp), kv=float(self.gains.kv),
            reference=np.zeros((0, REF_ROW)))
        self.noisy = bool(self.params.noise_std.any())
        self.ensure_reference(min(cfg.sim.max_steps + 2, TABLE_CHUNK))
        self._sensor_noise = NormalStream(B, (N, 12))
        self._gust_noise = NormalStream(B, (3,))
        self._no_noise = np.zeros((B, N, 0))
        self._no_xi = np.zeros((B, 3))
        self._serial = B < PARALLEL_MIN_ENVS

    # ------------------------------------------------------------------ views of the record
    @property
    def x(self) -> np.ndarray:
        """(B, 18) true states (``SimData.x``)."""
        return self.data.x

    @property
    def thrust(self) -> np.ndarray:
        """(B, N, 4) rotor thrusts, N (``SimData.motor``)."""
        return self.data.motor

    @property
    def steps(self) -> np.ndarray:
        """(B,) control steps since reset."""
        return self.data.steps

    @property
    def time(self) -> np.ndarray:
        """(B,) s since reset."""
        return self.data.time

    @property
    def state(self) -> RigidState:
        """The true states of all environments, as views into the (B, 18) buffer ``x``."""
        x, s = self.data.x, STATE_SLICES
        return RigidState(x[:, s["position"]], x[:, s["velocity"]],
                          x[:, s["rotation"]].reshape(-1, 3, 3), x[:, s["omega"]])

    @property
    def body(self) -> BodyParams:
        """The true physical parameters of every environment (views into the record)."""
        q = self.cfg.quadrotor
        return BodyParams(self.data.mass, self.data.inertia, self.data.mixing,
                          self.params.gravity, q.f_max, q.motor_time_constant)

    @property
    def episode(self) -> Episode:
        """What was drawn at reset (attachments, true body, current gust)."""
        return Episode(self.data.d, self.data.alpha, self.body, self.data.gust)

    def ensure_reference(self, rows: int) -> None:
        """Tabulate the reference at control steps ``0 .. rows-1`` at least (in chunks of
        ``TABLE_CHUNK``; the table only grows)."""
        have = len(self.params.reference)
        if rows <= have:
            return
        want = max(rows, min(2 * have, have + TABLE_CHUNK), have + 1)
        t = np.arange(have, want) * self.params.control_dt
        table = np.concatenate([self.params.reference, self.reference.sample(t).row()])
        self.params = self.params._replace(reference=np.ascontiguousarray(table))

    # ------------------------------------------------------------------ episode sampling
    def reset(self, rngs: list[np.random.Generator], env_ids: np.ndarray | None = None,
              state: np.ndarray | None = None) -> None:
        """Start new episodes in ``env_ids`` (all by default), one generator each.

        Args:
            rngs: one generator per reset environment, in the order of ``env_ids``.
            env_ids: indices into the batch; None for all.
            state: optional (len(env_ids), 18) true initial states (see RigidState.to_vector)
                instead of the sampled initial error; checked before anything changes
                (finite, rotation block a proper rotation to 1e-6).
        """
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids)
        if len(rngs) != len(ids):
            raise ValueError(f"need one generator per environment: {len(ids)}, got {len(rngs)}")
        if state is not None:
            state = check_states(state, len(ids))
        draws = [draw_episode(self.cfg, rng) for rng in rngs]
        stack = {k: np.stack([dr[k] for dr in draws]) for k in draws[0]}
        q = self.cfg.quadrotor
        mixing = assembly_mixing(stack["d"], stack["alpha"], q.rotor_layout, q.moment_arm,
                                 q.yaw_coefficient, stack["com"])
        inertia = np.einsum("bi,ij->bij", stack["J"], np.eye(3))
        data = self.data
        data.d[ids], data.alpha[ids], data.gust[ids] = stack["d"], stack["alpha"], stack["gust"]
        data.direction[ids] = attachment_directions(stack["alpha"])
        data.mass[ids], data.inertia[ids] = stack["mass"], inertia
        data.inertia_inv[ids] = np.linalg.inv(inertia)
        data.mixing[ids] = mixing
        data.time[ids], data.steps[ids] = 0.0, 0
        if state is None:
            ref = self.reference.sample(np.zeros(len(ids)))
            R0, w0, _ = flat_attitude(ref.acc, ref.jerk, ref.snap, ref.heading,
                                      self.params.gravity)
            state = np.concatenate([ref.position + stack["e0"], ref.velocity,
                                    (R0 @ _rotvec_matrix(stack["tilt"])).reshape(-1, 9), w0], -1)
        data.x[ids] = state
        self._sensor_noise.reset(ids)
        self._gust_noise.reset(ids)
        data.motor[ids] = hover_thrust(self.cfg)

    # ------------------------------------------------------------------ sensing and stepping
    def reference_now(self) -> ReferenceSample:
        """The broadcast reference at every environment's current time, leading shape (B,)."""
        self.ensure_reference(int(self.data.steps.max()) + 2)
        return ReferenceSample.from_row(self.params.reference[self.data.steps])

    def sensor_noise(self, rngs: list[np.random.Generator] | None,
                     env_ids: np.ndarray | None = None) -> np.ndarray:
        """The next sensor-noise draws (B, N, 12) of ``env_ids`` (others zero), or (B, N, 0)
        when the config has none or ``rngs`` is None."""
        if rngs is None or not self.noisy:
            return self._no_noise
        if env_ids is None:
            return self._sensor_noise.next(rngs)
        noise = np.zeros((self.num_envs, self.num_robots, 12))
        noise[env_ids] = self._sensor_noise.next(rngs, env_ids)
        return noise

    def gust_noise(self, rngs: list[np.random.Generator] | None) -> np.ndarray:
        """The next gust draws (B, 3), or zeros when the config has no gusts."""
        if rngs is None or self.params.gust_gain <= 0:
            return self._no_xi
        return self._gust_noise.next(rngs)

    def observe(self, rngs: list[np.random.Generator] | None = None,
                env_ids: np.ndarray | None = None, dtype: type = np.float64) -> np.ndarray:
        """Every robot's observation (B, N, OBS_DIM), float64, with independent sensor noise
        drawn from ``rngs`` (one per environment of the batch) when the config has any.

        With ``env_ids`` only those environments are observed (and draw noise): the result is
        (len(env_ids), N, OBS_DIM) and the other environments' noise streams are untouched.
        ``dtype=np.float32``: the task's observations, each entry rounded to float32 and 0
        where that is not finite (``nan_to_num(obs.astype(float32), nan=0, posinf=0,
        neginf=0)``, computed by the kernel of the task's step).
        """
        self.ensure_reference(int(self.data.steps.max()) + 2)
        ids = None if env_ids is None else np.asarray(env_ids)
        noise = self.sensor_noise(rngs, ids)
        out = np.empty((self.num_envs, self.num_robots, OBS_DIM), dtype)
        if out.dtype not in (np.float64, np.float32):
            raise ValueError(f"dtype must be float64 or float32, got {out.dtype}")
        if self._serial:
            observe_chunk(self.data, self.params, 0, self.num_envs, noise, out)
        else:
            observe_parallel(self.data, self.params, noise, out)
        return out if ids is None else out[ids]

    def step(self, thrusts: np.ndarray, rngs: list[np.random.Generator] | None = None) -> None:
        """Apply rotor thrust commands (B, N, 4) in N for one control period (saturated to
        ``[0, f_max]``); gusts draw from ``rngs`` (none when None)."""
        self.ensure_reference(int(self.data.steps.max()) + 2)
        cmd = np.array(np.broadcast_to(np.asarray(thrusts, float),
                                       (self.num_envs, self.num_robots, 4)))
        xi = self.gust_noise(rngs)
        if self._serial:
            advance_chunk(self.data, self.params, 0, self.num_envs, cmd, xi)
        else:
            advance_parallel(self.data, self.params, cmd, xi)

    def tracking_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """True position error (B, 3) in m and attitude error e_R (B, 3) of eq. (9), using the
        SE(3) desired attitude computed from the true state."""
        self.ensure_reference(int(self.data.steps.max()) + 2)
        e_p, e_R = np.empty((self.num_envs, 3)), np.empty((self.num_envs, 3))
        if self._serial:
            tracking_chunk(self.data, self.params, 0, self.num_envs, e_p, e_R,
                           np.empty(TRACKING_ROWS * LANES))
        else:
            tracking_parallel(self.data, self.params, e_p, e_R)
        return e_p, e_R


@dataclass(frozen=True)
class Episode:
    """What was drawn at reset, per environment (leading axis B); views into ``SimData``."""

    d: np.ndarray  # (B, N) m, true attachment distance (each robot knows its own exactly)
    alpha: np.ndarray  # (B, N) rad
    body: BodyParams  # true mass, inertia, centre of mass (in the mixing)
    gust: np.ndarray  # (B, 3) N, current gust force, inertial



def _rotvec_matrix(v: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (Rodrigues)."""
    return Rotation.from_rotvec(np.asarray(v).reshape(-1, 3)).as_matrix().reshape(v.shape + (3,))
