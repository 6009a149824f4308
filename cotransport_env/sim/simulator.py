"""A batch of ``B`` payload assemblies of ``N`` robots: episode sampling, sensing, stepping.

This is the framework-free simulator that the PettingZoo environment (``B = 1``) and the
batched vector environment share.  It owns the true state and the true (possibly mismatched)
physical parameters; it hands out per-robot observations (see ``observation``) and takes rotor
thrusts.  Randomness comes only from the generators passed in, one per environment, so that an
environment evolves identically whether it is simulated alone or in a batch.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from cotransport_env import kernels
from cotransport_env.config import Config, ReferenceConfig
from cotransport_env.control.se3 import Gains, attitude_error, desired_force, flat_attitude
from cotransport_env.physics.dynamics import BodyParams, RigidState, assembly_mixing, step
from cotransport_env.physics.geometry import perturb_layout, ring_layout
from cotransport_env.physics.so3 import euler_zyx, from_euler_zyx
from cotransport_env.sim.observation import OBS_DIM, build_observations
from cotransport_env.sim.reference import BroadcastReference, ReferenceSample, Trajectory
from cotransport_env.sim.streams import NormalStream

if kernels.AVAILABLE:
    from cotransport_env.kernels.dynamics import step_kernel
    from cotransport_env.kernels.observe import observe_kernel, tracking_kernel

_INERTIA6 = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def nominal_attachments(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The configured (unperturbed) attachment layout, ``d`` and ``alpha`` of shape (N,)."""
    a = cfg.attachments
    if a.layout == "ring":
        return ring_layout(a.num_quadrotors, a.radius, a.phase)
    pts = np.asarray(a.points, float).reshape(-1, 2)
    return pts[:, 0].copy(), pts[:, 1].copy()


def hover_thrust(cfg: Config) -> float:
    """Nominal per-rotor hover thrust ``m g / (4 N)``, N (what every robot can compute)."""
    return cfg.payload.mass * cfg.payload.gravity / (4 * cfg.attachments.num_quadrotors)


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
    from cotransport_env.trajectory import reference_from_config

    return BroadcastReference(reference_from_config(ref, duration), gravity)


@dataclass
class Episode:
    """What is drawn at reset, per environment (leading axis B)."""

    d: np.ndarray  # (B, N) m, true attachment distance (each robot knows its own exactly)
    alpha: np.ndarray  # (B, N) rad
    body: BodyParams  # true mass, inertia, centre of mass (in the mixing)
    gust: np.ndarray  # (B, 3) N, current gust force, inertial


class TransportSim:
    """``B`` independent assemblies following one broadcast reference.

    Args:
        cfg: a validated config.
        num_envs: ``B``.
        trajectory: a trajectory object to follow instead of ``cfg.reference``.
        backend: "numba" (compiled physics, ``kernels.dynamics``), "numpy" (the reference
            implementation, ``dynamics.step``) or "auto" (numba when installed).
    """

    def __init__(self, cfg: Config, num_envs: int = 1, trajectory: Trajectory | None = None,
                 backend: str = "auto"):
        if backend not in ("auto", "numba", "numpy"):
            raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        if backend == "numba" and not kernels.AVAILABLE:
            raise ImportError("backend 'numba' requested but numba is not installed")
        self.backend = "numba" if backend == "auto" and kernels.AVAILABLE else backend
        self.cfg = cfg
        self.num_envs = int(num_envs)
        self.num_robots = cfg.attachments.num_quadrotors
        self.reference = make_reference(cfg, trajectory)
        # Every environment's time is a whole number of control periods, so the reference is
        # tabulated once at those times and looked up (exactly the values sample() gives).
        self._table = self.reference.sample(np.arange(cfg.sim.max_steps + 2) * cfg.sim.control_dt)
        self.nominal_mass = cfg.payload.mass
        self.nominal_inertia = np.diag(cfg.payload.inertia)
        self.gains = Gains(**vars(cfg.gains))
        B, N = self.num_envs, self.num_robots
        self.time = np.zeros(B)
        self.steps = np.zeros(B, dtype=np.int64)
        self.x = np.zeros((B, 18))  # true states, RigidState.to_vector layout
        self.x[:, 6:15] = np.eye(3).ravel()
        self.thrust = np.zeros((B, N, 4))
        self.episode: Episode | None = None
        self._inertia_inv = np.tile(np.eye(3), (B, 1, 1))
        self._inertia6 = np.array([self.nominal_inertia[i, j] for i, j in _INERTIA6])
        nz = cfg.noise
        self._noise_std = np.array([nz.position, nz.velocity, nz.euler, nz.body_rate])
        self._no_noise = np.zeros((0, 0, 12))
        self._sensor_noise = NormalStream(B, (N, 12))
        self._gust_noise = NormalStream(B, (3,))

    @property
    def state(self) -> RigidState:
        """The true states of all environments, as views into the (B, 18) buffer ``x``."""
        x = self.x
        return RigidState(x[:, 0:3], x[:, 3:6], x[:, 6:15].reshape(-1, 3, 3), x[:, 15:18])

    # ------------------------------------------------------------------ episode sampling
    def _draw(self, rng: np.random.Generator) -> dict:
        """One environment's random episode parameters, in a fixed order of draws."""
        cfg, N = self.cfg, self.num_robots
        d, alpha = nominal_attachments(cfg)
        if cfg.attachments.perturbation_radius > 0:
            d, alpha = perturb_layout(d, alpha, cfg.attachments.perturbation_radius, rng)
        dist = cfg.disturbances
        mass = self.nominal_mass * (1 + dist.mass_error * rng.uniform(-1, 1))
        J = np.asarray(cfg.payload.inertia) * (1 + dist.inertia_error * rng.uniform(-1, 1, 3))
        rho, phi = dist.com_offset * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
        com = rho * np.array([np.cos(phi), np.sin(phi)])
        gust = dist.gust_std * rng.standard_normal(3)
        e0 = rng.standard_normal(3)
        e0 *= cfg.initial.position_error / max(np.linalg.norm(e0), 1e-12)
        axis = rng.uniform(-np.pi, np.pi)
        tilt = cfg.initial.attitude_error * np.array([np.cos(axis), np.sin(axis), 0.0])
        return dict(d=d, alpha=alpha, mass=mass, J=J, com=com, gust=gust, e0=e0, tilt=tilt,
                    N=N)

    def reset(self, rngs: list[np.random.Generator], env_ids: np.ndarray | None = None,
              state: np.ndarray | None = None) -> None:
        """Start new episodes in ``env_ids`` (all by default), one generator each.

        Args:
            rngs: one generator per reset environment, in the order of ``env_ids``.
            env_ids: indices into the batch; None for all.
            state: optional (len(env_ids), 18) true initial states (see RigidState.to_vector)
                instead of the sampled initial error.
        """
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids)
        draws = [self._draw(rng) for rng in rngs]
        if len(draws) != len(ids):
            raise ValueError(f"need one generator per environment: {len(ids)}, got {len(rngs)}")
        stack = {k: np.stack([dr[k] for dr in draws]) for k in draws[0]}
        q = self.cfg.quadrotor
        mixing = assembly_mixing(stack["d"], stack["alpha"], q.rotor_layout, q.moment_arm,
                                 q.yaw_coefficient, stack["com"])
        inertia = np.einsum("bi,ij->bij", stack["J"], np.eye(3))
        if self.episode is None:
            B = self.num_envs
            self.episode = Episode(
                d=np.zeros((B, self.num_robots)), alpha=np.zeros((B, self.num_robots)),
                body=BodyParams(np.zeros(B), np.tile(np.eye(3), (B, 1, 1)),
                                np.zeros((B, self.num_robots, 4, 4)), self.cfg.payload.gravity,
                                q.f_max, q.motor_time_constant),
                gust=np.zeros((B, 3)))
        ep = self.episode
        ep.d[ids], ep.alpha[ids], ep.gust[ids] = stack["d"], stack["alpha"], stack["gust"]
        ep.body.mass[ids], ep.body.inertia[ids] = stack["mass"], inertia
        ep.body.mixing[ids] = mixing
        self.time[ids], self.steps[ids] = 0.0, 0
        ref = self.reference.sample(np.zeros(len(ids)))
        g = self.cfg.payload.gravity
        R0, w0, _ = flat_attitude(ref.acc, ref.jerk, ref.snap, ref.heading, g)
        x = np.concatenate([ref.position + stack["e0"], ref.velocity,
                            (R0 @ _rotvec_matrix(stack["tilt"])).reshape(-1, 9), w0], -1)
        if state is not None:
            x = np.asarray(state, float).reshape(len(ids), 18)
        self.x[ids] = x
        self._sensor_noise.reset(ids)
        self._gust_noise.reset(ids)
        self._inertia_inv[ids] = np.linalg.inv(inertia)
        self.thrust[ids] = hover_thrust(self.cfg)

    # ------------------------------------------------------------------ sensing and stepping
    def reference_now(self) -> ReferenceSample:
        """The broadcast reference at every environment's current time, leading shape (B,)."""
        if self.steps.max() < len(self._table.yaw):
            return self._table.take(self.steps)
        return self.reference.sample(self.time)

    def observe(self, rngs: list[np.random.Generator] | None = None,
                env_ids: np.ndarray | None = None) -> np.ndarray:
        """Every robot's observation (B, N, OBS_DIM), float64, with independent sensor noise
        drawn from ``rngs`` (one per environment of the batch) when the config has any.

        With ``env_ids`` only those environments are observed (and draw noise): the result is
        (len(env_ids), N, OBS_DIM) and the other environments' noise streams are untouched.
        """
        if env_ids is not None:
            ids = np.asarray(env_ids)
            return self._observe(rngs, ids)[ids]
        return self._observe(rngs, None)

    def _observe(self, rngs: list[np.random.Generator] | None, ids: np.ndarray | None
                 ) -> np.ndarray:
        B, N, s, nz = self.num_envs, self.num_robots, self.state, self.cfg.noise
        noise = None
        if rngs is not None and (nz.position or nz.velocity or nz.euler or nz.body_rate):
            if ids is None:
                noise = self._sensor_noise.next(rngs)
            else:
                noise = np.zeros((B, N, 12))
                noise[ids] = self._sensor_noise.next(rngs, ids)
        ref, ep = self.reference_now(), self.episode
        if self.backend == "numba":
            out = np.empty((B, N, OBS_DIM))
            observe_kernel(self.x, ref.position, ref.velocity, ref.acc, ref.jerk, ref.snap,
                           ref.heading, ep.d, ep.alpha, float(self.nominal_mass),
                           self._inertia6, float(N),
                           self.thrust, self._no_noise if noise is None else noise,
                           self._noise_std, out)
            return out
        pos = np.broadcast_to(s.position[:, None], (B, N, 3))
        vel = np.broadcast_to(s.velocity[:, None], (B, N, 3))
        R = np.broadcast_to(s.rotation[:, None], (B, N, 3, 3))
        w = np.broadcast_to(s.omega[:, None], (B, N, 3))
        if noise is not None:
            pos = pos + nz.position * noise[..., 0:3]
            vel = vel + nz.velocity * noise[..., 3:6]
            R = from_euler_zyx(euler_zyx(R) + nz.euler * noise[..., 6:9])
            w = w + nz.body_rate * noise[..., 9:12]
        return build_observations(pos, vel, R, w, ref, ep.d, ep.alpha, self.nominal_mass,
                                  self.nominal_inertia, self.thrust)

    def step(self, thrusts: np.ndarray, rngs: list[np.random.Generator] | None = None) -> None:
        """Apply rotor thrust commands (B, N, 4) in N for one control period."""
        cfg, ep = self.cfg, self.episode
        dt = cfg.sim.control_dt
        wind = np.asarray(cfg.disturbances.wind_force) + ep.gust
        if self.backend == "numba":
            cmd = np.clip(np.asarray(thrusts, float), 0.0, ep.body.f_max)
            step_kernel(self.x, cmd, self.thrust, ep.body.mixing, ep.body.mass, ep.body.inertia,
                        self._inertia_inv, ep.body.gravity, ep.body.motor_time_constant, dt,
                        cfg.sim.physics_substeps, wind)
        else:
            state, self.thrust = step(self.state, thrusts, self.thrust, ep.body, dt,
                                      cfg.sim.physics_substeps, wind)
            self.x[:] = state.to_vector()
        if cfg.disturbances.gust_std > 0 and rngs is not None:
            a = np.exp(-dt / cfg.disturbances.gust_time_constant)
            xi = self._gust_noise.next(rngs)
            ep.gust = a * ep.gust + cfg.disturbances.gust_std * np.sqrt(1 - a * a) * xi
        self.steps += 1
        self.time = self.steps * dt

    def tracking_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """True position error (B, 3) in m and attitude error e_R (B, 3) of eq. (9), using the
        SE(3) desired attitude computed from the true state."""
        ref, s = self.reference_now(), self.state
        if self.backend == "numba":
            e_p, e_R = np.empty((self.num_envs, 3)), np.empty((self.num_envs, 3))
            tracking_kernel(self.x, ref.position, ref.velocity, ref.acc, ref.heading,
                            float(self.nominal_mass), self.gains.kp, self.gains.kv,
                            self.cfg.payload.gravity, e_p, e_R)
            return e_p, e_R
        e_p = s.position - ref.position
        F = desired_force(e_p, s.velocity - ref.velocity, ref.acc, self.nominal_mass, self.gains,
                          self.cfg.payload.gravity)
        return e_p, attitude_error(F, ref.heading, s.rotation)[1]


def _rotvec_matrix(v: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (Rodrigues)."""
    return Rotation.from_rotvec(np.asarray(v).reshape(-1, 3)).as_matrix().reshape(v.shape + (3,))
