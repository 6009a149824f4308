"""The AEC version of the PettingZoo parallel env (``envs.parallel``): agents act one after the
other, and the physics advances once every agent has acted (``docs/aec.md``).

PettingZoo's ``parallel_to_aec`` hands the parallel env the actions only at the last agent's
turn; :class:`CheckedParallelToAEC` checks each at its own agent's turn instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from cotransport_env.config import Config
from cotransport_env.envs.parallel import parallel_env

__all__ = ["CheckedParallelToAEC", "env"]


class CheckedParallelToAEC(parallel_to_aec_wrapper):
    """PettingZoo's ``parallel_to_aec`` wrapper that checks each action at its agent's own turn
    (the parallel env only sees them at the last agent's turn): a rejected action raises the
    parallel env's ValueError, is not stored, and the same agent is asked again."""

    def step(self, action: Any) -> None:
        """Store ``action`` for the current agent after checking it (see the class)."""
        agent = self.agent_selection
        live = not (self.terminations.get(agent) or self.truncations.get(agent))
        if live and agent in self.env.agents:
            self.env.check_action(agent, action)
        super().step(action)


def env(config: str | Path | Config | None = "paper_8quad", render_mode: str | None = None,
        **overrides: Any) -> AECEnv:
    """The AEC version of :func:`parallel_env` (PettingZoo's ``parallel_to_aec``, with each
    action checked at its agent's own turn: :class:`CheckedParallelToAEC`)."""
    return OrderEnforcingWrapper(CheckedParallelToAEC(parallel_env(config, render_mode,
                                                                   **overrides)))
