"""Reference trajectories: piecewise polynomials (eq. 33), min-snap (eq. 34), Algorithm 1."""

from .constraints import WrenchBox, fig5_box, sample_times, violation
from .flatness import NominalWrench, attitude_rates, nominal_wrench
from .minsnap import min_snap, snap_cost, snap_hessian
from .optimize import optimize_durations
from .polynomial import PiecewisePolynomial, concatenate
from .references import (
    CLUTTERED_DURATIONS,
    CLUTTERED_WAYPOINTS,
    COURSES,
    FIG5_DURATIONS,
    FIG5_HANDPICKED_DURATIONS,
    FIG5_WAYPOINTS,
    ORIGIN,
    circle,
    circle_curve,
    compose,
    figure_eight,
    figure_eight_curve,
    hermite,
    hover,
    line,
    phase,
    random_course,
    random_waypoints,
    reference_from_config,
    waypoint_course,
)

__all__ = [
    "CLUTTERED_DURATIONS", "CLUTTERED_WAYPOINTS", "COURSES", "FIG5_DURATIONS",
    "FIG5_HANDPICKED_DURATIONS", "FIG5_WAYPOINTS", "NominalWrench", "ORIGIN",
    "PiecewisePolynomial", "WrenchBox", "attitude_rates", "circle", "circle_curve", "compose",
    "concatenate", "fig5_box", "figure_eight", "figure_eight_curve", "hermite", "hover",
    "line", "min_snap", "nominal_wrench", "optimize_durations", "phase", "random_course",
    "random_waypoints",
    "reference_from_config", "sample_times", "snap_cost", "snap_hessian", "violation",
    "waypoint_course",
]
