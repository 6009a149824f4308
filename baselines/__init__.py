"""Policies behind one protocol (``cotransport_env.control.policy.Policy``)."""

from baselines.centralised import CentralisedReference
from baselines.integral import IntegralGains, IntegralWrenchController
from baselines.residual import ResidualPolicy
from cotransport_env.control.distributed import DistributedWrenchController
from cotransport_env.control.policy import (
           Policy,
           StatefulPolicy,
           action_to_thrust,
           thrust_to_action,
)

__all__ = ["CentralisedReference", "DistributedWrenchController", "IntegralGains",
           "IntegralWrenchController", "Policy", "ResidualPolicy", "StatefulPolicy",
           "action_to_thrust", "thrust_to_action"]
