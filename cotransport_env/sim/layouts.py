"""The attachment layout of a scenario: the configured one, and the one each episode draws.

The configured (nominal) layout is a ring or explicit points (``cfg.attachments``); a scenario
may instead draw its layout per episode (``layout: random``, ``radius_spread``,
``angle_jitter``), and any scenario may perturb each point (``perturbation_radius``).  The
simulator draws one layout per environment at reset (``sim.simulator.TransportSim.reset``), and
the load-time checks (``envs.checks``) draw the same ones to warn where the paper's controller
cannot fly them.  Lengths in m, angles in rad in ``[-pi, pi)``, one entry per robot.
"""

from __future__ import annotations

import numpy as np

from cotransport_env.config import Config
from cotransport_env.physics.geometry import perturb_layout, ring_layout, wrap_angle
from cotransport_env.trajectory.feasibility import Robot, min_hover_fraction


def nominal_attachments(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The configured (undrawn) attachment layout, ``d`` and ``alpha`` of shape (N,): the ring
    or the explicit points (a ValueError for layout ``"random"``, which has none)."""
    a = cfg.attachments
    if a.layout == "random":
        raise ValueError("attachments.layout 'random' has no nominal layout; it is drawn per "
                         "episode (draw_attachments)")
    if a.layout == "ring":
        return ring_layout(a.num_quadrotors, a.radius, a.phase)
    pts = np.asarray(a.points, float).reshape(-1, 2)
    return pts[:, 0].copy(), pts[:, 1].copy()


def drawn_layout(cfg: Config) -> bool:
    """Whether the layout itself is drawn per episode (``layout: random``, ``radius_spread`` or
    ``angle_jitter``); ``perturbation_radius`` alone does not count."""
    a = cfg.attachments
    return a.layout == "random" or bool(a.radius_spread) or a.angle_jitter > 0


MAX_LAYOUT_DRAWS = 1000
"""Draws of a ``"random"`` layout before :func:`draw_attachments` gives up (ValueError)."""


def draw_attachments(cfg: Config, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One episode's true attachment layout ``d`` (N,) m and ``alpha`` (N,) rad in [-pi, pi).

    Draws, in this order and only where configured (so that other scenarios' streams do not
    move): layout ``"random"``: ``d_i ~ U(radius_spread)`` then ``alpha_i ~ U(-pi, pi)``,
    independent; otherwise the nominal layout, then ``d_i ~ U(radius_spread)`` (ring), then
    ``alpha_i += U(-angle_jitter, angle_jitter)``; last, ``perturbation_radius``
    (``geometry.perturb_layout``).  Each robot observes its own drawn point.

    A ``"random"`` layout is drawn again (all of the above) until the assembly can hold a level
    hover at the worst mass ``m g (1 + mass_error)`` with no rotor above
    ``attachments.random_hover_limit`` f_max (``feasibility.min_hover_fraction``): about half
    of the independent draws of 8 points at 0.3-0.8 m cannot hover at all, whatever the
    controller.  A ValueError after :data:`MAX_LAYOUT_DRAWS` draws (a scenario whose layouts
    almost never hover)."""
    a = cfg.attachments
    if a.layout != "random":
        return _draw_layout(cfg, rng)
    thrust = cfg.payload.mass * cfg.payload.gravity * (1 + cfg.disturbances.mass_error)
    q = cfg.quadrotor
    for _ in range(MAX_LAYOUT_DRAWS):
        d, alpha = _draw_layout(cfg, rng)
        fleet = Robot(d, alpha, q.moment_arm, q.yaw_coefficient, q.f_max, q.rotor_layout)
        if min_hover_fraction(thrust, fleet) <= a.random_hover_limit:
            return d, alpha
    raise ValueError(f"attachments.layout 'random': none of {MAX_LAYOUT_DRAWS} drawn layouts "
                     f"can hover with every rotor below random_hover_limit = "
                     f"{a.random_hover_limit} f_max; allowed: a scenario whose layouts can "
                     "(more robots, a larger f_max, a lighter payload or a higher limit)")


def _draw_layout(cfg: Config, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One draw of :func:`draw_attachments` (without the hover condition)."""
    a, N = cfg.attachments, cfg.attachments.num_quadrotors
    if a.layout == "random":
        d = rng.uniform(a.radius_spread[0], a.radius_spread[1], N)
        alpha = rng.uniform(-np.pi, np.pi, N)
    else:
        d, alpha = nominal_attachments(cfg)
        if a.radius_spread:
            d = rng.uniform(a.radius_spread[0], a.radius_spread[1], N)
        if a.angle_jitter > 0:
            alpha = wrap_angle(alpha + rng.uniform(-a.angle_jitter, a.angle_jitter, N))
    if a.perturbation_radius > 0:
        d, alpha = perturb_layout(d, alpha, a.perturbation_radius, rng)
    return d, alpha
