"""A batch of ``B`` payload assemblies of ``N`` robots: episode sampling, sensing, stepping.

This is the framework-free simulator that the PettingZoo environment (``B = 1``) and the
batched vector environment share.  It owns the true state and the true (possibly mismatched)
physical parameters, published as one record, :class:`SimData` (every array with its shape and
unit), and the constants of the scenario as another, :class:`SimParams`.  It hands out
per-robot observations (see ``observation``) and takes rotor thrusts.  Randomness comes only
from the generators passed in, one per environment, so that an environment evolves identically
whether it is simulated alone or in a batch.

The functions :func:`advance_envs`, :func:`observe_envs` and :func:`tracking_envs` (over a
block of environments) are the simulator's step, sensing and true tracking error; its methods
run them over chunks of the batch, and the task's fused step (``envs.step``) calls the same
functions.
Nobody else writes the record.

Sensor noise (per robot, independent): Gaussian on position (m), velocity (m/s), the ZYX Euler
angles (rad) and the body rates (rad/s), standard deviations in ``cfg.noise``.  Gusts: a
first-order Gauss-Markov force per environment, ``gust <- a gust + c xi`` with
``a = exp(-dt / tau)`` and ``c = sigma sqrt(1 - a^2)`` (stationary standard deviation ``sigma``).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from scipy.spatial.transform import Rotation

from cotransport_env.config import Config, ReferenceConfig
from cotransport_env.control.observation import OBS_DIM, observation_row
from cotransport_env.control.se3 import (
    Gains,
    attitude_error_row,
    desired_force_row,
    flat_attitude,
    inertia_entries,
)
from cotransport_env.jit import kernel, serial_and_parallel
from cotransport_env.physics.dynamics import (
    STATE_DIM,
    BodyParams,
    RigidState,
    advance,
    assembly_mixing,
)
from cotransport_env.physics.geometry import perturb_layout, ring_layout
from cotransport_env.physics.so3 import euler_zyx_row, from_euler_zyx_row
from cotransport_env.sim.reference import REF_ROW, BroadcastReference, ReferenceSample, Trajectory
from cotransport_env.sim.streams import NormalStream

PARALLEL_MIN_ENVS = 64
"""Batches of at least this many environments run the compiled loops over environments on all
Numba threads (``numba.set_num_threads``); smaller ones run serially (thread start-up would
cost more than it saves)."""
TABLE_CHUNK = 4096
"""The reference is tabulated at the control steps in chunks of this many rows as episodes
advance, so that setup time and memory do not grow with ``max_steps``."""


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


class SimData(NamedTuple):
    """The simulator's state: B assemblies of N robots, owned by :class:`TransportSim` and
    advanced in place by its row functions.  Frames: inertial z down, body z down.

    Attributes:
        x: (B, 18) true states ``[h m, v m/s, R row-major (body to inertial), w rad/s body]``.
        motor: (B, N, 4) rotor thrusts, N (lagging the commands with a motor time constant).
        steps: (B,) int64 control steps since the environment's reset.
        time: (B,) s, ``steps * control_dt``.
        gust: (B, 3) N, current gust force, inertial.
        d, alpha: (B, N) true attachment distance (m) and angle (rad); each robot knows its own.
        mass: (B,) kg, true mass.
        inertia, inertia_inv: (B, 3, 3) kg m^2, true inertia about the true centre of mass.
        mixing: (B, N, 4, 4) rotor thrusts of each robot -> body wrench about the true centre of
            mass (eqs. 1-2 with the centre-of-mass offset).
    """

    x: np.ndarray
    motor: np.ndarray
    steps: np.ndarray
    time: np.ndarray
    gust: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    inertia_inv: np.ndarray
    mixing: np.ndarray


class SimParams(NamedTuple):
    """Constants of a simulator, from its config (and the tabulated reference).

    Attributes:
        gravity: m/s^2; f_max: rotor thrust limit, N; motor_time_constant: s (0: none).
        control_dt: s; substeps: RK4 steps per control period.
        wind: (3,) constant wind force, N, inertial.
        gust_decay, gust_gain: ``a`` and ``c`` of the gust update (module docstring).
        nominal_mass: kg; nominal_inertia6: (6,) kg m^2 (``control.se3.INERTIA6``): what the
            robots are told (observation) and what the tracking error uses.
        noise_std: (4,) sensor noise of position (m), velocity (m/s), Euler angles (rad) and
            body rates (rad/s).
        num_robots: N (float, as observed).
        kp, kv: the eq. (7) gains of the desired attitude in the true tracking error.
        reference: (T, REF_ROW) the broadcast reference at control steps ``0 .. T-1``
            (``ReferenceSample.row``).
    """

    gravity: float
    f_max: float
    motor_time_constant: float
    control_dt: float
    substeps: int
    wind: np.ndarray
    gust_decay: float
    gust_gain: float
    nominal_mass: float
    nominal_inertia6: np.ndarray
    noise_std: np.ndarray
    num_robots: float
    kp: float
    kv: float
    reference: np.ndarray


def gust_coefficients(cfg: Config) -> tuple[float, float]:
    """``(a, c)`` of the gust update ``gust <- a gust + c xi`` (module docstring)."""
    dist = cfg.disturbances
    if dist.gust_std <= 0:
        return 1.0, 0.0
    a = math.exp(-cfg.sim.control_dt / dist.gust_time_constant)
    return a, dist.gust_std * math.sqrt(1.0 - a * a)


@kernel(inline=True)
def advance_envs(data, p, lo, hi, cmd, xi, work, W, fext):
    """One control period of environments ``lo .. hi-1``: the commands ``cmd[b]`` (of (B, N,
    4), N), saturated to ``[0, f_max]`` in place, held over the period with the wind and the
    current gust; then the gust update with the standard normals ``xi[b]`` (of (B, 3);
    ignored when ``gust_gain`` is 0) and the clock.  ``work`` (5, 18), ``W`` (4,) and ``fext``
    (3,) are scratch.

    A block of environments, not one: the record's fields are bound once here (each read of
    a field is an atomic reference-count pair; per environment they cost a fifth of the step).
    """
    x, motor, mixing, mass, inertia, inertia_inv = data.x, data.motor, data.mixing, data.mass, \
        data.inertia, data.inertia_inv
    gust, steps, time = data.gust, data.steps, data.time
    wind, f_max, gravity, lag, dt = p.wind, p.f_max, p.gravity, p.motor_time_constant, \
        p.control_dt
    substeps, decay, gain = p.substeps, p.gust_decay, p.gust_gain
    for b in range(lo, hi):
        for n in range(cmd.shape[1]):
            for k in range(4):
                c = cmd[b, n, k]
                cmd[b, n, k] = c if c != c else min(max(c, 0.0), f_max)  # np.clip: NaN stays
        for k in range(3):
            fext[k] = wind[k] + gust[b, k]
        advance(x[b], cmd[b], motor[b], mixing[b], mass[b], inertia[b], inertia_inv[b], gravity,
                lag, dt, substeps, fext, work, W)
        if gain > 0:
            for k in range(3):
                gust[b, k] = decay * gust[b, k] + gain * xi[b, k]
        steps[b] += 1
        time[b] = steps[b] * dt


@kernel(inline=True)
def sense_row(x, noise, std, meas):
    """One robot's measurement ``meas`` (18,) of the true state ``x`` (18,): noise (12,)
    standard normals (position, velocity, Euler angles, rates) scaled by ``std`` (4,), or
    the exact state when ``noise`` is empty."""
    for k in range(STATE_DIM):
        meas[k] = x[k]
    if noise.shape[0] == 0:
        return
    for k in range(3):
        meas[k] += std[0] * noise[k]
        meas[3 + k] += std[1] * noise[3 + k]
        meas[15 + k] += std[3] * noise[9 + k]
    phi, theta, psi = euler_zyx_row(x, 6)
    from_euler_zyx_row(phi + std[2] * noise[6], theta + std[2] * noise[7],
                       psi + std[2] * noise[8], meas, 6)


@kernel(inline=True)
def observe_envs(data, p, lo, hi, noise, out, finite_only, meas, row):
    """Every robot's observation of environments ``lo .. hi-1`` into ``out[b]`` (of (B, N,
    OBS_DIM), float64 or float32: each entry rounded to ``out``'s dtype, then, with
    ``finite_only``, replaced by 0 where that is not finite), with its own sensor noise
    ``noise[b]`` (of (B, N, 12); shape (B, N, 0) for none); ``meas`` (18,) and ``row``
    (OBS_DIM,) float64 scratch.  Fields bound once per block (see :func:`advance_envs`)."""
    x, d, alpha, motor, steps = data.x, data.d, data.alpha, data.motor, data.steps
    std, reference, J6 = p.noise_std, p.reference, p.nominal_inertia6
    mass, N = p.nominal_mass, p.num_robots
    for b in range(lo, hi):
        xb, ref = x[b], reference[steps[b]]
        for n in range(out.shape[1]):
            sense_row(xb, noise[b, n], std, meas)
            observation_row(meas[0:3], meas[3:6], meas[6:15], meas[15:18], ref, d[b, n],
                            alpha[b, n], mass, J6, N, motor[b, n], row)
            for k in range(OBS_DIM):
                out[b, n, k] = row[k]
                if finite_only and not math.isfinite(out[b, n, k]):
                    out[b, n, k] = 0.0


@kernel(inline=True)
def tracking_envs(data, p, lo, hi, e_p, e_R, F, R_des, A):
    """True position errors ``e_p[b]`` (of (B, 3)) m and eq. (9)'s ``e_R[b]`` (of (B, 3)) of
    environments ``lo .. hi-1``, against the SE(3) desired attitude of the true state (nominal
    mass, ``kp``, ``kv``); ``F`` (3,), ``R_des`` and ``A`` (3, 3) scratch."""
    x, ref, steps = data.x, p.reference, data.steps
    mass, kp, kv, g = p.nominal_mass, p.kp, p.kv, p.gravity
    for b in range(lo, hi):
        s = steps[b]
        for k in range(3):
            e_p[b, k] = x[b, k] - ref[s, k]
        desired_force_row(e_p[b, 0], e_p[b, 1], e_p[b, 2], x[b, 3] - ref[s, 3],
                          x[b, 4] - ref[s, 4], x[b, 5] - ref[s, 5], ref[s, 6], ref[s, 7],
                          ref[s, 8], mass, kp, kv, g, F)
        attitude_error_row(F, ref[s, 15], ref[s, 16], x[b], 6, R_des, A, e_R[b])


CHUNK_ENVS = 8
"""Environments per task of the loops over environments (scratch is allocated per chunk)."""


@kernel
def _advance_chunk(data, p, lo, hi, cmd, xi):
    advance_envs(data, p, lo, hi, cmd, xi, np.empty((5, 18)), np.empty(4), np.empty(3))


@kernel
def _observe_chunk(data, p, lo, hi, noise, out):
    observe_envs(data, p, lo, hi, noise, out, False, np.empty(STATE_DIM), np.empty(OBS_DIM))


@kernel
def _tracking_chunk(data, p, lo, hi, e_p, e_R):
    tracking_envs(data, p, lo, hi, e_p, e_R, np.empty(3), np.empty((3, 3)), np.empty((3, 3)))


# The bodies of the loops over chunks are calls of non-inlined functions: inlined into a
# prange body, writes through the record's fields (data.steps[b] += 1, data.gust[b, k] = ...)
# were lost in the parallel variant (Numba 0.68; tests/test_sim_truth.py catches it).
def _advance_all(data, p, cmd, xi):
    B = data.x.shape[0]
    for c in numba.prange((B + CHUNK_ENVS - 1) // CHUNK_ENVS):
        _advance_chunk(data, p, c * CHUNK_ENVS, min(B, (c + 1) * CHUNK_ENVS), cmd, xi)


def _observe_all(data, p, noise, out):
    B = data.x.shape[0]
    for c in numba.prange((B + CHUNK_ENVS - 1) // CHUNK_ENVS):
        _observe_chunk(data, p, c * CHUNK_ENVS, min(B, (c + 1) * CHUNK_ENVS), noise, out)


def _tracking_all(data, p, e_p, e_R):
    B = data.x.shape[0]
    for c in numba.prange((B + CHUNK_ENVS - 1) // CHUNK_ENVS):
        _tracking_chunk(data, p, c * CHUNK_ENVS, min(B, (c + 1) * CHUNK_ENVS), e_p, e_R)


advance_serial, advance_parallel = serial_and_parallel(_advance_all)
observe_serial, observe_parallel = serial_and_parallel(_observe_all)
tracking_serial, tracking_parallel = serial_and_parallel(_tracking_all)


class TransportSim:
    """``B`` independent assemblies following one broadcast reference.

    Attributes:
        data: :class:`SimData`, the state (read it; only this class's methods advance it).
        params: :class:`SimParams`, the scenario's constants.

    Args:
        cfg: a validated config.
        num_envs: ``B``.
        trajectory: a trajectory object to follow instead of ``cfg.reference``.
        backend: kept for compatibility; there is one implementation, compiled by Numba
            (``NUMBA_DISABLE_JIT=1`` runs it as plain Python).
    """

    def __init__(self, cfg: Config, num_envs: int = 1, trajectory: Trajectory | None = None,
                 backend: str = "auto"):
        if backend not in ("auto", "numba", "numpy"):
            raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
        self.backend = "python" if os.environ.get("NUMBA_DISABLE_JIT") == "1" else "numba"
        self.cfg = cfg
        self.num_envs = int(num_envs)
        self.num_robots = cfg.attachments.num_quadrotors
        self.reference = make_reference(cfg, trajectory)
        self.nominal_mass = cfg.payload.mass
        self.nominal_inertia = np.diag(cfg.payload.inertia)
        self.gains = Gains(**vars(cfg.gains))
        B, N = self.num_envs, self.num_robots
        x = np.zeros((B, STATE_DIM))
        x[:, 6:15] = np.eye(3).ravel()
        eye = np.tile(np.eye(3), (B, 1, 1))
        self.data = SimData(x=x, motor=np.zeros((B, N, 4)), steps=np.zeros(B, np.int64),
                            time=np.zeros(B), gust=np.zeros((B, 3)), d=np.zeros((B, N)),
                            alpha=np.zeros((B, N)), mass=np.full(B, cfg.payload.mass),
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
        x = self.data.x
        return RigidState(x[:, 0:3], x[:, 3:6], x[:, 6:15].reshape(-1, 3, 3), x[:, 15:18])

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
                instead of the sampled initial error; checked before anything changes
                (finite, rotation block a proper rotation to 1e-6).
        """
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids)
        if len(rngs) != len(ids):
            raise ValueError(f"need one generator per environment: {len(ids)}, got {len(rngs)}")
        if state is not None:
            state = check_states(state, len(ids))
        draws = [self._draw(rng) for rng in rngs]
        stack = {k: np.stack([dr[k] for dr in draws]) for k in draws[0]}
        q = self.cfg.quadrotor
        mixing = assembly_mixing(stack["d"], stack["alpha"], q.rotor_layout, q.moment_arm,
                                 q.yaw_coefficient, stack["com"])
        inertia = np.einsum("bi,ij->bij", stack["J"], np.eye(3))
        data = self.data
        data.d[ids], data.alpha[ids], data.gust[ids] = stack["d"], stack["alpha"], stack["gust"]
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
        row = self.params.reference[self.data.steps]
        return ReferenceSample(row[:, 0:3], row[:, 3:6], row[:, 6:9], row[:, 9:12],
                               row[:, 12:15], np.arctan2(row[:, 16], row[:, 15]), row[:, 15:17])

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

    def unread_noise(self) -> None:
        """Give back the draws of the last :meth:`sensor_noise` and :meth:`gust_noise`."""
        if self.noisy:
            self._sensor_noise.unread()
        if self.params.gust_gain > 0:
            self._gust_noise.unread()

    def observe(self, rngs: list[np.random.Generator] | None = None,
                env_ids: np.ndarray | None = None) -> np.ndarray:
        """Every robot's observation (B, N, OBS_DIM), float64, with independent sensor noise
        drawn from ``rngs`` (one per environment of the batch) when the config has any.

        With ``env_ids`` only those environments are observed (and draw noise): the result is
        (len(env_ids), N, OBS_DIM) and the other environments' noise streams are untouched.
        """
        self.ensure_reference(int(self.data.steps.max()) + 2)
        ids = None if env_ids is None else np.asarray(env_ids)
        noise = self.sensor_noise(rngs, ids)
        out = np.empty((self.num_envs, self.num_robots, OBS_DIM))
        (observe_serial if self._serial else observe_parallel)(self.data, self.params, noise, out)
        return out if ids is None else out[ids]

    def step(self, thrusts: np.ndarray, rngs: list[np.random.Generator] | None = None) -> None:
        """Apply rotor thrust commands (B, N, 4) in N for one control period (saturated to
        ``[0, f_max]``); gusts draw from ``rngs`` (none when None)."""
        self.ensure_reference(int(self.data.steps.max()) + 2)
        cmd = np.array(np.broadcast_to(np.asarray(thrusts, float),
                                       (self.num_envs, self.num_robots, 4)))
        xi = self.gust_noise(rngs)
        (advance_serial if self._serial else advance_parallel)(self.data, self.params, cmd, xi)

    def tracking_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """True position error (B, 3) in m and attitude error e_R (B, 3) of eq. (9), using the
        SE(3) desired attitude computed from the true state."""
        self.ensure_reference(int(self.data.steps.max()) + 2)
        e_p, e_R = np.empty((self.num_envs, 3)), np.empty((self.num_envs, 3))
        (tracking_serial if self._serial else tracking_parallel)(self.data, self.params, e_p, e_R)
        return e_p, e_R


@dataclass(frozen=True)
class Episode:
    """What was drawn at reset, per environment (leading axis B); views into ``SimData``."""

    d: np.ndarray  # (B, N) m, true attachment distance (each robot knows its own exactly)
    alpha: np.ndarray  # (B, N) rad
    body: BodyParams  # true mass, inertia, centre of mass (in the mixing)
    gust: np.ndarray  # (B, 3) N, current gust force, inertial


def check_states(state: np.ndarray, count: int) -> np.ndarray:
    """``state`` as (count, 18) float64 true initial states, or a ValueError naming the entry:
    every entry finite, and the rotation block (entries 6-14) a proper rotation
    (``|R^T R - I| <= 1e-6`` and ``det R > 0``)."""
    try:
        x = np.asarray(state, float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"state must be an array of numbers, got {type(state).__name__}") from err
    if x.size != count * STATE_DIM:
        raise ValueError(f"state must have {STATE_DIM} entries per environment "
                         f"({count} environment(s)), got shape {x.shape}")
    x = x.reshape(count, STATE_DIM)
    if not np.isfinite(x).all():
        raise ValueError("state entries must be finite (position, velocity, R, omega)")
    R = x[:, 6:15].reshape(-1, 3, 3)
    with np.errstate(over="ignore", invalid="ignore"):  # |R| ~ 1e300: inf, then rejected
        defect = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    if (defect > 1e-6).any() or (np.linalg.det(R) <= 0).any():
        raise ValueError("state entries 6-14 must be a rotation matrix (row-major, R^T R = I "
                         f"to 1e-6, det R = +1); largest |R^T R - I| is {defect.max():.3g}")
    return x


def _rotvec_matrix(v: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (Rodrigues)."""
    return Rotation.from_rotvec(np.asarray(v).reshape(-1, 3)).as_matrix().reshape(v.shape + (3,))
