"""The one protocol every policy follows: a robot's observation in, its action out."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from cotransport_env.control.actions import action_to_thrust, thrust_to_action

__all__ = ["Policy", "StatefulPolicy", "action_to_thrust", "thrust_to_action"]


@runtime_checkable
class Policy(Protocol):
    """A decentralised policy: ``act`` maps one robot's observation (..., OBS_DIM) to that
    robot's action (..., 4) in the environment's thrust-mode units ([-1, 1] per rotor, linear
    in [0, f_max]).  A batch of observations is a batch of robots; no call ever sees another
    robot's observation alongside its own unless the caller stacks them as separate rows."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Action (..., 4) for observations (..., OBS_DIM)."""
        ...


@runtime_checkable
class StatefulPolicy(Policy, Protocol):
    """A policy with per-robot memory (integrators, filters): one state per observation row,
    so callers keep the row order of a batch fixed and call ``reset`` at episode starts.  The
    state of a row is built from that row's observations only, which keeps it decentralised."""

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear the state of the rows where ``mask`` is True (all rows when None)."""
        ...
