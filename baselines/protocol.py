"""Kept so that ``from baselines.protocol import Policy`` keeps working; the protocol lives in
``cotransport_env.control.policy``."""

from cotransport_env.control.policy import (
    Policy,
    StatefulPolicy,
    action_to_thrust,
    thrust_to_action,
)

__all__ = ["Policy", "StatefulPolicy", "action_to_thrust", "thrust_to_action"]
