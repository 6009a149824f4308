"""The TensorBoard scalars every trainer writes under ``<run-dir>/tb``, with the same names.

| tag                        | value (mean over the validation episodes of every cell)    | unit |
|----------------------------|------------------------------------------------------------|------|
| ``validation/rms_whole_m`` | whole-episode RMS of ``|e_p|`` (``Episodes.rms_pos``)       | m    |
| ``validation/rms_steady_m``| last-half RMS of ``|e_p|`` (``metrics``: ``ss_rms_pos``)    | m    |
| ``validation/success``     | fraction of episodes not terminated                        | -    |
| ``validation/return``      | the env's return of the episode (``Episodes.returns``)     | -    |

Terminated episodes count at the tube radius after their end (``metrics.count_crashes``), as
in the evaluation.  The step axis is robot-steps for ``ppo_residual``, ``ippo`` and ``mappo``,
env steps for ``rllib_ppo`` (``--total-timesteps`` of each) and iterations for ``ars_residual``.
``ppo_residual`` also keeps SB3's own scalars (losses, ``rollout/``) in ``tb/ppo_<k>``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cotransport_env.rollout import Episodes

TAGS = ("validation/rms_whole_m", "validation/rms_steady_m", "validation/success",
        "validation/return")


def validation_score(ep: Episodes) -> tuple[float, float]:
    """Mean whole-episode RMS and mean score ``(whole + last-half RMS) / 2`` of |e_p| (m), a
    terminated episode counted at the tube radius after its end (``Episodes.metrics``)."""
    m = ep.metrics()
    whole, steady = m["rms_pos"], m["ss_rms_pos"]
    return float(np.mean(whole)), float(np.mean((whole + steady) / 2))


def validation_scalars(episodes: Sequence[Episodes], rows: slice = slice(None)) -> dict:
    """``{tag: value}`` of :data:`TAGS` over the episodes ``rows`` of each of ``episodes``
    (one :class:`Episodes` per validation cell)."""
    parts = []
    for ep in episodes:
        m = ep.metrics()
        parts.append(np.stack([m["rms_pos"][rows], m["ss_rms_pos"][rows], m["success"][rows],
                               ep.returns[rows]]))
    values = np.concatenate(parts, axis=1).mean(axis=1)
    return {tag: float(v) for tag, v in zip(TAGS, values, strict=True)}


class ScalarLog:
    """A TensorBoard event file in ``<run_dir>/tb`` (``torch.utils.tensorboard``); every
    :meth:`write` is flushed, so a killed run keeps what it logged."""

    def __init__(self, run_dir: str | Path):
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(Path(run_dir) / "tb"))

    def write(self, scalars: dict, step: int) -> None:
        """Each ``{tag: value}`` at ``step``."""
        for tag, value in scalars.items():
            self.writer.add_scalar(tag, value, int(step))
        self.writer.flush()

    def close(self) -> None:
        """Flush and close the event file."""
        self.writer.close()


if __name__ == "__main__":
    raise SystemExit(f"{__file__}: a library module of train/, not a command (see "
                     "train/__init__.py)")
