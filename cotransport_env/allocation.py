"""Kept so that ``from cotransport_env.allocation import allocate`` keeps working; the module
is ``cotransport_env.control.allocation``."""

from cotransport_env.control.allocation import (
    FEASIBILITY_TOL,
    AllocationResult,
    allocate,
    bias_torque_range,
    box_lsq,
    fallback_weights,
    mixing_inverse,
)
from cotransport_env.control.compensation import adjusted_torque

__all__ = ["FEASIBILITY_TOL", "AllocationResult", "adjusted_torque", "allocate",
           "bias_torque_range", "box_lsq", "fallback_weights", "mixing_inverse"]
