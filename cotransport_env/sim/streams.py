"""Per-environment streams of standard normal draws, drawn in blocks.

Every environment has its own generator so that it evolves the same alone or in a batch.  A
call per environment and step costs interpreter overhead that, at 1024 environments, is most
of a step (``benchmarks/results/design_measurements.md``); drawing ``block`` steps at a time per
environment amortises it.
The values an environment sees depend only on its own generator and its own step count since its
reset, never on the batch it is simulated in.
"""

from __future__ import annotations

import numpy as np


class NormalStream:
    """Standard normals of ``shape`` per step for each of ``B`` environments.

    Args:
        num_envs: ``B``.
        shape: shape of one environment's draw per step.
        block: steps drawn at a time.
    """

    def __init__(self, num_envs: int, shape: tuple[int, ...], block: int = 32):
        self.shape = tuple(shape)
        self.block = int(block)
        self.buffer = np.zeros((num_envs, self.block) + self.shape)
        self.cursor = np.full(num_envs, self.block)  # empty: refill on first use

    def reset(self, env_ids: np.ndarray) -> None:
        """Discard the buffered draws of ``env_ids`` (their next draw starts a new block)."""
        self.cursor[env_ids] = self.block

    def next(self, rngs: list[np.random.Generator], env_ids: np.ndarray | None = None
             ) -> np.ndarray:
        """The next draw of environments ``env_ids`` (all by default), shape
        (len(env_ids),) + shape; ``rngs`` holds one generator per environment of the batch."""
        ids = np.arange(len(self.cursor)) if env_ids is None else np.asarray(env_ids)
        for b in ids[self.cursor[ids] >= self.block]:
            self.buffer[b] = rngs[b].standard_normal((self.block,) + self.shape)
            self.cursor[b] = 0
        out = self.buffer[ids, self.cursor[ids]]
        self.cursor[ids] += 1
        return out

