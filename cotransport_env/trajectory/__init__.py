"""Reference trajectories: piecewise polynomials (eq. 33), min-snap (eq. 34), Algorithm 1.

The names below are imported from their modules on first use, so that
``python -m cotransport_env.trajectory.fig5_7 --help`` (which imports this package first)
answers before SciPy and the compiled core are loaded.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # for type checkers and jit.module_digests, which read these lines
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

_MODULES = {
    "constraints": ("WrenchBox", "fig5_box", "sample_times", "violation"),
    "flatness": ("NominalWrench", "attitude_rates", "nominal_wrench"),
    "minsnap": ("min_snap", "snap_cost", "snap_hessian"),
    "optimize": ("optimize_durations",),
    "polynomial": ("PiecewisePolynomial", "concatenate"),
    "references": ("CLUTTERED_DURATIONS", "CLUTTERED_WAYPOINTS", "COURSES", "FIG5_DURATIONS",
                   "FIG5_HANDPICKED_DURATIONS", "FIG5_WAYPOINTS", "ORIGIN", "circle",
                   "circle_curve", "compose", "figure_eight", "figure_eight_curve", "hermite",
                   "hover", "line", "phase", "random_course", "random_waypoints",
                   "reference_from_config", "waypoint_course"),
}
_LAZY = {name: module for module, names in _MODULES.items() for name in names}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
