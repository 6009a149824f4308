"""Policies behind one protocol (``baselines.protocol.Policy``)."""

from baselines.distributed import DistributedWrenchController
from baselines.integral import IntegralGains, IntegralWrenchController
from baselines.protocol import Policy, StatefulPolicy, action_to_thrust, thrust_to_action

__all__ = ["DistributedWrenchController", "IntegralGains", "IntegralWrenchController", "Policy",
           "StatefulPolicy", "action_to_thrust", "thrust_to_action"]
