"""Reference trajectories: piecewise polynomials (eq. 33), min-snap (eq. 34), Algorithm 1."""

from .polynomial import PiecewisePolynomial, concatenate
from .references import (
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
    reference_from_config,
)

__all__ = [
    "ORIGIN", "PiecewisePolynomial", "circle", "circle_curve", "compose", "concatenate",
    "figure_eight", "figure_eight_curve", "hermite", "hover", "line", "phase",
    "reference_from_config",
]
