"""What each episode draws at reset beside its attachment layout (``sim.layouts``): the true
body (mass, inertia, centre-of-mass offset), the gust and the initial error; and the check of
a start state given instead of the drawn one.

Every draw comes from the environment's own generator, in a fixed order
(:func:`draw_episode`), so that an environment evolves identically whether it is simulated
alone or in a batch (``sim.simulator.TransportSim.reset`` draws one episode per environment).
Modelling choices of the true body, each lifted as ``docs/physics.md`` says: the centre-of-mass
offset lies in the body x-y plane; the inertia is the drawn one about the true centre of mass,
with no parallel-axis shift.
"""

from __future__ import annotations

import numpy as np

from cotransport_env.config import Config
from cotransport_env.config.schema import broken_triangle_inequality
from cotransport_env.physics.state import STATE_DIM, STATE_SLICES
from cotransport_env.sim.layouts import draw_attachments

__all__ = ["MAX_INERTIA_DRAWS", "check_states", "draw_episode", "draw_inertia"]

MAX_INERTIA_DRAWS = 1000
"""Draws of :func:`draw_inertia` before it gives up (a budget, not a clock)."""


def draw_inertia(nominal: tuple[float, float, float], error: float,
                 rng: np.random.Generator) -> np.ndarray:
    """True principal moments (3,) kg m^2 of one episode, body frame: a body that can exist.

    Modelling choice: ``J`` is about the true centre of mass as drawn, with no parallel-axis
    shift for the centre-of-mass offset (``docs/physics.md``).

    Rejection: ``J_k = nominal_k (1 + error u_k)`` with ``u ~ U(-1, 1)^3`` independent, drawn
    again until ``J`` obeys the triangle inequalities (:func:`broken_triangle_inequality`).
    The result is the independent uniform law conditioned on them: uniform on the part of the
    box of +-``error`` that a mass distribution can have.  For the flat nominal disc (0.17,
    0.17, 0.34), on ``J_x + J_y = J_z``, that is half the box (for ``error <= 1/2`` the other
    two inequalities cannot break): ``u_z`` has density ``1 - (1 + z)^2 / 2`` on [-1, 0] and
    ``(1 - z)^2 / 2`` on [0, 1], mean -5/12 (``J_z`` 4.2 % light at ``error`` 0.1), and
    ``u_x``, ``u_y`` mean +1/6 each.  Each redraw takes three more numbers from ``rng``, so
    the episode's later draws depend on how many there were; with ``error = 0`` there is none.
    Raises ValueError after :data:`MAX_INERTIA_DRAWS` draws (a nominal close to a rod, a large
    error).
    """
    J0 = np.asarray(nominal, float)
    for _ in range(MAX_INERTIA_DRAWS):
        J = J0 * (1 + error * rng.uniform(-1, 1, 3))
        if broken_triangle_inequality(J) is None:
            return J
    raise ValueError(f"disturbances.inertia_error = {error:g}: no inertia within it of "
                     f"payload.inertia = {tuple(nominal)} obeyed the triangle inequalities in "
                     f"{MAX_INERTIA_DRAWS} draws; lower inertia_error")


def draw_episode(cfg: Config, rng: np.random.Generator) -> dict:
    """One environment's random episode parameters, in a fixed order of draws."""
    N = cfg.attachments.num_quadrotors
    d, alpha = draw_attachments(cfg, rng)
    dist = cfg.disturbances
    mass = cfg.payload.mass * (1 + dist.mass_error * rng.uniform(-1, 1))
    J = draw_inertia(cfg.payload.inertia, dist.inertia_error, rng)
    u = rng.uniform()  # drawn in both modes, so the later draws do not move
    # The offset lies in the body x-y plane (module docstring).
    rho = dist.com_offset * (np.sqrt(u) if dist.com_offset_mode == "disc" else 1.0)
    phi = rng.uniform(-np.pi, np.pi)
    com = rho * np.array([np.cos(phi), np.sin(phi)])
    gust = dist.gust_std * rng.standard_normal(3)
    e0 = rng.standard_normal(3)
    e0 *= cfg.initial.position_error / max(np.linalg.norm(e0), 1e-12)
    axis = rng.uniform(-np.pi, np.pi)
    tilt = cfg.initial.attitude_error * np.array([np.cos(axis), np.sin(axis), 0.0])
    if cfg.initial.position_error_mode == "ball":  # drawn last: no other draw moves
        e0 *= rng.uniform() ** (1 / 3)  # P(|e0| <= s r) = s^3, uniform in the ball
    return dict(d=d, alpha=alpha, mass=mass, J=J, com=com, gust=gust, e0=e0, tilt=tilt, N=N)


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
    R = x[:, STATE_SLICES["rotation"]].reshape(-1, 3, 3)
    with np.errstate(over="ignore", invalid="ignore"):  # |R| ~ 1e300: inf, then rejected
        defect = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    if (defect > 1e-6).any() or (np.linalg.det(R) <= 0).any():
        raise ValueError("state entries 6-14 must be a rotation matrix (row-major, R^T R = I "
                         f"to 1e-6, det R = +1); largest |R^T R - I| is {defect.max():.3g}")
    return x
