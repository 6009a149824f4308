"""Kept so that ``from baselines.distributed import DistributedWrenchController`` keeps working;
the controller lives in ``cotransport_env.control.distributed``."""

from cotransport_env.control.distributed import ControlOutput, DistributedWrenchController

__all__ = ["ControlOutput", "DistributedWrenchController"]
